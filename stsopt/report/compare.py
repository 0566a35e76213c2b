"""Compare pointwise, functional and robust manifolds of one problem.

`compare` solves (or reuses) each variant, verifies it densely, computes the
metrics of `stsopt.analysis.metrics`, draws the figures of `stsopt.report.figures`
and writes `report.md`, `metrics.csv`, the PNGs and the artifacts into one
folder. `sweep` repeats that for each value of one setting and adds a table
and a plot of the metrics against it.
"""

from __future__ import annotations

import csv
import datetime as dt
import io
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stsopt.nlp.parameters import COMPARE_IGNORED
from stsopt.version import __version__
from stsopt.report import figures
from stsopt.errors import StsoptError, close_matches
from stsopt.files import prepare_output_dir, write_atomic
from stsopt.manifold.manifold import Manifold, load_manifold
from stsopt.analysis.metrics import ManifoldEvaluation, ManifoldMetrics, evaluate, manifold_metrics
from stsopt.problem.sections import VARIANTS
from stsopt.problem.settings import Problem
from stsopt.analysis.verify import VerifyReport, verify

TIMING_COLUMNS = ("build_time", "solve_time")


@dataclass
class VariantResult:
    """One variant of a comparison."""

    variant: str
    manifold: Manifold
    solver: dict
    report: VerifyReport
    metrics: ManifoldMetrics
    evaluation: ManifoldEvaluation
    artifact: Path
    reused: bool = False

    def row(self) -> dict[str, Any]:
        row = self.metrics.to_row()
        row.update({
            "status": self.solver.get("status", ""), "iterations": self.solver.get("iterations", ""),
            "objective": self.solver.get("objective", ""),
            "build_time": self.solver.get("build_time", ""), "solve_time": self.solver.get("solve_time", ""),
            "verified": self.report.passed, "dense_zmp_excess": self.report.zmp_excess,
            "dense_hand_excess": self.report.hand_excess, "artifact": self.artifact.name,
        })
        return row


@dataclass
class Comparison:
    """What `compare` produced."""

    out: Path
    results: dict[str, VariantResult]
    report: Path
    render_method: str
    files: list[Path] = field(default_factory=list)


def parse_variants(text: str | list[str] | None) -> list[str]:
    """`"pointwise,robust"` -> ["pointwise", "robust"]; unknown names are refused."""
    if text is None:
        return list(VARIANTS)
    items = text if isinstance(text, list) else [t.strip() for t in text.split(",")]
    items = [t for t in items if t]
    if not items:
        raise StsoptError(f"--variants: empty list; expected some of {', '.join(VARIANTS)}")
    for item in items:
        if item not in VARIANTS:
            raise StsoptError(f"--variants {item!r}: unknown variant; expected one of {', '.join(VARIANTS)} "
                              f"({close_matches(item, VARIANTS)})")
    return [v for v in VARIANTS if v in items]


def check_highlight(problem: Problem, names: list[str] | None = None) -> None:
    """Refuse a `joints.highlight` that is not an active joint (before anything is solved)."""
    wanted = problem.joints.highlight
    names = problem.joints.active if names is None else names
    if wanted and wanted not in names:
        raise StsoptError(f"joints.highlight = {wanted!r}: not an active joint ({close_matches(wanted, names)}); "
                          f"expected one of joints.pairs or joints.single, or '' (the largest jump)")


def _highlight(problem: Problem, results: dict[str, VariantResult], names: list[str]) -> str:
    wanted = problem.joints.highlight
    if wanted:
        check_highlight(problem, names)
        return wanted
    first = results.get("pointwise") or next(iter(results.values()))
    return first.metrics.max_jump_joint


#: Settings that may differ between a `--from` artifact and the problem: how it was solved, its
#: name and variant, and what only the figures use (derived from the one registry of values,
#: `stsopt.nlp.parameters.COMPARE_IGNORED`).
IGNORED_SETTINGS = COMPARE_IGNORED


def _flat(data: dict, prefix: str = "") -> dict[str, Any]:
    out = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and name != "robot.posture" and name != "solver.options":
            out.update(_flat(value, name + "."))
        else:
            out[name] = value
    return out


