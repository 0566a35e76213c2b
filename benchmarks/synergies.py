"""Learned coordination (issue 14): r learned mirror synergies against the 7 fixed pairs.

    PYTHONPATH=. .venv/bin/python benchmarks/synergies.py --out out/synergies [--ranks 2,3,4,7]
        [--variants robust,conditional] [--starts 4] [--seed 0]

For each variant: the fixed pairs (joints.synergies = 0) and each r (joints.synergies = r,
`--starts` starts: the rank-r truncation of the fixed optimum and random B from
default_rng(seed)), uncompiled (CasADi's virtual machine, so no gcc time is counted). Columns:

- robust cost [m^2]: the paper's hinge-squared cost (eq. 6: 21 s x 21 forces, band +-delta),
  evaluated on the manifold with numeric Pinocchio (for the robust variant it equals
  `Solution.objective`, checked here); `objective` is the variant's own cost;
- mean tolerated force [N] and the largest joint jump [rad] (between neighbouring manifold
  samples; the `max_jump` of `stsopt.analysis.metrics`);
- solve time [s]: every IPOPT solve of the result (for r >= 1 all starts and the fixed-pairs
  solve that seeds the first start), and the wall time with building.

Writes synergies.csv (one row per solve), starts.csv (one row per start) and synergies.png
into --out, and prints the table.
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np

import stsopt
from stsopt.analysis.evaluate import evaluate_dense, static_zmp
from stsopt.analysis.metrics import manifold_metrics


def robust_cost(manifold: stsopt.Manifold, n_s: int = 21, n_f: int = 21) -> float:
    """The paper's robust cost (eq. 6, unit weights) of a manifold [m^2], with numeric Pinocchio."""
    s = np.linspace(0.0, 1.0, n_s)
    forces = np.linspace(0.0, manifold.f_max, n_f)
    zmp = static_zmp(manifold, evaluate_dense(manifold, s), forces[None, :])
    lo, hi = manifold.band
    return float(np.sum(np.maximum(zmp - hi, 0.0) ** 2 + np.maximum(lo - zmp, 0.0) ** 2))


def run(problem, variant: str, rank: int) -> tuple[dict, list[dict]]:
    t0 = time.perf_counter()
    nlp, solution = stsopt.solve_problem(problem)
    wall = time.perf_counter() - t0
    manifold = stsopt.Manifold.from_solution(nlp, solution)
    metrics = manifold_metrics(manifold)
    cost = robust_cost(manifold)
    if variant == "robust":  # the same cost twice: through the NLP and through numeric Pinocchio
        assert abs(cost - solution.objective) <= 1e-8 * max(1.0, cost), (cost, solution.objective)
    row = {"variant": variant, "coordination": "fixed pairs" if rank == 0 else f"r = {rank}", "r": rank,
           "success": solution.success, "verified": stsopt.verify(manifold).passed,
           "robust_cost": cost, "objective": solution.objective, "nlp_objective": solution.nlp_objective,
           "mean_tolerated_force": metrics.mean_tolerated_force, "max_jump": metrics.max_jump,
           "max_jump_joint": metrics.max_jump_joint, "iterations": solution.iterations,
           "solve_time": solution.solve_time, "wall_time": wall,
           "best_start": solution.stats.get("best_start", "")}
    starts = [{"variant": variant, "r": rank, **s} for s in solution.stats.get("starts", [])]
    return row, starts


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("robust_cost", "robust cost [m$^2$]"), ("mean_tolerated_force", "mean tolerated force [N]"),
              ("max_jump", "largest joint jump [rad]"), ("solve_time", "solve time [s]")]
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.6))
    for ax, (key, label) in zip(axes, panels):
        for k, variant in enumerate(dict.fromkeys(r["variant"] for r in rows)):
            mine = [r for r in rows if r["variant"] == variant]
            learned = [r for r in mine if r["r"] > 0]
            color = f"C{k}"
            ax.plot([r["r"] for r in learned], [r[key] for r in learned], "o-", color=color,
                    label=f"{variant}: learned r")
            for r in mine:
                if r["r"] == 0:
                    ax.axhline(r[key], color=color, linestyle="--", label=f"{variant}: 7 fixed pairs")
        ax.set_xlabel("synergies r")
        ax.set_ylabel(label)
        if key == "solve_time":
            ax.set_yscale("log")
    axes[0].legend(fontsize=7)
    fig.suptitle("Learned mirror synergies C = P B against the fixed pairs (Talos)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="folder for synergies.csv, starts.csv, synergies.png")
    parser.add_argument("--ranks", default="2,3,4,7", help="values of r (default 2,3,4,7)")
    parser.add_argument("--variants", default="robust,conditional", help="variants (default robust,conditional)")
    parser.add_argument("--starts", type=int, default=4, help="starts per learned solve (default 4)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random starts (default 0)")
    args = parser.parse_args()
    ranks = [int(r) for r in args.ranks.split(",")]
    args.out.mkdir(parents=True, exist_ok=True)
    base = stsopt.load_problem("talos_sts").with_overrides({"solver.compile": False})
    rows, starts = [], []
    for variant in args.variants.split(","):
        for rank in [0] + ranks:
            problem = base.with_overrides({"variant": variant, "joints.synergies": rank,
                                           "joints.synergy_starts": args.starts, "joints.synergy_seed": args.seed})
            row, more = run(problem, variant, rank)
            rows.append(row)
            starts += more
            print(f"{variant:<12} {row['coordination']:<12} robust cost {row['robust_cost']:.6f} m^2  objective "
                  f"{row['objective']:.6g}  tolerated {row['mean_tolerated_force']:6.1f} N  jump "
                  f"{row['max_jump']:.4f} rad  solve {row['solve_time']:6.2f} s  "
                  f"{'verified' if row['verified'] else 'NOT VERIFIED'}", flush=True)
    for name, table in (("synergies.csv", rows), ("starts.csv", starts)):
        with open(args.out / name, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(table[0]))
            writer.writeheader()
            writer.writerows(table)
    plot(rows, args.out / "synergies.png")
    print()
    print("| variant | C | robust cost [m^2] | objective | mean tolerated force [N] | largest joint jump [rad] "
          "| solve [s] | wall [s] | verified |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['variant']} | {r['coordination']} | {r['robust_cost']:.6f} | {r['objective']:.6g} | "
              f"{r['mean_tolerated_force']:.1f} | {r['max_jump']:.4f} ({r['max_jump_joint']}) | "
              f"{r['solve_time']:.2f} | {r['wall_time']:.2f} | {'yes' if r['verified'] else 'NO'} |")
    print(f"\nwritten: {args.out / 'synergies.csv'}, {args.out / 'starts.csv'}, {args.out / 'synergies.png'}")


if __name__ == "__main__":
    main()
