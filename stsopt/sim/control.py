"""Online controller: measured hand force -> manifold position s -> joint command.

At a fixed rate (the paper: 20 Hz) the controller reads the measured total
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
from dataclasses import dataclass

import numpy as np

from stsopt.errors import StsoptError
from stsopt.sim.human import SimulationError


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
    """

    force: float
    s: float
    q: np.ndarray
    invalid_input: bool = False
    saturated: bool = False
    invalid_posture: bool = False
    clipped: bool = False


def _as_vector(value) -> np.ndarray:
    """Posture output (NumPy, list, CasADi DM) as a flat float vector."""
    try:
        return np.asarray(value, dtype=float).ravel()
    except (TypeError, ValueError):
        try:
            return np.asarray(value.full(), dtype=float).ravel()  # casadi.DM
        except AttributeError:
            return np.full(1, np.nan)


class ManifoldController:
    """Force-to-posture controller on a one-dimensional manifold.

    Args:
        posture: callable s -> active joint values (length d).
        f_max: force at s = 1 [N] (> 0).
        lower, upper: joint limits of the active joints (length d) [rad or m].
        rate: control rate [Hz] (paper: 20).
        cutoff: low-pass cut-off frequency of s [Hz], or None (no filter).
        max_rate: largest |ds/dt| [1/s], or None (no rate limit).
        fallback: command used before any valid posture exists (default: the
            posture at s = 0 if valid, else the middle of the limits).
        joint_names: names of the active joints (for reports).
    """

    def __init__(self, posture: Callable, f_max: float, lower, upper, rate: float = 20.0,
                 cutoff: float | None = None, max_rate: float | None = None, fallback=None,
                 joint_names: list[str] | None = None):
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
        self.posture = posture
        self.f_max = float(f_max)
        self.rate = float(rate)
        self.period = 1.0 / self.rate
        self.cutoff = cutoff
        self.max_rate = max_rate
        self.joint_names = list(joint_names) if joint_names is not None else None
        self._alpha = 1.0 - math.exp(-2.0 * math.pi * cutoff * self.period) if cutoff else 1.0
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
                   joint_names=manifold.joint_names, **options)

    # State ----------------------------------------------------------------
    def reset(self) -> None:
        """Back to s = 0 with the posture at s = 0 (or the fallback) and cleared counters."""
        self.s = 0.0
        self.n_updates = 0
        self.n_invalid_input = 0
        self.n_saturated = 0
        self.n_invalid_posture = 0
        self.n_clipped = 0
        q0, ok, clipped = self._evaluate(0.0)
        if ok:
            self.q = q0
        elif self._fallback is not None:
            self.q = self._fallback.copy()
        else:
            self.q = 0.5 * (self.lower + self.upper)
        self.last = Command(force=0.0, s=0.0, q=self.q.copy(), invalid_posture=not ok, clipped=clipped)

    @property
    def flags(self) -> dict[str, int]:
        """How many updates raised each flag since `reset`."""
        return {"invalid_input": self.n_invalid_input, "saturated": self.n_saturated,
                "invalid_posture": self.n_invalid_posture, "clipped": self.n_clipped}

    def _evaluate(self, s: float) -> tuple[np.ndarray, bool, bool]:
        try:
            q = _as_vector(self.posture(s))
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

    def update(self, force) -> Command:
        """Read one force sample [N] and return the command to send."""
        self.n_updates += 1
        try:
            f = float(force)
        except (TypeError, ValueError):
            f = math.nan
        if not math.isfinite(f):
            self.n_invalid_input += 1
            self.last = Command(force=f, s=self.s, q=self.q.copy(), invalid_input=True)
            return self.last
        target, saturated = self.s_target(f)
        s = self.s + self._alpha * (target - self.s)
        if self.max_rate is not None:
            step = self.max_rate * self.period
            s = min(max(s, self.s - step), self.s + step)
        s = min(max(s, 0.0), 1.0)
        self.n_saturated += saturated
        q, ok, clipped = self._evaluate(s)
        if not ok:
            self.n_invalid_posture += 1
            self.last = Command(force=f, s=self.s, q=self.q.copy(), saturated=saturated, invalid_posture=True)
            return self.last
        self.n_clipped += clipped
        self.s, self.q = s, q
        self.last = Command(force=f, s=s, q=q.copy(), saturated=saturated, clipped=clipped)
        return self.last
