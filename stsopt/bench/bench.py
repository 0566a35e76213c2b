"""``stsopt bench``: solvers and formulations on named problems, checked independently.

In the manner of qpsolvers/qpbenchmark: named problems and solvers, named
accuracy settings; a run *succeeds* when the solver reports success AND the
independently computed constraint violation is within the setting's
tolerance AND the objective is within the setting's relative tolerance of the
best verified objective on that problem. Times are aggregated with the shifted
geometric mean (shift 10 s, failures charged the time limit), normalised so
that the best solver is 1.0, and plotted as performance profiles. Results are
one CSV row per problem x solver x settings x repeat; an interrupted run
resumes where it stopped.
"""

from __future__ import annotations

import csv
import datetime as dt
import io
import math
import os
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stsopt.version import __version__
from stsopt.nlp.builder import ManifoldNLP, build
from stsopt.errors import StsoptError, close_matches
from stsopt.files import prepare_output_dir, write_atomic
from stsopt.problem.settings import Problem
from stsopt.solver.adapters import BASELINE, SETTINGS, SOLVERS, Solver

#: Benchmark problems: name -> (description, overrides of the default Talos problem).
PROBLEMS: dict[str, tuple[str, dict]] = {
    "talos_robust": ("robust variant, paper settings", {"variant": "robust"}),
    "talos_functional": ("functional variant, paper settings", {"variant": "functional"}),
    "talos_robust_unregularized": ("robust, cost.regularization = 0 (the paper's cost alone)",
                                   {"variant": "robust", "cost.regularization": 0.0}),
    "talos_robust_n7": ("robust, 7 control points", {"variant": "robust", "basis.n": 7}),
    "talos_robust_n15": ("robust, 15 control points", {"variant": "robust", "basis.n": 15}),
    "talos_robust_m41": ("robust, 41 manifold samples", {"variant": "robust", "sampling.manifold_samples": 41}),
    "talos_robust_p101": ("robust, 101 force samples", {"variant": "robust", "sampling.force_samples": 101}),
    "talos_robust_tiny": ("robust, 4 control points, 6/11/5 samples (for quick checks and tests)",
                          {"variant": "robust", "basis.n": 4, "sampling.manifold_samples": 6,
                           "sampling.constraint_samples": 11, "sampling.force_samples": 5}),
}
#: Problems run when --problems is not given (the tiny one is for tests).
DEFAULT_PROBLEMS = [p for p in PROBLEMS if not p.endswith("_tiny")]
#: A neighbouring problem of the same size whose solution warm-starts the warm runs.
NEIGHBOURS = {"talos_robust": "talos_functional", "talos_functional": "talos_robust"}
SHIFT = 10.0  # [s], shifted geometric mean

#: ``stsopt bench --quick``: a small set that finishes in about a minute on a 2-core machine (docs/bench.md).
#: ``ipopt_compiled`` is left out: its cold compile alone takes 12-30 s per problem. The SLSQP runs on
#: talos_robust stop at the time limit. Explicit --problems/--solvers/... override these entries.
QUICK: dict = {"problems": ["talos_robust", "talos_functional"],
               "solvers": ["ipopt", "slsqp_exact", "slsqp_fd"],
               "settings": ["default"], "repeats": 2, "time_limit": 4.0}

