"""An ankle stabilizer under a manifold controller: `stsopt simulate --controller stabilized`.

The manifold controller (`smoothed` by default, releasing the posture at 3 rad/s:
`stsopt.sim.controllers.STABILIZED_BASE`) chooses s from the measured force
and commands q(s) at its own rate (20 Hz). At `rate` (100 Hz) the
stabilizer offsets the two ankle pitch targets by the same angle d [rad], from
what a robot measures: its joint encoders and base state (the whole-body CoM,
nominal model, numeric Pinocchio), the centre of pressure of its soles and the
hand force.

- **DCM tracking.** xi = x + x' / omega (x: the real CoM relative to the soles'
  midpoint, x' a filtered difference, omega = sqrt(g / z_com)). The desired CoP
  is p_des = xi + k (xi - x_ref) + f_pred z_hand / (m g) + b, where x_ref is the CoM
  of the commanded posture q(s): the body is driven onto the manifold's CoM
  (the servos alone leave it 1-2 cm behind: they sag under gravity).
- **The force predicted.** The desired CoP's hand-force term uses the force
  predicted ahead, f_pred = f + lead_rise max(f', 0) + lead_fall min(f' +
  fall_deadband, 0), f' the measured force's difference low-passed at
  `rate_cutoff` [Hz] (0.1 s, 0.4 s, 200 N/s, 3 Hz): the DCM has to move
  before the force's moment arrives (a pull that rises in 0.5 s pins the CoP
  at the toe before the body has leaned back) or goes (a person who lets go
  in 0.2 s leaves the CoM behind the heel). The deadband keeps tremor out.
  The ankles' feedforward and the bias use the measured force.
- **CoP limit.** p_des is clamped to the sole less `heel_margin` at the back
  and `toe_margin` at the front [m]. A DCM that has sagged behind the heel
  limit takes the limit with it, down to `heel_floor` inside the heel: only a
  CoP behind the DCM brings it forward (a clamp in front of it pushed a robot
  on its heels over backwards, after a pull with the sensor 100 ms late). The
  heel sees transients (a person who
  lets go: the CoP overshoots towards the heel while the body comes forward),
  which the limit cuts; the toes see sustained loads (the hand force shifts
  the static ZMP forward for the whole pull), where a wide limit shrinks the
  CoPs the DCM can use and lets it diverge (measured: a 2 cm toe margin fell
  in 12 of 77 cells of com+2cm and 14 of mass-10, 0.5 cm in 0 and 3).
- **Weight.** m g in the hand force's shift f z_hand / (m g) is the soles'
  measured normal force (`Observation.normal_force`, their force sensors),
  low-passed at 0.5 Hz, not the model's: a robot 10 % lighter than its
  model is shifted 10 % further by the same pull (mass-10 fell in 3 cells at
  200 N with the model's weight, in none with the measured one).
- **Bias.** b low-passes (`bias_cutoff` Hz) the measured CoP minus the static
  ZMP of the model, p - (x + f z_hand / (m g)): a robot heavier or lighter, or
  with its CoM elsewhere, than its model.
- **Ankle law.** d integrates the CoP error, d += gain c (p - p_des), with c =
  m g / sum(kp) the ankle angle that moves the CoP by 1 m quasi-statically (kp:
  the ankle servos' stiffness), and a feedforward -feedforward c f z_hand / (m g)
  of the hand force's moment, so that the ankles carry it without first
  sagging under it.

The ankle pitch joints are found by name from the robot's tree (on each
sole's chain, the active joint nearest the sole whose axis is the y axis), and
the sign of d from Pinocchio (which way the CoM moves over the sole).

Measured (docs/simulation.md, "Reliability with a real sensor": the ablation
and the full ensemble).
"""

from __future__ import annotations

import math

import numpy as np

from stsopt.sim.control import Command, Controller, ManifoldController, Observation, low_pass_weight
from stsopt.sim.human import SimulationError

GRAVITY = 9.81


