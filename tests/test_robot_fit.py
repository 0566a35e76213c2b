"""The simulation fitted to the robot: sole boxes from the problem or the foot collision geometry,
servo gains from the problem or scaled by mass and CoM height, and the refusals (stsopt.model.feet,
stsopt.sim.adapt, stsopt.sim.reference.check_flat_soles)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

import stsopt
from stsopt.model.feet import FOOTPRINT_LAYER, robot_feet, sole_footprint
from stsopt.model.robot import load_robot
from stsopt.problem import RobotSettings
from stsopt.sim import SimSettings, sim_model_for
from stsopt.sim.adapt import (
    REFERENCE_COM_HEIGHT,
    REFERENCE_MASS,
    com_height,
    scaled_gains,
    servo_gains,
)
from stsopt.sim.settings import DEFAULT_GAINS

from conftest import SMALL_FUNCTIONAL

TALOS_FEET = RobotSettings(name="talos", hands=["gripper_left_joint", "gripper_right_joint"],
                           soles=["left_sole_link", "right_sole_link"], anchor_sole="left_sole_link")


def _stl_vertices(path: Path) -> np.ndarray:
    """Vertices of a binary STL file, read with NumPy only (80-byte header, uint32 count, 50-byte facets)."""
    raw = path.read_bytes()
    count = int(np.frombuffer(raw, dtype="<u4", count=1, offset=80)[0])
    facets = np.frombuffer(raw, dtype=np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")]),
                           count=count, offset=84)
    return facets["v"].reshape(-1, 3).astype(float)


def _origin(element) -> pin.SE3:
    """The placement of a URDF `<origin xyz rpy>` (identity when absent)."""
    if element is None:
        return pin.SE3.Identity()
    xyz = [float(v) for v in element.get("xyz", "0 0 0").split()]
    rpy = [float(v) for v in element.get("rpy", "0 0 0").split()]
    return pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.array(xyz))


@pytest.mark.parametrize("side", ["left", "right"])
def test_talos_footprint_matches_its_stl_read_from_the_urdf(side):
    """The footprint from Pinocchio's collision model equals the one from the URDF and the STL file
    read without Pinocchio (the URDF's collision origin and scale, the sole's fixed joint)."""
    robot = load_robot(TALOS_FEET)
    urdf = ET.parse(robot.urdf_path).getroot()
    link = urdf.find(f"link[@name='leg_{side}_6_link']")
    collision = link.find("collision")
    mesh = collision.find("geometry/mesh")
    path = Path(mesh.get("filename").replace("package://example-robot-data/robots/", robot.package_root + "/"))
    scale = np.array([float(v) for v in mesh.get("scale", "1 1 1").split()])
    joint = urdf.find(f"joint[@name='leg_{side}_sole_fix_joint']")
    assert joint.find("parent").get("link") == link.get("name")
    in_sole = _origin(joint.find("origin")).actInv(_origin(collision.find("origin")))
    points = (_stl_vertices(path) * scale) @ in_sole.rotation.T + in_sole.translation
    low = points[points[:, 2] <= points[:, 2].min() + FOOTPRINT_LAYER]

    fp = sole_footprint(robot, robot.frame_id(f"{side}_sole_link"))
    np.testing.assert_allclose([fp.back, fp.front, fp.right, fp.left, fp.bottom],
                               [low[:, 0].min(), low[:, 0].max(), low[:, 1].min(), low[:, 1].max(),
                                points[:, 2].min()], atol=1e-6, rtol=0)  # the STL stores float32


def test_talos_geometry_is_close_to_its_explicit_box_which_is_kept():
    """Talos's collision footprint is within 1.1 cm of the 0.20 x 0.13 m boxes measured in MuJoCo, but not
    equal, so problems/talos_sts.toml sets them explicitly and they stay exactly as they were."""
    back, front, width = robot_feet(load_robot(TALOS_FEET))
    assert abs(back + 0.10) < 0.012 and abs(front - 0.10) < 0.012 and abs(width - 0.13) < 0.012
    assert (round(back, 3), round(front, 3)) != (-0.10, 0.10)
    zmp = stsopt.load_problem("talos_sts").zmp
    assert zmp.foot_edges == [-0.10, 0.10] and zmp.foot_width == 0.13


def test_talos_simulation_keeps_its_boxes_and_gains(small_artifact):
    manifold = stsopt.load_manifold(small_artifact)
    sim = sim_model_for(manifold, SimSettings())
    np.testing.assert_array_equal(sim.sole_half, 0.5 * np.asarray((0.20, 0.13, 0.01)))
    np.testing.assert_array_equal(sim.sole_centre, [0.0, 0.0, 0.005])
    assert sim.settings.gains == DEFAULT_GAINS
    assert scaled_gains(REFERENCE_MASS, REFERENCE_COM_HEIGHT) == DEFAULT_GAINS


def test_a_problem_without_feet_takes_them_from_the_geometry():
    """Romeo's problem gives no foot settings: the build fills them from the collision geometry."""
    problem = stsopt.load_problem("romeo_sts")
    assert problem.zmp.foot_edges == [] and problem.zmp.foot_width == 0.0
    nlp = stsopt.build(problem.with_overrides({"basis.n": 4, "variant": "functional"}))
    back, front, width = robot_feet(nlp.robot)
    assert nlp.problem.zmp.foot_edges == [round(back, 4), round(front, 4)]
    assert nlp.problem.zmp.foot_width == round(width, 4)
    # Romeo's feet reach further forward than back: x in [-0.074, 0.121] m, 0.125 m wide
    assert -0.08 < back < -0.07 and 0.11 < front < 0.13 and 0.12 < width < 0.13
    given = problem.with_overrides({"zmp.foot_edges": [-0.09, 0.11], "zmp.foot_width": 0.1, "basis.n": 4,
                                    "variant": "functional"})
    assert stsopt.build(given).problem.zmp.foot_edges == [-0.09, 0.11]


