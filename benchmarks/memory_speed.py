"""Never-seen values through the public API: cold solves against solves from the solution memory.

    .venv/bin/python benchmarks/memory_speed.py [--problem talos_sts] [--variant robust] [--values 12]

Builds the problem (compiled: `solver.compile = true`, compiled once before timing), then for
`--values` values of zmp.delta drawn in [0.045, 0.055] (seeded; none is a stored value) solves each
twice, interleaved: cold (`solver.memory = false`, the default) and with `solver.memory = true`
(the shipped store, then every earlier value). Each manifold is verified densely (`stsopt.verify`)
and both optima are compared. Prints the medians (wall time of `stsopt.solve`, IPOPT's solve time,
iterations), their ratio, and the split of the memory solves' time into NLP function evaluations
and the rest (linear algebra and IPOPT's own work). Times are wall-clock on this machine: compare
ratios within one run.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import stsopt

#: IPOPT's function-evaluation timers in `Solution.stats`.
FUNCTION_TIMERS = ("t_wall_nlp_f", "t_wall_nlp_g", "t_wall_nlp_grad_f", "t_wall_nlp_jac_g", "t_wall_nlp_hess_l")


def _timed_solve(nlp):
    t0 = time.perf_counter()
    sol = stsopt.solve(nlp)
    return sol, time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problem", default="talos_sts")
    parser.add_argument("--variant", default="robust")
    parser.add_argument("--values", type=int, default=12)
    parser.add_argument("--seed", type=int, default=24)
    args = parser.parse_args()
    base = stsopt.load_problem(args.problem).with_overrides({"variant": args.variant, "solver.compile": True})
    t0 = time.perf_counter()
    memory_nlp = stsopt.build(base.with_overrides({"solver.memory": True}))
    cold_nlp = stsopt.build(base.with_overrides({"solver.memory": False}))
    stsopt.solve(cold_nlp)  # compiles (once per structure) and warms the caches
    print(f"{args.problem} [{args.variant}]: built and compiled in {time.perf_counter() - t0:.1f} s")
    rows = []
    for delta in np.random.default_rng(args.seed).uniform(0.045, 0.055, args.values):
        values = {"zmp.delta": float(delta)}
        cold, cold_wall = _timed_solve(cold_nlp.with_values(values))
        nlp = memory_nlp.with_values(values)
        warm, warm_wall = _timed_solve(nlp)
        verified = stsopt.verify(stsopt.Manifold.from_solution(nlp, warm))
        functions = sum(warm.stats.get(k, 0.0) for k in FUNCTION_TIMERS)
        rows.append((delta, cold_wall, cold.solve_time, cold.iterations, warm_wall, warm.solve_time, warm.iterations,
                     functions, warm.nlp_objective / cold.nlp_objective - 1.0, cold.success and warm.success,
                     verified.passed, warm.stats.get("memory_start", "")))
        print(f"zmp.delta {delta:.5f}: cold {cold_wall * 1e3:7.1f} ms ({cold.iterations} it), memory "
              f"{warm_wall * 1e3:7.1f} ms ({warm.iterations} it; {warm.stats.get('memory_start', '')[:60]}), "
              f"objective rel. diff {rows[-1][8]:+.1e}, verified {verified.passed}", flush=True)
    col = list(zip(*rows))
    med = statistics.median
    print(f"\nmedian over {len(rows)} values (machine load: {open('/proc/loadavg').read().split()[0]}):")
    print(f"  cold:   stsopt.solve {med(col[1]) * 1e3:7.1f} ms, IPOPT {med(col[2]) * 1e3:7.1f} ms, "
          f"{med(col[3]):.0f} iterations")
    print(f"  memory: stsopt.solve {med(col[4]) * 1e3:7.1f} ms, IPOPT {med(col[5]) * 1e3:7.1f} ms, "
          f"{med(col[6]):.0f} iterations")
    print(f"  ratio memory / cold: stsopt.solve {med(col[4]) / med(col[1]):.2f}, IPOPT {med(col[5]) / med(col[2]):.2f}")
    print(f"  memory solves' split (median): functions {med(col[7]) * 1e3:.1f} ms, linear algebra and IPOPT "
          f"{(med(col[5]) - med(col[7])) * 1e3:.1f} ms, stsopt around IPOPT (checks, store) "
          f"{(med(col[4]) - med(col[5])) * 1e3:.1f} ms")
    print(f"  largest |objective difference| memory vs cold: {max(abs(v) for v in col[8]):.1e} (relative); "
          f"all succeeded: {all(col[9])}; all verified: {all(col[10])}")


if __name__ == "__main__":
    main()
