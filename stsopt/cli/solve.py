"""`stsopt solve`: build and solve one variant, verify it densely and write the manifold artifact."""

from __future__ import annotations

import argparse
from pathlib import Path

from stsopt.cli.common import EXIT_VERIFY_FAILED, add_problem_args, check_samples, load, log, table
from stsopt.files import check_output_file
from stsopt.problem.sections import VARIANTS

SUMMARY_COLUMNS = [
    ("variant", "variant"), ("status", "status"), ("iter", "iter"), ("build", "build [s]"),
    ("solve", "solve [s]"), ("objective", "objective [m^2]"), ("zmp0", "ZMP(s=0) [m]"),
    ("zmp1", "ZMP(s=1) [m]"), ("zmp_exc", "ZMP excess [mm]"), ("hand_exc", "hand excess [mm]"),
    ("lim", "limit viol. [rad]"), ("verified", "verified"), ("file", "artifact"),
]


def add_solve_parser(subparsers) -> argparse.ArgumentParser:
    """Add the `solve` command to the `stsopt` sub-commands."""
    p = subparsers.add_parser("solve", help="solve one variant and write the manifold artifact",
                              description="Build and solve one variant of a problem, verify it densely "
                                          "and write the manifold artifact.")
    add_problem_args(p)
    p.add_argument("--variant", choices=list(VARIANTS),
                   help="pointwise lookup table, functional (Bernstein + standard cost), robust "
                        "(Bernstein + the paper's robust cost) or conditional (Bernstein + force weights "
                        "conditioned on s + motion terms along s; the default problem's); default: the problem's")
    p.add_argument("--out", metavar="FILE",
                   help="manifold artifact to write (JSON); without it the manifold is solved and verified "
                        "but not saved (stderr says so)")
    p.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                   help="solver option passed to casadi.nlpsol untouched, e.g. "
                        "--option ipopt.max_iter=200 (repeatable)")
    p.add_argument("--compile", dest="compile", action="store_true", default=None,
                   help="compile C for the NLP functions now and solve compiled (waits for the compiler "
                        "the first time a structure is seen; cached by the NLP's structure). Default: the "
                        "problem's solver.compile, \"auto\": use a cached library, else solve uncompiled "
                        "and compile in the background for the next solve")
    p.add_argument("--no-compile", dest="compile", action="store_false",
                   help="evaluate the NLP functions in CasADi's virtual machine (no compiler needed)")
    p.add_argument("--no-memory", dest="memory", action="store_false", default=None,
                   help="start cold: neither start from the solution memory nor store into it (the problem's "
                        "solver.memory, on by default, starts every solve from the nearest stored solution of "
                        "the same NLP structure; docs/scripting.md); a result then never depends on what was "
                        "solved before")
    p.add_argument("--save-infeasible", action="store_true",
                   help="write the artifact even when the problem is infeasible, the solver did not converge or "
                        "the manifold fails verification (without it, --out is written only for a verified "
                        "manifold and an existing file there is kept otherwise)")
    p.add_argument("--samples", type=int, default=2001, help="s values of the dense check (default 2001)")
    p.set_defaults(func=cmd_solve)
    return p


def manifold_or_error(problem, nlp, solution, out: Path | None, save_failed: bool):
    """The manifold of a successful solve (not saved: `cmd_solve` saves it once it verified), or the error.

    Args:
        save_failed: also save the manifold of a failed solve (then raise).

    Raises:
        SolverError: the problem is infeasible or the solver did not converge.
    """
    from stsopt.errors import SolverError
    from stsopt.manifold.manifold import Manifold
    from stsopt.solver.solve import raise_for_status

    manifold = Manifold.from_solution(nlp, solution)
    try:
        raise_for_status(problem, solution)
    except SolverError:
        if save_failed and out is not None:
            manifold.save(out)
            log(f"[{problem.variant}] manifold of the failed solve written to {out} (--save-infeasible)")
        raise
    return manifold, solution


def _solve_variant(problem, out: Path | None, save_infeasible: bool, options: dict):
    """Build and solve one variant (saved here only when it failed and `save_infeasible`).
    Returns (manifold, solution)."""
    from stsopt.solver.solve import solve_problem

    log(f"[{problem.variant}] building and solving {problem.name} with {problem.solver.name} ...")
    nlp, solution = solve_problem(problem, options=options, progress=log)
    start = solution.stats.get("memory_start")
    log(f"[{problem.variant}] {solution.status}: {solution.iterations} iterations, "
        f"solve {solution.solve_time:.2f} s, objective {solution.objective:.6g}"
        + (f"; start: {start}" if start else ""))
    return manifold_or_error(problem, nlp, solution, out, save_infeasible)


def _summary_row(variant: str, solution, report, path) -> dict:
    return {
        "variant": variant, "status": solution.status,
        "iter": str(solution.iterations), "build": f"{solution.build_time:.2f}",
        "solve": f"{solution.solve_time:.2f}", "objective": f"{solution.objective:.5g}",
        "zmp0": f"{report.zmp_start:+.4f}", "zmp1": f"{report.zmp_end:+.4f}",
        "zmp_exc": f"{report.zmp_excess * 1e3:.4f}", "hand_exc": f"{report.hand_excess * 1e3:.4f}",
        "lim": f"{report.limit_violation:.1e}", "verified": "yes" if report.passed else "NO",
        "file": str(path) if path else "-",
    }


def cmd_solve(args) -> int:
    """Run `stsopt solve`: 0 solved and verified, 1 not verified; errors raise `StsoptError`."""
    from stsopt.analysis.verify import verify
    from stsopt.problem.loading import parse_override

    check_samples(args.samples)
    problem = load(args.problem, args.set, args.variant)
    if args.compile is not None:  # default: the problem's solver.compile ("auto")
        problem = problem.with_overrides({"solver.compile": args.compile})
    if args.memory is False:  # default: the problem's solver.memory (true)
        problem = problem.with_overrides({"solver.memory": False})
    options = dict(parse_override(o) for o in args.option)
    out = Path(args.out) if args.out else None
    if out is not None:
        check_output_file(out, inputs=[args.problem] if args.problem and Path(args.problem).is_file() else [])
    manifold, solution = _solve_variant(problem, out, args.save_infeasible, options)
    report = verify(manifold, samples=args.samples)
    written = out is not None and (report.passed or args.save_infeasible)
    if written:  # only a verified manifold replaces what --out holds (unless --save-infeasible)
        manifold.save(out)
    print(table([_summary_row(problem.variant, solution, report, out if written else None)], SUMMARY_COLUMNS))
    if out is None:
        log(f"[{problem.variant}] no --out given: the manifold was not saved (pass --out FILE to keep it)")
    elif written:
        log(f"[{problem.variant}] manifold written to {out}")
    else:
        log(f"[{problem.variant}] the manifold failed verification: not written to {out}"
            f"{' (the file there was kept)' if out.exists() else ''}; pass --save-infeasible to write it anyway")
    if not report.passed:
        print("\n".join(report.lines()))
        return EXIT_VERIFY_FAILED
    return 0
