"""Solving the default Talos problem: dense verification and the paper's qualitative result."""

from __future__ import annotations

import numpy as np
import pytest

import stsopt


@pytest.mark.slow
def test_robust_manifold_verifies_densely(robust_solved):
    nlp, solution, manifold = robust_solved
    assert solution.success, solution.status
    report = stsopt.verify(manifold, samples=2001)
    assert report.passed, report.lines()
    assert report.zmp_excess <= 1e-3 and report.hand_excess <= 1e-3
    assert report.limit_violation <= 1e-12


@pytest.mark.slow
def test_robust_zmp_anticipates_the_force(robust_solved):
    """Paper Fig. 3b: the robust ZMP sits near -delta at s = 0 and near +delta at s = 1."""
    _, _, manifold = robust_solved
    report = stsopt.verify(manifold, samples=201)
    delta = manifold.delta
    assert abs(report.zmp_start + delta) < 0.1 * delta
    assert abs(report.zmp_end - delta) < 0.1 * delta


@pytest.mark.slow
def test_functional_zmp_stays_near_zero(functional_solved):
    nlp, solution, manifold = functional_solved
    assert solution.success, solution.status
    report = stsopt.verify(manifold, samples=2001)
    assert report.passed, report.lines()
    assert max(abs(report.zmp_min), abs(report.zmp_max)) < 0.1 * manifold.delta


@pytest.mark.slow
def test_robust_cost_beats_functional_on_the_robust_objective(robust_solved, functional_solved):
    """The functional solution is feasible for the robust NLP (same constraints), so the
    robust optimum must not be worse on the robust cost: a second point as a check."""
    nlp_r, sol_r, _ = robust_solved
    _, sol_f, _ = functional_solved
    x_f = nlp_r.complete(sol_f.weights)
    assert nlp_r.max_violation(x_f) < 1e-6
    f_of_functional = nlp_r.cost(x_f)
    assert sol_r.objective <= f_of_functional + 1e-9
    assert sol_r.objective < 0.9 * f_of_functional


@pytest.mark.slow
def test_objective_matches_an_independent_numeric_evaluation(robust_solved):
    """The robust cost recomputed from numeric Pinocchio at the cost samples."""
    from stsopt.nlp.costs import robust_cost
    from stsopt.analysis.verify import evaluate_dense
    from stsopt.model.zmp import zmp_simplified

    nlp, solution, manifold = robust_solved
    s = nlp.cost_samples
    dense = evaluate_dense(manifold, s)
    mass = nlp.kinematics.mass
    hz = dense["hands"][:, :, 2].mean(axis=1)
    grid = zmp_simplified(dense["com"][:, :1], hz[:, None], nlp.force_samples[None, :], mass)
    expected = robust_cost(grid, manifold.band, np.ones(len(nlp.force_samples)))
    assert solution.objective == pytest.approx(expected, rel=1e-9, abs=1e-12)


@pytest.mark.slow
def test_hand_and_joint_constraints_hold_on_the_samples(robust_solved):
    nlp, solution, _ = robust_solved
    assert solution.max_violation < 1e-6


def test_sample_wise_limits_option_builds_constraint_rows(problem):
    p = problem.with_overrides({"variant": "functional", "limits.mode": "samples", "basis.n": 4,
                                "sampling.constraint_samples": 6, "sampling.manifold_samples": 6})
    nlp = stsopt.build(p)
    assert np.all(np.isinf(nlp.lbx)) and any(lbl.startswith("joint_limit[") for lbl in nlp.labels)
    sol = stsopt.solve(nlp)
    assert sol.success


def test_pointwise_table_has_one_posture_per_sample(problem):
    p = problem.with_overrides({"variant": "pointwise", "sampling.manifold_samples": 6})
    nlp = stsopt.build(p)
    assert nlp.basis.kind == "table" and nlp.basis.n == 6
    sol = stsopt.solve(nlp)
    assert sol.success
    m = stsopt.Manifold.from_solution(nlp, sol)
    np.testing.assert_allclose(m.coordinates(np.linspace(0, 1, 6)), sol.weights.T, atol=1e-15)


@pytest.mark.parametrize("overrides", [
    {"basis.kind": "rbf", "basis.n": 6},
    {"zmp.model": "full", "force.vertical_ratio": -0.3},
    {"cost.smoothing": 0.002, "cost.force_weights": [1, 2, 3, 2, 1]},
])
def test_variants_of_the_problem_solve_and_verify(problem, overrides):
    base = {"variant": "robust", "basis.n": 6, "sampling.manifold_samples": 11,
            "sampling.constraint_samples": 41, "sampling.force_samples": 5}
    p = problem.with_overrides({**base, **overrides})
    nlp = stsopt.build(p)
    sol = stsopt.solve(nlp)
    assert sol.success, sol.status
    assert sol.max_violation <= p.solver.tolerance
    report = stsopt.verify(stsopt.Manifold.from_solution(nlp, sol), samples=501)
    # the dense check at its own default tolerances (ZMP, hands, soles 1 mm; limits 1e-12 rad) must pass
    assert report.passed, report.lines()
    assert report.limit_violation <= 1e-12
    # between the 41 constraint samples the excess is small: measured (issue 19) 1.2e-5 m (rbf),
    # 2.4e-5 m (full ZMP model), 1.8e-5 m (smoothing) for the ZMP and <= 1.3e-6 m for the hands, the
    # same at 2001 samples; the bounds leave a factor of 4 to 8 for other platforms' rounding
    assert report.zmp_excess < 1e-4, report.zmp_excess
    assert report.hand_excess < 1e-5, report.hand_excess


def test_pointwise_independent_solves_match_the_joint_table(problem):
    """The default pointwise path solves one NLP per sample; each entry is feasible on its own."""
    p = problem.with_overrides({"variant": "pointwise", "sampling.manifold_samples": 5})
    nlp, sol = stsopt.solve_problem(p)
    assert sol.success
    assert nlp.max_violation(sol.x) < 1e-6
    # independent entries: a table on s = 0, 0.5, 1 has the entries of the table on s = 0, 0.25, ..., 1
    coarse_nlp, coarse = stsopt.solve_problem(p.with_overrides({"sampling.manifold_samples": 3}))
    assert coarse.success
    np.testing.assert_allclose(coarse.weights, sol.weights[:, ::2], atol=1e-6)
    joint_nlp, joint = stsopt.solve_problem(p.with_overrides({"solver.pointwise": "joint"}))
    assert joint.success
    # the robust objective decomposes over the entries, so both paths reach the same optimum value:
    # measured (issue 19) 0.0188049060 both, relative difference 6e-10 (IPOPT tol 1e-8); rel 1e-6 is
    # well above that and far below any change of the solution. The tables themselves can differ
    # (by up to 0.34 rad here: the optimum is not unique), so only the objective is compared.
    assert sol.objective == pytest.approx(joint.objective, rel=1e-6)
