"""Compute per control step of the controllers, in one process, against the paper's controller.

    .venv/bin/python benchmarks/controller_step_time.py ARTIFACT [--controllers paper,wbc,wbc+manifold]
        [--steps 2000] [--rounds 5]

Each controller reads the same observations (a 200 N sine pull rising in 2.5 s, sampled at its own
rate), `time.perf_counter` around every `step`, as the rollout does (results.csv `control_ms_*`). The
controllers take turns in rounds so that they share the machine's load. Prints the median and the 99th
percentile [ms] of each, their ratio to the first controller's, and the compute per second of
control (median x rate).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from stsopt.manifold.manifold import load_manifold
from stsopt.sim.control import Observation
from stsopt.sim.controllers import make_controller
from stsopt.sim.settings import SimSettings


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("artifact")
    parser.add_argument("--controllers", default="paper,wbc,wbc+manifold")
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    manifold = load_manifold(args.artifact)
    settings = SimSettings()
    names = args.controllers.split(",")
    controllers = {n: make_controller(n, manifold, None, settings) for n in names}
    times: dict[str, list[float]] = {n: [] for n in names}
    for _ in range(args.rounds):
        for name, ctrl in controllers.items():
            ctrl.reset()
            rate = getattr(ctrl, "tick_rate", None) or settings.control_rate
            for k in range(args.steps):
                t = k / rate
                obs = Observation.of_force(200.0 * math.sin(math.pi * min(t, 5.0) / 5.0), t=t)
                start = time.perf_counter()
                ctrl.step(obs)
                times[name].append(time.perf_counter() - start)
    base = float(np.median(times[names[0]]))
    print(f"{args.rounds} rounds x {args.steps} steps per controller")
    print("| controller | rate [Hz] | median [ms] | p99 [ms] | median / first's | compute per second of control [ms/s] |")
    print("|---|---|---|---|---|---|")
    for name in names:
        ms = 1e3 * np.asarray(times[name])
        rate = getattr(controllers[name], "tick_rate", None) or settings.control_rate
        print(f"| {name} | {rate:g} | {np.median(ms):.4f} | {np.percentile(ms, 99):.4f} | "
              f"{np.median(ms) / (1e3 * base):.3f} | {np.median(ms) * rate:.2f} |")


if __name__ == "__main__":
    main()
