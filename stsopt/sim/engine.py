"""The physics-engine protocol of a rollout, and the engines by name.

A rollout (`stsopt.sim.rollout`) talks to the physics only through a `World`:
one robot standing on a floor in one engine, with position servos on its
one-dof joints, the human force at its hand frames and the measurements of
`stsopt.sim.measure.Measurement`. Grid, ensemble, recording and verdict see
only rollouts and measurements, so they do not depend on the engine.

Every engine builds the same simulation from the manifold's robot: the same
URDF (example-robot-data), a floating base, one collision box per sole
(`SimSettings.sole_size`, the only colliding geometry) on a floor with
`SimSettings.friction`, servos with the gains of `SimSettings.gains`, the human
force at the hand frames. `SimSettings.engine` picks the engine:

- `mujoco` (default): `stsopt.sim.mjcf` builds the model, `stsopt.sim.mujoco_world` runs it;
- `pybullet`: `stsopt.sim.bullet` (the optional extra `stsopt[pybullet]`).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from stsopt.manifold.manifold import Manifold
from stsopt.sim.human import SimulationError
from stsopt.sim.measure import Measurement
from stsopt.sim.settings import ENGINES, SimSettings


class World(Protocol):
    """One robot on the floor in one engine, as a rollout drives it.

    The active joints (the manifold's, by name) are fixed when the world is made
    (`EngineModel.world`); `targets` and `set_targets` are theirs. Every other
    one-dof joint's servo holds the posture given to `reset`.

    Attributes:
        timestep: physics step [s].
        native: the engine's own state, passed to a rollout hook as `hook(t, sim, native)`
            (`mujoco.MjData` for MuJoCo, the `BulletWorld` itself for PyBullet).
    """

    timestep: float

    @property
    def native(self): ...

    def reset(self, q: np.ndarray) -> None:
        """Place the robot at Pinocchio configuration `q`, at rest, every servo holding `q`."""

    def targets(self) -> np.ndarray:
        """The servo targets of the active joints [rad]."""

    def set_targets(self, values: np.ndarray) -> None:
        """Set the servo targets of the active joints [rad]."""

    def set_hand_force(self, force: np.ndarray | None) -> None:
        """Apply `force` (world x, y, z [N]) at every hand frame during the next step (None: no force)."""

    def step(self) -> None:
        """Advance one physics step."""

    def measure(self) -> Measurement:
        """The measurement of the current state (CoP from the engine's contact forces)."""

    def base_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position [m], quaternion (w, x, y, z), velocity (linear in world [m/s], angular in the
        base frame [rad/s])) of the root link's frame (MuJoCo's free-joint convention)."""

    def active_positions(self) -> np.ndarray:
        """Positions of the active joints [rad]."""

    def configuration(self) -> np.ndarray:
        """The Pinocchio configuration of the simulated robot."""

    def warned(self) -> bool:
        """The engine flagged a numerical problem at the last step (cheap; checked every step)."""

    def diverged(self, at_rest: bool = False) -> bool:
        """The state is numerically unstable (`at_rest`: also the base below the floor)."""

    def save(self):
        """An opaque copy of the state (positions, velocities, servo targets)."""

    def restore(self, state) -> None:
        """Go back to a state from `save` (time 0)."""


class EngineModel(Protocol):
    """A compiled model of a robot in one engine.

    Attributes:
        mass: total mass of the simulated robot [kg].
        hand_frames: the Pinocchio frames where the human force acts.
    """

    mass: float
    hand_frames: list[str]


def engine_model_for(manifold: Manifold, settings: SimSettings) -> EngineModel:
    """The (cached) model of `manifold`'s robot in the engine `settings.engine`."""
    if settings.engine == "mujoco":
        from stsopt.sim.mjcf import sim_model_for

        return sim_model_for(manifold, settings)
    if settings.engine == "pybullet":
        from stsopt.sim.bullet import bullet_model_for

        return bullet_model_for(manifold, settings)
    raise SimulationError(f"engine = {settings.engine!r}: expected one of {', '.join(ENGINES)}")


def new_world(sim: EngineModel, joints: list[str]) -> World:
    """A new world of the model `sim` (from `engine_model_for`) whose active joints are `joints` (names)."""
    from stsopt.sim.mjcf import SimModel

    if isinstance(sim, SimModel):
        from stsopt.sim.mujoco_world import MujocoWorld

        return MujocoWorld(sim, joints)
    return sim.world(joints)