#: Typical wall time [s] of one (cold solve, warm solve) of each solver at the default settings, for the
#: estimate ``stsopt bench`` prints before it starts. Measured once with ``run_one`` (time limit 60 s) on
#: 2026-12-13 on the 2-core Xeon of docs/bench.md with other jobs running: the median over the seven
#: default problems (warm: over talos_robust and talos_functional, the two with a neighbour), except
#: sqpmethod_qrqp (talos_robust; 42 s cold on talos_robust_n7) and feasiblesqpmethod (talos_robust: the
#: cold solve stops at once, no feasible start; the warm one ran 423 s). 60 = stopped by that time limit.
#: Other settings and machines differ: the estimate is a rough guide, not a prediction.
TYPICAL_SOLVE: dict[str, tuple[float, float]] = {
    "ipopt": (0.43, 0.53),
    "ipopt_lbfgs": (10.2, 4.5),
    "ipopt_compiled": (0.09, 0.23),  # plus COMPILE_TIME once per problem
    "sqpmethod_qrqp": (104.0, 125.0),
    "sqpmethod_qpoases": (21.6, 11.0),
    "sqpmethod_osqp": (0.96, 0.60),
    "feasiblesqpmethod": (0.01, 423.0),
    "slsqp_exact": (14.8, 14.7),
    "slsqp_fd": (34.2, 18.4),
    "trust_constr": (60.0, 60.0),  # 40 s when it converged within the limit
}
#: Solvers whose adapter passes no time limit (CasADi's SQP methods): charged their typical time, uncapped.
UNCAPPED = {"sqpmethod_qrqp", "sqpmethod_qpoases", "sqpmethod_osqp", "feasiblesqpmethod"}
#: The rest of a run [s]: solver construction and the independent check (same measurement).
RUN_OVERHEAD = 0.1
#: ``ipopt_compiled``: generating and compiling the NLP functions, once per NLP structure with a cold
#: cache [s] (same measurement: 12 s for most problems, 20-30 s for the first ones under load).
COMPILE_TIME = 15.0
#: Building a problem's NLPs (lifted and compact) and, for a problem with a neighbour, solving the
#: neighbour for the warm starts [s] (same measurement: 0.1-2.4 s).
PROBLEM_BUILD = 1.0

COLUMNS = ["problem", "solver", "settings", "repeat", "status", "solver_success", "success", "status_agrees",
           "iterations", "build_time", "solve_time", "function_time", "solver_time", "warm_time",
           "warm_iterations", "objective", "violation", "best_objective", "reason"]


def shifted_geometric_mean(times, shift: float = SHIFT) -> float:
    """exp(mean(log(t + shift))) - shift."""
    t = np.asarray(times, dtype=float)
    return float(np.exp(np.mean(np.log(t + shift))) - shift)


def performance_profile(times: dict[str, list[float]], taus: np.ndarray) -> dict[str, np.ndarray]:
    """Fraction of problems each solver solves within tau times the best solver's time.

    Args:
        times: solver -> time per problem (same problem order), ``inf`` for a failure.
    """
    matrix = np.array([times[s] for s in times], dtype=float)  # solvers x problems
    best = np.min(matrix, axis=0)
    ratios = np.where(np.isfinite(best)[None, :], matrix / np.where(np.isfinite(best), best, 1.0), np.inf)
    return {s: np.array([(ratios[i] <= tau).mean() for tau in taus]) for i, s in enumerate(times)}


def performance_profiles(times: dict[str, list[float]], path: Path, title: str = "") -> Path:
    """Figure: fraction of problems solved within tau times the best solver's time (log tau axis)."""
    import matplotlib.pyplot as plt

    from stsopt.files import save_figure
    from stsopt.report.figures import DPI, RC

    taus = np.logspace(0, 4, 400)
    prof = performance_profile(times, taus)
    with plt.rc_context(RC):
        fig, ax = plt.subplots(figsize=(3.5, 2.6))
        for solver, frac in prof.items():
            ax.step(taus, frac, where="post", label=solver, linewidth=1.3)
        ax.set_xscale("log")
        ax.set_xlabel("tau (time / best time on the problem)")
        ax.set_ylabel("fraction of problems solved")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        if title:
            ax.set_title(title)
        ax.legend(fontsize=5, loc="lower right")
        fig.tight_layout()
        return save_figure(fig, path, dpi=DPI)


def check_run(violation: float, objective: float, solver_success: bool, best: float, settings: str) -> bool:
    """The independent success check of one run."""
    st = SETTINGS[settings]
    if not (solver_success and math.isfinite(violation) and math.isfinite(objective)):
        return False
    gap = max(st["objective_rel"] * abs(best), st["objective_abs"])
    return violation <= st["violation"] and objective <= best + gap


@dataclass
class BenchContext:
    base: Problem
    time_limit: float
    nlps: dict
    reuse: dict
    warm_x: dict

    def nlp(self, problem: str, lifted: bool) -> ManifoldNLP:
        key = (problem, lifted)
        if key not in self.nlps:
            overrides = dict(PROBLEMS[problem][1])
            overrides["solver.lifted"] = lifted
            self.nlps[key] = build(self.base.with_overrides(overrides))
        return self.nlps[key]

    def reference(self, problem: str) -> ManifoldNLP:
        """The NLP every run's objective and violation are evaluated on (lifted, paper cost)."""
        return self.nlp(problem, True)


