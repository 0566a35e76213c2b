"""Metrics that compare manifolds (definitions in docs/metrics.md).

The functions on arrays are pure and are tested on hand-built manifolds;
`manifold_metrics` evaluates them on a `Manifold`
with numeric Pinocchio.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from stsopt.manifold.manifold import Manifold
from stsopt.analysis.evaluate import default_positions, evaluate_dense, static_zmp
from stsopt.model.zmp import GRAVITY


def joint_jumps(q_samples: np.ndarray) -> np.ndarray:
    """Largest |q(s_{i+1}) - q(s_i)| per joint over neighbouring samples [rad]; (N, d) -> (d,)."""
    q = np.asarray(q_samples, dtype=float)
    return np.abs(np.diff(q, axis=0)).max(axis=0)


def total_variation(q_dense: np.ndarray) -> np.ndarray:
    """Total variation sum_i |q(s_{i+1}) - q(s_i)| per joint on a dense grid [rad]; (M, d) -> (d,)."""
    q = np.asarray(q_dense, dtype=float)
    return np.abs(np.diff(q, axis=0)).sum(axis=0)


def tolerated_force_range(a, b, band: tuple[float, float], f_max: float) -> np.ndarray:
    """Length [N] of {p in [0, f_max] : lo <= a + b p <= hi} for a ZMP affine in the force.

    Args:
        a: ZMP at zero force per manifold position [m].
        b: ZMP slope per manifold position [m/N].
    """
    a = np.atleast_1d(np.asarray(a, dtype=float))
    b = np.atleast_1d(np.asarray(b, dtype=float))
    lo, hi = band
    out = np.zeros_like(a)
    flat = np.abs(b) < 1e-15
    out[flat] = np.where((a[flat] >= lo) & (a[flat] <= hi), f_max, 0.0)
    nb = ~flat
    p1 = (lo - a[nb]) / b[nb]
    p2 = (hi - a[nb]) / b[nb]
    start = np.maximum(np.minimum(p1, p2), 0.0)
    stop = np.minimum(np.maximum(p1, p2), f_max)
    out[nb] = np.maximum(stop - start, 0.0)
    return out


def tolerated_force_range_grid(zmp_grid: np.ndarray, forces: np.ndarray, band) -> np.ndarray:
    """Length [N] of the forces (columns of `zmp_grid`) whose ZMP is in the band, per row.

    For ZMP models that are not affine in the force; each grid force stands
    for the interval half-way to its neighbours.
    """
    lo, hi = band
    forces = np.asarray(forces, dtype=float)
    edges = np.concatenate([[forces[0]], 0.5 * (forces[1:] + forces[:-1]), [forces[-1]]])
    widths = np.diff(edges)
    inside = (zmp_grid >= lo) & (zmp_grid <= hi)
    return inside.astype(float) @ widths


def band_excess(zmp_values, band) -> np.ndarray:
    """Distance outside the band [m] (0 inside)."""
    lo, hi = band
    z = np.asarray(zmp_values, dtype=float)
    return np.maximum(np.maximum(lo - z, z - hi), 0.0)


def limit_margin(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> tuple[float, int]:
    """Smallest distance to a joint limit over all rows [rad] and the joint index (negative = violated)."""
    margin = np.minimum(q - lower[None, :], upper[None, :] - q)
    flat = int(np.argmin(margin))
    return float(margin.flat[flat]), flat % q.shape[1]


@dataclass
class ManifoldMetrics:
    """Numbers that compare manifolds; units in the field names' docs (docs/metrics.md)."""

    variant: str
    max_jump: float                  # [rad]
    max_jump_joint: str
    total_variation: float           # sum over joints [rad]
    max_variation_joint: str
    zmp_own_min: float               # [m]
    zmp_own_max: float               # [m]
    band_lo: float                   # [m]
    band_hi: float                   # [m]
    mean_tolerated_force: float      # [N]
    mean_tolerated_fraction: float   # of [0, f_max]
    worst_excursion: float           # [m] beyond the band over all (s, p)
    worst_excursion_s: float
    worst_excursion_force: float     # [N]
    max_hand_displacement: float     # [m]
    limit_margin: float              # [rad], negative = violated
    limit_margin_joint: str
    per_joint_jump: dict = field(default_factory=dict)
    per_joint_variation: dict = field(default_factory=dict)

    def to_row(self) -> dict:
        row = asdict(self)
        row.pop("per_joint_jump")
        row.pop("per_joint_variation")
        return row


