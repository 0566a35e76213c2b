"""The coarse start of a 2-D solve: solve on fewer s_v constraint columns first, then start the full NLP there.

A 2-D NLP's linear algebra grows with the number of distinct s_v values of its samples: each
column of samples couples to the 77 horizontal control points of that column, and each column
to all control points (`stsopt.nlp.samples.lift_tensor`). The coarse NLP is the same problem
with `sampling.vertical_constraint_samples = sampling.vertical_samples`: its constraint grid
only has the cost grid's s_v values (3 instead of 9 columns in `talos_sts_2d`), and an IPOPT
iteration costs about a sixth (about 24 iterations, 0.5 s on the robust problem). Its solution satisfies the full problem's constraints except
between those columns (the hands bulge out of their ball there by about 2 mm), so it is a
good start: the full solve then starts from its control points and from its multipliers, row by
row (matched by label; the rows the coarse NLP does not have start at 0).

The result is always the full NLP's own solve (the coarse solution is only its start); measured
in docs/bench.md ("The 2-D solve"): for the robust cost it took 0.60-0.74 of the time of a cold
solve (the functional one 0.52-0.73) and found an optimum as good or better in every case measured.
"""

from __future__ import annotations

import numpy as np

from stsopt.nlp.builder import ManifoldNLP
from stsopt.problem.settings import Problem


def uses_coarse_start(nlp: ManifoldNLP) -> bool:
    """Whether `solve` starts `nlp` from its coarse NLP's solution (`solver.coarse_start`).

    Only a 2-D NLP without user terms (the coarse NLP is built from the problem alone) whose constraint
    grid has more s_v values than its cost grid; `"auto"` leaves out the conditional cost, whose
    motion terms make the coarse solve about as costly as the full one (docs/bench.md).
    """
    problem = nlp.problem
    setting = problem.solver.coarse_start
    sampling = problem.sampling
    if (setting is False or problem.dims != 2 or nlp.extra_terms or nlp.synergy is not None
            or sampling.vertical_constraint_samples <= sampling.vertical_samples):
        return False
    return setting is True or problem.cost_kind != "conditional"


def coarse_problem(problem: Problem) -> Problem:
    """`problem` with its constraints only on the cost grid's s_v values (and no coarse start of its own)."""
    return problem.with_overrides({"sampling.vertical_constraint_samples": problem.sampling.vertical_samples,
                                   "solver.coarse_start": False})


def start_from(coarse: ManifoldNLP, solution, nlp: ManifoldNLP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, lam_x, lam_g) for `nlp` from the coarse NLP's `solution`.

    x: the coarse control points, the lifted part made consistent (`ManifoldNLP.complete`);
    lam_x: the control points' bound multipliers (the lifted variables have no bounds);
    lam_g: the multiplier of every row the coarse NLP has by the same label, 0 for the others.
    """
    x = nlp.complete(solution.weights)
    r, n = nlp.shape
    lam_x = np.zeros(nlp.x.numel())
    lam_x[: r * n] = solution.multipliers["lam_x"][: r * n]
    row_of = {label: i for i, label in enumerate(coarse.labels)}
    coarse_lam = solution.multipliers["lam_g"]
    lam_g = np.array([coarse_lam[row_of[label]] if label in row_of else 0.0 for label in nlp.labels])
    return x, lam_x, lam_g
