"""An ensemble for one controller, member by member, with results.csv rewritten after each member.

    .venv/bin/python benchmarks/controller_compare.py ARTIFACT --controller wbc --out DIR
        [--ensemble standard] [--members A,B,...] [--grid M=110:190:3,h=1.5:3.5:3] [--jobs 2] [--wbc KEY=VALUE,...]

The same rollouts as `stsopt simulate ARTIFACT --ensemble NAME --no-frozen --controller C --out DIR`
(same members, settings and cells; results do not depend on how the members are grouped, since every
rollout starts from its member's own settled state), but DIR/results.csv (the ensemble format that
`benchmarks/controller_table.py` reads) holds every member finished so far: a long comparison stopped
early keeps its complete members. Prints one line per member.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

from stsopt.cli.simulate import parse_grid
from stsopt.files import write_atomic
from stsopt.manifold.manifold import load_manifold
from stsopt.sim.ensemble import EnsembleResult, load_ensemble, run_ensemble
from stsopt.sim.report import ensemble_results_csv
from stsopt.sim.settings import SimSettings, parse_wbc


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("artifact")
    parser.add_argument("--controller", default="paper")
    parser.add_argument("--out", required=True)
    parser.add_argument("--ensemble", default="standard")
    parser.add_argument("--members", default="", help="only these members of the ensemble, in this order (A,B,...)")
    parser.add_argument("--grid", default="M=110:190:3,h=1.5:3.5:3")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--wbc", default="")
    args = parser.parse_args()
    manifold = load_manifold(args.artifact)
    grid = parse_grid(args.grid)
    settings = SimSettings()
    if args.wbc:
        settings = replace(settings, wbc=parse_wbc(args.wbc))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    label = manifold.variant
    done, grids, start = [], {}, time.perf_counter()
    members = load_ensemble(args.ensemble)
    if args.members:
        by_name = {m.name: m for m in members}
        members = [by_name[name] for name in args.members.split(",")]
    for member in members:
        result = run_ensemble([manifold], grid["M"], grid["h"], [member], settings, jobs=args.jobs, labels=[label],
                              progress=False, controller=args.controller)
        done.append(member)
        grids[member.name] = result.grids[member.name]
        so_far = EnsembleResult(members=done, grids=grids, wall_time=time.perf_counter() - start, jobs=args.jobs)
        write_atomic(out / "results.csv", ensemble_results_csv(so_far, {label: manifold.variant},
                                                               {label: str(args.artifact)}))
        g = grids[member.name]
        print(f"{member.name}: {g.counts()[label]} / {g.upright_counts()[label]} of {g.peaks.size * g.rise_times.size} "
              f"({time.perf_counter() - start:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
