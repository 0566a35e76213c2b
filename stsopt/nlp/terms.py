"""Cost and constraint terms of the NLP, evaluated on a sample grid that is 1-D or a tensor.

The builder (`stsopt.nlp.builder.build`) makes a `SampledNLP`: the control
points, the coordinates lifted to the samples, the kinematics at every
sample and the parameter symbols, on the samples of a 1-D manifold
(`Samples1D`) or of the unit square of a 2-D one (`SamplesSurface`). The
grid says what the ZMP is at the own force and over the force box, which
force weights a cost uses and along which samples the motion is
differentiated; everything else is the same for both.

A term (pink's `Task` and `Limit` are the model) has up to three parts:
`variables` (extra decision variables), `cost` (an MX objective term) and
`constraints` (named `ConstraintBlock`s). `problem_terms` lists the terms of
a problem, and the builder loops over them: the variables, the cost and the
rows of g come out in the order of the list.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from stsopt.model.zmp import GRAVITY, zmp_full
from stsopt.model.zmp import zmp as zmp_model
from stsopt.nlp import constraints as cons
from stsopt.nlp import costs
from stsopt.nlp import parameters as params
from stsopt.nlp.motion import MotionGrid, motion_terms, motion_weights
from stsopt.nlp.samples import SampledKinematics, SampleSet, control_point_limits


@dataclass
class SampledNLP:
    """An NLP under construction, as its terms see it.

    Attributes:
        problem: the validated problem.
        kinematics: the symbolic kinematics (`SymbolicKinematics`).
        coordination: the coordination (C, or C0 = P B0 of learned synergies).
        basis: the manifold's basis (`Basis`, or `TensorBasis` in 2-D).
        grid: the distinct samples and where the cost and constraint samples sit.
        cost_points: the cost samples (values of s, or (s_h, s_v) points).
        constraint_points: the constraint samples.
        w_sym: the control points W as one vector (r n).
        w: W (r x n).
        cm: C (d x r), a matrix or the MX expression P B of learned synergies.
        q: the joint values at every sample (d x N) [rad].
        at: the kinematics at every sample.
        lift: the block tying lifted coordinates to the control points, or None.
        layout: the blocks of the parameter vector.
        p: the parameter vector (MX).
        lifted: whether the coordinates (and motion terms) are lifted into variables.
        fill_inputs: what the lifted motion variables depend on (W, and B of learned synergies).
        synergy: learned synergies, or None.
        x_default: the default posture's coordinates at every control point.
        bounds: the numeric bounds (`stsopt.nlp.builder._bounds`).
        hand_defaults: the default hand positions (3 x n_hands) [m].
    """

    problem: object
    kinematics: object
    coordination: object
    basis: object
    grid: SampleSet
    cost_points: np.ndarray
    constraint_points: np.ndarray
    w_sym: ca.MX
    w: ca.MX
    cm: object
    q: ca.MX
    at: SampledKinematics
    lift: cons.ConstraintBlock | None
    layout: params.ParameterLayout
    p: ca.MX
    lifted: bool
    fill_inputs: list
    synergy: object
    x_default: np.ndarray
    bounds: dict
    hand_defaults: np.ndarray
    _cache: dict = field(default_factory=dict, repr=False)

    # Parameters ------------------------------------------------------------
    def par(self, name: str) -> ca.MX:
        """The parameter block `name` (`stsopt.nlp.parameters`)."""
        return self.layout.symbol(self.p, name)

    @property
    def center(self) -> ca.MX:
        return self.par("zmp.center")

    @property
    def band(self) -> tuple:
        """(center - delta, center + delta) [m], MX."""
        return self.center - self.par("zmp.delta"), self.center + self.par("zmp.delta")

    @property
    def smoothing(self):
        """The softplus width [m] (a parameter), or 0: the exact hinge (structure)."""
        return self.par("cost.smoothing") if self.problem.cost.smoothing > 0 else 0.0

    @property
    def mass(self) -> float:
        return self.kinematics.mass

    @property
    def force_fraction(self) -> np.ndarray:
        """The horizontal force samples as fractions of f_max."""
        return np.linspace(0.0, 1.0, self.problem.force_samples)

    # What differs between a 1-D and a 2-D grid ------------------------------
    #: cost rows per point of the horizontal cost grid (the vertical samples; 1 in 1-D)
    rows_per_point = 1

    def own_zmp(self, idx: list[int]) -> ca.MX:
        """The static ZMP at samples `idx` for their own force [m]."""
        raise NotImplementedError

    def box_zmp(self, idx: list[int]) -> ca.MX:
        """The static ZMP at samples `idx` (rows) for every force sample (columns) [m]."""
        raise NotImplementedError

    def robust_weights(self):
        """The robust cost's weight of each force sample (columns of `box_zmp`)."""
        raise NotImplementedError

    def conditional_weights(self):
        """The conditional cost's weights w(p_j | sample i), rows summing to one."""
        raise NotImplementedError

    def motion_grid(self) -> MotionGrid:
        """Where and along what the motion terms are differentiated."""
        raise NotImplementedError

    def motion_lifted(self) -> bool:
        return self.lifted

    # Shared pieces ------------------------------------------------------------
    def motion(self) -> dict:
        """The conditional cost's motion terms (built once; `stsopt.nlp.motion`)."""
        if "motion" not in self._cache:
            idx = self.grid.cost_idx
            self._cache["motion"] = motion_terms(
                self.motion_grid(), self.kinematics, self.cm, self.w, self.q[:, idx], self.at.com_x[idx],
                self.fill_inputs, motion_weights(self.layout, self.p), self.motion_lifted(),
                self.problem.conditional.com_derivative == "exact")
        return self._cache["motion"]

    def per_row(self, cost: ca.MX) -> ca.MX:
        """A cost summed over every cost point, on the scale of the 1-D costs (averaged over s_v rows)."""
        return cost / self.rows_per_point if self.rows_per_point != 1 else cost


