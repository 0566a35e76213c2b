"""Constraint terms: ZMP in the support band, hands near their default, joint limits.

Each builder returns a `ConstraintBlock` (expression, bounds, one label
per row) so the NLP can name its worst constraints when it is infeasible.
Joint limits on the control points are bounds on the decision variables
(`control_point_bounds`): with a non-negative partition-of-unity basis
they hold for every s, not only at the samples.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from stsopt.model.coordination import Coordination
from stsopt.errors import ProblemError


@dataclass
class ConstraintBlock:
    """Rows `lower <= expr <= upper` with a label per row."""

    expr: ca.MX
    lower: np.ndarray
    upper: np.ndarray
    labels: list[str] = field(default_factory=list)


def where(s) -> str:
    """A sample's place for labels: `s=0.5000`, or `s=(0.5000, 0.2500)` on a 2-D manifold."""
    if np.ndim(s) == 0:
        return f"s={float(s):.4f}"
    return "s=(" + ", ".join(f"{float(v):.4f}" for v in s) + ")"


def zmp_band_block(zmp_own, s_values, band) -> ConstraintBlock:
    """ZMP at the own force f = s f_max inside the band, one row per sample."""
    n = len(s_values)
    labels = [f"zmp_band[{where(s)}]" for s in s_values]
    return ConstraintBlock(ca.vec(zmp_own), np.full(n, band[0]), np.full(n, band[1]), labels)


def hand_radius_rows(frames, samples: list[int], hand_defaults, hand_names, s_values, radius) -> ConstraintBlock:
    """||p_hand(s) - p_hand_default||^2 <= r^2 for each hand and sample [m^2], 1-D and 2-D alike.

    One vectorised expression (a gather, a difference, a column sum): one MX
    operation per step instead of one slice per sample and hand (the
    generated C of 700 slices took gcc minutes).

    Args:
        frames: 3 x (n_hands N) hand positions, sample-major (columns i n_hands + h) [m].
        samples: the samples (indices i) where the constraint holds, one per `s_values` entry.
    """
    nh = len(hand_names)
    columns = [i * nh + h for i in samples for h in range(nh)]
    defaults = np.tile(np.asarray(hand_defaults, dtype=float), (1, len(samples)))
    rows = ca.sum1((frames[:, columns] - ca.DM(defaults)) ** 2).T
    labels = [f"hand_radius[{name}, {where(s)}]" for s in s_values for name in hand_names]
    n = len(labels)
    return ConstraintBlock(rows, np.full(n, -np.inf), np.full(n, radius**2), labels)


def joint_limits(coordination: Coordination, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper limits of the active joints, shrunk by `margin` [rad]."""
    lo = np.array([j.lower for j in coordination.joints]) + margin
    hi = np.array([j.upper for j in coordination.joints]) - margin
    for j, a, b in zip(coordination.joints, lo, hi):
        if a > b:
            raise ProblemError(f"limits.margin = {margin}: leaves no range for joint {j.name} "
                               f"(limits [{j.lower}, {j.upper}])")
    return lo, hi


def coordinate_bounds(coordination: Coordination, margin: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Bounds on each coordinate v with C v inside the joint limits, or None.

    Only possible for a fixed C whose rows have one non-zero entry each (each
    joint is a signed copy of one coordinate; not for learned synergies); the bound is the intersection of the
    limits of all joints that copy the coordinate.
    """
    c = coordination.matrix
    if coordination.learned or np.any(np.count_nonzero(c, axis=1) != 1):
        return None
    lo_q, hi_q = joint_limits(coordination, margin)
    lo = np.full(c.shape[1], -np.inf)
    hi = np.full(c.shape[1], np.inf)
    for row in range(c.shape[0]):
        col = int(np.flatnonzero(c[row])[0])
        a = c[row, col]
        bounds = sorted((lo_q[row] / a, hi_q[row] / a))
        lo[col] = max(lo[col], bounds[0])
        hi[col] = min(hi[col], bounds[1])
    for col, name in enumerate(coordination.coordinates):
        if lo[col] > hi[col]:
            raise ProblemError(f"joints: the limits of the joints tied to coordinate {name} do not "
                               f"overlap once mirrored ([{lo[col]:.4f}, {hi[col]:.4f}])")
    return lo, hi


def sample_limit_block(q_samples, coordination: Coordination, s_values, margin: float) -> ConstraintBlock:
    """The paper's form: joint limits only at the samples (d rows per sample)."""
    lo_q, hi_q = joint_limits(coordination, margin)
    labels = [f"joint_limit[{j.name}, s={s:.4f}]" for s in s_values for j in coordination.joints]
    n = len(s_values)
    return ConstraintBlock(ca.vec(q_samples), np.tile(lo_q, n), np.tile(hi_q, n), labels)
