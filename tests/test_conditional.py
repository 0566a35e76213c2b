"""The conditional variant: s-conditioned force weights and motion terms along s."""

from __future__ import annotations

import numpy as np
import pytest

import stsopt
from stsopt.nlp import costs
from stsopt.errors import ProblemError
from stsopt.analysis.evaluate import evaluate_dense


@pytest.fixture(scope="session")
def conditional_solved(problem):
    """The full default conditional problem (41 x 41 samples): the one full solve of this file."""
    nlp = stsopt.build(problem.with_variant("conditional"))
    solution = stsopt.solve(nlp)
    return nlp, solution, stsopt.Manifold.from_solution(nlp, solution)


SMALL = {"variant": "conditional", "conditional.manifold_samples": 11, "conditional.force_samples": 11,
         "sampling.constraint_samples": 21}


def test_weights_normalised_per_s_and_peak_at_own_force():
    s = np.linspace(0.0, 1.0, 41)
    u = np.linspace(0.0, 1.0, 41)
    w = costs.conditional_weights(s, u, 200.0, 50.0)
    assert w.shape == (41, 41)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-12)
    forces = 200.0 * u
    np.testing.assert_allclose(forces[np.argmax(w, axis=1)], 200.0 * s, atol=1e-9)  # p_j = s_i f_max on the grid
    # the Gaussian itself: ratio of two weights of one row
    i, j, k = 10, 3, 17
    expected = np.exp(-((forces[j] - s[i] * 200) ** 2 - (forces[k] - s[i] * 200) ** 2) / (2 * 50.0**2))
    assert w[i, j] / w[i, k] == pytest.approx(expected, rel=1e-12)
    # a tiny sigma does not underflow: every row keeps its nearest sample
    narrow = costs.conditional_weights(np.array([0.33]), u, 200.0, 1e-3)
    assert np.all(np.isfinite(narrow)) and narrow.max() == pytest.approx(1.0)


def test_symbolic_weights_follow_the_parameters():
    import casadi as ca

    s, u = np.linspace(0, 1, 5), np.linspace(0, 1, 7)
    f_max, sigma = ca.MX.sym("f"), ca.MX.sym("sigma")
    fn = ca.Function("w", [f_max, sigma], [costs.conditional_weights(s, u, f_max, sigma)])
    np.testing.assert_allclose(np.array(fn(150.0, 30.0)), costs.conditional_weights(s, u, 150.0, 30.0), atol=1e-14)


def test_difference_matrices_are_exact_on_quadratics():
    d1, d2 = costs.difference_matrices(9)
    s = np.linspace(0, 1, 9)
    np.testing.assert_allclose(d1 @ (3 * s**2 - s + 2), 6 * s - 1, atol=1e-10)
    np.testing.assert_allclose(d2 @ (3 * s**2 - s + 2), 6.0, atol=1e-8)
    np.testing.assert_allclose(d2 @ s**3, 6 * s, atol=1e-8)  # second order at the ends too


@pytest.mark.parametrize("overrides, message", [
    ({"variant": "conditional", "cost.kind": "robust"}, "cost.kind = 'robust'"),
    ({"variant": "conditional", "conditional.force_sigma": 0.0}, "conditional.force_sigma = 0.0"),
    ({"variant": "conditional", "conditional.manifold_samples": 3}, "conditional.manifold_samples = 3"),
    ({"variant": "conditional", "conditional.com_velocity": -1.0}, "conditional.com_velocity = -1.0"),
    ({"variant": "conditional", "conditional.com_derivative": "ad"}, "conditional.com_derivative = 'ad'"),
    ({"variant": "pointwise", "cost.kind": "conditional"}, "variant = 'pointwise'"),
    ({"variant": "conditional", "cost.force_weights": [1.0] * 41}, "cost.force_weights"),
    ({"variant": "conditional", "conditional.force_model": "empirical"}, "conditional.force_model = 'empirical'"),
    ({"variant": "conditional", "conditional.latency": -0.01}, "conditional.latency = -0.01: expected a latency [s] in [0, 2]"),
    ({"variant": "conditional", "conditional.latency": 5.0}, "conditional.latency = 5.0"),
    ({"variant": "conditional", "conditional.profile_peaks": [200.0, 100.0]}, "conditional.profile_peaks = [200.0"),
    ({"variant": "conditional", "conditional.profile_peaks": [0.0, 100.0]}, "M_min < M_max"),
    ({"variant": "conditional", "conditional.profile_peaks": [100.0]}, "conditional.profile_peaks = [100.0]"),
    ({"variant": "conditional", "conditional.profile_rise_times": [2.0, 2.0]}, "h_min < h_max"),
    ({"variant": "conditional", "conditional.profile_rise_times": [1.0, 100.0]}, "conditional.profile_rise_times"),
])
def test_settings_are_validated(problem, overrides, message):
    with pytest.raises(ProblemError, match=message.replace("(", r"\(").replace("[", r"\[")):
        problem.with_overrides(overrides)


