"""Make the solution store shipped with stsopt: `python -m stsopt.solver.ship_memory`.

Solves each bundled problem (`problems/*.toml`) cold in the robust, functional and conditional
variants, at its own values and at the zmp.delta and force.f_max multiples of `GRID`, and stores the solutions in
`stsopt/solver/stored_solutions/` (`stsopt.solver.memory`). Run it again when CasADi (its
serialization names the stores) or a bundled problem changes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from stsopt.solver import memory

#: Besides its own values, each bundled problem is shipped solved at these multiples of its zmp.delta
#: and, one at a time, of its force.f_max (the values users vary most; zmp.delta moves the NLP's bounds
#: most): a never-seen zmp.delta or f_max within +-10 % of the problem's then starts at most 1.25 % from
#: a stored value (docs/bench.md).
GRID = {"zmp.delta": (0.9, 0.925, 0.95, 0.975, 1.025, 1.05, 1.075, 1.1),
        "force.f_max": (0.9, 0.925, 0.95, 0.975, 1.025, 1.05, 1.075, 1.1)}
#: The variants shipped.
VARIANTS = ("robust", "functional", "conditional")


def grid_values(problem) -> list[dict]:
    """The value overrides shipped for `problem`: its own values ({}) first, then `GRID`'s, one value
    moved at a time."""
    out = [{}]
    for name, factors in GRID.items():
        out += [{name: round(problem.setting(name) * factor, 12)} for factor in factors]
    return out


def main(argv: list[str] | None = None) -> int:
    """`python -m stsopt.solver.ship_memory [--out DIR]`: solve the bundled problems in each variant and store them."""
    from stsopt.nlp.builder import build
    from stsopt.problem.loading import bundled_problems, load_problem
    from stsopt.solver.solve import solve

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--out", default=str(memory.SHIPPED), help="store folder (default: the shipped store)")
    parser.add_argument("--problems", nargs="+", default=None, metavar="NAME",
                        help="bundled problems to solve (default: all); their structures' old entries are removed")
    args = parser.parse_args(argv)
    names = bundled_problems() if args.problems is None else args.problems
    for name in names:
        if args.problems is not None:  # a changed problem: its old values' entries would stay next to the new
            for variant in VARIANTS:
                old = memory.store_dir(build(load_problem(name).with_overrides({"variant": variant})), Path(args.out))
                for entry in old.glob("*.npz") if old is not None else []:
                    entry.unlink()
    for name in names:
        base = load_problem(name)
        for variant in VARIANTS:
            nlp = build(base.with_overrides({"variant": variant, "solver.memory": False}))
            for values in grid_values(base):
                shown = ", ".join(f"{k} = {v:g}" for k, v in values.items()) or "its own values"
                target = nlp.with_values(values) if values else nlp
                sol = solve(target)
                if not sol.success or not sol.multipliers:
                    print(f"{name} [{variant}] at {shown}: not stored ({sol.status})", flush=True)
                    continue
                path = memory.remember(target, sol.x, sol.multipliers["lam_x"], sol.multipliers["lam_g"],
                                       sol.nlp_objective, root=Path(args.out), compress=True)
                print(f"{name} [{variant}] at {shown}: {path} ({sol.iterations} iterations)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
