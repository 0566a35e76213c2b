"""Problem settings: the validated problem description, overrides and the bundled problem files."""

from stsopt.problem.settings import (  # noqa: F401 - the package's public names
    BASIS_KINDS, BUNDLED_PACKAGE, BasisSettings, COST_KINDS, CostSettings, ForceSettings, HandSettings,
    JointSettings, LIMIT_MODES, LimitSettings, Problem, RobotSettings, SECTIONS, SamplingSettings,
    SolverSettings, TOP_LEVEL, VARIANTS, ZMP_MODELS, ZmpSettings, bundled_problems, copy_problem,
    load_problem, parse_override, problem_from_dict, settings_reference,
)

__all__ = ["BASIS_KINDS", "BUNDLED_PACKAGE", "BasisSettings", "COST_KINDS", "CostSettings", "ForceSettings", "HandSettings", "JointSettings", "LIMIT_MODES", "LimitSettings", "Problem", "RobotSettings", "SECTIONS", "SamplingSettings", "SolverSettings", "TOP_LEVEL", "VARIANTS", "ZMP_MODELS", "ZmpSettings", "bundled_problems", "copy_problem", "load_problem", "parse_override", "problem_from_dict", "settings_reference"]
