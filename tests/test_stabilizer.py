"""The `stabilized` controller (`stsopt.sim.stabilizer`): its ankle joints and their sign against numeric
Pinocchio, its premise (an ankle offset moves the CoP) against MuJoCo's contact forces, its sag correction
in a rollout against `pin.centerOfMass` of the simulated robot, its ramp of the base's commands, and bad
settings."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from stsopt.sim.control import Command, Observation
from stsopt.sim.controllers import CONTROLLERS, make_controller
from stsopt.sim.governor import smoothed
from stsopt.sim.human import SimulationError
from stsopt.sim.reference import PostureReference
from stsopt.sim.rollout import rollout
from stsopt.sim.settings import SimSettings
from stsopt.sim.stabilizer import AnkleStabilizer, ankle_pitch_joints


def test_the_ankle_pitch_joints_and_their_sign_against_numeric_pinocchio(functional):
    ankles = ankle_pitch_joints(functional)
    assert sorted(name for _, name, _ in ankles) == ["leg_left_5_joint", "leg_right_5_joint"]
    ref = PostureReference(functional)
    model, data = ref.robot.model, ref.robot.model.createData()
    q0 = ref.placed(functional.active(0.0))
    for (index, name, sign), sole in zip(ankles, ref.robot.sole_frames):
        assert functional.joint_names[index] == name

        def com_over_sole(q):  # the CoM in the sole's frame: what a fixed foot sees
            com = pin.centerOfMass(model, data, q)
            pin.updateFramePlacements(model, data)
            return data.oMf[sole].actInv(com)

        q1 = q0.copy()
        q1[model.joints[model.getJointId(name)].idx_q] += 1e-4
        dx = (com_over_sole(q1)[0] - com_over_sole(q0)[0]) / 1e-4
        assert np.sign(dx) == sign
        assert 0.5 < abs(dx) < 1.2  # about the CoM's height above the ankle [m / rad]


class _Offset(AnkleStabilizer):
    """The stabilizer's ankle offset held at `value` from t = 0.3 s, without feedback."""

    value = 0.002

    def step(self, obs):
        command = super().step(obs)
        q = command.q.copy()
        if obs.t >= 0.3:
            for i, sign in zip(self.index, self.sign):
                q[i] += sign * self.value
        self.last = Command(force=command.force, s=command.s, q=q)
        return self.last


def test_an_ankle_offset_moves_the_cop_back_as_much_as_the_model_says(functional):
    """The premise of the ankle law against MuJoCo's contact forces: + sign d moves the CoP back by about
    d / per_metre before the body has moved."""
    made = {}

    def factory(manifold, posture, settings):
        made["c"] = _Offset.from_manifold(manifold, smoothed(manifold, posture, settings), settings, gain=1e-9,
                                          feedforward=0.0, bias_cutoff=None)
        return made["c"]

    result = rollout(functional, 1.0, 2.0, SimSettings(settle=0.0), controller=factory)
    t, cop = result.series["t"], result.series["cop"][:, 0]
    before = cop[np.searchsorted(t, 0.29)]
    after = cop[(t > 0.3) & (t < 0.36)].min()
    expected = _Offset.value / made["c"].per_metre
    assert 0.5 * expected < before - after < 2.0 * expected  # measured 3.0 cm for 2.3 cm modelled


def test_it_removes_the_servos_sag_at_rest(functional):
    """The real CoM (`pin.centerOfMass` of the simulated robot) at rest: at the force onset (the servos
    alone, since the pre-roll runs no controller) it sags more than 5 mm behind the commanded CoM; after a
    pull and 4 s at rest under the stabilizer it is on it (the posture comes back at 3 rad/s: 7 mm behind
    after 2 s, 1 mm after 4 s)."""
    ref = PostureReference(functional)
    result = rollout(functional, 100.0, 1.0, SimSettings(settle=4.0), controller="stabilized")
    series = result.series

    def gap(k):
        real = pin.centerOfMass(ref.robot.model, ref.data, series["q"][k])[0] - series["mid_x"][k]
        return real - ref.posture(functional.active(series["s"][k])).com_x  # q(s), without the ankle offset

    assert result.success
    assert gap(0) < -0.005
    assert abs(gap(-1)) < 0.004
    assert math.isfinite(result.control_ms_median)