def test_variant_defaults(problem):
    p = problem.with_variant("conditional")
    assert p.cost_kind == "conditional"
    assert (p.manifold_samples, p.force_samples) == (41, 41)
    assert p.conditional.force_sigma == 50.0
    assert (p.conditional.com_velocity, p.conditional.com_acceleration, p.conditional.joint_velocity) == (1.0, 0.01,
                                                                                                         1e-3)
    assert (problem.manifold_samples, problem.force_samples) == (21, 21)  # the paper's variants keep theirs


def test_sigma_and_motion_weights_are_values_not_structure(problem):
    p = problem.with_overrides(SMALL)
    nlp = stsopt.build(p)
    wide = nlp.with_values({"conditional.force_sigma": 400.0, "conditional.com_velocity": 0.0})
    assert wide.structure == nlp.structure
    # the default posture at every control point: one posture for every s, so the motion terms
    # vanish and the cost is the weighted band violation of x_com + p_j z_hand / (m g) (numeric
    # Pinocchio, the weights of the formula written out here)
    import pinocchio as pin

    x = nlp.x0
    robot = nlp.robot
    q = robot.place_root(robot.q_default)
    data = robot.create_data()
    com_x = float(pin.centerOfMass(robot.model, data, q)[0])
    pin.framesForwardKinematics(robot.model, data, q)
    hand_z = float(np.mean([data.oMf[robot.frame_id(h)].translation[2] for h in p.robot.hands]))
    mass = sum(i.mass for i in robot.model.inertias)
    s = np.linspace(0.0, 1.0, p.conditional.manifold_samples)
    forces = np.linspace(0.0, p.force.f_max, p.conditional.force_samples)
    zmp = com_x + forces * hand_z / (mass * 9.81)
    lo, hi = p.zmp.band
    violation = np.maximum(zmp - hi, 0.0) ** 2 + np.maximum(lo - zmp, 0.0) ** 2  # one row, the same for all s
    for problem_nlp, sigma in ((nlp, p.conditional.force_sigma), (wide, 400.0)):
        w = np.exp(-((forces[None, :] - s[:, None] * p.force.f_max) ** 2) / (2 * sigma**2))
        w /= w.sum(axis=1, keepdims=True)
        assert problem_nlp.cost(x) == pytest.approx(float(np.sum(w * violation[None, :])), rel=1e-6)
    assert abs(nlp.cost(x) - wide.cost(x)) > 1e-3 * nlp.cost(x)  # sigma matters at this posture
    with pytest.raises(ProblemError, match="conditional.manifold_samples"):
        nlp.with_values({"conditional.manifold_samples": 13})


def test_lifted_and_direct_forms_agree(problem):
    p = problem.with_overrides(SMALL)
    lifted, direct = stsopt.build(p), stsopt.build(p.with_overrides({"solver.lifted": False}))
    rng = np.random.default_rng(3)
    w = lifted.weights(lifted.x0) + 0.02 * rng.standard_normal(lifted.shape)
    assert lifted.cost(lifted.complete(w)) == pytest.approx(direct.cost(direct.complete(w)), rel=1e-10)
    assert lifted.max_violation(lifted.complete(w)) == pytest.approx(direct.max_violation(direct.complete(w)),
                                                                     abs=1e-12)


def test_exact_and_difference_derivatives_give_the_same_optimum(problem):
    """Differences are O(h^2): 7% apart at 11 samples, 2e-4 at the default 41; 21 here."""
    p = problem.with_overrides({**SMALL, "conditional.manifold_samples": 21})
    sols = {kind: stsopt.solve(stsopt.build(p.with_overrides({"conditional.com_derivative": kind})))
            for kind in ("differences", "exact")}
    assert all(s.success for s in sols.values())
    assert sols["exact"].objective == pytest.approx(sols["differences"].objective, rel=0.02)


def test_conditional_manifold_verifies_densely(conditional_solved):
    nlp, solution, manifold = conditional_solved
    assert solution.success, solution.status
    assert manifold.variant == "conditional"
    report = stsopt.verify(manifold, samples=2001)
    assert report.passed, report.lines()


def test_difference_com_velocity_matches_pinocchio(conditional_solved):
    """The NLP's x_com'(s_i) (differences on the 41-sample grid) against central differences
    of numeric Pinocchio CoMs at s_i +- 1e-5 (one-sided at the ends)."""
    nlp, solution, manifold = conditional_solved
    s = nlp.cost_samples
    eps = 1e-5
    lo, hi = np.clip(s - eps, 0, 1), np.clip(s + eps, 0, 1)
    numeric = (evaluate_dense(manifold, hi)["com"][:, 0] - evaluate_dense(manifold, lo)["com"][:, 0]) / (hi - lo)
    fd = nlp.value_of("com_x_velocity", solution.x)
    assert np.max(np.abs(fd - numeric)) < 2e-3, np.max(np.abs(fd - numeric))
    assert np.max(np.abs(numeric)) > 0.02  # the check compares something that moves


