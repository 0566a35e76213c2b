"""Cost terms: the standard ZMP cost (paper eq. 5), the robust cost (eq. 6) and
the conditional robust cost with its motion terms along s (`conditional` variant).

They work on NumPy arrays and on CasADi expressions: `hinge` picks the NumPy
or the CasADi functions from the type of its argument.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def hinge(x, smoothing: float = 0.0):
    """ReLU max(x, 0), or its softplus smoothing of width `smoothing` [m].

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
    and the same for the lower edge. The integral is divided by `spacing`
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


def conditional_weights(s, force_fraction, f_max, sigma):
    """Force weights conditioned on s, normalised per s (rows sum to one).

    w_ij proportional to exp(-(p_j - s_i f_max)^2 / (2 sigma^2)) with the force
    samples p_j = force_fraction_j * f_max: the human who has brought the
    robot to s pulls about s f_max. `s` and `force_fraction` are numeric
    (the grids are structure); `f_max` and `sigma` are numbers or CasADi
    symbols (NLP parameters). Each row is shifted by its smallest squared
    distance before the exponential, so no row underflows for a small sigma.

    Returns:
        (len(s), len(force_fraction)) weights, NumPy or CasADi.
    """
    s = np.asarray(s, dtype=float).reshape(-1, 1)
    u = np.asarray(force_fraction, dtype=float).reshape(1, -1)
    d2 = (u - s) ** 2
    d2 = d2 - d2.min(axis=1, keepdims=True)
    numeric = all(isinstance(v, (int, float, np.floating)) for v in (f_max, sigma))
    if numeric:
        e = np.exp(-(f_max**2) / (2.0 * sigma**2) * d2)
        return e / e.sum(axis=1, keepdims=True)
    e = ca.exp(-(f_max**2) / (2.0 * sigma**2) * ca.DM(d2))
    return e / ca.repmat(ca.sum2(e), 1, d2.shape[1])


def conditional_cost(zmp_grid, band: tuple[float, float], weights, smoothing: float = 0.0):
    """Conditional robust cost [m^2]: sum_ij w_ij hinge^2 (band violation of ZMP_ij).

    Args:
        zmp_grid: static ZMP, rows = manifold samples s_i, columns = force samples p_j.
        weights: same shape, e.g. `conditional_weights`.
    """
    v = band_violation(zmp_grid, band, smoothing)
    if isinstance(v, np.ndarray) and isinstance(weights, np.ndarray):
        return float(np.sum(weights * v))
    return ca.sum1(ca.sum2(v * weights))


def difference_matrices(count: int) -> tuple[np.ndarray, np.ndarray]:
    """First and second derivative by finite differences on `count` uniform samples of [0, 1].

    Central differences inside, second-order one-sided ones at both ends:
    D1 x approximates x'(s_i) and D2 x approximates x''(s_i), both with an
    error O(h^2), h = 1 / (count - 1).
    """
    if count < 4:
        raise ValueError("difference_matrices needs at least 4 samples")
    h = 1.0 / (count - 1)
    d1 = np.zeros((count, count))
    d2 = np.zeros((count, count))
    for i in range(1, count - 1):
        d1[i, i - 1:i + 2] = [-0.5, 0.0, 0.5]
        d2[i, i - 1:i + 2] = [1.0, -2.0, 1.0]
    d1[0, :3] = [-1.5, 2.0, -0.5]
    d1[-1, -3:] = [0.5, -2.0, 1.5]
    d2[0, :4] = [2.0, -5.0, 4.0, -1.0]
    d2[-1, -4:] = [-1.0, 4.0, -5.0, 2.0]
    return d1 / h, d2 / h**2


def motion_cost(s, com_x_velocity, com_x_acceleration, joint_velocity, weights):
    """Motion terms along s of the conditional cost.

    weights[0] * mean((1 - s^2) x_com'^2) + weights[1] * mean(x_com''^2)
    + weights[2] * mean((1 - s^2) ||q'||^2).

    Args:
        s: the samples (numeric).
        com_x_velocity: x_com' and x_com'' per sample (columns).
        com_x_acceleration: x_com' and x_com'' per sample (columns).
        joint_velocity: q'(s_i) as columns (d x N).
        weights: three numbers or CasADi scalars.
    """
    s = np.asarray(s, dtype=float).ravel()
    taper = 1.0 - s**2
    n = len(s)
    if isinstance(com_x_velocity, np.ndarray):
        qd2 = np.sum(np.asarray(joint_velocity) ** 2, axis=0)
        return float(weights[0] * np.mean(taper * np.ravel(com_x_velocity) ** 2)
                     + weights[1] * np.mean(np.ravel(com_x_acceleration) ** 2)
                     + weights[2] * np.mean(taper * qd2))
    t = ca.DM(taper)
    qd2 = ca.sum1(joint_velocity**2).T
    return (weights[0] * ca.dot(t, com_x_velocity**2) / n
            + weights[1] * ca.sumsqr(com_x_acceleration) / n
            + weights[2] * ca.dot(t, qd2) / n)


