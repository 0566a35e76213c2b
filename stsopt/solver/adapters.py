"""NLP solvers by name, each with its accuracy settings translated to its own options.

Every adapter solves the same `ManifoldNLP` and
returns a `SolverRun`; the benchmark checks the result independently.
CasADi plugins run on the lifted NLP as built; SciPy methods run on the
compact (non-lifted) NLP of the same problem, whose 77 variables are the
control points themselves (the paper's set-up).
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from stsopt.nlp.builder import ManifoldNLP
from stsopt.solver.compiled import check_compiled, make_nlpsol
from stsopt.solver import memory
from stsopt.solver.solve import DEFAULT_OPTIONS, WARM_START_OPTIONS, _iterations, single_thread_solver_blas

#: Named accuracy settings. ``tol``: the solver's optimality tolerance;
#: ``violation``: largest constraint violation accepted by the success check
#: [m, m^2 or rad]; ``objective_rel``: accepted relative gap to the best
#: verified objective of the problem; ``objective_abs``: an absolute floor for
#: that gap [m^2] (the functional cost is ~0: a relative gap means nothing there).
SETTINGS: dict[str, dict[str, float]] = {
    "low": {"tol": 1e-4, "violation": 1e-4, "objective_rel": 2e-2, "objective_abs": 1e-5},
    "default": {"tol": 1e-6, "violation": 1e-6, "objective_rel": 5e-3, "objective_abs": 1e-6},
    "high": {"tol": 1e-8, "violation": 1e-8, "objective_rel": 1e-3, "objective_abs": 1e-7},
}


@dataclass
class SolverRun:
    """One solve.

    Attributes:
        x: the returned decision vector of the NLP the adapter solved.
        weights: control points W (r x n) [rad].
        status: the solver's own status text; solver_success its own verdict.
        iterations: iterations (-1 when unknown).
        build_time: set-up time (solver construction, compilation) [s].
        solve_time: wall time of the solve call [s].
        function_time: part of `solve_time` spent evaluating NLP functions [s].
    """

    weights: np.ndarray
    status: str
    solver_success: bool
    iterations: int
    build_time: float
    solve_time: float
    function_time: float
    x: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class Solver:
    """A named solver configuration."""

    name: str
    description: str
    run: Callable[..., SolverRun]
    lifted: bool = True
    unavailable: str = ""  # non-empty: why the solver does not apply here
    prepare_run: Callable[..., None] | None = None

    def solve(self, nlp: ManifoldNLP, settings: str, x0: np.ndarray | None = None,
              time_limit: float = 120.0, reuse: dict | None = None) -> SolverRun:
        return self.run(nlp, SETTINGS[settings], x0, time_limit, reuse if reuse is not None else {})

    def prepare(self, nlp: ManifoldNLP, settings: str, time_limit: float = 120.0, reuse: dict | None = None) -> None:
        """What `solve` would set up first (solver construction, compilation), into `reuse`: the bench
        runs it before a solve's time limit starts (a compile is not a solve)."""
        if self.prepare_run is not None:
            self.prepare_run(nlp, SETTINGS[settings], time_limit, reuse if reuse is not None else {})


# CasADi plugins ----------------------------------------------------------------
def _casadi_prepare(plugin: str, options: Callable[[dict, float], dict], compiled: bool = False):
    """Construct (and, `compiled`, compile) the plugin's solver for an NLP into `reuse`; returns its key."""
    def prepare(nlp: ManifoldNLP, st: dict, time_limit: float, reuse: dict, extra: dict | None = None):
        key = ("casadi", plugin, compiled, id(nlp), st["tol"], tuple(sorted((extra or {}).items())))
        single_thread_solver_blas()
        if key not in reuse:
            solver, _, library = make_nlpsol(nlp, plugin, {**options(st, time_limit), **(extra or {})}, compiled,
                                             name="bench")
            reuse[key] = solver, library
        return key

    return prepare


