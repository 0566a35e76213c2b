"""Running `stsopt bench`: one CSV row per problem x solver x settings x repeat, resumable.

Every run is a cold solve (fresh solver) and, on a problem with a neighbour, a warm one; its
objective and violation are evaluated independently on the problem's reference NLP. The CSV is
rewritten after every run, so an interrupted bench resumes where it stopped. Before it starts,
the bench prints its size and expected duration (`plan_line`).
"""

from __future__ import annotations

import csv
import io
import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stsopt.bench.aggregate import finalize
from stsopt.bench.problems import NEIGHBOURS, PROBLEMS, QUICK
from stsopt.bench.report import write_report
from stsopt.bench.worker import CHECKS, RunWorker
from stsopt.errors import StsoptError, close_matches
from stsopt.files import prepare_output_dir, write_atomic
from stsopt.nlp.builder import ManifoldNLP, build
from stsopt.problem.settings import Problem
from stsopt.solver.adapters import SETTINGS, SOLVERS, Solver

#: Typical wall time [s] of one (cold solve, warm solve) of each solver at the default settings, for the
#: estimate `stsopt bench` prints before it starts. Measured once with `run_one` (time limit 60 s) on
#: 2026-12-13 on the 2-core Xeon of docs/bench.md with other jobs running: the median over the seven
#: default problems (warm: over talos_robust and talos_functional, the two with a neighbour), except
#: sqpmethod_qrqp (talos_robust; 42 s cold on talos_robust_n7) and feasiblesqpmethod (talos_robust: the
#: cold solve stops at once, no feasible start; the warm one ran 423 s). 60 = stopped by that time limit.
#: Other settings and machines differ: the estimate is a rough guide, not a prediction.
TYPICAL_SOLVE: dict[str, tuple[float, float]] = {
    "ipopt": (0.43, 0.53),
    "ipopt_lbfgs": (10.2, 4.5),
    "ipopt_compiled": (0.09, 0.23),  # plus COMPILE_TIME once per problem
    "ipopt_compiled_memory": (0.05, 0.23),  # plus 4 cold solves to fill its store (2026-12-17, not the same run)
    "sqpmethod_qrqp": (104.0, 125.0),
    "sqpmethod_qpoases": (21.6, 11.0),
    "sqpmethod_osqp": (0.96, 0.60),
    "feasiblesqpmethod": (0.01, 423.0),
    "slsqp_exact": (14.8, 14.7),
    "slsqp_fd": (34.2, 18.4),
    "trust_constr": (60.0, 60.0),  # 40 s when it converged within the limit
}
#: The rest of a run [s]: solver construction and the independent check (same measurement).
RUN_OVERHEAD = 0.1
#: `ipopt_compiled`: generating and compiling the NLP functions, once per NLP structure with a cold
#: cache [s] (same measurement: 12 s for most problems, 20-30 s for the first ones under load).
COMPILE_TIME = 15.0
#: Building a problem's NLPs (lifted and compact) and, for a problem with a neighbour, solving the
#: neighbour for the warm starts [s] (same measurement: 0.1-2.4 s).
PROBLEM_BUILD = 1.0

#: The columns of `results.csv`.
COLUMNS = ["problem", "solver", "settings", "repeat", "status", "solver_success", "success", "status_agrees",
           "iterations", "build_time", "solve_time", "function_time", "solver_time", "warm_time",
           "warm_iterations", "objective", "violation", "best_objective", "reason"]


@dataclass
class BenchContext:
    """What the runs of one bench share: the base problem, built NLPs, cached derivatives, warm starts.

    Attributes:
        base: the problem the named problems modify.
        time_limit: seconds per solve.
        nlps: (problem name, lifted) -> built NLP.
        reuse: solver-side caches shared between runs (SciPy derivative functions).
        warm_x: problem name -> its solution's control points (warm starts of its neighbour).
        scratch: a folder for the solvers' temporary files, removed by `run_bench` when it ends.
    """

    base: Problem
    time_limit: float
    nlps: dict
    reuse: dict
    warm_x: dict
    scratch: Path | None = None

    def nlp(self, problem: str, lifted: bool) -> ManifoldNLP:
        """The lifted or compact NLP of a named problem (built once)."""
        key = (problem, lifted)
        if key not in self.nlps:
            overrides = dict(PROBLEMS[problem][1])
            overrides["solver.lifted"] = lifted
            self.nlps[key] = build(self.base.with_overrides(overrides))
        return self.nlps[key]

    def reference(self, problem: str) -> ManifoldNLP:
        """The NLP every run's objective and violation are evaluated on (lifted, paper cost)."""
        return self.nlp(problem, True)


