"""What a rollout measures in the MuJoCo state: soles, support polygon, CoP from the contact forces, base, hands.

`measure` gathers everything the success criterion and the recorded series
need at one monitor tick into a `Measurement`; the functions it uses are
public for tests and figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stsopt.model.mujoco import import_mujoco
from stsopt.sim.mjcf import SimModel


def pitch_of(R: np.ndarray) -> float:
    """Pitch (rotation about y, Z-Y-X convention) of a rotation matrix [rad]."""
    return math.atan2(-R[2, 0], math.hypot(R[2, 1], R[2, 2]))


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Convex hull (counter-clockwise) of 2-D points, Andrew's monotone chain."""
    pts = sorted(map(tuple, np.asarray(points).tolist()))
    if len(pts) <= 2:
        return np.array(pts)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def polygon_margin(point: np.ndarray, polygon: np.ndarray) -> float:
    """Signed distance of `point` inside a convex CCW polygon [m] (negative outside).

    Inside, it is the exact distance to the boundary; outside, minus the
    largest distance beyond an edge line (a lower bound of the true distance).
    """
    best = math.inf
    n = len(polygon)
    for i in range(n):
        a, b = polygon[i], polygon[(i + 1) % n]
        edge = b - a
        length = math.hypot(edge[0], edge[1])
        if length == 0.0:
            continue
        # inward normal of a CCW polygon: edge rotated by +90 degrees
        d = (edge[0] * (point[1] - a[1]) - edge[1] * (point[0] - a[0])) / length
        best = min(best, d)
    return best


def sole_corners(sim: SimModel, data) -> np.ndarray:
    """World positions of the bottom corners of the sole boxes (n_soles x 4 x 3) [m]."""
    hx, hy, hz = sim.sole_half
    local = np.array([[sx * hx, sy * hy, -hz] for sx in (-1, 1) for sy in (-1, 1)])
    out = []
    for g in sim.sole_geoms:
        R = data.geom_xmat[g].reshape(3, 3)
        out.append(data.geom_xpos[g] + local @ R.T)
    return np.array(out)


def sole_positions(sim: SimModel, data) -> np.ndarray:
    """World (x, y) of the sole frames (under the centres of the sole boxes when these are centred on
    them) (n_soles x 2) [m]."""
    offset = np.array([sim.sole_centre[0], sim.sole_centre[1], 0.0])
    if not offset.any():
        return np.array([data.geom_xpos[g][:2] for g in sim.sole_geoms])
    return np.array([data.geom_xpos[g][:2] - (data.geom_xmat[g].reshape(3, 3) @ offset)[:2] for g in sim.sole_geoms])


def hand_point(data, body: int, local: np.ndarray) -> np.ndarray:
    """World position of a point given in a body's frame (a hand frame of `SimModel.hand_points`) [m]."""
    return data.xpos[body] + data.xmat[body].reshape(3, 3) @ local


def contact_cop(sim: SimModel, data, mujoco=None) -> tuple[np.ndarray, float, np.ndarray]:
    """Centre of pressure on the floor from the sole contact forces.

    Args:
        sim: the model.
        data: its `mujoco.MjData`.
        mujoco: the MuJoCo module (default: imported).

    Returns:
        (cop (x, y) [m] or NaNs without contact, total vertical force [N],
        vertical force per sole [N]).
    """
    mujoco = mujoco or import_mujoco()
    wrench = np.zeros(6)
    total = 0.0
    moment = np.zeros(2)
    per_sole = np.zeros(len(sim.sole_geoms))
    floor = sim.floor_geom
    for i in range(data.ncon):
        con = data.contact[i]
        g1, g2 = con.geom1, con.geom2
        if g1 == floor:
            other = g2
        elif g2 == floor:
            other = g1
        else:
            continue
        if other not in sim.sole_geoms:
            continue
        mujoco.mj_contactForce(sim.model, data, i, wrench)
        frame = con.frame.reshape(3, 3)
        fz = abs(float(frame[:, 2] @ wrench[:3]))  # vertical component of the world force
        total += fz
        moment += fz * con.pos[:2]
        per_sole[sim.sole_geoms.index(other)] += fz
    if total <= 1e-9:
        return np.full(2, np.nan), 0.0, per_sole
    return moment / total, total, per_sole


@dataclass
class Measurement:
    """The simulated state at one monitor tick, as the criterion and the series see it.

    Attributes:
        cop: centre of pressure (x, y) in the world [m] (NaNs without contact).
        fz_total: total vertical contact force on the soles [N].
        fz_soles: vertical contact force per sole [N].
        cop_margin: distance of the CoP inside the support polygon [m] (-inf without contact).
        soles_xy: world (x, y) of each sole's centre [m].
        mid: (x, y) midpoint of the soles [m].
        sole_tilt: largest tilt of a sole from horizontal [rad].
        sole_lift: largest height of a sole plane above the floor [m].
        base_z: height of the root body [m].
        pitch: pitch of the root body [rad].
        hands: world positions of the hand frames (n_hands x 3) [m].
        com_x: x of the whole-body CoM [m].
    """

    cop: np.ndarray
    fz_total: float
    fz_soles: np.ndarray
    cop_margin: float
    soles_xy: np.ndarray
    mid: np.ndarray
    sole_tilt: float
    sole_lift: float
    base_z: float
    pitch: float
    hands: np.ndarray
    com_x: float


def measure(sim: SimModel, data, mujoco=None) -> Measurement:
    """The `Measurement` of the state in `data` (positions and contacts consistent, as after `mj_step`)."""
    cop, fz_total, fz_soles = contact_cop(sim, data, mujoco)
    corners = sole_corners(sim, data)
    polygon = convex_hull(corners[:, :, :2].reshape(-1, 2))
    soles_xy = sole_positions(sim, data)
    return Measurement(
        cop=cop, fz_total=fz_total, fz_soles=fz_soles,
        cop_margin=polygon_margin(cop, polygon) if fz_total > 0 else -math.inf,
        soles_xy=soles_xy, mid=np.array([float(np.mean(soles_xy[:, 0])), float(np.mean(soles_xy[:, 1]))]),
        sole_tilt=max(math.acos(min(1.0, float(data.geom_xmat[g][8]))) for g in sim.sole_geoms),
        sole_lift=float(np.max(corners[:, :, 2].mean(axis=1))),
        base_z=float(data.xpos[sim.root_body][2]), pitch=pitch_of(data.xmat[sim.root_body].reshape(3, 3)),
        hands=np.array([hand_point(data, b, p) for b, p in sim.hand_points]),
        com_x=float(data.subtree_com[sim.root_body][0]))
