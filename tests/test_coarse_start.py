"""The coarse start of a 2-D solve (`stsopt.solver.coarse`, issue 24).

Independent checks: the start it hands to the full NLP satisfies the full NLP's lifting equalities
(evaluated by the NLP's own functions) and carries the coarse multipliers row by row; the solve it
starts reaches an optimum no worse than a cold solve of the same NLP and verifies on 201 x 41 points
with numeric Pinocchio (the shipped problem's solve in `tests/test_surface.py` runs through it too).
"""

from __future__ import annotations

import numpy as np
import pytest

import stsopt
from conftest import shipped_entry_at_own_values
from stsopt.errors import ProblemError
from stsopt.solver import coarse

SURFACE = "talos_sts_2d"


@pytest.fixture(scope="module")
def robust_2d():
    # memory off: a stored solution (the default's memory start) takes precedence over the coarse start
    problem = stsopt.load_problem(SURFACE).with_overrides({"variant": "robust", "solver.memory": False})
    return stsopt.build(problem), stsopt.build(coarse.coarse_problem(problem))


@pytest.mark.parametrize("overrides, expected", [
    ({"variant": "robust"}, True),
    ({"variant": "functional"}, True),
    ({"variant": "conditional"}, False),  # "auto": the motion terms make the coarse solve as costly
    ({"variant": "conditional", "solver.coarse_start": True}, True),
    ({"variant": "robust", "solver.coarse_start": False}, False),
    ({"variant": "robust", "sampling.vertical_constraint_samples": 3}, False),  # nothing to leave out
])
def test_which_solves_start_coarse(overrides, expected):
    nlp = stsopt.build(stsopt.load_problem(SURFACE).with_overrides(overrides))
    assert coarse.uses_coarse_start(nlp) is expected


def test_one_dimensional_and_edited_nlps_start_as_before():
    assert not coarse.uses_coarse_start(stsopt.build(stsopt.load_problem("talos_sts")))
    nlp = stsopt.build(stsopt.load_problem(SURFACE).with_overrides({"variant": "robust"}))
    nlp.add_cost(1e-6 * nlp.x[0] ** 2, name="user_term")  # the coarse NLP could not hold it
    assert not coarse.uses_coarse_start(nlp)


@pytest.mark.parametrize("value", ["yes", 1, 0.5])
def test_the_setting_is_checked(value):
    with pytest.raises(ProblemError, match="solver.coarse_start"):
        stsopt.load_problem(SURFACE).with_overrides({"solver.coarse_start": value})


def test_the_coarse_nlp_has_the_cost_grid_columns_only(robust_2d):
    full, small = robust_2d
    assert set(np.unique(small.constraint_samples[:, 1])) == set(np.unique(full.cost_samples[:, 1]))
    assert len(np.unique(full.constraint_samples[:, 1])) == full.problem.sampling.vertical_constraint_samples
    np.testing.assert_array_equal(small.p_value[:4], full.p_value[:4])  # the same values (band, f_max)
    assert small.problem.solver.coarse_start is False and small.basis.n == full.basis.n


def test_start_from_is_consistent_and_maps_multipliers_by_label(robust_2d, rng):
    full, small = robust_2d
    assert len(set(full.labels)) == len(full.labels) and set(small.labels) <= set(full.labels)
    r, n = small.shape
    lo, hi = small.lbx[: r * n], small.ubx[: r * n]
    weights = (lo + rng.uniform(0.2, 0.8, r * n) * (hi - lo)).reshape(n, r).T
    lam_g = rng.normal(size=small.g.numel())
    lam_x = rng.normal(size=small.x.numel())
    fake = stsopt.Solution(x=small.complete(weights), weights=weights, status="Solve_Succeeded",
                           solver_success=True, feasible=True, iterations=1, objective=0.0, max_violation=0.0,
                           build_time=0.0, solve_time=0.0, solver="ipopt",
                           multipliers={"lam_x": lam_x, "lam_g": lam_g})
    x, start_lam_x, start_lam_g = coarse.start_from(small, fake, full)
    np.testing.assert_array_equal(full.weights(x), weights)
    _, g = full.evaluate(x)
    np.testing.assert_allclose(g[full.rows["lift"]], 0.0, atol=1e-12)  # the lifted part is W's own
    row = {label: i for i, label in enumerate(small.labels)}
    for i, label in enumerate(full.labels):
        assert start_lam_g[i] == (lam_g[row[label]] if label in row else 0.0)
    np.testing.assert_array_equal(start_lam_x[: r * n], lam_x[: r * n])
    assert not start_lam_x[r * n:].any()


@pytest.fixture(scope="module")
def both_starts(robust_2d):
    full, _ = robust_2d
    started = stsopt.solve(full)
    cold = stsopt.solve(full.with_values({"solver.coarse_start": False}))
    return full, started, cold


def test_the_started_optimum_is_no_worse_than_the_cold_one(both_starts):
    full, started, cold = both_starts
    assert started.success and cold.success
    assert "from the coarse NLP" in started.stats["coarse_start"] and "coarse_start" not in cold.stats
    assert started.nlp_objective <= cold.nlp_objective * (1.0 + 1e-6)
    assert started.objective <= cold.objective * (1.0 + 1e-6)
    # the time and iterations of the coarse solve are counted
    assert started.solve_time >= started.stats["coarse_solve_time"] > 0.0
    assert started.iterations > started.stats["coarse_iterations"] > 0


def test_the_started_manifold_verifies_on_201_by_41_points(both_starts):
    full, started, _ = both_starts
    report = stsopt.verify(stsopt.Manifold.from_solution(full, started), samples=201, vertical_samples=41)
    assert report.samples == 201 * 41
    assert report.passed, report.lines()


def test_a_failed_start_falls_back_to_a_cold_solve(robust_2d):
    full, _ = robust_2d
    solution = stsopt.solve(full, options={"ipopt.max_iter": 2})  # the coarse solve cannot finish
    assert solution.stats["coarse_start"].startswith("cold: the coarse solve failed")
    assert not solution.success and solution.iterations == 2 + solution.stats["coarse_iterations"]


def test_the_shipped_solution_is_the_started_optimum(both_starts):
    """The shipped store's entry for this problem (what the default memory starts from) is no worse than
    the coarse-started solve: an entry from before the coarse start (2026-12-18) sat in a local optimum
    0.12 % above it, and every memory solve near it ended there."""
    full, started, _ = both_starts
    assert shipped_entry_at_own_values(full).objective <= started.nlp_objective * (1.0 + 1e-6)
