"""`stsopt compare` (the variants side by side, or a sweep of one setting) and `stsopt run` (the main job)."""

from __future__ import annotations

import argparse
from pathlib import Path

from stsopt.cli.common import EXIT_VERIFY_FAILED, add_problem_args, load, log, table
from stsopt.errors import StsoptError
from stsopt.folders import output_folder
from stsopt.problem.sections import VARIANTS

#: the variants `stsopt run` simulates, in the order of the grid figure (the frozen reference is added)
SIMULATED = ("conditional", "robust", "functional")
#: the grid of `stsopt run`'s MuJoCo check: 3 peak forces x 3 rise times
RUN_GRID = "M=100:200:3,h=1:4:3"


def add_compare_parser(subparsers) -> argparse.ArgumentParser:
    """Add the `compare` command to the `stsopt` sub-commands."""
    p = subparsers.add_parser(
        "compare", help="solve, verify and compare the variants (pointwise, functional, robust, conditional)",
        description="Solve (or reuse with --from) the variants of a problem, verify each "
                    "densely and write DIR/report.md with metrics.csv, figures and artifacts. "
                    "A --set value given as a comma-separated list (e.g. basis.n=5,7,11) "
                    "sweeps that setting: one comparison per value plus a sweep table and plot "
                    "(distinct values, no empty item, at most 50). "
                    "--variants and --from combine: the report holds the --variants (default: all four) "
                    "plus the variant of each --from artifact; a variant with an artifact is reused, the "
                    "others are solved. Each --from artifact must have been solved with the problem's "
                    "settings (PROBLEM and --set; the solver and figure-only settings may differ), or it "
                    "is refused before anything is solved.")
    add_problem_args(p)
    p.add_argument("--out", metavar="DIR", required=True,
                   help="output folder (created if needed), replaced as a whole when the run succeeds: your own "
                        "files there stay, a file of yours named like one compare writes is refused")
    p.add_argument("--from", dest="reuse", nargs="+", default=[], metavar="ARTIFACT",
                   help="reuse these manifold artifacts instead of solving their variants (one per "
                        "variant; their variants are added to --variants; same settings as the problem)")
    p.add_argument("--variants", metavar="LIST", help="comma-separated subset of pointwise,functional,robust,"
                                                      "conditional to report (default: all four); those without "
                                                      "a --from artifact are solved")
    p.add_argument("--no-render", action="store_true", help="skip the posture strip (MuJoCo rendering)")
    p.add_argument("--video", action="store_true",
                   help="also write DIR/sweep_VARIANT.mp4 per variant: q(s) for s from 0 to 1 and back in 4 s, "
                        "with the static ZMP, band, foot edges, hand force arrows and a caption (MuJoCo offscreen, "
                        "MUJOCO_GL=egl; not with a sweep)")
    p.set_defaults(func=cmd_compare)
    return p


def add_run_parser(subparsers) -> argparse.ArgumentParser:
    """Add the `run` command (the full comparison with its defaults) to the `stsopt` sub-commands."""
    variants = ", ".join(VARIANTS)
    p = subparsers.add_parser("run", help="the main job: the full comparison on a problem (default: Talos) and a "
                                          "small MuJoCo check",
                              description=f"Run the full comparison of the {len(VARIANTS)} variants ({variants}) on "
                                          f"a problem, then simulate the {', '.join(SIMULATED)} artifacts in MuJoCo "
                                          f"on a small grid of human pulls into DIR/sim (linked from "
                                          f"DIR/report.md), and print where the report is (what `make run` does).")
    add_problem_args(p)
    p.add_argument("--out", metavar="DIR", default="out", help="output folder (default: out)")
    p.add_argument("--sim-grid", metavar="GRID", default=RUN_GRID,
                   help=f"the grid of stsopt simulate (default: {RUN_GRID}, 9 cells)")
    p.add_argument("--no-sim", action="store_true", help="skip the MuJoCo check (report without DIR/sim)")
    p.set_defaults(func=cmd_run)
    return p