@pytest.fixture(scope="module")
def romeo_manifold():
    nlp = stsopt.build(stsopt.load_problem("romeo_sts").with_overrides(
        {**SMALL_FUNCTIONAL, "force.f_max": 40.0}))
    return stsopt.Manifold.from_solution(nlp, stsopt.solve(nlp))


def test_romeo_boxes_in_mujoco_sit_on_its_sole_frames(romeo_manifold):
    """The MuJoCo sole boxes have the artifact's size and x range, measured on the compiled model against
    Pinocchio's sole frames at the same configuration."""
    from stsopt.model.mujoco import import_mujoco
    from stsopt.sim.measure import sole_corners, sole_positions

    mujoco = import_mujoco()
    zmp = romeo_manifold.payload["problem"]["zmp"]
    sim = sim_model_for(romeo_manifold, SimSettings())
    data = mujoco.MjData(sim.model)
    q = romeo_manifold.configuration(0.3)
    data.qpos[:] = sim.qpos(q)
    mujoco.mj_forward(sim.model, data)
    robot = romeo_manifold.load_robot()
    pdata = robot.create_data()
    pin.framesForwardKinematics(robot.model, pdata, q)
    corners = sole_corners(sim, data)
    for k, fid in enumerate(robot.sole_frames):
        sole = pdata.oMf[fid]
        in_sole = (corners[k] - sole.translation) @ sole.rotation  # world -> sole frame
        np.testing.assert_allclose(sorted({round(v, 9) for v in in_sole[:, 0]}), zmp["foot_edges"], atol=1e-9)
        np.testing.assert_allclose(np.ptp(in_sole[:, 1]), zmp["foot_width"], atol=1e-9)
        np.testing.assert_allclose(in_sole[:, 2], 0.0, atol=1e-9)
        np.testing.assert_allclose(sole_positions(sim, data)[k], sole.translation[:2], atol=1e-9)