def settings_differences(problem: Problem, manifold: Manifold) -> list[str]:
    """`key: artifact value vs problem value` for each setting where a manifold's problem and `problem` differ.

    The manifold's variant, name, solver and figure-only settings (`IGNORED_SETTINGS`) are not compared;
    the cost kind is compared as the variant resolves it.
    """
    from stsopt.problem.settings import problem_from_dict

    stored = manifold.payload.get("problem")
    if not isinstance(stored, dict):
        return ["the artifact holds no problem settings"]
    try:
        theirs = problem_from_dict(stored, source="artifact")
    except StsoptError as exc:
        return [f"its settings are invalid here ({exc})"]
    try:
        mine = problem.with_variant(theirs.variant)
    except StsoptError as exc:
        return [f"the problem has no {theirs.variant} variant ({exc})"]
    a, b = _flat(theirs.to_dict()), _flat(mine.to_dict())
    diffs = [f"{k} = {a.get(k)!r} in the artifact, {b.get(k)!r} in the problem" for k in sorted(set(a) | set(b))
             if k not in IGNORED_SETTINGS and k != "cost.kind" and a.get(k) != b.get(k)]
    if theirs.cost_kind != mine.cost_kind:
        diffs.append(f"cost {theirs.cost_kind} in the artifact, {mine.cost_kind} in the problem")
    return diffs


def solve_variants(problem: Problem, variants: list[str], out: Path, reuse: dict[str, Manifold] | None = None,
                   progress: Callable[[str], None] = print,
                   solved: dict[str, Manifold] | None = None) -> dict[str, VariantResult]:
    """Solve (or reuse) each variant, save its artifact, verify and evaluate it.

    Args:
        reuse: manifolds given by the user (`--from`), reported as reused.
        solved: manifolds this run already solved (e.g. by a sweep).
    """
    from stsopt.solver.solve import raise_for_status, solve_problem

    reuse = reuse or {}
    solved = solved or {}
    results = {}
    for variant in variants:
        path = out / f"{problem.name}_{variant}.json"
        if variant in solved:
            manifold = solved[variant]
            solver = dict(manifold.payload.get("solver", {}))
            reused = False
        elif variant in reuse:
            manifold = reuse[variant]
            solver = dict(manifold.payload.get("solver", {}))
            progress(f"[{variant}] reusing the given artifact")
            reused = True
        else:
            progress(f"[{variant}] solving {problem.name} ...")
            variant_problem = problem.with_variant(variant)
            nlp, solution = solve_problem(variant_problem)
            progress(f"[{variant}] {solution.status}: {solution.iterations} iterations, "
                     f"build {solution.build_time:.2f} s, solve {solution.solve_time:.2f} s")
            raise_for_status(variant_problem, solution)
            manifold = Manifold.from_solution(nlp, solution)
            solver = {**solution.summary(), "stats": solution.stats}
            reused = False
        manifold.save(path)
        progress(f"[{variant}] verifying densely and computing metrics ...")
        report = verify(manifold)
        evaluation = evaluate(manifold)
        results[variant] = VariantResult(variant, manifold, solver, report, manifold_metrics(manifold, evaluation),
                                         evaluation, path, reused)
    return results


def csv_text(rows: list[dict]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _fmt_csv(v) for k, v in row.items()})
    return buf.getvalue()


def _fmt_csv(v):
    if isinstance(v, float):
        return repr(v)
    return v


METRIC_TABLE = [
    ("variant", "variant", "{}"),
    ("max_jump", "largest jump [rad]", "{:.4f}"),
    ("max_jump_joint", "at joint", "{}"),
    ("total_variation", "total variation [rad]", "{:.3f}"),
    ("zmp_own_min", "ZMP own min [m]", "{:+.4f}"),
    ("zmp_own_max", "ZMP own max [m]", "{:+.4f}"),
    ("mean_tolerated_force", "mean tolerated force [N]", "{:.1f}"),
    ("mean_tolerated_fraction", "of f_max", "{:.1%}"),
    ("worst_excursion", "worst excursion [m]", "{:.4f}"),
    ("max_hand_displacement", "max hand displ. [m]", "{:.4f}"),
    ("limit_margin", "limit margin [rad]", "{:.4f}"),
    ("status", "status", "{}"),
    ("iterations", "iter", "{}"),
    ("build_time", "build [s]", "{:.2f}"),
    ("solve_time", "solve [s]", "{:.2f}"),
    ("verified", "verified", "{}"),
]


def _cell(fmt: str, value) -> str:
    try:
        return fmt.format(value)
    except (ValueError, TypeError):
        return str(value)


def markdown_table(rows: list[dict], columns=METRIC_TABLE) -> str:
    head = "| " + " | ".join(title for _, title, _ in columns) + " |"
    sep = "|" + "|".join("---" for _ in columns) + "|"
    body = ["| " + " | ".join(_cell(fmt, row.get(key, "")) for key, _, fmt in columns) + " |" for row in rows]
    return "\n".join([head, sep, *body])