class Samples1D(SampledNLP):
    """The samples of a 1-D manifold q(s): the own force of sample s is s f_max."""

    def own_force(self, idx: list[int]) -> ca.MX:
        return self.par("samples.s")[idx] * self.par("force.f_max")  # [N]

    def zmp_at(self, idx: list[int], forces) -> ca.MX:
        """ZMP for samples `idx` (rows) and forces (columns or one per row) [m]."""
        at = self.at
        return zmp_model(self.problem.zmp.model, at.com_x[idx], at.hand_x[idx], at.hand_z[idx], forces,
                         self.par("force.vertical_ratio"), self.mass)

    def own_zmp(self, idx):
        return self.zmp_at(idx, self.own_force(idx))

    def box_zmp(self, idx):
        f_max, frac = self.par("force.f_max"), self.force_fraction
        if self.problem.zmp.model == "simplified":  # affine in the force: one outer product
            ones = ca.DM.ones(1, len(frac))
            return (ca.mtimes(self.at.com_x[idx], ones)
                    + ca.mtimes(self.at.hand_z[idx], f_max * ca.DM(frac).T) / (self.mass * GRAVITY))
        return ca.horzcat(*[self.zmp_at(idx, f_max * float(fj)) for fj in frac])

    def robust_weights(self):
        return self.par("cost.force_weights")

    def conditional_weights(self):
        n_force, s = self.problem.force_samples, self.cost_points
        if params.uses_profile_weights(self.problem):  # estimated outside the NLP: row-major (s_i, p_j)
            return ca.reshape(self.par("conditional.weights"), n_force, len(s)).T
        return costs.conditional_weights(s, self.force_fraction, self.par("force.f_max"),
                                         self.par("conditional.force_sigma"))

    def motion_grid(self):
        s = self.cost_points
        d1, d2 = costs.difference_matrices(len(s))
        return MotionGrid(points=s, along=s, phi=self.basis(s), dphi=self.basis.derivative(s), d1=d1, d2=d2)


