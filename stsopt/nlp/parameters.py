"""A problem's numbers as NLP parameters.

Every number that does not change the NLP's structure enters the NLP as part
of a CasADi parameter vector `p` (passed at solve time) or of the bounds
(`lbg`/`ubg`/`lbx`/`ubx`). Changing such a value therefore never
changes the NLP functions, and a compiled library of those functions is
reused (`stsopt.solver.compiled`). The structure is everything else:
`structure_key` names it.

Parameters (in this order in `p`):

- `zmp.center`, `zmp.delta`: support band [m] (robust and standard costs);
- `force.f_max` [N] and `force.vertical_ratio` [-];
- `cost.force_weights`: weight of each robust force sample (ones when empty);
- `cost.regularization` [1/rad^2] (0 for the pointwise table);
- `cost.smoothing`: softplus width [m] (structural whether it is 0 or not);
- `conditional.force_sigma` [N] and the motion weights
  `conditional.com_velocity`, `conditional.com_acceleration`,
  `conditional.joint_velocity` (conditional cost; unused by the others);
- `conditional.weights`: with `conditional.force_model = "profiles"`, the
  estimated weights w(p_j | s_i) of the conditional cost, row-major
  (manifold samples x force samples), computed here from `force.f_max`,
  `conditional.latency`, `profile_peaks`, `profile_rise_times` and
  `force_sigma` (empty for every other cost);
- `samples.s`: the value of s at each manifold sample, which sets the own
  force s f_max there (a one-entry pointwise table has one sample whose s
  differs between entries);
- 2-D manifolds only (empty otherwise): `force.vertical` = (fv_min, fv_max)
  [N] and `samples.sv`, the s_v of each sample (`samples.s` holds its s_h).

Bounds: the ZMP band at the own force, the hand radius and the joint limits
(with `limits.margin`).

**One registry.** `PARAMETERS` declares each block once (name, size, value
function, the problem fields it carries) and `VALUE_SETTINGS` says, for every
problem field that is not structure, where its value goes (`parameter`,
`bound`, `start`, `solve`, `figure`, `label`). The layout of `p`, its values,
`VALUE_FIELDS` (what `ManifoldNLP.with_values` accepts) and
`COMPARE_IGNORED` (what `stsopt compare --from` does not compare) are all
derived from these two tables, the way CasADi's Opti declares a parameter once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np

from stsopt.nlp import costs
from stsopt.problem.settings import Problem


@dataclass(frozen=True)
class Counts:
    """The sample counts that size the parameter blocks of one NLP."""

    force_samples: int
    manifold_samples: int
    weight_terms: int = 0
    surface: bool = False


@dataclass(frozen=True)
class Parameter:
    """One block of the NLP parameter vector `p`.

    Attributes:
        name: block name (`ParameterLayout.slice`).
        sources: the problem fields whose values it carries (empty: set by the NLP's samples).
        size: block size for the NLP's sample counts.
        value: the block's numeric value for a problem and the NLP's s samples
            (1-D s values, or (N, 2) points (s_h, s_v) of a 2-D manifold).
        unit: unit of the entries, for the docs.
    """

    name: str
    sources: tuple[str, ...]
    size: Callable[[Counts], int]
    value: Callable[[Problem, np.ndarray], object]
    unit: str = "-"


def _one(_counts: Counts) -> int:
    return 1


def _surface(points: np.ndarray) -> bool:
    return np.asarray(points).ndim == 2


def _force_weights(problem: Problem, _points) -> np.ndarray:
    return np.array(problem.cost.force_weights or np.ones(problem.force_samples), dtype=float)


def _regularization(problem: Problem, _points) -> float:
    return problem.cost.regularization if problem.variant != "pointwise" else 0.0  # a table has no smoothness


def _profile_weights(problem: Problem, _points) -> np.ndarray:
    return profile_weight_matrix(problem).ravel() if uses_profile_weights(problem) else np.zeros(0)


def _samples_s(_problem: Problem, points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=float)
    return points[:, 0] if _surface(points) else points


def _vertical(problem: Problem, points) -> np.ndarray:
    return np.asarray(problem.force.vertical if _surface(points) else [], dtype=float)


def _samples_sv(_problem: Problem, points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=float)
    return points[:, 1] if _surface(points) else np.zeros(0)


def _field(path: str) -> Callable[[Problem, object], float]:
    return lambda problem, _points: problem.setting(path)


#: The blocks of `p`, in this order.
PARAMETERS: tuple[Parameter, ...] = (
    Parameter("zmp.center", ("zmp.center",), _one, _field("zmp.center"), "m"),
    Parameter("zmp.delta", ("zmp.delta",), _one, _field("zmp.delta"), "m"),
    Parameter("force.f_max", ("force.f_max",), _one, _field("force.f_max"), "N"),
    Parameter("force.vertical_ratio", ("force.vertical_ratio",), _one, _field("force.vertical_ratio")),
    Parameter("cost.force_weights", ("cost.force_weights",), lambda c: c.force_samples, _force_weights),
    Parameter("cost.regularization", ("cost.regularization",), _one, _regularization, "1/rad^2"),
    Parameter("cost.smoothing", ("cost.smoothing",), _one, _field("cost.smoothing"), "m"),
    Parameter("conditional.force_sigma", ("conditional.force_sigma",), _one, _field("conditional.force_sigma"), "N"),
    Parameter("conditional.com_velocity", ("conditional.com_velocity",), _one,
              _field("conditional.com_velocity")),
    Parameter("conditional.com_acceleration", ("conditional.com_acceleration",), _one,
              _field("conditional.com_acceleration")),
    Parameter("conditional.joint_velocity", ("conditional.joint_velocity",), _one,
              _field("conditional.joint_velocity")),
    Parameter("conditional.weights", ("force.f_max", "conditional.latency", "conditional.profile_peaks",
                                      "conditional.profile_rise_times", "conditional.force_sigma"),
              lambda c: c.weight_terms, _profile_weights),
    Parameter("samples.s", (), lambda c: c.manifold_samples, _samples_s),
    Parameter("force.vertical", ("force.vertical",), lambda c: 2 if c.surface else 0, _vertical, "N"),
    Parameter("samples.sv", (), lambda c: c.manifold_samples if c.surface else 0, _samples_sv),
)

#: Where the value of each problem field that is not structure goes:
#: `parameter` (a block of `p`), `bound` (lbg/ubg/lbx/ubx), `start` (the initial guess or the
#: starts of a solve), `solve` (how the solver runs; not part of the NLP), `figure` (figures
#: only), `simulation` (how `stsopt simulate` models the robot; not part of the NLP) and `label` (names).
VALUE_SETTINGS: dict[str, tuple[str, ...]] = {
    **{source: ("parameter",) for par in PARAMETERS for source in par.sources},
    "zmp.center": ("parameter", "bound"), "zmp.delta": ("parameter", "bound"),
    "hands.radius": ("bound",), "limits.margin": ("bound",),
    "joints.synergy_seed": ("start",), "joints.synergy_starts": ("start",),
    "solver.name": ("solve",), "solver.options": ("solve",), "solver.tolerance": ("solve",),
    "solver.compile": ("solve",), "solver.coarse_start": ("solve",), "solver.memory": ("solve",), "solver.memory_check": ("solve",),
    "zmp.foot_edges": ("figure", "bound", "simulation"), "zmp.release_margin": ("bound",),
    "zmp.foot_width": ("simulation",), "sim.gains": ("simulation",), "joints.highlight": ("figure",),
    "name": ("label",),
}

#: Structural settings that change how a problem is posed to the solver, not the problem itself
#: (a lifted NLP and the direct one have the same optimum; a table solved entry by entry or jointly).
FORMULATION_SETTINGS = ("solver.lifted", "solver.pointwise")

#: Problem fields that are values, not structure: `with_values` changes them without a new build.
VALUE_FIELDS: tuple[str, ...] = ("name",) + tuple(sorted(k for k in VALUE_SETTINGS if k != "name"))

#: Settings a `--from` artifact may differ in from the problem (`stsopt compare`): its name and
#: variant, how it was solved and what only the figures use.
COMPARE_IGNORED: tuple[str, ...] = tuple(sorted(
    {"variant", *FORMULATION_SETTINGS,
     *(k for k, roles in VALUE_SETTINGS.items() if set(roles) & {"label", "solve", "figure", "simulation"})}))


def structure_key(problem: Problem) -> dict:
    """The problem settings that shape the NLP (everything but `VALUE_FIELDS`).

    Two problems with equal keys build NLPs with the same functions; only
    the parameter values and bounds differ.
    """
    data = problem.to_dict()
    for name in VALUE_FIELDS:
        section, _, key = name.partition(".")
        if key:
            data[section].pop(key, None)
        else:
            data.pop(section, None)
    data["cost"]["smoothed"] = problem.cost.smoothing > 0  # softplus or exact hinge
    data["zmp"]["release"] = problem.zmp.release_margin > 0  # the release rows are there or not
    data["cost"]["resolved_kind"] = problem.cost_kind
    data["dims"] = problem.dims
    if problem.dims == 1:  # the 2-D settings shape nothing here
        data["basis"].pop("n_vertical", None)
        for key in ("vertical_samples", "vertical_constraint_samples", "vertical_force_samples"):
            data["sampling"].pop(key, None)
    if problem.cost_kind != "conditional":
        data.pop("conditional", None)  # its sample counts only shape the conditional NLP
    return data


@dataclass(frozen=True)
class ParameterLayout:
    """Names and sizes of the blocks of the parameter vector `p`."""

    names: tuple[str, ...]
    sizes: tuple[int, ...]

    @property
    def size(self) -> int:
        return int(sum(self.sizes))

    def slice(self, name: str) -> slice:
        start = 0
        for n, size in zip(self.names, self.sizes):
            if n == name:
                return slice(start, start + size)
            start += size
        raise KeyError(f"no NLP parameter {name!r} (parameters: {', '.join(self.names)})")

    def symbol(self, p: ca.MX, name: str) -> ca.MX:
        """The block `name` of the symbolic parameter vector `p`."""
        sl = self.slice(name)
        return p[sl.start:sl.stop]

    def vector(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """Stack named values into `p` (every block must be given, with its size)."""
        parts = []
        for name, size in zip(self.names, self.sizes):
            v = np.atleast_1d(np.asarray(values[name], dtype=float)).ravel()
            if v.size != size:
                raise ValueError(f"NLP parameter {name}: {v.size} values, expected {size}")
            parts.append(v)
        return np.concatenate(parts) if parts else np.zeros(0)

    def unpack(self, p: np.ndarray) -> dict[str, np.ndarray]:
        return {name: np.asarray(p)[self.slice(name)] for name in self.names}


def uses_profile_weights(problem: Problem) -> bool:
    """Whether the NLP of `problem` takes its conditional weights from the parameter `conditional.weights`."""
    return problem.cost_kind == "conditional" and problem.conditional.force_model == "profiles"


def profile_weight_matrix(problem: Problem) -> np.ndarray:
    """The `profiles` weights w(p_j | s_i) of `problem`'s conditional cost (uniform s and force samples)."""
    c = problem.conditional
    return costs.profile_weights(np.linspace(0.0, 1.0, problem.manifold_samples),
                                 np.linspace(0.0, 1.0, problem.force_samples), problem.force.f_max, c.latency,
                                 c.profile_peaks, c.profile_rise_times, c.force_sigma)


def layout(force_samples: int, manifold_samples: int, weight_terms: int = 0,
           surface: bool = False) -> ParameterLayout:
    """The parameter layout for `force_samples` force and `manifold_samples` s samples (from `PARAMETERS`).

    Args:
        weight_terms: size of `conditional.weights` (cost samples x force
            samples with the `profiles` force model, else 0).
        surface: a 2-D manifold (adds `force.vertical` and `samples.sv`).
    """
    counts = Counts(force_samples, manifold_samples, weight_terms, surface)
    return ParameterLayout(tuple(par.name for par in PARAMETERS), tuple(int(par.size(counts)) for par in PARAMETERS))


def parameter_values(problem: Problem, s_values: np.ndarray) -> dict[str, np.ndarray]:
    """The numeric value of each parameter block for `problem` (from `PARAMETERS`).

    Args:
        s_values: s at each manifold sample of the NLP (its `samples.s`), or
            (N, 2) points (s_h, s_v) of a 2-D manifold.
    """
    points = np.asarray(s_values, dtype=float)
    return {par.name: par.value(problem, points) for par in PARAMETERS}
