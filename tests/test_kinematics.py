"""Symbolic CasADi kinematics against numeric Pinocchio and finite differences."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from stsopt.errors import RobotError

TOL = 1e-10


def random_active(coordination, rng):
    return np.array([rng.uniform(j.lower, j.upper) for j in coordination.joints])


def numeric_pinocchio(robot, coordination, frames, q_active):
    """CoM and frame positions from numeric Pinocchio with the root placed on the feet."""
    q = robot.full_configuration(coordination.joints, q_active)
    data = robot.model.createData()
    com = pin.centerOfMass(robot.model, data, q)
    pin.framesForwardKinematics(robot.model, data, q)
    pos = np.column_stack([data.oMf[robot.model.getFrameId(f)].translation for f in frames])
    return com, pos, data, q


def test_com_and_frames_match_pinocchio(robot, coordination, kinematics, rng):
    for _ in range(25):
        qa = random_active(coordination, rng)
        com, pos, _, _ = numeric_pinocchio(robot, coordination, kinematics.frames, qa)
        np.testing.assert_allclose(kinematics.com_position(qa), com, atol=TOL, rtol=0)
        np.testing.assert_allclose(kinematics.frame_position(qa), pos, atol=TOL, rtol=0)


def test_anchor_sole_is_flat_on_the_ground_at_the_soles_midpoint(robot, coordination, rng):
    for _ in range(5):
        qa = random_active(coordination, rng)
        q = robot.full_configuration(coordination.joints, qa)
        data = robot.model.createData()
        pin.framesForwardKinematics(robot.model, data, q)
        anchor = data.oMf[robot.anchor_frame]
        np.testing.assert_allclose(anchor.rotation, np.eye(3), atol=1e-12)
        assert abs(anchor.translation[2]) < 1e-12
    # default posture: the two soles are symmetric about the origin
    q = robot.place_root(robot.q_default)
    pin.framesForwardKinematics(robot.model, data, q)
    mid = sum(data.oMf[f].translation for f in robot.sole_frames) / 2
    np.testing.assert_allclose(mid, np.zeros(3), atol=1e-12)


def test_jacobians_match_finite_differences(robot, coordination, kinematics, rng):
    import casadi as ca

    jac = ca.Function("kin_jacobian", [kinematics.q], [ca.jacobian(kinematics.com, kinematics.q),
                                              ca.jacobian(ca.vec(kinematics.frame_positions), kinematics.q)])
    eps = 1e-6
    for _ in range(3):
        qa = random_active(coordination, rng) * 0.9
        j_com, j_frames = (np.array(m) for m in jac(qa))
        fd_com = np.zeros_like(j_com)
        fd_frames = np.zeros_like(j_frames)
        for k in range(len(qa)):
            dq = np.zeros_like(qa)
            dq[k] = eps
            cp, pp, _, _ = numeric_pinocchio(robot, coordination, kinematics.frames, qa + dq)
            cm, pm, _, _ = numeric_pinocchio(robot, coordination, kinematics.frames, qa - dq)
            fd_com[:, k] = (cp - cm) / (2 * eps)
            fd_frames[:, k] = (pp - pm).ravel(order="F") / (2 * eps)
        np.testing.assert_allclose(j_com, fd_com, atol=2e-7)
        np.testing.assert_allclose(j_frames, fd_frames, atol=2e-7)


def test_mirror_coordination_gives_mirror_hands_and_sagittal_com(robot, coordination, kinematics, rng):
    c = coordination.matrix
    com_default = kinematics.com_position(c @ coordination.coordinate_values(
        [robot.q_default[j.idx_q] for j in coordination.joints]))
    hands = kinematics.frame_position  # columns: left hand, right hand, left sole, right sole
    for _ in range(20):
        lo = np.array([max(j.lower, -1.0) for j in coordination.joints])
        hi = np.array([min(j.upper, 1.0) for j in coordination.joints])
        v = np.empty(c.shape[1])
        for col in range(c.shape[1]):  # sample inside the (mirrored) limits of both twins
            rows = np.flatnonzero(c[:, col])
            b = [sorted((lo[r] / c[r, col], hi[r] / c[r, col])) for r in rows]
            v[col] = rng.uniform(max(x[0] for x in b), min(x[1] for x in b))
        p = hands(c @ v)
        left, right = p[:, 0], p[:, 1]
        np.testing.assert_allclose(right, left * np.array([1, -1, 1]), atol=1e-9)
        np.testing.assert_allclose(p[:, 3], p[:, 2] * np.array([1, -1, 1]), atol=1e-9)
        # The URDF's inertias are not exactly mirror-symmetric: the CoM sits 1.24 mm
        # off the sagittal plane at half-sitting; mirrored motions keep it there.
        com = kinematics.com_position(c @ v)
        assert abs(com[1] - com_default[1]) < 1.5e-3
        assert abs(com[1]) < 3e-3


def test_asymmetric_motion_breaks_the_mirror(robot, coordination, kinematics):
    """Guard against a test that cannot fail: a left-only motion is not mirrored."""
    qa = coordination.matrix @ coordination.coordinate_values(
        [robot.q_default[j.idx_q] for j in coordination.joints])
    i = coordination.joint_names.index("arm_left_4_joint")
    qa[i] -= 0.5
    p = kinematics.frame_position(qa)
    assert np.abs(p[:, 1] - p[:, 0] * np.array([1, -1, 1])).max() > 0.05


def test_unsupported_active_joint_type_is_refused(robot):
    with pytest.raises(RobotError, match="JointModelFreeFlyer"):
        robot.active_joint("root_joint")


def test_unknown_joint_lists_close_matches(robot):
    with pytest.raises(RobotError, match="close matches: .*leg_left_4_joint"):
        robot.active_joint("leg_left_4_jiont")