def _com_velocity_at_zero(manifold, eps=1e-5):
    com = evaluate_dense(manifold, np.array([0.0, eps]))["com"][:, 0]
    return (com[1] - com[0]) / eps


def test_conditional_starts_slowly(conditional_solved, functional_solved):
    """The motion terms cut x_com'(0), the step that excites the ankle sway in simulation."""
    v_cond = _com_velocity_at_zero(conditional_solved[2])
    v_func = _com_velocity_at_zero(functional_solved[2])
    assert abs(v_cond) < 0.5 * abs(v_func), (v_cond, v_func)


def test_the_bundled_talos_problem_defaults_to_the_conditional_variant():
    """It won the MuJoCo ensemble (docs/simulation.md); the paper's variants stay for reproduction."""
    default = stsopt.load_problem("talos_sts")
    assert default.variant == "conditional"
    assert default.with_variant("robust").cost_kind == "robust"


# the profiles force model -------------------------------------------------

GRID = np.linspace(0.0, 1.0, 41)


def profile_rows(latency, **kw):
    args = dict(f_max=200.0, peaks=(100.0, 200.0), rise_times=(1.0, 4.0), sigma=50.0)
    args.update(kw)
    return costs.profile_weights(GRID, GRID, args["f_max"], latency, args["peaks"], args["rise_times"],
                                 args["sigma"])


@pytest.mark.parametrize("latency", [0.0, 0.05, 0.3])
def test_profile_rows_sum_to_one(latency):
    w = profile_rows(latency)
    assert w.shape == (41, 41) and np.all(w >= 0.0)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-12)


def test_profile_weights_without_latency_sit_at_the_own_force():
    w = profile_rows(0.0)
    forces, spacing = 200.0 * GRID, 200.0 / 40
    for i, s in enumerate(GRID):  # every row's mass within one force spacing of s f_max
        near = np.abs(forces - s * 200.0) <= spacing + 1e-9
        assert w[i, near].sum() == pytest.approx(1.0, abs=1e-12), i


def test_latency_moves_the_expected_force_up_at_small_s():
    forces = 200.0 * GRID
    means = [float(np.mean((profile_rows(latency) @ forces)[:4])) for latency in (0.0, 0.05, 0.1, 0.2)]
    assert all(b > a for a, b in zip(means, means[1:])), means
    assert means[-1] > np.mean(forces[:4])  # above s f_max: the pull rises after the measurement


def test_profile_rows_no_pull_reaches_keep_the_gaussian():
    w = profile_rows(0.05, f_max=400.0)  # the pulls peak at 200 N: s > 0.5 is never measured
    gauss = costs.conditional_weights(GRID, GRID, 400.0, 50.0)
    np.testing.assert_allclose(w[GRID > 0.52], gauss[GRID > 0.52], atol=1e-14)
    assert not np.allclose(w[5], gauss[5])


def test_the_profile_is_the_simulated_pull():
    from stsopt.sim.human import HumanForce  # the test may import both rooms

    human = HumanForce(peak=150.0, rise_time=2.0)
    t = np.linspace(0.0, 4.0, 9)
    expected = 150.0 * np.sin(np.pi * t / 4.0)
    np.testing.assert_allclose(costs.human_pull(t, 150.0, 2.0), expected, atol=1e-12)
    assert costs.human_pull(np.array([-0.1, 4.1]), 150.0, 2.0).tolist() == [0.0, 0.0]
    assert human.peak == 150.0


def test_profiles_variant_solves_verifies_and_latency_is_a_value(problem):
    from stsopt.nlp import parameters as params

    p = problem.with_overrides({**SMALL, "conditional.force_model": "profiles"})
    nlp = stsopt.build(p)
    assert params.structure_key(p)["conditional"]["force_model"] == "profiles"
    assert params.structure_key(p) != params.structure_key(problem.with_overrides(SMALL))
    np.testing.assert_allclose(nlp.layout.unpack(nlp.p_value)["conditional.weights"].reshape(11, 11),
                               params.profile_weight_matrix(p), atol=0)
    later = nlp.with_values({"conditional.latency": 0.3, "force.f_max": 250.0})
    assert later.structure == nlp.structure and later.cost(nlp.x0) != nlp.cost(nlp.x0)
    solution = stsopt.solve(nlp)
    assert solution.success, solution.status
    report = stsopt.verify(stsopt.Manifold.from_solution(nlp, solution), samples=501)
    assert report.passed, report.lines()
