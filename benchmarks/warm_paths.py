"""Two ways to start from the solution memory's nearest entry, tried for issue 24 and not kept in stsopt.

Used by `benchmarks/memory_speed.py --paths` (which measures them against the memory's IPOPT warm
start, in the same process); docs/bench.md ("Predictor and active-set SQP from the memory") has
the numbers and why neither became a solve path.

- `predict`: a parametric predictor. From a stored solution (x*, lambda*) of values p0, Newton steps
  on the KKT system of the new values with the active set of p0 (constraints within `TIGHT` of their
  bound at p0, with a multiplier of the bound's sign), kept while the KKT residual falls (the best
  iterate is returned); the first step is the first-order (tangent) prediction of the solution at
  the new values. The start of an IPOPT solve.
- `sqp_solver`: CasADi's `sqpmethod` (exact Hessian, an active-set QP) on the compiled NLP
  functions, to be started from a stored solution and its multipliers.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spl

#: A constraint or bound is active at the stored solution when it is within this of its bound at
#: the stored values (IPOPT's interior solution keeps inactive ones with multipliers of 1e-9-1e-5
#: at slacks of 1e-4 and more; taking those as active made the first step diverge).
TIGHT = 1e-8
#: Multipliers smaller than this count as zero when the active set is read [problem units].
MULTIPLIER_FLOOR = 1e-7
#: The KKT system's (2, 2) block is -REGULARIZATION I: the active constraints of the robust Talos
#: problem are linearly dependent (IPOPT leaves 375 rows with |multiplier| > 1e-6, of rank 325: `degeneracy`).
REGULARIZATION = 1e-10


@dataclass
class Prediction:
    """What `predict` returns.

    Attributes:
        x, lam_x, lam_g: the predicted primal point and multipliers (CasADi's signs).
        residuals: the KKT residual (max norm of stationarity, active constraints' residuals,
            inactive constraints' violations, wrong-signed multipliers) before each step.
        steps: Newton steps taken to the returned point.
        seconds: wall time of the prediction [s].
    """

    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    residuals: list[float] = field(default_factory=list)
    steps: int = 0
    seconds: float = 0.0

    @property
    def residual(self) -> float:
        """The KKT residual at the returned point."""
        return min(self.residuals) if self.residuals else float("inf")


def stored_values(nlp, entry) -> dict[str, np.ndarray]:
    """The parameter vector and bounds an entry of the memory was solved for (`memory.value_vector`
    stores an infinite bound as 0: it is taken from `nlp`, where the structure makes it infinite)."""
    parts = {"p": nlp.p_value, "lbx": nlp.lbx, "ubx": nlp.ubx, "lbg": nlp.lbg, "ubg": nlp.ubg}
    out, at = {}, 0
    for name, now in parts.items():
        now = np.ravel(np.asarray(now, dtype=float))
        stored = np.asarray(entry.values[at:at + len(now)], dtype=float)
        out[name] = np.where(np.isfinite(now), stored, now)
        at += len(now)
    return out


def _active(value, lower, upper, lam, fixed) -> np.ndarray:
    """+1 (upper bound active), -1 (lower) or 0 per row; `fixed` rows (equalities) are +1."""
    at_upper = (lam > MULTIPLIER_FLOOR) & (upper - value < TIGHT)
    at_lower = (lam < -MULTIPLIER_FLOOR) & (value - lower < TIGHT)
    return np.where(fixed, 1, np.where(at_upper, 1, np.where(at_lower, -1, 0)))


def predict(nlp, functions: dict, entry, max_steps: int = 3) -> Prediction:
    """The predictor from `entry` (a `stsopt.solver.memory.Entry`) to `nlp`'s values.

    Args:
        nlp: the NLP at the new values.
        functions: the compiled NLP functions (`CompiledNLP.functions`: nlp_g, nlp_grad_f,
            nlp_jac_g, nlp_hess_l).
        entry: the stored solution to start from.
        max_steps: Newton steps at most (1: the tangent prediction only).
    """
    t0 = time.perf_counter()
    p = nlp.p_value
    lbg, ubg, lbx, ubx = (np.asarray(v, dtype=float) for v in (nlp.lbg, nlp.ubg, nlp.lbx, nlp.ubx))
    old = stored_values(nlp, entry)
    x, lam_x, lam_g = (np.array(v, dtype=float) for v in (entry.x, entry.lam_x, entry.lam_g))
    n, m = len(x), len(lam_g)
    equal = lbg == ubg
    g_old = np.array(functions["nlp_g"](x, old["p"])).ravel()
    act_g = _active(g_old, old["lbg"], old["ubg"], lam_g, equal)
    act_x = _active(x, old["lbx"], old["ubx"], lam_x, np.zeros(n, dtype=bool))
    lam_g, lam_x = np.where(act_g != 0, lam_g, 0.0), np.where(act_x != 0, lam_x, 0.0)
    result = Prediction(x=x.copy(), lam_x=lam_x.copy(), lam_g=lam_g.copy())
    for step in range(max_steps + 1):
        _, grad_f = functions["nlp_grad_f"](x, p)
        g, jac_g = functions["nlp_jac_g"](x, p)
        grad_f, g = np.array(grad_f).ravel(), np.array(g).ravel()
        jac = jac_g.sparse()
        rows_g, rows_x = np.flatnonzero(act_g), np.flatnonzero(act_x)
        bound_g = np.where(act_g[rows_g] > 0, ubg[rows_g], lbg[rows_g])
        bound_x = np.where(act_x[rows_x] > 0, ubx[rows_x], lbx[rows_x])
        outside_g = np.maximum(0.0, np.maximum(g - ubg, lbg - g))
        outside_g[rows_g] = 0.0
        outside_x = np.maximum(0.0, np.maximum(x - ubx, lbx - x))
        outside_x[rows_x] = 0.0
        wrong_sign = np.concatenate([np.where(equal, 0.0, np.maximum(0.0, -act_g * lam_g)),
                                     np.maximum(0.0, -act_x * lam_x)])
        residual_c = np.concatenate([g[rows_g] - bound_g, x[rows_x] - bound_x])
        residual = max(np.abs(grad_f + jac.T @ lam_g + lam_x).max(), np.abs(residual_c).max(initial=0.0),
                       outside_g.max(initial=0.0), outside_x.max(initial=0.0), wrong_sign.max(initial=0.0))
        if result.residuals and residual >= result.residual:
            result.residuals.append(residual)
            break  # no better than the best point: keep that one
        result.residuals.append(residual)
        result.x, result.lam_x, result.lam_g, result.steps = x.copy(), lam_x.copy(), lam_g.copy(), step
        if step == max_steps or residual < 1e-12:
            break
        hess = functions["nlp_hess_l"](x, p, 1.0, lam_g).sparse()
        hess = hess + sp.triu(hess, 1).T
        picks = sp.csc_matrix((np.ones(len(rows_x)), (np.arange(len(rows_x)), rows_x)), shape=(len(rows_x), n))
        active = sp.vstack([jac[rows_g, :], picks]).tocsc()
        k = active.shape[0]
        kkt = sp.bmat([[hess, active.T], [active, -REGULARIZATION * sp.eye(k)]], format="csc")
        solution = spl.splu(kkt).solve(-np.concatenate([grad_f, residual_c]))
        x = x + solution[:n]
        lam_g, lam_x = np.zeros(m), np.zeros(n)
        lam_g[rows_g], lam_x[rows_x] = solution[n:n + len(rows_g)], solution[n + len(rows_g):]
        # the active set for the next step: drop wrong-signed multipliers, add violated rows
        g_new = np.array(functions["nlp_g"](x, p)).ravel()
        act_g = np.where(equal, 1, np.where((act_g != 0) & (act_g * lam_g < 0), 0, act_g))
        act_g = np.where((act_g == 0) & (g_new > ubg), 1, np.where((act_g == 0) & (g_new < lbg), -1, act_g))
        act_x = np.where((act_x != 0) & (act_x * lam_x < 0), 0, act_x)
        act_x = np.where((act_x == 0) & (x > ubx), 1, np.where((act_x == 0) & (x < lbx), -1, act_x))
        lam_g, lam_x = np.where(act_g != 0, lam_g, 0.0), np.where(act_x != 0, lam_x, 0.0)
    result.seconds = time.perf_counter() - t0
    return result


def sqp_solver(nlp, compiled, qpsol: str = "qpoases", max_iter: int = 10) -> ca.Function:
    """CasADi's `sqpmethod` (exact Hessian, `qpsol`) calling the compiled functions of `nlp`'s structure.

    `compiled` is a `stsopt.solver.compiled.CompiledNLP`. sqpmethod wants the objective's gradient
    and the constraints' Jacobian in one function and the full (not triangular) Hessian: both are
    made from the library's functions.
    """
    functions = compiled.functions
    x, p = ca.MX.sym("x", nlp.x.numel()), ca.MX.sym("p", nlp.p.numel())
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", nlp.g.numel())
    f, grad_f = functions["nlp_grad_f"](x, p)
    g, jac_g = functions["nlp_jac_g"](x, p)
    jac_fg = ca.Function("nlp_jac_fg", [x, p], [f, grad_f, g, jac_g], ["x", "p"], ["f", "grad_f_x", "g", "jac_g_x"])
    hess = ca.triu2symm(functions["nlp_hess_l"](x, p, lam_f, lam_g))
    hess_lag = ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [hess], ["x", "p", "lam_f", "lam_g"],
                           ["hess_gamma_x_x"])
    qp_options = {"daqp": {}, "qrqp": {"print_iter": False, "print_header": False},
                  "qpoases": {"printLevel": "none", "sparse": True}}.get(qpsol, {})
    options = {"qpsol": qpsol, "qpsol_options": {**qp_options, "error_on_fail": False},
               "hessian_approximation": "exact", "max_iter": max_iter, "tol_pr": 1e-8, "tol_du": 1e-8,
               "print_time": False, "print_iteration": False, "print_header": False, "print_status": False,
               "error_on_fail": False, "jac_fg": jac_fg, "hess_lag": hess_lag,
               "cache": {"nlp_grad": functions["nlp_grad"]}}
    return ca.nlpsol("stsopt_sqp", "sqpmethod", compiled.nlp_function(nlp), options)


def newton_step_floor(nlp, functions: dict, x: np.ndarray, lam_g: np.ndarray, repeats: int = 20) -> dict:
    """The cost of one exact Newton step at (x, lam_g) [s]: the compiled function evaluations and a
    sparse LU (SciPy's SuperLU) of the KKT system with the equality constraints and the
    constraints tight at x. The lower bound of any Newton-type method on this problem."""
    p = nlp.p_value
    t0 = time.perf_counter()
    for _ in range(repeats):
        functions["nlp_grad_f"](x, p)
        g, jac_g = functions["nlp_jac_g"](x, p)
        hess = functions["nlp_hess_l"](x, p, 1.0, lam_g)
    evaluations = (time.perf_counter() - t0) / repeats
    g = np.array(g).ravel()
    rows = np.flatnonzero((nlp.lbg == nlp.ubg) | (nlp.ubg - g < TIGHT) | (g - nlp.lbg < TIGHT))
    h = hess.sparse()
    h = h + sp.triu(h, 1).T
    a = jac_g.sparse()[rows, :]
    kkt = sp.bmat([[h, a.T], [a, -REGULARIZATION * sp.eye(len(rows))]], format="csc")
    t0 = time.perf_counter()
    for _ in range(repeats):
        spl.splu(kkt).solve(np.ones(kkt.shape[0]))
    return {"evaluations": evaluations, "factorization": (time.perf_counter() - t0) / repeats,
            "kkt_size": kkt.shape[0], "kkt_nnz": kkt.nnz}


def degeneracy(nlp, functions: dict, solution) -> str:
    """Why active-set methods struggle at a solution of the robust problem, in one line: the rank of
    the rows IPOPT left active (|multiplier| > 1e-6), the smallest eigenvalue of the Lagrangian's
    Hessian and of its reduction to those rows' null space, and the objective IPOPT gains by its
    bound relaxation (sum of |multiplier| x how far its point lies outside the bound)."""
    import scipy.linalg

    p, x, lam_g = nlp.p_value, solution.x, solution.multipliers["lam_g"]
    g, jac = functions["nlp_jac_g"](x, p)
    g, jac = np.array(g).ravel(), jac.sparse().toarray()
    hess = functions["nlp_hess_l"](x, p, 1.0, lam_g).sparse()
    hess = (hess + sp.triu(hess, 1).T).toarray()
    active = (nlp.lbg == nlp.ubg) | (np.abs(lam_g) > 1e-6)
    null = scipy.linalg.null_space(jac[active])
    reduced = np.linalg.eigvalsh(null.T @ hess @ null)
    inequality = nlp.lbg < nlp.ubg
    excess = np.where(lam_g > 0, g - nlp.ubg, np.where(lam_g < 0, nlp.lbg - g, 0.0))
    gain = float(np.sum(np.abs(lam_g[inequality]) * np.maximum(excess[inequality], 0.0)))
    return (f"{active.sum()} active rows of rank {len(x) - null.shape[1]}; Hessian's smallest eigenvalue "
            f"{np.linalg.eigvalsh(hess)[0]:.3g}, reduced Hessian's {reduced[0]:.3g}; the bound relaxation's gain "
            f"sum |lambda| x excess = {gain:.3g} (largest excess {excess[inequality].max():.2g})")


#: IPOPT options tried on the warm start (on top of `WARM_START_OPTIONS`), by label (`--ipopt-options`)
IPOPT_CANDIDATES = {
    "WARM_START_OPTIONS only": {},
    "first_hessian_perturbation 1e-2": {"ipopt.first_hessian_perturbation": 1e-2},
    "first_hessian_perturbation 1e-6": {"ipopt.first_hessian_perturbation": 1e-6},
    "perturb_inc_fact_first 1e4": {"ipopt.perturb_inc_fact_first": 1e4},
    "perturb_dec_fact 0.1": {"ipopt.perturb_dec_fact": 0.1},
    "mu_min 1e-9": {"ipopt.mu_min": 1e-9},
    "warm-start fractions 1e-6": {"ipopt.warm_start_bound_frac": 1e-6, "ipopt.warm_start_slack_bound_frac": 1e-6,
                                  "ipopt.warm_start_slack_bound_push": 1e-6},
    "tau_min 0.999": {"ipopt.tau_min": 0.999},
    "adaptive_mu_safeguard_factor 0": {"ipopt.adaptive_mu_safeguard_factor": 0.0},
    "kappa_d 0": {"ipopt.kappa_d": 0.0},
}


def ipopt_option_table(nlp, base, fractions) -> None:
    """Print, per `IPOPT_CANDIDATES` entry, the warm start's iterations and best-of-2 IPOPT time per
    value, and the largest objective difference from the cold solves."""
    import stsopt
    from stsopt.solver.solve import WARM_START_OPTIONS

    moved = [nlp.with_values({"zmp.delta": 0.05 * (1 + f)}) for f in fractions]
    cold = [stsopt.solve(m) for m in moved]
    for label, extra in IPOPT_CANDIDATES.items():
        its, times, gaps = [], [], []
        for m, c in zip(moved, cold):
            runs = [stsopt.solve(m, warm_start=base, options={**WARM_START_OPTIONS, **extra}) for _ in range(2)]
            its.append(runs[0].iterations)
            times.append(min(r.solve_time for r in runs))
            gaps.append(runs[0].nlp_objective / c.nlp_objective - 1)
        print(f"{label:32s} iterations {its}, IPOPT {[round(t * 1e3) for t in times]} ms (sum {sum(times) * 1e3:.0f}), "
              f"largest |objective difference| {max(abs(g) for g in gaps):.1e}", flush=True)


def main() -> None:
    """The distance table: from the solution at zmp.delta = 0.05, each value 0.2-10 % away solved by
    IPOPT's warm start, the predictor (Newton steps until converged or no better, at most 8) and the
    SQP (each QP solver given); objectives relative to a cold solve with exact bounds.

        .venv/bin/python benchmarks/warm_paths.py [--fractions 0.002 0.01 ...] [--qpsol qpoases daqp]
        .venv/bin/python benchmarks/warm_paths.py --ipopt-options --fractions 0.002 0.01 0.02 0.05 -0.05
    """
    import argparse
    import os
    import tempfile

    parser = argparse.ArgumentParser(description=main.__doc__.splitlines()[0])
    parser.add_argument("--fractions", type=float, nargs="+", default=[0.002, 0.01, 0.02, 0.05, 0.1, -0.05, -0.1])
    parser.add_argument("--qpsol", nargs="+", default=["qpoases", "daqp"])
    parser.add_argument("--ipopt-options", action="store_true",
                        help="instead, the IPOPT warm-start options of IPOPT_CANDIDATES at --fractions")
    args = parser.parse_args()
    os.environ.setdefault("STSOPT_CACHE", tempfile.mkdtemp(prefix="stsopt-warm-paths-"))
    import stsopt
    from stsopt.solver import memory
    from stsopt.solver.compiled import compile_nlp
    from stsopt.solver.solve import WARM_START_OPTIONS

    problem = stsopt.load_problem("talos_sts").with_overrides({"variant": "robust", "solver.memory": False,
                                                               "solver.compile": True})
    nlp = stsopt.build(problem)
    compiled = compile_nlp(nlp)
    base = stsopt.solve(nlp)
    if args.ipopt_options:
        ipopt_option_table(nlp, base, args.fractions)
        return
    entry = memory.Entry(values=memory.value_vector(nlp), x=base.x, lam_x=base.multipliers["lam_x"],
                         lam_g=base.multipliers["lam_g"], objective=base.nlp_objective, source=None)
    exact = stsopt.solve(nlp, options={"ipopt.bound_relax_factor": 0.0})
    print(f"zmp.delta 0.05: {degeneracy(nlp, compiled.functions, base)}; a cold solve with exact bounds is "
          f"{exact.nlp_objective - base.nlp_objective:.3g} ({exact.nlp_objective / base.nlp_objective - 1:+.2e} "
          f"relative) above the default one", flush=True)
    solvers = {name: sqp_solver(nlp, compiled, name, max_iter=15) for name in args.qpsol}
    for fraction in args.fractions:
        moved = nlp.with_values({"zmp.delta": 0.05 * (1 + fraction)})
        cold = stsopt.solve(moved)
        exact = stsopt.solve(moved, options={"ipopt.bound_relax_factor": 0.0})
        warm = stsopt.solve(moved, warm_start=base, options=WARM_START_OPTIONS)
        pred = predict(moved, compiled.functions, entry, max_steps=8)
        gap = exact.nlp_objective / cold.nlp_objective - 1
        line = (f"{fraction:+.1%}: cold {cold.iterations} it; exact-bounds cold {gap:+.1e} from it; IPOPT warm {warm.iterations} it ({warm.solve_time * 1e3:.0f} ms); predictor KKT residual "
                f"{' '.join(f'{r:.0e}' for r in pred.residuals)} (kept step {pred.steps}, {pred.seconds * 1e3:.0f} ms), "
                f"objective {moved.evaluate(pred.x)[0] / exact.nlp_objective - 1:+.1e} to exact-bounds cold")
        for name, solver in solvers.items():
            out = solver(x0=entry.x, lam_x0=entry.lam_x, lam_g0=entry.lam_g, p=moved.p_value, lbx=moved.lbx,
                         ubx=moved.ubx, lbg=moved.lbg, ubg=moved.ubg)
            stats = solver.stats()
            x = np.array(out["x"]).ravel()
            line += (f"; sqp/{name} {stats.get('iter_count')} it {stats.get('return_status')}, objective "
                     f"{moved.evaluate(x)[0] / exact.nlp_objective - 1:+.1e}, violation {moved.max_violation(x):.0e}")
        print(line, flush=True)


if __name__ == "__main__":
    main()