def test_gains_scale_with_mass_and_com_height():
    """kp by m z and kv by m z^1.5: the damping ratio kv / (2 sqrt(kp m z^2)) stays Talos's."""
    def ratio(kp, kv, m, z):
        return kv / (2.0 * math.sqrt(kp * m * z * z))

    for m, z in ((40.5, 0.70), (28.3, 0.48), (180.0, 1.1)):
        scaled = scaled_gains(m, z)
        for (c, kp, kv), (_, kp0, kv0) in zip(scaled, DEFAULT_GAINS):
            assert kp == pytest.approx(kp0 * m * z / (REFERENCE_MASS * REFERENCE_COM_HEIGHT), rel=5e-3), c
            assert ratio(kp, kv, m, z) == pytest.approx(ratio(kp0, kv0, REFERENCE_MASS, REFERENCE_COM_HEIGHT),
                                                        rel=5e-3), c
    assert scaled_gains(2 * REFERENCE_MASS, REFERENCE_COM_HEIGHT)[0] == ("leg", 10000.0, 200.0)


def test_gains_from_the_problem_the_robot_and_the_settings(romeo_manifold):
    robot = romeo_manifold.load_robot()
    scaled = dict((c, (kp, kv)) for c, kp, kv in scaled_gains(robot.mass, com_height(robot)))
    problem = {"sim": {"gains": {"leg": [900.0, 20.0]}}}
    gains = dict((c, (kp, kv)) for c, kp, kv in servo_gains(problem, robot, SimSettings(gains=(("arm", 50.0, 1.0),))))
    assert gains == {"leg": (900.0, 20.0), "torso": scaled["torso"], "arm": (50.0, 1.0), "other": scaled["other"]}
    assert servo_gains({}, robot, SimSettings()) == DEFAULT_GAINS  # an artifact from before the sim table
    # the compiled model's servos have them: kp in gainprm, -kv in biasprm
    sim = sim_model_for(romeo_manifold, SimSettings())
    knee = sim.actuator_of_joint["LKneePitch"]
    assert sim.model.actuator_gainprm[knee, 0] == scaled["leg"][0]
    assert -sim.model.actuator_biasprm[knee, 2] == scaled["leg"][1]
    # the CoM height above the anchor sole's plane at the default posture, whatever the root placement
    pdata = robot.create_data()
    com = pin.centerOfMass(robot.model, pdata, robot.q_default)
    pin.framesForwardKinematics(robot.model, pdata, robot.q_default)
    assert com_height(robot) == pytest.approx(pdata.oMf[robot.anchor_frame].actInv(com)[2], abs=1e-12)


@pytest.mark.parametrize("key, value, match", [
    ("sim.gains", {"knee": [1.0, 1.0]}, r"sim.gains.knee = \[1.0, 1.0\]: expected a joint class, one of"),
    ("sim.gains", {"leg": [0.0, 1.0]}, r"sim.gains.leg = \[0.0, 1.0\]: expected \[kp, kv\] with 0 < kp"),
    ("sim.gains", {"leg": [10.0]}, r"sim.gains.leg = \[10.0\]: expected \[kp, kv\]"),
    ("sim.gains", {"arm": [10.0, -1.0]}, r"sim.gains.arm = \[10.0, -1.0\]: expected \[kp, kv\]"),
    ("sim.gains", {"arm": "500/10"}, r"sim.gains.arm = '500/10': expected a list"),
    ("zmp.foot_width", -0.1, r"zmp.foot_width = -0.1: expected 0 \(from the robot's foot collision geometry\)"),
    ("zmp.foot_width", 2.0, r"zmp.foot_width = 2.0: expected 0"),
    ("zmp.foot_edges", [0.1], r"zmp.foot_edges = \[0.1\]: expected \[back, front\]"),
])
def test_bad_feet_and_gains_settings(key, value, match):
    with pytest.raises(stsopt.ProblemError, match=match):
        stsopt.load_problem("romeo_sts").with_overrides({key: value})


