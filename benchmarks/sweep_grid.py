"""A 10 x 10 sweep over (zmp.delta, force.f_max) of the robust Talos problem: solve and
dense-check times, with and without warm starts, compiled and uncompiled.

    .venv/bin/python benchmarks/sweep_grid.py [--size 10] [--out DIR]

The compiled library is built first (not timed with the sweep; its time is
printed). Times are wall-clock on this machine (noisy): compare the ratios
printed against the first configuration of the same run.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

import stsopt
from stsopt.solver.compiled import compile_nlp
from stsopt.report.sweep import sweep


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=10, help="values per axis (default 10)")
    parser.add_argument("--out", type=Path, default=None, help="write sweep.csv and sweep.png of the first run here")
    args = parser.parse_args()
    base = stsopt.load_problem("talos_sts").with_overrides({"variant": "robust"})  # the paper's robust problem
    grid = {"zmp.delta": np.linspace(0.03, 0.07, args.size), "force.f_max": np.linspace(120.0, 240.0, args.size)}
    t0 = time.perf_counter()
    lib = compile_nlp(stsopt.build(base))
    print(f"compile (once per NLP structure): {time.perf_counter() - t0:.1f} s "
          f"({'compiled now' if lib.compiled else 'from the cache'})")
    configs = [("compiled, warm start", True, True), ("compiled, cold starts", True, False),
               ("uncompiled, warm start", False, True)]
    reference = None
    print(f"{'configuration':<26} {'solves [s]':>10} {'ratio':>6} {'median [ms]':>12} {'median it':>10} "
          f"{'verify [s]':>10} {'ok':>7}")
    for label, compiled, warm in configs:
        problem = base.with_overrides({"solver.compile": compiled})
        t = time.perf_counter()
        result = sweep(problem, grid, warm_start=warm)
        wall = time.perf_counter() - t
        if args.out is not None and reference is None:
            args.out.mkdir(parents=True, exist_ok=True)
            result.write_csv(args.out / "sweep.csv")
            result.plot(args.out / "sweep.png")
        reference = reference or result.solve_wall
        times = [p.solution.solve_time * 1e3 for p in result.points]
        iters = [p.solution.iterations for p in result.points]
        ok = sum(p.solution.success and p.verified for p in result.points)
        print(f"{label:<26} {result.solve_wall:10.2f} {result.solve_wall / reference:6.2f} "
              f"{statistics.median(times):12.1f} {statistics.median(iters):10.0f} {result.verify_wall:10.2f} "
              f"{ok:>3}/{len(result.points)}  (total {wall:.1f} s)")


if __name__ == "__main__":
    main()