def _casadi_call(nlp: ManifoldNLP, solver, library, build: float, **starts) -> SolverRun:
    """Call a constructed CasADi solver on `nlp` (from `starts`: x0, lam_x0, lam_g0) and time it."""
    t1 = time.perf_counter()
    out = solver(p=nlp.p_value, lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lbg, ubg=nlp.ubg, **starts)
    wall = time.perf_counter() - t1
    stats = solver.stats()
    x = np.array(out["x"]).ravel()
    if library is not None:
        check_compiled(nlp, library, x)
    fun = sum(v for k, v in stats.items() if k.startswith("t_wall_nlp_") and isinstance(v, float))
    return SolverRun(weights=nlp.weights(x), status=str(stats.get("return_status", stats.get("success"))),
                     solver_success=bool(stats.get("success", False)), iterations=_iterations(stats),
                     build_time=build, solve_time=wall, function_time=min(fun, wall), x=x,
                     extra={"lam_x": np.array(out["lam_x"]).ravel(), "lam_g": np.array(out["lam_g"]).ravel()})


def _casadi_run(plugin: str, options: Callable[[dict, float], dict], compiled: bool = False):
    """A CasADi plugin; `compiled`: on the NLP functions compiled once per problem (stsopt.compiled)."""
    prepare = _casadi_prepare(plugin, options, compiled)

    def run(nlp: ManifoldNLP, st: dict, x0, time_limit: float, reuse: dict) -> SolverRun:
        t0 = time.perf_counter()
        solver, library = reuse[prepare(nlp, st, time_limit, reuse)]
        return _casadi_call(nlp, solver, library, time.perf_counter() - t0, x0=nlp.x0 if x0 is None else x0)

    return run, prepare


#: Values moved to make the neighbours of a problem the memory solver's store holds: (value, factors).
MEMORY_NEIGHBOURS = (("zmp.delta", (0.9, 1.1)), ("force.f_max", (0.9, 1.1)))


def _memory_run(options: Callable[[dict, float], dict]):
    """IPOPT compiled, started from the nearest solution in a store of the problem's neighbours.

    The store (`stsopt.solver.memory`, in a folder of the bench run) holds cold solutions of the same
    NLP at the `MEMORY_NEIGHBOURS` values (solved in `prepare`, untimed); the problem's own values are
    never in it, so every timed solve is of a never-seen value, as in use.
    """
    prepare_cold = _casadi_prepare("ipopt", options, compiled=True)

    def prepare(nlp: ManifoldNLP, st: dict, time_limit: float, reuse: dict):
        key = ("memory", id(nlp), st["tol"])
        if key not in reuse:
            if "memory-root" not in reuse:  # removed with `reuse` (the run); `scratch`: the bench's folder
                reuse["memory-root"] = tempfile.TemporaryDirectory(prefix="stsopt-bench-memory-",
                                                                   dir=reuse.get("scratch"))
            root = Path(reuse["memory-root"].name)
            root = root / f"{id(nlp)}-{st['tol']:g}"
            solver, library = reuse[prepare_cold(nlp, st, time_limit, reuse)]
            for name, factors in MEMORY_NEIGHBOURS:
                for factor in factors:
                    other = nlp.with_values({name: factor * nlp.problem.setting(name)})
                    run = _casadi_call(other, solver, library, 0.0, x0=other.x0)
                    if run.solver_success:
                        memory.remember(other, run.x, run.extra["lam_x"], run.extra["lam_g"], 0.0, root=root)
            reuse[key] = root, prepare_cold(nlp, st, time_limit, reuse, extra=WARM_START_OPTIONS)
        return reuse[key]

    def run(nlp: ManifoldNLP, st: dict, x0, time_limit: float, reuse: dict) -> SolverRun:
        t0 = time.perf_counter()
        root, warm_key = prepare(nlp, st, time_limit, reuse)
        solver, library = reuse[warm_key]
        build = time.perf_counter() - t0
        t1 = time.perf_counter()
        found = memory.nearest(nlp, root=root, shipped=None) if x0 is None else None
        lookup = time.perf_counter() - t1
        if found is None:  # a given start (the bench's warm run) or an empty store: like ipopt_compiled
            cold_solver, _ = reuse[_casadi_prepare("ipopt", options, True)(nlp, st, time_limit, reuse)]
            return _casadi_call(nlp, cold_solver, library, build, x0=nlp.x0 if x0 is None else x0)
        entry, _ = found
        out = _casadi_call(nlp, solver, library, build, x0=entry.x, lam_x0=entry.lam_x, lam_g0=entry.lam_g)
        out.solve_time += lookup  # the look-up is part of the solve
        return out

    return run, prepare


