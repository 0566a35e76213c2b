"""The whole-body QP controllers `wbc` and `wbc+manifold` (`stsopt.sim.wbc`): the QP's task quantities against
numeric Pinocchio on the full model and finite differences, its CoM target law (eq. 1 with the measured
force), standing still without a force, a 3 x 3 grid through the command line, the hand drift against
Pinocchio, and bad settings."""

from __future__ import annotations

import csv
import math
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("pink", reason="the wbc extra (pip install 'stsopt[wbc]')")

import pinocchio as pin  # noqa: E402

from stsopt.model.zmp import zmp_full  # noqa: E402
from stsopt.sim import SimSettings, rollout  # noqa: E402
from stsopt.sim.control import Observation  # noqa: E402
from stsopt.sim.controllers import make_controller  # noqa: E402
from stsopt.sim.human import SimulationError  # noqa: E402
from stsopt.sim.settings import WbcSettings, parse_wbc  # noqa: E402
from stsopt.sim.wbc import WholeBodyModel  # noqa: E402

from conftest import run_simulate_cli  # noqa: E402


@pytest.fixture(scope="module")
def body(functional):
    return WholeBodyModel(functional)


def _random_reduced(body, rng):
    """A seeded random reduced configuration: active joints inside their limits, a random base pose."""
    q = body.q_default.copy()
    lo, hi = body.model.lowerPositionLimit[body.active_q], body.model.upperPositionLimit[body.active_q]
    q[body.active_q] = rng.uniform(lo, hi)
    q[:3] = rng.normal(0.0, 0.3, 3)
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    return q


def _full_velocity_columns(body):
    """Columns of the full model's velocity (free flyer, then the active joints) in the reduced order."""
    full = body.full_model
    cols = list(range(6))
    for j in range(1, body.model.njoints):
        if body.model.joints[j].nq == 1:
            cols.append(full.joints[full.getJointId(body.model.names[j])].idx_v)
    return cols


def test_the_qp_model_keeps_the_robot_and_its_default_posture(functional, body):
    full = body.full_model
    assert body.model.nv == 6 + len(functional.joint_names)
    assert sorted(body.model.names[j] for j in range(2, body.model.njoints)) == sorted(functional.joint_names)
    data = full.createData()
    assert body.mass == pytest.approx(sum(i.mass for i in full.inertias), rel=1e-12)
    com_full = pin.centerOfMass(full, data, body.full_default)
    com = pin.centerOfMass(body.model, body.model.createData(), body.q_default)
    np.testing.assert_allclose(com, com_full, atol=1e-12)
    np.testing.assert_allclose(body.full(body.q_default), body.full_default, atol=0)


def test_the_com_task_against_numeric_pinocchio_and_finite_differences(functional, body, rng):
    import pink
    from pink.tasks import ComTask

    full = body.full_model
    data_full = full.createData()
    cols = _full_velocity_columns(body)
    task = ComTask(cost=1.0)
    task.set_target(np.zeros(3))
    for _ in range(5):
        q = _random_reduced(body, rng)
        configuration = pink.Configuration(body.model, body.model.createData(), q)
        q_full = body.full(q)
        com_full = pin.centerOfMass(full, data_full, q_full)
        np.testing.assert_allclose(task.compute_error(configuration), com_full, atol=1e-10)  # target 0
        J_full = pin.jacobianCenterOfMass(full, data_full, q_full)
        J = task.compute_jacobian(configuration)
        np.testing.assert_allclose(J, J_full[:, cols], atol=1e-10)
        eps = 1e-7  # and against central differences along every tangent direction
        fd = np.empty_like(J)
        for k in range(body.model.nv):
            dv = np.zeros(body.model.nv)
            dv[k] = eps
            plus = pin.centerOfMass(full, data_full, body.full(pin.integrate(body.model, q, dv)))
            minus = pin.centerOfMass(full, data_full, body.full(pin.integrate(body.model, q, -dv)))
            fd[:, k] = (plus - minus) / (2 * eps)
        np.testing.assert_allclose(J, fd, atol=2 * math.sqrt(eps) * 1e-2)


