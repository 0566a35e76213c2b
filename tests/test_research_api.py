"""Builder API for research terms: derivatives along s, CoM and hands at s, slack variables,
constraints along s that verify checks densely, a label for a user variant."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

import stsopt

SMALL = {"variant": "functional", "basis.n": 5, "sampling.manifold_samples": 6, "sampling.constraint_samples": 11,
         "solver.compile": False}


@pytest.fixture(scope="module")
def small(problem):
    return problem.with_overrides(SMALL)


def _value(nlp, expr, x):
    return np.array(ca.Function("v", [nlp.x], [expr])(x)).ravel()


@pytest.mark.parametrize("kind", ["bernstein", "rbf"])
def test_derivatives_along_s_match_finite_differences(small, kind, rng):
    nlp = stsopt.build(small.with_overrides({"basis.kind": kind}))
    x = nlp.x0 + 0.1 * rng.standard_normal(nlp.x0.shape)
    h = 1e-4
    for s in (0.2, 0.5, 0.83):
        q = [_value(nlp, nlp.active_at(t), x) for t in (s - h, s, s + h)]
        d1 = _value(nlp, nlp.active_at(s, derivative=1), x)
        d2 = _value(nlp, nlp.active_at(s, derivative=2), x)
        np.testing.assert_allclose(d1, (q[2] - q[0]) / (2 * h), atol=1e-6)
        np.testing.assert_allclose(d2, (q[2] - 2 * q[1] + q[0]) / h**2, atol=2e-3)


def test_com_and_hands_at_s_match_pinocchio(small, rng):
    nlp = stsopt.build(small)
    x = nlp.x0 + 0.05 * rng.standard_normal(nlp.x0.shape)
    robot = nlp.robot
    data = robot.model.createData()
    for s in (0.0, 0.4, 1.0):
        q_active = _value(nlp, nlp.active_at(s), x)
        q = robot.full_configuration(nlp.coordination.joints, q_active)
        np.testing.assert_allclose(_value(nlp, nlp.com_at(s), x), pin.centerOfMass(robot.model, data, q), atol=1e-10)
        pin.framesForwardKinematics(robot.model, data, q)
        expected = np.column_stack([data.oMf[robot.frame_id(h)].translation for h in small.robot.hands])
        hands = np.array(ca.Function("h", [nlp.x], [nlp.hands_at(s)])(x))
        np.testing.assert_allclose(hands, expected, atol=1e-10)


def test_slack_variables_survive_the_solve(small):
    nlp = stsopt.build(small)
    knees = [nlp.coordination.joint_names.index(n) for n in ("leg_left_4_joint", "leg_right_4_joint")]
    slack = nlp.add_variable(1, lower=0.0, upper=1.0, x0=0.5, name="knee_slack")
    # ask for a bent knee at s = 1 that the slack may relax at a price
    nlp.add_constraint(nlp.active_at(1.0)[knees] + slack, 1.2, ca.inf, name="knee_bent")
    nlp.add_cost(10.0 * slack**2, name="slack_price")
    sol = stsopt.solve(nlp)
    assert sol.success, sol.status
    value = sol.x[nlp.variable_slice("knee_slack")]
    knee = stsopt.Manifold.from_solution(nlp, sol).active(1.0)[knees]
    assert value.shape == (1,) and 0.0 <= value[0] <= 1.0
    assert np.all(knee + value[0] >= 1.2 - 1e-6)  # the constraint holds with the slack the solver chose
    again = nlp.complete(sol.weights, user=sol.x)
    np.testing.assert_allclose(again, sol.x, atol=1e-12)
    moved = nlp.with_values({"zmp.delta": 0.045})
    assert moved.lbx[nlp.variable_slice("knee_slack")][0] == 0.0 and moved.ubx[-1] == 1.0
    with pytest.raises(stsopt.ProblemError, match="already used"):
        nlp.add_variable(2, name="knee_slack")


def test_constraints_along_s_are_verified_densely(small, tmp_path):
    nlp = stsopt.build(small)
    nlp.label = "com_high"

    def com_height(q, com, hands, s):
        return com[2] - 0.02 * s  # the CoM stays above 0.80 m + 0.02 s

    nlp.add_constraint_along_s(com_height, 0.80, ca.inf, name="com_height")
    sol = stsopt.solve(nlp)
    assert sol.success, sol.status
    manifold = stsopt.Manifold.from_solution(nlp, sol)
    path = manifold.save(tmp_path / "m.json")
    loaded = stsopt.load_manifold(path)
    assert loaded.label == "com_high" and [c["name"] for c in loaded.user_constraints] == ["com_height"]
    report = stsopt.verify(loaded, samples=401)
    assert "com_height" in report.user_excess and report.user_excess["com_height"] <= 1e-3
    assert any("com_height" in line for line in report.lines())
    # a tighter bound than the solve had: the same manifold must now fail, through the stored function
    tight = stsopt.Manifold({**loaded.payload, "user_constraints": [
        {**loaded.user_constraints[0], "lower": [0.95]}]})
    bad = stsopt.verify(tight, samples=401)
    assert not bad.passed and bad.user_excess["com_height"] > 0.05


@pytest.mark.parametrize("lower, upper", [(np.nan, 1.0), (1.0, 0.5), (np.inf, np.inf), (-np.inf, -np.inf)])
def test_bounds_that_leave_nothing_are_refused(small, lower, upper):
    nlp = stsopt.build(small)
    with pytest.raises(stsopt.ProblemError, match="bound"):
        nlp.add_constraint_along_s(lambda q, com, hands, s: com[2], lower, upper, name="bad")
    with pytest.raises(stsopt.ProblemError, match="bound"):
        nlp.add_variable(1, lower=lower, upper=upper, name="bad")
