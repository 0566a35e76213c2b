"""Problem settings: the validated problem description, overrides and the bundled problem files."""

from stsopt.problem.sections import (  # noqa: F401
    BASIS_KINDS, BasisSettings, COM_DERIVATIVES, COST_KINDS, ConditionalSettings, CostSettings,
    ForceSettings, HandSettings, JointSettings, LIMIT_MODES, LimitSettings, RobotSettings, SECTIONS,
    SamplingSettings, SimulationSettings, SolverSettings, TOP_LEVEL, VARIANTS, ZMP_MODELS, ZmpSettings,
)
from stsopt.problem.settings import (  # noqa: F401
    Problem, copy_problem, problem_from_dict,
)
from stsopt.problem.loading import (  # noqa: F401
    BUNDLED_PACKAGE, bundled_problems, load_problem, parse_override, settings_reference,
)

__all__ = ["BASIS_KINDS", "BUNDLED_PACKAGE", "BasisSettings", "COM_DERIVATIVES", "COST_KINDS", "ConditionalSettings", "CostSettings", "ForceSettings", "HandSettings", "JointSettings", "LIMIT_MODES", "LimitSettings", "Problem", "RobotSettings", "SECTIONS", "SamplingSettings", "SimulationSettings", "SolverSettings", "TOP_LEVEL", "VARIANTS", "ZMP_MODELS", "ZmpSettings", "bundled_problems", "copy_problem", "load_problem", "parse_override", "problem_from_dict", "settings_reference"]
