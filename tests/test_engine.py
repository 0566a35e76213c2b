"""The second physics engine (issue 22): PyBullet against Pinocchio, MuJoCo and the static ZMP.

The PyBullet wheel is in the `[test]` extra; these tests skip only where it
cannot be installed (no wheel for the platform), and say so. PyBullet runs at
0.5 ms steps (explicit PD servos), about ten times slower than MuJoCo here, so
the rollouts are few and short.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np
import pytest

from stsopt.sim import SimSettings, frozen_default, rollout, run_grid
from stsopt.sim.human import SimulationError
from stsopt.sim.settings import ENGINES

PYBULLET = SimSettings(engine="pybullet", timestep=0.0005)
SHORT = dict(settle=0.0, pre_roll=2.0, approach=1.0)


@pytest.fixture(scope="module")
def pybullet():
    return pytest.importorskip("pybullet", reason="the pybullet wheel (stsopt[pybullet], part of [test]) "
                                                  "cannot be installed on this platform")


@pytest.fixture(scope="module")
def frozen(robust):
    return frozen_default(robust)


def test_engine_names_are_checked_and_listed():
    from stsopt.cli.simulate import ENGINE_HELP, ENGINE_TIMESTEPS, add_simulate_parser

    with pytest.raises(SimulationError, match=r"engine = 'ode': expected one of mujoco, pybullet"):
        SimSettings(engine="ode")
    assert list(ENGINE_HELP) == list(ENGINES) == list(ENGINE_TIMESTEPS)
    parser = argparse.ArgumentParser(prog="stsopt")
    sub = add_simulate_parser(parser.add_subparsers(dest="command"))
    text = sub.format_help()
    assert all(name in text for name in ENGINES)
    with pytest.raises(SystemExit) as exc:
        parser.parse_args(["simulate", "a.json", "--out", "x", "--engine", "ode"])
    assert exc.value.code == 2
    assert SimSettings(engine="pybullet").model_key() != SimSettings().model_key()


def test_bullet_model_matches_pinocchio(pybullet, robust):
    """Mass, CoM, hand frames, sole boxes and the configuration of the Bullet model against numeric Pinocchio."""
    import pinocchio as pin

    from stsopt.sim.bullet import bullet_model_for
    from stsopt.sim.engine import new_world

    sim = bullet_model_for(robust, PYBULLET)
    robot = robust.load_robot()
    assert sim.mass == pytest.approx(robot.mass, abs=1e-9)
    assert set(sim.locked) == {"gripper_left_joint", "gripper_right_joint"}  # I = 1.2e-3 kg m^2: see bullet.py
    world = new_world(sim, list(robust.joint_names))
    rng = np.random.default_rng(7)
    data = robot.model.createData()
    for _ in range(3):
        q = np.array(robot.q_default)
        for name in sim.joints:  # random angles inside the limits of the servoed joints
            iq = robot.model.joints[robot.joint_id(name)].idx_q
            lo, hi = robot.model.lowerPositionLimit[iq], robot.model.upperPositionLimit[iq]
            q[iq] = rng.uniform(max(lo, -1.0), min(hi, 1.0))
        q[0:3] = rng.uniform(-0.5, 0.5, 3)
        q[3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(*rng.uniform(-0.4, 0.4, 3))).coeffs()
        world.reset(q)
        np.testing.assert_allclose(world.configuration(), q, atol=1e-12)
        pin.framesForwardKinematics(robot.model, data, q)
        com = pin.centerOfMass(robot.model, data, q)
        np.testing.assert_allclose(world._com(), com, atol=1e-9)
        hands = np.array([data.oMf[robot.frame_id(h)].translation for h in robust.hand_frames])
        np.testing.assert_allclose(world.hand_positions(), hands, atol=1e-6)
        m = world.measure()
        half = sim.sole_half
        for k, fid in enumerate(robot.sole_frames):
            sole = data.oMf[fid]
            centre = sole.translation + sole.rotation @ np.array([0.0, 0.0, half[2]])
            np.testing.assert_allclose(m.soles_xy[k], centre[:2], atol=1e-6)
        assert m.base_z == pytest.approx(q[2], abs=1e-12)
        position, quaternion, velocity = world.base_state()
        np.testing.assert_allclose(position, q[0:3], atol=1e-12)
        np.testing.assert_allclose(np.abs(quaternion @ np.r_[q[6], q[3:6]]), 1.0, atol=1e-12)  # (w, x, y, z)
        np.testing.assert_allclose(velocity, 0.0, atol=1e-12)


def test_frozen_posture_at_rest_agrees_in_both_engines(pybullet, frozen):
    """Issue 22, must show 1: the frozen default posture at rest for 5 s: CoP within 2 mm, no drift."""
    cop = {}
    for engine, dt in (("mujoco", 0.002), ("pybullet", 0.0005)):
        r = rollout(frozen, 0.0, 2.5, SimSettings(engine=engine, timestep=dt, settle=0.0), record=True,
                    controller="paper")  # the servos alone
        assert r.success and not r.unstable, (engine, r.failure_reason)
        S = r.series
        keep = S["t"] >= 0.0
        cop[engine] = S["cop"][keep, 0]
        first, last = cop[engine][S["t"][keep] < 1.0], cop[engine][S["t"][keep] > 4.0]
        assert abs(last.mean() - first.mean()) < 1e-3, (engine, "CoP drift", last.mean() - first.mean())
        assert r.max_slip < 1e-3, (engine, "sole slip", r.max_slip)
    n = min(len(c) for c in cop.values())
    assert n >= 500
    difference = np.abs(cop["mujoco"][:n] - cop["pybullet"][:n])
    assert difference.max() < 0.002, f"CoP MuJoCo - PyBullet up to {difference.max() * 1e3:.2f} mm"


def test_bullet_cop_matches_static_zmp(pybullet, frozen):
    """The CoP from Bullet's contact forces against the static ZMP (Pinocchio CoM and hands) at a 50 N pull."""
    import pinocchio as pin

    from stsopt.model.zmp import zmp_simplified

    r = rollout(frozen, 50.0, 2.0, replace(PYBULLET, **SHORT), record=True)
    assert r.success, r.failure_reason
    S = r.series
    robot = frozen.load_robot()
    data = robot.model.createData()
    hands = [robot.frame_id(h) for h in frozen.hand_frames]
    errors = []
    for k in np.flatnonzero((S["t"] >= 1.0) & (S["t"] <= 3.0)):
        q = S["q"][k]
        com = pin.centerOfMass(robot.model, data, q)
        pin.framesForwardKinematics(robot.model, data, q)
        hand_z = np.mean([data.oMf[h].translation[2] for h in hands])
        errors.append(S["cop"][k, 0] - (zmp_simplified(com[0], hand_z, S["force"][k], robot.mass) - S["mid_x"][k]))
    errors = np.abs(errors)
    assert len(errors) > 150 and np.nanmax(S["force"]) > 49.0
    assert errors.max() < 0.005, f"CoP vs static ZMP: {errors.max() * 1e3:.2f} mm"  # as MuJoCo's test_sim check


