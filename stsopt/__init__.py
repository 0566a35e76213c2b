"""stsopt: joint-space reference manifolds for humanoids that physically assist people.

Scripting in a few lines::

    import stsopt
    problem = stsopt.load_problem("problems/talos_sts.toml").with_overrides({"zmp.delta": 0.04})
    nlp = stsopt.build(problem)            # inspectable NLP (x, f, g, bounds)
    solution = stsopt.solve(nlp)           # IPOPT through casadi.nlpsol
    manifold = stsopt.Manifold.from_solution(nlp, solution)
    manifold.save("talos_robust.json")
    stsopt.verify(manifold)                # dense check with numeric Pinocchio
"""

__version__ = "0.1.0"

from .builder import ManifoldNLP, build  # noqa: E402
from .errors import ArtifactError, InfeasibleError, ProblemError, RobotError, StsoptError  # noqa: E402
from .export import load_exported  # noqa: E402
from .manifold import Manifold, load_manifold  # noqa: E402
from .problem import Problem, load_problem  # noqa: E402
from .solve import Solution, solve, solve_problem  # noqa: E402
from .sweep import SweepResult, sweep  # noqa: E402
from .verify import VerifyReport, verify  # noqa: E402

__all__ = [
    "ArtifactError", "InfeasibleError", "Manifold", "ManifoldNLP", "Problem", "ProblemError",
    "RobotError", "Solution", "StsoptError", "VerifyReport", "build", "load_exported", "load_manifold",
    "load_problem", "solve", "solve_problem", "sweep", "SweepResult", "verify", "__version__",
]
