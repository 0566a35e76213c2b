"""The tuning budget of the whole-body QP against the manifold's controllers: the same number of candidates each.

    .venv/bin/python benchmarks/wbc_tuning.py ARTIFACT [--members default,noise3N,release5x,jerky]
        [--grid M=100:200:3,h=1:4:3] [--jobs 2] [--side wbc|manifold|both]

Each side gets the same budget: four candidate settings, each run on the same tuning set (the members
and the small grid above, 36 rollouts), and the one with the most successes (ties: the most upright,
then the largest median worst CoP margin) is picked. The `wbc` side varies `WbcSettings` (the QP's
gains, costs, rate); the manifold side varies the online controller on the same manifold (the shipped
`paper` controller, its rate, and the shipped alternatives). The tuning set is not the measured table:
it has 9 of the 77 cells and 4 of the 20 members. Prints one row per candidate.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from stsopt.cli.simulate import parse_grid
from stsopt.manifold.manifold import load_manifold
from stsopt.sim.ensemble import MEMBERS, run_ensemble
from stsopt.sim.settings import SimSettings, parse_wbc

#: label -> (controller, --wbc text or "", SimSettings overrides); four per side
CANDIDATES = {
    "wbc": {
        "wbc gains 0.05": ("wbc", "com_gain=0.05,posture_gain=0.05", {}),
        "wbc gains 0.02 (picked: the default)": ("wbc", "com_gain=0.02,posture_gain=0.02", {}),
        "wbc gains 0.1": ("wbc", "com_gain=0.1,posture_gain=0.1", {}),
        "wbc gains 0.05, hand_cost 0.1": ("wbc", "com_gain=0.05,posture_gain=0.05,hand_cost=0.1", {}),
    },
    "manifold": {
        "paper 20 Hz": ("paper", "", {}),
        "paper 100 Hz": ("paper", "", {"control_rate": 100.0}),
        "filtered": ("filtered", "", {}),
        "smoothed": ("smoothed", "", {}),
    },
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("artifact")
    parser.add_argument("--members", default="default,noise3N,release5x,jerky")
    parser.add_argument("--grid", default="M=100:200:3,h=1:4:3")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--side", default="both", choices=("wbc", "manifold", "both"))
    args = parser.parse_args()
    manifold = load_manifold(args.artifact)
    grid = parse_grid(args.grid)
    members = [MEMBERS[n] for n in args.members.split(",")]
    sides = ["wbc", "manifold"] if args.side == "both" else [args.side]
    print(f"tuning set: members {args.members}, grid {args.grid}; {len(members) * grid['M'].size * grid['h'].size} "
          f"rollouts per candidate")
    print("| candidate | " + " | ".join(m.name for m in members) + " | total success / upright | "
          "median worst CoP margin [mm] | largest hand drift [m] | control ms median | wall [s] |")
    print("|---|" + "---|" * (len(members) + 5))
    for side in sides:
        for label, (controller, wbc_text, overrides) in CANDIDATES[side].items():
            base = replace(SimSettings(), **overrides)
            if wbc_text:
                base = replace(base, wbc=parse_wbc(wbc_text))
            start = time.perf_counter()
            result = run_ensemble([manifold], grid["M"], grid["h"], members, base, jobs=args.jobs,
                                  labels=["m"], progress=False, controller=controller)
            wall = time.perf_counter() - start
            rollouts = [r for m in members for r in result.grids[m.name].results["m"]]
            cells = [f"{result.grids[m.name].counts()['m']} / {result.grids[m.name].upright_counts()['m']}"
                     for m in members]
            ok, up = sum(r.success for r in rollouts), sum(not r.fell for r in rollouts)
            margin = np.median([r.worst_cop_margin for r in rollouts]) * 1e3
            drift = max(r.max_hand_drift for r in rollouts)
            ms = np.median([r.control_ms_median for r in rollouts])
            print(f"| {label} | " + " | ".join(cells) + f" | {ok} / {up} | {margin:.1f} | {drift:.3f} | {ms:.3f} | "
                  f"{wall:.0f} |", flush=True)


if __name__ == "__main__":
    main()