def _evaluate(ctx: BenchContext, problem: str, weights: np.ndarray) -> tuple[float, float]:
    ref = ctx.reference(problem)
    x = ref.complete(weights)
    try:
        objective = ref.cost(x)
        violation = ref.max_violation(x)
    except Exception:  # noqa: BLE001 - a garbage point (NaN) is a failed run, not a crash
        return math.inf, math.inf
    if not math.isfinite(objective):
        return math.inf, math.inf
    return objective, violation


def _neighbour_start(ctx: BenchContext, problem: str, solver: Solver) -> np.ndarray | None:
    neighbour = NEIGHBOURS.get(problem)
    if neighbour is None:
        return None
    if neighbour not in ctx.warm_x:
        from stsopt.solver.solve import solve

        sol = solve(ctx.nlp(neighbour, True))
        ctx.warm_x[neighbour] = sol.weights
    return ctx.nlp(problem, solver.lifted).complete(ctx.warm_x[neighbour])


def run_one(ctx: BenchContext, problem: str, solver_name: str, settings: str, repeat: int) -> dict:
    """One cold solve (fresh solver) and one warm solve (reused solver, neighbour's solution as start)."""
    solver = SOLVERS[solver_name]
    row = {"problem": problem, "solver": solver_name, "settings": settings, "repeat": repeat}
    if solver.unavailable:
        return {**row, "status": "not applicable", "solver_success": False, "reason": solver.unavailable}
    nlp = ctx.nlp(problem, solver.lifted)
    fresh: dict = {k: v for k, v in ctx.reuse.items() if k[0] == "scipy-fns"}  # a fresh solver, cached derivatives
    try:
        cold = solver.solve(nlp, settings, None, ctx.time_limit, fresh)
    except Exception as exc:  # noqa: BLE001 - a solver crash is a result to report
        return {**row, "status": "error", "solver_success": False, "reason": f"{type(exc).__name__}: {exc}"[:300]}
    ctx.reuse.update({k: v for k, v in fresh.items() if k[0] == "scipy-fns"})
    objective, violation = _evaluate(ctx, problem, cold.weights)
    row.update(status=cold.status, solver_success=cold.solver_success, iterations=cold.iterations,
               build_time=cold.build_time, solve_time=cold.solve_time, function_time=cold.function_time,
               solver_time=max(cold.solve_time - cold.function_time, 0.0), objective=objective,
               violation=violation, reason="")
    start = _neighbour_start(ctx, problem, solver)
    if start is not None:
        try:
            warm = solver.solve(nlp, settings, start, ctx.time_limit, fresh)
            row.update(warm_time=warm.solve_time, warm_iterations=warm.iterations)
        except Exception as exc:  # noqa: BLE001
            row.update(warm_time="", reason=f"warm start failed: {exc}"[:300])
    return row


def finalize(rows: list[dict]) -> list[dict]:
    """Fill best_objective, success and status_agrees from the independent check."""
    best: dict[str, float] = {}
    for r in rows:
        if r.get("status") in ("not applicable", "error"):
            continue
        v, f = _num(r.get("violation")), _num(r.get("objective"))
        tol = SETTINGS[r["settings"]]["violation"]
        if math.isfinite(f) and v <= tol:
            best[r["problem"]] = min(best.get(r["problem"], math.inf), f)
    for r in rows:
        b = best.get(r["problem"], math.inf)
        r["best_objective"] = b
        ok = check_run(_num(r.get("violation")), _num(r.get("objective")), _bool(r.get("solver_success")),
                       b, r["settings"]) if r.get("status") not in ("not applicable", "error") else False
        r["success"] = ok
        r["status_agrees"] = (_bool(r.get("solver_success")) == ok) if r.get("status") != "not applicable" else ""
    return rows


def _num(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.inf


def _bool(v) -> bool:
    return v is True or str(v) == "True"


def read_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def write_rows(path: Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items() if k in COLUMNS})
    write_atomic(path, buf.getvalue())


def _key(r: dict) -> tuple:
    return (r["problem"], r["solver"], r["settings"], int(r["repeat"]))


