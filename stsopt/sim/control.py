"""Online controllers: what the robot reads each control tick -> manifold position s -> joint command.

The protocol (`Controller`): at every control tick the rollout hands the
controller an `Observation` (time, measured hand force, CoP, base state, the
static ZMP predicted for the current command) and sends the `Command` it
returns (s and the active joint values q) to the servos. Shipped (`stsopt.sim.controllers.CONTROLLERS`,
`stsopt simulate --controller NAME`):

- `paper`: `ManifoldController`, s = f / f_max (the paper's controller);
- `filtered`: the same with a first-order low-pass on s (1 Hz unless
  `SimSettings.cutoff` says otherwise);
- `cop`: `CopFeedbackController`, s = f / f_max + k (CoP - predicted ZMP), k = -1 /m,
  a CoP/ZMP feedback on s (the paper's future work).

A controller that commands s subclasses `ManifoldController` and overrides
`target(obs)`; one that commands joints implements `step(obs)` and returns a
`Command` with its own q. `stsopt.sim.controllers.make_controller` turns a name, a factory
`factory(manifold, posture, settings) -> Controller` or an instance into a
controller for one rollout.

`ManifoldController`: at a fixed rate (the paper: 20 Hz) the controller reads the measured total
horizontal hand force f [N], maps it to s = f / f_max and commands the active
joints q(s). Optional smoothing of s: a first-order low-pass filter (cut-off
[Hz]) and a rate limit [1/s], applied in that order.

It is safe on bad input:

- NaN or infinite force: the last valid command is held and
  `Command.invalid_input` is raised;
- negative force (the person pushes): s = 0;
- force above f_max: s saturates at 1 and `Command.saturated` is raised;
- the posture function returns a wrong-length or non-finite vector, or raises
  a `ValueError`/`ArithmeticError`/`StsoptError` (an exported C function
  reports a bad status that way): the last valid command is held and
  `Command.invalid_posture` is raised.

Every command is finite and within the joint limits (it is clipped to them;
`Command.clipped` says so). The posture function is any callable
`s -> active joint values` (a CasADi `Function` from the export, a compiled
C function, or `stsopt.Manifold.active`, the default).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from stsopt.errors import StsoptError
from stsopt.sim.human import SimulationError

#: controller flags counted per rollout (the n_* columns of results.csv)
FLAG_KEYS = ("invalid_input", "saturated", "invalid_posture", "clipped")


@dataclass(frozen=True)
class Observation:
    """What a controller reads at one control tick.

    Attributes:
        t: time since the force onset [s].
        force: measured total horizontal hand force [N] (noise and latency of the sensor included).
        cop: centre of pressure (x, y) relative to the soles' midpoint [m], from the contact forces of
            the latest monitor tick (at most one monitor period old); NaNs without contact.
        base_position: world position of the floating base [m].
        base_quaternion: its orientation (w, x, y, z).
        base_velocity: its linear and angular velocity (6) [m/s, rad/s] (MuJoCo free-joint `qvel`).
        pitch: base pitch [rad].
        zmp_reference: static ZMP of the current command under the measured force, relative to the
            soles' midpoint [m] (`stsopt.model.zmp.zmp_full`, the optimiser's model).
        force_vertical: measured total vertical hand force [N] (positive up); a 2-D manifold's
            controller reads it (s_v), a 1-D one ignores it.
        configuration: the robot's Pinocchio configuration from its joint encoders and base state
            (`World.configuration`), or None (a force-only observation).
        soles_mid: world (x, y) of the soles' midpoint [m], which `cop` is relative to.
        normal_force: total vertical contact force of the soles [N] (their force sensors), NaN without contact.
    """

    t: float
    force: float
    cop: np.ndarray
    base_position: np.ndarray
    base_quaternion: np.ndarray
    base_velocity: np.ndarray
    pitch: float
    zmp_reference: float
    force_vertical: float = 0.0
    configuration: np.ndarray | None = None
    soles_mid: np.ndarray = field(default_factory=lambda: np.zeros(2))
    normal_force: float = math.nan

    @classmethod
    def of_force(cls, force: float, t: float = 0.0, vertical: float = 0.0) -> Observation:
        """An observation with only a force (the rest NaN or zero): for tests and force-only controllers."""
        nan2 = np.full(2, np.nan)
        return cls(t=t, force=force, cop=nan2, base_position=np.zeros(3), base_quaternion=np.array([1.0, 0, 0, 0]),
                   base_velocity=np.zeros(6), pitch=0.0, zmp_reference=math.nan, force_vertical=vertical)


@dataclass(frozen=True)
class Command:
    """One controller output.

    Attributes:
        force: the force the controller read [N] (may be NaN or infinite).
        s: manifold position actually commanded, in [0, 1].
        q: active joint command [rad or m], finite, within the joint limits.
        invalid_input: the force was NaN or infinite (the previous command is held).
        saturated: the force exceeded f_max (s saturated at 1).
        invalid_posture: the posture function returned a bad vector (command held).
        clipped: the posture was outside the joint limits and was clipped to them.
        s_vertical: s_v commanded on a 2-D manifold, in [0, 1] (NaN on a 1-D one).
    """

    force: float
    s: float
    q: np.ndarray
    invalid_input: bool = False
    saturated: bool = False
    invalid_posture: bool = False
    clipped: bool = False
    s_vertical: float = math.nan


def low_pass_weight(cutoff: float, period: float) -> float:
    """Weight a of the first-order low-pass y += a (x - y) with cut-off `cutoff` [Hz] sampled every `period` [s]."""
    return 1.0 - math.exp(-2.0 * math.pi * cutoff * period)


def _as_vector(value) -> np.ndarray:
    """Posture output (NumPy, list, CasADi DM) as a flat float vector."""
    try:
        return np.asarray(value, dtype=float).ravel()
    except (TypeError, ValueError):
        try:
            return np.asarray(value.full(), dtype=float).ravel()  # casadi.DM
        except AttributeError:
            return np.full(1, np.nan)


class Controller:
    """The controller protocol: one `step` per control tick.

    Attributes a rollout uses: `last` (the current `Command`, the one before
    the first tick included), `flags` (counts of `FLAG_KEYS`; missing keys
    count 0), `reset()` (called once before the first tick) and `tick_rate`
    (the rate [Hz] the rollout calls `step` at; None, the default: `SimSettings.control_rate`).
    """

    last: Command
    tick_rate: float | None = None

    def reset(self) -> None:
        """Back to the state before the first tick."""

    def step(self, obs: Observation) -> Command:
        """Read one observation and return the command to send."""
        raise NotImplementedError

    @property
    def flags(self) -> dict[str, int]:
        return {}


class ManifoldController(Controller):
    """Force-to-posture controller on a manifold (the paper's: s = f / f_max).

    On a 2-D manifold (`vertical_range` given) it also reads the vertical
    force: s_v = (f_v - fv_min) / (fv_max - fv_min), clamped to [0, 1] (a
    vertical force outside the range counts as saturated), smoothed like s,
    and the posture function gets the pair (s, s_v).

    Args:
        posture: callable s -> active joint values (length d); (s_h, s_v) -> values on a 2-D manifold.
        f_max: force at s = 1 [N] (> 0).
        lower: joint limits of the active joints (length d) [rad or m].
        upper: joint limits of the active joints (length d) [rad or m].
        rate: control rate [Hz] (paper: 20).
        cutoff: low-pass cut-off frequency of s [Hz], or None (no filter).
        max_rate: largest |ds/dt| [1/s], or None (no rate limit).
        fallback: command used before any valid posture exists (default: the
            posture at s = 0 if valid, else the middle of the limits).
        joint_names: names of the active joints (for reports).
        vertical_range: (fv_min, fv_max) [N] of a 2-D manifold; None for a 1-D one.
    """

    def __init__(self, posture: Callable, f_max: float, lower, upper, rate: float = 20.0,
                 cutoff: float | None = None, max_rate: float | None = None, fallback=None,
                 joint_names: list[str] | None = None, vertical_range: tuple[float, float] | None = None):
        if not (isinstance(f_max, (int, float)) and math.isfinite(f_max) and f_max > 0):
            raise SimulationError(f"f_max = {f_max!r}: expected a finite force > 0 [N]")
        if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
            raise SimulationError(f"control rate = {rate!r}: expected a finite rate > 0 [Hz]")
        if cutoff is not None and not (math.isfinite(cutoff) and cutoff > 0):
            raise SimulationError(f"low-pass cutoff = {cutoff!r}: expected a finite frequency > 0 [Hz] or None")
        if max_rate is not None and not (math.isfinite(max_rate) and max_rate > 0):
            raise SimulationError(f"rate limit = {max_rate!r}: expected a finite |ds/dt| > 0 [1/s] or None")
        self.lower = np.asarray(lower, dtype=float).ravel()
        self.upper = np.asarray(upper, dtype=float).ravel()
        if self.lower.shape != self.upper.shape or self.lower.size == 0:
            raise SimulationError(f"joint limits: lower has {self.lower.size} values, upper {self.upper.size}; "
                                  f"expected the same non-zero number")
        if not (np.all(np.isfinite(self.lower)) and np.all(np.isfinite(self.upper))
                and np.all(self.lower <= self.upper)):
            raise SimulationError("joint limits: expected finite values with lower <= upper for every joint")
        if vertical_range is not None and not (len(vertical_range) == 2 and all(map(math.isfinite, vertical_range))
                                               and vertical_range[0] < vertical_range[1]):
            raise SimulationError(f"vertical_range = {vertical_range!r}: expected (fv_min, fv_max) with "
                                  f"fv_min < fv_max [N] or None")
        self.vertical_range = None if vertical_range is None else (float(vertical_range[0]), float(vertical_range[1]))
        self.posture = posture
        self.f_max = float(f_max)
        self.rate = float(rate)
        self.period = 1.0 / self.rate
        self.cutoff = cutoff
        self.max_rate = max_rate
        self.joint_names = list(joint_names) if joint_names is not None else None
        self._alpha = low_pass_weight(cutoff, self.period) if cutoff else 1.0
        self._fallback = None if fallback is None else np.clip(_as_vector(fallback), self.lower, self.upper)
        self.reset()

    @classmethod
    def from_manifold(cls, manifold, posture: Callable | None = None, **options) -> ManifoldController:
        """Controller of a `Manifold` (limits from its robot model).

        Args:
            manifold: the manifold (f_max, joint names, robot).
            posture: s -> active joint values; default `manifold.active`.
            **options: `rate`, `cutoff`, `max_rate` (see the class).
        """
        robot = manifold.load_robot()
        iq = [robot.model.joints[robot.joint_id(n)].idx_q for n in manifold.joint_names]
        lower = robot.model.lowerPositionLimit[iq]
        upper = robot.model.upperPositionLimit[iq]
        fallback = np.asarray(manifold.default_posture, dtype=float)[iq]
        return cls(posture or manifold.active, manifold.f_max, lower, upper, fallback=fallback,
                   joint_names=manifold.joint_names, vertical_range=getattr(manifold, "vertical_range", None),
                   **options)

    # State ----------------------------------------------------------------
    def reset(self) -> None:
        """Back to s = 0 with the posture at s = 0 (or the fallback) and cleared counters."""
        self.s = 0.0
        self.s_v = self.s_vertical_target(0.0)[0] if self.vertical_range else math.nan
        self.n_updates = 0
        self.n_invalid_input = 0
        self.n_saturated = 0
        self.n_invalid_posture = 0
        self.n_clipped = 0
        q0, ok, clipped = self._evaluate(0.0, self.s_v)
        if ok:
            self.q = q0
        elif self._fallback is not None:
            self.q = self._fallback.copy()
        else:
            self.q = 0.5 * (self.lower + self.upper)
        self.last = Command(force=0.0, s=0.0, q=self.q.copy(), invalid_posture=not ok, clipped=clipped,
                            s_vertical=self.s_v)

    @property
    def flags(self) -> dict[str, int]:
        """How many updates raised each flag since `reset`."""
        return {"invalid_input": self.n_invalid_input, "saturated": self.n_saturated,
                "invalid_posture": self.n_invalid_posture, "clipped": self.n_clipped}

    def _evaluate(self, s: float, s_v: float = math.nan) -> tuple[np.ndarray, bool, bool]:
        try:
            q = _as_vector(self.posture(s if self.vertical_range is None else (s, s_v)))
        except (StsoptError, ValueError, ArithmeticError):  # e.g. an exported C function's status != 0
            return np.full(1, np.nan), False, False
        if q.shape != self.lower.shape or not np.all(np.isfinite(q)):
            return q, False, False
        clipped = bool(np.any(q < self.lower) or np.any(q > self.upper))
        return np.clip(q, self.lower, self.upper), True, clipped

    # One control tick -----------------------------------------------------
    def s_target(self, force: float) -> tuple[float, bool]:
        """(s before smoothing, saturated) of a finite force [N]."""
        if force <= 0.0:
            return 0.0, False
        if force > self.f_max:
            return 1.0, True
        return force / self.f_max, False

    def s_vertical_target(self, vertical: float) -> tuple[float, bool]:
        """(s_v before smoothing, outside the range) of a finite vertical force [N] (2-D manifolds)."""
        lo, hi = self.vertical_range
        if vertical < lo or vertical > hi:
            return (0.0 if vertical < lo else 1.0), True
        return (vertical - lo) / (hi - lo), False

    def target(self, obs: Observation, force: float) -> tuple[float, bool]:
        """(s before smoothing, saturated) at a tick with a finite measured `force` [N].

        The paper's map s = f / f_max (`s_target`); subclasses change it.
        """
        return self.s_target(force)

    def step(self, obs: Observation) -> Command:
        """One control tick (the `Controller` protocol)."""
        return self._update(obs.force, obs)

    def update(self, force, vertical=0.0) -> Command:
        """Read one force sample [N] (and the vertical force [N], 2-D manifolds) and return the command."""
        return self._update(force, None, vertical)

    def _smooth(self, previous: float, target: float) -> float:
        """The low-pass filter and the rate limit, then [0, 1]."""
        s = previous + self._alpha * (target - previous)
        if self.max_rate is not None:
            step = self.max_rate * self.period
            s = min(max(s, previous - step), previous + step)
        return min(max(s, 0.0), 1.0)

    def _update(self, force, obs: Observation | None, vertical=0.0) -> Command:
        self.n_updates += 1
        two = self.vertical_range is not None
        try:
            f = float(force)
            f_v = float(obs.force_vertical if obs is not None else vertical) if two else 0.0
        except (TypeError, ValueError):
            f, f_v = math.nan, math.nan
        if not (math.isfinite(f) and math.isfinite(f_v)):
            self.n_invalid_input += 1
            self.last = Command(force=f, s=self.s, q=self.q.copy(), invalid_input=True, s_vertical=self.s_v)
            return self.last
        target, saturated = self.s_target(f) if obs is None else self.target(obs, f)
        s = self._smooth(self.s, target)
        s_v = self.s_v
        if two:
            target_v, outside = self.s_vertical_target(f_v)
            s_v, saturated = self._smooth(self.s_v, target_v), saturated or outside
        self.n_saturated += saturated
        q, ok, clipped = self._evaluate(s, s_v)
        if not ok:
            self.n_invalid_posture += 1
            self.last = Command(force=f, s=self.s, q=self.q.copy(), saturated=saturated, invalid_posture=True,
                                s_vertical=self.s_v)
            return self.last
        self.n_clipped += clipped
        self.s, self.s_v, self.q = s, s_v, q
        self.last = Command(force=f, s=s, q=q.copy(), saturated=saturated, clipped=clipped, s_vertical=s_v)
        return self.last


class CopFeedbackController(ManifoldController):
    """CoP/ZMP feedback on s: s = f / f_max + gain * low-pass(CoP x - predicted static ZMP), clipped to [0, 1].

    The force map of the paper plus a correction by the dynamic part of the
    CoP (the measured CoP minus the static ZMP the optimiser's model predicts
    for the current command and force). The default gain is negative: while
    the posture moves the CoM back, the ankle torque that accelerates it
    pushes the CoP *forward*, so a CoP ahead of its prediction slows the
    lean-back (s shrinks) and one behind it speeds it up. Positive gains
    (1 and 3 /m) feed that motion back and tipped the robot in every cell of
    a 3 x 3 grid; -1 /m stayed close to the paper's controller, -3 /m did
    worse (docs/simulation.md). Without contact or a prediction the correction is 0.

    Args:
        gain: [1/m] (default -1: 1 cm of CoP error moves s by 0.01).
        error_cutoff: low-pass cut-off of the CoP error [Hz] (None: off).
        (the rest: `ManifoldController`)
    """

    def __init__(self, *args, gain: float = -1.0, error_cutoff: float | None = 2.0, **kwargs):
        if not (isinstance(gain, (int, float)) and math.isfinite(gain)):
            raise SimulationError(f"CoP feedback gain = {gain!r}: expected a finite number [1/m]")
        if error_cutoff is not None and not (math.isfinite(error_cutoff) and error_cutoff > 0):
            raise SimulationError(f"CoP error cutoff = {error_cutoff!r}: expected a finite frequency > 0 [Hz]")
        self.gain = float(gain)
        self.error_cutoff = error_cutoff
        super().__init__(*args, **kwargs)
        self._beta = low_pass_weight(error_cutoff, self.period) if error_cutoff else 1.0

    def reset(self) -> None:
        self.error = 0.0
        super().reset()

    def target(self, obs: Observation, force: float) -> tuple[float, bool]:
        s, saturated = self.s_target(force)
        e = float(obs.cop[0]) - float(obs.zmp_reference)
        if math.isfinite(e):
            self.error += self._beta * (e - self.error)
        return min(max(s + self.gain * self.error, 0.0), 1.0), saturated
