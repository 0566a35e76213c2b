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