def compare(problem: Problem, out: Path, variants: list[str] | None = None, reuse: list[Path] | None = None,
            render: bool = True, command: str = "", progress: Callable[[str], None] = print,
            solved: dict[str, Manifold] | None = None, simulation: str | None = None) -> Comparison:
    """Solve/reuse, verify, measure and report the variants of `problem` into `out`.

    Args:
        solved: variants already solved by the caller (a sweep), by variant name.
        simulation: the subfolder of `out` the caller simulates the artifacts into right after
            (`stsopt run`): report.md links its summary, results and figures.
    """
    variants = parse_variants(variants)
    check_highlight(problem)
    given: dict[str, Manifold] = {}
    for path in reuse or []:
        m = load_manifold(path)
        if m.variant in given:
            raise StsoptError(f"--from {path}: a {m.variant} artifact was already given")
        differences = settings_differences(problem, m)
        if differences:
            raise StsoptError(f"--from {path}: solved with other settings than the problem's "
                              f"({'; '.join(differences)}); give the same PROBLEM and --set values, or solve "
                              f"that variant again (leave the artifact out)")
        given[m.variant] = m
        if m.variant not in variants:
            variants = [v for v in VARIANTS if v in variants or v == m.variant]
    out = prepare_output_dir(Path(out))
    results = solve_variants(problem, variants, out, given, progress, solved=solved)
    names = next(iter(results.values())).manifold.joint_names
    highlight = _highlight(problem, results, names)
    evals = {v: r.evaluation for v, r in results.items()}
    f_max = problem.force.f_max
    band = problem.zmp.band
    # the foot edges as the build filled them in (from the robot's feet when the problem gives none)
    feet = next(iter(results.values())).manifold.payload["problem"]["zmp"]["foot_edges"]
    progress("drawing figures ...")
    files = [
        figures.joint_angles(evals, names, f_max, highlight, out / "joint_angles.png"),
        figures.zmp_own_force(evals, band, feet, f_max, out / "zmp_own_force.png"),
        figures.stability_maps(evals, band, f_max, out / "stability_maps.png"),
    ]
    method, reason = "none", "posture strip not requested (--no-render)"
    if render:
        from stsopt.report.render import render_postures

        progress("rendering postures ...")
        views = {v: render_postures(r.manifold) for v, r in results.items()}
        first = next(iter(views.values()))
        method, reason = first.method, first.reason
        files.append(figures.posture_strip(views, band, out / "postures.png"))
    rows = [r.row() for r in results.values()]
    write_atomic(out / "metrics.csv", csv_text(rows))
    files.append(out / "metrics.csv")
    report = out / "report.md"
    text = _report_text(problem, results, rows, files, highlight, method, reason, command)
    write_atomic(report, text + (simulation_section(simulation) if simulation else ""))
    return Comparison(out=out, results=results, report=report, render_method=method, files=files)


def simulation_section(folder: str) -> str:
    """The report's section on the MuJoCo check that `stsopt run` writes into `folder` (relative links)."""
    return "\n".join([
        "", "## Physics check in MuJoCo", "",
        f"The conditional, robust and functional artifacts under human pulls in MuJoCo (`stsopt simulate`, "
        f"docs/simulation.md of stsopt): [{folder}/summary.md]({folder}/summary.md) (counts and settings), "
        f"[{folder}/results.csv]({folder}/results.csv) (one row per rollout).", "",
        f"![simulation grid]({folder}/grid.png)", "",
        "Success per cell of peak force M and rise time h, one panel per manifold, the frozen default posture last.",
        "", f"![time series]({folder}/timeseries.png)", "",
        "One cell over time: force, s, joints, CoP and static ZMP, trunk pitch.", ""])


def variant_settings(problem: Problem, variant: str) -> dict[str, str]:
    """What one variant of `problem` was solved with: its basis, cost and sample counts (the
    pointwise table: one entry per manifold sample, constrained at its entries only; the standard
    cost: the ZMP at the own force only, no force samples)."""
    p = problem.with_variant(variant)
    pointwise = variant == "pointwise"
    constraint = p.manifold_samples if pointwise else p.sampling.constraint_samples
    return {
        "variant": variant,
        "basis": f"{p.basis_kind} n = {p.basis_size}",
        "cost": p.cost_kind,
        "manifold": str(p.manifold_samples),
        "constraint": f"{constraint}" + (" (its entries)" if pointwise else ""),
        "force": "- (own force only)" if p.cost_kind == "standard" else str(p.force_samples),
    }