def test_the_hand_and_sole_frames_against_numeric_pinocchio(functional, body, rng):
    import pink

    full = body.full_model
    data_full = full.createData()
    cols = _full_velocity_columns(body)
    for _ in range(5):
        q = _random_reduced(body, rng)
        configuration = pink.Configuration(body.model, body.model.createData(), q)
        q_full = body.full(q)
        pin.computeJointJacobians(full, data_full, q_full)
        pin.framesForwardKinematics(full, data_full, q_full)
        for name in (*body.hand_frames, *body.sole_frames):
            frame = full.getFrameId(name)
            placement = configuration.get_transform_frame_to_world(name)
            np.testing.assert_allclose(placement.homogeneous, data_full.oMf[frame].homogeneous, atol=1e-10)
            J_full = pin.getFrameJacobian(full, data_full, frame, pin.ReferenceFrame.LOCAL)
            np.testing.assert_allclose(configuration.get_frame_jacobian(name), J_full[:, cols], atol=1e-10)


def _controller(name, manifold, **wbc):
    settings = replace(SimSettings(), wbc=replace(WbcSettings(), **wbc))
    return make_controller(name, manifold, None, settings)


def test_the_com_target_puts_the_static_zmp_of_the_measured_force_at_the_support_centre(functional):
    """With the posture and hand tasks off, the QP's own configuration converges to a CoM whose static ZMP
    (eq. 1, the QP's CoM and hands from numeric Pinocchio on the full model) under the force is at 0."""
    ctrl = _controller("wbc", functional, posture_cost=1e-4, hand_cost=0.0, com_gain=0.2)
    body, force, vertical = ctrl.body, 120.0, -30.0
    for k in range(400):
        command = ctrl.step(replace(Observation.of_force(force, t=k / 100.0), force_vertical=vertical))
    assert ctrl.flags == {"invalid_input": 0, "saturated": 0, "invalid_posture": 0, "clipped": 0}
    full = body.full_model
    data = full.createData()
    q_full = body.full(ctrl.configuration.q)
    np.testing.assert_allclose(q_full[[full.joints[full.getJointId(n)].idx_q for n in functional.joint_names]],
                               command.q, atol=1e-12)
    com = pin.centerOfMass(full, data, q_full)
    pin.framesForwardKinematics(full, data, q_full)
    hands = np.mean([data.oMf[full.getFrameId(h)].translation for h in body.hand_frames], axis=0)
    zmp = zmp_full(com[0], hands[0], hands[2], force, vertical, body.mass)
    assert abs(zmp) < 2e-3, zmp
    assert com[0] < -0.05  # it leaned back to get there (the pull alone would put the ZMP 9 cm forward)
    for sole in body.sole_frames:  # the soles did not move
        start = pin.SE3ToXYZQUAT(ctrl.soles[body.sole_frames.index(sole)].transform_target_to_world)
        np.testing.assert_allclose(pin.SE3ToXYZQUAT(data.oMf[full.getFrameId(sole)]), start, atol=1e-6)


def test_the_hybrid_follows_the_manifold_at_rest_and_its_com_under_a_force(functional):
    from stsopt.sim.governor import pendulum_of

    ctrl = _controller("wbc+manifold", functional, hand_cost=0.0, com_gain=0.2, posture_gain=0.2)
    np.testing.assert_allclose(ctrl.last.q, functional.active(0.0), atol=1e-12)
    for k in range(400):
        ctrl.step(Observation.of_force(100.0, t=k / 100.0))
    com = pin.centerOfMass(ctrl.body.full_model, ctrl.body.full_model.createData(), ctrl.body.full(ctrl.configuration.q))
    assert com[0] == pytest.approx(pendulum_of(functional).at(0.5)[0], abs=2e-3)
    ctrl.reset()
    assert ctrl.step(Observation.of_force(math.nan)).invalid_input and ctrl.flags["invalid_input"] == 1
    assert ctrl.step(Observation.of_force(300.0)).saturated


@pytest.mark.parametrize("name", ["wbc", "wbc+manifold"])
def test_with_no_force_the_robot_stands_still(functional, name):
    """Zero force for 5 s: the CoP from the MuJoCo contact forces moves by less than 2 mm (a 10 s pre-roll: with
    the default 4 s the servos still settle from the approach to q(0) in the first second, by 4.7 mm with
    the paper's controller on the conditional manifold and 2.4 mm with wbc)."""
    result = rollout(functional, 0.0, 2.5, replace(SimSettings(), settle=0.0, pre_roll=10.0), controller=name, record=True)
    cop = result.series["cop"][result.series["t"] >= 0.0][:, 0]
    assert len(cop) >= 490 and result.success and not result.fell
    assert float(np.max(np.abs(cop - cop[0]))) < 2e-3, np.ptp(cop)
    assert result.max_hand_drift < 2e-3