def cmd_compare(args) -> int:
    """Run `stsopt compare`: 0 when every variant but the pointwise table verifies, else 1."""
    from stsopt.report.compare import compare, parse_sweep, parse_variants, run_sweep

    fixed, sweep = parse_sweep(args.set)
    variants = parse_variants(args.variants)
    problem = load(args.problem)
    if fixed:
        problem = problem.with_overrides(fixed)
    out = Path(args.out)
    render = not args.no_render
    if getattr(args, "video", False):
        from stsopt.view.video import video_unavailable

        if sweep is not None:
            raise StsoptError("--video writes one sweep-over-s video per variant; not with a sweep of --set values")
        if problem.dims == 2:
            raise StsoptError("--video: the sweep-over-s video is made for 1-D problems; this one is 2-D "
                              "(force.vertical): use stsopt view on its artifacts")
        if video_unavailable():
            raise StsoptError(f"--video: {video_unavailable()}")
    if sweep is not None:
        if problem.dims == 2:
            raise StsoptError(f"--set {sweep[0]}=...: a comparison sweep is for 1-D problems; for a 2-D problem "
                              f"(force.vertical) use `stsopt sweep` with the same --set")
        if args.reuse:
            raise StsoptError("--from cannot be combined with a sweep (each value needs its own solve)")
        key, values = sweep
        with output_folder(out, "compare", inputs=[args.problem] if args.problem else [],
                           claims=["report.md", "sweep.csv", "sweep.png"], log=log) as stage:
            report = run_sweep(problem, key, values, stage, variants=variants, render=render,
                               command=args.command_line, progress=log)
        print(f"sweep of {key} over {len(values)} values: report in {out / report.relative_to(stage)}")
        return 0
    if problem.dims == 2:
        return _compare_surface(args, problem, out, variants if args.variants else None)
    with output_folder(out, "compare", inputs=[*args.reuse, *([args.problem] if args.problem else [])],
                       claims=["report.md", "metrics.csv"], log=log) as stage:
        simulation = "sim" if getattr(args, "simulate_after", False) and problem.dims == 1 else None
        result = compare(problem, stage, variants=variants, reuse=[Path(p) for p in args.reuse],
                         render=render, command=args.command_line, progress=log, simulation=simulation)
        if getattr(args, "video", False):
            _sweep_videos(result, stage)
    rows = [{
        "variant": v, "jump": f"{r.metrics.max_jump:.4f} ({r.metrics.max_jump_joint})",
        "tol": f"{r.metrics.mean_tolerated_force:.1f}", "exc": f"{r.metrics.worst_excursion:.4f}",
        "zmp": f"[{r.metrics.zmp_own_min:+.4f}, {r.metrics.zmp_own_max:+.4f}]",
        "solve": f"{float(r.solver.get('solve_time', float('nan'))):.2f}",
        "verified": "yes" if r.report.passed else "NO"} for v, r in result.results.items()]
    print(table(rows, [("variant", "variant"), ("jump", "largest jump [rad]"),
                       ("tol", "mean tolerated force [N]"), ("exc", "worst excursion [m]"),
                       ("zmp", "own-force ZMP [m]"), ("solve", "solve [s]"), ("verified", "verified")]))
    print(f"\nreport: {out / result.report.name} (figures, metrics.csv and artifacts in {out}/; "
          f"postures rendered with {result.render_method})")
    # the pointwise table is only constrained at its entries; leaving the band between
    # them is a finding of the comparison, not a failure of the command
    ok = all(r.report.passed for v, r in result.results.items() if v != "pointwise")
    if simulation:
        code = _simulate(args, [out / result.results[v].artifact.name for v in SIMULATED], out / simulation)
        if code:
            return code
    return 0 if ok else EXIT_VERIFY_FAILED


def _simulate(args, artifacts: list[Path], out: Path) -> int:
    """`stsopt simulate ARTIFACTS --grid --out` (the MuJoCo check of `stsopt run`), parsed like the command."""
    from stsopt.cli.simulate import add_simulate_parser

    parser = argparse.ArgumentParser(prog="stsopt")
    add_simulate_parser(parser.add_subparsers(dest="command"))
    sim_args = parser.parse_args(["simulate", *map(str, artifacts), "--grid", args.sim_grid, "--out", str(out)])
    sim_args.command_line = f"stsopt simulate {' '.join(map(str, artifacts))} --grid {args.sim_grid} --out {out}"
    log(f"[run] MuJoCo check: {sim_args.command_line}")
    return sim_args.func(sim_args)


def _compare_surface(args, problem, out: Path, variants: list[str] | None) -> int:
    """`compare` of a 2-D problem: each variant in 2-D and in 1-D, mapped over the force box."""
    from stsopt.report.surface import compare_surface

    if args.reuse:
        raise StsoptError("--from: not supported for a 2-D problem (force.vertical); its variants are solved")
    variants = variants or ["functional", "robust", "conditional"]
    if "pointwise" in variants:
        raise StsoptError("--variants pointwise: a 2-D manifold has no pointwise table; expected functional, "
                          "robust or conditional")
    with output_folder(out, "compare", inputs=[args.problem] if args.problem else [],
                       claims=["report.md", "metrics.csv"], log=log) as stage:
        result = compare_surface(problem, stage, variants, command=args.command_line, progress=log)
    print(table([{"m": r["manifold"], "box": f"{100 * r['in_band']:.1f}%", "exc": f"{r['worst_excess_m']:.4f}",
                  "solve": f"{r['solve_time_s']:.2f}", "verified": "yes" if r["verified"] else "NO"}
                 for r in result["rows"]],
                [("m", "manifold"), ("box", "force box in band"), ("exc", "worst excess [m]"),
                 ("solve", "solve [s]"), ("verified", "verified")]))
    print(f"\nreport: {out / result['report'].name} (force-box maps, metrics.csv and artifacts in {out}/)")
    return 0 if result["verified"] else EXIT_VERIFY_FAILED


def _sweep_videos(result, out: Path) -> None:
    """`--video`: DIR/sweep_VARIANT.mp4 of each variant (skipped with a message without a GL stack)."""
    from stsopt.view.video import sweep_video

    for variant, r in result.results.items():
        path, reason, stats = sweep_video(r.manifold, out / f"sweep_{variant}.mp4", label=variant)
        if path is None:
            log(f"[compare] --video skipped: {reason}")
            return
        log(f"[compare] {path.name}: {stats.frames} frames, rendered in {stats.render_time:.1f} s, encoded in "
            f"{stats.encode_time:.1f} s")


def cmd_run(args) -> int:
    """Run `stsopt run`: `stsopt compare` of every variant, rendered, nothing reused, then (unless
    `--no-sim`) `stsopt simulate` of the conditional, robust and functional artifacts into DIR/sim."""
    from stsopt.cli.simulate import parse_grid

    if not args.no_sim:
        parse_grid(args.sim_grid)  # a bad grid is refused before anything is solved
    args.variants = None
    args.reuse = []
    args.no_render = False
    args.simulate_after = not args.no_sim
    return cmd_compare(args)
