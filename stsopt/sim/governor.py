"""A balance governor on s: the manifold's position driven so the predicted CoP stays on the feet.

`LipmGovernor` (`stsopt simulate --controller smoothed`) reads the measured hand
force f through an asymmetric first-order filter (slow on the rise, `up` Hz,
against sensor noise and tremor; faster on the fall, `down` Hz, for a person
who lets go) and moves s towards f_hat / f_max as a critically damped
second-order system of natural frequency `omega` [rad/s]. The acceleration
of s is bounded so that the centre of pressure the linear inverted pendulum
predicts stays inside the feet by `margin` [m]:

    CoP = x_com(s) + f_hat z_hand(s) / (m g) - (z_com(s) / g) x_com''
    x_com'' = x_com'(s) s'' + x_com''(s) s'^2

where x_com(s), z_com(s) and z_hand(s) come from numeric Pinocchio along the
manifold (`stsopt.analysis.evaluate.evaluate_dense`, 201 values of s,
interpolated), the feet from the problem's `zmp.foot_edges`. With
`direct_down`, a falling target is followed at once (s = f_hat / f_max):
the release is not slowed by the second-order tracker.

Measured (docs/simulation.md, "Reliability with a real sensor"): on the
default conditional manifold it keeps the paper's grid (76/77) and raises the
noise and tremor members, but it does worse on a pull that rises in 0.5 s and
on a fast release; it is not the default. Its gain comes from the filter and
the second-order tracker: the pendulum's CoP bound almost never binds (margins
of 0, 2 and 4 cm give the same verdicts in every cell of five members), since
the CoP excursions that fail a rollout come from the servos' and the ankles'
dynamics, which the pendulum does not model. Hence its name, `smoothed`.
"""

from __future__ import annotations

import math

import numpy as np

from stsopt.sim.control import ManifoldController, low_pass_weight
from stsopt.sim.human import SimulationError

GRAVITY = 9.81


class ManifoldPendulum:
    """x_com, its first two derivatives along s, z_com and the mean hand height along a 1-D manifold.

    Args:
        manifold: a 1-D `Manifold`.
        samples: values of s evaluated with numeric Pinocchio (then interpolated linearly).
    """

    def __init__(self, manifold, samples: int = 201):
        from stsopt.analysis.evaluate import evaluate_dense

        if manifold.dims != 1:
            raise SimulationError("controller smoothed: expected a 1-D manifold q(s)")
        self.s = np.linspace(0.0, 1.0, samples)
        dense = evaluate_dense(manifold, self.s)
        self.x_com = dense["com"][:, 0]
        self.z_com = dense["com"][:, 2]
        self.z_hand = dense["hands"][:, :, 2].mean(axis=1)
        self.dx_com = np.gradient(self.x_com, self.s, edge_order=2)
        self.ddx_com = np.gradient(self.dx_com, self.s, edge_order=2)
        self.mass = float(manifold.load_robot().mass)

    def at(self, s: float) -> tuple[float, float, float, float, float]:
        """(x_com, x_com', x_com'', z_com, z_hand) at s [m, m per unit s, m per unit s^2, m, m]."""
        return tuple(float(np.interp(s, self.s, v)) for v in (self.x_com, self.dx_com, self.ddx_com,
                                                              self.z_com, self.z_hand))

    def cop_terms(self, s: float, s_dot: float, force: float) -> tuple[float, float]:
        """(CoP at s'' = 0, d CoP / d s'') [m, m per unit s^2] that the linear inverted pendulum predicts
        at (s, s') under the hand force [N]: the CoP is affine in s''."""
        x, dx, ddx, zc, zh = self.at(s)
        return x + force * zh / (self.mass * GRAVITY) - zc / GRAVITY * ddx * s_dot * s_dot, -zc / GRAVITY * dx

    def cop(self, s: float, s_dot: float, s_ddot: float, force: float) -> float:
        """The CoP x [m] the linear inverted pendulum predicts at (s, s', s'') under the hand force [N]."""
        base, slope = self.cop_terms(s, s_dot, force)
        return base + slope * s_ddot