def evaluate(ctx: BenchContext, problem: str, weights: np.ndarray) -> tuple[float, float]:
    """Objective and largest constraint violation of control points on the problem's reference NLP.

    Returns:
        (objective, violation); both `inf` for a point the NLP cannot evaluate (NaN).
    """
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


def run_one(ctx: BenchContext, problem: str, solver_name: str, settings: str, repeat: int,
            on_solve: Callable[[str, dict], None] | None = None) -> dict:
    """One cold solve (fresh solver) and one warm solve (reused solver, neighbour's solution as start).

    Args:
        on_solve: called with ("cold" or "warm", the row so far) just before each solve starts, and
            with (`CHECKS`, the row) once the cold solve has returned (the worker process uses it to stop
            a solve at the time limit, and only a solve: `stsopt.bench.worker`).

    Returns:
        The row of the run (the `COLUMNS` it knows; `finalize` fills in the checks). A solver that
        does not apply or raises gives a row with status `not applicable` or `error` and a reason.
    """
    solver = SOLVERS[solver_name]
    row = {"problem": problem, "solver": solver_name, "settings": settings, "repeat": repeat}
    if solver.unavailable:
        return {**row, "status": "not applicable", "solver_success": False, "reason": solver.unavailable}
    nlp = ctx.nlp(problem, solver.lifted)
    fresh: dict = {k: v for k, v in ctx.reuse.items() if k[0] == "scipy-fns"}  # a fresh solver, cached derivatives
    fresh["scratch"] = ctx.scratch
    announce = on_solve or (lambda phase, so_far: None)
    try:
        t0 = time.perf_counter()
        solver.prepare(nlp, settings, ctx.time_limit, fresh)  # construction and compilation: not timed
        prepared = time.perf_counter() - t0
        announce("cold", row)
        cold = solver.solve(nlp, settings, None, ctx.time_limit, fresh)
    except Exception as exc:  # noqa: BLE001 - a solver crash is a result to report
        return {**row, "status": "error", "solver_success": False, "reason": f"{type(exc).__name__}: {exc}"[:300]}
    announce(CHECKS, row)  # the checks and the warm start's neighbour solve are not the solver's time
    ctx.reuse.update({k: v for k, v in fresh.items() if k[0] == "scipy-fns"})
    objective, violation = evaluate(ctx, problem, cold.weights)
    row.update(status=cold.status, solver_success=cold.solver_success, iterations=cold.iterations,
               build_time=prepared + cold.build_time, solve_time=cold.solve_time, function_time=cold.function_time,
               solver_time=max(cold.solve_time - cold.function_time, 0.0), objective=objective,
               violation=violation, reason="")
    start = _neighbour_start(ctx, problem, solver)
    if start is not None:
        announce("warm", row)
        try:
            warm = solver.solve(nlp, settings, start, ctx.time_limit, fresh)
            row.update(warm_time=warm.solve_time, warm_iterations=warm.iterations)
        except Exception as exc:  # noqa: BLE001
            row.update(warm_time="", reason=f"warm start failed: {exc}"[:300])
    return row


def read_rows(path: Path) -> list[dict]:
    """The rows of a `results.csv` (values as strings); none when the file does not exist."""
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def write_rows(path: Path, rows: list[dict]) -> None:
    """Write the rows to `results.csv` atomically (floats in full precision)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items() if k in COLUMNS})
    write_atomic(path, buf.getvalue())


def _key(r: dict) -> tuple:
    return (r["problem"], r["solver"], r["settings"], int(r["repeat"]))


def select(names: list[str] | None, known: dict, what: str) -> list[str]:
    """The names of a `--problems`/`--solvers`/`--settings` option (comma- or space-separated).

    Args:
        names: the option's values; all of `known` when empty.
        known: the valid names.
        what: the option's name without dashes (`problems`, ...), for the message.

    Raises:
        StsoptError: an unknown name (with close matches) or an empty list.
    """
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
    """Expected wall time of the (problem, solver, settings, repeat) runs in `todo`, from `TYPICAL_SOLVE`.

    Each solve is charged min(typical, time limit): a solve still running then is stopped
    (`stsopt.bench.worker`), and its worker's successor rebuilds the problem (`PROBLEM_BUILD`); a run on
    a problem with a neighbour also does a warm solve. Every problem adds `PROBLEM_BUILD`, and
    `ipopt_compiled` `COMPILE_TIME` once per problem (as if the compile cache were cold). Figures are the
    same for every problem and setting.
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
        total += RUN_OVERHEAD + sum(min(t, cap) + (PROBLEM_BUILD if t >= cap else 0.0) for t in solves)
    return total


