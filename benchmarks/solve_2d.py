"""The 2-D robust solve with never-seen values: today's cold solve against the routes of issue 24.

    .venv/bin/python benchmarks/solve_2d.py [--variant robust] [--values 0.0471,0.0487,0.0513,0.0529]
                                            [--formulations]

Builds `talos_sts_2d` (compiled: `solver.compile = true`, compiled once per structure before timing),
solves it once at the shipped zmp.delta, then for each never-seen value of zmp.delta solves it by
every route, interleaved, through `stsopt.solve`:

- `cold`: `solver.coarse_start = false`, the solve before issue 24 (the baseline of every ratio);
- `coarse start`: the default (`stsopt.solver.coarse`): the coarse NLP first, then the full one from it;
- `warm`: `warm_start=` the solution at the shipped value (what the solution memory gives when it
  holds a neighbour);
- with `--formulations`, two other NLP structures of the same problem (each compiled first):
  `5 s_v columns` (`sampling.vertical_constraint_samples = 5`: fewer samples) and `rows lift` (the
  coordinates lifted along s_h, per row of samples, instead of per s_v column).

Every manifold is verified on 201 x 41 points (`stsopt.verify`, numeric Pinocchio). Prints per
value and route the wall time, iterations, the objective against the cold one and the verification,
then the medians as ratios to `cold`, and the time split of each route from IPOPT's timing
statistics (NLP function evaluations, the primal-dual linear system, the rest). Times are wall-clock
on this machine: compare ratios within one run.
"""

from __future__ import annotations

import argparse
import functools
import os
import re
import statistics
import tempfile
import time
from unittest import mock

import numpy as np

import stsopt
from stsopt.manifold.basis import grid_points
from stsopt.nlp import samples

#: IPOPT timers (wall seconds) read from its timing statistics.
TIMERS = {"total": "OverallAlgorithm", "linear algebra": "PDSystemSolverTotal", "functions": "Function Evaluations"}


def ipopt_timers(path: str) -> dict[str, float]:
    """The wall times of `TIMERS`, summed over every IPOPT run that appended to `path`."""
    text = open(path).read() if os.path.exists(path) else ""
    out = {}
    for key, name in TIMERS.items():
        out[key] = sum(float(v) for v in re.findall(rf"^ ?{re.escape(name)}\.*:.*?wall:\s*([0-9.]+)\)", text, re.M))
    return out


def timed(nlp, folder: str, **kwargs):
    """`stsopt.solve` with IPOPT's timing statistics in a new file of `folder`: (solution, wall [s], timers)."""
    log = os.path.join(folder, f"ipopt_{len(os.listdir(folder))}.txt")
    options = {"ipopt.print_timing_statistics": "yes", "ipopt.output_file": log, "ipopt.file_print_level": 3,
               "ipopt.file_append": "yes"}
    t0 = time.perf_counter()
    solution = stsopt.solve(nlp, options=options, **kwargs)
    return solution, time.perf_counter() - t0, ipopt_timers(log)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", default="robust")
    parser.add_argument("--values", default="0.0471,0.0487,0.0513,0.0529", help="zmp.delta values [m]")
    parser.add_argument("--formulations", action="store_true", help="also the 5-column and rows-lift NLPs")
    args = parser.parse_args()
    base = stsopt.load_problem("talos_sts_2d").with_overrides({"variant": args.variant, "solver.compile": True})
    t0 = time.perf_counter()
    nlp = stsopt.build(base)
    shipped = stsopt.solve(nlp)  # compiles both structures (the full and the coarse NLP)
    stsopt.solve(nlp.with_values({"solver.coarse_start": False}))
    others = {}
    if args.formulations:
        five = base.with_overrides({"sampling.vertical_constraint_samples": 5, "solver.coarse_start": False})
        others["5 s_v columns"] = stsopt.build(five)
        by_rows = functools.partial(samples.lift_tensor, along=0)  # the other staging of the lift
        with mock.patch.object(samples, "lift_tensor", by_rows):
            others["rows lift"] = stsopt.build(base.with_overrides({"solver.coarse_start": False}))
        for other in others.values():
            stsopt.solve(other)
    print(f"talos_sts_2d [{args.variant}]: built and compiled in {time.perf_counter() - t0:.1f} s; "
          f"{nlp.x.numel()} variables, {nlp.g.numel()} rows; shipped value: {shipped.iterations} iterations, "
          f"objective {shipped.objective:.7g}")
    log = tempfile.mkdtemp(prefix="solve_2d_")  # one IPOPT output file per solve
    results: dict[str, list] = {}
    grid_basis = nlp.basis(grid_points(201, 41))
    for delta in (float(v) for v in args.values.split(",")):
        values = {"zmp.delta": delta}
        runs = {"cold": lambda: timed(nlp.with_values({**values, "solver.coarse_start": False}), log),
                "coarse start": lambda: timed(nlp.with_values(values), log),
                "warm": lambda: timed(nlp.with_values(values), log, warm_start=shipped)}
        runs.update({name: (lambda o=other: timed(o.with_values(values), log)) for name, other in others.items()})
        cold_objective = cold_weights = None
        for name, run in runs.items():
            solution, wall, timers = run()
            target = others.get(name, nlp).with_values(values)
            report = stsopt.verify(stsopt.Manifold.from_solution(target, solution))
            if name == "cold":
                cold_objective, cold_weights = solution.objective, solution.weights
            # how far the manifold moved from the cold one: max |q - q_cold| over the verification grid [rad]
            moved = np.abs(nlp.coordination.matrix @ (solution.weights - cold_weights) @ grid_basis.T).max()
            results.setdefault(name, []).append((wall, solution.iterations, timers, solution.objective / cold_objective,
                                                 solution.success, report, moved))
            print(f"zmp.delta {delta:.4f} {name:>14}: {wall:6.2f} s, {solution.iterations:3d} it, objective "
                  f"{solution.objective:.7g} ({solution.objective / cold_objective - 1.0:+.2e} vs cold), "
                  f"verify {'ok' if report.passed else 'FAIL'} (ZMP {report.zmp_excess * 1e3:.3f} mm, hands "
                  f"{report.hand_excess * 1e3:.3f} mm), max |q - q_cold| {moved:.3f} rad", flush=True)
    cold_wall = statistics.median(r[0] for r in results["cold"])
    print("\nroute            median wall  ratio to cold  iterations  functions  linear algebra  rest   "
          "objective / cold (worst)  verified  max |q - q_cold| [rad]")
    for name, rows in results.items():
        wall = statistics.median(r[0] for r in rows)
        split = {k: statistics.median(r[2][k] for r in rows) for k in TIMERS}
        rest = wall - split["functions"] - split["linear algebra"]
        print(f"{name:>14}  {wall:9.2f} s  {wall / cold_wall:12.2f}  {statistics.median(r[1] for r in rows):10.0f}  "
              f"{split['functions']:7.2f} s  {split['linear algebra']:12.2f} s  {rest:5.2f} s  "
              f"{max(r[3] for r in rows):24.6f}  {sum(r[5].passed for r in rows):5d} / {len(rows)}  "
              f"{max(r[6] for r in rows):10.3f}")


if __name__ == "__main__":
    main()
