"""`stsopt view`: the interactive viewer in the browser (manifolds at a force, replayed rollouts).

`add_view_parser` registers the command (listed in `stsopt.cli.main.COMMANDS`) with `func=cmd_view`.
The page itself is `stsopt.view.app.Viewer`; this module checks the input, starts it and waits for
Ctrl-C (or SIGTERM), which stops the server and returns 0.
"""

from __future__ import annotations

import argparse
import socket
import sys

from stsopt.errors import StsoptError

DEFAULT_PORT = 8080
DEFAULT_HOST = "127.0.0.1"
#: most items on one page (each loads the robot's meshes: about 1 s and 1 lane of 1.6 m)
MAX_ITEMS = 8


def check_port(host: str, port: int) -> None:
    """Refuse a port outside [0, 65535], a host this machine cannot listen on and a port in use (one line)."""
    if port is None or not 0 <= port <= 65535:
        raise StsoptError(f"--port {port}: expected an integer in [0, 65535] (0: any free port)")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as exc:
        raise StsoptError(f"--host {host!r}: not an address of this machine ({exc}); expected e.g. "
                          f"{DEFAULT_HOST}") from None
    family, _, _, _, address = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        try:
            probe.bind(address)
        except OSError as exc:
            if port and exc.errno in (98, 48, 10048):  # EADDRINUSE (Linux, macOS, Windows)
                raise StsoptError(f"--port {port}: already in use on {host}; choose another port, or --port 0 "
                                  f"for any free one") from None
            raise StsoptError(f"--host {host} --port {port}: cannot listen there ({exc.strerror or exc})") from None


def add_view_parser(subparsers) -> argparse.ArgumentParser:
    """Add the `view` command to the `stsopt` sub-commands."""
    p = subparsers.add_parser(
        "view", help="3-D viewer in the browser: manifolds at a force, replayed rollouts",
        description="Serve a web page (viser, Pinocchio's ViserVisualizer) with the robot's meshes at q(s) for "
                    "the force of a slider (two sliders, horizontal and vertical, for a 2-D manifold): the CoM, "
                    "the static ZMP, the support band and foot edges, the hand force arrows, the hand path over "
                    "s and a readout of s, the ZMP's distance to the band edge, the hand displacement and the "
                    "joints against their limits. Several artifacts are shown side by side with the same force (or one, chosen in "
                    "the page). A rollout recording (stsopt simulate --record) is replayed with a time slider "
                    "and play/pause. Open the printed address in a browser; Ctrl-C stops the server.")
    p.add_argument("artifacts", nargs="+", metavar="ARTIFACT",
                   help="manifold artifacts (JSON) or rollout recordings (rollout_*.json of stsopt simulate "
                        "--record)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, metavar="N",
                   help=f"port of the page (default {DEFAULT_PORT}; 0: any free port, printed)")
    p.add_argument("--host", default=DEFAULT_HOST, metavar="ADDRESS",
                   help=f"address to listen on (default {DEFAULT_HOST}: this machine only; 0.0.0.0 opens the "
                        f"page to the network)")
    p.add_argument("--force", type=float, metavar="F",
                   help="initial horizontal force of the slider [N] (default: half of f_max)")
    p.set_defaults(func=cmd_view)
    return p


def load_items(paths) -> tuple[list, list]:
    """(label, Manifold) and (label, Recording) pairs of the ARTIFACT arguments, labels made unique."""
    from stsopt.cli.simulate import check_distinct
    from stsopt.manifold.manifold import load_manifold
    from stsopt.sim.recording import is_recording, load_recording

    if len(paths) > MAX_ITEMS:
        raise StsoptError(f"{len(paths)} artifacts: expected at most {MAX_ITEMS} on one page")
    check_distinct(paths)
    items = []
    for p in paths:
        if is_recording(p):
            rec = load_recording(p)
            items.append(("recording", rec.label, rec))
        else:
            m = load_manifold(p)
            m.load_robot()  # refuse a model mismatch before the server starts
            items.append(("manifold", m.label, m))
    labels: list[str] = []
    for _, label, _ in items:
        unique, k = label, 1
        while unique in labels:
            k += 1
            unique = f"{label}-{k}"
        labels.append(unique)
    manifolds = [(lab, obj) for (kind, _, obj), lab in zip(items, labels) if kind == "manifold"]
    recordings = [(lab, obj) for (kind, _, obj), lab in zip(items, labels) if kind == "recording"]
    return manifolds, recordings


def cmd_view(args) -> int:
    """Serve the page until Ctrl-C (see `add_view_parser`)."""
    import math
    import signal
    import time

    try:
        import viser  # noqa: F401 - refuse before loading anything
    except ImportError:
        raise StsoptError("stsopt view needs the viser package: pip install viser") from None
    try:
        from pinocchio.visualize import ViserVisualizer  # noqa: F401 - in pin 4.1, not in older releases
    except ImportError as exc:
        raise StsoptError(f"stsopt view needs pinocchio.visualize.ViserVisualizer (pin 4.1 has it; "
                          f"pip install -U pin): {' '.join(str(exc).split())}") from None
    if args.force is not None and not (math.isfinite(args.force) and args.force >= 0):
        raise StsoptError(f"--force {args.force:g}: expected a force >= 0 [N]")
    check_port(args.host, args.port)
    manifolds, recordings = load_items(args.artifacts)
    from stsopt.view.app import Viewer

    check_port(args.host, args.port)  # loading took a while: still free?
    viewer = Viewer(manifolds, recordings, host=args.host, port=args.port, force=args.force)
    if args.port and viewer.port != args.port:  # taken meanwhile: viser moved to the next port
        viewer.close()
        raise StsoptError(f"--port {args.port}: already in use on {args.host}; choose another port, or --port 0")

    def stop(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, signal.default_int_handler)  # also when started in the background
    host = f"[{args.host}]" if ":" in args.host else args.host
    if args.host not in ("127.0.0.1", "localhost", "::1"):
        print(f"[view] listening on {args.host}: the page is open to other machines of the network",
              file=sys.stderr)
    try:  # before the ready line: a Ctrl-C sent as soon as it is read must land in here, not in `main`
        print(f"[view] http://{host}:{viewer.port}/ ({len(manifolds)} manifold(s), {len(recordings)} recording(s); "
              f"Ctrl-C stops it)", flush=True)
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.close()
        signal.signal(signal.SIGTERM, previous)
    print("[view] stopped", file=sys.stderr, flush=True)
    return 0