def ankle_pitch_joints(manifold, reference=None) -> list[tuple[int, str, float]]:
    """(index among the active joints, name, sign) of each sole's ankle pitch joint.

    On the chain from each sole frame to the root, the first active joint whose
    motion at the sole (Pinocchio frame Jacobian, world-aligned, at q(0)) is a
    rotation about y. `sign` is +1 when raising the joint moves the CoM forward
    over a fixed sole, -1 when backward.

    `reference`: the manifold's `PostureReference`, if the caller has one (else made here).

    Raises:
        SimulationError: a sole has no such joint among the manifold's active joints.
    """
    import pinocchio as pin

    from stsopt.sim.reference import PostureReference

    ref = reference or PostureReference(manifold)
    model, data = ref.robot.model, ref.robot.model.createData()
    q = ref.placed(np.asarray(manifold.active(0.0) if manifold.dims == 1 else manifold.active((0.0, 0.0))).ravel())
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    names = list(manifold.joint_names)
    found = []
    for frame in ref.robot.sole_frames:
        jacobian = pin.getFrameJacobian(model, data, frame, pin.LOCAL_WORLD_ALIGNED)
        j = model.frames[frame].parentJoint
        while j > 0:
            axis = jacobian[3:, model.joints[j].idx_v] if model.joints[j].nv == 1 else np.zeros(3)
            if model.names[j] in names and abs(axis[1]) > 0.9 * np.linalg.norm(axis) > 0:
                # the foot turns by axis_y about y (base fixed); with the foot fixed the body turns by -axis_y,
                # which moves a CoM above the ankle by -axis_y * height along x
                found.append((names.index(model.names[j]), model.names[j], -float(np.sign(axis[1]))))
                break
            j = model.parents[j]
        else:
            raise SimulationError(f"controller stabilized: sole frame {model.frames[frame].name!r} has no ankle pitch "
                                  f"joint (a joint about y) among the manifold's active joints")
    return found


