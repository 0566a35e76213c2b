"""The sample grid of an NLP: where the costs and constraints are evaluated, 1-D or 2-D alike.

The NLP evaluates its terms at two grids of the manifold's parameter: the
cost samples and the constraint samples (values of s, or (s_h, s_v) points of
a 2-D manifold). `gather` merges them into the distinct samples, where the
kinematics are evaluated once each (`kinematics_at`, one mapped function);
every term then picks its rows by index. `assemble` stacks the named
constraint blocks of the terms into g with its bounds, labels and row ranges.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from stsopt.nlp.constraints import ConstraintBlock, where

#: decimals to which two samples count as the same point
SAMPLE_DECIMALS = 12


@dataclass(frozen=True)
class SampleSet:
    """The distinct samples of an NLP and where the cost and constraint grids sit among them.

    Attributes:
        points: distinct samples, sorted: (N,) values of s, or (N, 2) points (s_h, s_v).
        cost_idx: index in `points` of each cost sample, in the cost grid's order.
        con_idx: index in `points` of each constraint sample, in the constraint grid's order.
    """

    points: np.ndarray
    cost_idx: list[int]
    con_idx: list[int]

    def __len__(self) -> int:
        return len(self.points)


def gather(cost_points, constraint_points) -> SampleSet:
    """The distinct samples of a cost grid and a constraint grid (1-D values or (N, 2) points)."""
    cost = np.asarray(cost_points, dtype=float)
    con = np.asarray(constraint_points, dtype=float)
    if cost.ndim == 1:
        points = np.unique(np.round(np.concatenate([cost, con]), SAMPLE_DECIMALS))
        index = {float(s): i for i, s in enumerate(points)}

        def key(p):
            return float(np.round(p, SAMPLE_DECIMALS))
    else:
        points = np.unique(np.round(np.vstack([cost, con]), SAMPLE_DECIMALS), axis=0)
        index = {tuple(p): i for i, p in enumerate(points)}

        def key(p):
            return tuple(np.round(p, SAMPLE_DECIMALS))
    return SampleSet(points, [index[key(p)] for p in cost], [index[key(p)] for p in con])


@dataclass(frozen=True)
class SampledKinematics:
    """The kinematics at every sample, from one kinematics function mapped over them.

    Attributes:
        com_x: CoM x at each sample (N x 1) [m].
        hand_x: mean x of the hands at each sample (N x 1) [m].
        hand_z: mean z of the hands at each sample (N x 1) [m].
        frames: hand positions, 3 x (n_hands N), sample-major (column i n_hands + h) [m].
    """

    com_x: ca.MX
    hand_x: ca.MX
    hand_z: ca.MX
    frames: ca.MX


def kinematics_at(kinematics, q_samples: ca.MX, n_hands: int) -> SampledKinematics:
    """CoM and hands at the joint values `q_samples` (d x N): CasADi differentiates the one
    kinematics function once, not N inlined copies (facts.md)."""
    n = q_samples.shape[1]
    com, frames = kinematics.function.map(n)(q_samples)  # 3 x N, 3 x (n_hands N)
    ones = ca.DM.ones(n_hands, 1)
    hand_x = ca.mtimes(ca.reshape(frames[0, :], n_hands, n).T, ones) / n_hands
    hand_z = ca.mtimes(ca.reshape(frames[2, :], n_hands, n).T, ones) / n_hands
    return SampledKinematics(com_x=com[0, :].T, hand_x=hand_x, hand_z=hand_z, frames=frames)


def control_point_limits(cw: ca.MX, joints, n: int, bounds: tuple) -> ConstraintBlock:
    """Joint limits on C W at the control points (one row per joint and control point): by the
    convex hull of a non-negative partition-of-unity basis they hold for every s."""
    labels = [f"joint_limit[{j.name}, control point {k}]" for k in range(n) for j in joints]
    return ConstraintBlock(ca.vec(cw), *bounds, labels)


def assemble(named: list[tuple[str, ConstraintBlock]]) -> dict:
    """g, its bounds, one label per row and the row range of each named block, in the given order."""
    rows, row = {}, 0
    for name, block in named:
        rows[name] = slice(row, row + block.expr.numel())
        row += block.expr.numel()
    return {"g": ca.vertcat(*[b.expr for _, b in named]),
            "lbg": np.concatenate([b.lower for _, b in named]),
            "ubg": np.concatenate([b.upper for _, b in named]),
            "labels": [label for _, b in named for label in b.labels], "rows": rows}


@dataclass(frozen=True)
class Lift:
    """The coordinates at every sample, as expressions of the control points or lifted into variables.

    Attributes:
        variables: the lifted variables (appended to x after W), or None.
        coordinates: the coordinates at every sample (r x N), MX.
        block: the equalities tying the lifted variables to W, or None.
        basis_rows: the values of the lifted variables are W basis_rows^T (None when not lifted).
    """

    variables: ca.MX | None
    coordinates: ca.MX
    block: ConstraintBlock | None
    basis_rows: np.ndarray | None


def lift_direct(w: ca.MX, phi: np.ndarray, points, coordinates: list[str], lifted: bool) -> Lift:
    """Coordinates v_i = W phi(s_i)^T at the samples; lifted, each v_i is a variable of its own tied to
    W by linear equalities, so the Lagrangian's Hessian is block-diagonal in the samples."""
    r, n_s = w.shape[0], phi.shape[0]
    if not lifted:
        return Lift(None, ca.mtimes(w, ca.DM(phi.T)), None, None)
    v_sym = ca.MX.sym("v", r * n_s)
    v = ca.reshape(v_sym, r, n_s)
    labels = [f"lift[{name}, {where(s)}]" for s in points for name in coordinates]
    block = ConstraintBlock(ca.vec(v - ca.mtimes(w, ca.DM(phi.T))), np.zeros(r * n_s), np.zeros(r * n_s), labels)
    return Lift(v_sym, v, block, phi)


