"""Cost terms against hand-computed values."""

from __future__ import annotations

import casadi as ca
import numpy as np

from stsopt.nlp.costs import band_violation, hinge, robust_cost, standard_cost


def test_hinge_and_softplus():
    x = np.array([-0.2, 0.0, 0.03])
    np.testing.assert_allclose(hinge(x), [0.0, 0.0, 0.03])
    eps = 0.01
    soft = hinge(x, eps)
    np.testing.assert_allclose(soft, eps * np.log1p(np.exp(x / eps)), rtol=1e-12)
    assert np.all(soft >= hinge(x))
    assert abs(hinge(np.array([0.0]), eps)[0] - eps * np.log(2)) < 1e-15


def test_robust_cost_hand_computed():
    band = (-0.05, 0.05)
    grid = np.array([[-0.07, 0.0, 0.08], [0.05, 0.06, -0.05]])
    # violations: 0.02, 0, 0.03 ; 0, 0.01, 0
    assert abs(robust_cost(grid, band, [1, 1, 1]) - (0.02**2 + 0.03**2 + 0.01**2)) < 1e-15
    assert abs(robust_cost(grid, band, [2, 0, 1]) - (2 * 0.02**2 + 0.03**2)) < 1e-15
    np.testing.assert_allclose(band_violation(grid, band)[0], [0.02**2, 0.0, 0.03**2])


def test_casadi_and_numpy_agree():
    x = ca.SX.sym("x", 2, 3)
    band = (-0.05, 0.05)
    f = ca.Function("f", [x], [robust_cost(x, band, [1, 0.5, 2], 0.003), standard_cost(ca.vec(x))])
    val = np.array([[-0.07, 0.0, 0.08], [0.05, 0.06, -0.05]])
    rob, std = f(val)
    assert abs(float(rob) - robust_cost(val, band, [1, 0.5, 2], 0.003)) < 1e-15
    assert abs(float(std) - float(np.sum(val**2))) < 1e-15
