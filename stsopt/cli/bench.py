"""`stsopt bench`: NLP solvers and formulations on named problems, each result checked independently."""

from __future__ import annotations

import argparse
from pathlib import Path

from stsopt.cli.common import DEFAULT_PROBLEM, check_number, load, log
from stsopt.errors import StsoptError


#: Largest `--repeats`: each repeat runs every (problem, solver, setting) again.
MAX_REPEATS = 100
#: Largest `--time-limit` per solve [s] (one hour; the default is 20 s, `stsopt.bench.FULL`).
MAX_TIME_LIMIT = 3600.0


def add_bench_parser(subparsers) -> argparse.ArgumentParser:
    """Add the `bench` command to the `stsopt` sub-commands."""
    p = subparsers.add_parser(
        "bench", help="benchmark NLP solvers and formulations on named problems",
        description="Run every solver on every default problem (at the default accuracy setting unless "
                    "--settings says otherwise), check each result "
                    "independently and write DIR/results.csv (resumable) and DIR/report.md. "
                    "Prints the expected duration first; the default set takes about 20 minutes, --quick "
                    "about a minute.")
    p.add_argument("problem", nargs="?", metavar="PROBLEM",
                   help=f"base problem the named problems modify: a TOML file or a bundled problem name "
                        f"(default: {DEFAULT_PROBLEM}, shipped with stsopt)")
    p.add_argument("--list", action="store_true", help="list the problems, solvers and settings, then exit")
    p.add_argument("--quick", action="store_true",
                   help="a small set that takes about a minute (listed by --list); --problems, --solvers, "
                        "--settings, --repeats and --time-limit given with it override its choices")
    p.add_argument("--problems", nargs="+", metavar="NAME",
                   help="problem names (default: all but talos_robust_tiny)")
    p.add_argument("--solvers", nargs="+", metavar="NAME", help="solver names (default: all)")
    p.add_argument("--settings", nargs="+", metavar="NAME",
                   help="accuracy settings (default: default; all three: low default high)")
    p.add_argument("--repeats", type=int, default=None,
                   help=f"repeats of each run, 1 to {MAX_REPEATS} (default 1)")
    p.add_argument("--time-limit", type=float, default=None,
                   help=f"seconds per solve, at most {MAX_TIME_LIMIT:g}; a run with a warm start solves twice; "
                        f"a solve still running then is stopped and charged the limit (default 20)")
    p.add_argument("--out", metavar="DIR", help="output folder")
    p.set_defaults(func=cmd_bench)
    return p


def cmd_bench(args) -> int:
    """Run `stsopt bench` (or print `--list`); bad names or values raise `StsoptError`."""
    import stsopt.bench as bench
    from stsopt.solver.adapters import SETTINGS, SOLVERS

    if args.list:
        print(bench.list_text())
        return 0
    if args.out is None:
        raise StsoptError("--out DIR is required (or --list)")
    # --quick fills in what was not given explicitly
    quick = bench.QUICK if args.quick else bench.FULL
    repeats = quick["repeats"] if args.repeats is None else args.repeats
    time_limit = quick["time_limit"] if args.time_limit is None else args.time_limit
    check_number("--repeats", repeats, 1, MAX_REPEATS, "an integer")
    check_number("--time-limit", time_limit, 0.0, MAX_TIME_LIMIT, "seconds", lo_open=True)
    problems = bench.select(args.problems or quick["problems"], bench.PROBLEMS, "problems")
    solvers = bench.select(args.solvers or quick["solvers"], SOLVERS, "solvers")
    settings = bench.select(args.settings or quick["settings"], SETTINGS, "settings")
    report = bench.run_bench(load(args.problem), Path(args.out), problems, solvers, settings, repeats=repeats,
                             time_limit=time_limit, progress=log)
    print(f"report: {report}")
    return 0