class SamplesSurface(SampledNLP):
    """The samples of a 2-D manifold q(s_h, s_v): the own force of (s_h, s_v) is
    (s_h f_max, fv_min + s_v (fv_max - fv_min)), the ZMP the full model of paper eq. 1, and the
    force box the horizontal force samples times `sampling.vertical_force_samples` vertical ones."""

    @property
    def rows_per_point(self) -> int:
        return self.problem.sampling.vertical_samples

    @property
    def vertical_fraction(self) -> np.ndarray:
        return np.linspace(0.0, 1.0, self.problem.sampling.vertical_force_samples)

    def _vertical(self):
        fv = self.par("force.vertical")
        return fv[0], fv[1] - fv[0]  # fv_min, fv_max - fv_min [N]

    def own_zmp(self, idx):
        at, (fv_min, fv_span) = self.at, self._vertical()
        return zmp_full(at.com_x[idx], at.hand_x[idx], at.hand_z[idx], self.par("samples.s")[idx] * self.par("force.f_max"),
                        fv_min + self.par("samples.sv")[idx] * fv_span, self.mass)

    def box_zmp(self, idx):
        """Columns: the horizontal force fastest, then the vertical one."""
        at, (fv_min, fv_span) = self.at, self._vertical()
        weight = self.mass * GRAVITY
        ones = ca.DM.ones(1, self.problem.force_samples)
        cols = []
        for vf in self.vertical_fraction:
            fz = fv_min + float(vf) * fv_span
            num = (ca.mtimes(weight * at.com_x[idx] - fz * at.hand_x[idx], ones)
                   + ca.mtimes(at.hand_z[idx], self.par("force.f_max") * ca.DM(self.force_fraction).T))
            cols.append(num / (weight - fz))
        return ca.horzcat(*cols)

    def robust_weights(self):
        n_vf = len(self.vertical_fraction)
        return ca.repmat(self.par("cost.force_weights"), n_vf, 1) / n_vf

    def conditional_weights(self):
        """A product of Gaussians around the own force, sigma = `conditional.force_sigma` horizontally
        and sigma (fv_max - fv_min) / f_max vertically (the same width in s), rows summing to one."""
        points = self.cost_points
        dh = (self.force_fraction[None, :] - points[:, :1]) ** 2  # (N, P_h), in units of s
        dv = (self.vertical_fraction[None, :] - points[:, 1:]) ** 2  # (N, P_v)
        d2 = (dv[:, :, None] + dh[:, None, :]).reshape(len(points), -1)  # vertical slowest
        d2 = d2 - d2.min(axis=1, keepdims=True)
        f_max, sigma = self.par("force.f_max"), self.par("conditional.force_sigma")
        e = ca.exp(-(f_max**2) / (2.0 * sigma**2) * ca.DM(d2))
        return e / ca.repmat(ca.sum2(e), 1, d2.shape[1])

    def motion_grid(self):
        """Along s_h on every s_v row: cost points are ordered (s_h slowest, s_v fastest), so the
        differences along s_h are kron(D, I)."""
        pts = self.cost_points
        d1, d2 = (np.kron(m, np.eye(self.rows_per_point))
                  for m in costs.difference_matrices(self.problem.manifold_samples))
        return MotionGrid(points=pts, along=pts[:, 0], phi=self.basis(pts), dphi=self.basis.derivative(pts, 0),
                          d1=d1, d2=d2)

    def motion_lifted(self) -> bool:
        return True  # the 2-D motion variables are always lifted (dense in W otherwise)


# Terms ---------------------------------------------------------------------
class Term:
    """One part of the NLP: extra variables, a cost term, constraint rows (each optional).

    Attributes:
        name: what the term is, for reading (`describe`).
        objective: a term of the problem's own cost (`ManifoldNLP.cost`), not a solver-side one
            such as the regularization.
    """

    name = "term"
    objective = True

    def variables(self, nlp: SampledNLP) -> ca.MX | None:
        return None

    def cost(self, nlp: SampledNLP) -> ca.MX | None:
        return None

    def constraints(self, nlp: SampledNLP) -> list[tuple[str, cons.ConstraintBlock]]:
        return []


class StandardCost(Term):
    """Paper eq. 5: the squared distance of the own-force ZMP from the band centre [m^2]."""

    name = "standard cost"

    def cost(self, nlp):
        return nlp.per_row(costs.standard_cost(nlp.own_zmp(nlp.grid.cost_idx), nlp.center))


class RobustCost(Term):
    """Paper eq. 6: the band violation summed over the force samples [m^2]."""

    name = "robust cost"

    def cost(self, nlp):
        return nlp.per_row(costs.robust_cost(nlp.box_zmp(nlp.grid.cost_idx), nlp.band, nlp.robust_weights(),
                                             nlp.smoothing))


class RobustExactCost(Term):
    """Paper eq. 6 integrated exactly over [0, f_max] (simplified ZMP, 1-D)."""

    name = "robust cost (exact integral)"

    def cost(self, nlp):
        idx, f_max = nlp.grid.cost_idx, nlp.par("force.f_max")
        slope = nlp.at.hand_z[idx] / (nlp.mass * GRAVITY)
        return costs.robust_cost_exact(nlp.at.com_x[idx], slope, nlp.band, f_max,
                                       f_max / (nlp.problem.force_samples - 1))


class ConditionalCost(Term):
    """The conditional robust cost: band violations weighted by w(p | s) [m^2]."""

    name = "conditional cost"

    def cost(self, nlp):
        return nlp.per_row(costs.conditional_cost(nlp.box_zmp(nlp.grid.cost_idx), nlp.band,
                                                  nlp.conditional_weights(), nlp.smoothing))


