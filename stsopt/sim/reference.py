"""What the simulated robot is compared with: the manifold's commanded posture, the frozen reference, exported postures.

- `FrozenManifold` / `frozen_default`: the robot frozen at its default posture,
  the reference of the grid;
- `exported_posture`: the compiled `active_of_s` of an export folder, for the
  controller;
- `PostureReference`: the Pinocchio placement of a command (base height and
  pitch, CoM, hands), which the criterion compares the simulated robot with.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from stsopt.manifold.manifold import Manifold
from stsopt.sim.human import SimulationError
from stsopt.sim.measure import pitch_of


class FrozenManifold(Manifold):
    """The robot frozen at its default posture: q(s) = default for every s.

    The reference of the grid (the paper's premise: without moving, a pull of
    about 100 N tips Talos). Same robot, joints, f_max and band as the
    manifold it is made from. Its payload keeps that manifold's variant (a valid
    artifact); `variant` says `"frozen"`.
    """

    @property
    def variant(self) -> str:
        return "frozen"

    def _default_active(self) -> np.ndarray:
        robot = self.load_robot()
        iq = [robot.model.joints[robot.joint_id(n)].idx_q for n in self.joint_names]
        return self.default_posture[iq].copy()

    def active(self, s) -> np.ndarray:
        q = self._default_active()
        shape = np.shape(s)
        if len(shape) == 0 or (self.dims == 2 and shape == (2,)):  # one s (one (s_h, s_v) pair in 2-D)
            return q
        return np.tile(q, (shape[0], 1))

    def active_derivative(self, s) -> np.ndarray:
        return np.zeros_like(self.active(s))


def frozen_default(manifold: Manifold) -> FrozenManifold:
    """The frozen default-posture reference for `manifold`'s robot and problem."""
    payload = dict(manifold.payload)
    payload["solver"] = {}
    return FrozenManifold(payload)


def reference_of(kind: str, payload: dict) -> Manifold:
    """The manifold of a payload: `kind` is `"frozen"` or `"manifold"` (see `kind_of`)."""
    return FrozenManifold(payload) if kind == "frozen" else Manifold(payload)


def kind_of(manifold: Manifold) -> str:
    """`"frozen"` for a `FrozenManifold`, `"manifold"` otherwise (to rebuild it in a worker)."""
    return "frozen" if isinstance(manifold, FrozenManifold) else "manifold"


def exported_posture(path: str | os.PathLike, manifold: Manifold) -> Callable:
    """The compiled `active_of_s` of an export folder (`stsopt export`), checked against `manifold`."""
    from stsopt.export import load_exported

    exported = load_exported(path)
    if list(exported.joint_names) != list(manifold.joint_names):
        raise SimulationError(f"{path}: the export's joints {exported.joint_names} differ from the "
                              f"manifold's {manifold.joint_names}")
    if manifold.dims == 2:
        return lambda s: exported.active_of_s(float(s[0]), float(s[1]))
    return exported.active_of_s


@dataclass(frozen=True)
class Posture:
    """A commanded posture placed on the feet (Pinocchio).

    Attributes:
        q: full configuration.
        base_z: base height [m].
        pitch: base pitch [rad].
        com_x: x of the CoM [m].
        hand_x: mean x of the hand frames [m].
        hand_z: mean z of the hand frames [m].
    """

    q: np.ndarray
    base_z: float
    pitch: float
    com_x: float
    hand_x: float
    hand_z: float


class PostureReference:
    """What a rollout needs from a manifold: joint maps and the Pinocchio placement of commands.

    Attributes:
        iq: Pinocchio `idx_q` of the active joints.
        default: the default posture (full Pinocchio configuration).
    """

    def __init__(self, manifold: Manifold):
        import pinocchio as pin

        self.pin = pin
        self.manifold = manifold
        robot = manifold.load_robot()
        self.robot = robot
        self.iq = [robot.model.joints[robot.joint_id(n)].idx_q for n in manifold.joint_names]
        self.default = np.asarray(manifold.default_posture, dtype=float)
        self.hands = [robot.frame_id(h) for h in manifold.hand_frames]
        self.data = robot.model.createData()

    def placed(self, active: np.ndarray) -> np.ndarray:
        """The default posture with `active` joint values, its root placed on the feet."""
        q = self.default.copy()
        q[self.iq] = active
        return self.robot.place_root(q, self.data)

    def posture(self, active: np.ndarray) -> Posture:
        """The `Posture` of a command (active joint values)."""
        pin = self.pin
        q = self.placed(active)
        com = pin.centerOfMass(self.robot.model, self.data, q)
        pin.framesForwardKinematics(self.robot.model, self.data, q)
        hands = np.array([self.data.oMf[h].translation for h in self.hands])
        R = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()
        return Posture(q=q, base_z=float(q[2]), pitch=pitch_of(R), com_x=float(com[0]),
                       hand_x=float(hands[:, 0].mean()), hand_z=float(hands[:, 2].mean()))
