"""Warm start from one stored solution against a cold solve, as the value moves away from it.

The robust default problem is solved at a base `zmp.delta`; then, for values base * (1 + r), the same
NLP is solved cold and warm-started from the base solution (`stsopt.solve(..., warm_start=base)`,
the start the solution memory gives from that entry), three times each, in the same process. Prints
the memory's `distance` (and its RMS over the value vector), both iteration counts, the median
time ratio warm / cold and the relative difference of the NLP objectives (warm - cold) / |cold|:
a non-zero one means the two solves ended in different local optima.

Run: python benchmarks/memory_distance.py [--bases 0.05,0.04,0.06] [--repeats 3]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

import stsopt
from stsopt.solver import memory

STEPS = (0.01, 0.03, 0.06, 0.1, 0.15, 0.2, 0.3, -0.01, -0.03, -0.06, -0.1, -0.15, -0.2, -0.3)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--bases", default="0.05,0.04,0.06")
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args(argv)
    print("| base delta | delta | distance | RMS | cold it | warm it | time warm / cold | objective (warm - cold) / cold |")
    print("|---|---|---|---|---|---|---|---|")
    for base in (float(b) for b in a.bases.split(",")):
        problem = stsopt.load_problem("talos_sts").with_overrides(
            {"variant": "robust", "solver.memory": False, "zmp.delta": base})
        nlp0 = stsopt.build(problem)
        start = stsopt.solve(nlp0)
        values0 = memory.value_vector(nlp0)
        for step in STEPS:
            delta = base * (1 + step)
            nlp = nlp0.with_values({"zmp.delta": delta})
            dist = memory.distance(memory.value_vector(nlp), values0)
            cold_t, warm_t = [], []
            for _ in range(a.repeats):
                t = time.perf_counter(); cold = stsopt.solve(nlp); cold_t.append(time.perf_counter() - t)
                t = time.perf_counter(); warm = stsopt.solve(nlp, warm_start=start); warm_t.append(time.perf_counter() - t)
            gap = (warm.nlp_objective - cold.nlp_objective) / abs(cold.nlp_objective)
            print(f"| {base:g} | {delta:.4f} | {dist:.3f} | {dist / np.sqrt(values0.size):.4f} | {cold.iterations} | "
                  f"{warm.iterations} | {np.median(warm_t) / np.median(cold_t):.2f} | {gap:+.1e} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
