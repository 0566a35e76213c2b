"""Exceptions raised by stsopt.

Every user mistake (bad problem file, unknown joint, corrupt artifact) raises a
subclass of `StsoptError`; the CLI prints its message on one line and
exits with code 2. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class StsoptError(Exception):
    """Base class of the errors a user can cause and fix."""

    exit_code = 2


class InputError(StsoptError, ValueError):
    """A value passed to a stsopt function is out of range or not what it takes (also a `ValueError`)."""


class InputTypeError(InputError, TypeError):
    """A value passed to a stsopt function has the wrong type (an `InputError`, also a `TypeError`)."""


class ProblemError(StsoptError):
    """A problem description (TOML file or override) is invalid."""


class RobotError(StsoptError):
    """The robot model cannot be used as the problem asks (unknown name, joint type)."""


class ArtifactError(StsoptError):
    """A manifold artifact is missing, corrupt, truncated or not a manifold."""


class SimulationError(StsoptError):
    """A simulation setting (force profile, controller, grid, model) is invalid."""


class SolverError(StsoptError):
    """The solver did not converge (maximum iterations, restoration failure, ...)."""

    exit_code = 3

    def __init__(self, message: str, solution=None, worst=None):
        super().__init__(message)
        self.solution = solution
        self.worst = worst or []


class InfeasibleError(SolverError):
    """The solver did not find a point that satisfies the constraints.

    Attributes:
        solution: the `stsopt.solver.solve.Solution` that failed, for inspection.
        worst: list of `(label, violation)` pairs, worst first.
    """



def close_matches(name: str, candidates: Iterable[str], n: int = 5) -> str:
    """Human-readable hint listing the candidates closest to `name`."""
    candidates = list(candidates)
    matches = difflib.get_close_matches(name, candidates, n=n, cutoff=0.5)
    if not matches:
        matches = [c for c in candidates if name.split("_")[0] in c][:n]
    if not matches:
        return "no close match"
    return "close matches: " + ", ".join(matches)