#: the columns of the per-variant settings table of report.md: (key of `variant_settings`, title)
SETTINGS_COLUMNS = [("variant", "variant"), ("basis", "basis"), ("cost", "cost"), ("manifold", "manifold samples"),
                    ("constraint", "constraint samples"), ("force", "force samples")]


def variant_settings_table(problem: Problem, variants: list[str]) -> str:
    """The Markdown table of `variant_settings` for each variant."""
    rows = [variant_settings(problem, v) for v in variants]
    return markdown_table(rows, [(key, title, "{}") for key, title in SETTINGS_COLUMNS])


def _report_text(problem, results, rows, files, highlight, method, reason, command) -> str:
    p = problem
    lines = [
        f"# Manifold comparison: {p.name}",
        "",
        f"Generated by stsopt {__version__} on {dt.datetime.now(dt.timezone.utc):%Y-%m-%d %H:%M UTC}"
        + (f" with `{command}`." if command else "."),
        "",
        f"Robot `{p.robot.name}`; f_max = {p.force.f_max:g} N; band [{p.zmp.band[0]:+g}, {p.zmp.band[1]:+g}] m; "
        f"hand radius {p.hands.radius:g} m; ZMP model {p.zmp.model}; limits on {p.limits.mode}.",
        "",
        variant_settings_table(p, list(results)),
        "",
        "## Metrics",
        "",
        markdown_table(rows),
        "",
        "Definitions: `docs/metrics.md` of stsopt. Largest jump: between neighbouring manifold "
        "samples; tolerated force: length of the forces p in [0, f_max] for which the static ZMP at "
        "that posture stays in the band, averaged over s; worst excursion: largest distance of the "
        "static ZMP beyond the band over all (s, p). Raw values: [metrics.csv](metrics.csv).",
        "",
        "## Largest jump and total variation per joint [rad]",
        "",
        "| joint | " + " | ".join(f"{v} jump | {v} variation" for v in results) + " |",
        "|---|" + "---|---|" * len(results),
    ]
    for name in next(iter(results.values())).manifold.joint_names:
        cells = []
        for r in results.values():
            cells += [f"{r.metrics.per_joint_jump[name]:.4f}", f"{r.metrics.per_joint_variation[name]:.3f}"]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    captions = {
        "joint_angles.png": f"Joint angle against the applied force for each variant, one panel per active "
                            f"joint, a left/right pair that mirrors each other in every variant drawn once and "
                            f"titled with both names; `{highlight}` highlighted (the paper's Fig. 3a).",
        "zmp_own_force.png": "Static ZMP at the own force f = s f_max, with the support band and the foot edges "
                             "(the paper's Fig. 3b).",
        "stability_maps.png": "Static ZMP over (manifold position s, applied force p); black contours are the "
                              "band edges: the region between them is where a posture tolerates the force.",
        "postures.png": f"The robot at s = 0, 0.25, 0.5, 0.75, 1 seen from the side, with CoM, ZMP and hand path. "
                        f"Rendering: **{method}**" + (f" ({reason})" if reason else " (MuJoCo offscreen, robot meshes)")
                        + ".",
    }
    lines += ["", "## Figures", ""]
    for f in files:
        if f.suffix == ".png":
            lines += [f"![{f.stem}]({f.name})", "", captions.get(f.name, ""), ""]
    if method == "none":
        lines += [f"Posture strip: {reason}.", ""]
    lines += ["## Artifacts", ""]
    for r in results.values():
        lines.append(f"- [{r.artifact.name}]({r.artifact.name}): {r.variant}"
                     + (" (reused from --from)" if r.reused else "")
                     + f", dense check {'passed' if r.report.passed else 'FAILED'} "
                       f"(ZMP excess {r.report.zmp_excess * 1e3:.3f} mm, hand excess {r.report.hand_excess * 1e3:.3f} mm)")
    return "\n".join(lines) + "\n"


# Sweeps ----------------------------------------------------------------------
#: Largest number of values of one swept setting (compare --set k=v1,v2,... and each key of stsopt sweep).
MAX_SWEEP_VALUES = 50


def _same(a, b) -> bool:
    """Equal sweep values (`1` and `1.0` too; `true` and `1` are different settings)."""
    return type(a) is type(b) and a == b or (isinstance(a, (int, float)) and isinstance(b, (int, float))
                                               and not isinstance(a, bool) and not isinstance(b, bool) and a == b)


