"""Problem description: validated settings loaded from TOML, overridable by key.

A problem file has one table per section below; every key is optional except
the robot description. ``Problem.with_overrides({"zmp.delta": 0.04})`` and the
CLI's ``--set zmp.delta=0.04`` change one field and re-validate (NumPy scalars
and arrays are accepted as values). The problem files of the repository's
``problems/`` folder ship with the package: ``load_problem("talos_sts")`` works
from any folder (:func:`bundled_problems` lists them).

Units: forces [N], lengths [m], angles [rad].
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stsopt.errors import ProblemError, close_matches

VARIANTS = ("pointwise", "functional", "robust", "conditional")
BASIS_KINDS = ("bernstein", "rbf", "table")
ZMP_MODELS = ("simplified", "full")
LIMIT_MODES = ("control_points", "samples")
COST_KINDS = ("standard", "robust", "conditional")
COM_DERIVATIVES = ("differences", "exact")


def _fail(key: str, value: Any, expected: str) -> None:
    raise ProblemError(f"{key} = {value!r}: expected {expected}")


@dataclass
class RobotSettings:
    """Which robot, which frames, and the default posture.

    Attributes:
        name: example-robot-data robot name (e.g. ``"talos"``).
        hands: frame names where the human force acts (force split equally).
        soles: the two sole frames; both flat on the ground.
        anchor_sole: the sole that is kept fixed on the ground (one of ``soles``).
        posture: joint-name -> value [rad] overrides of the loader's default
            posture (``q0``, half-sitting for Talos).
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
        if not (0 < self.sole_tolerance < 0.1):
            _fail(f"{p}.sole_tolerance", self.sole_tolerance, "a tolerance in (0, 0.1) [m and rad]")
        if not self.anchor_sole:
            self.anchor_sole = self.soles[0]
        if self.anchor_sole not in self.soles:
            _fail(f"{p}.anchor_sole", self.anchor_sole, f"one of {self.soles}")


@dataclass
class JointSettings:
    """Active joints.

    Attributes:
        pairs: ``[left, right]`` joint-name pairs that move as mirror twins
            (one coordinated coordinate each; the sign comes from the joint axes).
        single: active joints without a twin (one coordinate each).
        highlight: joint drawn highlighted in the comparison figures
            ('' = the one with the largest jump in the pointwise table).
    """

    pairs: list[list[str]] = field(default_factory=list)
    single: list[str] = field(default_factory=list)
    highlight: str = ""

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


@dataclass
class ForceSettings:
    """Human force model.

    Attributes:
        f_max: largest expected horizontal pull on the hands together [N].
        vertical_ratio: vertical force as a fraction of the horizontal one
            (positive = upwards); used by the ``full`` ZMP model only.
    """

    f_max: float = 200.0
    vertical_ratio: float = 0.0

    def validate(self, p: str) -> None:
        if not (self.f_max > 0 and math.isfinite(self.f_max)):
            _fail(f"{p}.f_max", self.f_max, "a finite force > 0 [N]")
        if not (-1.0 <= self.vertical_ratio <= 1.0):
            _fail(f"{p}.vertical_ratio", self.vertical_ratio, "a ratio in [-1, 1]")


@dataclass
class ZmpSettings:
    """Static ZMP model and support band, from center - delta to center + delta, in m.

    Attributes:
        model: ``simplified`` (paper eq. 2) or ``full`` (eq. 1, vertical force).
        delta: half-width of the support band [m] (paper: 0.05).
        center: centre of the band along the sagittal axis [m] (0 = sole midpoint).
        foot_edges: back and front edges of the feet along x [m] (figures only).
    """

    model: str = "simplified"
    delta: float = 0.05
    center: float = 0.0
    foot_edges: list[float] = field(default_factory=lambda: [-0.10, 0.10])

    def validate(self, p: str) -> None:
        if self.model not in ZMP_MODELS:
            _fail(f"{p}.model", self.model, f"one of {list(ZMP_MODELS)}")
        if not (self.delta > 0 and math.isfinite(self.delta)):
            _fail(f"{p}.delta", self.delta, "a band half-width > 0 [m]")
        if not math.isfinite(self.center):
            _fail(f"{p}.center", self.center, "a finite position [m]")
        if len(self.foot_edges) != 2 or not self.foot_edges[0] < self.foot_edges[1]:
            _fail(f"{p}.foot_edges", self.foot_edges, "[back, front] with back < front [m]")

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
        if not (self.radius >= 0 and math.isfinite(self.radius)):
            _fail(f"{p}.radius", self.radius, "a distance >= 0 [m]")


