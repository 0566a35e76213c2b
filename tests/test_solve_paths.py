"""One solve path for every entry point (issue 19, item 4).

`stsopt.sweep` (and `compare --set`) called `solve(nlp)` directly and skipped
what `solve_problem` did: with `solver.pointwise = "independent"` the sweep's
manifold differed from `stsopt solve`'s by 0.34 rad, and learned synergies ran
without their multi-start. `solve(nlp)` now takes the same route for an NLP
whichever entry point asked.
"""

from __future__ import annotations

import numpy as np
import pytest

import stsopt
from stsopt.report.sweep import sweep
from stsopt.solver.solve import solve_route

SMALL = {"basis.n": 4, "sampling.manifold_samples": 6, "sampling.constraint_samples": 11,
         "sampling.force_samples": 5, "solver.compile": False}


@pytest.fixture(scope="module")
def table(problem):
    return problem.with_overrides({**SMALL, "variant": "pointwise", "sampling.manifold_samples": 5})


@pytest.fixture(scope="module")
def learned(problem):
    return problem.with_overrides({**SMALL, "variant": "functional", "joints.synergies": 2,
                                   "joints.synergy_starts": 2})


def test_routes(table, learned, problem):
    assert solve_route(stsopt.build(table)) == "table"
    assert solve_route(stsopt.build(table.with_overrides({"solver.pointwise": "joint"}))) == "once"
    assert solve_route(stsopt.build(learned)) == "synergies"
    nlp = stsopt.build(learned)
    assert solve_route(nlp, x0=nlp.x0) == "once"  # an explicit start: one solve of this NLP
    assert solve_route(stsopt.build(problem.with_overrides(SMALL))) == "once"


def test_a_pointwise_sweep_equals_solve_problem(table):
    result = sweep(table, {"zmp.delta": [0.05, 0.044]}, verify_samples=101)
    for point in result.points:
        _, alone = stsopt.solve_problem(table.with_overrides(point.values))
        assert alone.success and point.solution.success
        assert "(independent)" in point.solution.solver and "(independent)" in alone.solver
        np.testing.assert_allclose(point.solution.weights, alone.weights, atol=1e-7)
    # the joint table problem is another formulation with another optimum: the test can tell them apart
    _, joint = stsopt.solve_problem(table.with_overrides({"solver.pointwise": "joint", "zmp.delta": 0.044}))
    assert np.abs(joint.weights - result.points[1].solution.weights).max() > 1e-3


def test_stsopt_solve_of_a_built_table_equals_solve_problem(table):
    nlp = stsopt.build(table)
    _, alone = stsopt.solve_problem(table)
    direct = stsopt.solve(nlp)
    np.testing.assert_allclose(direct.weights, alone.weights, atol=1e-9)
    assert direct.stats["samples"] == 5


def test_a_synergy_sweep_runs_the_multi_start(learned):
    result = sweep(learned, {"zmp.delta": [0.05]}, verify_samples=101)
    point = result.points[0]
    assert len(point.solution.stats["starts"]) == 2
    _, alone = stsopt.solve_problem(learned)
    np.testing.assert_allclose(point.solution.weights, alone.weights, atol=1e-6)
    assert point.solution.nlp_objective == pytest.approx(alone.nlp_objective, rel=1e-9)


def test_a_warm_start_is_not_silently_dropped(table):
    nlp = stsopt.build(table)
    first = stsopt.solve(nlp)
    again = stsopt.solve(nlp.with_values({"zmp.delta": 0.045}), warm_start=first)
    assert again.stats["warm_start"].startswith("not used")
