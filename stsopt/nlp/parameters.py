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
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from stsopt.nlp import costs
from stsopt.problem.settings import Problem

#: Problem fields that are values, not structure: changing them keeps the NLP
#: functions (parameters, bounds, or not part of the NLP at all).
VALUE_FIELDS = (
    "name", "zmp.center", "zmp.delta", "zmp.foot_edges", "force.f_max", "force.vertical_ratio", "force.vertical",
    "cost.force_weights", "cost.regularization", "cost.smoothing", "hands.radius", "limits.margin",
    "conditional.force_sigma", "conditional.com_velocity", "conditional.com_acceleration",
    "conditional.joint_velocity", "conditional.latency", "conditional.profile_peaks",
    "conditional.profile_rise_times", "joints.synergy_starts", "joints.synergy_seed",
    "solver.name", "solver.options", "solver.tolerance", "solver.compile",
)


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
    """The parameter layout for `force_samples` force and `manifold_samples` s samples.

    Args:
        weight_terms: size of `conditional.weights` (cost samples x force
            samples with the `profiles` force model, else 0).
        surface: a 2-D manifold (adds `force.vertical` and `samples.sv`).
    """
    names = ("zmp.center", "zmp.delta", "force.f_max", "force.vertical_ratio", "cost.force_weights",
             "cost.regularization", "cost.smoothing", "conditional.force_sigma", "conditional.com_velocity",
             "conditional.com_acceleration", "conditional.joint_velocity", "conditional.weights", "samples.s",
             "force.vertical", "samples.sv")
    sizes = (1, 1, 1, 1, force_samples, 1, 1, 1, 1, 1, 1, weight_terms, manifold_samples,
             2 if surface else 0, manifold_samples if surface else 0)
    return ParameterLayout(names, sizes)


def parameter_values(problem: Problem, s_values: np.ndarray) -> dict[str, np.ndarray]:
    """The numeric value of each parameter block for `problem`.

    Args:
        s_values: s at each manifold sample of the NLP (its `samples.s`), or
            (N, 2) points (s_h, s_v) of a 2-D manifold.
    """
    s_values = np.asarray(s_values, dtype=float)
    surface = s_values.ndim == 2
    n_f = problem.force_samples
    weights = np.array(problem.cost.force_weights or np.ones(n_f), dtype=float)
    regularization = problem.cost.regularization if problem.variant != "pointwise" else 0.0
    return {
        "zmp.center": problem.zmp.center, "zmp.delta": problem.zmp.delta,
        "force.f_max": problem.force.f_max, "force.vertical_ratio": problem.force.vertical_ratio,
        "cost.force_weights": weights, "cost.regularization": regularization,
        "cost.smoothing": problem.cost.smoothing, "conditional.force_sigma": problem.conditional.force_sigma,
        "conditional.com_velocity": problem.conditional.com_velocity,
        "conditional.com_acceleration": problem.conditional.com_acceleration,
        "conditional.joint_velocity": problem.conditional.joint_velocity,
        "conditional.weights": (profile_weight_matrix(problem).ravel() if uses_profile_weights(problem)
                                else np.zeros(0)),
        "samples.s": s_values[:, 0] if surface else s_values,
        "force.vertical": np.asarray(problem.force.vertical if surface else [], dtype=float),
        "samples.sv": s_values[:, 1] if surface else np.zeros(0),
    }
