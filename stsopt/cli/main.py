"""Command line: ``stsopt solve``, ``stsopt verify``, ``stsopt run``.

Exit codes: 0 success; 1 a manifold failed verification; 2 bad input (the
message names the field, the value and what was expected); 3 the problem is
infeasible or the solver did not converge (the worst constraints are listed,
no artifact is written unless ``--save-infeasible`` is given).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from stsopt.version import __version__
from stsopt.errors import InfeasibleError, SolverError, StsoptError
from stsopt.files import check_output_file

#: the bundled problem used when PROBLEM is omitted: the paper's Talos settings (problems/talos_sts.toml)
DEFAULT_PROBLEM = "talos_sts"
EXIT_VERIFY_FAILED = 1


def _default_problem_path() -> str:
    """The bundled ``talos_sts`` problem (shipped with the package; works from any folder)."""
    return DEFAULT_PROBLEM


def _problem_help() -> str:
    from stsopt.problem.settings import bundled_problems

    return (f"problem TOML file, or the name of a problem shipped with stsopt ({', '.join(bundled_problems())}); "
            f"default: {DEFAULT_PROBLEM}, the paper's settings (bundled, so it works from any folder)")


def _load(problem_arg: str | None, sets: list[str], variant: str | None):
    from stsopt.problem.settings import load_problem, parse_override

    problem = load_problem(problem_arg or _default_problem_path())
    overrides = dict(parse_override(s) for s in sets)
    if variant:
        overrides["variant"] = variant
    return problem.with_overrides(overrides) if overrides else problem


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _solve_variant(problem, out: Path | None, save_infeasible: bool, options: dict):
    """Build, solve and (if feasible) save one variant. Returns (manifold, solution)."""
    from stsopt.solver.solve import solve_problem

    _log(f"[{problem.variant}] building and solving {problem.name} with {problem.solver.name} ...")
    nlp, solution = solve_problem(problem, options=options, progress=_log)
    _log(f"[{problem.variant}] {solution.status}: {solution.iterations} iterations, "
         f"solve {solution.solve_time:.2f} s, objective {solution.objective:.6g}")
    return manifold_or_error(problem, nlp, solution, out, save_infeasible)


def manifold_or_error(problem, nlp, solution, out: Path | None, save_failed: bool):
    """The manifold of a successful solve (saved to ``out``), or the matching error."""
    from stsopt.errors import SolverError
    from stsopt.manifold.manifold import Manifold
    from stsopt.solver.solve import raise_for_status

    manifold = Manifold.from_solution(nlp, solution)
    try:
        raise_for_status(problem, solution)
    except SolverError:
        if save_failed and out is not None:
            manifold.save(out)
            _log(f"[{problem.variant}] manifold of the failed solve written to {out} (--save-infeasible)")
        raise
    if out is not None:
        manifold.save(out)
    return manifold, solution


def _table(rows: list[dict], columns: list[tuple[str, str]]) -> str:
    widths = [max(len(title), *(len(r[key]) for r in rows)) for key, title in columns]
    line = "  ".join(title.ljust(w) for (_, title), w in zip(columns, widths))
    sep = "  ".join("-" * w for w in widths)
    body = ["  ".join(r[key].ljust(w) for (key, _), w in zip(columns, widths)) for r in rows]
    return "\n".join([line, sep, *body])


SUMMARY_COLUMNS = [
    ("variant", "variant"), ("status", "status"), ("iter", "iter"), ("build", "build [s]"),
    ("solve", "solve [s]"), ("objective", "objective [m^2]"), ("zmp0", "ZMP(s=0) [m]"),
    ("zmp1", "ZMP(s=1) [m]"), ("zmp_exc", "ZMP excess [mm]"), ("hand_exc", "hand excess [mm]"),
    ("lim", "limit viol. [rad]"), ("verified", "verified"), ("file", "artifact"),
]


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
    from stsopt.problem.settings import parse_override
    from stsopt.analysis.verify import verify

    if args.samples < 2:
        raise StsoptError(f"--samples {args.samples}: expected an integer >= 2 (default 2001)")
    problem = _load(args.problem, args.set, args.variant)
    if args.compile is not None:  # default: the problem's solver.compile ("auto")
        problem = problem.with_overrides({"solver.compile": args.compile})
    options = dict(parse_override(o) for o in args.option)
    out = Path(args.out) if args.out else None
    if out is not None:
        check_output_file(out)
    manifold, solution = _solve_variant(problem, out, args.save_infeasible, options)
    report = verify(manifold, samples=args.samples)
    print(_table([_summary_row(problem.variant, solution, report, out)], SUMMARY_COLUMNS))
    if not report.passed:
        print("\n".join(report.lines()))
        return EXIT_VERIFY_FAILED
    return 0


def cmd_verify(args) -> int:
    from stsopt.manifold.manifold import load_manifold
    from stsopt.analysis.verify import verify

    if args.samples < 2:
        raise StsoptError(f"--samples {args.samples}: expected an integer >= 2 (default 2001)")
    manifold = load_manifold(args.artifact)
    tolerances = {"zmp": args.zmp_tol * 1e-3, "hand": args.hand_tol * 1e-3, "limits": args.limit_tol}
    report = verify(manifold, samples=args.samples, tolerances=tolerances)
    print(f"{args.artifact}: {manifold.robot} {manifold.variant} manifold, "
          f"f_max {manifold.f_max:g} N, band [{manifold.band[0]:+g}, {manifold.band[1]:+g}] m, "
          f"{report.samples} samples of s")
    print("\n".join(report.lines()))
    print("verified" if report.passed else "NOT verified: a constraint is violated beyond its tolerance")
    return 0 if report.passed else EXIT_VERIFY_FAILED


def _command_line(argv: list[str] | None) -> str:
    import shlex

    return "stsopt " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))


def cmd_compare(args) -> int:
    from stsopt.report.compare import compare, parse_sweep, parse_variants, run_sweep
    from stsopt.problem.settings import load_problem

    fixed, sweep = parse_sweep(args.set)
    variants = parse_variants(args.variants)
    problem = load_problem(args.problem or _default_problem_path())
    if fixed:
        problem = problem.with_overrides(fixed)
    out = Path(args.out)
    render = not args.no_render
    if sweep is not None:
        if args.reuse:
            raise StsoptError("--from cannot be combined with a sweep (each value needs its own solve)")
        key, values = sweep
        report = run_sweep(problem, key, values, out, variants=variants, render=render,
                           command=args.command_line, progress=_log)
        print(f"sweep of {key} over {len(values)} values: report in {report}")
        return 0
    result = compare(problem, out, variants=variants, reuse=[Path(p) for p in args.reuse],
                     render=render, command=args.command_line, progress=_log)
    rows = [{
        "variant": v, "jump": f"{r.metrics.max_jump:.4f} ({r.metrics.max_jump_joint})",
        "tol": f"{r.metrics.mean_tolerated_force:.1f}", "exc": f"{r.metrics.worst_excursion:.4f}",
        "zmp": f"[{r.metrics.zmp_own_min:+.4f}, {r.metrics.zmp_own_max:+.4f}]",
        "solve": f"{float(r.solver.get('solve_time', float('nan'))):.2f}",
        "verified": "yes" if r.report.passed else "NO"} for v, r in result.results.items()]
    print(_table(rows, [("variant", "variant"), ("jump", "largest jump [rad]"),
                        ("tol", "mean tolerated force [N]"), ("exc", "worst excursion [m]"),
                        ("zmp", "own-force ZMP [m]"), ("solve", "solve [s]"), ("verified", "verified")]))
    print(f"\nreport: {result.report} (figures, metrics.csv and artifacts in {result.out}/; "
          f"postures rendered with {result.render_method})")
    # the pointwise table is only constrained at its entries; leaving the band between
    # them is a finding of the comparison, not a failure of the command
    ok = all(r.report.passed for v, r in result.results.items() if v != "pointwise")
    return 0 if ok else EXIT_VERIFY_FAILED


def cmd_sweep(args) -> int:
    from stsopt.files import prepare_output_dir
    from stsopt.report.compare import parse_sweep
    from stsopt.report.sweep import sweep

    if args.samples < 2:
        raise StsoptError(f"--samples {args.samples}: expected an integer >= 2 (default 2001)")
    grid: dict = {}
    fixed = []
    for item in args.set:
        one_fixed, swept = parse_sweep([item])
        if swept is None:
            fixed.append(item)
        elif swept[0] in grid:
            raise StsoptError(f"--set {item!r}: {swept[0]} is already swept")
        else:
            grid[swept[0]] = swept[1]
    if not grid:
        raise StsoptError("stsopt sweep: give at least one swept value list, e.g. --set zmp.delta=0.03,0.04,0.05")
    if len(grid) > 2:
        raise StsoptError(f"stsopt sweep: {len(grid)} swept settings ({', '.join(grid)}); expected one or two")
    problem = _load(args.problem, fixed, args.variant)
    if args.compile is not None:
        problem = problem.with_overrides({"solver.compile": args.compile})
    for key, values in grid.items():  # every value checked before any solve
        for v in values:
            problem.with_overrides({key: v})
    out = prepare_output_dir(Path(args.out))
    count = 1
    for values in grid.values():
        count *= len(values)
    _log(f"sweep: {count} problems ({' x '.join(f'{len(v)} {k}' for k, v in grid.items())}), "
         f"variant {problem.variant}, compile policy {problem.solver.compile}")
    result = sweep(problem, grid, verify_samples=args.samples, progress=_log)
    result.write_csv(out / "sweep.csv")
    result.plot(out / "sweep.png")
    ok = sum(p.solution.success and p.verified for p in result.points)
    print(f"{ok}/{len(result.points)} solved and verified; solves {result.solve_wall:.1f} s "
          f"({result.compiled_solves} compiled), dense checks {result.verify_wall:.1f} s; "
          f"table {out / 'sweep.csv'}, figure {out / 'sweep.png'}")
    return 0 if ok == len(result.points) else EXIT_VERIFY_FAILED


def cmd_bench(args) -> int:
    from stsopt.bench.bench import DEFAULT_PROBLEMS, PROBLEMS, QUICK, list_text, run_bench, select
    from stsopt.problem.settings import load_problem
    from stsopt.solver.adapters import SETTINGS, SOLVERS

    if args.list:
        print(list_text())
        return 0
    if args.out is None:
        raise StsoptError("--out DIR is required (or --list)")
    # --quick fills in what was not given explicitly
    quick = QUICK if args.quick else {"problems": DEFAULT_PROBLEMS, "solvers": None, "settings": None,
                                      "repeats": 1, "time_limit": 120.0}
    repeats = quick["repeats"] if args.repeats is None else args.repeats
    time_limit = quick["time_limit"] if args.time_limit is None else args.time_limit
    if repeats < 1:
        raise StsoptError(f"--repeats {repeats}: expected an integer >= 1")
    if not time_limit > 0:
        raise StsoptError(f"--time-limit {time_limit}: expected seconds > 0")
    problems = select(args.problems or quick["problems"], PROBLEMS, "problems")
    solvers = select(args.solvers or quick["solvers"], SOLVERS, "solvers")
    settings = select(args.settings or quick["settings"], SETTINGS, "settings")
    base = load_problem(args.problem or _default_problem_path())
    report = run_bench(base, Path(args.out), problems, solvers, settings, repeats=repeats,
                       time_limit=time_limit, progress=_log)
    print(f"report: {report}")
    return 0


def cmd_run(args) -> int:
    args.variants = None
    args.reuse = []
    args.no_render = False
    return cmd_compare(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="stsopt",
        description="Formulate, solve and verify joint-space reference manifolds q(s) for "
                    "humanoids that assist people (sit-to-stand).",
        epilog="Exit codes: 0 ok, 1 verification failed, 2 bad input, 3 infeasible or not converged.")
    parser.add_argument("--version", action="version", version=f"stsopt {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    def problem_args(p):
        p.add_argument("problem", nargs="?", metavar="PROBLEM",
                       help=_problem_help())
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a problem field, e.g. --set zmp.delta=0.04 (repeatable; "
                            "values in TOML syntax)")

    p = sub.add_parser("solve", help="solve one variant and write the manifold artifact",
                       description="Build and solve one variant of a problem, verify it densely "
                                   "and write the manifold artifact.")
    problem_args(p)
    p.add_argument("--variant", choices=["pointwise", "functional", "robust"],
                   help="pointwise lookup table, functional (Bernstein + standard cost) or robust "
                        "(Bernstein + robust cost); default: the problem's")
    p.add_argument("--out", metavar="FILE", help="manifold artifact to write (JSON)")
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
    p.add_argument("--save-infeasible", action="store_true",
                   help="write the artifact even when the problem is infeasible or the solver did not converge")
    p.add_argument("--samples", type=int, default=2001, help="s values of the dense check (default 2001)")
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser("verify", help="check a manifold densely in s",
                       description="Evaluate a manifold at many values of s with numeric Pinocchio "
                                   "and report the worst constraint violations.")
    p.add_argument("artifact", metavar="ARTIFACT", help="manifold artifact (JSON)")
    p.add_argument("--samples", type=int, default=2001, help="number of s values (default 2001)")
    p.add_argument("--zmp-tol", type=float, default=1.0, help="ZMP band excess tolerance [mm] (default 1)")
    p.add_argument("--hand-tol", type=float, default=1.0, help="hand excess tolerance [mm] (default 1)")
    p.add_argument("--limit-tol", type=float, default=1e-12,
                   help="joint-limit violation tolerance [rad] (default 1e-12)")
    p.set_defaults(func=cmd_verify)

    p = sub.add_parser("compare", help="solve, verify and compare the pointwise, functional and robust variants",
                       description="Solve (or reuse with --from) the variants of a problem, verify each "
                                   "densely and write DIR/report.md with metrics.csv, figures and artifacts. "
                                   "A --set value given as a comma-separated list (e.g. basis.n=5,7,11) "
                                   "sweeps that setting: one comparison per value plus a sweep table and plot.")
    problem_args(p)
    p.add_argument("--out", metavar="DIR", required=True, help="output folder (created if needed)")
    p.add_argument("--from", dest="reuse", nargs="+", default=[], metavar="ARTIFACT",
                   help="reuse these manifold artifacts instead of solving their variants")
    p.add_argument("--variants", metavar="LIST", help="comma-separated subset of pointwise,functional,robust "
                                                      "(default: all three)")
    p.add_argument("--no-render", action="store_true", help="skip the posture strip (MuJoCo rendering)")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("bench", help="benchmark NLP solvers and formulations on named problems",
                       description="Run every solver on every problem and accuracy setting, check each result "
                                   "independently and write DIR/results.csv (resumable) and DIR/report.md. "
                                   "Prints the expected duration first; everything takes hours, --quick "
                                   "about a minute.")
    p.add_argument("problem", nargs="?", metavar="PROBLEM",
                   help=f"base problem the named problems modify: a TOML file or a bundled problem name "
                        f"(default: {DEFAULT_PROBLEM}, shipped with stsopt)")
    p.add_argument("--list", action="store_true", help="list the problems, solvers and settings, then exit")
    p.add_argument("--quick", action="store_true",
                   help="a small set that takes about a minute (listed by --list); --problems, --solvers, "
                        "--settings, --repeats and --time-limit given with it override its choices")
    p.add_argument("--problems", nargs="+", metavar="NAME",
                   help="problem names (default: all but talos_robust_tiny)")
    p.add_argument("--solvers", nargs="+", metavar="NAME", help="solver names (default: all)")
    p.add_argument("--settings", nargs="+", metavar="NAME", help="accuracy settings (default: all)")
    p.add_argument("--repeats", type=int, default=None, help="repeats of each run (default 1)")
    p.add_argument("--time-limit", type=float, default=None,
                   help="seconds per solve; a run with a warm start solves twice (default 120)")
    p.add_argument("--out", metavar="DIR", help="output folder")
    p.set_defaults(func=cmd_bench)

    from stsopt.cli.export import add_export_parser
    from stsopt.cli.simulate import add_simulate_parser

    add_export_parser(sub)
    add_simulate_parser(sub)

    p = sub.add_parser("sweep", help="solve a grid of problem values (one NLP, one compiled solver, warm starts)",
                       description="Solve every combination of the swept values (--set key=v1,v2,... for one "
                                   "or two keys), verify each manifold densely and write sweep.csv and "
                                   "sweep.png (heat maps of objective, mean tolerated force and solve time).")
    problem_args(p)
    p.add_argument("--variant", choices=["functional", "robust"], help="variant to sweep (default: the problem's)")
    p.add_argument("--out", metavar="DIR", required=True, help="output folder (sweep.csv, sweep.png)")
    p.add_argument("--compile", dest="compile", action="store_true", default=None,
                   help="compile the NLP functions first and wait (default: the problem's solver.compile, "
                        "\"auto\": solve uncompiled until the background compile is done)")
    p.add_argument("--no-compile", dest="compile", action="store_false", help="never compile")
    p.add_argument("--samples", type=int, default=2001, help="s values of each dense check (default 2001)")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("run", help="the main job: the full comparison on a problem (default: Talos)",
                       description="Run the full comparison of the three variants on a problem and print "
                                   "where the report is (what `make run` does).")
    problem_args(p)
    p.add_argument("--out", metavar="DIR", default="out", help="output folder (default: out)")
    p.set_defaults(func=cmd_run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    args.command_line = _command_line(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except InfeasibleError as exc:
        print(f"stsopt: infeasible: {exc}", file=sys.stderr)
        return exc.exit_code
    except SolverError as exc:
        print(f"stsopt: not converged: {exc}", file=sys.stderr)
        return exc.exit_code
    except StsoptError as exc:
        print(f"stsopt: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("stsopt: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())


def cli_reference() -> str:
    """Markdown of every command's ``--help`` (docs/cli.md is checked against it)."""
    import os

    saved = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100"  # help text wraps at the terminal width
    try:
        parser = build_parser()
        parts = ["```text", parser.format_help().rstrip(), "```"]
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        for name, p in sub.choices.items():
            parts += ["", f"## stsopt {name}", "", "```text", p.format_help().rstrip(), "```"]
    finally:
        if saved is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = saved
    return "\n".join(parts)