def select(names: list[str] | None, known: dict, what: str) -> list[str]:
    if not names:
        return list(known)
    out = []
    for item in names:
        for name in item.split(","):
            name = name.strip()
            if not name:
                continue
            if name not in known:
                raise StsoptError(f"--{what} {name!r}: unknown {what[:-1]} ({close_matches(name, list(known))}); "
                                  f"see stsopt bench --list")
            out.append(name)
    if not out:
        raise StsoptError(f"--{what}: empty list")
    return out


def expected_seconds(todo: list[tuple], time_limit: float) -> float:
    """Expected wall time of the (problem, solver, settings, repeat) runs in ``todo``, from TYPICAL_SOLVE.

    Each solve is charged min(typical, time limit) (uncapped for UNCAPPED solvers); a run on a problem
    with a neighbour also does a warm solve. Every problem adds PROBLEM_BUILD, and ``ipopt_compiled``
    COMPILE_TIME once per problem (as if the compile cache were cold). Figures are the same for every
    problem and setting.
    """
    cap = max(time_limit, 0.0)
    total = 0.0
    for p in dict.fromkeys(r[0] for r in todo):
        total += PROBLEM_BUILD
        if any(r[0] == p and r[1] == "ipopt_compiled" for r in todo):
            total += COMPILE_TIME
    for p, s, _, _ in todo:
        if SOLVERS[s].unavailable:
            continue
        cold, warm = TYPICAL_SOLVE.get(s, (time_limit, time_limit))
        solves = [cold] + ([warm] if p in NEIGHBOURS else [])
        total += RUN_OVERHEAD + sum(t if s in UNCAPPED else min(t, cap) for t in solves)
    return total


def format_duration(seconds: float) -> str:
    """``42 s``, ``21 min``, ``2.5 h``."""
    if seconds < 99.5:
        return f"{seconds:.0f} s"
    if seconds < 99.5 * 60:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def plan_line(problems: list[str], solvers: list[str], settings: list[str], repeats: int, time_limit: float,
              todo: list[tuple] | None = None) -> str:
    """The line ``stsopt bench`` prints before it starts: the size of the bench and its expected duration."""
    runs = len(problems) * len(solvers) * len(settings) * repeats
    todo = [(p, s, st, k) for p in problems for st in settings for s in solvers for k in range(repeats)] \
        if todo is None else todo
    left = "" if len(todo) == runs else f" ({runs - len(todo)} done, {len(todo)} to run)"
    return (f"bench: {len(problems)} problems x {len(solvers)} solvers x {len(settings)} settings x "
            f"{repeats} repeats = {runs} runs{left}; expected about "
            f"{format_duration(expected_seconds(todo, time_limit))} (time limit {time_limit:g} s per solve)")


def run_bench(base: Problem, out: Path, problems: list[str], solvers: list[str], settings: list[str],
              repeats: int = 1, time_limit: float = 120.0, progress: Callable[[str], None] = print) -> Path:
    """Run (or resume) the benchmark into ``out`` and write the report."""

    out = prepare_output_dir(out)
    csv_path = out / "results.csv"
    rows = read_rows(csv_path)
    done = {_key(r) for r in rows}
    todo = [(p, s, st, k) for p in problems for st in settings for s in solvers for k in range(repeats)
            if (p, s, st, k) not in done]
    ctx = BenchContext(base=base, time_limit=time_limit, nlps={}, reuse={}, warm_x={})
    if done:
        progress(f"resuming: {len(done)} rows already in {csv_path}, {len(todo)} to run")
    progress(plan_line(problems, solvers, settings, repeats, time_limit, todo))
    start = time.perf_counter()
    for i, (p, s, st, k) in enumerate(todo, 1):
        row = run_one(ctx, p, s, st, k)
        rows.append(row)
        write_rows(csv_path, rows)  # after every run: an interrupted bench resumes here
        elapsed = time.perf_counter() - start
        t = row.get("solve_time")
        tt = f"{t:.3f} s" if isinstance(t, float) else "-"
        bar = "#" * int(30 * i / len(todo))
        progress(f"[{bar:<30}] {i}/{len(todo)} {p} {s} {st} #{k}: {row.get('status', '')[:40]} {tt} "
                 f"({elapsed:.0f} s elapsed)")
    rows = finalize(read_rows(csv_path) if not todo else rows)
    write_rows(csv_path, rows)
    return write_report(out, rows, time_limit)