def test_small_grid_in_pybullet_agrees_with_mujoco(pybullet, conditional):
    """Issue 22, must show 4: the 3 x 3 grid of `make run` in PyBullet; its verdicts are MuJoCo's."""
    peaks, rises = [100.0, 150.0, 200.0], [1.0, 2.5, 4.0]
    bullet = run_grid([conditional], peaks, rises, PYBULLET, jobs=1, progress=False)
    mujoco = run_grid([conditional], peaks, rises, SimSettings(), jobs=1, progress=False)
    label = conditional.variant
    assert not any(r.unstable for r in bullet.results[label])
    cells = [(r.peak, r.rise_time, r.success) for r in bullet.results[label]]
    assert cells == [(r.peak, r.rise_time, r.success) for r in mujoco.results[label]], (
        cells, [r.failure_reason for r in bullet.results[label]])


def test_pybullet_engine_refuses_what_it_does_not_model(pybullet, robust):
    from stsopt.sim.bullet import bullet_model_for

    with pytest.raises(SimulationError, match="mass_scale and com_shift"):
        bullet_model_for(robust, replace(PYBULLET, mass_scale=1.1))


def test_cli_refuses_mujoco_only_options_with_pybullet(tmp_path, small_artifact):
    from conftest import run_simulate_cli

    from stsopt.errors import StsoptError

    out = tmp_path / "out"
    for extra, message in ((["--ensemble", "quick"], "--ensemble runs in MuJoCo only"),
                           (["--integrator", "rk4"], "--integrator rk4: MuJoCo's integrator")):
        with pytest.raises(StsoptError, match=message):
            run_simulate_cli(["simulate", str(small_artifact), "--out", str(out), "--engine", "pybullet", *extra])
        assert not out.exists()
