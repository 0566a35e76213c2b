"""Solve a `ManifoldNLP` with CasADi's `nlpsol`.

Solver options pass through to `casadi.nlpsol` untouched; stsopt only adds
defaults the user did not set (`DEFAULT_OPTIONS`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stsopt.nlp.builder import ManifoldNLP, build
from stsopt.solver import coarse, memory
from stsopt.solver.compiled import check_compiled, make_nlpsol
from stsopt.checks import expect_mapping, expect_type, real_values, shown
from stsopt.errors import InfeasibleError, InputError, InputTypeError, ProblemError, SolverError, close_matches
from stsopt.problem.settings import Problem

#: Defaults added under the user's options, per solver plugin.
DEFAULT_OPTIONS: dict[str, dict[str, Any]] = {
    "ipopt": {
        "print_time": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        # measured on the robust Talos problem with cost.regularization = 1e-4:
        # 20 iterations (adaptive) vs 39 (monotone, mu_init 1e-3); see docs/bench.md
        "ipopt.mu_strategy": "adaptive",
        "ipopt.tol": 1e-8,
        "ipopt.max_iter": 3000,
    },
}


#: IPOPT options added for a warm start from a neighbouring solution (primal
#: point and multipliers): measured on the robust Talos problem, 6 iterations
#: and about 21 ms instead of 20 iterations and about 65 ms cold (docs/bench.md).
WARM_START_OPTIONS: dict[str, Any] = {
    "ipopt.warm_start_init_point": "yes",
    "ipopt.mu_init": 1e-6,
    "ipopt.warm_start_bound_push": 1e-6,
    "ipopt.warm_start_mult_bound_push": 1e-6,
}

#: IPOPT options for a start from a stored solution of the very same values (memory distance 0, a
#: re-solve): the point is already optimal, and IPOPT's default pushes (and `WARM_START_OPTIONS`'
#: 1e-6) move it off the bounds and off complementarity, so it took 6 iterations to come back (to
#: a point up to 1e-5 rad away on the degenerate robust optimum). With every push and fraction at
#: 1e-9 IPOPT accepts the stored point at iteration 0 (measured on the robust Talos problem: 0
#: iterations, 1 ms). Farther starts keep `WARM_START_OPTIONS`: the same small pushes took 15-53
#: iterations from 2-10 % away against 10-16 (docs/bench.md).
RESOLVE_OPTIONS: dict[str, Any] = {
    **WARM_START_OPTIONS,
    "ipopt.mu_init": 1e-9,
    "ipopt.warm_start_bound_push": 1e-9,
    "ipopt.warm_start_bound_frac": 1e-9,
    "ipopt.warm_start_slack_bound_push": 1e-9,
    "ipopt.warm_start_slack_bound_frac": 1e-9,
    "ipopt.warm_start_mult_bound_push": 1e-9,
}


def single_thread_solver_blas() -> None:
    """One thread for the OpenBLAS that CasADi's IPOPT/MUMPS use, unless the user chose.

    With two threads on a two-core machine that has other work, each solve
    waits for BLAS threads (measured: 376 ms against 193 ms with one thread
    when one core is busy); on an idle machine both are equally fast. The
    user's `$OPENBLAS_NUM_THREADS` wins; NumPy's own BLAS is not touched.
    """
    global _BLAS_SET
    if _BLAS_SET or os.environ.get("OPENBLAS_NUM_THREADS"):
        return
    _BLAS_SET = True
    import ctypes

    import casadi

    for name in ("libcasadi-tp-openblas.so.0", "libcasadi-tp-openblas.so"):
        path = os.path.join(os.path.dirname(casadi.__file__), name)
        if os.path.exists(path):
            try:
                ctypes.CDLL(path).openblas_set_num_threads(1)
            except (OSError, AttributeError):
                pass
            return


_BLAS_SET = False


#: CasADi nlpsol plugins stsopt knows of (those loadable here are listed when a name is refused).
NLPSOL_PLUGINS = ("ipopt", "sqpmethod", "feasiblesqpmethod", "blocksqp", "scpgen", "qrsqp", "bonmin", "fatrop",
                  "alpaqa", "knitro", "snopt", "worhp", "madnlp", "ampl")


def available_solvers() -> list[str]:
    """The names of `NLPSOL_PLUGINS` that CasADi can load on this machine."""
    import casadi

    return [name for name in NLPSOL_PLUGINS if casadi.has_nlpsol(name)]


def check_solver_name(name: str) -> None:
    """Refuse a `solver.name` CasADi has no nlpsol plugin for, before any NLP is built.

    Raises:
        ProblemError: naming the value and the plugins available here.
    """
    import casadi

    if not isinstance(name, str) or not name or not casadi.has_nlpsol(name):
        available = available_solvers()
        raise ProblemError(f"solver.name = {name!r}: not a CasADi nlpsol plugin available here (available: "
                           f"{', '.join(available)}; {close_matches(str(name), available)})")


@contextlib.contextmanager
def casadi_chatter():
    """Capture what CasADi writes to stderr (plugin search paths, NaN warnings) into a list of lines.

    CasADi's Python binding writes its warnings through `sys.stderr`; they are noise for the user
    (the error stsopt raises names the setting), so they are kept in the yielded list (and in
    `Solution.stats["casadi_warnings"]`) instead of the terminal.
    """
    lines: list[str] = []
    buf = io.StringIO()
    try:
        with contextlib.redirect_stderr(buf):
            yield lines
    finally:
        lines.extend(line.strip() for line in buf.getvalue().splitlines() if line.strip())


def _to_terminal(progress):
    """`progress` writing to the stderr of the caller, also when called inside `casadi_chatter`."""
    if progress is None:
        return None
    terminal = sys.stderr

    def call(message: str) -> None:
        with contextlib.redirect_stderr(terminal):
            progress(message)

    return call


def _first_warning(lines: list[str]) -> str:
    for line in lines:
        if "WARNING" in line:
            text = line.split("WARNING", 1)[1].strip(" (\"")
            return text.split('")')[0][:200]
    return ""


#: Solver statuses that mean the input (options, numbers), not the problem, is at fault.
INVALID_INPUT_STATUSES = ("Invalid_Option", "Invalid_Number_Detected", "Invalid_Problem_Definition",
                          "Unrecoverable_Exception", "NonIpopt_Exception_Thrown")


@dataclass
class Solution:
    """What a solve returns.

    Attributes:
        x: decision vector (control points, stacked) at the solver's return.
        weights: control points W (r x n).
        status: the solver's own return status string.
        solver_success: the solver's own success flag.
        feasible: independently computed max violation <= problem tolerance.
        iterations: solver iterations.
        objective: the problem's cost at `x` (paper's standard or robust cost,
            without the regularization) [m^2].
        nlp_objective: the NLP objective the solver minimised (with regularization).
        max_violation: largest constraint/bound violation at `x`, computed
            from the NLP functions, not from the solver's report [m, m^2 or rad].
        build_time: wall times [s] (build includes `nlpsol` set-up).
        solve_time: wall times [s] (build includes `nlpsol` set-up).
        stats: the solver's stats dict (JSON-friendly subset) and how it was
            compiled (`compiled`, `compile_policy`, `library`, ...).
        multipliers: `lam_x` and `lam_g` at the solver's return (for warm starts).
    """

    x: np.ndarray
    weights: np.ndarray
    status: str
    solver_success: bool
    feasible: bool
    iterations: int
    objective: float
    max_violation: float
    build_time: float
    solve_time: float
    solver: str
    options: dict[str, Any] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)
    worst: list[tuple[str, float]] = field(default_factory=list)
    nlp_objective: float = float("nan")
    multipliers: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.solver_success and self.feasible

    def summary(self) -> dict[str, Any]:
        return {
            "status": self.status, "success": self.success, "iterations": self.iterations,
            "objective": self.objective, "max_violation": self.max_violation,
            "build_time": self.build_time, "solve_time": self.solve_time, "solver": self.solver,
        }


def solver_options(name: str, user: dict[str, Any]) -> dict[str, Any]:
    """The user's options on top of stsopt's defaults for solver `name`."""
    options = dict(DEFAULT_OPTIONS.get(name, {}))
    options.update(user)
    return options


def _iterations(stats: dict) -> int:
    """Iteration count, or -1 when the solver never set it (e.g. on invalid options)."""
    count = stats.get("iter_count", -1)
    try:
        count = int(count)
    except (TypeError, ValueError):
        return -1
    return count if 0 <= count < 10**9 else -1


def _json_stats(stats: dict) -> dict:
    keep = {}
    for key, value in stats.items():
        if isinstance(value, (bool, int, float, str)):
            keep[key] = value
        elif key.startswith("t_") or key.startswith("n_call"):
            keep[key] = value
    return keep


def _check_solve_arguments(nlp, x0, options, progress, warm_start) -> None:
    """Refuse `solve`'s arguments of the wrong type or size, each with one line naming it.

    Raises:
        InputError: (an `InputTypeError` for a wrong type) `nlp` not a `ManifoldNLP` (a `Problem`
            is pointed to `build` / `solve_problem`), `x0` not finite numbers of the NLP's length,
            `options` not a dict, `progress` not callable, `warm_start` not a `Solution`.
    """
    hint = "; build one with stsopt.build(problem), or solve a problem with stsopt.solve_problem(problem)" \
        if isinstance(nlp, Problem) else ""
    expect_type(nlp, ManifoldNLP, "nlp", "a ManifoldNLP (stsopt.build(problem))", hint=hint)
    if x0 is not None:
        x = np.asarray(real_values(x0, "x0"))
        size = nlp.x.numel()
        if x.shape not in ((size,), (size, 1)):
            raise InputError(f"x0: shape {x.shape}, expected ({size},): one value per decision variable of this "
                             f"NLP (nlp.x0 is the default)")
    if options is not None:
        expect_mapping(options, "options", '{"ipopt.max_iter": 100}')
    if progress is not None and not callable(progress):
        raise InputTypeError(f"progress = {shown(progress)}: expected a function of one line of text, or None")
    if warm_start is not None:
        expect_type(warm_start, Solution, "warm_start", "a Solution (stsopt.solve(...)) or None")


def solve(nlp: ManifoldNLP, x0=None, options: dict[str, Any] | None = None, progress=None,
          warm_start: "Solution | None" = None) -> Solution:
    """Solve `nlp` with the problem's solver and options: the one solve path of stsopt.

    Every entry point (`stsopt.solve`, `solve_problem`, `stsopt solve`, sweeps,
    `compare`, `bench`) comes here, so the same NLP gives the same manifold
    whichever way it was asked for:

    - learned synergies (`joints.synergies > 0`) and no `x0`: the
      `joints.synergy_starts` multi-start (`solve_synergies`);
    - a pointwise table with `solver.pointwise = "independent"` and no user
      terms: one small NLP per table entry, as a lookup table is built;
    - otherwise one solve of this NLP.

    Compiled functions are used according to `solver.compile` (see
    `stsopt.solver.compiled`); a compiled result is always checked against the
    uncompiled NLP before it is returned.

    Args:
        nlp: the built problem.
        x0: initial guess (default: the default posture at every control point);
            given, it starts one solve of this NLP (no multi-start, no table entries).
        options: extra solver options, on top of the problem's `solver.options`.
        progress: callable taking one line of text (compilation notices).
        warm_start: a solution of a neighbouring problem of the same
            structure: its x and multipliers start the solver (with
            `WARM_START_OPTIONS` for IPOPT, under the user's options). Not used
            by the multi-start and the table entries (`stats["warm_start"]` says so).

    Raises:
        InputError: an argument of the wrong type or size (`_check_solve_arguments`).
        CompiledMismatchError: the compiled library disagrees with the NLP.
    """
    _check_solve_arguments(nlp, x0, options, progress, warm_start)
    problem = nlp.problem
    route = solve_route(nlp, x0)
    if route == "once":
        solution = _solve_once(nlp, x0, options, progress, warm_start)
    else:
        solution = (_solve_synergies(nlp, options, progress) if route == "synergies"
                    else _solve_table(nlp, options, progress))
        if warm_start is not None:
            solution.stats["warm_start"] = f"not used: {problem.variant} {route} solve"
    solution.stats["nlp_identity"] = nlp.identity()  # which NLP this solves (Manifold.from_solution checks it)
    return solution


def solve_route(nlp: ManifoldNLP, x0=None) -> str:
    """How `solve` solves `nlp`: `"synergies"` (multi-start), `"table"` (entry by entry) or `"once"`."""
    problem = nlp.problem
    if x0 is not None:
        return "once"
    if problem.joints.synergies and nlp.synergy is not None:
        return "synergies"
    if (problem.variant == "pointwise" and problem.solver.pointwise == "independent" and nlp.basis.kind == "table"
            and nlp.basis.n > 1 and not nlp.extra_terms):
        return "table"
    return "once"


def _solve_once(nlp: ManifoldNLP, x0, options: dict[str, Any] | None, progress,
                warm_start: "Solution | None", from_memory: bool = True) -> Solution:
    """One solve of `nlp`, from `x0`, `warm_start` or the solution memory (`stsopt.solver.memory`).

    With `solver.memory` (IPOPT, no `x0`, no `warm_start`) the solve starts from the nearest stored
    solution of the same structure; when that warm solve fails, `nlp` is solved again cold and the
    better of the two is kept (`stats["memory_start"]` says which). A successful solve is stored.
    `from_memory = False` (the pointwise table's entries, each solved from the default posture) skips it.
    """
    settings = nlp.problem.solver
    start = None
    if (warm_start is not None and len(warm_start.x) == nlp.x.numel() and bool(warm_start.multipliers)
            and len(warm_start.multipliers["lam_g"]) == nlp.g.numel()):  # same structure, not only same x
        start = (warm_start.x if x0 is None else x0, warm_start.multipliers["lam_x"], warm_start.multipliers["lam_g"])
    use_memory = (from_memory and settings.memory and settings.name == "ipopt" and x0 is None
                  and warm_start is None)
    found = memory.nearest(nlp) if use_memory else None
    if found is not None:
        start = (found[0].x, found[0].lam_x, found[0].lam_g,
                 RESOLVE_OPTIONS if found[1] == 0.0 else WARM_START_OPTIONS)
    elif start is None and x0 is None and coarse.uses_coarse_start(nlp):
        return _solve_from_coarse(nlp, options, progress, use_memory)
    solution = _solve_nlpsol(nlp, x0, options, progress, start)
    if found is not None:
        entry, dist = found
        where = "shipped" if memory.SHIPPED in entry.source.parents else "stored"
        solution.stats["memory_start"] = f"{where} solution {entry.source.name} at distance {dist:.3g}"
        solution.stats["memory_distance"] = dist
        if not solution.success:
            cold = _solve_nlpsol(nlp, x0, options, progress, None)
            better = _cold_is_better(solution, cold)
            kept, other = (cold, solution) if better else (solution, cold)
            kept.stats["memory_start"] = (f"{solution.stats['memory_start']}: the warm solve failed "
                                          f"({solution.status}); kept the {'cold' if better else 'warm'} solve "
                                          f"({kept.status}, NLP objective {kept.nlp_objective:.6g} against "
                                          f"{other.nlp_objective:.6g})")
            kept.stats["memory_distance"] = dist
            solution = _charged(kept, solution, cold)
        elif settings.memory_check:
            solution = _keep_the_better(solution, _solve_nlpsol(nlp, x0, options, progress, None), dist)
    elif use_memory:
        solution.stats["memory_start"] = "cold: no stored solution of this structure"
    if use_memory and solution.success:
        memory.remember(nlp, solution.x, solution.multipliers["lam_x"], solution.multipliers["lam_g"],
                        solution.nlp_objective)
    return solution


def _keep_the_better(warm: Solution, cold: Solution, dist: float) -> Solution:
    """`solver.memory_check`: of a successful warm solve and a cold one, the one with the lower NLP objective
    (the warm one on a tie or when the cold one failed), with both recorded in `stats["memory_start"]`."""
    better = cold.success and cold.nlp_objective < warm.nlp_objective
    kept = cold if better else warm
    gap = (warm.nlp_objective - cold.nlp_objective) / max(abs(cold.nlp_objective), 1e-300)
    kept.stats["memory_start"] = (f"{warm.stats['memory_start']}; checked against a cold solve ({cold.status}, "
                                  f"NLP objective {cold.nlp_objective:.9g} against the warm {warm.nlp_objective:.9g}, "
                                  f"warm - cold = {gap:+.1e} relative): kept the {'cold' if better else 'warm'} solve")
    kept.stats["memory_distance"] = dist
    kept.stats["memory_check"] = "cold" if better else "warm"
    return _charged(kept, warm, cold)


def _cold_is_better(started: Solution, cold: Solution) -> bool:
    """After a started (warm or coarse-started) solve failed: whether to keep the cold solve instead
    (it succeeded, or neither is feasible and it violates the constraints less)."""
    return cold.success or (not started.feasible and cold.max_violation < started.max_violation)


def _charged(kept: Solution, first: Solution, second: Solution) -> Solution:
    """`kept` (one of two solves of the same NLP) charged both solves' time and iterations."""
    kept.solve_time = first.solve_time + second.solve_time
    kept.iterations = max(first.iterations, 0) + max(second.iterations, 0)
    return kept


def _solve_from_coarse(nlp: ManifoldNLP, options: dict[str, Any] | None, progress, use_memory: bool) -> Solution:
    """`nlp` (2-D) started from the solution of its coarse NLP (`stsopt.solver.coarse`); solved cold
    instead when the coarse solve fails, and again cold (keeping the better) when the started one fails.

    `solve_time` and `iterations` include the coarse solve; `stats["coarse_start"]` says how it went.
    """
    problem = coarse.coarse_problem(nlp.problem)
    small = _derived_nlp(nlp, "coarse_start", problem, lambda: build(problem))
    first = _solve_once(small, None, options, progress, None, from_memory=use_memory)
    if not first.success:
        solution = _solve_nlpsol(nlp, None, options, progress, None)
        solution.stats["coarse_start"] = f"cold: the coarse solve failed ({first.status})"
    else:
        solution = _solve_nlpsol(nlp, None, options, progress, coarse.start_from(small, first, nlp))
        columns = problem.sampling.vertical_constraint_samples
        solution.stats["coarse_start"] = (f"from the coarse NLP ({columns} s_v constraint columns): "
                                          f"{first.iterations} iterations, {first.solve_time:.3g} s")
        if not solution.success:
            cold = _solve_nlpsol(nlp, None, options, progress, None)
            better = _cold_is_better(solution, cold)
            kept = cold if better else solution
            kept.stats["coarse_start"] = (f"{solution.stats['coarse_start']}; the started solve failed "
                                          f"({solution.status}): kept the {'cold' if better else 'started'} solve")
            solution = _charged(kept, solution, cold)
    if use_memory:
        solution.stats["memory_start"] = "cold: no stored solution of this structure (coarse start)"
    solution.stats["coarse_iterations"] = max(first.iterations, 0)
    solution.stats["coarse_solve_time"] = first.solve_time
    solution.solve_time += first.solve_time
    solution.build_time += first.build_time
    solution.iterations = max(solution.iterations, 0) + max(first.iterations, 0)
    if use_memory and solution.success:
        memory.remember(nlp, solution.x, solution.multipliers["lam_x"], solution.multipliers["lam_g"],
                        solution.nlp_objective)
    return solution


def _solve_nlpsol(nlp: ManifoldNLP, x0, options: dict[str, Any] | None, progress, start) -> Solution:
    """One `nlpsol` solve of `nlp` (the primitive under `solve`).

    Args:
        start: None, or (x, lam_x, lam_g) to start from, optionally with the IPOPT options of that
            start as a fourth element (default `WARM_START_OPTIONS`; under the user's options).
    """
    settings = nlp.problem.solver
    user = dict(settings.options)
    user.update(options or {})
    warm = start is not None
    if warm and settings.name == "ipopt":
        user = {**(start[3] if len(start) > 3 else WARM_START_OPTIONS), **user}
    opts = solver_options(settings.name, user)
    check_solver_name(settings.name)
    single_thread_solver_blas()
    t0 = time.perf_counter()
    report = _to_terminal(progress)
    try:
        with casadi_chatter():
            solver, compile_info, library = make_nlpsol(nlp, settings.name, opts, settings.compile, progress=report)
    except RuntimeError as exc:
        msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else repr(exc)
        msg = msg.split("] ")[-1] if "] " in msg else msg
        raise ProblemError(f"solver.options = {user!r}: casadi refused them for solver {settings.name!r} "
                           f"({msg[:300]})") from None
    setup = time.perf_counter() - t0
    args = {"x0": nlp.x0 if x0 is None else x0, "p": nlp.p_value,
            "lbx": nlp.lbx, "ubx": nlp.ubx, "lbg": nlp.lbg, "ubg": nlp.ubg}
    if warm:
        args["x0"], args["lam_x0"], args["lam_g0"] = start[:3]
    t1 = time.perf_counter()
    with casadi_chatter() as chatter:
        out = solver(**args)
    solve_time = time.perf_counter() - t1
    stats = solver.stats()
    if chatter:
        compile_info = {**compile_info, "casadi_warnings": chatter[:20]}
    x_solver = np.array(out["x"]).ravel()
    if library is not None:
        check_compiled(nlp, library, x_solver)
    # Interior-point solvers may relax bounds by ~1e-8: project the control
    # points onto the box so the convex-hull argument gives joint limits that
    # hold exactly, and recompute the lifted part from them.
    x = np.clip(x_solver, nlp.lbx, nlp.ubx)
    x = nlp.complete(nlp.weights(x), user=x)
    nlp_objective, objective, violation, worst = nlp.assess(x)
    multipliers = {"lam_x": np.array(out["lam_x"]).ravel(), "lam_g": np.array(out["lam_g"]).ravel()}
    return Solution(nlp_objective=nlp_objective,
        x=x, weights=nlp.weights(x), status=str(stats.get("return_status", "unknown")),
        solver_success=bool(stats.get("success", False)),
        feasible=violation <= settings.tolerance,
        iterations=_iterations(stats), objective=objective,
        max_violation=violation, build_time=nlp.build_time + setup, solve_time=solve_time,
        solver=settings.name, options={k: v for k, v in opts.items()},
        stats={**_json_stats(stats), **compile_info}, worst=worst, multipliers=multipliers)


def table_entry(single: ManifoldNLP, s: float) -> ManifoldNLP:
    """A one-posture pointwise NLP moved to the table entry at `s`.

    Only the parameter `samples.s` (the entry's own force s f_max) and the
    labels change, so every entry shares one NLP structure (and one compiled
    library).
    """
    if single.basis.kind != "table" or single.basis.n != 1:
        raise ValueError("table_entry needs a one-posture pointwise NLP (build(problem, samples=[s]))")
    old = float(single.sample_s[0])
    values = single.layout.unpack(single.p_value)
    values["samples.s"] = np.array([s])
    label_old, label_new = f"s={old:.4f}", f"s={s:.4f}"
    return dataclasses.replace(
        single, p_value=single.layout.vector(values), sample_s=np.array([s]), cost_samples=np.array([s]),
        constraint_samples=np.array([s]), labels=[lbl.replace(label_old, label_new) for lbl in single.labels])


def solve_problem(problem: Problem, options: dict[str, Any] | None = None,
                  progress=None) -> tuple[ManifoldNLP, Solution]:
    """Build and solve `problem` (`build`, then `solve`: the same path as every other entry point).

    With `variant = "pointwise"` and `solver.pointwise = "independent"`
    (default) every table entry is its own NLP (one posture, the force of its
    sample), solved from the default posture, as a lookup table is built; the
    entries differ only in a parameter, so they share one NLP structure. The
    returned NLP is the joint table problem, used to evaluate the result.
    """
    check_solver_name(problem.solver.name)
    nlp = build(problem)
    return nlp, solve(nlp, options=options, progress=progress)


def _derived_nlp(nlp: ManifoldNLP, key: str, problem: Problem, make) -> ManifoldNLP:
    """An auxiliary NLP of `nlp` (a table entry, the fixed pairs), built once per structure
    (kept with `nlp`'s derived functions, so a sweep builds it once) and moved to `problem`'s values."""
    store = nlp.derived()
    if key not in store:
        store[key] = make()
        return store[key]
    return store[key].with_values(problem)


def _solve_table(nlp: ManifoldNLP, options: dict[str, Any] | None, progress) -> Solution:
    """The pointwise table entry by entry (`solver.pointwise = "independent"`)."""
    problem = nlp.problem
    columns, iterations, build_time, solve_time = [], 0, nlp.build_time, 0.0
    statuses = []
    single = _derived_nlp(nlp, "table_entry", problem, lambda: build(problem, samples=nlp.cost_samples[:1]))
    build_time += single.build_time
    compiled = []
    warnings: list[str] = []
    for s in nlp.cost_samples:
        sol = _solve_once(table_entry(single, float(s)), None, options, progress, None, from_memory=False)
        columns.append(sol.weights[:, 0])
        iterations += max(sol.iterations, 0)
        build_time += sol.build_time - single.build_time
        solve_time += sol.solve_time
        statuses.append((s, sol.status, sol.success))
        compiled.append(bool(sol.stats.get("compiled")))
        warnings += sol.stats.get("casadi_warnings", [])[: max(0, 20 - len(warnings))]
    weights = np.column_stack(columns)
    x = nlp.complete(weights)
    objective = nlp.cost(x)
    nlp_objective, _ = nlp.evaluate(x)
    violation = nlp.max_violation(x)
    failed = [(s, st) for s, st, ok in statuses if not ok]
    status = "Solve_Succeeded" if not failed else f"{failed[0][1]} (at s = {failed[0][0]:.4f})"
    settings = problem.solver
    return Solution(
        nlp_objective=nlp_objective, x=x, weights=weights, status=status, solver_success=not failed,
        feasible=violation <= settings.tolerance, iterations=iterations, objective=objective,
        max_violation=violation, build_time=build_time, solve_time=solve_time,
        solver=f"{settings.name} x {len(columns)} (independent)",
        options=solver_options(settings.name, {**settings.options, **(options or {})}),
        stats={"samples": len(columns), "compiled_entries": sum(compiled),
               **({"casadi_warnings": warnings} if warnings else {})}, worst=nlp.worst_constraints(x))


def solve_synergies(problem: Problem, options: dict[str, Any] | None = None,
                    progress=None) -> tuple[ManifoldNLP, Solution]:
    """Build and solve a problem with learned synergies: `solve_problem` (kept for scripts that call it)."""
    return solve_problem(problem, options=options, progress=progress)


def _solve_synergies(nlp: ManifoldNLP, options: dict[str, Any] | None, progress) -> Solution:
    """Learned synergies (`joints.synergies = r`): C = P B and W solved jointly by IPOPT from
    `joints.synergy_starts` starts; the best one is kept (converged and feasible first, then the
    lowest NLP objective).

    Start 1 is the rank-r truncation of the fixed pairs' optimum (solved first; its time is
    counted); the others draw B from `numpy.random.default_rng(joints.synergy_seed)` with W the
    least-squares fit of the default posture. The result is put in canonical form
    (`stsopt.nlp.synergies.canonical`: unit-norm columns exactly, ordered, signed) and
    `Solution.stats["starts"]` lists every start; solve_time is the sum of all solves [s].
    """
    from stsopt.nlp import synergies

    problem = nlp.problem
    t0 = time.perf_counter()
    fixed_problem = problem.with_overrides({"joints.synergies": 0})
    fixed_nlp = _derived_nlp(nlp, "fixed_pairs", fixed_problem, lambda: build(fixed_problem))
    fixed = _solve_once(fixed_nlp, None, options, progress, None)
    syn, k_b = nlp.synergy, nlp.variable_slice(synergies.VARIABLE)
    rng = np.random.default_rng(problem.joints.synergy_seed)
    n = nlp.basis.n
    v_default = np.tile(syn.v_default[:, None], (1, n))
    results, spent = [], fixed.solve_time
    for k in range(problem.joints.synergy_starts):
        if k == 0:
            b, w = synergies.truncation_start(syn.pairs, fixed.weights, syn.rank)
        else:
            b = synergies.random_start(syn.pairs, syn.rank, rng)
            w = np.linalg.lstsq(syn.pairs @ b, syn.pairs @ v_default, rcond=None)[0]
        x0 = nlp.x0.copy()
        x0[k_b] = b.ravel(order="F")
        sol = _solve_once(nlp, nlp.complete(w, user=x0), options, progress, None)
        spent += sol.solve_time
        results.append(sol)
    i_best = min(range(len(results)), key=lambda i: (not results[i].success, not results[i].feasible,
                                                     np.nan_to_num(results[i].nlp_objective, nan=np.inf)))
    best = results[i_best]
    b, w = synergies.canonical(syn.pairs, syn.b_matrix(best.x[k_b]), best.weights)
    x = best.x.copy()
    x[k_b] = b.ravel(order="F")
    x = nlp.complete(w, user=x)
    violation = nlp.max_violation(x)
    starts = [{"start": "fixed pairs" if i == 0 else f"random {i}", "status": r.status, "success": r.success,
               "objective": r.objective, "nlp_objective": r.nlp_objective, "iterations": r.iterations, "solve_time": r.solve_time}
              for i, r in enumerate(results)]
    stats = {**best.stats, "starts": starts, "best_start": i_best,
             "fixed_pairs_objective": fixed.objective, "fixed_pairs_solve_time": fixed.solve_time,
             "wall_time": time.perf_counter() - t0}
    return dataclasses.replace(
        best, x=x, weights=w, objective=nlp.cost(x), nlp_objective=nlp.evaluate(x)[0], max_violation=violation,
        feasible=violation <= problem.solver.tolerance, worst=nlp.worst_constraints(x), multipliers={},
        build_time=nlp.build_time + fixed_nlp.build_time, solve_time=spent,
        iterations=sum(max(r.iterations, 0) for r in results) + max(fixed.iterations, 0), stats=stats)


def _force_hint(problem: Problem, solution: Solution) -> str:
    """`force.f_max = ...` first when the constraints the force drives (ZMP band, hand radius) fail."""
    driven = [lbl for lbl, _ in solution.worst if lbl.startswith(("zmp_band", "hand_radius"))]
    if not driven:
        return ""
    weight = ""
    try:
        from stsopt.model.robot import load_robot

        w = load_robot(problem.robot).mass * 9.81
        weight = f" ({problem.force.f_max / w:.2g} x the robot's weight of {w:.0f} N)"
    except Exception:  # the hint must never hide the infeasibility itself
        pass
    return (f"force.f_max = {problem.force.f_max:g} N{weight} cannot be held with zmp.delta = "
            f"{problem.zmp.delta:g} m and hands.radius = {problem.hands.radius:g} m (lower force.f_max or "
            f"widen the band or the radius); ")


def raise_for_status(problem: Problem, solution: Solution) -> None:
    """Raise the error that matches a failed solve; return quietly on success.

    Raises:
        ProblemError: the solver rejected the options or met invalid numbers (user input).
        InfeasibleError: the returned point violates the constraints beyond `solver.tolerance`.
        SolverError: feasible but the solver did not report convergence.
    """
    label = f"{problem.name} [{problem.variant}]"
    status = solution.status.split(" (at s")[0]
    if status in ("Invalid_Number_Detected",):
        said = _first_warning(solution.stats.get("casadi_warnings", []))
        raise ProblemError(f"problem values: {problem.solver.name} met NaN or inf in the NLP functions of {label} "
                           f"(status {status}" + (f"; casadi: {said}" if said else "") + "); check the values, "
                           f"e.g. force.f_max = {problem.force.f_max:g} N, zmp.delta = {problem.zmp.delta:g} m, and "
                           f"the numeric solver.options")
    if status in INVALID_INPUT_STATUSES:
        raise ProblemError(f"solver.options = {problem.solver.options!r}: {problem.solver.name} returned {status} "
                           f"for {label}; check the option names and values")
    if solution.success:
        return
    worst = "; ".join(f"{lbl} by {v:.3g}" for lbl, v in solution.worst) or "none"
    if not solution.feasible:
        raise InfeasibleError(
            f"{label} is infeasible: {_force_hint(problem, solution)}solver status {solution.status}, max violation "
            f"{solution.max_violation:.3g} > tolerance {problem.solver.tolerance:g}; worst constraints: {worst}",
            solution=solution, worst=solution.worst)
    raise SolverError(f"{label}: the solver did not converge (status {solution.status} after "
                      f"{solution.iterations} iterations; the last point is feasible but not optimal); "
                      f"raise ipopt.max_iter or check the solver options", solution=solution)
