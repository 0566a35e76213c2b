"""One rollout: the manifold controller in MuJoCo under the human force of one (M, h) cell.

`rollout` composes the parts, one physics step at a time, in the engine of
`SimSettings.engine` (a `stsopt.sim.engine.World`; MuJoCo by default):

- `Setpoints.step`: the controller at its rate (an `Observation`: measured
  force, CoP, base state, time -> `Command`) and the servo targets between its
  commands; the controller is any `stsopt.sim.control.Controller` (by name,
  factory or instance);
- `apply_hand_forces`: the human force at the hand frames;
- the optional per-step hook `hook(t, sim, data)` (e.g. a push, a recorder);
- `World.measure` (`stsopt.sim.measure.Measurement`): the state at each monitor tick;
- `stsopt.sim.verdict.Verdict`: the success criterion;
- `Recorder`: the time series (optional).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from stsopt.lru import LRUCache
from stsopt.manifold.manifold import Manifold
from stsopt.model.zmp import zmp_full
from stsopt.sim.control import (
    FLAG_KEYS,
    Command,
    Controller,
    Observation,
)
from stsopt.sim.controllers import DEFAULT_CONTROLLER, make_controller
from stsopt.sim.human import HumanForce
from stsopt.sim.engine import EngineModel, World, engine_model_for, new_world
from stsopt.sim.measure import Measurement
from stsopt.sim.reference import Posture, PostureReference
from stsopt.sim.settings import SimSettings
from stsopt.sim.verdict import Verdict


@dataclass
class RolloutResult:
    """Outcome of one rollout.

    Attributes:
        label: manifold label.
        peak: M, the peak of the human force [N].
        rise_time: h, its rise time [s].
        success: the success criterion held until the end.
        failure_time: time of the first violation after the force started [s] (NaN on success).
        failure_reason: which check failed first ('' on success).
        fell: checks 1-3 failed (base, pitch, soles) or contact was lost: the robot fell or
            is falling; the rollout stops then. A rollout that only touched the support edge
            (check 4) continues and may recover; it still is a failure.
        fall_time: time of the fall [s] (NaN if it did not fall).
        worst_cop_margin: smallest CoP margin inside the support polygon until the end or the fall [m].
        left_band: the CoP left the band [delta-, delta+] around the soles' midpoint.
        band_excess: largest distance of the CoP beyond the band [m].
        cop_range: (min, max) CoP x relative to the soles' midpoint [m].
        max_slip: largest horizontal displacement of a sole [m].
        max_base_error: largest |base height| deviation [m].
        max_pitch_error: largest |pitch| deviation [rad].
        max_hand_drift: largest distance of a hand frame from its position at the force onset (the
            person's grip), until the end or the fall [m].
        flags: controller flag counts (invalid_input, saturated, invalid_posture, clipped).
        sim_time: simulated time [s].
        wall_time: its cost [s] (not deterministic).
        series: time series at the monitor rate (see `rollout`), or None.
        unstable: the simulation was numerically unstable (a NaN or infinite state, or MuJoCo's
            instability warning, which resets the state): the rollout stopped there and is a failure
            whose verdict says nothing about the manifold (`failure_reason` says when).
        control_ms_median: median wall time of one controller step (`Controller.step`, timed with
            `time.perf_counter`) in this rollout [ms] (NaN if the controller never ran; not deterministic).
        control_ms_p99: its 99th percentile [ms].
    """

    label: str
    peak: float
    rise_time: float
    success: bool
    failure_time: float
    failure_reason: str
    fell: bool
    fall_time: float
    worst_cop_margin: float
    left_band: bool
    band_excess: float
    cop_range: tuple[float, float]
    max_slip: float
    max_base_error: float
    max_pitch_error: float
    max_hand_drift: float
    flags: dict
    sim_time: float
    wall_time: float
    series: dict | None = None
    unstable: bool = False
    control_ms_median: float = math.nan
    control_ms_p99: float = math.nan

    def row(self) -> dict:
        """The deterministic summary (no wall times, no series) as a flat dict."""
        d = asdict(self)
        for key in ("series", "wall_time", *TIMING_FIELDS):
            d.pop(key)
        flags = d.pop("flags")
        lo, hi = d.pop("cop_range")
        d.update(cop_min=lo, cop_max=hi, **{f"n_{k}": v for k, v in flags.items()})
        return d


#: the `RolloutResult` fields that are wall times of the controller (not deterministic)
TIMING_FIELDS = ("control_ms_median", "control_ms_p99")


def step_time_stats(seconds) -> tuple[float, float]:
    """(median, 99th percentile) [ms] of controller step times [s]; NaN, NaN for none."""
    if len(seconds) == 0:
        return math.nan, math.nan
    ms = 1e3 * np.asarray(seconds, dtype=float)
    return float(np.median(ms)), float(np.percentile(ms, 99.0))


#: settled states kept (the most recently used); an entry holds its model, so the model's id stays its own
_SETTLED = LRUCache(64)


def settled_state(sim: EngineModel, ref: PostureReference, q_active: np.ndarray,
                  settings: SimSettings) -> tuple[object, bool]:
    """The engine's state at the force onset (`World.save`): the robot standing still at q(0).

    Like the robot before the person pulls: it is placed on the floor at its
    default posture (the robot's own standing posture), stands for
    (pre_roll - approach) / 2 seconds, moves its active joints to q(0) along a
    smooth cosine step in `approach` seconds, and holds q(0) for the rest of
    the pre-roll, at zero force. (Dropping the robot straight into q(0) instead
    starts a servo-sag transient that alone can roll the feet onto an edge.)
    The state is the same for every cell of a manifold, so it is computed once
    per process and reused (deterministic; computed again in each worker process). Its last element tells whether the pre-roll diverged
    (`diverged`): the state is then not a standing robot.
    """
    # per process: another engine's saved state may live in this process's engine only (PyBullet's)
    key = (id(sim), os.getpid(), tuple(ref.manifold.joint_names), np.asarray(q_active, dtype=float).tobytes(), settings.pre_roll,
           settings.approach)

    def settle() -> tuple:
        world = new_world(sim, list(ref.manifold.joint_names))
        world.reset(ref.placed(ref.default[ref.iq]))
        start = np.array(ref.default[ref.iq])
        dt = world.timestep
        still = 0.5 * (settings.pre_roll - settings.approach)
        for k in range(round(settings.pre_roll / dt)):
            tau = (k * dt - still) / settings.approach if settings.approach > 0 else 1.0
            w = 0.5 - 0.5 * math.cos(math.pi * min(max(tau, 0.0), 1.0))
            world.set_targets(start + w * (q_active - start))
            world.step()
            if k % 10 == 0 and world.diverged(at_rest=True):
                break
        unstable = world.diverged(at_rest=True)
        return sim, world.save(), unstable

    return _SETTLED.get(key, settle)[1:]


class Setpoints:
    """The controller at its rate and the servo targets it sets between its commands.

    Attributes:
        command: the controller's latest `Command`.
        posture: the Pinocchio `Posture` of that command.
        measured: the force the controller last read [N].
        step_seconds: wall time of each `controller.step` call so far [s] (`time.perf_counter`).
    """

    def __init__(self, controller: Controller, sensor, ref: PostureReference, settings: SimSettings,
                 dt: float, sim: EngineModel | None = None):
        self.controller, self.sensor, self.ref, self.dt = controller, sensor, ref, dt
        self.mass = sim.mass if sim is not None else ref.robot.mass
        self.period = 1.0 / (getattr(controller, "tick_rate", None) or settings.control_rate)
        self.interpolate = settings.setpoint == "interpolate"
        self.command: Command = controller.last
        self.posture: Posture = ref.posture(self.command.q)
        self.measured = 0.0
        self.measured_vertical = 0.0
        self.next_control = 0.0
        self.tick = 0.0
        self.target_from = np.array(self.command.q)
        self.step_seconds: list[float] = []

    def observe(self, t: float, world: World, m: Measurement) -> Observation:
        """The controller's `Observation` at time `t` (CoP of the latest measurement `m`)."""
        ref, f, f_v = self.posture, self.measured, self.measured_vertical
        zmp = (zmp_full(ref.com_x, ref.hand_x, ref.hand_z, f, f_v, self.mass)
               if math.isfinite(f) and math.isfinite(f_v) else math.nan)
        position, quaternion, velocity = world.base_state()
        return Observation(t=t, force=f, cop=m.cop - m.mid, base_position=position,
                           base_quaternion=quaternion, base_velocity=velocity,
                           pitch=m.pitch, zmp_reference=zmp, force_vertical=f_v,
                           configuration=world.configuration(), soles_mid=np.asarray(m.mid, dtype=float)[:2],
                           normal_force=float(m.fz_total))

    def step(self, t: float, world: World, m: Measurement) -> None:
        """Run the controller if its period has come, and set the servo targets of this physics step.

        `m` is the latest measurement (its CoP goes into the controller's observation).
        """
        if t >= self.next_control - 1e-9:
            self.measured = self.sensor.read(t)
            self.measured_vertical = self.sensor.read_vertical(t)
            self.target_from = world.targets()
            observation = self.observe(t, world, m)
            start = time.perf_counter()
            self.command = self.controller.step(observation)
            self.step_seconds.append(time.perf_counter() - start)
            self.posture = self.ref.posture(self.command.q)
            self.tick = self.next_control
            self.next_control += self.period
        q = self.command.q
        if self.interpolate:
            w = min(1.0, (t - self.tick + self.dt) / self.period)
            world.set_targets(self.target_from + w * (q - self.target_from))
        else:
            world.set_targets(q)


def apply_hand_forces(world: World, human: HumanForce, t: float, n_hands: int) -> None:
    """Apply the human force at time `t` at the hand frames, shared equally by the `n_hands` hands."""
    fx_hand = human.horizontal(t) / n_hands
    if fx_hand == 0.0:
        world.set_hand_force(None)
        return
    world.set_hand_force(np.array([fx_hand, 0.0, human.vertical_ratio * fx_hand]))


class Recorder:
    """The time series of a rollout at the monitor rate (the keys are listed in `rollout`)."""

    SCALARS = ("t", "force", "force_vertical", "force_measured", "s", "s_vertical", "cop_margin", "zmp_static",
               "zmp_reference", "pitch", "pitch_ref", "base_z", "base_z_ref", "mid_x", "mid_y")

    def __init__(self, size: int, n_active: int, n_soles: int, nq: int, mass: float, n_qpos: int | None = None):
        self.mass = mass
        self.rec = {k: np.full(size, np.nan) for k in self.SCALARS}
        self.rec.update(q_cmd=np.full((size, n_active), np.nan), q_act=np.full((size, n_active), np.nan),
                        cop=np.full((size, 2), np.nan), fz_soles=np.full((size, n_soles), np.nan),
                        q=np.full((size, nq), np.nan))
        if n_qpos is not None:
            self.rec["qpos"] = np.full((size, n_qpos), np.nan)
        self.k = 0

    def add(self, t: float, f_total: np.ndarray, setpoints: Setpoints, m: Measurement, q_act: np.ndarray,
            q: np.ndarray, qpos: np.ndarray | None = None) -> None:
        """Record one monitor tick (`q`: the Pinocchio configuration; `qpos`: MuJoCo's, when recorded)."""
        rec, k, ref = self.rec, self.k, setpoints.posture
        mid_x = float(m.mid[0])
        rec["t"][k] = t
        rec["force"][k] = f_total[0]
        rec["force_vertical"][k] = f_total[2]
        rec["force_measured"][k] = setpoints.measured
        rec["s"][k] = setpoints.command.s
        rec["s_vertical"][k] = setpoints.command.s_vertical
        rec["q_cmd"][k] = setpoints.command.q
        rec["q_act"][k] = q_act
        rec["cop"][k] = m.cop - m.mid
        rec["cop_margin"][k] = m.cop_margin
        rec["zmp_static"][k] = zmp_full(m.com_x, m.hands[:, 0].mean(), m.hands[:, 2].mean(),
                                        f_total[0], f_total[2], self.mass) - mid_x
        rec["zmp_reference"][k] = zmp_full(ref.com_x, ref.hand_x, ref.hand_z, f_total[0], f_total[2], self.mass)
        rec["pitch"][k], rec["pitch_ref"][k] = m.pitch, ref.pitch
        rec["base_z"][k], rec["base_z_ref"][k] = m.base_z, ref.base_z
        rec["fz_soles"][k] = m.fz_soles
        rec["q"][k] = q
        if qpos is not None:
            rec["qpos"][k] = qpos
        rec["mid_x"][k] = mid_x
        rec["mid_y"][k] = float(m.mid[1])
        self.k += 1

    def series(self) -> dict:
        """The recorded arrays, cut to the ticks recorded."""
        return {key: value[:self.k] for key, value in self.rec.items()}


def rollout(manifold: Manifold, peak: float, rise_time: float, settings: SimSettings | None = None,
            posture: Callable | None = None, record: bool = True, label: str | None = None,
            sim: EngineModel | None = None, human: HumanForce | None = None, controller=DEFAULT_CONTROLLER,
            hook: Callable | None = None) -> RolloutResult:
    """Simulate the manifold controller under the human force of one (M, h) cell.

    Before t = 0 the robot stands at zero force for `settings.pre_roll`
    seconds and moves from its default posture to q(0) (noise-free; computed
    once per manifold, see `settled_state`). Then, from t = 0, the controller runs at
    `settings.control_rate`, the force f(t) = M sin(pi t / 2h) acts for 2h
    seconds, then `settings.settle` seconds at zero force.

    Args:
        manifold: the manifold (or `frozen_default(manifold)`).
        peak: M [N].
        rise_time: h [s].
        settings: simulation settings.
        posture: s -> active joint values for the controller (default `manifold.active`).
        record: keep the time series (`result.series`): `t` [s], `force` (applied
            total fx), `force_vertical` (applied total fz, up) and `force_measured` [N], `s`
            (and `s_vertical`: s_v on a 2-D manifold, NaN on a 1-D one), `q_cmd` and `q_act` (active
            joints) [rad], `cop` (x, y relative to the soles' midpoint) [m], `cop_margin` [m],
            `zmp_static` (stsopt's static ZMP of the simulated state) and `zmp_reference`
            (of the commanded posture) [m], `pitch` and `pitch_ref` [rad], `base_z` and
            `base_z_ref` [m], `fz_soles` [N], `q` (the Pinocchio configuration of the simulated robot),
            `qpos` (MuJoCo's, in the MuJoCo engine only) and the soles' midpoint `mid_x`, `mid_y` [m].
        label: name in the result (default: the manifold's variant).
        sim: a prebuilt model of `settings.engine` (default: `engine_model_for(manifold, settings)`).
        human: a custom force model (default: `settings.human(peak, rise_time)`).
        controller: a name in `stsopt.sim.controllers.CONTROLLERS` (default `DEFAULT_CONTROLLER`, `"stabilized"`), a
            factory `(manifold, posture, settings) -> Controller`, or a `Controller` (reset first).
        hook: called as `hook(t, sim, data)` at every physics step after the hand forces are set
            and before the step, with `data` the engine's own state (`World.native`; in MuJoCo the
            `MjData`: the hook may add forces to `data.qfrc_applied` or `data.xfrc_applied`, or
            record); None: no hook.
    """
    settings = settings or SimSettings()
    sim = sim or engine_model_for(manifold, settings)
    human = human or settings.human(peak, rise_time, n_hands=len(manifold.hand_frames))
    ref = PostureReference(manifold)
    controller = make_controller(controller, manifold, posture, settings)
    world = new_world(sim, list(manifold.joint_names))
    wall0 = time.perf_counter()
    dt = world.timestep
    setpoints = Setpoints(controller, human.sensor(), ref, settings, dt, sim)

    state, unstable = settled_state(sim, ref, setpoints.command.q, settings)
    in_pre_roll = unstable
    world.restore(state)
    m = world.measure()  # the controller's first observation (read only)
    verdict = Verdict(settings.criterion, manifold.band, m.soles_xy, hands_start=m.hands)
    n_hands = len(sim.hand_frames)
    native = world.native

    t_end = human.duration
    n_steps = round(t_end / dt)
    monitor_every = max(1, round(1.0 / (settings.monitor_rate * dt)))
    recorder = None
    if record:
        qpos = getattr(world, "qpos", None)
        recorder = Recorder(n_steps // monitor_every + 2, len(ref.iq), len(m.fz_soles), ref.robot.model.nq, sim.mass,
                            n_qpos=None if qpos is None else len(qpos))
    stop_at = -math.inf if unstable else math.inf
    unstable_at = 0.0 if unstable else math.nan
    k = 0
    for k in range(n_steps + 1):
        t = k * dt
        if t >= stop_at:
            break
        setpoints.step(t, world, m)
        apply_hand_forces(world, human, t, n_hands)
        if hook is not None:
            hook(t, sim, native)
        world.step()
        if k % monitor_every and not world.warned():
            continue
        if world.diverged():
            unstable, unstable_at = True, t
            break
        # quantities of the state the step started from (contacts, positions are consistent)
        m = world.measure()
        if recorder is not None:
            recorder.add(t, human.total(t), setpoints, m, world.active_positions(), world.configuration(),
                         getattr(world, "qpos", None))
        if t < 0.0 or verdict.fallen:
            continue
        # criterion, from the force onset until the robot has fallen
        if verdict.update(t, m, setpoints.posture):
            stop_at = t + settings.after_failure

    failure_time, failure_reason = verdict.failure_time, verdict.failure_reason
    if unstable:
        where = "in the pre-roll" if in_pre_roll else f"at t = {unstable_at:.3f} s"
        engine = settings.integrator if settings.engine == "mujoco" else settings.engine
        reason = f"numerically unstable simulation {where} (timestep {dt:g} s, {engine})"
        failure_reason = reason if verdict.success else f"{reason}; before: {failure_reason}"
        failure_time = unstable_at if verdict.success else failure_time
    control_median, control_p99 = step_time_stats(setpoints.step_seconds)
    return RolloutResult(
        label=label or manifold.variant, peak=float(peak), rise_time=float(rise_time),
        success=verdict.success and not unstable, failure_time=failure_time, failure_reason=failure_reason,
        fell=verdict.fallen,
        fall_time=verdict.fall_time, worst_cop_margin=float(verdict.worst_margin),
        left_band=bool(verdict.band_excess > 0.0), band_excess=float(max(verdict.band_excess, 0.0)),
        cop_range=(float(verdict.cop_min), float(verdict.cop_max)), max_slip=float(verdict.max_slip),
        max_base_error=float(verdict.max_base), max_pitch_error=float(verdict.max_pitch),
        max_hand_drift=float(verdict.max_hand_drift),
        flags={k: int(controller.flags.get(k, 0)) for k in FLAG_KEYS}, sim_time=float(min(k * dt, t_end)), wall_time=time.perf_counter() - wall0,
        series=recorder.series() if recorder is not None else None, unstable=bool(unstable),
        control_ms_median=control_median, control_ms_p99=control_p99)

