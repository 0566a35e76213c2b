"""Coordination matrix C: ties each left joint to its right twin with the mirror sign.

For a left joint with world axis a_L (at the default posture), the mirror image
of its motion through the sagittal plane (y -> -y, reflection M) is a rotation
about -M a_L by the same angle. The right twin with axis a_R therefore moves by
`sign * q_L` with `sign = a_R . (-M a_L)`: +1 for pitch joints (about y),
-1 for roll (x) and yaw (z) joints. For prismatic joints a translation maps to
M a_L, so `sign = a_R . (M a_L)`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stsopt.errors import RobotError
from stsopt.problem.sections import JointSettings
from stsopt.model.robot import ActiveJoint, Robot

MIRROR = np.diag([1.0, -1.0, 1.0])


@dataclass
class Coordination:
    """Active joints, coordinated coordinates and the matrix between them.

    Attributes:
        joints: active joints, rows of `matrix` (left, right, left, right, ..., singles).
        coordinates: names of the coordinated coordinates (columns of `matrix`).
        matrix: C, shape (len(joints), len(coordinates)); q_active = C v.
        learned: C is a value of decision variables (learned synergies,
            `stsopt.nlp.synergies`); `matrix` is then the initial or the solved C.
    """

    joints: list[ActiveJoint]
    coordinates: list[str]
    matrix: np.ndarray
    learned: bool = False

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    def coordinate_values(self, q_active: np.ndarray) -> np.ndarray:
        """Least-squares coordinates v with C v closest to `q_active`."""
        return np.linalg.lstsq(self.matrix, np.asarray(q_active, dtype=float), rcond=None)[0]


def world_axis(robot: Robot, joint: ActiveJoint) -> np.ndarray:
    """Axis of `joint` in the world frame at the default posture."""
    pin = robot.pin
    q = robot.place_root(robot.q_default)
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    return data.oMi[joint.joint_id].rotation @ np.array(joint.axis)


def mirror_sign(robot: Robot, left: ActiveJoint, right: ActiveJoint) -> float:
    """+1 or -1 such that `q_right = sign * q_left` mirrors the left motion."""
    if left.kind != right.kind:
        raise RobotError(f"joints.pairs: {left.name} is {left.kind} but {right.name} is {right.kind}")
    a_left, a_right = world_axis(robot, left), world_axis(robot, right)
    image = MIRROR @ a_left if left.kind == "prismatic" else -(MIRROR @ a_left)
    sign = float(np.dot(a_right, image))
    if abs(abs(sign) - 1.0) > 1e-3:
        raise RobotError(
            f"joints.pairs: [{left.name}, {right.name}] are not mirror twins: the mirror image of "
            f"the left axis {np.round(image, 3).tolist()} is not parallel to the right axis "
            f"{np.round(a_right, 3).tolist()} (|dot| = {abs(sign):.3f}, expected 1)")
    return float(np.sign(sign))


def build_coordination(robot: Robot, joints: JointSettings) -> Coordination:
    """Build C from the problem's joint pairs and single joints."""
    rows: list[ActiveJoint] = []
    entries: list[tuple[int, int, float]] = []
    names: list[str] = []
    for i, (left_name, right_name) in enumerate(joints.pairs):
        left = robot.active_joint(left_name, f"joints.pairs[{i}][0]")
        right = robot.active_joint(right_name, f"joints.pairs[{i}][1]")
        col = len(names)
        names.append(left_name)
        entries.append((len(rows), col, 1.0))
        rows.append(left)
        entries.append((len(rows), col, mirror_sign(robot, left, right)))
        rows.append(right)
    for i, name in enumerate(joints.single):
        joint = robot.active_joint(name, f"joints.single[{i}]")
        entries.append((len(rows), len(names), 1.0))
        names.append(name)
        rows.append(joint)
    matrix = np.zeros((len(rows), len(names)))
    for r, c, v in entries:
        matrix[r, c] = v
    return Coordination(joints=rows, coordinates=names, matrix=matrix)