def test_bad_gains_setting_from_the_command_line_exits_2(capsys):
    from stsopt.cli.main import main

    assert main(["solve", "romeo_sts", "--set", "sim.gains.leg=[1, 2, 3]", "--out", "never.json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("stsopt: error: sim.gains.leg = [1.0, 2.0, 3.0]: expected [kp, kv]")


ICUB = {"robot.name": "icub_reduced", "robot.hands": ["l_hand", "r_hand"], "robot.soles": ["l_sole", "r_sole"],
        "robot.anchor_sole": "l_sole", "robot.posture": {}, "joints.single": [], "joints.highlight": "l_knee",
        "joints.pairs": [["l_ankle_pitch", "r_ankle_pitch"], ["l_knee", "r_knee"], ["l_hip_pitch", "r_hip_pitch"]],
        "basis.n": 3, "variant": "functional", "force.f_max": 40.0, "sim.gains": {}}


def test_icub_soles_are_refused_at_solve_time_with_the_tolerance_and_their_tilt(capsys, tmp_path):
    """iCub's default posture has its soles 0.0255 rad apart: one line naming both soles, the tilt [rad], the
    height [m] and the tolerance; exit 2 from the command line, RobotError (a StsoptError) from the API."""
    path = tmp_path / "icub.toml"
    path.write_text("""name = "icub"\n[robot]\nname = "icub_reduced"\nhands = ["l_hand", "r_hand"]\n"""
                    """soles = ["l_sole", "r_sole"]\n[joints]\npairs = [["l_knee", "r_knee"]]\n""")
    from stsopt.cli.main import main

    assert main(["solve", str(path), "--out", str(tmp_path / "icub.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert ("r_sole is not flat on the ground plane of l_sole (height -0.00020 m, tilt 0.0255 rad; "
            "robot.sole_tolerance = 0.001 m and rad)") in err, err
    with pytest.raises(stsopt.RobotError, match="r_sole is not flat"):
        stsopt.build(stsopt.load_problem(path))


def test_icub_sideways_feet_are_refused_when_the_geometry_sizes_them():
    """Pinocchio reads iCub's Collada feet (up_axis Y_UP) unrotated: the footprint comes out 0.06 m long and
    0.16 m wide; the build refuses it and asks for zmp.foot_edges and zmp.foot_width."""
    problem = stsopt.load_problem("talos_sts").with_overrides(
        {**ICUB, "robot.sole_tolerance": 0.03, "zmp.foot_edges": [], "zmp.foot_width": 0.0})
    with pytest.raises(stsopt.RobotError, match=r"l_sole of icub_reduced is wider \(0.156 m along y\) than long "
                                                r"\(0.061 m along x\).*set zmp.foot_edges = \[back, front\] and "
                                                r"zmp.foot_width"):
        stsopt.build(problem)


def test_icub_manifold_is_refused_before_any_rollout(tmp_path, capsys):
    """With a larger robot.sole_tolerance and explicit feet iCub solves; simulate refuses it before anything
    runs, naming the tilt at q(0) (exit 2, no output folder)."""
    from stsopt.sim.reference import check_flat_soles

    problem = stsopt.load_problem("talos_sts").with_overrides(
        {**ICUB, "robot.sole_tolerance": 0.03, "zmp.foot_edges": [-0.04, 0.08], "zmp.foot_width": 0.05})
    nlp = stsopt.build(problem)
    fake = SimpleNamespace(weights=nlp.weights(nlp.x0), summary=lambda: {}, stats={})
    path = stsopt.Manifold.from_solution(nlp, fake).save(tmp_path / "icub.json")
    manifold = stsopt.load_manifold(path)
    from stsopt.errors import SimulationError

    with pytest.raises(SimulationError, match=r"r_sole is tilted 0.0255 rad from the ground plane of l_sole "
                                                     r"and -0.00020 m off it \(the simulation needs both within "
                                                     r"0.001 rad and m"):
        check_flat_soles(manifold)
    from stsopt.cli.main import main

    assert main(["simulate", str(path), "--grid", "M=20,h=2", "--jobs", "1", "--out", str(tmp_path / "sim")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("stsopt: error: robot 'icub_reduced': at q(0) its soles are not flat and coplanar: "
                              "r_sole is tilted 0.0255 rad"), err[-1]
    assert not (tmp_path / "sim").exists()


def test_compare_draws_the_feet_the_build_filled_in(tmp_path):
    """`compare` of a problem without foot settings draws the foot edges of its artifacts (the input problem
    has `[]`)."""
    from stsopt.cli.main import main

    out = tmp_path / "cmp"
    assert main(["compare", "romeo_sts", "--variants", "functional", "--set", "basis.n=4", "--no-render",
                 "--out", str(out)]) == 0
    assert (out / "zmp_own_force.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
