"""Cost terms: the standard ZMP cost (paper eq. 5) and the robust cost (eq. 6).

Both work on NumPy arrays and CasADi expressions (pass ``xp=casadi`` or
``xp=numpy``-like namespace through :func:`hinge`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def hinge(x, smoothing: float = 0.0):
    """ReLU max(x, 0), or its softplus smoothing of width ``smoothing`` [m].

    softplus_eps(x) = max(x, 0) + eps * log(1 + exp(-|x| / eps)); it tends to
    the ReLU as eps -> 0 and is never below it (at x = 0 it is eps * log 2).
    """
    numeric = isinstance(x, (np.ndarray, float, int, np.floating))
    fmax, fabs, log1p, exp = ((np.maximum, np.abs, np.log1p, np.exp) if numeric
                              else (ca.fmax, ca.fabs, ca.log1p, ca.exp))
    if isinstance(smoothing, (int, float)) and smoothing == 0.0:  # a CasADi symbol is always smooth
        return fmax(x, 0.0)
    return fmax(x, 0.0) + smoothing * log1p(exp(-fabs(x) / smoothing))


def standard_cost(zmp_own, center: float = 0.0):
    """Sum over manifold samples of (ZMP - centre)^2 [m^2] (eq. 5)."""
    d = zmp_own - center
    return ca.sumsqr(d) if not isinstance(d, np.ndarray) else float(np.sum(d**2))


def band_violation(zmp_values, band: tuple[float, float], smoothing: float = 0.0):
    """Squared hinge violation of the band per entry [m^2]."""
    lo, hi = band
    return hinge(zmp_values - hi, smoothing) ** 2 + hinge(lo - zmp_values, smoothing) ** 2


def robust_cost(zmp_grid, band: tuple[float, float], weights, smoothing: float = 0.0):
    """Robust cost [m^2] (eq. 6) summed over manifold samples.

    Args:
        zmp_grid: static ZMP, rows = manifold samples s_i, columns = force samples p_j.
        band: (delta_minus, delta_plus) [m].
        weights: weight of each force sample (columns), e.g. all ones (paper)
            or a probability of each human behaviour; numbers or a CasADi column.
        smoothing: softplus width [m]; 0 = exact ReLU.
    """
    v = band_violation(zmp_grid, band, smoothing)
    if isinstance(weights, (ca.MX, ca.SX)):
        return ca.sum1(ca.mtimes(v, ca.vec(weights)))
    w = np.asarray(weights, dtype=float).reshape(-1, 1)
    if isinstance(v, np.ndarray):
        return float(np.sum(v @ w))
    return ca.sum1(ca.mtimes(v, ca.DM(w)))


def _relu_cube(x):
    numeric = isinstance(x, (np.ndarray, float, int, np.floating))
    return (np.maximum(x, 0.0) if numeric else ca.fmax(x, 0.0)) ** 3


def robust_cost_exact(a, b, band: tuple[float, float], f_max: float, spacing: float):
    """Robust cost with the force sum replaced by its exact integral over [0, f_max].

    For a ZMP affine in the force, z(p) = a + b p (b != 0),
    integral_0^F relu(z(p) - hi)^2 dp = (relu(a + b F - hi)^3 - relu(a - hi)^3) / (3 b),
    and the same for the lower edge. The integral is divided by ``spacing``
    (the force-sample spacing f_max / (P - 1)) so it is on the scale of the
    sampled sum it replaces. Twice continuously differentiable in (a, b).

    Args:
        a: ZMP at zero force per manifold sample [m].
        b: ZMP slope per manifold sample [m/N], non-zero.
    """
    lo, hi = band
    upper = (_relu_cube(a + b * f_max - hi) - _relu_cube(a - hi)) / (3.0 * b)
    lower = (_relu_cube(lo - a) - _relu_cube(lo - a - b * f_max)) / (3.0 * b)
    total = upper + lower
    s = total.sum() if isinstance(total, np.ndarray) else ca.sum1(total)
    return s / spacing