class LipmGovernor(ManifoldController):
    """See the module docstring.

    Args:
        pendulum: the manifold's `ManifoldPendulum`.
        feet: (back, front) edges of the feet along x [m].
        omega: natural frequency of the tracker of s [rad/s] (> 0).
        margin: CoP margin kept from the edges [m] (>= 0).
        up: cut-off of the force filter while the force rises [Hz] (> 0).
        down: cut-off while it falls [Hz] (> 0).
        direct_down: follow a falling target at once.
        omega_down: natural frequency [rad/s] (> 0) of the tracker while the target falls, or None (`omega`);
            without `direct_down` only.
        (the rest: `ManifoldController`)
    """

    def __init__(self, *args, pendulum: ManifoldPendulum, feet: tuple[float, float], omega: float = 12.0,
                 margin: float = 0.02, up: float = 1.0, down: float = 2.0, direct_down: bool = True,
                 omega_down: float | None = None, **kwargs):
        falling = omega if omega_down is None else omega_down
        for name, value, ok in (("omega", omega, omega > 0), ("margin", margin, margin >= 0),
                                ("up", up, up > 0), ("down", down, down > 0), ("omega_down", falling, falling > 0)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and ok):
                raise SimulationError(f"controller smoothed: {name} = {value!r}: expected a finite number "
                                      f"{'>= 0' if name == 'margin' else '> 0'}")
        if not (len(feet) == 2 and feet[0] + margin < feet[1] - margin):
            raise SimulationError(f"controller smoothed: feet = {feet!r} with margin {margin}: expected (back, front) "
                                  f"with back + margin < front - margin [m]")
        self.pendulum, self.feet = pendulum, (float(feet[0]), float(feet[1]))
        self.omega, self.margin, self.direct_down = float(omega), float(margin), bool(direct_down)
        self.omega_down = float(falling)
        self.up, self.down = float(up), float(down)
        super().__init__(*args, **kwargs)
        self._a_up = low_pass_weight(self.up, self.period)
        self._a_down = low_pass_weight(self.down, self.period)

    def reset(self) -> None:
        self.f_hat, self.s_dot, self.s_gov = 0.0, 0.0, 0.0
        super().reset()

    def acceleration_bounds(self, s: float, s_dot: float, force: float) -> tuple[float, float]:
        """The s'' interval that keeps the predicted CoP within the feet by the margin ((-inf, inf) when
        s'' does not move the CoP, or when even s'' = 0 leaves it outside: then the tracker is free)."""
        base, slope = self.pendulum.cop_terms(s, s_dot, force)
        if abs(slope) < 1e-12:
            return -math.inf, math.inf
        lo, hi = self.feet[0] + self.margin, self.feet[1] - self.margin
        a, b = sorted(((lo - base) / slope, (hi - base) / slope))
        return (a, b) if a <= b else (-math.inf, math.inf)

    def target(self, obs, force: float) -> tuple[float, bool]:
        alpha = self._a_up if force > self.f_hat else self._a_down
        self.f_hat += alpha * (force - self.f_hat)
        goal = min(max(self.f_hat / self.f_max, 0.0), 1.0)
        s, s_dot, dt = self.s_gov, self.s_dot, self.period
        if self.direct_down and goal < s:
            self.s_gov, self.s_dot = goal, 0.0
            return goal, force > self.f_max
        omega = self.omega_down if goal < s else self.omega
        acc = omega**2 * (goal - s) - 2.0 * omega * s_dot
        lo, hi = self.acceleration_bounds(s, s_dot, self.f_hat)
        acc = min(max(acc, lo), hi)
        s_dot += acc * dt
        s += s_dot * dt
        if s <= 0.0:
            s, s_dot = 0.0, max(s_dot, 0.0)
        elif s >= 1.0:
            s, s_dot = 1.0, min(s_dot, 0.0)
        self.s_gov, self.s_dot = s, s_dot
        return s, force > self.f_max


_PENDULUMS: dict[str, ManifoldPendulum] = {}


def pendulum_of(manifold) -> ManifoldPendulum:
    """The manifold's `ManifoldPendulum`, evaluated once per manifold per process (keyed by its checksum)."""
    import hashlib
    import json

    key = hashlib.sha256(json.dumps(manifold.payload, sort_keys=True, default=str).encode()).hexdigest()
    if key not in _PENDULUMS:
        _PENDULUMS[key] = ManifoldPendulum(manifold)
    return _PENDULUMS[key]


def smoothed(manifold, posture, settings, **options) -> LipmGovernor:
    """The `smoothed` controller of one rollout (`stsopt.sim.control.CONTROLLERS`); `options` as `LipmGovernor`."""
    feet = tuple(manifold.payload.get("problem", {}).get("zmp", {}).get("foot_edges", (-0.10, 0.10)))
    return LipmGovernor.from_manifold(manifold, posture=posture, rate=settings.control_rate, cutoff=settings.cutoff,
                                      max_rate=settings.max_rate, pendulum=pendulum_of(manifold), feet=feet,
                                      **options)
