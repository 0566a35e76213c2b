"""The conditional cost's motion terms along s, for 1-D and 2-D manifolds alike.

1.0 mean((1 - s^2) x_com'^2) + 0.01 mean(x_com''^2) + 1e-3 mean((1 - s^2) ||q'||^2)
(weights `conditional.com_velocity`, `com_acceleration`, `joint_velocity`,
NLP parameters), with derivatives along s (along s_h on every s_v row of a
2-D manifold). q'(s) = C W phi'(s)^T is exact and linear in the control
points. x_com' and x_com'' are finite differences of x_com on the (uniform)
cost samples, or, with `conditional.com_derivative = "exact"`, x_com' =
J_com(q) q' by automatic differentiation and x_com'' by differences of it.

Lifted: the coordinate derivatives u_i = W phi'(s_i)^T and the differenced
quantity y_i (x_com, or x_com' when exact) are variables of their own, tied
by equalities. The terms are then quadratic in (u, y) with a banded Hessian;
written directly in the control points the q' term alone makes the Hessian
dense in W, and IPOPT's Lagrangian Hessian took 175 ms per call instead of
~5 ms (measured, 41 x 41 samples).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from stsopt.nlp import constraints as cons
from stsopt.nlp import costs


@dataclass(frozen=True)
class MotionGrid:
    """Where the motion terms are evaluated.

    Attributes:
        points: the cost samples (values of s, or (s_h, s_v) points) [-].
        along: s (or s_h) of each cost sample: the (1 - s^2) weight and the differences act along it.
        phi: basis rows at the cost samples (N x n).
        dphi: their derivative along s (or s_h) (N x n).
        d1: first-difference matrix along s on the cost samples (N x N).
        d2: second-difference matrix along s on the cost samples (N x N).
    """

    points: np.ndarray
    along: np.ndarray
    phi: np.ndarray
    dphi: np.ndarray
    d1: np.ndarray
    d2: np.ndarray


def motion_terms(grid: MotionGrid, kinematics, cm, w: ca.MX, q_cost: ca.MX, com_x_cost: ca.MX, fill_inputs: list,
                 weights: list, lifted: bool, exact: bool) -> dict:
    """The motion terms on `grid` (see the module docstring).

    Args:
        kinematics: the symbolic kinematics (`SymbolicKinematics`).
        cm: C (d x r), a matrix or an MX expression (learned synergies).
        w: the control points W (r x n), MX.
        q_cost: the joint values at the cost samples (d x N), MX.
        com_x_cost: x_com at the cost samples (N x 1), MX.
        fill_inputs: the symbols the lifted variables' values depend on (W, and B of learned synergies).
        weights: the three motion weights (MX parameters).

    Returns:
        {"cost": MX, "x": extra variables or None, "blocks": [(name, ConstraintBlock)],
        "fill": Function of `fill_inputs` giving the extra variables' values or None,
        "com_x_velocity", "com_x_acceleration": MX at the cost samples}.
    """
    n_s = len(grid.points)
    r = w.shape[0]
    d1, d2 = ca.DM(grid.d1), ca.DM(grid.d2)
    cm = ca.DM(cm) if isinstance(cm, np.ndarray) else cm
    u_direct = ca.mtimes(w, ca.DM(grid.dphi.T))  # r x N, exact
    if exact:
        jac = ca.Function("com_x_gradient", [kinematics.q], [ca.jacobian(kinematics.com[0], kinematics.q).T])

    def com_velocity(qs, u):
        """x_com' = grad x_com(q) . q' at each sample (exact)."""
        return ca.sum1(jac.map(n_s)(qs) * ca.mtimes(cm, u)).T

    out = {"x": None, "blocks": [], "fill": None}
    if lifted:
        u_sym, y_sym = ca.MX.sym("u", r * n_s), ca.MX.sym("y", n_s)
        u, y = ca.reshape(u_sym, r, n_s), y_sym
        y_expr = com_velocity(q_cost, u) if exact else com_x_cost
        coords = [f"c{k}" for k in range(r)]
        out["x"] = ca.vertcat(u_sym, y_sym)
        out["blocks"] = [
            ("lift_velocity", cons.ConstraintBlock(ca.vec(u - u_direct), np.zeros(r * n_s), np.zeros(r * n_s),
                                                   [f"lift_velocity[{k}, {cons.where(p)}]" for p in grid.points
                                                    for k in coords])),
            ("lift_com", cons.ConstraintBlock(y - y_expr, np.zeros(n_s), np.zeros(n_s),
                                              [f"lift_com[{cons.where(p)}]" for p in grid.points])),
        ]
        q_direct = ca.mtimes(cm, ca.mtimes(w, ca.DM(grid.phi.T)))
        y_direct = (com_velocity(q_direct, u_direct) if exact
                    else kinematics.function.map(n_s)(q_direct)[0][0, :].T)
        out["fill"] = ca.Function("lift_motion", fill_inputs, [ca.vertcat(ca.vec(u_direct), y_direct)])
    else:
        u = u_direct
        y = com_velocity(q_cost, u) if exact else com_x_cost
    xd, xdd = (y, ca.mtimes(d1, y)) if exact else (ca.mtimes(d1, y), ca.mtimes(d2, y))
    out["cost"] = costs.motion_cost(grid.along, xd, xdd, ca.mtimes(cm, u), weights)
    out["com_x_velocity"], out["com_x_acceleration"] = xd, xdd
    return out


def motion_weights(layout, p_sym: ca.MX) -> list:
    """The three motion weights of the conditional cost: blocks of the NLP parameter vector `p_sym`."""
    return [layout.symbol(p_sym, f"conditional.{k}") for k in ("com_velocity", "com_acceleration", "joint_velocity")]
