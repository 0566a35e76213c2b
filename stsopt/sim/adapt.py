"""The simulation fitted to a manifold's robot: its sole boxes and its servo gains.

- **Sole boxes**: one box per sole, from the artifact's problem: x from `zmp.foot_edges`
  (back, front, in the sole frame), width `zmp.foot_width` centred on the sole frame. The NLP
  build fills both from the robot's foot collision geometry when the problem does not give
  them (`stsopt.model.feet`). `SimSettings.sole_size` replaces them with a centred box.
- **Servo gains**: per joint class, the problem's `sim.gains`; a class it does not give is
  scaled from the gains measured on Talos (`DEFAULT_GAINS`) by the robot's mass m and CoM
  height z at its default posture: kp by m z (the gravity stiffness m g z of the inverted
  pendulum), kv by m z^1.5 (kv / sqrt(kp m z^2): the same damping ratio), rounded to three
  significant digits. `SimSettings.gains` (`--gains`, ensemble members) replaces classes on top.
- An artifact written before these settings existed (no `zmp.foot_width` or no `sim` table in
  its problem) keeps what it was simulated with: `LEGACY_SOLE` boxes and `DEFAULT_GAINS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from stsopt.manifold.manifold import Manifold
from stsopt.model.robot import Robot
from stsopt.problem.sections import SERVO_CLASSES
from stsopt.sim.settings import DEFAULT_GAINS, SimSettings, gains_text

#: (length, width) of the sole boxes of an artifact without `zmp.foot_width` [m] (Talos's, measured)
LEGACY_SOLE = (0.20, 0.13)
#: thickness of every sole box [m]
SOLE_THICKNESS = 0.01
#: the robot `DEFAULT_GAINS` were measured on: Talos's mass [kg] and CoM height at its default
#: posture (half-sitting, ankle rolls zeroed as in problems/talos_sts.toml) [m]
REFERENCE_MASS = 90.272192
REFERENCE_COM_HEIGHT = 0.8766835543017818


@dataclass(frozen=True)
class SoleBox:
    """The collision box of each sole, in its sole frame [m].

    Attributes:
        back: x of the back face.
        front: x of the front face.
        width: extent along y (centred on the sole frame).
        thickness: extent along z (the bottom face on the sole frame).
        source: where the size came from (for messages and summary.md).
    """

    back: float
    front: float
    width: float
    thickness: float = SOLE_THICKNESS
    source: str = ""

    @property
    def half(self) -> np.ndarray:
        """Half sizes (x, y, z) [m]."""
        return 0.5 * np.array([self.front - self.back, self.width, self.thickness])

    @property
    def centre_x(self) -> float:
        """x of the box centre in the sole frame [m]."""
        return 0.5 * (self.back + self.front)

    def text(self) -> str:
        """`0.2 x 0.13 m, x in [-0.1, 0.1] m (zmp.foot_edges)`."""
        return (f"{self.front - self.back:.4g} x {self.width:.4g} m, x in [{self.back:.4g}, {self.front:.4g}] m"
                f"{f' ({self.source})' if self.source else ''}")


def sole_box(problem: dict, settings: SimSettings) -> SoleBox:
    """The sole box of an artifact's problem table (see the module docstring)."""
    if settings.sole_size is not None:
        length, width, thickness = settings.sole_size
        return SoleBox(-0.5 * length, 0.5 * length, width, thickness, "SimSettings.sole_size")
    zmp = problem.get("zmp", {})
    edges = zmp.get("foot_edges") or []
    if "foot_width" not in zmp or len(edges) != 2 or not zmp["foot_width"] > 0:
        length, width = LEGACY_SOLE
        return SoleBox(-0.5 * length, 0.5 * length, width, SOLE_THICKNESS, "an artifact without zmp.foot_width")
    return SoleBox(float(edges[0]), float(edges[1]), float(zmp["foot_width"]), SOLE_THICKNESS,
                   "zmp.foot_edges, zmp.foot_width")