def summarize(rows: list[dict], settings: str, time_limit: float) -> list[dict]:
    """Per solver: success rate, shifted geometric mean (normalised), median, p90, ratio to the baseline."""
    rows = [r for r in rows if r["settings"] == settings]
    problems = sorted({r["problem"] for r in rows})
    solvers = list(dict.fromkeys(r["solver"] for r in rows))
    table = []
    per_solver_times = {}
    for s in solvers:
        mine = [r for r in rows if r["solver"] == s]
        if all(r.get("status") == "not applicable" for r in mine):
            table.append({"solver": s, "applicable": False, "reason": mine[0].get("reason", "")})
            continue
        times, raw, ok_count, agree, all_ok = [], [], 0, 0, []
        for p in problems:
            runs = [r for r in mine if r["problem"] == p]
            if not runs:
                continue
            success = [r for r in runs if _bool(r.get("success"))]
            ok_count += len(success)
            all_ok += [_num(r["solve_time"]) for r in success]
            agree += sum(1 for r in runs if _bool(r.get("status_agrees")))
            t = np.median([_num(r["solve_time"]) for r in success]) if success else math.inf
            times.append(t)
            raw.append(float(np.median([_num(r.get("solve_time")) for r in runs])))
        per_solver_times[s] = times
        runs_total = len([r for r in mine])
        charged = [t if math.isfinite(t) else time_limit for t in times]
        solved = all_ok  # every successful run (all problems and repeats)
        table.append({
            "solver": s, "applicable": True, "success_rate": ok_count / max(runs_total, 1),
            "status_agreement": agree / max(runs_total, 1), "sgm": shifted_geometric_mean(charged),
            "median": float(np.median(solved)) if solved else math.inf,
            "p90": float(np.percentile(solved, 90)) if solved else math.inf, "times": times, "raw": raw})
    applicable = [t for t in table if t["applicable"]]
    if applicable:
        best = min(t["sgm"] for t in applicable)
        base = next((t for t in applicable if t["solver"] == BASELINE), None)
        for t in applicable:
            t["sgm_norm"] = t["sgm"] / best if best > 0 else math.nan
            if base is not None:
                # the baseline's own solve time (whether or not it succeeded) over the solver's
                # successful time, per problem; median over problems
                pairs = [(b, m) for b, m in zip(base["raw"], t["times"]) if math.isfinite(b) and math.isfinite(m)]
                t["vs_baseline"] = float(np.median([b / m for b, m in pairs])) if pairs else math.nan
                t["baseline_failed"] = not any(math.isfinite(b) for b in base["times"])
    return table


def _machine() -> str:
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), cpu)
    except OSError:
        pass
    return f"{cpu or 'unknown CPU'}, {os.cpu_count()} cores, {platform.system()} {platform.release()}"


def _versions() -> str:
    from importlib import metadata

    parts = [f"python {platform.python_version()}", f"stsopt {__version__}"]
    for name in ("casadi", "pin", "scipy", "numpy", "example-robot-data"):
        try:
            parts.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            pass
    return ", ".join(parts)


