"""The NLP of a 2-D manifold q(s_h, s_v) for horizontal and vertical hand force.

q(s_h, s_v) = C W Phi(s_h, s_v)^T with the tensor-product basis
(`stsopt.manifold.basis.TensorBasis`), s_h = f_h / f_max and
s_v = (f_v - fv_min) / (fv_max - fv_min). The own force of a sample is
(s_h f_max, fv_min + s_v (fv_max - fv_min)), and the static ZMP is the full
model of paper eq. 1 (hand x positions and the vertical force).

Samples are uniform grids of the unit square: the cost grid
(`manifold_samples` x `sampling.vertical_samples`; the conditional cost uses
`conditional.manifold_samples` along s_h) and the constraint grid
(`sampling.constraint_samples` x `sampling.vertical_constraint_samples`).
The kinematics are evaluated once per distinct sample (mapped), and the
coordinates at the samples are lifted into variables as in the 1-D NLP.

Costs, each averaged over the vertical samples so that they sit on the
scale of the 1-D costs:
- standard: sum over samples of (ZMP - centre)^2 at the own force;
- robust: at every sample, the hinge-squared band violation summed over
  the horizontal force samples and averaged over the vertical ones
  (`sampling.vertical_force_samples` in [fv_min, fv_max]): the whole box;
- conditional: the force weights are a product of Gaussians around the own
  force, sigma = `conditional.force_sigma` horizontally and
  sigma (fv_max - fv_min) / f_max vertically (the same width in s),
  normalised per sample; the motion terms act along s_h on every s_v row.

This module returns the pieces of a `ManifoldNLP`; `stsopt.nlp.builder.build`
assembles it.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from stsopt.manifold.basis import Basis, TensorBasis, grid_points
from stsopt.model.zmp import GRAVITY, zmp_full
from stsopt.nlp import constraints as cons
from stsopt.nlp import costs
from stsopt.nlp import parameters as params
from stsopt.nlp import samples
from stsopt.nlp.motion import MotionGrid, motion_terms, motion_weights


def surface_basis(problem) -> TensorBasis:
    """The tensor-product basis of a 2-D problem."""
    width = problem.basis.rbf_width
    return TensorBasis(Basis(problem.basis_kind, problem.basis_size, width),
                       Basis(problem.basis_kind, problem.basis.n_vertical, width))


def surface_samples(problem) -> tuple[np.ndarray, np.ndarray]:
    """(cost points, constraint points), each (N, 2) with s_v fastest."""
    m = problem.sampling
    return (grid_points(problem.manifold_samples, m.vertical_samples),
            grid_points(m.constraint_samples, m.vertical_constraint_samples))


def build_surface(problem, robot, coordination, kin, bounds: dict, x_default: np.ndarray) -> dict:
    """The fields of the 2-D `ManifoldNLP` of `problem` (see the module docstring).

    Args:
        bounds: the numeric bounds from the builder (`zmp_band`, `hand_radius`,
            `x`) for the constraint grid.
        x_default: the default posture's coordinates at every control point.
    """
    basis = surface_basis(problem)
    cost_pts, con_pts = surface_samples(problem)
    grid = samples.gather(cost_pts, con_pts)
    all_pts, cost_idx, con_idx = grid.points, grid.cost_idx, grid.con_idx
    n_s = len(all_pts)
    c = coordination.matrix
    r, n = c.shape[1], basis.n
    phi = basis(all_pts)

    weights_sym = ca.MX.sym("w", r * n)
    w = ca.reshape(weights_sym, r, n)
    lifted = problem.solver.lifted
    lift_basis = None
    if lifted:
        # Two-stage lift along the tensor structure: u_j = W (I kron psi(s_v,j)), the
        # horizontal control points at each distinct s_v, then v_p = u_j(p) phi(s_h,p).
        # Each row then couples a few variables (n_v + 1 or n_h + 1) instead of all n_h n_v,
        # which keeps the factorization of IPOPT's linear system small.
        sv_values = np.unique(all_pts[:, 1])
        n_h = basis.horizontal.n
        psi = basis.vertical(sv_values)  # (n_vs, n_v)
        k_mat = np.hstack([np.kron(np.eye(n_h), psi[j][:, None]) for j in range(len(sv_values))])
        m_mat = np.zeros((n_h * len(sv_values), n_s))
        phi_h = basis.horizontal(all_pts[:, 0])
        for p_idx, sv in enumerate(all_pts[:, 1]):
            j = int(np.searchsorted(sv_values, sv))
            m_mat[j * n_h:(j + 1) * n_h, p_idx] = phi_h[p_idx]
        n_u = k_mat.shape[1]
        z_sym = ca.MX.sym("v", r * (n_u + n_s))
        z = ca.reshape(z_sym, r, n_u + n_s)
        u, v = z[:, :n_u], z[:, n_u:]
        x = ca.vertcat(weights_sym, z_sym)
        lift = ca.vertcat(ca.vec(u - ca.mtimes(w, ca.sparsify(ca.DM(k_mat)))),
                          ca.vec(v - ca.mtimes(u, ca.sparsify(ca.DM(m_mat)))))
        lift_basis = np.vstack([k_mat.T, phi])  # values of (u, v) = W lift_basis^T
        lift_labels = ([f"lift[{name}, control point {k} at s_v={sv:.4f}]" for sv in sv_values
                        for k in range(n_h) for name in coordination.coordinates]
                       + [f"lift[{name}, {cons.where(p)}]" for p in all_pts for name in coordination.coordinates])
    else:
        x, v = weights_sym, ca.mtimes(w, ca.DM(phi.T))
    q_samples = ca.mtimes(ca.DM(c), v)
    sampled = samples.kinematics_at(kin, q_samples, len(problem.robot.hands))
    com_x, hand_x, hand_z, frames = sampled.com_x, sampled.hand_x, sampled.hand_z, sampled.frames

    n_force, n_vf = problem.force_samples, problem.sampling.vertical_force_samples
    layout = params.layout(n_force, n_s, 0, surface=True)
    p_sym = ca.MX.sym("p", layout.size)
    center, delta = layout.symbol(p_sym, "zmp.center"), layout.symbol(p_sym, "zmp.delta")
    f_max = layout.symbol(p_sym, "force.f_max")
    fv = layout.symbol(p_sym, "force.vertical")
    fv_min, fv_span = fv[0], fv[1] - fv[0]
    s_h, s_v = layout.symbol(p_sym, "samples.s"), layout.symbol(p_sym, "samples.sv")
    band = (center - delta, center + delta)
    smoothing = layout.symbol(p_sym, "cost.smoothing") if problem.cost.smoothing > 0 else 0.0
    mass = kin.mass
    h_frac, v_frac = np.linspace(0.0, 1.0, n_force), np.linspace(0.0, 1.0, n_vf)
    n_rows = problem.sampling.vertical_samples

    def own_zmp(idx):
        return zmp_full(com_x[idx], hand_x[idx], hand_z[idx], s_h[idx] * f_max, fv_min + s_v[idx] * fv_span, mass)

    def box_grid(idx):
        """ZMP at samples `idx` (rows) for every force of the box (columns: horizontal fastest)."""
        weight = mass * GRAVITY
        ones = ca.DM.ones(1, n_force)
        cols = []
        for vf in v_frac:
            fz = fv_min + float(vf) * fv_span
            num = (ca.mtimes(weight * com_x[idx] - fz * hand_x[idx], ones)
                   + ca.mtimes(hand_z[idx], f_max * ca.DM(h_frac).T))
            cols.append(num / (weight - fz))
        return ca.horzcat(*cols)

    motion = None
    kind = problem.cost_kind
    if kind == "standard":
        f = costs.standard_cost(own_zmp(cost_idx), center) / n_rows
    elif kind == "robust":
        force_weights = ca.repmat(layout.symbol(p_sym, "cost.force_weights"), n_vf, 1) / n_vf
        f = costs.robust_cost(box_grid(cost_idx), band, force_weights, smoothing) / n_rows
    else:
        weights = _box_weights(cost_pts, h_frac, v_frac, f_max, layout.symbol(p_sym, "conditional.force_sigma"))
        f = costs.conditional_cost(box_grid(cost_idx), band, weights, smoothing) / n_rows
        # along s_h on every s_v row: cost points are ordered (s_h slowest, s_v fastest), so the
        # differences along s_h are kron(D, I); the motion variables are always lifted here
        d1, d2 = (np.kron(m, np.eye(n_rows)) for m in costs.difference_matrices(problem.manifold_samples))
        motion = motion_terms(
            MotionGrid(points=cost_pts, along=cost_pts[:, 0], phi=basis(cost_pts), dphi=basis.derivative(cost_pts, 0),
                       d1=d1, d2=d2),
            kin, np.asarray(c, dtype=float), w, q_samples[:, cost_idx], com_x[cost_idx], [weights_sym],
            motion_weights(layout, p_sym), True, problem.conditional.com_derivative == "exact")
        f = f + motion["cost"]
    f_base = f
    f = f + layout.symbol(p_sym, "cost.regularization") * ca.sumsqr(weights_sym - ca.DM(x_default))

    hand_defaults = kin.frame_position(np.array([robot.q_default[j.idx_q] for j in coordination.joints]))
    named = [
        ("zmp_band", cons.zmp_band_block(own_zmp(con_idx), con_pts, problem.zmp.band)),
        ("hand_radius", cons.hand_radius_rows(frames, con_idx, hand_defaults, list(problem.robot.hands), con_pts,
                                              problem.hands.radius)),
    ]
    if lifted:
        named.append(("lift", cons.ConstraintBlock(lift, np.zeros(lift.numel()), np.zeros(lift.numel()),
                                                   lift_labels)))
    if motion is not None:
        x = ca.vertcat(x, motion["x"])
        named.extend(motion["blocks"])
    if "joint_limit" in bounds:
        named.append(("joint_limit", samples.control_point_limits(ca.mtimes(ca.DM(c), w), coordination.joints, n,
                                                                  bounds["joint_limit"])))
    return {
        "basis": basis, "x": x, "f": f, "f_base": f_base, **samples.assemble(named),
        "cost_samples": cost_pts, "constraint_samples": con_pts, "sample_s": all_pts,
        "force_samples": h_frac * problem.force.f_max, "hand_defaults": hand_defaults,
        "lift_basis": lift_basis, "lift_extra": motion["fill"] if motion is not None else None,
        "expressions": ({k: motion[k] for k in ("com_x_velocity", "com_x_acceleration")} if motion else {}),
        "w_sym": weights_sym, "p": p_sym, "layout": layout,
        "p_value": layout.vector(params.parameter_values(problem, all_pts)),
        "force_weights": params.parameter_values(problem, all_pts)["cost.force_weights"],
    }


def _box_weights(points, h_frac, v_frac, f_max, sigma):
    """Conditional weights of every force of the box at each cost point, rows summing to one.

    w proportional to exp(-(p_h - s_h f_max)^2 / (2 sigma^2)) exp(-(p_v - f_v(s_v))^2 / (2 sigma_v^2))
    with sigma_v = sigma fv_span / f_max: the same width in units of s on both axes.
    Columns follow the box grid (horizontal fastest).
    """
    dh = (h_frac[None, :] - points[:, :1]) ** 2  # (N, P_h), in units of s
    dv = (v_frac[None, :] - points[:, 1:]) ** 2  # (N, P_v)
    d2 = (dv[:, :, None] + dh[:, None, :]).reshape(len(points), -1)  # vertical slowest
    d2 = d2 - d2.min(axis=1, keepdims=True)
    e = ca.exp(-(f_max**2) / (2.0 * sigma**2) * ca.DM(d2))
    return e / ca.repmat(ca.sum2(e), 1, d2.shape[1])
