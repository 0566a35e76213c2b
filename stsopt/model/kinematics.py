"""Symbolic kinematics in CasADi, built from the numeric Pinocchio model.

PyPI's `pin` has no `pinocchio.casadi`, so the kinematic tree is walked
here: joint placements, joint axes and inertias are read from the numeric
`pinocchio.Model`; the active joints become CasADi symbols, every other joint
is locked at the default posture. Results are expressed in the world frame of
`stsopt.model.robot` (anchor sole flat on the ground, origin at the soles'
midpoint). `tests/test_kinematics.py` checks them against numeric Pinocchio.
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
    """Rotation and translation of a one-dof joint at position `q` (its own frame)."""
    axis = np.array(joint.axis)
    if joint.kind == "revolute":
        k = _skew(axis)
        rot = ca.SX(np.eye(3)) + ca.sin(q) * ca.SX(k) + (1 - ca.cos(q)) * ca.SX(k @ k)
        return rot, np.zeros((3, 1))
    return np.eye(3), ca.SX(axis.reshape(3, 1)) * q


class ChainWalk:
    """Placements in the base frame (root at the identity) along the kinematic tree.

    The one walk of the tree: the active joints move with the CasADi values
    `q` (one per active joint, in the order of `active`), every other joint is
    locked at `posture`. Placements are computed on demand, from the base
    down to the joint asked for, and remembered; they stay NumPy arrays as long
    as no active joint is on the way (constant folding).

    Args:
        robot: the loaded robot.
        active: active joints, in the order of `q`.
        q: CasADi values of the active joints (SX vector or symbols) [rad or m].
        posture: configuration the other joints are locked at (default: `robot.q_default`);
            its root is ignored.
    """

    def __init__(self, robot: Robot, active: list[ActiveJoint], q, posture: np.ndarray | None = None):
        import pinocchio as pin

        self.robot = robot
        self.model = robot.model
        self._active = {j.joint_id: (k, j) for k, j in enumerate(active)}
        self._q = q
        locked = np.array(robot.q_default if posture is None else posture, dtype=float).copy()
        locked[:7] = pin.SE3ToXYZQUAT(pin.SE3.Identity())
        self._locked = self.model.createData()
        pin.forwardKinematics(self.model, self._locked, locked)
        self._joints: dict[int, tuple] = {0: (np.eye(3), np.zeros((3, 1)))}

    def joint(self, jid: int) -> tuple:
        """Rotation (3x3) and position (3x1) of joint `jid`'s frame in the base frame."""
        if jid not in self._joints:
            rot_parent, pos_parent = self.joint(self.model.parents[jid])
            if jid in self._active:
                k, joint = self._active[jid]
                placement = self.model.jointPlacements[jid]
                r_motion, p_motion = _joint_motion(joint, self._q[k])
                r_local = _mul(placement.rotation, r_motion)
                p_local = placement.translation.reshape(3, 1) + _mul(placement.rotation, p_motion)
            else:  # locked at the posture (any joint type)
                r_local = self._locked.liMi[jid].rotation.copy()
                p_local = self._locked.liMi[jid].translation.reshape(3, 1).copy()
            self._joints[jid] = (_mul(rot_parent, r_local), _mul(rot_parent, p_local) + pos_parent)
        return self._joints[jid]

    def frame(self, fid: int) -> tuple:
        """Rotation (3x3) and position (3x1) of frame `fid` in the base frame."""
        frame = self.model.frames[fid]
        rot, pos = self.joint(frame.parentJoint)
        return _mul(rot, frame.placement.rotation), _mul(rot, frame.placement.translation.reshape(3, 1)) + pos

    def com(self):
        """Centre of mass of the whole robot in the base frame (3x1) [m]."""
        total = ca.SX.zeros(3, 1)
        for jid in range(1, self.model.njoints):
            inertia = self.model.inertias[jid]
            if inertia.mass == 0.0:
                continue
            rot, pos = self.joint(jid)
            total += inertia.mass * (_mul(rot, inertia.lever.reshape(3, 1)) + pos)
        return total / self.robot.mass


class SymbolicKinematics:
    """CoM and frame positions as CasADi functions of the active joints.

    Args:
        robot: the loaded robot (default posture, anchor, frames).
        active: active joints, in the order of the symbolic vector `q`.
        frames: names of the frames whose world positions are wanted.

    Attributes:
        q: the `SX` symbol of the active joint values [rad or m].
        com: world CoM position (3x1 SX) [m].
        frame_positions: world positions of `frames` (3 x len(frames) SX) [m].
        function: `casadi.Function("kinematics", [q], [com, frame_positions])`.
    """

    def __init__(self, robot: Robot, active: list[ActiveJoint], frames: list[str]):
        self.robot = robot
        self.active = list(active)
        self.frames = list(frames)
        self.q = ca.SX.sym("q", len(self.active))
        walk = ChainWalk(robot, self.active, self.q)

        r_anchor, p_anchor = walk.frame(robot.anchor_frame)
        g = robot.ground_anchor
        to_world_rot = _mul(g.rotation, ca.SX(r_anchor).T)

        def to_world(p_base):
            return _mul(to_world_rot, p_base - p_anchor) + g.translation.reshape(3, 1)

        self.mass = robot.mass
        self.com = to_world(walk.com())
        cols = [to_world(walk.frame(robot.frame_id(name, "frames"))[1]) for name in self.frames]
        self.frame_positions = ca.horzcat(*cols) if cols else ca.SX.zeros(3, 0)
        self.function = ca.Function("kinematics", [self.q], [self.com, self.frame_positions],
                                    ["q"], ["com", "frames"])

    def com_position(self, q_active) -> np.ndarray:
        """Numeric world CoM [m] for active joint values `q_active`."""
        return np.array(self.function(q_active)[0]).ravel()

    def frame_position(self, q_active) -> np.ndarray:
        """Numeric world positions (3 x n_frames) [m] of the requested frames."""
        return np.array(self.function(q_active)[1])