def test_the_hand_drift_against_pinocchio_and_the_qp_rate(functional):
    """max_hand_drift is the largest distance of a hand frame from its position at the force onset: recomputed
    with numeric Pinocchio from the recorded MuJoCo states; the QP runs at its own 100 Hz."""
    from stsopt.sim.mjcf import sim_model_for

    settings = replace(SimSettings(), settle=0.5)
    ctrl = make_controller("wbc", functional, None, settings)
    result = rollout(functional, 150.0, 1.0, settings, controller=ctrl, record=True)
    sim = sim_model_for(functional, settings)
    full = ctrl.body.full_model
    data = full.createData()
    frames = [full.getFrameId(h) for h in functional.hand_frames]
    series = result.series
    end = result.fall_time if result.fell else math.inf
    hands = []
    for t, qpos in zip(series["t"], series["qpos"]):
        if 0.0 <= t <= end:
            pin.framesForwardKinematics(full, data, sim.q_pin(qpos))
            hands.append([data.oMf[f].translation.copy() for f in frames])
    hands = np.array(hands)
    drift = np.linalg.norm(hands - hands[0], axis=2).max()
    # the criterion measures the state each mj_step starts from, the recorder keeps qpos after it: one 2 ms
    # step apart, so they agree to the hands' motion in one step (about 1e-5 m here)
    assert result.max_hand_drift == pytest.approx(drift, abs=1e-4) and drift > 5e-3
    assert abs(ctrl.n_steps - (100.0 * result.sim_time + 1)) <= 1  # 100 Hz, not SimSettings.control_rate


def test_a_3x3_grid_runs_for_both_new_controllers(tmp_path, functional, capsys):
    path = tmp_path / "functional.json"
    functional.save(path)
    for name in ("wbc", "wbc+manifold"):
        out = tmp_path / name
        code = run_simulate_cli(["simulate", str(path), "--grid", "M=100:200:3,h=1:4:3", "--jobs", "2",
                                 "--no-frozen", "--controller", name, "--out", str(out)])
        assert code == 0
        rows = list(csv.DictReader((out / "results.csv").open()))
        assert len(rows) == 9
        assert all(float(r["control_ms_median"]) > 0 and float(r["control_ms_p99"]) >= float(r["control_ms_median"])
                   for r in rows)
        assert all(0.0 <= float(r["max_hand_drift_m"]) < 0.5 for r in rows)
        assert f"controller {name}" in (out / "summary.md").read_text()
        assert sum(r["fell"] == "false" for r in rows) >= 1  # not a harness that tips everything over


@pytest.mark.parametrize("argv, message", [
    (["--controller", "wbc", "--wbc", "com_gain=2"], "controller setting com_gain = 2.0: expected a finite number "
                                                     "in (0, 1]"),
    (["--controller", "wbc", "--wbc", "rate=0"], "controller setting rate = 0.0"),
    (["--controller", "wbc+manifold", "--wbc", "stiffness=3"], "--wbc 'stiffness=3': expected KEY=VALUE"),
    (["--controller", "wbc", "--wbc", "hand_cost=abc"], "hand_cost must be a number"),
    (["--controller", "wbc", "--wbc", "solver=nosuchqp"], "solver = 'nosuchqp': expected one of the installed"),
    (["--wbc", "rate=200"], "expected --controller wbc or wbc+manifold (not stabilized)"),
])
def test_bad_controller_settings_get_one_line_and_exit_2(tmp_path, small_artifact, argv, message, capsys):
    from stsopt.cli import main

    out = tmp_path / "out"
    code = main(["simulate", str(small_artifact), "--grid", "M=100,h=1", "--out", str(out), *argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert message in err, err
    lines = [line for line in err.strip().splitlines() if not line.startswith("[")]
    assert len(lines) == 1 and lines[0].startswith("stsopt: error: ") and "Traceback" not in err
    assert not out.exists()


def test_parse_wbc_replaces_only_the_fields_given():
    settings = parse_wbc(["rate=200,com_gain=0.025", "solver=daqp"])
    assert settings == replace(WbcSettings(), rate=200.0, com_gain=0.025)
    with pytest.raises(SimulationError, match="posture_gain = -1.0"):
        parse_wbc("posture_gain=-1")


def test_without_the_library_the_command_says_how_to_install_it(tmp_path, small_artifact, monkeypatch, capsys):
    import sys

    from stsopt.cli import main

    monkeypatch.setitem(sys.modules, "pink", None)  # `import pink` raises ImportError
    out = tmp_path / "out"
    code = main(["simulate", str(small_artifact), "--grid", "M=100,h=1", "--controller", "wbc", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "pip install 'stsopt[wbc]'" in err and "Traceback" not in err, err
    assert len([line for line in err.strip().splitlines() if not line.startswith("[")]) == 1 and not out.exists()
