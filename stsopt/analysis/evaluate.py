"""A manifold evaluated along s: CoM, hand and sole positions, and the static ZMP.

One place computes the positions (numeric Pinocchio, or the symbolic
kinematics mapped over s) and one function the static ZMP from them; the
dense verification, the metrics and the rendered figures all use these.
"""

from __future__ import annotations

import numpy as np

from stsopt.manifold.manifold import Manifold
from stsopt.model.zmp import zmp as zmp_model
from stsopt.model.zmp import zmp_full


def evaluate_dense(manifold: Manifold, s: np.ndarray) -> dict[str, np.ndarray]:
    """Numeric Pinocchio CoM, hand and sole positions along the manifold.

    Returns arrays `com` (N x 3), `hands` (N x n_hands x 3), `soles`
    (N x 2 x 3) [m], `active` (N x d) [rad] and `q` (N x nq).
    """
    import pinocchio as pin

    robot = manifold.load_robot()
    model, data = robot.model, robot.model.createData()
    q_all = manifold.configuration(np.asarray(s, dtype=float))
    hands = [robot.frame_id(n) for n in manifold.hand_frames]
    com = np.empty((len(s), 3))
    hand = np.empty((len(s), len(hands), 3))
    sole = np.empty((len(s), len(robot.sole_frames), 3))
    for k, q in enumerate(q_all):
        com[k] = pin.centerOfMass(model, data, q)
        pin.framesForwardKinematics(model, data, q)
        hand[k] = [data.oMf[h].translation for h in hands]
        sole[k] = [data.oMf[f].translation for f in robot.sole_frames]
    return {"com": com, "hands": hand, "soles": sole, "active": manifold.active(np.asarray(s)), "q": q_all}


def evaluate_dense_casadi(manifold: Manifold, s: np.ndarray) -> dict[str, np.ndarray]:
    """The same positions as `evaluate_dense`, from the symbolic kinematics.

    One CasADi kinematics function (CoM, hand and sole frames), mapped over
    all values of s in one call: about 100 times faster than the Python loop
    over numeric Pinocchio, for sweeps that verify many manifolds. Checked
    against `evaluate_dense` in the tests. Returns `com`, `hands`,
    `soles` and `active` (no full configurations). `s`: an array of values
    (1-D manifold) or an (N, 2) array of points (s_h, s_v) (2-D).
    """
    s = np.asarray(s, dtype=float)
    active = manifold.active(s)
    fn, n_hands = _dense_kinematics(manifold)
    com, frames = fn.map(len(s))(active.T)
    com = np.array(com).T
    frames = np.array(frames).reshape(3, len(s), -1).transpose(1, 2, 0)  # N x frames x 3
    return {"com": com, "hands": frames[:, :n_hands], "soles": frames[:, n_hands:], "active": active}


def _dense_kinematics(manifold: Manifold):
    """The symbolic kinematics of `manifold` (hands, then soles), built once per manifold."""
    cached = getattr(manifold, "_dense_kinematics", None)
    if cached is None:
        from stsopt.model.kinematics import SymbolicKinematics

        robot = manifold.load_robot()
        joints = [robot.active_joint(n, "joint_names") for n in manifold.joint_names]
        soles = [robot.model.frames[f].name for f in robot.sole_frames]
        kin = SymbolicKinematics(robot, joints, list(manifold.hand_frames) + soles)
        cached = (kin.function, len(manifold.hand_frames))
        manifold._dense_kinematics = cached
    return cached


def default_positions(manifold: Manifold) -> dict[str, np.ndarray]:
    """Hand and sole world positions at the default posture [m] (numeric Pinocchio)."""
    import pinocchio as pin

    robot = manifold.load_robot()
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.place_root(robot.q_default))
    return {
        "hands": np.array([data.oMf[robot.frame_id(n)].translation for n in manifold.hand_frames]),
        "soles": np.array([data.oMf[f].translation for f in robot.sole_frames]),
    }


def static_zmp(manifold: Manifold, dense: dict[str, np.ndarray], forces, vertical=None) -> np.ndarray:
    """Static ZMP [m] of the evaluated postures under horizontal hand forces `forces` [N].

    Args:
        dense: positions from `evaluate_dense` or `evaluate_dense_casadi`.
        forces: one force per posture (e.g. the own force s f_max), or an array
            that broadcasts against a column of postures (`forces[None, :]`
            gives a grid: rows are postures, columns forces).
        vertical: vertical hand forces [N] (positive up), broadcast like
            `forces`: the full model (eq. 1) with these forces; None = the
            artifact's ZMP model and vertical force ratio.

    Uses the robot's mass.
    """
    problem = manifold.payload["problem"]
    hands = dense["hands"]
    forces = np.asarray(forces, dtype=float)
    cx, hx, hz = dense["com"][:, 0], hands[:, :, 0].mean(axis=1), hands[:, :, 2].mean(axis=1)
    if forces.ndim == 2 or np.ndim(vertical) == 2:
        cx, hx, hz = cx[:, None], hx[:, None], hz[:, None]
    if vertical is not None:
        return zmp_full(cx, hx, hz, forces, np.asarray(vertical, dtype=float), manifold.load_robot().mass)
    return zmp_model(problem["zmp"]["model"], cx, hx, hz, forces, problem["force"]["vertical_ratio"],
                     manifold.load_robot().mass)
