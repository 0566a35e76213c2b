"""The report of `stsopt bench`: `report.md` (tables per setting and per problem) and the profile figures."""

from __future__ import annotations

import datetime as dt
import math
import os
import platform
from pathlib import Path

import numpy as np

from stsopt.bench.aggregate import REFERENCE, SHIFT, num, performance_profile, summarize
from stsopt.files import new_figure, save_figure, write_atomic
from stsopt.solver.adapters import BASELINE, SETTINGS, SOLVERS
from stsopt.version import __version__


def performance_profiles(times: dict[str, list[float]], path: Path, title: str = "") -> Path:
    """Figure: fraction of problems solved within tau times the best solver's time (log tau axis).

    Args:
        times: solver -> time per problem (same problem order), `inf` for a failure.
        path: the PNG to write.
        title: figure title (none when empty).

    Returns:
        The path written.
    """
    import matplotlib

    from stsopt.report.figures import DPI, RC

    taus = np.logspace(0, 4, 400)
    prof = performance_profile(times, taus)
    with matplotlib.rc_context(RC):
        fig, ax = new_figure(figsize=(3.5, 2.6))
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
    """Write `out/report.md` and one performance-profile figure per accuracy setting.

    Args:
        out: the bench's output folder (it holds `results.csv`).
        rows: finalized runs.
        time_limit: the time limit of the runs [s] (failures are charged it).

    Returns:
        The path of the report.
    """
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
             f"solver's successful solve time). `/ {REFERENCE}`: median over problems of (the solver's "
             f"successful solve time / {REFERENCE}'s), below 1 is faster.", ""]
    for st in settings_list:
        table = summarize(rows, st, time_limit)
        tol = SETTINGS[st]
        lines += [f"## Settings `{st}` (tol {tol['tol']:g}, violation {tol['violation']:g}, "
                  f"objective within {tol['objective_rel']:g} relative or {tol['objective_abs']:g} m^2)", "",
                  "| solver | success | status agrees | shifted GM (norm.) | median [s] | p90 [s] | vs " + BASELINE +
                  " | / " + REFERENCE + " |",
                  "|---|---|---|---|---|---|---|---|"]
        for t in sorted([t for t in table if t["applicable"]], key=lambda t: t["sgm_norm"]):
            lines.append(f"| {t['solver']} | {t['success_rate']:.0%} | {t['status_agreement']:.0%} | "
                         f"{t['sgm_norm']:.2f} | {t['median']:.3f} | {t['p90']:.3f} | "
                         f"{_ratio(t.get('vs_baseline'))} | {_fmt(t.get('vs_reference'), 2)} |")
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
    shown = "default" if "default" in settings_list else settings_list[0]
    for r in rows:
        if r["settings"] != shown or r.get("status") == "not applicable":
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
    x = num(v)
    return f"{x:.1f}x" if math.isfinite(x) else "-"


def _fmt(v, digits: int = 3, kind: str = "f") -> str:
    x = num(v)
    if not math.isfinite(x):
        return "-" if v in (None, "") else str(v)
    return f"{x:.{digits}{kind}}"
