"""Read an MCAP log of stsopt back with the libraries' readers: print its topics, draw what it holds.

    .venv/bin/python docs_ext/mcap_readback.py FILE.mcap [--figure docs/img/mcap_readback.png] [--joint NAME]

Uses only `mcap.reader` and `mcap_ros2.decoder` (what any consumer of the file would use), not
stsopt. The figure: a joint commanded and actual, the magnitude of each hand force (frame-invariant),
the CoP and the static ZMP along x in `world`, the base height from `/tf`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def read(path: Path):
    types, series, metadata = {}, {}, {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            types[channel.topic] = schema.name
            series.setdefault(channel.topic, []).append((message.log_time * 1e-9, decoded))
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return types, series, metadata


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file", type=Path)
    parser.add_argument("--figure", type=Path)
    parser.add_argument("--joint", default="leg_left_4_joint")
    args = parser.parse_args()
    types, series, metadata = read(args.file)
    print(f"{args.file.name}: {args.file.stat().st_size / 1e3:.0f} kB")
    print(f"{'topic':<34} {'type':<32} {'messages':>8} {'first [s]':>9} {'last [s]':>9}")
    for topic in sorted(types):
        times = [t for t, _ in series[topic]]
        print(f"{topic:<34} {types[topic]:<32} {len(times):>8} {times[0]:>9.3f} {times[-1]:>9.3f}")
    for name, values in metadata.items():
        print(f"metadata {name}: " + ", ".join(f"{k}={v}" for k, v in values.items()))
    if args.figure is None:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    for topic, style in (("/joint_states", "-"), ("/joint_commands", "--")):
        t = np.array([t for t, _ in series[topic]])
        q = np.array([m.position[list(m.name).index(args.joint)] for _, m in series[topic]])
        axes[0].plot(t, q, style, label=f"{topic} {args.joint}")
    axes[0].set_ylabel("[rad]")
    for topic in sorted(k for k in types if k.startswith("/hand_wrench/")):
        t = np.array([t for t, _ in series[topic]])
        f = np.array([np.linalg.norm([m.wrench.force.x, m.wrench.force.y, m.wrench.force.z]) for _, m in series[topic]])
        axes[1].plot(t, f, label=f"|force| {topic} (frame {series[topic][0][1].header.frame_id})")
    axes[1].set_ylabel("[N]")
    for topic in ("/cop", "/zmp_static"):
        t = np.array([t for t, _ in series[topic]])
        axes[2].plot(t, [m.point.x for _, m in series[topic]], label=f"{topic} x (world)")
    info = metadata.get("stsopt", {})
    if "band_m" in info:
        axes[2].set_title(f"band {json.loads(info['band_m'])} m around the soles' midpoint; foot edges "
                          f"{json.loads(info['foot_edges_m'])} m", fontsize=8)
    axes[2].set_ylabel("[m]")
    t = np.array([t for t, _ in series["/tf"]])
    axes[3].plot(t, [m.transforms[0].transform.translation.z for _, m in series["/tf"]],
                 label="/tf world -> base_link, z")
    axes[3].set_ylabel("[m]")
    axes[3].set_xlabel("log time [s]")
    for ax in axes:
        ax.legend(fontsize=7, loc="best")
        ax.grid(alpha=0.3)
    fig.suptitle(f"{args.file.name} read back with mcap.reader + mcap_ros2.decoder\n{info.get('label', '')}, "
                 f"M = {info.get('peak_N', '?')} N, h = {info.get('rise_time_s', '?')} s, "
                 f"success {info.get('success', '?')}", fontsize=9)
    fig.tight_layout()
    fig.savefig(args.figure, dpi=110)
    print(f"figure: {args.figure}")


if __name__ == "__main__":
    main()