def write_report(out: Path, rows: list[dict], time_limit: float) -> Path:

    settings_list = list(dict.fromkeys(r["settings"] for r in rows))
    lines = ["# stsopt bench", "",
             f"Date: {dt.datetime.now(dt.timezone.utc):%Y-%m-%d %H:%M UTC}. Machine: {_machine()}.",
             f"Versions: {_versions()}.", "",
             f"Problems: {', '.join(sorted({r['problem'] for r in rows}))}. Time limit {time_limit:g} s.",
             "",
             "Success = the solver reports success AND the constraint violation computed independently "
             "(on the lifted NLP of the problem, from the returned control points) is within the setting's "
             "tolerance AND the objective (the paper's robust or standard cost) is within the setting's "
             "relative tolerance of the best verified objective on that problem. Times: wall-clock solve "
             "time of a fresh solver (cold), median over repeats of successful runs. Shifted geometric mean "
             f"with shift {SHIFT:g} s, failures charged the time limit, normalised so the best solver is 1.0. "
             f"`vs {BASELINE}`: median over problems of ({BASELINE}'s solve time, successful or not, / the "
             f"solver's successful solve time).", ""]
    for st in settings_list:
        table = summarize(rows, st, time_limit)
        tol = SETTINGS[st]
        lines += [f"## Settings `{st}` (tol {tol['tol']:g}, violation {tol['violation']:g}, "
                  f"objective within {tol['objective_rel']:g} relative or {tol['objective_abs']:g} m^2)", "",
                  "| solver | success | status agrees | shifted GM (norm.) | median [s] | p90 [s] | vs " + BASELINE + " |",
                  "|---|---|---|---|---|---|---|"]
        for t in sorted([t for t in table if t["applicable"]], key=lambda t: t["sgm_norm"]):
            lines.append(f"| {t['solver']} | {t['success_rate']:.0%} | {t['status_agreement']:.0%} | "
                         f"{t['sgm_norm']:.2f} | {t['median']:.3f} | {t['p90']:.3f} | "
                         f"{_ratio(t.get('vs_baseline'))} |")
        if any(t.get("baseline_failed") for t in table if t["applicable"]):
            lines += ["", f"{BASELINE} did not succeed on these problems: the ratios use its time to failure "
                      "(iteration or time limit), a lower bound on what success would cost."]
        lines.append("")
        profile = out / f"profile_{st}.png"
        times = {t["solver"]: t["times"] for t in table if t["applicable"]}
        if times and any(math.isfinite(x) for v in times.values() for x in v):
            performance_profiles(times, profile, f"settings {st}")
            lines += [f"![performance profile, {st}]({profile.name})", ""]
    lines += ["## Solvers that do not apply", ""]
    for s in SOLVERS.values():
        if s.unavailable:
            lines.append(f"- `{s.name}`: {s.unavailable}")
    lines += ["", "## Per problem (default settings)", "",
              "| problem | solver | status | success | iter | build [s] | solve [s] | warm [s] | function [s] | objective | violation |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["settings"] != ("default" if "default" in settings_list else settings_list[0]) or r.get("status") == "not applicable":
            continue
        lines.append(f"| {r['problem']} | {r['solver']} | {str(r.get('status'))[:40]} | {r.get('success')} | "
                     f"{r.get('iterations', '')} | {_fmt(r.get('build_time'))} | {_fmt(r.get('solve_time'))} | "
                     f"{_fmt(r.get('warm_time'))} | {_fmt(r.get('function_time'))} | {_fmt(r.get('objective'), 6)} | "
                     f"{_fmt(r.get('violation'), 2, 'e')} |")
    lines += ["", "## Known limitations", "",
              "- Machine noise: compare ratios within one run; times across machines are not comparable.",
              "- SciPy methods solve the compact NLP (control points only); CasADi plugins the lifted one. "
              "Both are checked on the same lifted NLP.",
              "- The robust optimum is degenerate (many postures reach nearly the same cost), so "
              "objectives are compared with a relative tolerance.", "",
              "Raw results: [results.csv](results.csv)."]
    report = out / "report.md"
    write_atomic(report, "\n".join(lines) + "\n")
    return report


def _ratio(v) -> str:
    x = _num(v)
    return f"{x:.1f}x" if math.isfinite(x) else "-"


def _fmt(v, digits: int = 3, kind: str = "f") -> str:
    x = _num(v)
    if not math.isfinite(x):
        return "-" if v in (None, "") else str(v)
    return f"{x:.{digits}{kind}}"


def list_text() -> str:
    lines = ["problems:"]
    lines += [f"  {name:<20} {desc}" for name, (desc, _) in PROBLEMS.items()]
    lines.append("solvers:")
    for s in SOLVERS.values():
        lines.append(f"  {s.name:<20} {s.description}" + (f"  [not applicable: {s.unavailable}]" if s.unavailable else ""))
    lines.append("settings:")
    lines += [f"  {k:<20} solver tol {v['tol']:g}, violation {v['violation']:g}, objective within "
              f"{v['objective_rel']:g} relative or {v['objective_abs']:g} m^2" for k, v in SETTINGS.items()]
    lines += ["quick (--quick):",
              f"  problems {' '.join(QUICK['problems'])}; solvers {' '.join(QUICK['solvers'])}; settings "
              f"{' '.join(QUICK['settings'])}; {QUICK['repeats']} repeats; time limit {QUICK['time_limit']:g} s",
              "  " + plan_line(QUICK["problems"], QUICK["solvers"], QUICK["settings"], QUICK["repeats"],
                               QUICK["time_limit"])]
    return "\n".join(lines)