def _ipopt_options(extra: dict) -> Callable[[dict, float], dict]:
    def options(st: dict, time_limit: float) -> dict:
        opts = dict(DEFAULT_OPTIONS["ipopt"])
        opts.update({"ipopt.tol": st["tol"], "ipopt.constr_viol_tol": st["violation"],
                     "ipopt.max_cpu_time": time_limit})
        opts.update(extra)
        return opts

    return options


def _sqp_options(plugin: str, qpsol: str, qp_opts: dict) -> Callable[[dict, float], dict]:
    def options(st: dict, time_limit: float) -> dict:
        opts = {"qpsol": qpsol, "qpsol_options": {"error_on_fail": False, **qp_opts}, "max_iter": 100,
                "tol_pr": st["violation"], "tol_du": st["tol"], "print_time": False,
                "print_header": False, "print_iteration": False, "print_status": False,
                "convexify_strategy": "eigen-clip", "error_on_fail": False}
        if plugin == "feasiblesqpmethod":
            opts.pop("print_status", None)
        return opts

    return options


# SciPy ------------------------------------------------------------------------------
def _scipy_run(method: str, exact: bool):
    def run(nlp: ManifoldNLP, st: dict, x0, time_limit: float, reuse: dict) -> SolverRun:
        from scipy.optimize import NonlinearConstraint, minimize

        t0 = time.perf_counter()
        key = ("scipy-fns", id(nlp))
        if key not in reuse:
            x, p = nlp.x, nlp.p
            fns = {
                "f": ca.Function("f", [x, p], [nlp.f]),
                "g": ca.Function("g", [x, p], [nlp.g]),
                "df": ca.Function("df", [x, p], [ca.gradient(nlp.f, x)]),
                "dg": ca.Function("dg", [x, p], [ca.jacobian(nlp.g, x)]),
            }
            reuse[key] = fns
        fns = reuse[key]
        if method == "trust-constr" and "hf" not in fns:  # the SLSQP runs share the other functions
            x, p = nlp.x, nlp.p
            lam = ca.MX.sym("lam", nlp.g.numel())
            fns["hf"] = ca.Function("hf", [x, p], [ca.hessian(nlp.f, x)[0]])
            fns["hg"] = ca.Function("hg", [x, p, lam], [ca.hessian(ca.dot(lam, nlp.g), x)[0]])
        build = time.perf_counter() - t0
        clock = {"t": 0.0}

        def timed(fn):
            def wrapped(*args):
                t = time.perf_counter()
                out = np.array(fn(*args))
                clock["t"] += time.perf_counter() - t
                return out
            return wrapped

        pv = nlp.p_value
        f = timed(lambda v: float(fns["f"](v, pv)))
        g = timed(lambda v: np.array(fns["g"](v, pv)).ravel())
        df = timed(lambda v: np.array(fns["df"](v, pv)).ravel())
        dg = timed(lambda v: np.array(fns["dg"](v, pv)))
        bounds = [(None if np.isinf(lo) else lo, None if np.isinf(hi) else hi) for lo, hi in zip(nlp.lbx, nlp.ubx)]
        start = nlp.x0 if x0 is None else x0
        deadline = time.perf_counter() + time_limit

        class _Timeout(Exception):
            pass

        def guard(v):  # stop runs that exceed the time limit
            if time.perf_counter() > deadline:
                raise _Timeout
            return f(v)

        t1 = time.perf_counter()
        try:
            if method == "SLSQP":
                eq = nlp.lbg == nlp.ubg
                lo_rows = ~eq & np.isfinite(nlp.lbg)
                hi_rows = ~eq & np.isfinite(nlp.ubg)
                cons = [{"type": "ineq", "fun": lambda v: np.concatenate([g(v)[lo_rows] - nlp.lbg[lo_rows],
                                                                           nlp.ubg[hi_rows] - g(v)[hi_rows]])}]
                if exact:
                    cons[0]["jac"] = lambda v: np.vstack([dg(v)[lo_rows], -dg(v)[hi_rows]])
                if eq.any():
                    cons.append({"type": "eq", "fun": lambda v: g(v)[eq] - nlp.lbg[eq]})
                    if exact:
                        cons[1]["jac"] = lambda v: dg(v)[eq]
                res = minimize(guard, start, jac=df if exact else None, method="SLSQP", bounds=bounds,
                               constraints=cons, options={"maxiter": 500, "ftol": st["tol"] * 1e-2})
            else:
                hf = timed(lambda v: np.array(fns["hf"](v, pv)))
                hg = timed(lambda v, w: np.array(fns["hg"](v, pv, w)))
                con = NonlinearConstraint(g, nlp.lbg, nlp.ubg, jac=dg, hess=hg)
                res = minimize(guard, start, jac=df, hess=hf, method="trust-constr", bounds=bounds,
                               constraints=[con], options={"maxiter": 1000, "gtol": st["tol"],
                                                           "xtol": st["tol"] * 1e-2, "verbose": 0})
            x, status, ok, nit = res.x, str(res.message), bool(res.success), int(getattr(res, "nit", -1))
        except _Timeout:
            x, status, ok, nit = start, f"time limit {time_limit:g} s exceeded", False, -1
        wall = time.perf_counter() - t1
        return SolverRun(weights=nlp.weights(x), status=status, solver_success=ok, iterations=nit,
                         build_time=build, solve_time=wall, function_time=min(clock["t"], wall), x=np.asarray(x))

    return run


