"""Symbolic kinematics in CasADi, built from the numeric Pinocchio model.

PyPI's ``pin`` has no ``pinocchio.casadi``, so the kinematic tree is walked
here: joint placements, joint axes and inertias are read from the numeric
``pinocchio.Model``; the active joints become CasADi symbols, every other joint
is locked at the default posture. Results are expressed in the world frame of
:mod:`stsopt.model.robot` (anchor sole flat on the ground, origin at the soles'
midpoint). ``tests/test_kinematics.py`` checks them against numeric Pinocchio.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from stsopt.model.robot import ActiveJoint, Robot


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _mul(a, b):
    """Matrix product that stays numeric while both factors are numeric."""
    if isinstance(a, np.ndarray) and isinstance(b, np.ndarray):
        return a @ b
    return ca.mtimes(a, b)


def _joint_motion(joint: ActiveJoint, q: ca.SX):
    """Rotation and translation of a one-dof joint at position ``q`` (its own frame)."""
    axis = np.array(joint.axis)
    if joint.kind == "revolute":
        k = _skew(axis)
        rot = ca.SX(np.eye(3)) + ca.sin(q) * ca.SX(k) + (1 - ca.cos(q)) * ca.SX(k @ k)
        return rot, np.zeros((3, 1))
    return np.eye(3), ca.SX(axis.reshape(3, 1)) * q


class SymbolicKinematics:
    """CoM and frame positions as CasADi functions of the active joints.

    Args:
        robot: the loaded robot (default posture, anchor, frames).
        active: active joints, in the order of the symbolic vector ``q``.
        frames: names of the frames whose world positions are wanted.

    Attributes:
        q: the ``SX`` symbol of the active joint values [rad or m].
        com: world CoM position (3x1 SX) [m].
        frame_positions: world positions of ``frames`` (3 x len(frames) SX) [m].
        function: ``casadi.Function("kinematics", [q], [com, frame_positions])``.
    """

    def __init__(self, robot: Robot, active: list[ActiveJoint], frames: list[str]):
        import pinocchio as pin

        model = robot.model
        self.robot = robot
        self.active = list(active)
        self.frames = list(frames)
        self.q = ca.SX.sym("q", len(self.active))
        by_id = {j.joint_id: (k, j) for k, j in enumerate(self.active)}

        q_locked = robot.q_default.copy()
        q_locked[:7] = pin.SE3ToXYZQUAT(pin.SE3.Identity())
        data = model.createData()
        pin.forwardKinematics(model, data, q_locked)

        rots: list = [np.eye(3)]
        poss: list = [np.zeros((3, 1))]
        for jid in range(1, model.njoints):
            parent = model.parents[jid]
            if jid in by_id:
                k, joint = by_id[jid]
                placement = model.jointPlacements[jid]
                r_motion, p_motion = _joint_motion(joint, self.q[k])
                r_local = _mul(placement.rotation, r_motion)
                p_local = placement.translation.reshape(3, 1) + _mul(placement.rotation, p_motion)
            else:  # locked at the default posture (any joint type)
                r_local = data.liMi[jid].rotation.copy()
                p_local = data.liMi[jid].translation.reshape(3, 1).copy()
            rots.append(_mul(rots[parent], r_local))
            poss.append(_mul(rots[parent], p_local) + poss[parent])

        def frame_in_base(fid: int):
            frame = model.frames[fid]
            j = frame.parentJoint
            rot = _mul(rots[j], frame.placement.rotation)
            pos = _mul(rots[j], frame.placement.translation.reshape(3, 1)) + poss[j]
            return rot, pos

        r_anchor, p_anchor = frame_in_base(robot.anchor_frame)
        g = robot.ground_anchor
        to_world_rot = _mul(g.rotation, ca.SX(r_anchor).T)

        def to_world(p_base):
            return _mul(to_world_rot, p_base - p_anchor) + g.translation.reshape(3, 1)

        com_base = ca.SX.zeros(3, 1)
        for jid in range(1, model.njoints):
            inertia = model.inertias[jid]
            if inertia.mass == 0.0:
                continue
            com_base += inertia.mass * (_mul(rots[jid], inertia.lever.reshape(3, 1)) + poss[jid])
        self.mass = float(sum(i.mass for i in model.inertias))
        self.com = to_world(com_base / self.mass)
        cols = [to_world(frame_in_base(robot.frame_id(name, "frames"))[1]) for name in self.frames]
        self.frame_positions = ca.horzcat(*cols) if cols else ca.SX.zeros(3, 0)
        self.function = ca.Function("kinematics", [self.q], [self.com, self.frame_positions],
                                    ["q"], ["com", "frames"])

    def com_position(self, q_active) -> np.ndarray:
        """Numeric world CoM [m] for active joint values ``q_active``."""
        return np.array(self.function(q_active)[0]).ravel()

    def frame_position(self, q_active) -> np.ndarray:
        """Numeric world positions (3 x n_frames) [m] of the requested frames."""
        return np.array(self.function(q_active)[1])