def com_height(robot: Robot) -> float:
    """Height of the robot's CoM above the floor at its default posture, feet on the floor [m]."""
    q = robot.place_root(robot.q_default)
    return float(robot.pin.centerOfMass(robot.model, robot.create_data(), q)[2])


def _significant(value: float, digits: int = 3) -> float:
    """`value` rounded to `digits` significant digits."""
    if value == 0:
        return 0.0
    return round(value, digits - 1 - int(math.floor(math.log10(abs(value)))))


def scaled_gains(mass: float, height: float) -> tuple:
    """`DEFAULT_GAINS` scaled to a robot of mass `mass` [kg] and CoM height `height` [m]:
    kp by m z, kv by m z^1.5, relative to Talos's (`REFERENCE_MASS`, `REFERENCE_COM_HEIGHT`),
    rounded to three significant digits. Returns (class, kp, kv) tuples."""
    stiffness = mass * height / (REFERENCE_MASS * REFERENCE_COM_HEIGHT)
    damping = mass * height ** 1.5 / (REFERENCE_MASS * REFERENCE_COM_HEIGHT ** 1.5)
    return tuple((c, _significant(kp * stiffness), _significant(kv * damping)) for c, kp, kv in DEFAULT_GAINS)


def servo_gains(problem: dict, robot: Robot, settings: SimSettings) -> tuple:
    """Gains (class, kp, kv) of every joint class: `settings.gains`, else the problem's `sim.gains`,
    else scaled (`scaled_gains`); an artifact without a `sim` table: `DEFAULT_GAINS` (see the module
    docstring); then `settings.gain_scale` multiplies those of its classes (`with_servo_gains` keeps
    the result with the scale cleared)."""
    if "sim" not in problem:
        base = {c: (kp, kv) for c, kp, kv in DEFAULT_GAINS}
    else:
        base = {c: (kp, kv) for c, kp, kv in scaled_gains(robot.mass, com_height(robot))}
        base.update({c: (float(v[0]), float(v[1])) for c, v in (problem["sim"].get("gains") or {}).items()})
    base.update({c: (kp, kv) for c, kp, kv in settings.gains})
    for c, kp_factor, kv_factor in settings.gain_scale:  # then scaled (ensemble members: stiff, damped)
        base[c] = (_significant(base[c][0] * kp_factor), _significant(base[c][1] * kv_factor))
    return tuple((c, *base[c]) for c in SERVO_CLASSES)


def with_servo_gains(problem: dict, robot: Robot, settings: SimSettings) -> SimSettings:
    """`settings` with `gains` set for every class (`servo_gains`) and `gain_scale` cleared, since the
    result already carries it: filling in twice changes nothing."""
    return replace(settings, gains=servo_gains(problem, robot, settings), gain_scale=())


def fitted(manifold: Manifold, settings: SimSettings) -> tuple[SimSettings, SoleBox]:
    """`settings` with every class's gains filled in for the manifold's robot, and its sole box."""
    problem = manifold.payload.get("problem", {})
    return with_servo_gains(problem, manifold.load_robot(), settings), sole_box(problem, settings)


def fit_text(manifold: Manifold, settings: SimSettings) -> str:
    """`sole boxes 0.2 x 0.13 m, x in [-0.1, 0.1] m (...); servos leg 5000/100, ... (...)`: what the
    simulation of this manifold's robot uses, and where it came from."""
    problem = manifold.payload.get("problem", {})
    full, sole = fitted(manifold, settings)
    given = set((problem.get("sim") or {}).get("gains") or {})
    if "sim" not in problem:
        source = "Talos's: an artifact without a sim table"
    elif given >= set(SERVO_CLASSES):
        source = "sim.gains"
    else:
        robot = manifold.load_robot()
        source = (f"{'sim.gains and ' if given else ''}scaled to {robot.mass:.4g} kg and CoM height "
                  f"{com_height(robot):.3g} m")
    if settings.gains:
        source += f"; {', '.join(c for c, _, _ in settings.gains)} from --gains"
    return f"sole boxes {sole.text()}; servos kp/kv {gains_text(full.gains)} ({source})"
