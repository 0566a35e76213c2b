"""`zmp.release_margin`: the zero-force static ZMP (x_com) stays in front of the heels at every s."""

from __future__ import annotations

import numpy as np
import pytest

import stsopt
from stsopt.analysis.evaluate import evaluate_dense
from stsopt.analysis.verify import verify
from stsopt.errors import ProblemError

#: the band shifted forward so that a 2 cm heel margin fits at f_max (200 N shifts the ZMP by ~0.15 m)
RELEASE = {"variant": "conditional", "zmp.center": 0.01, "zmp.delta": 0.06, "zmp.release_margin": 0.02,
           "conditional.manifold_samples": 21, "conditional.force_samples": 21, "solver.compile": False}


@pytest.fixture(scope="module")
def released(problem):
    p = problem.with_overrides(RELEASE)
    nlp, sol = stsopt.solve_problem(p)
    return p, nlp, sol, stsopt.Manifold.from_solution(nlp, sol)


@pytest.mark.parametrize("value, message", [(-0.01, r"zmp.release_margin = -0.01: expected 0 \(off\)"),
                                            (0.25, r"zmp.release_margin = 0.25: .* below the foot length 0.2 m")])
def test_bad_margins_are_refused(problem, value, message):
    with pytest.raises(ProblemError, match=message):
        problem.with_overrides({"zmp.release_margin": value})


def test_the_rows_are_there_only_with_a_margin(problem):
    base = problem.with_overrides({**RELEASE, "zmp.release_margin": 0.0})
    assert "zmp_release" not in stsopt.build(base).rows
    nlp = stsopt.build(base.with_overrides({"zmp.release_margin": 0.02}))
    rows = nlp.rows["zmp_release"]
    np.testing.assert_allclose(nlp.lbg[rows], -0.10 + 0.02)
    assert np.all(np.isinf(nlp.ubg[rows])) and nlp.labels[rows.start].startswith("zmp_release[s=0.0000]")


def test_a_solved_manifold_keeps_the_margin_at_every_s(released):
    """Numeric Pinocchio at 2001 values of s (the rows are imposed at 41): x_com >= back edge + margin."""
    p, _, sol, manifold = released
    assert sol.success, sol.status
    com = evaluate_dense(manifold, np.linspace(0.0, 1.0, 2001))["com"][:, 0]
    assert com.min() >= -0.10 + 0.02 - 1e-4
    report = verify(manifold)
    assert report.passed and report.release_excess is not None and report.release_excess <= 1e-4
    assert any("release margin excess" in line for line in report.lines())
    # the margin is active: without it the optimum puts the zero-force ZMP closer to the heel
    _, free = stsopt.solve_problem(p.with_overrides({"zmp.release_margin": 0.0}))
    free_manifold = stsopt.Manifold.from_solution(stsopt.build(p.with_overrides({"zmp.release_margin": 0.0})), free)
    free_com = evaluate_dense(free_manifold, np.linspace(0.0, 1.0, 201))["com"][:, 0]
    assert free_com.min() < -0.10 + 0.02 - 1e-3


def test_an_impossible_margin_is_infeasible_with_a_named_row(problem):
    """The paper's band (+-0.05 m) cannot hold 200 N with the zero-force ZMP 3 cm inside the heel."""
    p = problem.with_overrides({**RELEASE, "zmp.center": 0.0, "zmp.delta": 0.05, "zmp.release_margin": 0.03})
    _, sol = stsopt.solve_problem(p)
    assert not sol.feasible
    assert any(label.startswith(("zmp_release", "zmp_band")) for label, _ in sol.worst)