class MotionTerms(Term):
    """The conditional cost's motion terms along s (`stsopt.nlp.motion`), with their lifted variables."""

    name = "motion terms"

    def variables(self, nlp):
        return nlp.motion()["x"]

    def cost(self, nlp):
        return nlp.motion()["cost"]

    def constraints(self, nlp):
        return list(nlp.motion()["blocks"])


class Regularization(Term):
    """lambda ||W - W_default||^2 (||B W - V0||^2 with learned synergies) [rad^2]: solver-side."""

    name = "regularization"
    objective = False

    def cost(self, nlp):
        if nlp.synergy is not None:
            reg = nlp.synergy.regularization(nlp.w)
        else:
            reg = ca.sumsqr(nlp.w_sym - ca.DM(nlp.x_default))
        return nlp.par("cost.regularization") * reg


class ZmpBand(Term):
    """The own-force ZMP inside the band at every constraint sample."""

    name = "ZMP band"

    def constraints(self, nlp):
        own = nlp.own_zmp(nlp.grid.con_idx)
        return [("zmp_band", cons.zmp_band_block(own, nlp.constraint_points, nlp.problem.zmp.band))]


class ReleaseMargin(Term):
    """`zmp.release_margin`: the static ZMP without hand force, x_com, at least the margin in front of the
    back edge of the feet at every constraint sample (a person who lets go at once leaves the robot on its
    feet)."""

    name = "release margin"

    def constraints(self, nlp):
        idx = nlp.grid.con_idx
        lower, upper = nlp.bounds["zmp_release"]
        labels = [f"zmp_release[{cons.where(p)}]" for p in nlp.constraint_points]
        return [("zmp_release", cons.ConstraintBlock(nlp.at.com_x[idx], lower, upper, labels))]


class HandRadius(Term):
    """Each hand within `hands.radius` of its default position at every constraint sample."""

    name = "hand radius"

    def constraints(self, nlp):
        return [("hand_radius", cons.hand_radius_rows(nlp.at.frames, nlp.grid.con_idx, nlp.hand_defaults,
                                                      list(nlp.problem.robot.hands), nlp.constraint_points,
                                                      nlp.problem.hands.radius))]


class Lifting(Term):
    """The equalities that tie the lifted coordinates at the samples to the control points."""

    name = "lifting"

    def constraints(self, nlp):
        return [("lift", nlp.lift)] if nlp.lift is not None else []


class UnitNorm(Term):
    """Learned synergies: unit-norm columns of C = P B."""

    name = "synergy unit norms"

    def constraints(self, nlp):
        return [("unit_norm", nlp.synergy.unit_norm_block())]


class JointLimits(Term):
    """Joint limits: on C W at the control points (they then hold for every s) when they are not
    bounds of the variables already, or at the constraint samples (`limits.mode = "samples"`)."""

    name = "joint limits"

    def constraints(self, nlp):
        problem, bounds = nlp.problem, nlp.bounds
        if problem.limits.mode == "control_points":
            if "joint_limit" not in bounds:
                return []
            cw = ca.mtimes(nlp.cm, nlp.w)
            return [("joint_limit", control_point_limits(cw, nlp.coordination.joints, nlp.basis.n,
                                                         bounds["joint_limit"]))]
        idx = nlp.grid.con_idx
        return [("joint_limit", cons.sample_limit_block(nlp.q[:, idx], nlp.coordination, nlp.constraint_points,
                                                        problem.limits.margin))]


def problem_terms(problem) -> list[Term]:
    """The terms of `problem`'s NLP, in the order of its variables, cost and constraint rows."""
    kind = problem.cost_kind
    if kind == "robust" and problem.cost.integration == "exact":
        cost: list[Term] = [RobustExactCost()]
    elif kind == "robust":
        cost = [RobustCost()]
    elif kind == "conditional":
        cost = [ConditionalCost(), MotionTerms()]
    else:
        cost = [StandardCost()]
    regularization = [Regularization()] if problem.variant != "pointwise" else []  # a table has no smoothness
    synergy = [UnitNorm()] if problem.joints.synergies else []
    release = [ReleaseMargin()] if problem.zmp.release_margin > 0 else []
    return [ZmpBand(), *release, HandRadius(), Lifting(), *cost, *regularization, *synergy, JointLimits()]


def describe(problem) -> list[str]:
    """The names of `problem`'s terms, in order (for reading and tests)."""
    return [term.name for term in problem_terms(problem)]