@dataclass
class BasisSettings:
    """Functional representation of the manifold.

    Attributes:
        kind: ``bernstein`` (paper), ``rbf`` (normalised Gaussian RBFs) or
            ``table`` (piecewise-linear lookup table, used by ``pointwise``).
        n: number of control points (paper: 11).
        rbf_width: RBF standard deviation in s; 0 means 1 / (n - 1).
    """

    kind: str = "bernstein"
    n: int = 11
    rbf_width: float = 0.0

    def validate(self, p: str) -> None:
        if self.kind not in BASIS_KINDS:
            _fail(f"{p}.kind", self.kind, f"one of {list(BASIS_KINDS)}")
        if not 2 <= self.n <= 100:
            _fail(f"{p}.n", self.n, "an integer in [2, 100]")
        if self.rbf_width < 0:
            _fail(f"{p}.rbf_width", self.rbf_width, "a width >= 0 (0 = automatic)")


@dataclass
class SamplingSettings:
    """Where in s and in force the problem is evaluated.

    Attributes:
        manifold_samples: s samples of the cost sum (paper eq. 8, D + 1).
        constraint_samples: s samples where ZMP band, hand radius (and
            sample-wise joint limits) are imposed; denser than the cost
            samples so the constraints also hold between them.
        force_samples: force samples p in [0, f_max] of the robust cost.
    """

    manifold_samples: int = 21
    constraint_samples: int = 41
    force_samples: int = 21

    def validate(self, p: str) -> None:
        for key in ("manifold_samples", "constraint_samples", "force_samples"):
            v = getattr(self, key)
            if not 2 <= v <= 10001:
                _fail(f"{p}.{key}", v, "an integer in [2, 10001]")


