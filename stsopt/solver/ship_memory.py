"""Make the solution store shipped with stsopt: `python -m stsopt.solver.ship_memory`.

Solves each bundled problem (`problems/*.toml`) cold in the robust, functional and conditional
variants and stores the solutions in `stsopt/solver/stored_solutions/` (`stsopt.solver.memory`).
Run it again when CasADi (its serialization names the stores) or a bundled problem changes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from stsopt.solver import memory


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
            for variant in ("robust", "functional", "conditional"):
                old = memory.store_dir(build(load_problem(name).with_overrides({"variant": variant})), Path(args.out))
                for entry in old.glob("*.npz") if old is not None else []:
                    entry.unlink()
    for name in names:
        base = load_problem(name)
        for variant in ("robust", "functional", "conditional"):
            nlp = build(base.with_overrides({"variant": variant, "solver.memory": False}))
            sol = solve(nlp)
            if not sol.success or not sol.multipliers:
                print(f"{name} [{variant}]: not stored ({sol.status})")
                continue
            path = memory.remember(nlp, sol.x, sol.multipliers["lam_x"], sol.multipliers["lam_g"],
                                   sol.nlp_objective, root=Path(args.out), compress=True)
            print(f"{name} [{variant}]: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
