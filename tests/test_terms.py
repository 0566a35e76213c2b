"""The NLP as a loop over terms on a 1-D or 2-D sample grid (`stsopt.nlp.terms`)."""

from __future__ import annotations

import numpy as np
import pytest

import stsopt
from stsopt.nlp.terms import describe

SMALL = {"basis.n": 5, "sampling.manifold_samples": 7, "sampling.constraint_samples": 11, "sampling.force_samples": 5,
         "solver.compile": False}
SURFACE = {**SMALL, "basis.n_vertical": 2, "sampling.vertical_samples": 3, "sampling.vertical_constraint_samples": 3,
           "sampling.vertical_force_samples": 2, "conditional.manifold_samples": 7, "conditional.force_samples": 5}


@pytest.mark.parametrize("overrides, expected", [
    ({"variant": "functional"}, ["standard cost", "regularization"]),
    ({"variant": "robust"}, ["robust cost", "regularization"]),
    ({"variant": "robust", "cost.integration": "exact"}, ["robust cost (exact integral)", "regularization"]),
    ({"variant": "pointwise"}, ["robust cost"]),  # the paper builds its table from the robust cost
    ({"variant": "conditional"}, ["conditional cost", "motion terms", "regularization"]),
    ({"variant": "conditional", "joints.synergies": 2}, ["conditional cost", "motion terms", "regularization",
                                                         "synergy unit norms"]),
])
def test_the_terms_follow_the_variant(problem, overrides, expected):
    names = describe(problem.with_overrides(overrides))
    assert names[:3] == ["ZMP band", "hand radius", "lifting"] and names[-1] == "joint limits"
    assert names[3:-1] == expected


def test_the_rows_of_g_come_in_the_order_of_the_terms(problem):
    nlp = stsopt.build(problem.with_overrides({**SMALL, "variant": "conditional", "conditional.manifold_samples": 9,
                                               "conditional.force_samples": 7}))
    order = sorted(nlp.rows, key=lambda k: nlp.rows[k].start)
    assert order == ["zmp_band", "hand_radius", "lift", "lift_velocity", "lift_com"]
    assert nlp.rows["lift_com"].stop == len(nlp.labels) == nlp.g.numel()


def test_exact_com_velocity_of_a_2d_manifold_against_numeric_pinocchio(rng):
    """`conditional.com_derivative = "exact"` in 2-D (it used to be ignored there): x_com' along s_h at the
    cost points equals central differences of numeric Pinocchio's CoM along s_h."""
    import pinocchio as pin

    p = stsopt.load_problem("talos_sts_2d").with_overrides({**SURFACE, "conditional.com_derivative": "exact"})
    nlp = stsopt.build(p)
    differences = stsopt.build(p.with_overrides({"conditional.com_derivative": "differences"}))
    r, n = nlp.shape
    weights = nlp.weights(nlp.x0) + 0.05 * rng.standard_normal((r, n))
    x = nlp.complete(weights)
    exact = nlp.value_of("com_x_velocity", x)
    robot, data = nlp.robot, nlp.robot.create_data()

    def com_x(point):
        active = nlp.coordination.matrix @ weights @ nlp.basis(np.array([point]))[0]
        return float(pin.centerOfMass(robot.model, data, robot.full_configuration(nlp.coordination.joints, active))[0])

    def derivative(pt, eps=1e-6):  # central, one-sided at the ends of [0, 1]
        lo, hi = max(pt[0] - eps, 0.0), min(pt[0] + eps, 1.0)
        return (com_x(np.array([hi, pt[1]])) - com_x(np.array([lo, pt[1]]))) / (hi - lo)

    numeric = np.array([derivative(pt) for pt in nlp.cost_samples])
    np.testing.assert_allclose(exact, numeric, atol=1e-5)
    assert np.abs(differences.value_of("com_x_velocity", differences.complete(weights)) - exact).max() > 1e-4
