"""Build and solve times of the default Talos problem, per variant, and the effect of
constraint sampling density on the dense-verification excess.

    .venv/bin/python benchmarks/solve_times.py [--repeats 3]

Prints a table; times are wall-clock on this machine (noisy: compare ratios
within one run, not across machines).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import stsopt

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    problem = stsopt.load_problem(ROOT / "problems" / "talos_sts.toml")

    print("variant     build [s]  solve [s] (median of %d)  iterations  objective" % args.repeats)
    for variant in ("pointwise", "functional", "robust"):
        builds, solves = [], []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            nlp = stsopt.build(problem.with_variant(variant))
            sol = stsopt.solve(nlp)
            builds.append(sol.build_time)
            solves.append(sol.solve_time)
            del t0
        print(f"{variant:<10}  {statistics.median(builds):9.3f}  {statistics.median(solves):9.3f}"
              f"                 {sol.iterations:10d}  {sol.objective:.6g}  ({sol.status})")

    print("\nconstraint samples vs dense check (2001 s values), robust variant")
    print("constraint_samples  solve [s]  ZMP excess [mm]  hand excess [mm]  limit viol. [rad]")
    for count in (21, 41, 81, 161):
        nlp = stsopt.build(problem.with_overrides({"variant": "robust", "sampling.constraint_samples": count}))
        sol = stsopt.solve(nlp)
        rep = stsopt.verify(stsopt.Manifold.from_solution(nlp, sol))
        print(f"{count:18d}  {sol.solve_time:9.2f}  {rep.zmp_excess * 1e3:15.4f}  {rep.hand_excess * 1e3:16.4f}"
              f"  {rep.limit_violation:17.1e}")
    print("\njoint limits: control points vs samples (robust, dense check)")
    for mode in ("control_points", "samples"):
        nlp = stsopt.build(problem.with_overrides({"variant": "robust", "limits.mode": mode,
                                                   "sampling.constraint_samples": 21}))
        sol = stsopt.solve(nlp)
        rep = stsopt.verify(stsopt.Manifold.from_solution(nlp, sol))
        print(f"{mode:<15} limit violation {rep.limit_violation:.3e} rad ({rep.limit_violation_joint or 'none'})")


if __name__ == "__main__":
    main()
