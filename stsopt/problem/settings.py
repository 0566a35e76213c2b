"""Problem description: validated settings loaded from TOML, overridable by key.

A problem file has one table per section below; every key is optional except
the robot description. `Problem.with_overrides({"zmp.delta": 0.04})` and the
CLI's `--set zmp.delta=0.04` change one field and re-validate (NumPy scalars
and arrays are accepted as values). The problem files of the repository's
`problems/` folder ship with the package: `load_problem("talos_sts")` works
from any folder (`bundled_problems` lists them).

Units: forces [N], lengths [m], angles [rad].
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
import typing
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stsopt.checks import expect_mapping
from stsopt.errors import ProblemError, close_matches
from stsopt.problem.sections import _fail, MAX_COST_TERMS, SECTIONS, TOP_LEVEL, VARIANTS, RobotSettings, JointSettings, ForceSettings, ZmpSettings, HandSettings, BasisSettings, SamplingSettings, CostSettings, ConditionalSettings, LimitSettings, SolverSettings, SimulationSettings


@dataclass
class Problem:
    """A validated problem description. Build it with `load_problem`."""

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
    sim: SimulationSettings = field(default_factory=SimulationSettings)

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
        if self.joints.synergies and self.variant == "pointwise":
            _fail("joints.synergies", self.joints.synergies, "0 with variant = 'pointwise' (a lookup table's "
                  "entries are solved one by one; learned synergies tie them together)")
        if self.cost.integration == "exact" and self.zmp.model != "simplified":
            _fail("cost.integration", "exact", "'samples' with zmp.model = 'full' (not affine in the force)")
        if fw and len(fw) != self.force_samples:
            _fail("cost.force_weights", f"{len(fw)} weights",
                  f"one weight per force sample ({self.force_samples})")
        if self.force.vertical:
            self._validate_surface()
        terms = self.manifold_samples * self.force_samples * self.vertical_terms
        if self.variant != "pointwise" and self.cost_kind in ("robust", "conditional") and terms > MAX_COST_TERMS:
            prefix = "conditional" if self.cost_kind == "conditional" else "sampling"
            raise ProblemError(f"{prefix}.manifold_samples x {prefix}.force_samples = {self.manifold_samples} x "
                               f"{self.force_samples} = {terms} cost terms: expected at most {MAX_COST_TERMS} "
                               f"(a larger {self.cost_kind} cost takes hours to solve)")
        return self

    def _validate_surface(self) -> None:
        """What a 2-D manifold (`force.vertical`) needs."""
        if self.variant == "pointwise":
            _fail("variant", self.variant, "functional, robust or conditional with force.vertical "
                  "(a 2-D manifold is functional)")
        if self.zmp.model != "full":
            _fail("zmp.model", self.zmp.model, "'full' with force.vertical (paper eq. 1: the vertical force "
                  "enters the static ZMP)")
        if self.basis.kind == "table":
            _fail("basis.kind", self.basis.kind, "bernstein or rbf with force.vertical")
        if self.cost.integration != "samples":
            _fail("cost.integration", self.cost.integration, "'samples' with force.vertical")
        if self.cost.force_weights:
            _fail("cost.force_weights", self.cost.force_weights, "[] with force.vertical")
        if self.limits.mode != "control_points":
            _fail("limits.mode", self.limits.mode, "'control_points' with force.vertical (the convex hull "
                  "of the tensor-product control points)")
        if self.cost_kind == "conditional" and self.conditional.force_model != "gaussian":
            _fail("conditional.force_model", self.conditional.force_model, "'gaussian' with force.vertical "
                  "(the profiles model estimates 1-D weights)")
        if self.joints.synergies:
            _fail("joints.synergies", self.joints.synergies, "0 with force.vertical (learned synergies are "
                  "for 1-D manifolds)")

    # Variant-resolved settings -------------------------------------------
    @property
    def dims(self) -> int:
        """1 for q(s), 2 for q(s_h, s_v) (`force.vertical` given)."""
        return 2 if self.force.vertical else 1

    @property
    def vertical_terms(self) -> int:
        """Vertical samples x vertical force samples of the cost (1 for a 1-D manifold)."""
        if not self.force.vertical:
            return 1
        return self.sampling.vertical_samples * self.sampling.vertical_force_samples

    @property
    def cost_kind(self) -> str:
        """The cost actually used: the explicit `cost.kind` or the variant's."""
        if self.cost.kind:
            return self.cost.kind
        # the paper builds its lookup table from the robust cost (sec. III-C: "combining
        # (6) and (3) ... e.g. using a lookup table"); functional is the standard case
        if self.variant == "conditional":
            return "conditional"
        return "standard" if self.variant == "functional" else "robust"

    @property
    def manifold_samples(self) -> int:
        """s samples of the cost: `conditional.manifold_samples` for the conditional cost."""
        return (self.conditional.manifold_samples if self.cost_kind == "conditional"
                else self.sampling.manifold_samples)

    @property
    def force_samples(self) -> int:
        """Force samples of the cost: `conditional.force_samples` for the conditional cost."""
        return self.conditional.force_samples if self.cost_kind == "conditional" else self.sampling.force_samples

    @property
    def basis_kind(self) -> str:
        """`table` for the pointwise variant, else `basis.kind`."""
        return "table" if self.variant == "pointwise" else self.basis.kind

    @property
    def basis_size(self) -> int:
        """Control points: one per manifold sample for the pointwise table."""
        return self.sampling.manifold_samples if self.variant == "pointwise" else self.basis.n

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def with_overrides(self, overrides: dict[str, Any]) -> "Problem":
        """A copy with `{"section.key": value}` fields replaced, re-validated.

        Values may be Python or NumPy scalars (`np.float64`, `np.int64`,
        `np.bool_`, ...) and, for list settings, lists, tuples or NumPy arrays,
        so a sweep can pass `np.arange`/`np.linspace` values directly. A
        value of the wrong type or out of range raises `ProblemError`
        naming the setting, the value and what was expected; `overrides` that
        is not a dict with string keys raises `InputTypeError`.
        """
        expect_mapping(overrides, "overrides", '{"zmp.delta": 0.04}')
        data = self.to_dict()
        for key, value in overrides.items():
            _set_key(data, key, value)
        return problem_from_dict(data, source="override")

    def with_variant(self, variant: str) -> "Problem":
        return self.with_overrides({"variant": variant})

    def setting(self, key: str) -> Any:
        """The value of the setting `key`, dotted as in `with_overrides` (`"zmp.delta"`, `"variant"`)."""
        value: Any = self
        for part in key.split("."):
            value = getattr(value, part)
        return value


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

    `np.int64(7)` becomes `7`, `np.bool_(True)` `True`, `np.arange(3)`
    `[0, 1, 2]` (a 0-d array its element). `np.float64` keeps its value;
    other float widths go through their shortest decimal form, so
    `np.float32(0.04)` becomes `0.04` rather than `0.03999999910593033`.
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
    """`_plain` applied through lists and tables (for untyped values such as solver options)."""
    value = _plain(value)
    if isinstance(value, list):
        return [_plain_deep(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain_deep(v) for k, v in value.items()}
    return value


def _coerce(key: str, value: Any, tp: Any) -> Any:
    """Check `value` against the annotation `tp`; ints are accepted as floats.

    NumPy scalars and arrays, and tuples, are accepted where the Python scalar
    or list would be (converted first, by `_plain`).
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


@functools.lru_cache(maxsize=None)
def _type_hints(cls: type) -> dict[str, Any]:
    """`typing.get_type_hints` of a settings section, evaluated once per class (it was 40 % of
    `ManifoldNLP.with_values`)."""
    return typing.get_type_hints(cls)


def problem_from_dict(data: dict[str, Any], source: str = "<dict>") -> Problem:
    """Validate a nested dict (as parsed from TOML) into a `Problem`."""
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
        hints = _type_hints(cls)
        fields = {}
        for sub, v in value.items():
            if sub not in hints:
                raise ProblemError(f"{key}.{sub}: unknown setting ({close_matches(sub, list(hints))})")
            fields[sub] = _coerce(f"{key}.{sub}", v, hints[sub])
        kwargs[key] = cls(**fields)
    return Problem(**kwargs).validate()


def copy_problem(problem: Problem) -> Problem:
    return copy.deepcopy(problem)
