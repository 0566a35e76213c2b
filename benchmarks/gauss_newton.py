"""A Gauss-Newton Hessian for the robust cost against IPOPT's exact Hessian, in one process.

    .venv/bin/python benchmarks/gauss_newton.py [--values 0.045 0.05 0.055] [--max-iter 500] [--tol 1e-8]

The robust cost (paper eq. 6) is a sum of squares, sum_ij w_j (relu(z_ij - hi)^2 + relu(lo - z_ij)^2),
and the regularization lambda ||W - W_default||^2 is one too: f = ||R(x)||^2 with R the stacked
residuals sqrt(w_j) relu(...) and sqrt(lambda) (W - W_default). The Gauss-Newton Hessian of the
Lagrangian keeps the constraints' exact curvature (the ZMP band and hand radius are nonlinear in the
kinematics) and replaces the cost's by 2 J_R^T J_R, i.e. it drops the kinematics' curvature weighted
by the residuals. Both run uncompiled (CasADi's virtual machine), from the default posture, with
stsopt's IPOPT options; the residuals are taken from the builder's robust-cost term as it builds the
NLP, and `f == ||R||^2` is checked at the start point before anything is timed.

Prints, per value of zmp.delta: iterations, status, solve time, time in the Lagrangian Hessian and
the objective of each, and their ratios. Times are wall-clock on this machine; compare within one run.
"""

from __future__ import annotations

import argparse
import time

import casadi as ca

import stsopt
from stsopt.nlp import costs, terms
from stsopt.solver.solve import DEFAULT_OPTIONS


def _robust_residuals(problem) -> tuple[object, ca.MX]:
    """Build `problem`'s NLP and the residual vector R of its robust cost and regularization."""
    captured = {}
    original = terms.RobustCost.cost

    def cost(self, nlp):
        z = nlp.box_zmp(nlp.grid.cost_idx)
        lo, hi = nlp.band
        w = ca.sqrt(ca.repmat(ca.vec(nlp.robust_weights()).T, z.shape[0], 1))
        captured["cost"] = ca.vertcat(ca.vec(w * costs.hinge(z - hi, nlp.smoothing)),
                                      ca.vec(w * costs.hinge(lo - z, nlp.smoothing)))
        captured["regularization"] = ca.sqrt(nlp.par("cost.regularization")) * (nlp.w_sym - ca.DM(nlp.x_default))
        return original(self, nlp)

    terms.RobustCost.cost = cost
    try:
        nlp = stsopt.build(problem)
    finally:
        terms.RobustCost.cost = original
    return nlp, ca.vertcat(captured["cost"], captured["regularization"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--values", type=float, nargs="+", default=[0.045, 0.05, 0.055], help="zmp.delta [m]")
    parser.add_argument("--max-iter", type=int, default=500)
    parser.add_argument("--tol", type=float, default=1e-8, help="ipopt.tol (stsopt's default 1e-8)")
    args = parser.parse_args()
    problem = stsopt.load_problem("talos_sts").with_overrides({"variant": "robust", "solver.compile": False,
                                                               "solver.memory": False})
    nlp, residuals = _robust_residuals(problem)
    x, p = nlp.x, nlp.p
    gap = float(ca.Function("gap", [x, p], [nlp.f - ca.sumsqr(residuals)])(nlp.x0, nlp.p_value))
    assert abs(gap) < 1e-12, f"f - ||R||^2 = {gap} at the start point: the residuals are not the cost"
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", nlp.g.numel())
    jac = ca.jacobian(residuals, x)
    hessian = 2 * lam_f * ca.mtimes(jac.T, jac) + ca.hessian(ca.dot(lam_g, nlp.g), x)[0]
    gauss_newton = ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [ca.triu(hessian)],
                               ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    options = {**DEFAULT_OPTIONS["ipopt"], "ipopt.max_iter": args.max_iter, "ipopt.tol": args.tol}
    solvers = {"exact": ca.nlpsol("exact", "ipopt", nlp.nlp_dict(), options),
               "gauss-newton": ca.nlpsol("gn", "ipopt", nlp.nlp_dict(), {**options, "hess_lag": gauss_newton})}
    print(f"robust Talos problem, uncompiled, ipopt.tol {args.tol:g}, max_iter {args.max_iter}")
    for delta in args.values:
        moved = nlp.with_values({"zmp.delta": delta})
        row = {}
        for name, solver in solvers.items():
            t0 = time.perf_counter()
            out = solver(x0=moved.x0, p=moved.p_value, lbx=moved.lbx, ubx=moved.ubx, lbg=moved.lbg, ubg=moved.ubg)
            wall = time.perf_counter() - t0
            st = solver.stats()
            row[name] = (st["iter_count"], st["return_status"], wall, st["t_wall_nlp_hess_l"], float(out["f"]),
                         st["n_call_nlp_hess_l"])
            it, status, wall, hess, f, calls = row[name]
            print(f"zmp.delta {delta:.4f} {name:13s} {it:5d} it  {status:28s} {wall:8.3f} s  Hessian {hess:7.3f} s "
                  f"({hess / max(calls, 1) * 1e3:.2f} ms per call)  objective {f:.10g}", flush=True)
        e, g = row["exact"], row["gauss-newton"]
        print(f"  gauss-newton / exact: iterations {g[0] / e[0]:.1f}, time {g[2] / e[2]:.1f}, Hessian per call "
              f"{(g[3] / max(g[5], 1)) / (e[3] / max(e[5], 1)):.2f}, objective rel. diff {g[4] / e[4] - 1:+.1e}")


if __name__ == "__main__":
    main()