def test_it_ramps_the_base_commands_and_holds_still_without_encoders(functional):
    settings = SimSettings()
    stabilizer = make_controller("stabilized", functional, None, settings)
    base = smoothed(functional, None, settings)
    assert stabilizer.tick_rate == 100.0 and stabilizer.every == 5
    previous = base.last.q
    for k in range(40):  # force-only observations: no configuration, no CoP, so no feedback
        obs = Observation.of_force(0.0 if k < 10 else 80.0, t=k / 100.0)
        command = stabilizer.step(obs)
        if k % 5 == 0:
            previous, target = base.last.q, base.step(obs).q
        w = (k % 5 + 1) / 5
        expected = previous + w * (target - previous)
        # no configuration: no feedback and no feedforward, so the command is the ramp itself
        np.testing.assert_allclose(command.q, np.clip(expected, base.lower, base.upper), atol=1e-12)
        assert stabilizer.offset == 0.0
    assert command.s == base.last.s > 0


@pytest.mark.parametrize("options, message", [({"gain": 1.0}, "gain = 1.0"), ({"k": -1.0}, "k = -1.0"),
                                              ({"heel_margin": math.nan}, "heel_margin = nan"),
                                              ({"toe_margin": 0.15, "heel_margin": 0.1}, "feet"),
                                              ({"bias_cutoff": 0.0}, "bias_cutoff = 0.0"),
                                              ({"feedforward": 2.0}, "feedforward = 2.0"),
                                              ({"lead_fall": -0.1}, "lead_fall = -0.1"),
                                              ({"rate_cutoff": 0.0}, "rate_cutoff = 0.0")])
def test_bad_settings_are_refused(functional, options, message):
    settings = SimSettings()
    with pytest.raises(SimulationError, match=message):
        AnkleStabilizer.from_manifold(functional, smoothed(functional, None, settings), settings, **options)


def test_it_is_registered_and_the_default():
    from stsopt.cli import simulate
    from stsopt.sim import controllers

    assert "stabilized" in CONTROLLERS and "stabilized" in simulate.CONTROLLER_HELP
    assert simulate.DEFAULT_CONTROLLER == controllers.DEFAULT_CONTROLLER == "stabilized"


def test_its_base_releases_the_posture_at_omega_down(functional):
    stabilizer = make_controller("stabilized", functional, None, SimSettings())
    assert not stabilizer.base.direct_down and stabilizer.base.omega_down == 3.0 < stabilizer.base.omega


def _standing(q, t: float, force: float, normal_force: float, soles_mid=(0.0, 0.0)) -> Observation:
    """What the robot measures standing still at the Pinocchio configuration q: the CoP at the soles'
    midpoint, no base motion, the hand force [N] and the soles' normal force [N]."""
    return Observation(t=t, force=force, cop=np.zeros(2), base_position=q[:3], base_quaternion=q[3:7],
                       base_velocity=np.zeros(6), pitch=0.0, zmp_reference=0.0, configuration=q,
                       soles_mid=np.asarray(soles_mid, dtype=float), normal_force=normal_force)


def test_the_weight_is_the_measured_normal_force(functional):
    """With `measured_weight` the hand force's shift uses the soles' normal force, low-passed (a robot
    lighter than its model); without a normal force, the model's weight."""
    settings = SimSettings()
    ref = PostureReference(functional)
    q = ref.placed(functional.active(0.0))
    stabilizer = make_controller("stabilized", functional, None, settings)
    nominal = stabilizer.weight
    obs = Observation.of_force(0.0)
    for k in range(300):  # 3 s at 100 Hz of a robot 10 % lighter
        obs = _standing(q, k / 100.0, 0.0, 0.9 * nominal)
        stabilizer.step(obs)
    assert stabilizer.weight_measured == pytest.approx(0.9 * nominal, rel=1e-3)
    stabilizer.reset()
    stabilizer.step(Observation.of_force(10.0))  # no normal force: nothing measured
    assert stabilizer.weight_measured is None


def _hand_height(manifold, q):
    """Mean height of the hand frames at the Pinocchio configuration q [m] (numeric Pinocchio)."""
    robot = PostureReference(manifold).robot
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return float(np.mean([data.oMf[robot.model.getFrameId(h)].translation[2] for h in manifold.hand_frames]))


