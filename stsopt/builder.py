"""Problem builder: assembles basis, coordination, kinematics, ZMP, costs and
constraints into one NLP (paper eq. 8) that CasADi's ``nlpsol`` can solve.

Decision variables: the coordinated control points W (r x n), stacked as
x = vec(W) = [w_1; ...; w_n], so that q(s) = (phi(s) kron C) x = C W phi(s)^T.

Compact structure (facts.md: the naive form is 40x slower): the kinematics
are evaluated once per manifold sample; the ZMP for every force sample is then
a cheap (affine, for the simplified model) function of the CoM and hand
positions at that sample.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from . import constraints as cons
from . import costs
from .basis import Basis, uniform_samples
from .coordination import Coordination, build_coordination
from .errors import ProblemError
from .kinematics import SymbolicKinematics
from .problem import Problem
from .robot import Robot, load_robot
from .zmp import GRAVITY
from .zmp import zmp as zmp_model


@dataclass
class ManifoldNLP:
    """An inspectable NLP: ``min f(x) s.t. lbg <= g(x) <= ubg, lbx <= x <= ubx``.

    Attributes:
        problem: the validated problem it was built from.
        robot, coordination, basis, kinematics: the model pieces.
        x, f, g: CasADi MX decision vector, cost and constraints.
        lbx, ubx, lbg, ubg, x0: numeric bounds and initial guess.
        labels: one label per row of g (e.g. ``zmp_band[s=0.5000]``).
        cost_samples, constraint_samples, force_samples: s and force grids.
        hand_defaults: default hand positions (3 x n_hands) [m].
        build_time: wall time to build [s].
    """

    problem: Problem
    robot: Robot
    coordination: Coordination
    basis: Basis
    kinematics: SymbolicKinematics
    x: ca.MX
    f: ca.MX
    g: ca.MX
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    x0: np.ndarray
    labels: list[str]
    cost_samples: np.ndarray
    constraint_samples: np.ndarray
    force_samples: np.ndarray
    force_weights: np.ndarray
    hand_defaults: np.ndarray
    lift_basis: np.ndarray | None = None
    f_base: ca.MX | None = None
    w_sym: ca.MX | None = None
    build_time: float = 0.0
    extra_terms: list[str] = field(default_factory=list)
    _user_terms: object = 0

    @property
    def shape(self) -> tuple[int, int]:
        """(number of columns of W: coordinates, number of control points)."""
        return self.coordination.matrix.shape[1], self.basis.n

    def weights(self, x) -> np.ndarray:
        """Control points W (r x n) from a decision vector."""
        r, n = self.shape
        return np.asarray(x, dtype=float)[: r * n].reshape((n, r)).T

    def complete(self, weights: np.ndarray) -> np.ndarray:
        """Decision vector for control points W (r x n), lifted part made consistent."""
        weights = np.asarray(weights, dtype=float)
        x = weights.T.ravel()
        if self.lift_basis is not None:
            x = np.concatenate([x, (weights @ self.lift_basis.T).T.ravel()])
        return x

    def nlp_dict(self) -> dict:
        return {"x": self.x, "f": self.f, "g": self.g}

    def evaluate(self, x) -> tuple[float, np.ndarray]:
        """NLP objective (with regularization and user terms) and constraints at ``x``."""
        fn = ca.Function("nlp_eval", [self.x], [self.f, self.g])
        f, g = fn(np.asarray(x, dtype=float))
        return float(f), np.array(g).ravel()

    def cost(self, x) -> float:
        """The problem's own cost at ``x``: the paper's standard or robust cost [m^2],
        without the regularization (user cost terms are included)."""
        base = self.f_base if self.f_base is not None else self.f
        fn = ca.Function("cost_eval", [self.x], [base + self._user_terms])
        return float(fn(np.asarray(x, dtype=float)))

    def violations(self, x) -> np.ndarray:
        """Per-row violation of the constraints at ``x`` (0 when satisfied)."""
        _, g = self.evaluate(x)
        return np.maximum(np.maximum(self.lbg - g, g - self.ubg), 0.0)

    def max_violation(self, x) -> float:
        """Largest violation of g and of the variable bounds at ``x``."""
        x = np.asarray(x, dtype=float)
        v = self.violations(x)
        vx = np.maximum(np.maximum(self.lbx - x, x - self.ubx), 0.0)
        return float(max(v.max(initial=0.0), vx.max(initial=0.0)))

    def worst_constraints(self, x, count: int = 5) -> list[tuple[str, float]]:
        v = self.violations(x)
        order = np.argsort(-v)[:count]
        return [(self.labels[i], float(v[i])) for i in order if v[i] > 0]

    def add_cost(self, term: ca.MX, name: str = "user_cost") -> None:
        """Add a user cost term (an MX expression of ``self.x``)."""
        self.f = self.f + term
        self._user_terms = self._user_terms + term
        self.extra_terms.append(name)

    def add_constraint(self, expr: ca.MX, lower, upper, name: str = "user") -> None:
        """Add user constraint rows ``lower <= expr <= upper`` (MX of ``self.x``)."""
        expr = ca.vec(expr)
        n = expr.numel()
        self.g = ca.vertcat(self.g, expr)
        self.lbg = np.concatenate([self.lbg, np.broadcast_to(np.asarray(lower, float), (n,))])
        self.ubg = np.concatenate([self.ubg, np.broadcast_to(np.asarray(upper, float), (n,))])
        self.labels += [f"{name}[{i}]" for i in range(n)]
        self.extra_terms.append(name)

    # Symbolic helpers for user terms --------------------------------------
    def active_at(self, s: float) -> ca.MX:
        """Active joint values q(s) as an MX expression of the control points."""
        r, n = self.shape
        w = ca.reshape(self.w_sym, r, n)
        phi = self.basis(np.array([s]))
        return ca.mtimes(ca.mtimes(ca.DM(self.coordination.matrix), w), ca.DM(phi.T))


def build(problem: Problem, samples: np.ndarray | None = None) -> ManifoldNLP:
    """Build the NLP of ``problem`` (its variant picks basis and cost).

    Args:
        problem: validated problem.
        samples: for the pointwise variant only: build the table for these
            values of s instead of ``sampling.manifold_samples`` (one posture
            per value; a single value gives a one-posture NLP).
    """
    start = time.perf_counter()
    robot = load_robot(problem.robot)
    coordination = build_coordination(robot, problem.joints)
    if samples is not None and problem.variant != "pointwise":
        raise ValueError("samples= is only meaningful for the pointwise variant")
    n_basis = problem.basis_size if samples is None else len(samples)
    basis = Basis(problem.basis_kind, n_basis, problem.basis.rbf_width)
    hands = list(problem.robot.hands)
    kin = SymbolicKinematics(robot, coordination.joints, hands)

    m = problem.sampling
    cost_s = uniform_samples(m.manifold_samples) if samples is None else np.asarray(samples, dtype=float)
    if problem.variant == "pointwise":
        constraint_s = cost_s  # the lookup table: constraints at its own entries only
    else:
        constraint_s = uniform_samples(m.constraint_samples)
    all_s = np.unique(np.round(np.concatenate([cost_s, constraint_s]), 12))
    index = {float(s): i for i, s in enumerate(all_s)}
    cost_idx = [index[float(np.round(s, 12))] for s in cost_s]
    con_idx = [index[float(np.round(s, 12))] for s in constraint_s]

    c = coordination.matrix
    r, n = c.shape[1], basis.n
    n_s = len(all_s)
    phi = basis(all_s)
    weights_sym = ca.MX.sym("w", r * n)
    w = ca.reshape(weights_sym, r, n)
    lifted = problem.solver.lifted and not (basis.kind == "table" and n == n_s)
    if lifted:
        # Lifted form: the coordinates at each sample are variables of their own,
        # tied to the control points by linear equalities. The Hessian of the
        # Lagrangian is then block-diagonal in the samples (cheap to compute).
        v_sym = ca.MX.sym("v", r * n_s)
        v = ca.reshape(v_sym, r, n_s)
        x = ca.vertcat(weights_sym, v_sym)
        lift = ca.vec(v - ca.mtimes(w, ca.DM(phi.T)))
    else:
        x = weights_sym
        v = ca.mtimes(w, ca.DM(phi.T))
    q_samples = ca.mtimes(ca.DM(c), v)  # d x N
    # One kinematics function, mapped over the samples: CasADi differentiates
    # it once, not N inlined copies.
    com, frames = kin.function.map(len(all_s))(q_samples)  # 3 x N, 3 x (n_hands N)
    nh = len(hands)
    com_x = com[0, :].T
    hand_x = ca.mtimes(ca.reshape(frames[0, :], nh, len(all_s)).T, ca.DM.ones(nh, 1)) / nh
    hand_z = ca.mtimes(ca.reshape(frames[2, :], nh, len(all_s)).T, ca.DM.ones(nh, 1)) / nh
    hand_cols = [frames[:, i * nh:(i + 1) * nh] for i in range(len(all_s))]

    f_max = problem.force.f_max
    band = problem.zmp.band
    mass = kin.mass
    if problem.zmp.model == "full" and abs(problem.force.vertical_ratio) * f_max >= 0.9 * mass * GRAVITY:
        raise ProblemError(f"force.vertical_ratio = {problem.force.vertical_ratio}: the vertical force "
                           f"{abs(problem.force.vertical_ratio) * f_max:.0f} N at f_max nearly cancels the weight "
                           f"{mass * GRAVITY:.0f} N; expected |ratio| * f_max < 0.9 m g")

    def zmp_at(idx, forces):
        """ZMP for samples ``idx`` (rows) and forces (columns or one per row)."""
        cx, hx, hz = com_x[idx], hand_x[idx], hand_z[idx]
        return zmp_model(problem.zmp.model, cx, hx, hz, forces, problem.force.vertical_ratio, mass)

    # Cost ---------------------------------------------------------------
    p = np.linspace(0.0, f_max, m.force_samples)
    weights = np.array(problem.cost.force_weights or np.ones(m.force_samples), dtype=float)
    if problem.cost_kind == "robust" and problem.cost.integration == "exact":
        slope = hand_z[cost_idx] / (mass * GRAVITY)
        f = costs.robust_cost_exact(com_x[cost_idx], slope, band, f_max, f_max / (m.force_samples - 1))
    elif problem.cost_kind == "robust":
        if problem.zmp.model == "simplified":  # affine in the force: one outer product
            ones = ca.DM.ones(1, len(p))
            grid = (ca.mtimes(com_x[cost_idx], ones)
                    + ca.mtimes(hand_z[cost_idx], ca.DM(p).T) / (mass * GRAVITY))
        else:
            grid = ca.horzcat(*[zmp_at(cost_idx, float(pj)) for pj in p])
        f = costs.robust_cost(grid, band, weights, problem.cost.smoothing)
    else:
        own = zmp_at(cost_idx, ca.DM(cost_s * f_max))
        f = costs.standard_cost(own, problem.zmp.center)

    v_default = coordination.coordinate_values(np.array([robot.q_default[j.idx_q] for j in coordination.joints]))
    x_default = np.tile(v_default, n)
    f_base = f  # the paper's cost, without solver-side terms
    if problem.cost.regularization > 0 and problem.variant != "pointwise":
        f = f + problem.cost.regularization * ca.sumsqr(weights_sym - ca.DM(x_default))

    # Constraints --------------------------------------------------------
    # the robot's own default posture (not its projection onto the range of C)
    hand_defaults = kin.frame_position(np.array([robot.q_default[j.idx_q] for j in coordination.joints]))
    blocks = [
        cons.zmp_band_block(zmp_at(con_idx, ca.DM(constraint_s * f_max)), constraint_s, band),
        cons.hand_radius_block([hand_cols[i] for i in con_idx], hand_defaults, hands,
                               constraint_s, problem.hands.radius),
    ]
    if lifted:
        blocks.append(cons.ConstraintBlock(
            lift, np.zeros(r * n_s), np.zeros(r * n_s),
            [f"lift[{name}, s={s:.4f}]" for s in all_s for name in coordination.coordinates]))
    lbx = np.full(r * n, -np.inf)
    ubx = np.full(r * n, np.inf)
    margin = problem.limits.margin
    if problem.limits.mode == "control_points":
        bounds = cons.coordinate_bounds(coordination, margin)
        if bounds is not None:
            lbx, ubx = np.tile(bounds[0], n), np.tile(bounds[1], n)
        else:
            lo_q, hi_q = cons.joint_limits(coordination, margin)
            cw = ca.mtimes(ca.DM(c), w)
            labels = [f"joint_limit[{j.name}, control point {k}]" for k in range(n) for j in coordination.joints]
            blocks.append(cons.ConstraintBlock(ca.vec(cw), np.tile(lo_q, n), np.tile(hi_q, n), labels))
    else:
        blocks.append(cons.sample_limit_block(q_samples[:, con_idx], coordination, constraint_s, margin))

    g = ca.vertcat(*[b.expr for b in blocks])
    lbg = np.concatenate([b.lower for b in blocks])
    ubg = np.concatenate([b.upper for b in blocks])
    labels = [label for b in blocks for label in b.labels]
    w0 = np.clip(x_default, lbx, ubx)
    x0 = w0
    if lifted:
        n_lift = r * n_s
        lbx = np.concatenate([lbx, np.full(n_lift, -np.inf)])
        ubx = np.concatenate([ubx, np.full(n_lift, np.inf)])
        x0 = np.concatenate([w0, (w0.reshape(n, r).T @ phi.T).T.ravel()])
    return ManifoldNLP(
        problem=problem, robot=robot, coordination=coordination, basis=basis, kinematics=kin,
        x=x, f=f, g=g, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, x0=x0, labels=labels,
        cost_samples=cost_s, constraint_samples=constraint_s, force_samples=p,
        force_weights=weights, hand_defaults=hand_defaults, lift_basis=phi if lifted else None,
        w_sym=weights_sym, f_base=f_base,
        build_time=time.perf_counter() - start)