def format_duration(seconds: float) -> str:
    """`42 s`, `21 min`, `2.5 h`."""
    if seconds < 99.5:
        return f"{seconds:.0f} s"
    if seconds < 99.5 * 60:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def plan_line(problems: list[str], solvers: list[str], settings: list[str], repeats: int, time_limit: float,
              todo: list[tuple] | None = None) -> str:
    """The line `stsopt bench` prints before it starts: the size of the bench and its expected duration.

    Args:
        todo: the runs still to do when resuming (default: all of them).
    """
    runs = len(problems) * len(solvers) * len(settings) * repeats
    todo = [(p, s, st, k) for p in problems for st in settings for s in solvers for k in range(repeats)] \
        if todo is None else todo
    left = "" if len(todo) == runs else f" ({runs - len(todo)} done, {len(todo)} to run)"
    return (f"bench: {len(problems)} problems x {len(solvers)} solvers x {len(settings)} settings x "
            f"{repeats} repeats = {runs} runs{left}; expected about "
            f"{format_duration(expected_seconds(todo, time_limit))} (time limit {time_limit:g} s per solve)")


def run_bench(base: Problem, out: Path, problems: list[str], solvers: list[str], settings: list[str],
              repeats: int = 1, time_limit: float = 120.0, progress: Callable[[str], None] = print) -> Path:
    """Run (or resume) the benchmark into `out` and write the report.

    Args:
        base: the problem the named problems modify.
        out: output folder (`results.csv`, `report.md`, profile figures); runs already in its
            `results.csv` are not run again.
        problems: names (see `list_text`).
        solvers: names (see `list_text`).
        settings: names (see `list_text`).
        repeats: runs of each combination.
        time_limit: seconds per solve.
        progress: receives one line per run.

    Returns:
        The path of `report.md`.
    """
    out = prepare_output_dir(out)
    csv_path = out / "results.csv"
    rows = read_rows(csv_path)
    done = {_key(r) for r in rows}
    todo = [(p, s, st, k) for p in problems for st in settings for s in solvers for k in range(repeats)
            if (p, s, st, k) not in done]
    scratch = tempfile.TemporaryDirectory(prefix="stsopt-bench-")  # the workers exit without their atexit

    def make_context() -> BenchContext:
        return BenchContext(base=base, time_limit=time_limit, nlps={}, reuse={}, warm_x={}, scratch=Path(scratch.name))

    worker = RunWorker(make_context, lambda ctx, *task, on_solve: run_one(ctx, *task, on_solve=on_solve),
                       time_limit)
    if done:
        progress(f"resuming: {len(done)} rows already in {csv_path}, {len(todo)} to run")
    progress(plan_line(problems, solvers, settings, repeats, time_limit, todo))
    start = time.perf_counter()
    try:
        for i, (p, s, st, k) in enumerate(todo, 1):
            row = worker.do((p, s, st, k))
            rows.append(row)
            write_rows(csv_path, rows)  # after every run: an interrupted bench resumes here
            elapsed = time.perf_counter() - start
            t = row.get("solve_time")
            tt = f"{t:.3f} s" if isinstance(t, float) else "-"
            bar = "#" * int(30 * i / len(todo))
            progress(f"[{bar:<30}] {i}/{len(todo)} {p} {s} {st} #{k}: {row.get('status', '')[:40]} {tt} "
                     f"({elapsed:.0f} s elapsed)")
    finally:
        worker.close()
        scratch.cleanup()
    progress(f"bench: {len(todo)} runs in {time.perf_counter() - start:.0f} s, {worker.restarts} solves stopped "
             f"at the time limit")
    rows = finalize(read_rows(csv_path) if not todo else rows)
    write_rows(csv_path, rows)
    return write_report(out, rows, time_limit)


def list_text() -> str:
    """What `stsopt bench --list` prints: the problems, solvers, settings and the `--quick` set."""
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