class AnkleStabilizer(Controller):
    """A manifold controller (`base`) with the ankle stabilizer of the module docstring.

    Args:
        base: the `ManifoldController` that chooses s and q(s) (it runs every `rate / base.rate` ticks;
            its commands are ramped between its ticks).
        reference: the manifold's `stsopt.sim.reference.PostureReference` (the nominal robot, the
            placement of a command).
        ankles: `ankle_pitch_joints` of the manifold.
        ankle_kp: the ankle servos' stiffness [N m / rad], one per ankle.
        feet: (back, front) sole edges relative to the soles' midpoint [m].
        rate: the stabilizer's rate [Hz].
        k: DCM gain (p_des = xi + k (xi - x_ref) + ...) [-] (>= 0).
        gain: fraction of the CoP error corrected per tick, in (0, 1) (above about 0.7 it oscillates).
        heel_margin: CoP limit inside the back edge [m] (>= 0), while the DCM is in front of it.
        heel_floor: how far behind the heel limit a DCM behind it takes the limit: down to this inside the
            back edge [m] (>= 0; at most `heel_margin`).
        toe_margin: CoP limit inside the front edge [m] (>= 0).
        feedforward: fraction of the hand force's moment fed forward to the ankles, in [0, 1].
        bias_cutoff: cut-off of the CoP bias estimate [Hz] (> 0), or None (no bias).
        velocity_cutoff: cut-off of the CoM velocity's difference filter [Hz] (> 0).
        max_offset: largest |d| [rad] (> 0).
        measured_weight: the hand force's shift uses the soles' measured normal force (low-passed 0.5 Hz)
            instead of the model's weight (observations without it: the model's).
        lead_rise: how far ahead [s] the desired CoP predicts a rising force (>= 0).
        lead_fall: how far ahead [s] it predicts a falling force (>= 0).
        fall_deadband: falling rates up to this [N/s] are not predicted (>= 0); the `tremor` member's reach
            about 250 N/s through the rate filter (std 40-70 N/s), a person letting go of 100 N in 0.2 s 785 N/s.
        rate_cutoff: cut-off of the force rate's difference filter [Hz] (> 0).
    """

    def __init__(self, base: ManifoldController, reference, ankles, ankle_kp, feet, rate: float = 100.0,
                 k: float = 1.0, gain: float = 0.5, heel_margin: float = 0.02, toe_margin: float = 0.005,
                 feedforward: float = 1.0,
                 bias_cutoff: float | None = 0.3, velocity_cutoff: float = 20.0, max_offset: float = 0.05,
                 measured_weight: bool = True, lead_rise: float = 0.1, lead_fall: float = 0.4,
                 fall_deadband: float = 200.0, rate_cutoff: float = 3.0, heel_floor: float = 0.015):
        checks = (("rate", rate, rate > 0), ("k", k, k >= 0), ("gain", gain, 0 < gain < 1),
                  ("heel_margin", heel_margin, heel_margin >= 0), ("toe_margin", toe_margin, toe_margin >= 0),
                  ("feedforward", feedforward, 0 <= feedforward <= 1),
                  ("velocity_cutoff", velocity_cutoff, velocity_cutoff > 0), ("max_offset", max_offset, max_offset > 0),
                  ("bias_cutoff", bias_cutoff, bias_cutoff is None or bias_cutoff > 0),
                  ("lead_rise", lead_rise, lead_rise >= 0), ("lead_fall", lead_fall, lead_fall >= 0),
                  ("fall_deadband", fall_deadband, fall_deadband >= 0), ("rate_cutoff", rate_cutoff, rate_cutoff > 0),
                  ("heel_floor", heel_floor, heel_floor >= 0))
        for name, value, ok in checks:
            if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value) and ok):
                raise SimulationError(f"controller stabilized: {name} = {value!r} is out of range (see "
                                      f"stsopt.sim.stabilizer.AnkleStabilizer)")
        if not (len(feet) == 2 and feet[0] + heel_margin < feet[1] - toe_margin):
            raise SimulationError(f"controller stabilized: feet = {tuple(feet)!r} with margins {heel_margin} (heel) "
                                  f"and {toe_margin} (toe): expected (back, front) with back + heel_margin < "
                                  f"front - toe_margin [m]")
        kp = np.asarray(ankle_kp, dtype=float)
        if kp.shape != (len(ankles),) or not np.all(kp > 0):
            raise SimulationError(f"controller stabilized: ankle_kp = {ankle_kp!r}: expected one stiffness > 0 "
                                  f"[N m / rad] per ankle ({len(ankles)})")
        self.base, self.reference = base, reference
        robot = reference.robot
        self.model, self.data = robot.model, robot.model.createData()
        self.hands = list(reference.hands)
        self.index = [i for i, _, _ in ankles]
        self.sign = np.array([s for _, _, s in ankles])
        self.weight = robot.mass * GRAVITY
        self.per_metre = self.weight / float(kp.sum())  # ankle angle [rad] per metre of CoP
        self.low, self.high = feet[0] + heel_margin, feet[1] - toe_margin
        self.floor = min(feet[0] + heel_floor, self.low)  # the heel limit behind the DCM
        self.tick_rate = float(rate)
        self.period = 1.0 / self.tick_rate
        self.k, self.gain = float(k), float(gain)
        self.feedforward, self.max_offset = float(feedforward), float(max_offset)
        self.bias_cutoff = bias_cutoff
        self.measured_weight = bool(measured_weight)
        self.lead_rise, self.lead_fall, self.fall_deadband = float(lead_rise), float(lead_fall), float(fall_deadband)
        self._a_rate = low_pass_weight(rate_cutoff, self.period)
        self._a_weight = low_pass_weight(0.5, self.period)  # 0.5 Hz: the weight, not its dynamics
        self._a_bias = low_pass_weight(bias_cutoff, self.period) if bias_cutoff else 0.0
        self._a_velocity = low_pass_weight(velocity_cutoff, self.period)
        self.every = max(1, round(self.tick_rate / base.rate))
        self.reset()

    @classmethod
    def from_manifold(cls, manifold, base: ManifoldController, settings, **options) -> AnkleStabilizer:
        """The stabilizer of `manifold`'s robot under `base`, with the servo gains and soles `settings` simulate."""
        from stsopt.sim.adapt import fitted
        from stsopt.sim.mjcf import joint_classes

        from stsopt.sim.reference import PostureReference

        reference = PostureReference(manifold)
        robot = reference.robot
        ankles = ankle_pitch_joints(manifold, reference)
        full, sole = fitted(manifold, settings)
        classes = joint_classes(robot, manifold.hand_frames)
        gains = {c: kp for c, kp, _ in full.gains}
        gains_of = {n: gains[classes[n]] for _, n, _ in ankles}
        gains_of.update({n: kp for n, kp, _ in settings.gain_overrides if n in gains_of})
        return cls(base, reference, ankles, [gains_of[n] for _, n, _ in ankles],
                   (sole.back, sole.front), **options)

    @property
    def flags(self) -> dict[str, int]:
        return self.base.flags

    def reset(self) -> None:
        """Back to the base's first command, no offset, no estimates."""
        self.base.reset()
        self.ticks = 0
        self.offset = 0.0
        self.com_previous = None
        self.velocity = 0.0
        self.bias = None
        self.weight_measured = None
        self.force_previous, self.force_rate = None, 0.0  # [N], [N/s]
        self.cop_desired = math.nan  # the last p_des [m]
        self.q_from = self.q_to = self.base.last.q.copy()
        self.com_reference = self.reference.posture(self.q_to).com_x
        self.last = self.base.last

    # Models -----------------------------------------------------------------
    def _com(self, q: np.ndarray, mid) -> tuple[float, float, float]:
        """(CoM x relative to `mid`, CoM z, mean hand z) [m] of the configuration `q`."""
        import pinocchio as pin

        com = pin.centerOfMass(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        hand_z = float(np.mean([self.data.oMf[h].translation[2] for h in self.hands]))
        return float(com[0] - mid[0]), float(com[2]), hand_z

    # One tick ---------------------------------------------------------------
    def step(self, obs: Observation) -> Command:
        """Run the base at its ticks, ramp its command, and offset the ankles (the `Controller` protocol)."""
        if self.ticks % self.every == 0:
            self.q_from = self.q_to
            self.q_to = self.base.step(obs).q
            self.com_reference = self.reference.posture(self.q_to).com_x
        self.ticks += 1
        command = self.base.last
        w = min(1.0, ((self.ticks - 1) % self.every + 1) / self.every)
        q = self.q_from + w * (self.q_to - self.q_from)
        cop = float(obs.cop[0])
        force = float(obs.force) if math.isfinite(obs.force) else 0.0
        if self.force_previous is not None:
            self.force_rate += self._a_rate * ((force - self.force_previous) / self.period - self.force_rate)
        self.force_previous = force
        moment = 0.0
        if obs.configuration is not None and math.isfinite(cop):
            x, z, hand_z = self._com(obs.configuration, obs.soles_mid)
            normal = float(obs.normal_force)
            if self.measured_weight and math.isfinite(normal) and normal > 0.5 * self.weight:
                self.weight_measured = normal if self.weight_measured is None else \
                    self.weight_measured + self._a_weight * (normal - self.weight_measured)
            weight = self.weight_measured or self.weight
            moment = max(force, 0.0) * hand_z / weight  # the hand force's shift of the static ZMP [m]
            if self.com_previous is not None:
                self.velocity += self._a_velocity * ((x - self.com_previous) / self.period - self.velocity)
            self.com_previous = x
            dcm = x + self.velocity / math.sqrt(GRAVITY / z)
            predicted = (force + self.lead_rise * max(self.force_rate, 0.0)
                         + self.lead_fall * min(self.force_rate + self.fall_deadband, 0.0))
            desired = dcm + self.k * (dcm - self.com_reference) + max(predicted, 0.0) * hand_z / weight
            if self.bias_cutoff:
                error = cop - (x + moment)
                self.bias = error if self.bias is None else self.bias + self._a_bias * (error - self.bias)
                desired += self.bias
            low = max(self.floor, min(self.low, dcm))  # a DCM behind the heel limit takes the limit with it
            desired = self.cop_desired = min(max(desired, low), self.high)
            step = self.gain * self.per_metre * (cop - desired)
            self.offset = min(max(self.offset + step, -self.max_offset), self.max_offset)
        total = self.offset - self.feedforward * self.per_metre * moment
        for i, sign in zip(self.index, self.sign):
            q[i] += sign * total
        q = np.clip(q, self.base.lower, self.base.upper)
        self.last = Command(force=command.force, s=command.s, q=q, invalid_input=command.invalid_input,
                            saturated=command.saturated, invalid_posture=command.invalid_posture,
                            clipped=command.clipped, s_vertical=command.s_vertical)
        return self.last

