"""Physics: MuJoCo rollouts of a manifold under human force profiles, the online controller, the grid."""

from stsopt.sim.sim import (  # noqa: F401 - the package's public names
    Criterion, DEFAULT_GAINS, FrozenManifold, GridResult, RolloutResult, SimModel, SimSettings,
    build_sim_model, contact_cop, exported_posture, frozen_default, polygon_margin, rollout, run_grid,
    sim_model_for, sole_corners,
)

__all__ = ["Criterion", "DEFAULT_GAINS", "FrozenManifold", "GridResult", "RolloutResult", "SimModel", "SimSettings", "build_sim_model", "contact_cop", "exported_posture", "frozen_default", "polygon_margin", "rollout", "run_grid", "sim_model_for", "sole_corners"]
