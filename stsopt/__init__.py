"""stsopt: joint-space reference manifolds for humanoids that physically assist people.

Scripting in a few lines:
    import stsopt
    problem = stsopt.load_problem("problems/talos_sts.toml").with_overrides({"zmp.delta": 0.04})
    nlp = stsopt.build(problem)            # inspectable NLP (x, f, g, bounds)
    solution = stsopt.solve(nlp)           # IPOPT through casadi.nlpsol
    manifold = stsopt.Manifold.from_solution(nlp, solution)
    manifold.save("talos_robust.json")
    stsopt.verify(manifold)                # dense check with numeric Pinocchio
"""

from stsopt.version import __version__  # noqa: E402

from stsopt.nlp.builder import ManifoldNLP, build  # noqa: E402
from stsopt.errors import ArtifactError, InfeasibleError, ProblemError, RobotError, StsoptError  # noqa: E402
from stsopt.export.library import load_exported  # noqa: E402
from stsopt.manifold.manifold import Manifold, load_manifold  # noqa: E402
from stsopt.problem.loading import load_problem  # noqa: E402
from stsopt.problem.settings import Problem  # noqa: E402
from stsopt.solver.solve import Solution, solve, solve_problem  # noqa: E402
from stsopt.report.sweep import SweepResult, sweep  # noqa: E402
from stsopt.analysis.verify import VerifyReport, verify  # noqa: E402

__all__ = [
    "ArtifactError", "InfeasibleError", "Manifold", "ManifoldNLP", "Problem", "ProblemError",
    "RobotError", "Solution", "StsoptError", "VerifyReport", "build", "load_exported", "load_manifold",
    "load_problem", "solve", "solve_problem", "sweep", "SweepResult", "verify", "__version__",
]
