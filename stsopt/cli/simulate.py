"""`stsopt simulate`: the robustness grid over human force profiles in MuJoCo.

`add_simulate_parser` registers the command (listed in `stsopt.cli.main.COMMANDS`) with
`func=cmd_simulate`.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from stsopt.errors import SimulationError, StsoptError
from stsopt.cli.common import counted

#: the paper's grid (Talos, f_max = 200 N): the default grid of an artifact of that f_max
DEFAULT_GRID = "M=100:200:11,h=1:4:7"
#: the default grid: M from f_max / 2 to f_max of the artifacts in `DEFAULT_M_COUNT` values, h as below
DEFAULT_M_COUNT = 11
DEFAULT_H = (1.0, 4.0, 7)
# names for --help (the lists live in stsopt.sim; kept light so that building the parser imports no MuJoCo)
INTEGRATOR_NAMES = ("implicitfast", "implicit", "euler", "rk4")
# stsopt.sim.settings.ENGINES and ENGINE_TIMESTEPS (a test checks that they are equal)
ENGINE_HELP = {"mujoco": "MuJoCo, 2 ms steps (default)",
               "pybullet": "PyBullet with explicit PD servos, 0.5 ms steps (pip install 'stsopt[pybullet]')"}
ENGINE_TIMESTEPS = {"mujoco": 0.002, "pybullet": 0.0005}
#: the default --controller (equal to stsopt.sim.controllers.DEFAULT_CONTROLLER; a test checks)
DEFAULT_CONTROLLER = "stabilized"
CONTROLLER_HELP = {"paper": "s = f / f_max", "filtered": "s through a 1 Hz low-pass",
                   "cop": "s = f / f_max - 1/m x (CoP - predicted ZMP)",
                   "smoothed": "s tracks a rise-smoothed force through a second-order filter (a falling force at once)",
                   "stabilized": "smoothed, with an ankle stabilizer (100 Hz) on the real CoM and the CoP",
                   "wbc": "a whole-body QP (pink): soles fixed, CoM from the measured force, posture, hands at the grip",
                   "wbc+manifold": "the same QP with q(s) as posture target and the manifold's CoM as CoM target"}
#: `--log` formats
LOG_FORMATS = {"mcap": "DIR/rollout_LABEL.mcap, a ROS 2 log (joint states commanded and actual, hand wrenches, CoP, "
                       "static ZMP, base TF) for Foxglove and ros2 bag play; needs pip install 'stsopt[ros]'",
               "rrd": "DIR/rollout_LABEL.rrd, a Rerun recording with the robot from its URDF (meshes), CoP, static "
                      "ZMP, hand force arrows and plots; needs pip install 'stsopt[rerun]'"}
# the member names of stsopt.sim.ensemble.ENSEMBLES (a test checks that the two are equal)
ENSEMBLE_NAMES = {
    "standard": ("default", "damped", "stiff", "effort", "mass+10", "mass-10", "com+2cm", "friction0.6", "noise1N",
                 "noise3N", "noise5N", "latency50", "latency100", "noise3N+latency50", "asymmetric", "release5x",
                 "jerky", "plateau", "tremor", "vertical"),
    "quick": ("default", "stiff", "mass+10", "friction0.6", "latency100", "asymmetric"),
    "servo": ("default", "damped", "stiff", "effort"),
    "vertical": ("R-0.5", "R-0.25", "R+0", "R+0.25", "R+0.5"),
}
GRID_KEYS = {"M": "peak force [N]", "h": "rise time [s]"}
#: largest value of each grid key: M [N] (twice the paper's largest pull, 10 times a person's usual one), h [s]
GRID_MAX = {"M": 2000.0, "h": 60.0}
#: most cells of a grid (M values x h values); 2000 cells of 3 manifolds take about an hour on 4 CPUs
MAX_CELLS = 2000
#: most rollouts of one command (members x manifolds x cells)
MAX_ROLLOUTS = 20000
#: most worker processes
MAX_JOBS = 256
#: exit code when some rollouts were numerically unstable (like a failed verification)
EXIT_UNSTABLE = 1


def parse_grid(text: str) -> dict[str, np.ndarray]:
    """`M=100:200:11,h=1:4:7` -> `{"M": linspace(100, 200, 11), "h": linspace(1, 4, 7)}`.

    Each part is KEY=START:STOP:COUNT (COUNT values from START to STOP, both
    included) or KEY=VALUE (one value). Both M and h must be given.

    Raises:
        StsoptError: naming the offending part and what was expected.
    """
    hint = f"expected KEY=START:STOP:COUNT or KEY=VALUE for KEY in M, h, e.g. --grid {DEFAULT_GRID}"
    out: dict[str, np.ndarray] = {}
    for part in [p.strip() for p in str(text).split(",")]:
        if not part:
            raise StsoptError(f"--grid {text!r}: empty part; {hint}")
        key, sep, spec = part.partition("=")
        key = key.strip()
        if not sep:
            raise StsoptError(f"--grid {text!r}: part {part!r} has no '='; {hint}")
        if key not in GRID_KEYS:
            raise StsoptError(f"--grid {text!r}: unknown key {key!r}; {hint}")
        if key in out:
            raise StsoptError(f"--grid {text!r}: {key} is given twice")
        fields = spec.split(":")
        try:
            numbers = [float(f) for f in fields[:2]]
        except ValueError:
            raise StsoptError(f"--grid {text!r}: {part!r} is not numeric; {hint}") from None
        if not all(math.isfinite(v) and 0 < v <= GRID_MAX[key] for v in numbers):
            raise StsoptError(f"--grid {text!r}: {key} ({GRID_KEYS[key]}) values must be finite and in "
                              f"(0, {GRID_MAX[key]:g}]")
        if len(fields) == 1:
            values = np.array(numbers)
        elif len(fields) == 3:
            try:
                count = int(fields[2])
            except ValueError:
                raise StsoptError(f"--grid {text!r}: COUNT {fields[2]!r} of {key} is not an integer") from None
            if count < 1:
                raise StsoptError(f"--grid {text!r}: COUNT of {key} is {count}; expected an integer >= 1")
            if count > 1000:
                raise StsoptError(f"--grid {text!r}: COUNT of {key} is {count}; expected at most 1000")
            start, stop = numbers
            if count > 1 and stop < start:
                raise StsoptError(f"--grid {text!r}: {key} goes from {start:g} down to {stop:g}; "
                                  f"expected START <= STOP")
            if count == 1 and start != stop:
                raise StsoptError(f"--grid {text!r}: {key} has COUNT 1 but START != STOP; give {key}=VALUE")
            values = np.linspace(start, stop, count)
        else:
            raise StsoptError(f"--grid {text!r}: {part!r} has {len(fields)} ':'-separated fields; {hint}")
        out[key] = values
    missing = [k for k in GRID_KEYS if k not in out]
    if missing:
        raise StsoptError(f"--grid {text!r}: {', '.join(missing)} is missing; {hint}")
    cells = len(out["M"]) * len(out["h"])
    if cells > MAX_CELLS:
        raise StsoptError(f"--grid {text!r}: {len(out['M'])} x {len(out['h'])} = {cells} cells; expected at most "
                          f"{MAX_CELLS} (a larger grid takes hours)")
    return out


def default_grid(f_max: dict[str, float]) -> tuple[dict[str, np.ndarray], str]:
    """The grid when --grid is not given, for the artifacts' f_max (artifact -> f_max [N]).

    M takes `DEFAULT_M_COUNT` values from f_max / 2 to f_max (100:200 for Talos's 200 N: the paper's
    grid), h = 1:4:7 s. Returns the grid (as `parse_grid`) and its --grid text.

    Raises:
        StsoptError: the artifacts have different f_max (one default cannot fit them all: give --grid),
            or an f_max is above the largest M of a grid.
    """
    values = sorted(set(f_max.values()))
    start, stop, count = DEFAULT_H
    h = f"h={start:g}:{stop:g}:{count}"
    if len(values) > 1:
        given = ", ".join(f"{path} {value:g} N" for path, value in f_max.items())
        low, high = values[0], values[-1]
        raise StsoptError(f"no --grid and the artifacts have different f_max ({given}): the default grid (M from "
                          f"f_max / 2 to f_max) fits only one of them; give --grid, e.g. --grid "
                          f"M={low / 2:g}:{high:g}:{DEFAULT_M_COUNT},{h}")
    top = values[0]
    if not (math.isfinite(top) and 0 < top <= GRID_MAX["M"]):
        path = next(iter(f_max))
        raise StsoptError(f"{path}: f_max = {top:g} N is outside (0, {GRID_MAX['M']:g}] N, the range of the "
                          f"grid's M; give --grid")
    grid = {"M": np.linspace(top / 2, top, DEFAULT_M_COUNT), "h": np.linspace(start, stop, count)}
    return grid, f"M={top / 2:g}:{top:g}:{DEFAULT_M_COUNT},{h}"


def parse_cell(text: str, grid: dict[str, np.ndarray] | None = None) -> tuple[float, float]:
    """`150,2.5` -> (150.0, 2.5): M [N] and h [s] of the time-series cell.

    With `grid` (from `parse_grid`) the cell must lie within the grid's range of M and h.
    """
    parts = str(text).split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        peak, rise = float(parts[0]), float(parts[1])
    except ValueError:
        raise StsoptError(f"--cell {text!r}: expected M,h (peak force [N], rise time [s]), e.g. --cell 150,2.5") from None
    if not (math.isfinite(peak) and peak >= 0 and math.isfinite(rise) and rise > 0):
        raise StsoptError(f"--cell {text!r}: expected M >= 0 [N] and h > 0 [s]")
    if grid is not None:
        (m_lo, m_hi), (h_lo, h_hi) = ((float(np.min(grid[k])), float(np.max(grid[k]))) for k in ("M", "h"))
        if not (m_lo <= peak <= m_hi and h_lo <= rise <= h_hi):
            raise StsoptError(f"--cell {text!r}: outside the grid; expected M in [{m_lo:g}, {m_hi:g}] N and "
                              f"h in [{h_lo:g}, {h_hi:g}] s")
    return peak, rise


def check_distinct(paths) -> None:
    """Refuse an artifact (file or export folder) given twice: it would be simulated twice under two labels."""
    seen: list[tuple[str, Path]] = []
    for p in paths:
        path = Path(p)
        for given, other in seen:
            try:
                same = path.exists() and other.exists() and path.samefile(other)
            except OSError:
                same = False
            if same or path.resolve() == other.resolve():
                raise StsoptError(f"ARTIFACT {p}: given twice (also as {given}); each artifact is simulated once, "
                                  f"give it once")
        seen.append((str(p), path))


def _labels(manifolds, paths) -> list[str]:
    """The variant; `variant:stem` for a variant given more than once; `variant:stem-2`... if stems repeat too."""
    base = [m.variant for m in manifolds]
    labels = [f"{b}:{Path(p).stem or Path(p).name}" if base.count(b) > 1 else b for b, p in zip(base, paths)]
    out: list[str] = []
    for label in labels:
        unique, k = label, 1
        while unique in out:
            k += 1
            unique = f"{label}-{k}"
        out.append(unique)
    return out


def add_simulate_parser(subparsers) -> argparse.ArgumentParser:
    """Add the `simulate` command to the `stsopt` sub-commands."""
    p = subparsers.add_parser(
        "simulate", help="physics check in MuJoCo (or PyBullet): success grid over human force profiles",
        description="Simulate each manifold (and, as the reference, the robot frozen at its default "
                    "posture) in MuJoCo (--engine pybullet: in PyBullet) under human pulls f(t) = M sin(pi t / 2h), 0 <= t <= 2h, for every "
                    "(M, h) of the grid; write DIR/results.csv, DIR/grid.png (success per cell, one panel "
                    "per manifold), DIR/timeseries.png for one cell and DIR/summary.md. Exit code 1 if a rollout "
                    "was numerically unstable (NaN/inf state, runaway speed, MuJoCo's warning; marked in "
                    "results.csv).")
    p.add_argument("artifacts", nargs="+", metavar="ARTIFACT",
                   help="manifold artifacts (JSON), or export folders (stsopt export): then the controller "
                        "calls the compiled C function active_of_s")
    p.add_argument("--out", metavar="DIR", required=True,
                   help="output folder (created if needed), replaced as a whole when the run succeeds: your own "
                        "files there stay, a file of yours named like one simulate writes is refused")
    p.add_argument("--grid", default=None, metavar="SPEC",
                   help="M [N] and h [s] values as KEY=START:STOP:COUNT or KEY=VALUE (default: M from f_max / 2 to "
                        f"f_max of the artifacts in {DEFAULT_M_COUNT} values, h={DEFAULT_H[0]:g}:{DEFAULT_H[1]:g}:"
                        f"{DEFAULT_H[2]}, i.e. {DEFAULT_GRID} for Talos's 200 N; artifacts of different f_max need "
                        "--grid)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, metavar="N",
                   help="worker processes (default: the number of CPUs; results do not depend on it)")
    p.add_argument("--cell", metavar="M,h", help="cell of the time-series figure (default: the grid's middle cell)")
    p.add_argument("--render", action="store_true",
                   help="also render a frame strip of the first manifold at --cell (MuJoCo offscreen, MUJOCO_GL=egl)")
    p.add_argument("--record", action="store_true",
                   help="also save each manifold's rollout at --cell as DIR/rollout_LABEL.json (base pose and joint "
                        "trajectories, hand forces fx and fz, s, CoP): stsopt view replays it")
    p.add_argument("--video", action="store_true",
                   help="also write each manifold's rollout at --cell as DIR/rollout_LABEL.mp4 (MuJoCo offscreen, "
                        "MUJOCO_GL=egl; 25 fps, 640x480; hand force arrows, CoP and band, caption with t, f, s, margin)")
    p.add_argument("--log", choices=list(LOG_FORMATS), metavar="FORMAT", action="append", default=[],
                   help="also log each manifold's rollout at --cell for the tools of the field (repeatable): "
                        + "; ".join(f"{k}: {v}" for k, v in LOG_FORMATS.items()))
    p.add_argument("--no-frozen", action="store_true", help="leave out the frozen default-posture reference")
    p.add_argument("--settle", type=float, default=2.0, metavar="S",
                   help="time after the force returns to zero [s] (default 2)")
    p.add_argument("--rate", type=float, default=20.0, metavar="HZ", help="controller rate [Hz] (default 20)")
    p.add_argument("--vertical-ratio", type=float, default=0.0, metavar="R",
                   help="vertical force fz = R * fx, positive up (default 0; pushing down: negative)")
    p.add_argument("--noise", type=float, default=0.0, metavar="N",
                   help="std of the measured-force noise [N] (default 0)")
    p.add_argument("--seed", type=int, default=0, help="seed of the force noise (default 0)")
    p.add_argument("--gains", "--servo", dest="gains", action="append", default=[], metavar="CLASS=KP/KV,...",
                   help="servo gains per joint class (leg, torso, arm, other; legs = leg and torso), e.g. "
                        "--gains leg=20000/400,torso=20000/400,arm=500/10 (repeatable); the classes not named keep the "
                        "robot's: the problem's sim.gains, else scaled from its mass and CoM height (Talos: leg and "
                        "torso 5000/100, arm 500/10, other 100/2)")
    p.add_argument("--engine", default="mujoco", choices=list(ENGINE_HELP), metavar="NAME",
                   help="physics engine: " + "; ".join(f"{k}: {v}" for k, v in ENGINE_HELP.items())
                        + " (docs/simulation.md, 'A second engine')")
    p.add_argument("--timestep", type=float, default=None, metavar="S",
                   help="physics step [s] (default: the engine's, " + ", ".join(
                       f"{k} {v:g}" for k, v in ENGINE_TIMESTEPS.items()) + ")")
    p.add_argument("--integrator", default="implicitfast", choices=list(INTEGRATOR_NAMES),
                   help="MuJoCo integrator (default implicitfast)")
    p.add_argument("--controller", default=DEFAULT_CONTROLLER, choices=list(CONTROLLER_HELP), metavar="NAME",
                   help="online controller: " + "; ".join(f"{k}: {v}" for k, v in CONTROLLER_HELP.items())
                        + f" (default {DEFAULT_CONTROLLER})")
    p.add_argument("--wbc", action="append", default=[], metavar="KEY=VALUE,...",
                   help="settings of the wbc and wbc+manifold controllers (stsopt.sim.settings.WbcSettings): rate "
                        "[Hz] (default 100), com_cost (10), com_gain (0.02), posture_cost (0.1), posture_gain (0.02), "
                        "hand_cost (1), hand_orientation_cost (0), damping, solver (daqp); e.g. "
                        "--wbc rate=200,com_gain=0.025 (repeatable)")
    p.add_argument("--ensemble", metavar="NAME|FILE",
                   help="run the grid for every member of an ensemble: " + ", ".join(
                       f"{k} ({len(v)} members)" for k, v in ENSEMBLE_NAMES.items())
                        + ", one member's name, or a TOML file of [[member]] tables (docs/simulation.md); "
                          "writes DIR/ensemble.csv, ensemble.md, ensemble.png and results.csv with a member column")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the rollouts on a Dask distributed cluster at ADDRESS (e.g. tcp://127.0.0.1:8786; "
                        "needs pip install 'stsopt[dask]') instead of --jobs local processes; same results")
    p.set_defaults(func=cmd_simulate)
    return p


def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def cmd_simulate(args) -> int:
    """Run the grid and write the results (see `add_simulate_parser`)."""
    from stsopt.folders import output_folder, repair_output_folder
    from stsopt.manifold.manifold import load_manifold
    from stsopt.sim import (
        SimSettings,
        exported_posture,
        frozen_default,
        parse_gains,
    )
    from stsopt.sim.adapt import fit_text
    from stsopt.sim.reference import check_flat_soles
    from stsopt.sim.engine import engine_model_for
    from stsopt.sim.settings import OPEN_BELOW, RANGES, range_text

    grid = parse_grid(args.grid) if args.grid is not None else None  # None: from the artifacts' f_max
    if args.jobs is None or not 1 <= args.jobs <= MAX_JOBS:
        raise StsoptError(f"--jobs {args.jobs}: expected an integer in [1, {MAX_JOBS}]")
    if args.cell:
        parse_cell(args.cell, grid)  # its form now; inside the default grid once the artifacts are read
    if args.timestep is None:
        args.timestep = ENGINE_TIMESTEPS[args.engine]
    for flag, key in (("--settle", "settle"), ("--rate", "control_rate"), ("--noise", "noise_std"),
                      ("--vertical-ratio", "vertical_ratio"), ("--seed", "seed"), ("--timestep", "timestep")):
        value = getattr(args, flag[2:].replace("-", "_"))
        lo, hi, _ = RANGES[key]
        if not (math.isfinite(value) and lo <= value <= hi) or (key in OPEN_BELOW and value == lo):
            raise StsoptError(f"{flag} {value:g}: expected {range_text(key)}")
    settings = SimSettings(settle=args.settle, control_rate=args.rate, vertical_ratio=args.vertical_ratio,
                           noise_std=args.noise, seed=args.seed, gains=parse_gains(args.gains),
                           timestep=args.timestep, integrator=args.integrator, engine=args.engine)
    if args.wbc and not args.controller.startswith("wbc"):
        raise StsoptError(f"--wbc {','.join(args.wbc)}: sets the wbc and wbc+manifold controllers; expected "
                          f"--controller wbc or wbc+manifold (not {args.controller})")
    if args.controller.startswith("wbc"):
        from stsopt.sim.settings import parse_wbc
        from stsopt.sim.wbc import check_wbc

        settings = replace(settings, wbc=parse_wbc(args.wbc)) if args.wbc else settings
        check_wbc(settings.wbc)  # the library and its QP solver installed: refuse before any work
    members = None
    if args.engine != "mujoco" and args.ensemble:
        raise StsoptError(f"--ensemble runs in MuJoCo only (its members change MuJoCo's step, integrator and "
                          f"masses); not with --engine {args.engine}")
    if args.engine != "mujoco" and args.integrator != "implicitfast":
        raise StsoptError(f"--integrator {args.integrator}: MuJoCo's integrator; --engine {args.engine} "
                          f"integrates with its own")
    if args.ensemble and (args.record or args.video or args.log):
        raise StsoptError("--record, --video and --log save the time-series cell of a grid; not with --ensemble")
    if "mcap" in args.log:
        from stsopt.export.ros2 import mcap_unavailable

        if mcap_unavailable():
            raise StsoptError(f"--log mcap: {mcap_unavailable()}")
    if "rrd" in args.log:
        from stsopt.sim.rerun_log import rerun_unavailable

        if rerun_unavailable():
            raise StsoptError(f"--log rrd: {rerun_unavailable()}")
    if args.video:
        from stsopt.view.video import video_unavailable

        if video_unavailable():
            raise StsoptError(f"--video: {video_unavailable()}")
    if args.ensemble:
        from stsopt.sim.ensemble import load_ensemble

        members = load_ensemble(args.ensemble)
    if args.scheduler:
        try:
            import distributed  # noqa: F401 - refuse before any work
        except ImportError:
            raise StsoptError("--scheduler needs the Dask distributed package: pip install 'stsopt[dask]'") from None
    check_distinct(args.artifacts)
    manifolds, exports = [], []
    for p in args.artifacts:
        repair_output_folder(p, _progress)  # an export whose re-export was killed in its switch: whole again
        if Path(p).is_dir():  # an export folder: simulate its compiled C functions
            manifold = load_manifold(Path(p) / "manifold.json")
            exported_posture(p, manifold)  # refuse a broken export before any work
            exports.append(str(p))
        else:
            manifold = load_manifold(p)
            exports.append(None)
        manifolds.append(manifold)
    if grid is None:
        grid, spec = default_grid({str(p): m.f_max for p, m in zip(args.artifacts, manifolds)})
        _progress(f"[simulate] grid {spec} (the default for f_max = {manifolds[0].f_max:g} N; --grid sets another)")
    cell = parse_cell(args.cell, grid) if args.cell else None
    labels = _labels(manifolds, args.artifacts)
    artifacts = {label: str(p) for label, p in zip(labels, args.artifacts)}
    variants = {label: m.variant for label, m in zip(labels, manifolds)}
    if not args.no_frozen:
        robots = {}
        for m in manifolds:
            robots.setdefault(m.robot, m)
        for name, m in robots.items():
            label = "frozen" if len(robots) == 1 else f"frozen:{name}"
            manifolds.append(frozen_default(m))
            exports.append(None)
            labels.append(label)
            variants[label] = "frozen"
            artifacts[label] = ""
    total = len(members or [None]) * len(manifolds) * len(grid["M"]) * len(grid["h"])
    if total > MAX_ROLLOUTS:
        raise StsoptError(f"{total} rollouts ({len(members or [None])} member(s) x {len(manifolds)} manifold(s) x "
                          f"{len(grid['M']) * len(grid['h'])} cells); expected at most {MAX_ROLLOUTS} (more take "
                          f"hours): use a smaller --grid, --ensemble or --no-frozen")
    fits = {}
    for m in {m.robot: m for m in manifolds}.values():  # a robot MuJoCo cannot simulate: refuse before any work
        check_flat_soles(m)
        engine_model_for(m, settings)
        fits[m.robot] = fit_text(m, settings)
        _progress(f"[simulate] {m.robot}: {fits[m.robot]}")
        check_stands_at_rest(m, settings)
    args.robot_fits = fits  # summary.md names each robot's sole boxes and gains

    if members is not None:
        claims = ["results.csv", "ensemble.csv", "ensemble.md", "ensemble.png", "summary.md"]
    else:
        claims = ["results.csv", "grid.png", "timeseries.png", "summary.md", *(["frames.png"] if args.render else [])]
    # the whole folder is staged and switched in at the end: complete or left as it was (stsopt.folders)
    with output_folder(args.out, "simulate", inputs=args.artifacts, claims=claims, log=_progress) as out:
        if members is not None:
            finish = _run_ensemble(args, members, manifolds, exports, labels, variants, artifacts, grid, settings,
                                   out)
        else:
            finish = _run_single(args, manifolds, exports, labels, variants, artifacts, grid, settings, cell, out)
    return finish()  # the table is printed once the folder is in place


def _run_single(args, manifolds, exports, labels, variants, artifacts, grid, settings, cell, out):
    """The grid (no ensemble): results.csv, grid.png, timeseries.png, summary.md into the staging folder
    `out`; returns what prints the table and gives the exit code."""
    from dataclasses import replace

    from stsopt.files import write_atomic
    from stsopt.sim import exported_posture, rollout, run_grid
    from stsopt.sim.adapt import sole_box
    from stsopt.sim.report import (
        grid_figure,
        render_strip,
        summary_markdown,
        timeseries_figure,
        write_results_csv,
    )

    total = len(manifolds) * len(grid["M"]) * len(grid["h"])
    where = f"the Dask cluster at {args.scheduler}" if args.scheduler else counted(min(args.jobs, total), "process", "processes")
    _progress(f"[simulate] {len(manifolds)} manifold(s) x {len(grid['M'])} M x {len(grid['h'])} h = {total} "
              f"{'rollout' if total == 1 else 'rollouts'} on {where}")
    result = run_grid(manifolds, grid["M"], grid["h"], settings, jobs=args.jobs, labels=labels, progress=True,
                      exports=exports, controller=args.controller, scheduler=args.scheduler)
    files = [write_results_csv(result, out / "results.csv", variants, artifacts).name,
             grid_figure(result, out / "grid.png").name]

    if cell is None:
        cell = (float(grid["M"][len(grid["M"]) // 2]), float(grid["h"][len(grid["h"]) // 2]))
    _progress(f"[simulate] time series at M = {cell[0]:g} N, h = {cell[1]:g} s")
    series_settings = replace(settings, after_failure=1.0)
    items = [(m, rollout(m, cell[0], cell[1], series_settings, record=True, label=label,
                         posture=exported_posture(e, m) if e else None, controller=args.controller))
             for m, label, e in zip(manifolds, labels, exports)]
    box = sole_box(manifolds[0].payload.get("problem", {}), settings)
    edges = (box.back, box.front)
    files.append(timeseries_figure(items, out / "timeseries.png", foot_edges=tuple(edges)).name)
    if args.record or args.video or args.log:
        files += _save_rollouts(args, items, out, series_settings, tuple(edges))
    if args.render:
        path, reason = render_strip(items[0][0], items[0][1], out / "frames.png", series_settings)
        if path is None:
            _progress(f"[simulate] --render skipped: {reason}")
        else:
            files.append(path.name)
    write_atomic(out / "summary.md", summary_markdown(result, settings, artifacts, files + ["summary.md"],
                                                      getattr(args, "command_line", ""), args.controller,
                                                      robots=getattr(args, "robot_fits", None)))
    files.append("summary.md")

    counts, upright, unstable = result.counts(), result.upright_counts(), result.unstable_counts()
    cells = len(grid["M"]) * len(grid["h"])
    width = max(len(label) for label in labels)

    def finish() -> int:
        print(f"{'manifold':<{width}}  success  did not fall  unstable")
        for label in labels:
            print(f"{label:<{width}}  {counts[label]:>3}/{cells:<3}  {upright[label]:>3}/{cells:<8}  "
                  f"{unstable[label]:>3}/{cells}")
        print(f"\n{counted(total, 'rollout')} in {result.wall_time:.1f} s on {where}; "
              f"results in {args.out}/ ({', '.join(files)})")
        for line in falls_at_rest(result, settings):
            print(line, file=sys.stderr)
        return _unstable_exit(sum(unstable.values()), total, settings)
    return finish


#: how long the default posture must stand with no force before any rollout runs [s]
REST_CHECK = 5.0


def check_stands_at_rest(manifold, settings) -> None:
    """Refuse, before any rollout, a robot whose default posture falls in the simulation within
    `REST_CHECK` seconds with no force (one rollout of the frozen default posture at M = 0; a CoP that
    only touches a sole's edge is not a fall).

    Raises:
        SimulationError: naming the robot, what failed and when, and its sole boxes and servo gains.
    """
    from stsopt.sim import frozen_default, rollout

    rest = rollout(frozen_default(manifold), 0.0, 0.5 * REST_CHECK, replace(settings, settle=0.0), record=False,
                   label="rest", controller="paper")  # the servos alone
    if not rest.fell or rest.unstable:  # a CoP touching an edge is not a fall (Romeo's default posture does);
        return                          # numerically unstable settings get their own line after the grid
    from stsopt.sim.adapt import fit_text

    raise SimulationError(
        f"robot {manifold.robot!r}: its default posture falls in the simulation with no force "
        f"({rest.failure_reason} at t = {rest.failure_time:.2f} s of {REST_CHECK:g} s), so no pull can be judged "
        f"({fit_text(manifold, settings)}; zmp.foot_edges, zmp.foot_width and sim.gains of the problem set them, "
        f"docs/simulation.md)")


def falls_at_rest(result, settings) -> list[str]:
    """One line per manifold whose every rollout failed at the force onset (t <= one control period):
    the robot does not stand in this simulation before anyone pulls, and the grid says nothing about pulls."""
    lines = []
    for label, rollouts in result.results.items():
        first = [r for r in rollouts if not r.success and not getattr(r, "unstable", False)
                 and r.failure_time <= 1.0 / settings.control_rate]  # unstable ones have their own line
        if rollouts and len(first) == len(rollouts):
            lines.append(f"stsopt: note: {label}: every rollout failed at the force onset ({first[0].failure_reason} "
                         f"at t = {first[0].failure_time:.3f} s), before any pull: the robot does not stand at q(0) "
                         f"in this simulation (its sole boxes and servo gains: the [simulate] line of its robot; "
                         f"docs/simulation.md)")
    return lines


def file_label(label: str) -> str:
    """A label as part of a file name: letters, digits, '-', '_' and '.'; anything else becomes '-'."""
    return "".join(c if c.isalnum() or c in "-_." else "-" for c in label) or "manifold"


def _save_rollouts(args, items, out, settings, foot_edges) -> list[str]:
    """`--record`, `--video` and `--log mcap|rrd`: DIR/rollout_LABEL.json, .mp4, .mcap and .rrd of each
    (manifold, rollout) of `items`."""
    from stsopt.sim import sim_model_for
    from stsopt.sim.engine import engine_model_for
    from stsopt.sim.recording import save_recording

    files, stems = [], set()
    for manifold, result in items:
        stem, k = f"rollout_{file_label(result.label)}", 1
        while stem in stems:  # two labels that differ only in characters a file name cannot hold
            k += 1
            stem = f"rollout_{file_label(result.label)}-{k}"
        stems.add(stem)
        if args.record:
            files.append(save_recording(out / f"{stem}.json", manifold, result, engine_model_for(manifold, settings),
                                        foot_edges).name)
        # the logs place hands and soles with MuJoCo's kinematics of the recorded Pinocchio configuration,
        # whichever engine ran the rollout
        scene = sim_model_for(manifold, settings) if args.log else None
        if "mcap" in args.log:
            from stsopt.sim.ros_log import save_rollout_log

            files.append(save_rollout_log(out / f"{stem}.mcap", manifold, result, scene, foot_edges).name)
        if "rrd" in args.log:
            from stsopt.sim.rerun_log import save_rollout_rrd

            files.append(save_rollout_rrd(out / f"{stem}.rrd", manifold, result, scene).name)
        if args.video:
            from stsopt.view.video import rollout_video

            path, reason, stats = rollout_video(manifold, result, out / f"{stem}.mp4", settings, foot_edges)
            if path is None:
                _progress(f"[simulate] --video skipped: {reason}")
                break
            _progress(f"[simulate] {path.name}: {stats.frames} frames, rendered in {stats.render_time:.1f} s, "
                      f"encoded in {stats.encode_time:.1f} s")
            files.append(path.name)
    return files


def _unstable_exit(unstable: int, total: int, settings) -> int:
    """0, or `EXIT_UNSTABLE` with one line on stderr when some rollouts were numerically unstable."""
    if not unstable:
        return 0
    print(f"stsopt: unstable: {unstable} of {total} rollouts were numerically unstable (NaN/inf state, a speed "
          f"above 100 rad/s or m/s, or MuJoCo's instability warning at timestep {settings.timestep:g} s, {settings.integrator}); they are "
          f"marked unstable in results.csv: use a smaller --timestep or lower --gains", file=sys.stderr)
    return EXIT_UNSTABLE


def _run_ensemble(args, members, manifolds, exports, labels, variants, artifacts, grid, settings, out):
    """`--ensemble`: every member x manifold x cell; ensemble.csv/.md/.png, results.csv, summary.md into the
    staging folder `out`; returns what prints the table and gives the exit code."""
    from stsopt.files import write_atomic
    from stsopt.sim.ensemble import run_ensemble
    from stsopt.sim.report import (
        ensemble_figure,
        ensemble_markdown,
        ensemble_results_csv,
        ensemble_table_csv,
        summary_markdown,
    )

    cells = len(grid["M"]) * len(grid["h"])
    total = len(members) * len(manifolds) * cells
    _progress(f"[simulate] ensemble of {len(members)} member(s) x {len(manifolds)} manifold(s) x {cells} cells = "
              f"{counted(total, 'rollout')} on {counted(min(args.jobs, total), 'process', 'processes')}")
    result = run_ensemble(manifolds, grid["M"], grid["h"], members, settings, jobs=args.jobs, labels=labels,
                          progress=True, exports=exports, controller=args.controller, scheduler=args.scheduler)
    write_atomic(out / "results.csv", ensemble_results_csv(result, variants, artifacts))
    write_atomic(out / "ensemble.csv", ensemble_table_csv(result))
    compare = ("conditional", "functional") if {"conditional", "functional"} <= set(labels) else None
    table = ensemble_markdown(result, compare)
    write_atomic(out / "ensemble.md", table)
    files = ["results.csv", "ensemble.csv", "ensemble.md", ensemble_figure(result, out / "ensemble.png").name,
             "summary.md"]
    first = result.grids[members[0].name]
    summary = summary_markdown(first, settings, artifacts, files, getattr(args, "command_line", ""), args.controller,
                               robots=getattr(args, "robot_fits", None))
    head, _, rest = summary.partition("| manifold |")
    summary = (head + f"Ensemble `{args.ensemble}`: {len(members)} members, {total} rollouts, wall time "
               f"{result.wall_time:.1f} s on {counted(min(args.jobs, total), 'process', 'processes')} (the settings below are the base; each member "
               f"changes the fields named in ensemble.csv).\n\n" + table + "\nFirst member:\n\n| manifold |" + rest)
    write_atomic(out / "summary.md", summary)
    where = f"the Dask cluster at {args.scheduler}" if args.scheduler else counted(min(args.jobs, total), "process", "processes")
    unstable = sum(sum(grid.unstable_counts().values()) for grid in result.grids.values())

    def finish() -> int:
        print(table)
        print(f"{counted(total, 'rollout')} in {result.wall_time:.1f} s on {where}; results in {args.out}/ "
              f"({', '.join(files)})")
        return _unstable_exit(unstable, total, settings)
    return finish
