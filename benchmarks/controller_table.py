"""The per-member comparison table of controllers from their ensemble results.csv files.

    .venv/bin/python benchmarks/controller_table.py paper=DIR wbc=DIR wbc+manifold=DIR [--goal paper,wbc] [--figure PNG]

Each DIR (or DIR+DIR+...: their results.csv rows together) is the output of `stsopt simulate ARTIFACT --ensemble NAME --controller C --out DIR` on the same
manifold, ensemble and grid. Prints one Markdown row per member: per controller success / did not fall,
the worst CoP margin over the member's cells [mm] (the smallest of the rollouts' worst margins; 0 or less:
the CoP reached an edge somewhere) and the largest hand drift from the grip [cm]; then the control step
time per controller (the median of the rollouts' medians and of their p99 [ms], `control_ms_median`,
`control_ms_p99`), and with `--goal A,B` whether A succeeds in at least as many cells as B in every
member and A's median step time over B's. `--figure PNG` draws successes and upright rollouts per member
and controller (grouped bars).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np


def read(folders: str) -> dict[str, list[dict]]:
    """results.csv rows of an ensemble run (folders joined by +), by member (in file order); only members
    measured on the same cells in each folder are expected."""
    rows: dict[str, list[dict]] = {}
    for folder in folders.split("+"):
        with (Path(folder) / "results.csv").open() as f:
            for row in csv.DictReader(f):
                rows.setdefault(row["member"], []).append(row)
    return rows


def summary(rows: list[dict]) -> dict:
    """Counts and extremes of one member's rollouts."""
    margins = [float(r["worst_cop_margin_m"]) for r in rows]
    return {"cells": len(rows), "success": sum(r["success"] == "true" for r in rows),
            "upright": sum(r["fell"] == "false" for r in rows), "margin": min(margins),
            "drift": max(float(r["max_hand_drift_m"]) for r in rows)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", metavar="NAME=DIR")
    parser.add_argument("--goal", default="", metavar="A,B")
    parser.add_argument("--figure", default="", metavar="PNG")
    args = parser.parse_args()
    runs = dict(item.split("=", 1) for item in args.runs)
    data = {name: read(folder) for name, folder in runs.items()}
    names = list(runs)
    members = [m for m in next(iter(data.values())) if all(m in d for d in data.values())]  # in every run
    left = sorted({m for d in data.values() for m in d} - set(members))
    if left:
        print(f"members not in every run, left out: {', '.join(left)}\n")
    head = ["member"] + [f"{n} success / upright" for n in names] + [f"{n} worst margin [mm] / drift [cm]"
                                                                     for n in names]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    totals = {n: [0, 0, 0] for n in names}
    wins = []
    for member in members:
        s = {n: summary(data[n][member]) for n in names}
        for n in names:
            totals[n][0] += s[n]["success"]
            totals[n][1] += s[n]["upright"]
            totals[n][2] += s[n]["cells"]
        cells = [f"{s[n]['success']} / {s[n]['upright']}" for n in names]
        extremes = [f"{round(1e3 * s[n]['margin'], 1) + 0.0:.1f} / {1e2 * s[n]['drift']:.1f}" for n in names]
        print(f"| {member} | " + " | ".join(cells + extremes) + " |")
        if args.goal:
            a, b = args.goal.split(",")
            wins.append(s[a]["success"] >= s[b]["success"])
    print("| **total** | " + " | ".join(f"**{t[0]} / {t[1]}** of {t[2]}" for t in totals.values()) +
          " |" + " |" * len(names))
    print()
    print("| controller | control step median [ms] | median p99 [ms] | largest p99 [ms] |")
    print("|---|---|---|---|")
    medians = {}
    for n in names:
        rows = [r for m in members for r in data[n][m] if r["control_ms_median"]]
        med = np.median([float(r["control_ms_median"]) for r in rows])
        p99 = [float(r["control_ms_p99"]) for r in rows]
        medians[n] = med
        print(f"| {n} | {med:.3f} | {np.median(p99):.3f} | {max(p99):.2f} |")
    if args.figure:
        print(f"figure: {figure(data, names, members, Path(args.figure))}")
    if args.goal:
        a, b = args.goal.split(",")
        print(f"\n{a} >= {b} in success in {sum(wins)} of {len(wins)} members; {a}'s median step time is "
              f"{medians[a] / medians[b]:.3f} of {b}'s")


def figure(data: dict, names: list[str], members: list[str], path: Path) -> Path:
    """Grouped bars: per member, each controller's successes (filled) and upright rollouts (outline)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from stsopt.files import save_figure

    fig, ax = plt.subplots(figsize=(12, 4.2))
    width = 0.8 / len(names)
    x = np.arange(len(members))
    for i, n in enumerate(names):
        s = [summary(data[n][m]) for m in members]
        colour = f"C{i}"
        ax.bar(x + i * width, [v["upright"] for v in s], width, fill=False, edgecolor=colour)
        ax.bar(x + i * width, [v["success"] for v in s], width, color=colour, label=f"{n}: success (bar), upright "
                                                                                    f"(outline)")
    cells = summary(data[names[0]][members[0]])["cells"]
    ax.axhline(0.95 * cells, color="k", lw=0.8, ls="--", label="95 % of the cells")
    ax.set_xticks(x + 0.4 - width / 2, members, rotation=45, ha="right")
    ax.set_ylabel(f"rollouts of {cells}")
    ax.set_ylim(0, cells * 1.05)
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    out = save_figure(fig, path, dpi=110)
    plt.close(fig)
    return out


if __name__ == "__main__":
    main()
