"""Time-step convergence of the simulation's verdicts, per ensemble member.

    .venv/bin/python benchmarks/timestep_convergence.py ARTIFACT [--members default,damped,stiff]
        [--steps 0.002,0.001,0.0005] [--grid M=100:200:11,h=1:4:7] [--jobs 2] [--agree 75] [--controller paper]

Runs each member on the grid at every physics step (the member's own `timestep` field is replaced),
prints success / did-not-fall per step, how many cells give the same verdict at every step, and at
each step against the finest one, and the step it picks: the coarsest whose verdicts agree with the
finest step's in at least `--agree` cells (of 77 on the paper's grid). A member whose verdicts change
with the step must run at the picked one (its `timestep` field in `stsopt.sim.ensemble.MEMBERS`).

Measured 2026-12-17 on the default conditional manifold, paper controller (docs/simulation.md):
damped 7 / 76 / 77 successes at 2 / 1 / 0.5 ms (1 ms agrees with 0.5 ms in 76 of 77 cells), stiff
68 / 74 / 76 (75 of 77), default 76 / 77 / 77 (77 of 77): both pick 1 ms.
"""

from __future__ import annotations

import argparse
import time

from stsopt.cli.simulate import parse_grid
from stsopt.manifold.manifold import load_manifold
from stsopt.sim.ensemble import MEMBERS, Member, run_ensemble


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("artifact")
    parser.add_argument("--members", default="default,damped,stiff")
    parser.add_argument("--steps", default="0.002,0.001,0.0005", help="physics steps [s], coarsest first")
    parser.add_argument("--grid", default="M=100:200:11,h=1:4:7")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--controller", default="paper", help="a name of stsopt.sim.controllers.CONTROLLERS")
    parser.add_argument("--agree", type=int, default=75, help="cells that must agree with the finest step")
    args = parser.parse_args()
    manifold = load_manifold(args.artifact)
    grid = parse_grid(args.grid)
    steps = [float(v) for v in args.steps.split(",")]
    names = args.members.split(",")
    verdicts: dict[float, dict] = {}
    for step in steps:
        members = [Member(n, MEMBERS[n].description, {**MEMBERS[n].overrides, "timestep": step}) for n in names]
        t0 = time.perf_counter()
        result = run_ensemble([manifold], grid["M"], grid["h"], members, jobs=args.jobs, progress=False,
                              controller=args.controller)
        verdicts[step] = {n: [r.success for r in result.grids[n].results[manifold.variant]] for n in names}
        counts = {n: (sum(verdicts[step][n]), sum(not r.fell for r in result.grids[n].results[manifold.variant]))
                  for n in names}
        print(f"step {step * 1e3:g} ms ({time.perf_counter() - t0:.0f} s): "
              + ", ".join(f"{n} {s} / {u}" for n, (s, u) in counts.items()), flush=True)
    finest = steps[-1]
    print("\n| member | all steps agree | " + " | ".join(f"{s * 1e3:g} ms vs {finest * 1e3:g} ms" for s in steps[:-1])
          + " | picked step |")
    print("|---|---|" + "---|" * (len(steps) - 1) + "---|")
    for n in names:
        cells = len(verdicts[finest][n])
        same = sum(all(verdicts[s][n][k] == verdicts[finest][n][k] for s in steps) for k in range(cells))
        versus = [sum(a == b for a, b in zip(verdicts[s][n], verdicts[finest][n])) for s in steps[:-1]]
        picked = next((s for s, v in zip(steps, versus) if v >= args.agree), finest)
        print(f"| {n} | {same} / {cells} | " + " | ".join(str(v) for v in versus) + f" | {picked * 1e3:g} ms |")


if __name__ == "__main__":
    main()
