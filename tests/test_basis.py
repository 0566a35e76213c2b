"""Basis functions: partition of unity, non-negativity, end points, convex hull, derivatives."""

from __future__ import annotations

import numpy as np
import pytest

from stsopt.manifold.basis import Basis

S = np.linspace(0.0, 1.0, 2001)
KINDS = [("bernstein", 11), ("bernstein", 2), ("rbf", 11), ("table", 21)]


@pytest.mark.parametrize("kind,n", KINDS)
def test_partition_of_unity_and_non_negative(kind, n):
    phi = Basis(kind, n)(S)
    assert phi.shape == (len(S), n)
    np.testing.assert_allclose(phi.sum(axis=1), 1.0, atol=1e-13)
    assert phi.min() >= 0.0


def test_bernstein_interpolates_end_points():
    phi = Basis("bernstein", 11)(np.array([0.0, 1.0]))
    np.testing.assert_allclose(phi[0], np.eye(11)[0], atol=1e-15)
    np.testing.assert_allclose(phi[1], np.eye(11)[-1], atol=1e-15)


def test_bernstein_matches_closed_form():
    s = 0.3
    phi = Basis("bernstein", 4)(s)[0]
    expected = [(1 - s) ** 3, 3 * s * (1 - s) ** 2, 3 * s**2 * (1 - s), s**3]
    np.testing.assert_allclose(phi, expected, atol=1e-15)


def test_table_interpolates_its_entries():
    basis = Basis("table", 5)
    np.testing.assert_allclose(basis(np.linspace(0, 1, 5)), np.eye(5), atol=1e-15)
    np.testing.assert_allclose(basis(0.125)[0], [0.5, 0.5, 0, 0, 0], atol=1e-15)


@pytest.mark.parametrize("kind,n", KINDS)
def test_random_control_polygon_inside_limits_stays_inside(kind, n, rng):
    lo, hi = -0.7, 1.3
    basis = Basis(kind, n)
    for _ in range(50):
        w = rng.uniform(lo, hi, size=(n, 3))
        w[rng.integers(n)] = hi  # touch the limit
        curve = basis(S) @ w
        assert curve.min() >= lo - 1e-12 and curve.max() <= hi + 1e-12


@pytest.mark.parametrize("kind,n", [("bernstein", 11), ("bernstein", 2), ("rbf", 7)])
def test_derivative_matches_finite_differences(kind, n):
    basis = Basis(kind, n)
    s = np.linspace(0.05, 0.95, 37)
    h = 1e-6
    fd = (basis(s + h) - basis(s - h)) / (2 * h)
    np.testing.assert_allclose(basis.derivative(s), fd, atol=1e-6)


def test_out_of_range_s_is_refused():
    with pytest.raises(ValueError, match="expected values in"):
        Basis("bernstein", 5)(1.5)
    with pytest.raises(ValueError):
        Basis("bernstein", 5)(np.nan)


@pytest.mark.parametrize("kind,n", [("bernstein", 2), ("bernstein", 11), ("rbf", 6), ("table", 1),
                                    ("table", 2), ("table", 21)])
def test_symbolic_basis_equals_numeric_basis(kind, n):
    """Basis.symbolic (CasADi, what the C export compiles) gives the NumPy values, derivatives included."""
    import casadi as ca

    basis = Basis(kind, n)
    s_sym = ca.SX.sym("s")
    phi, dphi = basis.symbolic(s_sym)
    # dense grid, the nodes and midpoints of the table, random values
    s = np.concatenate([np.linspace(0, 1, 1001), np.linspace(0, 1, 2 * n + 1),
                        np.random.default_rng(0).uniform(0, 1, 200)])
    fn = ca.Function("phi", [s_sym], [ca.vertcat(*phi), ca.vertcat(*dphi)]).map(len(s))
    values, derivatives = (np.array(v).T for v in fn(s[None, :]))
    np.testing.assert_allclose(values, basis(s), rtol=0, atol=1e-12)
    np.testing.assert_allclose(derivatives, basis.derivative(s), rtol=0, atol=1e-12 * max(1, n))


@pytest.mark.parametrize("kind,n", KINDS + [("table", 1)])
def test_one_sample_equals_the_vectorised_evaluation(kind, n, rng):
    """A single s (the controller's call) takes the scalar path; it gives the array path's values."""
    basis = Basis(kind, n)
    s = np.concatenate([rng.uniform(0, 1, 50), np.linspace(0, 1, n)])
    np.testing.assert_allclose(np.vstack([basis(x) for x in s]), basis(s), rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.vstack([basis.derivative(x) for x in s]), basis.derivative(s),
                               rtol=0, atol=1e-13)


def test_bernstein_coefficients_are_exact_integers():
    """Degree 30: binomial coefficients up to 155117520 (math.comb, no floating-point gamma)."""
    phi = Basis("bernstein", 31)(0.5)[0]
    from math import comb

    np.testing.assert_array_equal(phi, [comb(30, k) * 0.5**30 for k in range(31)])