def _unavailable(reason: str):
    def run(*_args, **_kwargs):  # pragma: no cover - never called for unavailable solvers
        raise RuntimeError(reason)

    return run


def _casadi(name: str, description: str, run_and_prepare) -> Solver:
    run, prepare = run_and_prepare
    return Solver(name, description, run, prepare_run=prepare)


SOLVERS: dict[str, Solver] = {s.name: s for s in [
    _casadi("ipopt", "IPOPT, exact Hessian (stsopt's default options)", _casadi_run("ipopt", _ipopt_options({}))),
    _casadi("ipopt_lbfgs", "IPOPT, limited-memory Hessian",
           _casadi_run("ipopt", _ipopt_options({"ipopt.hessian_approximation": "limited-memory"}))),
    _casadi("ipopt_compiled", "IPOPT, exact Hessian, NLP functions compiled with gcc -O1 (cached per NLP structure)",
           _casadi_run("ipopt", _ipopt_options({}), compiled=True)),
    _casadi("ipopt_compiled_memory", "ipopt_compiled started from the nearest solution in a solution memory of the "
            "problem's neighbours (zmp.delta and force.f_max -+10 %; stsopt.solver.memory)",
            _memory_run(_ipopt_options({}))),
    _casadi("sqpmethod_qrqp", "CasADi sqpmethod with the qrqp QP solver (eigen-clip convexified Hessian)",
           _casadi_run("sqpmethod", _sqp_options("sqpmethod", "qrqp",
                                                  {"print_iter": False, "print_header": False}))),
    _casadi("sqpmethod_qpoases", "CasADi sqpmethod with qpOASES",
           _casadi_run("sqpmethod", _sqp_options("sqpmethod", "qpoases", {"printLevel": "none"}))),
    _casadi("sqpmethod_osqp", "CasADi sqpmethod with OSQP",
           _casadi_run("sqpmethod", _sqp_options("sqpmethod", "osqp", {"osqp": {"verbose": False}}))),
    _casadi("feasiblesqpmethod", "CasADi feasiblesqpmethod (qrqp)",
           _casadi_run("feasiblesqpmethod", _sqp_options("feasiblesqpmethod", "qrqp",
                                                          {"print_iter": False, "print_header": False}))),
    Solver("blocksqp", "CasADi blocksqp", _unavailable("blocksqp"), unavailable=(
        "needs the HSL linear solver ma27 (libhsl.so), which the PyPI casadi wheel does not ship")),
    Solver("fatrop", "CasADi fatrop", _unavailable("fatrop"), unavailable=(
        "structure detection needs an optimal-control stage structure (its 'equality' option); "
        "this NLP is not a stage-wise OCP")),
    Solver("slsqp_exact", "SciPy SLSQP, exact CasADi gradients (compact NLP)", _scipy_run("SLSQP", True),
           lifted=False),
    Solver("slsqp_fd", "SciPy SLSQP, finite-difference gradients (the paper's set-up; baseline)",
           _scipy_run("SLSQP", False), lifted=False),
    Solver("trust_constr", "SciPy trust-constr, exact CasADi gradients and Hessians (compact NLP)",
           _scipy_run("trust-constr", True), lifted=False),
]}
BASELINE = "slsqp_fd"
