"""Coordination matrix: mirror signs derived from the joint axes."""

from __future__ import annotations

import numpy as np
import pytest

from stsopt.model.coordination import build_coordination
from stsopt.errors import RobotError
from stsopt.problem import JointSettings


def test_pitch_keeps_sign_roll_and_yaw_flip(coordination):
    c = coordination.matrix
    names = coordination.joint_names
    expected = {"leg_right_5_joint": 1, "leg_right_4_joint": 1, "leg_right_3_joint": 1,
                "arm_right_1_joint": -1, "arm_right_2_joint": -1, "arm_right_3_joint": -1,
                "arm_right_4_joint": 1}
    for name, sign in expected.items():
        row = names.index(name)
        left_row = names.index(name.replace("right", "left"))
        col = int(np.flatnonzero(c[left_row])[0])
        assert c[left_row, col] == 1.0
        assert c[row, col] == sign, name


def test_half_sitting_is_in_the_range_of_c(robot, coordination):
    q0 = np.array([robot.q_default[j.idx_q] for j in coordination.joints])
    v = coordination.coordinate_values(q0)
    np.testing.assert_allclose(coordination.matrix @ v, q0, atol=1e-12)


def test_non_twins_are_refused(robot):
    with pytest.raises(RobotError, match="not mirror twins"):
        build_coordination(robot, JointSettings(pairs=[["leg_left_4_joint", "arm_right_2_joint"]]))


def test_single_joints_get_their_own_column(robot):
    coord = build_coordination(robot, JointSettings(pairs=[["leg_left_4_joint", "leg_right_4_joint"]],
                                                    single=["torso_2_joint"]))
    np.testing.assert_array_equal(coord.matrix, [[1, 0], [1, 0], [0, 1]])