@dataclass
class ManifoldEvaluation:
    """Dense evaluation used by the metrics and the figures."""

    s_samples: np.ndarray
    q_samples: np.ndarray
    s_dense: np.ndarray
    q_dense: np.ndarray
    forces: np.ndarray
    zmp_grid: np.ndarray      # (len(s_dense), len(forces)) [m]
    zmp_own: np.ndarray       # at f = s f_max, (len(s_dense),) [m]
    zmp_a: np.ndarray         # ZMP at zero force [m]
    zmp_b: np.ndarray         # d ZMP / d force [m/N] (simplified model)
    hand_displacement: np.ndarray  # (len(s_dense),) largest over hands [m]
    com: np.ndarray


def evaluate(manifold: Manifold, dense: int = 401, force_samples: int = 201) -> ManifoldEvaluation:
    """Evaluate a manifold on a dense s grid and a force grid (numeric Pinocchio).

    A 2-D manifold is evaluated on its slice at zero vertical force (s_h along the grid).
    """
    problem = manifold.payload["problem"]
    robot = manifold.load_robot()
    mass = robot.mass
    s_dense = np.linspace(0.0, 1.0, dense)
    forces = np.linspace(0.0, manifold.f_max, force_samples)
    vertical = None  # a 2-D manifold: its slice at f_v = 0 (s_h along the grid, s_v of zero vertical force)
    if manifold.dims == 2:
        s_v0, vertical = manifold.s_of_force(0.0, 0.0)[1], 0.0

    def points(s):
        return s if vertical is None else np.column_stack([s, np.full(len(s), s_v0)])

    ev = evaluate_dense(manifold, points(s_dense))
    grid = static_zmp(manifold, ev, forces[None, :], vertical)
    own = static_zmp(manifold, ev, s_dense * manifold.f_max, vertical)
    hands = ev["hands"]
    cx, hz = ev["com"][:, 0], hands[:, :, 2].mean(axis=1)
    defaults = default_positions(manifold)["hands"]
    disp = np.linalg.norm(hands - defaults[None], axis=2).max(axis=1)
    conditional = manifold.variant == "conditional" or problem.get("cost", {}).get("kind") == "conditional"
    n_samples = (problem["conditional"]["manifold_samples"] if conditional and "conditional" in problem
                 else problem["sampling"]["manifold_samples"])
    s_samples = np.linspace(0.0, 1.0, n_samples)
    return ManifoldEvaluation(
        s_samples=s_samples, q_samples=manifold.active(points(s_samples)), s_dense=s_dense,
        q_dense=ev["active"], forces=forces, zmp_grid=grid, zmp_own=own, zmp_a=cx,
        zmp_b=hz / (mass * GRAVITY), hand_displacement=disp, com=ev["com"])


def manifold_metrics(manifold: Manifold, evaluation: ManifoldEvaluation | None = None) -> ManifoldMetrics:
    """All comparison metrics of one manifold."""
    e = evaluation or evaluate(manifold)
    names = manifold.joint_names
    band = manifold.band
    jumps = joint_jumps(e.q_samples)
    tv = total_variation(e.q_dense)
    if manifold.payload["problem"]["zmp"]["model"] == "simplified":
        tolerated = tolerated_force_range(e.zmp_a, e.zmp_b, band, manifold.f_max)
    else:
        tolerated = tolerated_force_range_grid(e.zmp_grid, e.forces, band)
    excess = band_excess(e.zmp_grid, band)
    i, j = np.unravel_index(np.argmax(excess), excess.shape)
    robot = manifold.load_robot()
    iq = [robot.model.joints[robot.joint_id(n)].idx_q for n in names]
    margin, joint = limit_margin(e.q_dense, robot.model.lowerPositionLimit[iq], robot.model.upperPositionLimit[iq])
    return ManifoldMetrics(
        variant=manifold.variant,
        max_jump=float(jumps.max()), max_jump_joint=names[int(np.argmax(jumps))],
        total_variation=float(tv.sum()), max_variation_joint=names[int(np.argmax(tv))],
        zmp_own_min=float(e.zmp_own.min()), zmp_own_max=float(e.zmp_own.max()),
        band_lo=band[0], band_hi=band[1],
        mean_tolerated_force=float(tolerated.mean()),
        mean_tolerated_fraction=float(tolerated.mean() / manifold.f_max),
        worst_excursion=float(excess.max()), worst_excursion_s=float(e.s_dense[i]),
        worst_excursion_force=float(e.forces[j]),
        max_hand_displacement=float(e.hand_displacement.max()),
        limit_margin=margin, limit_margin_joint=names[joint],
        per_joint_jump={n: float(v) for n, v in zip(names, jumps)},
        per_joint_variation={n: float(v) for n, v in zip(names, tv)})