@dataclass
class CostSettings:
    """Cost options.

    Attributes:
        kind: ``standard`` (eq. 5), ``robust`` (eq. 6) or ``conditional``
            (force weights conditioned on s plus motion terms, see the
            ``conditional`` section); empty = the variant's default
            (functional: standard; pointwise, robust: robust; conditional:
            conditional).
        smoothing: softplus width of the smoothed ReLU [m]; 0 = exact hinge.
        force_weights: weight of each robust force sample (length
            ``force_samples``); empty = all ones (the paper's plain sum).
        regularization: weight of ||w - w_default||^2 [1/rad^2], a tie-breaker
            between the many postures of nearly equal cost (the robust
            optimum is degenerate); 1e-4 adds about 0.3% to the paper's cost
            and cuts IPOPT from ~140 to ~20 iterations; 0 = the paper's cost
            alone. Never applied to the pointwise table (each entry is solved
            as the paper poses it).
        integration: ``samples`` (the paper's sum over ``force_samples``) or
            ``exact`` (closed-form integral over [0, f_max], divided by the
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
        if self.smoothing < 0:
            _fail(f"{p}.smoothing", self.smoothing, "a width >= 0 [m]")
        if any((w < 0 or not math.isfinite(w)) for w in self.force_weights):
            _fail(f"{p}.force_weights", self.force_weights, "finite weights >= 0")
        if self.force_weights and sum(self.force_weights) <= 0:
            _fail(f"{p}.force_weights", self.force_weights, "at least one weight > 0")
        if self.regularization < 0:
            _fail(f"{p}.regularization", self.regularization, "a weight >= 0")
        if self.integration not in ("samples", "exact"):
            _fail(f"{p}.integration", self.integration, "'samples' or 'exact'")
        if self.integration == "exact" and (self.smoothing > 0 or self.force_weights):
            _fail(f"{p}.integration", self.integration,
                  "'samples' when cost.smoothing or cost.force_weights are set")


@dataclass
class ConditionalSettings:
    """The conditional robust cost and its motion terms (used when the cost is ``conditional``).

    Cost: sum over manifold samples s_i and force samples p_j of
    w_ij * (hinge^2 of the band violation of the static ZMP of q(s_i) under
    p_j), with w_ij proportional to exp(-(p_j - s_i f_max)^2 / (2 sigma^2)),
    normalised so that sum_j w_ij = 1 for every s_i; plus the motion terms
    com_velocity * mean_i((1 - s_i^2) x_com'(s_i)^2)
    + com_acceleration * mean_i(x_com''(s_i)^2)
    + joint_velocity * mean_i((1 - s_i^2) ||q'(s_i)||^2), with ' = d/ds.
    Sigma and the three weights are NLP parameters (values: no rebuild).

    Attributes:
        force_sigma: width sigma of the force weights around the own force s f_max [N].
        manifold_samples: s samples of the cost (replaces ``sampling.manifold_samples``).
        force_samples: force samples p in [0, f_max] (replaces ``sampling.force_samples``).
        com_velocity: weight of mean((1 - s^2) x_com'(s)^2) [1/m^2].
        com_acceleration: weight of mean(x_com''(s)^2) [1/m^2].
        joint_velocity: weight of mean((1 - s^2) ||q'(s)||^2) [1/rad^2].
        com_derivative: how x_com' and x_com'' are formed: ``differences``
            (finite differences of x_com on the uniform s grid of the cost;
            second order, one-sided at the ends) or ``exact`` (x_com' = J_com(q) q'
            by automatic differentiation, x_com'' by differences of it; IPOPT's
            Hessian then needs third derivatives of the kinematics: slow).
    """

    force_sigma: float = 50.0
    manifold_samples: int = 41
    force_samples: int = 41
    com_velocity: float = 1.0
    com_acceleration: float = 0.01
    joint_velocity: float = 1e-3
    com_derivative: str = "differences"

    def validate(self, p: str) -> None:
        if not (self.force_sigma > 0 and math.isfinite(self.force_sigma)):
            _fail(f"{p}.force_sigma", self.force_sigma, "a finite force width > 0 [N]")
        for key in ("manifold_samples", "force_samples"):
            v = getattr(self, key)
            if not 4 <= v <= 10001:
                _fail(f"{p}.{key}", v, "an integer in [4, 10001] (the differences along s need 4 samples)")
        for key in ("com_velocity", "com_acceleration", "joint_velocity"):
            v = getattr(self, key)
            if not (v >= 0 and math.isfinite(v)):
                _fail(f"{p}.{key}", v, "a finite weight >= 0")
        if self.com_derivative not in COM_DERIVATIVES:
            _fail(f"{p}.com_derivative", self.com_derivative, f"one of {list(COM_DERIVATIVES)}")


@dataclass
class LimitSettings:
    """Joint limits.

    Attributes:
        mode: ``control_points`` (bounds on the control points: by the convex
            hull property they hold for every s) or ``samples`` (the paper's
            form: only at the constraint samples).
        margin: distance kept from each limit [rad].
    """

    mode: str = "control_points"
    margin: float = 0.0

    def validate(self, p: str) -> None:
        if self.mode not in LIMIT_MODES:
            _fail(f"{p}.mode", self.mode, f"one of {list(LIMIT_MODES)}")
        if self.margin < 0:
            _fail(f"{p}.margin", self.margin, "a margin >= 0 [rad]")


@dataclass
class SolverSettings:
    """NLP solver.

    Attributes:
        name: CasADi ``nlpsol`` plugin (default ``ipopt``).
        options: options passed to ``casadi.nlpsol`` untouched
            (e.g. ``{"ipopt.max_iter" = 500}``).
        tolerance: largest constraint violation accepted as feasible [m or rad].
        lifted: add the coordinates at each sample as variables tied to the
            control points by linear equalities (block-diagonal Hessian; faster).
        compile: compiled NLP functions: ``"auto"`` (use the compiled library
            of this NLP structure when it is cached, else solve uncompiled
            and compile it in the background for the next solve), ``true``
            (compile now and wait; CLI ``--compile``) or ``false`` (never;
            ``--no-compile``). Libraries are cached by the NLP's structure,
            so changing a value (band, f_max, ...) never recompiles.
        pointwise: how the pointwise table is solved: ``independent`` (the
            paper's lookup table: one NLP per force sample, each started from
            the default posture) or ``joint`` (one NLP holding all postures).
    """

    name: str = "ipopt"
    options: dict[str, Any] = field(default_factory=dict)
    tolerance: float = 1e-6
    lifted: bool = True
    compile: Any = "auto"
    pointwise: str = "independent"

    def validate(self, p: str) -> None:
        if not self.name:
            _fail(f"{p}.name", self.name, "a casadi nlpsol plugin name such as 'ipopt'")
        if not self.tolerance > 0:
            _fail(f"{p}.tolerance", self.tolerance, "a tolerance > 0")
        if self.compile not in (True, False, "auto") or isinstance(self.compile, (int, float)) and \
                not isinstance(self.compile, bool):
            _fail(f"{p}.compile", self.compile, 'true, false or "auto"')
        if self.pointwise not in ("independent", "joint"):
            _fail(f"{p}.pointwise", self.pointwise, "'independent' or 'joint'")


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
}
TOP_LEVEL = ("name", "variant")


@dataclass
class Problem:
    """A validated problem description. Build it with :func:`load_problem`."""

    name: str = "problem"
    variant: str = "robust"
    robot: RobotSettings = field(default_factory=RobotSettings)
    joints: JointSettings = field(default_factory=JointSettings)
    force: ForceSettings = field(default_factory=ForceSettings)
    zmp: ZmpSettings = field(default_factory=ZmpSettings)
    hands: HandSettings = field(default_factory=HandSettings)
    basis: BasisSettings = field(default_factory=BasisSettings)
    sampling: SamplingSettings = field(default_factory=SamplingSettings)
    cost: CostSettings = field(default_factory=CostSettings)
    conditional: ConditionalSettings = field(default_factory=ConditionalSettings)
    limits: LimitSettings = field(default_factory=LimitSettings)
    solver: SolverSettings = field(default_factory=SolverSettings)

    def validate(self) -> "Problem":
        if not self.name or not all(c.isalnum() or c in "_.-" for c in self.name):
            _fail("name", self.name, "letters, digits, '_', '.' or '-' (it names output files)")
        if self.variant not in VARIANTS:
            _fail("variant", self.variant, f"one of {list(VARIANTS)}")
        for section in SECTIONS:
            getattr(self, section).validate(section)
        fw = self.cost.force_weights
        if self.variant == "conditional" and self.cost.kind not in ("", "conditional"):
            _fail("cost.kind", self.cost.kind, "'conditional' or '' with variant = 'conditional' "
                  "(the variant is its cost; use variant = 'robust' or 'functional' for the paper's costs)")
        if self.cost_kind == "conditional":
            if self.variant == "pointwise":
                _fail("cost.kind", self.cost.kind, "'robust' or 'standard' with variant = 'pointwise' (the "
                      "conditional cost has terms along s; a lookup table entry has no neighbours)")
            if fw:
                _fail("cost.force_weights", fw, "[] with the conditional cost (its weights come from "
                      "conditional.force_sigma)")
            if self.cost.integration != "samples":
                _fail("cost.integration", self.cost.integration, "'samples' with the conditional cost")
        if self.cost.integration == "exact" and self.zmp.model != "simplified":
            _fail("cost.integration", "exact", "'samples' with zmp.model = 'full' (not affine in the force)")
        if fw and len(fw) != self.force_samples:
            _fail("cost.force_weights", f"{len(fw)} weights",
                  f"one weight per force sample ({self.force_samples})")
        return self

    # Variant-resolved settings -------------------------------------------
    @property
    def cost_kind(self) -> str:
        """The cost actually used: the explicit ``cost.kind`` or the variant's."""
        if self.cost.kind:
            return self.cost.kind
        # the paper builds its lookup table from the robust cost (sec. III-C: "combining
        # (6) and (3) ... e.g. using a lookup table"); functional is the standard case
        if self.variant == "conditional":
            return "conditional"
        return "standard" if self.variant == "functional" else "robust"

    @property
    def manifold_samples(self) -> int:
        """s samples of the cost: ``conditional.manifold_samples`` for the conditional cost."""
        return (self.conditional.manifold_samples if self.cost_kind == "conditional"
                else self.sampling.manifold_samples)

    @property
    def force_samples(self) -> int:
        """Force samples of the cost: ``conditional.force_samples`` for the conditional cost."""
        return self.conditional.force_samples if self.cost_kind == "conditional" else self.sampling.force_samples

    @property
    def basis_kind(self) -> str:
        """``table`` for the pointwise variant, else ``basis.kind``."""
        return "table" if self.variant == "pointwise" else self.basis.kind

    @property
    def basis_size(self) -> int:
        """Control points: one per manifold sample for the pointwise table."""
        return self.sampling.manifold_samples if self.variant == "pointwise" else self.basis.n

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def with_overrides(self, overrides: dict[str, Any]) -> "Problem":
        """A copy with ``{"section.key": value}`` fields replaced, re-validated.

        Values may be Python or NumPy scalars (``np.float64``, ``np.int64``,
        ``np.bool_``, ...) and, for list settings, lists, tuples or NumPy arrays,
        so a sweep can pass ``np.arange``/``np.linspace`` values directly. A
        value of the wrong type or out of range raises :class:`ProblemError`
        naming the setting, the value and what was expected.
        """
        data = self.to_dict()
        for key, value in overrides.items():
            _set_key(data, key, value)
        return problem_from_dict(data, source="override")

    def with_variant(self, variant: str) -> "Problem":
        return self.with_overrides({"variant": variant})


def _set_key(data: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    if parts[0] in TOP_LEVEL and len(parts) == 1:
        data[parts[0]] = value
        return
    if parts[0] not in SECTIONS:
        raise ProblemError(f"{key}: unknown setting ({close_matches(parts[0], list(SECTIONS) + list(TOP_LEVEL))})")
    if len(parts) < 2:
        raise ProblemError(f"{key}: expected section.key, e.g. zmp.delta")
    section_cls = SECTIONS[parts[0]]
    names = [f.name for f in dataclasses.fields(section_cls)]
    if parts[1] not in names:
        raise ProblemError(f"{key}: unknown setting ({close_matches(parts[1], names)})")
    target = data[parts[0]]
    if len(parts) == 2:
        target[parts[1]] = value
    else:  # dict-valued fields: solver.options.ipopt.max_iter, robot.posture.<joint>
        sub = target[parts[1]]
        if not isinstance(sub, dict):
            raise ProblemError(f"{key}: {parts[0]}.{parts[1]} has no sub-keys")
        sub[".".join(parts[2:])] = value


def _plain(value: Any) -> Any:
    """NumPy scalars as Python scalars, NumPy arrays and tuples as lists; anything else unchanged.

    ``np.int64(7)`` becomes ``7``, ``np.bool_(True)`` ``True``, ``np.arange(3)``
    ``[0, 1, 2]`` (a 0-d array its element). ``np.float64`` keeps its value;
    other float widths go through their shortest decimal form, so
    ``np.float32(0.04)`` becomes ``0.04`` rather than ``0.03999999910593033``.
    The result is then checked like any value read from a TOML file.
    """
    if isinstance(value, np.floating) and value.dtype.itemsize != 8:
        return float(str(value))
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return _plain(value[()]) if value.ndim == 0 else [_plain(v) for v in value]
    if isinstance(value, tuple):
        return list(value)
    return value


def _plain_deep(value: Any) -> Any:
    """:func:`_plain` applied through lists and tables (for untyped values such as solver options)."""
    value = _plain(value)
    if isinstance(value, list):
        return [_plain_deep(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain_deep(v) for k, v in value.items()}
    return value


def _coerce(key: str, value: Any, tp: Any) -> Any:
    """Check ``value`` against the annotation ``tp``; ints are accepted as floats.

    NumPy scalars and arrays, and tuples, are accepted where the Python scalar
    or list would be (converted first, by :func:`_plain`).
    """
    value = _plain(value)
    origin = typing.get_origin(tp)
    if tp is bool:
        if not isinstance(value, bool):
            _fail(key, value, "true or false")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            _fail(key, value, "a number")
        if not math.isfinite(float(value)):
            _fail(key, value, "a finite number")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            _fail(key, value, "an integer")
        return value
    if tp is str:
        if not isinstance(value, str):
            _fail(key, value, "a string")
        return value
    if origin is list:
        if not isinstance(value, list):
            _fail(key, value, "a list")
        (item_tp,) = typing.get_args(tp)
        return [_coerce(f"{key}[{i}]", v, item_tp) for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, dict):
            _fail(key, value, "a table")
        _, val_tp = typing.get_args(tp)
        if val_tp is Any:
            return {k: _plain_deep(v) for k, v in value.items()}
        return {k: _coerce(f"{key}.{k}", v, val_tp) for k, v in value.items()}
    return value


def problem_from_dict(data: dict[str, Any], source: str = "<dict>") -> Problem:
    """Validate a nested dict (as parsed from TOML) into a :class:`Problem`."""
    if not isinstance(data, dict):
        raise ProblemError(f"{source}: expected a table of sections")
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key in TOP_LEVEL:
            kwargs[key] = _coerce(key, value, str)
            continue
        if key not in SECTIONS:
            raise ProblemError(f"{key}: unknown section ({close_matches(key, list(SECTIONS) + list(TOP_LEVEL))})")
        cls = SECTIONS[key]
        if not isinstance(value, dict):
            _fail(key, value, "a table")
        hints = typing.get_type_hints(cls)
        fields = {}
        for sub, v in value.items():
            if sub not in hints:
                raise ProblemError(f"{key}.{sub}: unknown setting ({close_matches(sub, list(hints))})")
            fields[sub] = _coerce(f"{key}.{sub}", v, hints[sub])
        kwargs[key] = cls(**fields)
    return Problem(**kwargs).validate()


#: the package holding the problem files shipped with stsopt (the repository's ``problems/``)
BUNDLED_PACKAGE = "stsopt.problems"


def _bundled_folder():
    """The folder of the bundled problem files (an importlib.resources Traversable).

    A wheel installs ``problems/*.toml`` as ``stsopt/problems/`` (pyproject.toml
    maps the package ``stsopt.problems`` to ``problems/``). An editable install
    does not make that folder importable (setuptools' editable finder only maps
    folders with an ``__init__.py``), nor does running from an uninstalled
    checkout; both have the source tree, whose ``problems/`` is used then.
    """
    from importlib import resources

    try:
        return resources.files(BUNDLED_PACKAGE)
    except ModuleNotFoundError:
        return Path(__file__).resolve().parents[2] / "problems"  # stsopt/problem/settings.py -> repository


def bundled_problems() -> list[str]:
    """Names of the problem files shipped with stsopt, sorted (e.g. ``["romeo_sts", "talos_sts"]``).

    Each name can be passed to :func:`load_problem` from any folder.
    """
    return sorted(entry.name[: -len(".toml")] for entry in _bundled_folder().iterdir()
                  if entry.name.endswith(".toml") and entry.is_file())


def _bare_name(problem: str | Path) -> str | None:
    """``talos_sts`` for ``"talos_sts"`` or ``"talos_sts.toml"``; None for anything with a folder part."""
    path = Path(problem)
    if path.is_absolute() or len(path.parts) != 1 or path.suffix not in ("", ".toml"):
        return None
    return path.name[: -len(".toml")] if path.suffix == ".toml" else path.name


def load_problem(problem: str | Path) -> Problem:
    """Read and validate a problem TOML file, or one of the problems shipped with stsopt.

    ``problem`` is a path to a TOML file, or the bare name of a bundled problem
    (with or without ``.toml``; see :func:`bundled_problems`), e.g.
    ``load_problem("talos_sts")``, the paper's Talos settings, from any folder.
    An existing file wins over a bundled problem of the same name.

    Raises:
        ProblemError: unreadable or malformed file, unknown bundled name (the
            bundled names are listed), unknown key, wrong type or value.
    """
    path = Path(problem)
    name = None if path.is_file() else _bare_name(problem)
    if name is None:
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ProblemError(f"{path}: cannot read problem file ({exc.strerror}; bundled problems, "
                               f"loadable by name from any folder: {', '.join(bundled_problems())})") from None
        source, stem = str(path), path.stem
    else:
        names = bundled_problems()
        if name not in names:
            raise ProblemError(f"{problem}: cannot read problem file (no such file) and no bundled problem "
                               f"is named {name!r} ({close_matches(name, names)}; bundled problems, loadable "
                               f"by name from any folder: {', '.join(names)})")
        resource = _bundled_folder() / f"{name}.toml"
        text = resource.read_text(encoding="utf-8")
        source, stem = f"{name} (bundled: {resource})", name
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(f"{source}: malformed TOML ({exc})") from None
    data.setdefault("name", stem)
    return problem_from_dict(data, source=source)


def parse_override(text: str) -> tuple[str, Any]:
    """Parse ``key=value`` (value in TOML syntax; bare words are strings)."""
    if "=" not in text:
        raise ProblemError(f"--set {text!r}: expected key=value, e.g. zmp.delta=0.04")
    key, raw = text.split("=", 1)
    key, raw = key.strip(), raw.strip()
    if not key:
        raise ProblemError(f"--set {text!r}: empty key")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def copy_problem(problem: Problem) -> Problem:
    return copy.deepcopy(problem)


def settings_reference() -> str:
    """Markdown table of every setting: key, type, default, description (from the docstrings)."""
    import inspect
    import re

    lines = ["| key | type | default | meaning |", "|---|---|---|---|"]
    lines.append("| `name` | str | file name | problem name (used in artifact names) |")
    lines.append(f"| `variant` | str | `robust` | one of {', '.join(VARIANTS)} |")
    for section, cls in SECTIONS.items():
        doc = inspect.getdoc(cls) or ""
        described: dict[str, str] = {}
        current = None
        for line in doc.split("Attributes:")[-1].splitlines():
            m = re.match(r"^ {4}(\w[\w, ]*?):\s+(.*)$", line)
            if m:
                current = m.group(1)
                described[current] = m.group(2)
            elif current and line.strip():
                described[current] += " " + line.strip()
        for f in dataclasses.fields(cls):
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            text = next((v for k, v in described.items() if f.name in [n.strip() for n in k.split(",")]), "")
            tp = getattr(f.type, "__name__", str(f.type)).replace("typing.", "")
            lines.append(f"| `{section}.{f.name}` | {tp} | `{default!r}` | {text.replace('|', chr(92) + '|')} |")
    return "\n".join(lines)
