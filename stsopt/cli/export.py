"""`stsopt export ARTIFACT --out DIR [--prefix NAME] [--cflags FLAGS] [--mcap]`.

`add_export_parser` registers the command (listed in `stsopt.cli.main.COMMANDS`) with
`func=cmd_export`. Exit codes as for the other commands: 0 exported, 2 bad input (corrupt or
unverified artifact, unusable output folder, no compiler, compile failure).
"""

from __future__ import annotations

import argparse
import sys


def add_export_parser(subparsers) -> argparse.ArgumentParser:
    """Add the `export` command to the `stsopt` sub-commands."""
    p = subparsers.add_parser(
        "export", help="compile a verified manifold into a C library (header, shared library, example)",
        description="Generate C code for a verified manifold with CasADi's code generator (q_of_s, "
                    "active_of_s, dq_ds, s_of_f, zmp_static, com, hands), wrap it in a checked C layer "
                    "(s clamped to [0, 1]; NaN or infinite inputs return status 1 and leave the outputs "
                    "untouched), compile it with the system C compiler (gcc or cc) into DIR/lib<prefix>"
                    "manifold.so, and write DIR/README.md and DIR/main.c. Artifacts that do not pass "
                    "`stsopt verify` are refused; nothing is written unless everything succeeded.")
    p.add_argument("artifact", metavar="ARTIFACT", help="manifold artifact (JSON) written by stsopt solve")
    p.add_argument("--out", metavar="DIR", required=True,
                   help="output folder: new, empty, or a previous export, replaced as a whole when the export "
                        "succeeded (the files it wrote, listed in its export.json, go; your own files there stay)")
    p.add_argument("--prefix", metavar="NAME", default="",
                   help="C prefix of every symbol, e.g. --prefix talos gives talos_q_of_s (default: none); a letter, "
                        "then up to 31 letters, digits or single underscores; not casadi... or a C keyword")
    p.add_argument("--cflags", metavar="FLAGS", default=None,
                   help="compiler flags as one string, e.g. --cflags='-O3 -march=native' (default: -O2; "
                        "-fPIC -shared -fvisibility=hidden are always added)")
    p.add_argument("--mcap", action="store_true",
                   help="also write DIR/manifold.mcap: the manifold as a ROS 2 joint trajectory over s "
                        "(sensor_msgs/JointState on /manifold/joint_states, stamped t = s seconds, base TF) for "
                        "ros2 bag play and Foxglove; needs pip install 'stsopt[ros]'")
    p.set_defaults(func=cmd_export)
    return p


def cmd_export(args) -> int:
    """Run `stsopt export`; errors are `StsoptError` (exit code 2)."""
    from stsopt.export.export import export_manifold

    result = export_manifold(args.artifact, args.out, prefix=args.prefix, cflags=args.cflags,
                             progress=lambda msg: print(msg, file=sys.stderr, flush=True), mcap=args.mcap)
    meta = result.metadata
    worst = max(result.self_check.values()) if result.self_check else 0.0
    print(f"{args.artifact}: {meta['robot']} {meta['variant']} manifold exported to {result.out_dir}/")
    print(f"  library  {result.library.name} ({meta['build_command']}, {result.compile_time:.2f} s)")
    print(f"  header   {result.base}.h; functions "
          + ", ".join(f["c_name"] for f in meta["functions"]))
    print(f"  checked  against the toolkit: largest deviation {worst:.2g} "
          f"(tolerance {meta['self_check_tolerance']:g})")
    if args.mcap:
        print(f"  ROS 2    {result.out_dir / 'manifold.mcap'} (joint trajectory over s, for ros2 bag play)")
    print(f"  see {result.out_dir / 'README.md'}; example: {result.out_dir / 'main.c'}")
    return 0
