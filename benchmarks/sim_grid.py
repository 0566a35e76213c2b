"""Wall time of the default 77-cell simulation grid (M = 100..200 N x h = 1..4 s) for one manifold.

    .venv/bin/python benchmarks/sim_grid.py [ARTIFACT] [--jobs 2] [--variant robust]

Without ARTIFACT the manifold is solved first (the default Talos problem,
``--variant``). Prints the wall time, cells per second, the simulated time and
the real-time factor per process, and the success count. Target (issue 6):
<= 2 minutes on a 2-core machine. Times are wall-clock and noisy (other load
on the machine counts): compare within one run.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

import stsopt
from stsopt.sim import SimSettings, run_grid

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("artifact", nargs="?", help="manifold artifact (default: solve --variant)")
    parser.add_argument("--variant", default="robust", choices=["functional", "robust"])
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    if args.artifact:
        manifold = stsopt.load_manifold(args.artifact)
    else:
        problem = stsopt.load_problem(ROOT / "problems" / "talos_sts.toml").with_variant(args.variant)
        nlp, solution = stsopt.solve_problem(problem)
        manifold = stsopt.Manifold.from_solution(nlp, solution)
    peaks, rises = np.linspace(100.0, 200.0, 11), np.linspace(1.0, 4.0, 7)
    settings = SimSettings()
    t0 = time.perf_counter()
    grid = run_grid([manifold], peaks, rises, settings, jobs=args.jobs, progress=True)
    wall = time.perf_counter() - t0
    results = grid.results[grid.labels[0]]
    simulated = sum(r.sim_time for r in results) + settings.pre_roll * min(args.jobs, len(results))
    busy = sum(r.wall_time for r in results)
    print(f"manifold      {manifold.variant} ({args.artifact or 'solved now'})")
    print(f"cells         {len(results)} (success {sum(r.success for r in results)}, "
          f"did not fall {sum(not r.fell for r in results)})")
    print(f"jobs          {args.jobs}")
    print(f"wall time     {wall:.1f} s  ({len(results) / wall:.2f} cells/s)")
    print(f"simulated     {simulated:.0f} s (incl. one {settings.pre_roll:g} s pre-roll per process); "
          f"{sum(r.sim_time for r in results) / busy:.0f}x real time per process in the rollouts")


if __name__ == "__main__":
    main()
