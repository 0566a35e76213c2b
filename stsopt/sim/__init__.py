"""Physics: rollouts (MuJoCo by default, or PyBullet) of a manifold under human force profiles, the online controller, the grid.

Modules, in the order of the data flow:

- `human`: the human force f(t) and its measurement;
- `settings`: `SimSettings`, `Criterion` (the success thresholds), `DEFAULT_GAINS`;
- `engine`: the engine protocol (`World`, `engine_model_for`): a rollout sees the physics only through it;
- `mjcf`: the MuJoCo model of the robot (`build_sim_model`, `sim_model_for`, `SimModel`); `mujoco_world`: its `World`;
- `bullet`: the PyBullet model and `World` (`SimSettings(engine="pybullet")`, the `stsopt[pybullet]` extra);
- `measure`: soles, support polygon, CoP from the contact forces (`measure`, `contact_cop`, `polygon_margin`);
- `reference`: the frozen reference (`frozen_default`), exported postures, the commanded posture placed on the feet;
- `control`: the controller protocol (`Controller`, `Observation`, `Command`) and the shipped
  controllers (`ManifoldController`, filtered, `CopFeedbackController`); `governor`: `LipmGovernor`;
  `controllers`: their registry `CONTROLLERS`;
- `verdict`: the success criterion applied to the measurements;
- `rollout`: one rollout (`rollout`, `RolloutResult`);
- `grid`: the grid over (M, h) and manifolds (`run_grid`, `GridResult`);
- `ensemble`: the simulation ensemble (`load_ensemble`, `run_ensemble`, named `MEMBERS`);
- `report`: results.csv, figures and summary.md of `stsopt simulate`.
"""

from stsopt.sim.control import (
    Command,
    Controller,
    CopFeedbackController,
    ManifoldController,
    Observation,
)
from stsopt.sim.controllers import CONTROLLERS
from stsopt.sim.governor import LipmGovernor
from stsopt.sim.grid import GridResult, run_grid
from stsopt.sim.human import HumanForce, SimulationError
from stsopt.sim.measure import contact_cop, polygon_margin, sole_corners
from stsopt.sim.mjcf import SimModel, build_sim_model, sim_model_for
from stsopt.sim.reference import FrozenManifold, exported_posture, frozen_default
from stsopt.sim.rollout import RolloutResult, rollout
from stsopt.sim.settings import DEFAULT_GAINS, INTEGRATORS, Criterion, SimSettings, parse_gains

__all__ = ["CONTROLLERS", "DEFAULT_GAINS", "INTEGRATORS", "Command", "Controller", "CopFeedbackController",
           "Criterion", "FrozenManifold", "GridResult", "HumanForce", "LipmGovernor", "ManifoldController", "Observation",
           "RolloutResult", "SimModel", "SimSettings", "SimulationError", "build_sim_model", "contact_cop",
           "exported_posture", "frozen_default", "parse_gains", "polygon_margin", "rollout", "run_grid",
           "sim_model_for", "sole_corners"]