def lift_tensor(w: ca.MX, basis, points: np.ndarray, coordinates: list[str], lifted: bool, along: int = 1) -> Lift:
    """Coordinates at the (s_h, s_v) samples of a tensor-product basis.

    Lifted in two stages along the tensor structure: u_j = W (I kron psi(s_v,j)), the horizontal
    control points at each distinct s_v, then v_p = u_j(p) phi(s_h,p). Each row then couples a few
    variables (n_v + 1 or n_h + 1) instead of all n_h n_v, which keeps the factorization of IPOPT's
    linear system small. `along = 0` stages along s_h instead (t_i = W (phi(s_h,i) kron I), the vertical
    control points at each distinct s_h, then v_p = t_i(p) psi(s_v,p)): about 3x slower per IPOPT
    iteration on `talos_sts_2d` (benchmarks/solve_2d.py), kept to measure it.
    """
    phi = basis(points)
    if not lifted:
        return Lift(None, ca.mtimes(w, ca.DM(phi.T)), None, None)
    r, n_s = w.shape[0], len(points)
    stage_values = np.unique(points[:, along])
    stage_basis, point_basis = (basis.vertical, basis.horizontal) if along == 1 else (basis.horizontal, basis.vertical)
    at_stage, at_point, n_free = stage_basis(stage_values), point_basis(points[:, 1 - along]), point_basis.n

    def stage_matrix(row):  # W's columns are k n_v + l (the vertical index fastest)
        return np.kron(np.eye(n_free), row[:, None]) if along == 1 else np.kron(row[:, None], np.eye(n_free))

    k_mat = np.hstack([stage_matrix(at_stage[j]) for j in range(len(stage_values))])
    m_mat = np.zeros((n_free * len(stage_values), n_s))
    for p_idx, value in enumerate(points[:, along]):
        j = int(np.searchsorted(stage_values, value))
        m_mat[j * n_free:(j + 1) * n_free, p_idx] = at_point[p_idx]
    n_u = k_mat.shape[1]
    z_sym = ca.MX.sym("v", r * (n_u + n_s))
    z = ca.reshape(z_sym, r, n_u + n_s)
    u, v = z[:, :n_u], z[:, n_u:]
    expr = ca.vertcat(ca.vec(u - ca.mtimes(w, ca.sparsify(ca.DM(k_mat)))),
                      ca.vec(v - ca.mtimes(u, ca.sparsify(ca.DM(m_mat)))))
    stage = ("control point {k} at s_v={value:.4f}" if along == 1 else "vertical control point {k} at s_h={value:.4f}")
    labels = ([f"lift[{name}, {stage.format(k=k, value=value)}]" for value in stage_values for k in range(n_free)
               for name in coordinates]
              + [f"lift[{name}, {where(p)}]" for p in points for name in coordinates])
    block = ConstraintBlock(expr, np.zeros(expr.numel()), np.zeros(expr.numel()), labels)
    return Lift(z_sym, v, block, np.vstack([k_mat.T, phi]))