def test_the_desired_cop_predicts_the_force_ahead(functional):
    """On a force ramp of +-100 N/s the desired CoP is ahead of one without the prediction by lead_rise x
    100 N/s x z_hand / (m g) while the force rises (z_hand from numeric Pinocchio); while it falls, by
    -lead_fall x (100 N/s - fall_deadband), nothing within the deadband. The force rate estimate is the
    ramp's slope."""
    settings = SimSettings()
    ref = PostureReference(functional)
    q = ref.placed(functional.active(0.0))
    made = [AnkleStabilizer.from_manifold(functional, smoothed(functional, None, settings), settings, **options)
            for options in ({}, {"lead_rise": 0.0, "lead_fall": 0.0}, {"fall_deadband": 40.0})]
    lead, plain, narrow = made
    assert (lead.lead_rise, lead.lead_fall, lead.fall_deadband) == (0.1, 0.4, 200.0)
    weight = lead.weight
    shift = _hand_height(functional, q) / weight  # metres of CoP per newton
    for k in range(120):  # 0.6 s up from 30 N, 0.6 s down
        t = k / 100.0
        force = 30.0 + 100.0 * t if t <= 0.6 else 90.0 - 100.0 * (t - 0.6)
        obs = _standing(q, t, force, weight)
        for controller in made:
            controller.step(obs)
        if k in (59, 119):  # the ends of the ramps (the 3 Hz rate filter has settled)
            rising = k == 59
            assert lead.force_rate == pytest.approx(100.0 if rising else -100.0, rel=1e-3)
            assert all(c.low < c.cop_desired < c.high for c in made)
            if rising:
                for c in (lead, narrow):
                    assert c.cop_desired - plain.cop_desired == pytest.approx(0.1 * 100.0 * shift, rel=1e-3)
            else:
                assert lead.cop_desired == pytest.approx(plain.cop_desired, abs=1e-12)
                assert narrow.cop_desired - plain.cop_desired == pytest.approx(-0.4 * 60.0 * shift, rel=1e-3)


def test_the_prediction_keeps_a_half_second_pull_off_the_toes(conditional):
    """A 200 N pull that rises in 0.5 s (the `jerky` member, 1 ms steps): without the prediction the CoP
    reaches the toe edge (the body leans back too late); with it the rollout succeeds."""
    from stsopt.sim.ensemble import MEMBERS

    settings = MEMBERS["jerky"].settings(SimSettings())

    def factory(**options):
        return lambda m, p, s: AnkleStabilizer.from_manifold(m, smoothed(m, p, s), s, **options)

    plain = rollout(conditional, 200.0, 1.0, settings, controller=factory(lead_rise=0.0, lead_fall=0.0),
                    record=False)
    assert not plain.success and "support edge" in plain.failure_reason and plain.failure_time < 0.5
    assert plain.worst_cop_margin < 0.001
    predicted = rollout(conditional, 200.0, 1.0, settings, controller=factory(), record=False)
    assert predicted.success and not predicted.fell


def test_a_dcm_behind_the_heel_limit_takes_the_limit_with_it(functional):
    """The CoP limit at the heel is `heel_margin` inside the back edge while the DCM (here the CoM, at rest)
    is in front of it; a DCM behind it takes it along, down to `heel_floor` inside the edge."""
    settings = SimSettings()
    ref = PostureReference(functional)
    q = ref.placed(functional.active(0.0))
    com_x = pin.centerOfMass(ref.robot.model, ref.data, q)[0]

    def desired_with_com_at(x):  # the soles' midpoint placed so that the CoM is x in front of it
        stabilizer = AnkleStabilizer.from_manifold(functional, smoothed(functional, None, settings), settings,
                                                   bias_cutoff=None)
        obs = _standing(q, 0.0, 0.0, stabilizer.weight, soles_mid=(com_x - x, 0.0))
        stabilizer.step(obs)
        return stabilizer, stabilizer.cop_desired

    stabilizer, in_front = desired_with_com_at(-0.075)  # the reference (-0.05 m) pulls p_des to the limit
    back = stabilizer.low - 0.02
    assert in_front == pytest.approx(back + 0.02)
    assert back == pytest.approx(-0.10)  # the problem's foot edges
    _, behind = desired_with_com_at(-0.083)
    assert behind == pytest.approx(-0.083)  # the limit at the DCM
    _, far_behind = desired_with_com_at(-0.095)
    assert far_behind == pytest.approx(back + 0.015)  # no further back than heel_floor