def human_pull(t, peak, rise_time):
    """The human pull M sin(pi t / (2 h)) on 0 <= t <= 2 h, 0 outside [N].

    The family of `stsopt.sim.human.HumanForce` (re-implemented here: the NLP
    does not import the simulation).
    """
    t = np.asarray(t, dtype=float)
    inside = (t >= 0.0) & (t <= 2.0 * rise_time)
    return np.where(inside, peak * np.sin(np.pi * np.clip(t, 0.0, None) / (2.0 * rise_time)), 0.0)


#: Grid of the `profiles` force model: peaks x rise times x instants per pull.
PROFILE_GRID = (21, 21, 801)


def profile_weights(s, force_fraction, f_max, latency, peaks, rise_times, sigma, grid=PROFILE_GRID):
    """Force weights w(p_j | s_i) estimated from human pulls and the controller's latency.

    Every pull M sin(pi t / (2 h)) of a deterministic grid (M uniform in
    `peaks`, h uniform in `rise_times`, t uniform in [0, 2 h], each instant
    weighted by its share 2 h / n_t of time) gives a pair: the measured force
    f(t), mapped to the nearest cost sample s_i of s = clip(f(t) / f_max, 0, 1),
    and the force at t + latency (0 once the pull is over), spread over its two
    neighbouring force samples p_j = force_fraction_j f_max by linear
    interpolation (clipped to [0, f_max]). Each row is normalised to sum 1;
    a row no pull reaches keeps the Gaussian row of `conditional_weights`.

    Args:
        s, force_fraction: the cost's s samples and force samples / f_max (increasing, numeric).
        f_max: [N]; latency: [s] (>= 0); peaks: (M_min, M_max) [N];
        rise_times: (h_min, h_max) [s]; sigma: width of the Gaussian fallback [N].
        grid: numbers of peaks, rise times and instants per pull.

    Returns:
        (len(s), len(force_fraction)) NumPy weights, rows summing to 1.
    """
    s = np.asarray(s, dtype=float).ravel()
    u = np.asarray(force_fraction, dtype=float).ravel()
    n_m, n_h, n_t = grid
    m = np.linspace(peaks[0], peaks[1], n_m)[:, None, None]
    h = np.linspace(rise_times[0], rise_times[1], n_h)[None, :, None]
    t = np.linspace(0.0, 1.0, n_t)[None, None, :] * 2.0 * h
    m, h, t = np.broadcast_arrays(m, h, t)
    now = human_pull(t, m, h).ravel()
    later = human_pull(t + latency, m, h).ravel()
    mass = (2.0 * h / n_t).ravel()
    # the measured force's nearest cost sample (s need not be uniform)
    s_meas = np.clip(now / f_max, 0.0, 1.0)
    k = np.clip(np.searchsorted(s, s_meas), 1, len(s) - 1)
    row = np.where(s_meas - s[k - 1] <= s[k] - s_meas, k - 1, k)
    # the later force between its neighbouring force samples
    u_later = np.clip(later / f_max, u[0], u[-1])
    j = np.clip(np.searchsorted(u, u_later, side="right") - 1, 0, len(u) - 2)
    frac = (u_later - u[j]) / (u[j + 1] - u[j])
    w = np.zeros((len(s), len(u)))
    np.add.at(w, (row, j), mass * (1.0 - frac))
    np.add.at(w, (row, j + 1), mass * frac)
    total = w.sum(axis=1, keepdims=True)
    empty = total[:, 0] <= 0.0
    w = w / np.where(empty[:, None], 1.0, total)
    if np.any(empty):
        w[empty] = conditional_weights(s[empty], u, float(f_max), float(sigma))
    return w
