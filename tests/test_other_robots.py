"""Nothing Talos-specific: other example-robot-data humanoids (unaligned revolute joints)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import stsopt
from stsopt.model.coordination import build_coordination
from stsopt.model.kinematics import SymbolicKinematics
from stsopt.problem import JointSettings, RobotSettings
from stsopt.model.robot import load_robot

from conftest import ROOT

ROBOTS = {
    # iCub's legs use JointModelRevoluteUnaligned on one side and aligned joints on the other
    # iCub's default posture has its soles 0.025 rad apart: a looser sole tolerance
    "icub_reduced": (RobotSettings(name="icub_reduced", hands=["l_hand", "r_hand"], soles=["l_sole", "r_sole"],
                                   sole_tolerance=0.03),
                     JointSettings(pairs=[["l_ankle_pitch", "r_ankle_pitch"], ["l_knee", "r_knee"],
                                          ["l_hip_pitch", "r_hip_pitch"], ["l_hip_roll", "r_hip_roll"]],
                                   single=["torso_yaw"])),
    "romeo": (RobotSettings(name="romeo", hands=["LHand", "RHand"], soles=["l_sole", "r_sole"]),
              JointSettings(pairs=[["LKneePitch", "RKneePitch"], ["LHand", "RHand"]])),
}


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_kinematics_match_pinocchio(name, rng):
    settings, joints = ROBOTS[name]
    settings.validate("robot")
    robot = load_robot(settings)
    coordination = build_coordination(robot, joints)
    frames = settings.hands + settings.soles
    kin = SymbolicKinematics(robot, coordination.joints, frames)
    data = robot.model.createData()
    for _ in range(20):
        qa = np.array([rng.uniform(max(j.lower, -2), min(j.upper, 2)) for j in coordination.joints])
        q = robot.full_configuration(coordination.joints, qa)
        com = pin.centerOfMass(robot.model, data, q)
        pin.framesForwardKinematics(robot.model, data, q)
        pos = np.column_stack([data.oMf[robot.frame_id(f)].translation for f in frames])
        np.testing.assert_allclose(kin.com_position(qa), com, atol=1e-10, rtol=0)
        np.testing.assert_allclose(kin.frame_position(qa), pos, atol=1e-10, rtol=0)


def test_icub_mirror_signs_from_unaligned_axes():
    """iCub's left leg pitch joints are RevoluteUnaligned, the right ones aligned."""
    settings, _ = ROBOTS["icub_reduced"]
    settings.validate("robot")
    robot = load_robot(settings)
    pairs = [["l_ankle_pitch", "r_ankle_pitch"], ["l_knee", "r_knee"], ["l_hip_pitch", "r_hip_pitch"]]
    c = build_coordination(robot, JointSettings(pairs=pairs))
    kin = SymbolicKinematics(robot, c.joints, settings.soles)
    assert np.all(c.matrix.sum(axis=1) == 1)  # pitch joints keep their sign
    wrong = c.matrix.copy()
    wrong[1::2] *= -1
    v = np.array([0.2, 0.5, -0.3])
    moved = {}
    for label, matrix in (("derived", c.matrix), ("flipped", wrong)):
        p = kin.frame_position(matrix @ v)
        # with the left sole anchored, a mirrored leg motion keeps the right sole in place
        # (up to iCub's own asymmetry: its half-sitting is not exactly mirror-symmetric)
        moved[label] = np.linalg.norm(p[:, 1] - kin.frame_position(matrix @ np.zeros(3))[:, 1])
    assert moved["derived"] < 0.01 and moved["flipped"] > 0.04, moved


def test_icub_asymmetric_shoulders_are_refused_with_the_axes():
    settings, _ = ROBOTS["icub_reduced"]
    settings.validate("robot")
    robot = load_robot(settings)
    with pytest.raises(stsopt.RobotError, match=r"\[l_shoulder_roll, r_shoulder_roll\] are not mirror twins"):
        build_coordination(robot, JointSettings(pairs=[["l_shoulder_roll", "r_shoulder_roll"]]))


def test_romeo_problem_file_solves_and_verifies():
    problem = stsopt.load_problem(ROOT / "problems" / "romeo_sts.toml").with_overrides(
        {"basis.n": 6, "sampling.force_samples": 11})
    nlp = stsopt.build(problem)
    solution = stsopt.solve(nlp)
    assert solution.success, solution.status
    assert stsopt.verify(stsopt.Manifold.from_solution(nlp, solution)).passed


def test_icub_artifact_reloads_with_its_sole_tolerance(tmp_path):
    """The artifact keeps robot.sole_tolerance: an iCub manifold (soles 0.025 rad apart) reloads."""
    from types import SimpleNamespace

    settings, joints = ROBOTS["icub_reduced"]
    problem = stsopt.load_problem("talos_sts").with_overrides({
        "robot.name": "icub_reduced", "robot.hands": settings.hands, "robot.soles": settings.soles,
        "robot.anchor_sole": settings.soles[0], "robot.sole_tolerance": 0.03, "robot.posture": {},
        "joints.pairs": joints.pairs, "joints.single": joints.single, "joints.highlight": "l_knee",
        "basis.n": 3, "variant": "functional"})
    nlp = stsopt.build(problem)
    fake = SimpleNamespace(weights=nlp.weights(nlp.x0), summary=lambda: {}, stats={})
    path = stsopt.Manifold.from_solution(nlp, fake).save(tmp_path / "icub.json")
    loaded = stsopt.load_manifold(path)
    q = loaded.configuration(0.5)  # needs the robot: fails with the default 1e-3 tolerance
    assert q.shape == (loaded.load_robot().model.nq,)
    assert loaded.load_robot().settings.sole_tolerance == 0.03
