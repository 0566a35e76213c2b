"""Human force model of the simulation (paper, section IV-B-1).

The person pulls on the robot's hands with a sinusoidal force that reaches its
peak `M` [N] after `h` [s] and returns to zero at `2 h`:

    f(t) = M sin(pi t / (2 h))   for 0 <= t <= 2 h,   0 afterwards (settling).

`f` is the horizontal force (forward, +x, the direction of the person in
front of the robot), the total over the hands; each hand receives an equal
share. Two options, both off by default:

- `vertical_ratio`: a vertical component `fz = vertical_ratio * f`
  (positive up, the sign convention of `stsopt.model.zmp`; the paper's users who
  pushed down on the hands correspond to a negative ratio, e.g. -1).
- `noise_std`: zero-mean Gaussian noise [N] on the *measured* horizontal
  force (what the controller reads), drawn from a generator seeded with
  `seed`; the applied force stays noise-free.

Profiles beyond the sinusoid (for the ensemble, `stsopt.sim.ensemble`), all
off by default: a `fall_time` other than h (asymmetric rise and fall: the
force falls as M cos(pi (t - h - P) / (2 fall_time))), a `plateau` P [s] at
M between rise and fall, a human `tremor` (a sum of six seeded sinusoids of
0.5-3 Hz, std `tremor` [N] at the peak, scaled by f(t) / M so it starts and
ends with the pull) on the *applied* force, and a sensor `latency` [s] (the
controller reads the force of t - latency).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stsopt.errors import SimulationError


def _check(name: str, value: float, condition: bool, expected: str) -> None:
    if not (isinstance(value, (int, float, np.floating, np.integer)) and math.isfinite(value) and condition):
        raise SimulationError(f"{name} = {value!r}: expected {expected}")


@dataclass(frozen=True)
class HumanForce:
    """Sinusoidal pull of peak `peak` [N] reached at `rise_time` [s].

    Attributes:
        peak: M, the peak of the total horizontal force [N] (>= 0).
        rise_time: h, time to the peak [s] (> 0); the force lasts 2 h.
        settle: time after the force has returned to zero [s] (>= 0).
        vertical_ratio: fz / fx of the applied force (positive up) [-].
        noise_std: standard deviation of the measured-force noise [N] (>= 0).
        seed: seed of the noise generator.
        n_hands: number of hands sharing the force equally.
        fall_time: time from the peak (or the plateau's end) back to zero [s] (None: = rise_time).
        plateau: time at the peak between rise and fall [s].
        tremor: std of the human tremor on the applied force at the peak [N].
        latency: delay of the force sensor [s].
    """

    peak: float
    rise_time: float
    settle: float = 2.0
    vertical_ratio: float = 0.0
    noise_std: float = 0.0
    seed: int = 0
    n_hands: int = 2
    fall_time: float | None = None
    plateau: float = 0.0
    tremor: float = 0.0
    latency: float = 0.0

    def __post_init__(self):
        _check("M (force peak) [N]", self.peak, self.peak >= 0, "a finite number >= 0")
        _check("h (rise time) [s]", self.rise_time, self.rise_time > 0, "a finite number > 0")
        _check("settle [s]", self.settle, self.settle >= 0, "a finite number >= 0")
        _check("vertical_ratio", self.vertical_ratio, True, "a finite number")
        _check("noise_std [N]", self.noise_std, self.noise_std >= 0, "a finite number >= 0")
        if self.fall_time is not None:
            _check("fall_time [s]", self.fall_time, self.fall_time > 0, "a finite number > 0 (or None)")
        _check("plateau [s]", self.plateau, self.plateau >= 0, "a finite number >= 0")
        _check("tremor [N]", self.tremor, self.tremor >= 0, "a finite number >= 0")
        _check("latency [s]", self.latency, self.latency >= 0, "a finite number >= 0")
        if not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise SimulationError(f"seed = {self.seed!r}: expected an integer >= 0")
        if not isinstance(self.n_hands, int) or self.n_hands < 1:
            raise SimulationError(f"n_hands = {self.n_hands!r}: expected an integer >= 1")

    @property
    def fall(self) -> float:
        """Fall time [s] (the rise time unless `fall_time` is set)."""
        return self.rise_time if self.fall_time is None else float(self.fall_time)

    @property
    def sinusoid(self) -> bool:
        """The paper's profile: M sin(pi t / 2h) on [0, 2h], no plateau, no tremor."""
        return self.fall == self.rise_time and self.plateau == 0.0 and self.tremor == 0.0

    @property
    def pull_time(self) -> float:
        """Length of the pull: h + plateau + fall [s] (2 h for the sinusoid)."""
        return 2.0 * self.rise_time if self.sinusoid else self.rise_time + self.plateau + self.fall

    @property
    def duration(self) -> float:
        """Length of the rollout after the force starts: the pull + settle [s]."""
        return self.pull_time + self.settle

    def _tremor_terms(self) -> tuple[np.ndarray, np.ndarray]:
        terms = getattr(self, "_terms", None)
        if terms is None:
            rng = np.random.default_rng([self.seed, 7919])
            terms = (rng.uniform(0.5, 3.0, 6), rng.uniform(0.0, 2.0 * math.pi, 6))
            object.__setattr__(self, "_terms", terms)
        return terms

    def _general(self, t: float) -> float:
        h, p, fall = self.rise_time, self.plateau, self.fall
        if t < 0.0 or t > h + p + fall:
            return 0.0
        if t <= h:
            f = self.peak * math.sin(math.pi * t / (2.0 * h))
        elif t <= h + p:
            f = self.peak
        else:
            f = self.peak * math.cos(math.pi * (t - h - p) / (2.0 * fall))
        if self.tremor > 0.0 and self.peak > 0.0:
            freq, phase = self._tremor_terms()
            z = math.sqrt(2.0 / len(freq)) * float(np.sum(np.sin(2.0 * math.pi * freq * t + phase)))
            f += self.tremor * (f / self.peak) * z
        return max(f, 0.0)

    def horizontal(self, t):
        """Total horizontal force f(t) [N]; scalar or array `t` [s]."""
        if not self.sinusoid:
            if isinstance(t, (float, int)):
                return self._general(float(t))
            t = np.asarray(t, dtype=float)
            f = np.array([self._general(float(v)) for v in t.ravel()]).reshape(t.shape)
            return float(f) if f.ndim == 0 else f
        if isinstance(t, (float, int)):  # fast path: called at every physics step
            if t < 0.0 or t > 2.0 * self.rise_time:
                return 0.0
            return max(self.peak * math.sin(math.pi * t / (2.0 * self.rise_time)), 0.0)
        t = np.asarray(t, dtype=float)
        active = (t >= 0.0) & (t <= 2.0 * self.rise_time)
        f = np.where(active, self.peak * np.sin(np.pi * np.clip(t, 0.0, None) / (2.0 * self.rise_time)), 0.0)
        f = np.maximum(f, 0.0)  # sin is >= 0 on [0, 2h]; remove -1e-14 round-off at t = 2h
        return float(f) if f.ndim == 0 else f

    def total(self, t: float) -> np.ndarray:
        """Total applied force (fx, fy, fz) over the hands [N] at time `t` [s]."""
        fx = self.horizontal(t)
        return np.array([fx, 0.0, self.vertical_ratio * fx])

    def per_hand(self, t: float) -> np.ndarray:
        """Force applied at each hand (fx, fy, fz) [N]: the total split equally."""
        return self.total(t) / self.n_hands

    def sensor(self) -> ForceSensor:
        """A fresh measured-force source (its noise restarts from `seed`)."""
        return ForceSensor(self)


class ForceSensor:
    """The horizontal hand force as the controller measures it (sum over the hands).

    Each `read` draws the next noise sample, so a rollout that reads the
    sensor at the same instants gets the same numbers (deterministic).
    """

    def __init__(self, human: HumanForce):
        self.human = human
        self._rng = np.random.default_rng(human.seed)

    def read_vertical(self, t: float) -> float:
        """Measured total vertical force [N] (positive up) at time `t` [s]: the applied one of
        t - latency, without noise (the noise model is on the horizontal force)."""
        if not self.human.vertical_ratio:
            return 0.0
        return self.human.vertical_ratio * float(self.human.horizontal(t - self.human.latency
                                                                       if self.human.latency else t))

    def read(self, t: float) -> float:
        """Measured total horizontal force [N] at time `t` [s]."""
        f = float(self.human.horizontal(t - self.human.latency if self.human.latency else t))
        if self.human.noise_std > 0.0:
            f += float(self._rng.normal(0.0, self.human.noise_std))
        return f
