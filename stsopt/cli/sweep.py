"""`stsopt sweep`: solve a grid of one or two problem settings (one NLP, one compiled solver, warm starts)."""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

from stsopt.cli.common import EXIT_VERIFY_FAILED, add_problem_args, check_samples, load, log
from stsopt.errors import StsoptError


#: Largest number of grid points of `stsopt sweep`.
MAX_SWEEP_POINTS = 400


def add_sweep_parser(subparsers) -> argparse.ArgumentParser:
    """Add the `sweep` command to the `stsopt` sub-commands."""
    p = subparsers.add_parser(
        "sweep", help="solve a grid of problem values (one NLP, one compiled solver, warm starts)",
        description="Solve every combination of the swept values (--set key=v1,v2,... for one "
                    "or two keys), verify each manifold densely and write sweep.csv and "
                    "sweep.png (heat maps of objective, mean tolerated force and solve time). "
                    "Values of one key are distinct, without empty items (a=1,1 and a=5, are refused); "
                    "at most 400 problems; every value is checked before the first solve.")
    add_problem_args(p)
    p.add_argument("--variant", choices=["functional", "robust"], help="variant to sweep (default: the problem's)")
    p.add_argument("--out", metavar="DIR", required=True,
                   help="output folder (sweep.csv, sweep.png), replaced as a whole when the run succeeds; your "
                        "own files there stay")
    p.add_argument("--compile", dest="compile", action="store_true", default=None,
                   help="compile the NLP functions first and wait (default: the problem's solver.compile, "
                        "\"auto\": solve uncompiled until the background compile is done)")
    p.add_argument("--no-compile", dest="compile", action="store_false", help="never compile")
    p.add_argument("--samples", type=int, default=2001,
                   help="s values of each dense check, 2 to 200001 (default 2001)")
    p.set_defaults(func=cmd_sweep)
    return p


def _grid(sets: list[str]) -> tuple[dict, list[str]]:
    """The swept settings (key -> values) and the fixed `--set` items, in order."""
    from stsopt.report.compare import parse_sweep

    grid: dict = {}
    fixed = []
    for item in sets:
        _, swept = parse_sweep([item])
        if swept is None:
            fixed.append(item)
        elif swept[0] in grid:
            raise StsoptError(f"--set {item!r}: {swept[0]} is already swept")
        else:
            grid[swept[0]] = swept[1]
    if not grid:
        raise StsoptError("stsopt sweep: give at least one swept value list, e.g. --set zmp.delta=0.03,0.04,0.05")
    if len(grid) > 2:
        raise StsoptError(f"stsopt sweep: {len(grid)} swept settings ({', '.join(grid)}); expected one or two")
    count = 1
    for values in grid.values():
        count *= len(values)
    if count > MAX_SWEEP_POINTS:
        raise StsoptError(f"stsopt sweep: {' x '.join(str(len(v)) for v in grid.values())} = {count} problems; "
                          f"expected at most {MAX_SWEEP_POINTS} (each is a solve and a dense check)")
    return grid, fixed


def cmd_sweep(args) -> int:
    """Run `stsopt sweep`: 0 when every point solved and verified, else 1."""
    from stsopt.folders import output_folder
    from stsopt.report.sweep import sweep

    check_samples(args.samples)
    grid, fixed = _grid(args.set)
    problem = load(args.problem, fixed, args.variant)
    if args.compile is not None:
        problem = problem.with_overrides({"solver.compile": args.compile})
    for combination in itertools.product(*grid.values()):  # every point checked before any solve
        problem.with_overrides(dict(zip(grid, combination)))
    count = 1
    for values in grid.values():
        count *= len(values)
    out = Path(args.out)
    with output_folder(out, "sweep", inputs=[args.problem] if args.problem else [],
                       claims=["sweep.csv", "sweep.png"], log=log) as stage:
        log(f"sweep: {count} problems ({' x '.join(f'{len(v)} {k}' for k, v in grid.items())}), "
            f"variant {problem.variant}, compile policy {problem.solver.compile}")
        result = sweep(problem, grid, verify_samples=args.samples, progress=log)
        result.write_csv(stage / "sweep.csv")
        result.plot(stage / "sweep.png")
    ok = sum(p.solution.success and p.verified for p in result.points)
    print(f"{ok}/{len(result.points)} solved and verified; solves {result.solve_wall:.1f} s "
          f"({result.compiled_solves} compiled), dense checks {result.verify_wall:.1f} s; "
          f"table {out / 'sweep.csv'}, figure {out / 'sweep.png'}")
    return 0 if ok == len(result.points) else EXIT_VERIFY_FAILED
