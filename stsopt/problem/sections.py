"""The sections of a problem file: one validated dataclass per section, with units.

Units: forces [N], lengths [m], angles [rad].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any


from stsopt.errors import ProblemError


VARIANTS = ("pointwise", "functional", "robust", "conditional")
BASIS_KINDS = ("bernstein", "rbf", "table")
ZMP_MODELS = ("simplified", "full")
LIMIT_MODES = ("control_points", "samples")
COST_KINDS = ("standard", "robust", "conditional")
COM_DERIVATIVES = ("differences", "exact")
FORCE_MODELS = ("gaussian", "profiles")


def _fail(key: str, value: Any, expected: str) -> None:
    raise ProblemError(f"{key} = {value!r}: expected {expected}")


def _in_range(key: str, value: Any, lo: float, hi: float, what: str, lo_open: bool = False) -> None:
    """Refuse `value` outside [lo, hi] (or (lo, hi] with `lo_open`); NaN is outside every range."""
    ok = (value > lo if lo_open else value >= lo) and value <= hi
    if not ok:
        _fail(key, value, f"{what} in {'(' if lo_open else '['}{lo:g}, {hi:g}]")


#: Upper bounds of the sample counts: beyond them one NLP takes tens of minutes to build and solve,
#: or does not fit in memory (see docs/errors.md).
MAX_MANIFOLD_SAMPLES = 1001
MAX_CONSTRAINT_SAMPLES = 2001
MAX_FORCE_SAMPLES = 1001
#: Largest number of (s, force) cost terms of the robust and conditional costs
#: (manifold samples x force samples; the default robust problem has 21 x 21 = 441;
#: measured: 201 x 201 = 40 401 terms take 45 s, so the bound is several minutes).
MAX_COST_TERMS = 250_000
#: Largest controller latency [s] and human rise time [s] of the conditional `profiles` force model
#: (the simulation's grid allows h <= 60 s).
MAX_LATENCY = 2.0
MAX_RISE_TIME = 60.0
#: Largest f_max [N]: the person pulls 100-200 N; 10 kN is far beyond any humanoid's weight.
MAX_FORCE = 10_000.0


@dataclass
class RobotSettings:
    """Which robot, which frames, and the default posture.

    Attributes:
        name: example-robot-data robot name (e.g. `"talos"`).
        hands: frame names where the human force acts (force split equally).
        soles: the two sole frames; both flat on the ground.
        anchor_sole: the sole that is kept fixed on the ground (one of `soles`).
        posture: joint-name -> value [rad] overrides of the loader's default
            posture (`q0`, half-sitting for Talos).
        sole_tolerance: how far the two soles may be from coplanar and parallel
            at the default posture [m and rad] (assumption 1: both flat).
    """

    name: str = ""
    hands: list[str] = field(default_factory=list)
    soles: list[str] = field(default_factory=list)
    anchor_sole: str = ""
    posture: dict[str, float] = field(default_factory=dict)
    sole_tolerance: float = 1e-3

    def validate(self, p: str) -> None:
        if not self.name:
            _fail(f"{p}.name", self.name, "an example-robot-data robot name such as 'talos'")
        if not self.hands:
            _fail(f"{p}.hands", self.hands, "a non-empty list of hand frame names")
        if len(self.soles) != 2 or self.soles[0] == self.soles[1]:
            _fail(f"{p}.soles", self.soles, "exactly two different sole frame names")
        if len(set(self.hands)) != len(self.hands):
            _fail(f"{p}.hands", self.hands, "each hand frame listed once")
        if not (0 < self.sole_tolerance < 0.1):  # NaN fails too
            _fail(f"{p}.sole_tolerance", self.sole_tolerance, "a tolerance in (0, 0.1) [m and rad]")
        if not self.anchor_sole:
            self.anchor_sole = self.soles[0]
        if self.anchor_sole not in self.soles:
            _fail(f"{p}.anchor_sole", self.anchor_sole, f"one of {self.soles}")


@dataclass
class JointSettings:
    """Active joints.

    Attributes:
        pairs: `[left, right]` joint-name pairs that move as mirror twins
            (one coordinated coordinate each; the sign comes from the joint axes).
        single: active joints without a twin (one coordinate each).
        highlight: joint drawn highlighted in the comparison figures
            ('' = the one with the largest jump in the pointwise table).
        synergies: 0 = the fixed coordination (one coordinate per pair or
            single joint); r >= 1 = learn C = P B with r mirror-symmetric,
            unit-norm synergies (B: coordinates x r, decision variables; docs/method.md).
        synergy_starts: solves from different starts with learned synergies; the
            converged, feasible one with the lowest NLP objective is kept (the
            first starts from the fixed pairs' optimum, the others from random B).
        synergy_seed: seed of `numpy.random.default_rng` for the random starts.
    """

    pairs: list[list[str]] = field(default_factory=list)
    single: list[str] = field(default_factory=list)
    highlight: str = ""
    synergies: int = 0
    synergy_starts: int = 4
    synergy_seed: int = 0

    @property
    def active(self) -> list[str]:
        """The active joint names, pairs first (the order of the manifold's `joint_names`)."""
        return [n for pair in self.pairs for n in pair] + list(self.single)

    def validate(self, p: str) -> None:
        for i, pair in enumerate(self.pairs):
            if len(pair) != 2 or not all(isinstance(n, str) for n in pair):
                _fail(f"{p}.pairs[{i}]", pair, "a [left, right] pair of joint names")
        if not self.pairs and not self.single:
            _fail(f"{p}.pairs", self.pairs, "at least one active joint (pairs or single)")
        names = [n for pair in self.pairs for n in pair] + list(self.single)
        seen = set()
        for n in names:
            if n in seen:
                _fail(p, n, "each active joint listed once")
            seen.add(n)
        if not (self.synergies == 0 or 1 <= self.synergies <= len(self.pairs) + len(self.single)):
            _fail(f"{p}.synergies", self.synergies, f"0 (off: the fixed pairs) or an integer in [1, "
                  f"{len(self.pairs) + len(self.single)}] (at most one synergy per pair or single joint)")
        if not 1 <= self.synergy_starts <= 100:
            _fail(f"{p}.synergy_starts", self.synergy_starts, "an integer in [1, 100]")
        if not 0 <= self.synergy_seed < 2**63:
            _fail(f"{p}.synergy_seed", self.synergy_seed, "an integer in [0, 2^63)")


@dataclass
class ForceSettings:
    """Human force model.

    Attributes:
        f_max: largest expected horizontal pull on the hands together [N].
        vertical_ratio: vertical force as a fraction of the horizontal one
            (positive = upwards); used by the `full` ZMP model only.
        vertical: `[fv_min, fv_max]` [N], positive = hands pulled up: a 2-D
            manifold q(s_h, s_v) over horizontal and vertical force, with
            s_v = (f_v - fv_min) / (fv_max - fv_min); `[]` = the 1-D manifold.
    """

    f_max: float = 200.0
    vertical_ratio: float = 0.0
    vertical: list[float] = field(default_factory=list)

    def validate(self, p: str) -> None:
        _in_range(f"{p}.f_max", self.f_max, 0.0, MAX_FORCE, "a force [N]", lo_open=True)
        _in_range(f"{p}.vertical_ratio", self.vertical_ratio, -1.0, 1.0, "a ratio")
        if self.vertical:
            v = self.vertical
            if len(v) != 2 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v) \
                    or not v[0] < v[1] or not all(abs(x) <= MAX_FORCE for x in v):
                _fail(f"{p}.vertical", v, f"[fv_min, fv_max] with fv_min < fv_max, |f| <= {MAX_FORCE:g} [N] "
                      "(or [] for the 1-D manifold)")
            if self.vertical_ratio != 0.0:
                _fail(f"{p}.vertical_ratio", self.vertical_ratio, "0 with force.vertical (the 2-D manifold "
                      "takes the vertical force as its second coordinate)")


@dataclass
class ZmpSettings:
    """Static ZMP model and support band, from center - delta to center + delta, in m.

    Attributes:
        model: `simplified` (paper eq. 2) or `full` (eq. 1, vertical force).
        delta: half-width of the support band [m] (paper: 0.05).
        center: centre of the band along the sagittal axis [m] (0 = the sole frames' midpoint; for feet not
            centred on their sole frames, the middle of `foot_edges`, as `romeo_sts.toml` does).
        foot_edges: back and front edges of the feet along x in the sole frames [m] (the simulation's
            sole boxes, figures, and `release_margin`); `[]`: from the robot's foot collision geometry
            (`stsopt.model.feet`), filled in when the NLP is built.
        foot_width: width of the feet along y [m] (the simulation's sole boxes, centred on the sole
            frames); 0: from the robot's foot collision geometry, as `foot_edges`.
        release_margin: with a value > 0 [m], the static ZMP without any hand force (x_com) stays
            at least this far in front of the back edge of the feet at every s: a person who lets
            go at once leaves the robot standing on its feet, not on its heels. 0: off (the paper).
    """

    model: str = "simplified"
    delta: float = 0.05
    center: float = 0.0
    foot_edges: list[float] = field(default_factory=list)
    foot_width: float = 0.0
    release_margin: float = 0.0

    def validate(self, p: str) -> None:
        if self.model not in ZMP_MODELS:
            _fail(f"{p}.model", self.model, f"one of {list(ZMP_MODELS)}")
        _in_range(f"{p}.delta", self.delta, 0.0, 1.0, "a band half-width [m]", lo_open=True)
        _in_range(f"{p}.center", self.center, -1.0, 1.0, "a position [m]")
        if self.foot_edges and (len(self.foot_edges) != 2 or not self.foot_edges[0] < self.foot_edges[1] or
                                not all(-1.0 <= e <= 1.0 for e in self.foot_edges)):
            _fail(f"{p}.foot_edges", self.foot_edges, "[back, front] with -1 <= back < front <= 1 [m], or [] (from "
                  "the robot's foot collision geometry)")
        _in_range(f"{p}.foot_width", self.foot_width, 0.0, 1.0, "0 (from the robot's foot collision geometry) or "
                  "a width [m]")
        if self.foot_edges:  # else checked once the NLP build has filled them in from the robot
            length = self.foot_edges[1] - self.foot_edges[0]
            _in_range(f"{p}.release_margin", self.release_margin, 0.0, length, f"0 (off) or a distance [m] below "
                      f"the foot length {length:g} m")
        else:
            _in_range(f"{p}.release_margin", self.release_margin, 0.0, 1.0, "0 (off) or a distance [m]")

    @property
    def band(self) -> tuple[float, float]:
        return (self.center - self.delta, self.center + self.delta)


@dataclass
class HandSettings:
    """Hand displacement limit.

    Attributes:
        radius: largest distance of each hand from its default position [m].
    """

    radius: float = 0.10

    def validate(self, p: str) -> None:
        _in_range(f"{p}.radius", self.radius, 0.0, 2.0, "a distance [m]")


@dataclass
class BasisSettings:
    """Functional representation of the manifold.

    Attributes:
        kind: `bernstein` (paper), `rbf` (normalised Gaussian RBFs) or
            `table` (piecewise-linear lookup table, used by `pointwise`).
        n: number of control points (paper: 11).
        rbf_width: RBF standard deviation in s; 0 means 1 / (n - 1).
        n_vertical: control points along s_v of a 2-D manifold (`force.vertical`);
            the tensor product has n x n_vertical of them.
    """

    kind: str = "bernstein"
    n: int = 11
    rbf_width: float = 0.0
    n_vertical: int = 4

    def validate(self, p: str) -> None:
        if self.kind not in BASIS_KINDS:
            _fail(f"{p}.kind", self.kind, f"one of {list(BASIS_KINDS)}")
        if not 2 <= self.n <= 100:
            _fail(f"{p}.n", self.n, "an integer in [2, 100]")
        _in_range(f"{p}.rbf_width", self.rbf_width, 0.0, 10.0, "a width (0 = automatic)")
        if not 2 <= self.n_vertical <= 30:
            _fail(f"{p}.n_vertical", self.n_vertical, "an integer in [2, 30]")


@dataclass
class SamplingSettings:
    """Where in s and in force the problem is evaluated.

    Attributes:
        manifold_samples: s samples of the cost sum (paper eq. 8, D + 1).
        constraint_samples: s samples where ZMP band, hand radius (and
            sample-wise joint limits) are imposed; denser than the cost
            samples so the constraints also hold between them.
        force_samples: force samples p in [0, f_max] of the robust cost.
        vertical_samples: s_v samples of the cost of a 2-D manifold.
        vertical_constraint_samples: s_v samples of its constraints.
        vertical_force_samples: vertical force samples in [fv_min, fv_max]
            of its robust (and conditional) cost.
    """

    manifold_samples: int = 21
    constraint_samples: int = 41
    force_samples: int = 21
    vertical_samples: int = 5
    vertical_constraint_samples: int = 9
    vertical_force_samples: int = 5

    def validate(self, p: str) -> None:
        for key, hi in (("manifold_samples", MAX_MANIFOLD_SAMPLES), ("constraint_samples", MAX_CONSTRAINT_SAMPLES),
                        ("force_samples", MAX_FORCE_SAMPLES), ("vertical_samples", 101),
                        ("vertical_constraint_samples", 201), ("vertical_force_samples", 101)):
            v = getattr(self, key)
            if not 2 <= v <= hi:
                _fail(f"{p}.{key}", v, f"an integer in [2, {hi}] (more makes the NLP too large to solve in minutes)")


@dataclass
class CostSettings:
    """Cost options.

    Attributes:
        kind: `standard` (eq. 5), `robust` (eq. 6) or `conditional`
            (force weights conditioned on s plus motion terms, see the
            `conditional` section); empty = the variant's default
            (functional: standard; pointwise, robust: robust; conditional:
            conditional).
        smoothing: softplus width of the smoothed ReLU [m]; 0 = exact hinge.
        force_weights: weight of each robust force sample (length
            `force_samples`); empty = all ones (the paper's plain sum).
        regularization: weight of ||w - w_default||^2 [1/rad^2], a tie-breaker
            between the many postures of nearly equal cost (the robust
            optimum is degenerate); 1e-4 adds about 0.3% to the paper's cost
            and cuts IPOPT from ~140 to ~20 iterations; 0 = the paper's cost
            alone. Never applied to the pointwise table (each entry is solved
            as the paper poses it).
        integration: `samples` (the paper's sum over `force_samples`) or
            `exact` (closed-form integral over [0, f_max], divided by the
            sample spacing; simplified ZMP, no smoothing or weights).
    """

    kind: str = ""
    smoothing: float = 0.0
    force_weights: list[float] = field(default_factory=list)
    regularization: float = 1e-4
    integration: str = "samples"

    def validate(self, p: str) -> None:
        if self.kind and self.kind not in COST_KINDS:
            _fail(f"{p}.kind", self.kind, f"one of {list(COST_KINDS)} or '' (variant default)")
        _in_range(f"{p}.smoothing", self.smoothing, 0.0, 1.0, "a width [m]")
        if any((w < 0 or not math.isfinite(w)) for w in self.force_weights):
            _fail(f"{p}.force_weights", self.force_weights, "finite weights >= 0")
        if self.force_weights and sum(self.force_weights) <= 0:
            _fail(f"{p}.force_weights", self.force_weights, "at least one weight > 0")
        _in_range(f"{p}.regularization", self.regularization, 0.0, 1e6, "a weight [1/rad^2]")
        if self.integration not in ("samples", "exact"):
            _fail(f"{p}.integration", self.integration, "'samples' or 'exact'")
        if self.integration == "exact" and (self.smoothing > 0 or self.force_weights):
            _fail(f"{p}.integration", self.integration,
                  "'samples' when cost.smoothing or cost.force_weights are set")


@dataclass
class ConditionalSettings:
    """The conditional robust cost and its motion terms (used when the cost is `conditional`).

    Cost: sum over manifold samples s_i and force samples p_j of
    w_ij * (hinge^2 of the band violation of the static ZMP of q(s_i) under
    p_j), with w_ij = w(p_j | s_i) normalised so that sum_j w_ij = 1 for every
    s_i: with `force_model = "gaussian"` proportional to
    exp(-(p_j - s_i f_max)^2 / (2 sigma^2)); with `"profiles"` estimated on a
    grid of human pulls M sin(pi t / (2 h)), 0 <= t <= 2 h (M in
    `profile_peaks`, h in `profile_rise_times`) as the distribution of the
    force f(t + latency) given the measured f(t) = s_i f_max (rows without
    data keep the Gaussian); plus the motion terms
    com_velocity * mean_i((1 - s_i^2) x_com'(s_i)^2)
    + com_acceleration * mean_i(x_com''(s_i)^2)
    + joint_velocity * mean_i((1 - s_i^2) ||q'(s_i)||^2), with ' = d/ds.
    Sigma, the profile settings and the three weights are NLP parameters
    (values: no rebuild); `force_model` is structure.

    Attributes:
        force_model: `gaussian` (weights around the own force s f_max, width
            `force_sigma`) or `profiles` (weights estimated from the human
            pulls of `profile_peaks` and `profile_rise_times` and the
            controller's `latency`).
        force_sigma: width sigma of the force weights around the own force s f_max [N]
            (the `profiles` model uses it for values of s no pull reaches).
        latency: controller latency of the `profiles` model: the weights are the
            distribution of the force at t + latency given the force at t [s].
        profile_peaks: [M_min, M_max], range of the pull's peak M of the `profiles` model [N].
        profile_rise_times: [h_min, h_max], range of the pull's rise time h of the `profiles` model [s].
        manifold_samples: s samples of the cost (replaces `sampling.manifold_samples`).
        force_samples: force samples p in [0, f_max] (replaces `sampling.force_samples`).
        com_velocity: weight of mean((1 - s^2) x_com'(s)^2) [1/m^2].
        com_acceleration: weight of mean(x_com''(s)^2) [1/m^2].
        joint_velocity: weight of mean((1 - s^2) ||q'(s)||^2) [1/rad^2].
        com_derivative: how x_com' and x_com'' are formed: `differences`
            (finite differences of x_com on the uniform s grid of the cost;
            second order, one-sided at the ends) or `exact` (x_com' = J_com(q) q'
            by automatic differentiation, x_com'' by differences of it; IPOPT's
            Hessian then needs third derivatives of the kinematics: slow).
    """

    force_model: str = "gaussian"
    force_sigma: float = 50.0
    latency: float = 0.05
    profile_peaks: list[float] = field(default_factory=lambda: [100.0, 200.0])
    profile_rise_times: list[float] = field(default_factory=lambda: [1.0, 4.0])
    manifold_samples: int = 41
    force_samples: int = 41
    com_velocity: float = 1.0
    com_acceleration: float = 0.01
    joint_velocity: float = 1e-3
    com_derivative: str = "differences"

    def validate(self, p: str) -> None:
        if self.force_model not in FORCE_MODELS:
            _fail(f"{p}.force_model", self.force_model, f"one of {list(FORCE_MODELS)}")
        _in_range(f"{p}.force_sigma", self.force_sigma, 0.0, 10 * MAX_FORCE, "a force width [N]", lo_open=True)
        _in_range(f"{p}.latency", self.latency, 0.0, MAX_LATENCY, "a latency [s]")
        for key, hi, what in (("profile_peaks", MAX_FORCE, "[M_min, M_max] with 0 < M_min < M_max <= "
                                                               f"{MAX_FORCE:g} [N]"),
                              ("profile_rise_times", MAX_RISE_TIME, "[h_min, h_max] with 0 < h_min < h_max <= "
                                                                    f"{MAX_RISE_TIME:g} [s]")):
            v = getattr(self, key)
            if len(v) != 2 or not 0.0 < v[0] < v[1] <= hi:  # NaN fails too
                _fail(f"{p}.{key}", v, what)
        for key, hi in (("manifold_samples", MAX_MANIFOLD_SAMPLES), ("force_samples", MAX_FORCE_SAMPLES)):
            v = getattr(self, key)
            if not 4 <= v <= hi:
                _fail(f"{p}.{key}", v, f"an integer in [4, {hi}] (the differences along s need 4 samples; "
                                       f"more makes the NLP too large to solve in minutes)")
        for key in ("com_velocity", "com_acceleration", "joint_velocity"):
            _in_range(f"{p}.{key}", getattr(self, key), 0.0, 1e6, "a weight")
        if self.com_derivative not in COM_DERIVATIVES:
            _fail(f"{p}.com_derivative", self.com_derivative, f"one of {list(COM_DERIVATIVES)}")


@dataclass
class LimitSettings:
    """Joint limits.

    Attributes:
        mode: `control_points` (bounds on the control points: by the convex
            hull property they hold for every s) or `samples` (the paper's
            form: only at the constraint samples).
        margin: distance kept from each limit [rad].
    """

    mode: str = "control_points"
    margin: float = 0.0

    def validate(self, p: str) -> None:
        if self.mode not in LIMIT_MODES:
            _fail(f"{p}.mode", self.mode, f"one of {list(LIMIT_MODES)}")
        _in_range(f"{p}.margin", self.margin, 0.0, 1.0, "a margin [rad]")


@dataclass
class SolverSettings:
    """NLP solver.

    Attributes:
        name: CasADi `nlpsol` plugin (default `ipopt`).
        options: options passed to `casadi.nlpsol` untouched
            (e.g. `{"ipopt.max_iter" = 500}`).
        tolerance: largest constraint violation accepted as feasible [m or rad].
        lifted: add the coordinates at each sample as variables tied to the
            control points by linear equalities (block-diagonal Hessian; faster).
        compile: compiled NLP functions: `"auto"` (use the compiled library
            of this NLP structure when it is cached, else solve uncompiled
            and compile it in the background for the next solve), `true`
            (compile now and wait; CLI `--compile`) or `false` (never;
            `--no-compile`). Libraries are cached by the NLP's structure,
            so changing a value (band, f_max, ...) never recompiles.
        pointwise: how the pointwise table is solved: `independent` (the
            paper's lookup table: one NLP per force sample, each started from
            the default posture) or `joint` (one NLP holding all postures).
        memory: start an IPOPT solve from the nearest stored solution of the
            same NLP structure and store each solved one (`true`, default;
            `stsopt.solver.memory`), or always start cold (`false`: a result
            then never depends on what was solved before; on a degenerate
            optimum a warm solve may end up to ~4e-5 rad from a cold one, with
            the same objective to ~2e-8).
        memory_check: with the memory, also solve cold when the warm solve succeeded and keep the
            one with the lower NLP objective (`stats["memory_start"]` says which, and by how much):
            near some values the robust problem has several local optima, and either start may land
            in the worse one (docs/bench.md, "Far starts and local optima"). Doubles the solve time;
            default `false`.
        coarse_start: a 2-D solve (no stored solution, `x0` or `warm_start`) first solves the same
            problem with its constraints only on the cost grid's s_v values, then starts the full
            solve from that solution (`stsopt.solver.coarse`): `"auto"` (default: for the robust and
            standard costs, where it is faster; the conditional cost's motion terms make the coarse
            solve as costly as the full one), `true` or `false`. The result is always the full
            problem's; docs/bench.md has the times and optima.
    """

    name: str = "ipopt"
    options: dict[str, Any] = field(default_factory=dict)
    tolerance: float = 1e-6
    lifted: bool = True
    compile: Any = "auto"
    pointwise: str = "independent"
    memory: bool = True
    memory_check: bool = False
    coarse_start: Any = "auto"

    def validate(self, p: str) -> None:
        if not self.name:
            _fail(f"{p}.name", self.name, "a casadi nlpsol plugin name such as 'ipopt'")
        _in_range(f"{p}.tolerance", self.tolerance, 0.0, 0.01, "a tolerance [m or rad]", lo_open=True)
        if self.compile not in (True, False, "auto") or isinstance(self.compile, (int, float)) and \
                not isinstance(self.compile, bool):
            _fail(f"{p}.compile", self.compile, 'true, false or "auto"')
        if self.pointwise not in ("independent", "joint"):
            _fail(f"{p}.pointwise", self.pointwise, "'independent' or 'joint'")
        if not isinstance(self.memory, bool):
            _fail(f"{p}.memory", self.memory, "true or false")
        if not isinstance(self.memory_check, bool):
            _fail(f"{p}.memory_check", self.memory_check, "true or false")
        if self.coarse_start not in (True, False, "auto") or isinstance(self.coarse_start, (int, float)) and \
                not isinstance(self.coarse_start, bool):
            _fail(f"{p}.coarse_start", self.coarse_start, 'true, false or "auto"')


#: the joint classes of the simulation's servos (`stsopt.sim.mjcf.joint_classes`)
SERVO_CLASSES = ("leg", "torso", "arm", "other")
#: largest servo gain kp [N m / rad] or kv [N m s / rad] of `sim.gains`
MAX_GAIN = 1e7


@dataclass
class SimulationSettings:
    """How `stsopt simulate` models this robot (no part of the NLP).

    Attributes:
        gains: servo gains per joint class, `{leg = [kp, kv], torso = [kp, kv], arm = [kp, kv],
            other = [kp, kv]}` [N m/rad, N m s/rad] (classes as `--gains`: legs, torso, arms, the
            rest); a class not given is scaled from the gains measured on Talos by the robot's
            mass m and CoM height z at the default posture: kp by m z (the gravity stiffness),
            kv by m z^1.5 (the same damping ratio). `--gains` overrides on top.
    """

    gains: dict[str, list[float]] = field(default_factory=dict)

    def validate(self, p: str) -> None:
        for name, pair in self.gains.items():
            if name not in SERVO_CLASSES:
                _fail(f"{p}.gains.{name}", pair, f"a joint class, one of {list(SERVO_CLASSES)}")
            if len(pair) != 2 or not (0 < pair[0] <= MAX_GAIN and 0 <= pair[1] <= MAX_GAIN):  # NaN fails too
                _fail(f"{p}.gains.{name}", pair, f"[kp, kv] with 0 < kp <= {MAX_GAIN:g} [N m/rad] and "
                      f"0 <= kv <= {MAX_GAIN:g} [N m s/rad]")


SECTIONS: dict[str, type] = {
    "robot": RobotSettings,
    "joints": JointSettings,
    "force": ForceSettings,
    "zmp": ZmpSettings,
    "hands": HandSettings,
    "basis": BasisSettings,
    "sampling": SamplingSettings,
    "cost": CostSettings,
    "conditional": ConditionalSettings,
    "limits": LimitSettings,
    "solver": SolverSettings,
    "sim": SimulationSettings,
}
TOP_LEVEL = ("name", "variant")