def parse_sweep(sets: list[str]) -> tuple[dict[str, Any], tuple[str, list[Any]] | None]:
    """Split `--set` items into fixed overrides and at most one sweep `key=v1,v2,...`."""
    from stsopt.problem.loading import parse_override

    fixed: dict[str, Any] = {}
    sweep: tuple[str, list[Any]] | None = None
    for item in sets:
        key, raw = (item.split("=", 1) + [""])[:2] if "=" in item else (item, None)
        if raw is None:
            parse_override(item)  # raises the standard message
        raw = raw.strip()
        is_list = "," in raw and not raw.startswith(("[", "{", '"', "'"))
        if raw == "" or (is_list and not [t for t in raw.split(",") if t.strip()]):
            raise StsoptError(f"--set {item!r}: empty sweep list; expected key=value or key=v1,v2,...")
        if is_list:
            if sweep is not None:
                raise StsoptError(f"--set {item!r}: only one setting can be swept (already sweeping {sweep[0]})")
            tokens = [t.strip() for t in raw.split(",")]
            if "" in tokens:
                raise StsoptError(f"--set {item!r}: empty value in the sweep list (a stray comma?); expected "
                                  f"key=v1,v2,...")
            values = [parse_override(f"{key}={t}")[1] for t in tokens]
            for i, v in enumerate(values):
                if any(_same(v, w) for w in values[:i]):
                    raise StsoptError(f"--set {item!r}: {tokens[i]} is swept twice; expected distinct values")
            if len(values) > MAX_SWEEP_VALUES:
                raise StsoptError(f"--set {item!r}: {len(values)} values; expected at most {MAX_SWEEP_VALUES} "
                                  f"(each value is a full solve)")
            sweep = (key.strip(), values)
        else:
            k, v = parse_override(item)
            fixed[k] = v
    return fixed, sweep


def _slug(value) -> str:
    text = str(value)
    return "".join(c if c.isalnum() or c in ".-" else "_" for c in text)


def run_sweep(problem: Problem, key: str, values: list[Any], out: Path, variants: list[str] | None = None,
              render: bool = False, command: str = "", progress: Callable[[str], None] = print) -> Path:
    """Compare the variants for each value of `key`; write the sweep table, plot and report."""
    from stsopt.solver.solve import raise_for_status
    from stsopt.report.sweep import sweep

    problems = [problem.with_overrides({key: v}) for v in values]  # validate every value first
    parse_variants(variants)
    for p in problems:
        check_highlight(p)
    out = prepare_output_dir(Path(out))
    # the functional and robust variants go through the sweep engine: one NLP
    # structure and one compiled solver per variant when only values change,
    # each solve warm-started from its neighbour's (the pointwise table is
    # solved entry by entry by compare itself)
    solved: dict[int, dict[str, Manifold]] = {i: {} for i in range(len(values))}
    for variant in [v for v in parse_variants(variants) if v != "pointwise"]:
        progress(f"[{variant}] solving {len(values)} values of {key} ...")
        result = sweep(problem.with_variant(variant), {key: values}, verify_samples=201)
        for i, point in enumerate(result.points):
            raise_for_status(problems[i].with_variant(variant), point.solution)
            solved[i][variant] = point.manifold
    rows = []
    sub_reports = []
    for i, (value, p) in enumerate(zip(values, problems)):
        progress(f"== {key} = {value}")
        sub = out / f"{_slug(key)}={_slug(value)}"
        result = compare(p, sub, variants=variants, render=render, command=command, progress=progress,
                         solved=solved[i])
        sub_reports.append((value, result.report.relative_to(out)))
        for r in result.results.values():
            rows.append({"key": key, "value": str(value), **r.row()})
    write_atomic(out / "sweep.csv", csv_text(rows))
    figures.sweep_plot(key, values, rows, out / "sweep.png")
    columns = [("value", key, "{}")] + METRIC_TABLE
    text = [f"# Sweep of `{key}`: {problem.name}", "",
            f"Generated by stsopt {__version__}" + (f" with `{command}`." if command else "."), "",
            f"Values: {', '.join(str(v) for v in values)}. Each value has its own full comparison report:", ""]
    text += [f"- `{key} = {v}`: [{path}]({path.as_posix()})" for v, path in sub_reports]
    text += ["", "## Metrics against the setting", "", markdown_table(rows, columns), "",
             "![sweep](sweep.png)", "", "Raw values: [sweep.csv](sweep.csv).", ""]
    report = out / "report.md"
    write_atomic(report, "\n".join(text))
    return report


def comparable_metrics(path: Path) -> list[dict]:
    """metrics.csv without the timing columns (for reproducibility checks)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]

