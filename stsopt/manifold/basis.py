"""Basis functions phi(s), s in [0, 1], of the functional representation.

All three bases are non-negative and sum to one at every s (partition of
unity), so a curve q(s) = sum_k phi_k(s) w_k lies in the convex hull of its
control points w_k: bounds imposed on the control points hold for every s.

- `bernstein`: Bernstein polynomials of degree n - 1 (Bezier curve, the paper);
  interpolates the first and last control points.
- `rbf`: Gaussian radial basis functions at n equally spaced centres,
  normalised to sum to one (the alternative the paper mentions).
- `table`: piecewise-linear hat functions at n equally spaced nodes: the
  pointwise lookup table, linearly interpolated between its entries.

The formulas are written once (`_phi`, `_dphi`) over a small set of
operations, and evaluated either on NumPy arrays (`Basis.__call__`,
`Basis.derivative`) or on CasADi SX expressions (`Basis.symbolic`, used by
the C export). Powers are repeated products and the binomial coefficients are
exact integers (`math.comb`), so both give the same floating-point values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from stsopt.errors import ProblemError


def clamp01(s):
    """`s` clamped to [0, 1], as a CasADi expression.

    Written as `[0 <= s <= 1] s + [s > 1] 1` with comparisons: fmin/fmax are
    library calls in C (their NaN rules keep gcc from inlining them; NaN never
    gets here), and a plain nested `if_else` makes CasADi push every later
    product into the conditional (hundreds of redundant selects).
    """
    inside = ca.logic_and(s >= 0.0, s <= 1.0)
    return ca.if_else(inside, s, 0.0) + ca.if_else(s > 1.0, 1.0, 0.0)


class _NumPyOps:
    """The operations of the basis formulas on NumPy arrays of samples."""

    exp = staticmethod(np.exp)
    fabs = staticmethod(np.abs)
    floor = staticmethod(np.floor)
    fmin = staticmethod(np.minimum)
    where = staticmethod(np.where)

    @staticmethod
    def clamp01(x):
        return np.minimum(np.maximum(x, 0.0), 1.0)

    @staticmethod
    def constant(value: float, s):
        return np.full(np.shape(s), value)


class _FloatOps:
    """The same operations on one Python float (one sample: a controller step), without array overhead."""

    exp = staticmethod(math.exp)
    fabs = staticmethod(abs)
    floor = staticmethod(math.floor)
    fmin = staticmethod(min)

    @staticmethod
    def where(condition, a, b):
        return a if condition else b

    @staticmethod
    def clamp01(x):
        return min(max(x, 0.0), 1.0)

    @staticmethod
    def constant(value: float, s):
        return value


class _CasadiOps:
    """The same operations on CasADi SX expressions (what code generation turns into C)."""

    exp = staticmethod(ca.exp)
    fabs = staticmethod(ca.fabs)
    floor = staticmethod(ca.floor)
    fmin = staticmethod(ca.fmin)
    where = staticmethod(ca.if_else)
    clamp01 = staticmethod(clamp01)

    @staticmethod
    def constant(value: float, s):
        return ca.SX(value)


@dataclass(frozen=True)
class Basis:
    """A basis of `n` functions on [0, 1].

    Attributes:
        kind: `bernstein`, `rbf` or `table`.
        n: number of functions (control points).
        width: RBF standard deviation in s (`rbf` only).
    """

    kind: str
    n: int
    width: float = 0.0

    def __post_init__(self):
        if self.kind not in ("bernstein", "rbf", "table"):
            raise ProblemError(f"basis.kind = {self.kind!r}: expected bernstein, rbf or table")
        if self.n < 2 and not (self.kind == "table" and self.n == 1):  # 1-entry table: one posture
            raise ProblemError(f"basis.n = {self.n}: expected an integer >= 2")

    @property
    def rbf_sigma(self) -> float:
        return self.width if self.width > 0 else 1.0 / (self.n - 1)

    def __call__(self, s) -> np.ndarray:
        """Basis matrix Phi, shape (len(s), n); row i is phi(s_i)."""
        return _evaluate(_phi, self, s)

    def derivative(self, s) -> np.ndarray:
        """d Phi / ds, shape (len(s), n) [1/unit s].

        The `table` basis has kinks at its nodes: there the one-sided (right)
        derivative is returned.
        """
        return _evaluate(_dphi, self, s)

    def symbolic(self, s) -> tuple[list, list]:
        """phi(s) and d phi / ds as two lists of `n` CasADi expressions.

        The same formulas as `__call__` and `derivative`. `s` (a CasADi SX
        scalar) must already lie in [0, 1], e.g. through `clamp01`.
        """
        phi, dphi = _phi(self, s, _CasadiOps), _dphi(self, s, _CasadiOps)
        both = ca.cse(ca.vertcat(*phi, *dphi))  # one copy of what both share (the RBF Gaussians)
        return [both[k] for k in range(self.n)], [both[self.n + k] for k in range(self.n)]

    def to_dict(self) -> dict:
        return {"kind": self.kind, "n": self.n, "width": self.width}


def _phi(basis: Basis, s, ops) -> list:
    """The `n` basis functions at `s` (NumPy array or CasADi SX, through `ops`)."""
    n = basis.n
    if basis.kind == "bernstein":
        return _bernstein(n, s, ops)
    if basis.kind == "rbf":
        g = _gaussians(basis, s, ops)
        total = _sum(g)
        return [gk / total for gk in g]
    if n == 1:  # one-entry table: one posture
        return [ops.constant(1.0, s)]
    h = 1.0 / (n - 1)
    return [ops.clamp01(1.0 - ops.fabs(s - node) / h) for node in _nodes(n)]


def _dphi(basis: Basis, s, ops) -> list:
    """d phi / ds at `s`, one entry per basis function."""
    n = basis.n
    if basis.kind == "bernstein":
        deg = n - 1
        lower = _bernstein(n - 1, s, ops) if n > 2 else [ops.constant(1.0, s)]
        out = []
        for k in range(n):
            terms = ([deg * lower[k - 1]] if k >= 1 else []) + ([-deg * lower[k]] if k <= n - 2 else [])
            out.append(_sum(terms))
        return out
    if basis.kind == "rbf":
        sigma = basis.rbf_sigma
        g = _gaussians(basis, s, ops)
        dg = [-gk * (s - c) / sigma**2 for gk, c in zip(g, _nodes(n))]
        total, dtotal = _sum(g), _sum(dg)
        return [d / total - gk * dtotal / total**2 for gk, d in zip(g, dg)]
    if n == 1:
        return [ops.constant(0.0, s)]
    h = 1.0 / (n - 1)
    idx = ops.fmin(ops.floor(s / h + 1e-12), n - 2)  # the interval s lies in (the right one at a node)
    out = []
    for k in range(n):
        terms = ([ops.where(idx == k, -1.0 / h, 0.0)] if k <= n - 2 else []) \
            + ([ops.where(idx == k - 1, 1.0 / h, 0.0)] if k >= 1 else [])
        out.append(_sum(terms))
    return out


def _bernstein(n: int, s, ops) -> list:
    """Bernstein polynomials of degree n - 1; powers by repeated multiplication (no pow() in C)."""
    deg = n - 1
    u = 1.0 - s
    sp, up = [ops.constant(1.0, s)], [ops.constant(1.0, s)]
    for _ in range(deg):
        sp.append(sp[-1] * s)
        up.append(up[-1] * u)
    return [float(math.comb(deg, k)) * sp[k] * up[deg - k] for k in range(n)]


def _gaussians(basis: Basis, s, ops) -> list:
    sigma = basis.rbf_sigma
    return [ops.exp(-0.5 * ((s - c) / sigma) ** 2) for c in _nodes(basis.n)]


def _nodes(n: int) -> list[float]:
    """`n` equally spaced points of [0, 1] (table nodes, RBF centres)."""
    return np.linspace(0.0, 1.0, n).tolist()


def _sum(terms: list):
    total = terms[0]
    for t in terms[1:]:
        total = total + t
    return total


def _evaluate(formula, basis: Basis, s) -> np.ndarray:
    """`formula` (`_phi` or `_dphi`) on NumPy samples, as a (len(s), n) matrix."""
    s = _as_samples(s)
    if len(s) == 1:  # one sample (a controller step): plain floats are much faster than 1-element arrays
        return np.array([formula(basis, float(s[0]), _FloatOps)], dtype=float)
    out = np.empty((len(s), basis.n))
    for k, v in enumerate(formula(basis, s, _NumPyOps)):
        out[:, k] = v
    return out


def _as_samples(s) -> np.ndarray:
    s = np.atleast_1d(np.asarray(s, dtype=float))
    if s.ndim != 1:
        raise ValueError("s must be a scalar or a 1-D array")
    if np.any(~np.isfinite(s)) or np.any(s < -1e-12) or np.any(s > 1 + 1e-12):
        bad = s[~np.isfinite(s) | (s < -1e-12) | (s > 1 + 1e-12)][0]
        raise ValueError(f"s = {bad}: expected values in [0, 1]")
    return np.clip(s, 0.0, 1.0)


def uniform_samples(count: int) -> np.ndarray:
    """`count` equally spaced samples of [0, 1], both ends included."""
    return np.linspace(0.0, 1.0, count)


@dataclass(frozen=True)
class TensorBasis:
    """The tensor-product basis of a 2-D manifold q(s_h, s_v) on the unit square.

    phi_{k l}(s_h, s_v) = phi_k(s_h) psi_l(s_v), flattened with the vertical
    index fastest (column k n_v + l). Products of two partitions of unity are
    one again and non-negative, so bounds on the control points hold on the
    whole square (convex hull).

    Attributes:
        horizontal: basis along s_h (n_h functions).
        vertical: basis along s_v (n_v functions).
    """

    horizontal: Basis
    vertical: Basis

    @property
    def n(self) -> int:
        """Number of control points, n_h n_v."""
        return self.horizontal.n * self.vertical.n

    @property
    def kind(self) -> str:
        return self.horizontal.kind

    def __call__(self, s) -> np.ndarray:
        """Basis matrix, shape (N, n_h n_v), for points `s` of shape (2,) or (N, 2)."""
        sh, sv = _as_points(s)
        return _row_kron(self.horizontal(sh), self.vertical(sv))

    def derivative(self, s, axis: int) -> np.ndarray:
        """d Phi / d s_h (`axis` 0) or d Phi / d s_v (`axis` 1), shape (N, n_h n_v)."""
        sh, sv = _as_points(s)
        if axis == 0:
            return _row_kron(self.horizontal.derivative(sh), self.vertical(sv))
        return _row_kron(self.horizontal(sh), self.vertical.derivative(sv))

    def symbolic(self, s_h, s_v) -> tuple[list, list, list]:
        """phi, d phi / d s_h and d phi / d s_v as lists of n_h n_v CasADi expressions."""
        ph, dph = self.horizontal.symbolic(s_h)
        pv, dpv = self.vertical.symbolic(s_v)
        phi = [a * b for a in ph for b in pv]
        d_h = [a * b for a in dph for b in pv]
        d_v = [a * b for a in ph for b in dpv]
        return phi, d_h, d_v

    def to_dict(self) -> dict:
        return {**self.horizontal.to_dict(), "n": self.horizontal.n, "n_vertical": self.vertical.n}


def basis_from_dict(data: dict) -> "Basis | TensorBasis":
    """The basis an artifact's `basis` field describes (`n_vertical` makes it a tensor product)."""
    h = Basis(data["kind"], int(data["n"]), float(data.get("width", 0.0)))
    if data.get("n_vertical"):
        return TensorBasis(h, Basis(data["kind"], int(data["n_vertical"]), float(data.get("width", 0.0))))
    return h


def _row_kron(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Kronecker product: row i is kron(a_i, b_i)."""
    return (a[:, :, None] * b[:, None, :]).reshape(a.shape[0], -1)


def _as_points(s) -> tuple[np.ndarray, np.ndarray]:
    """(s_h, s_v) columns of points given as one pair or an (N, 2) array."""
    s = np.asarray(s, dtype=float)
    if s.ndim == 1 and s.shape[0] == 2:
        s = s[None, :]
    if s.ndim != 2 or s.shape[1] != 2:
        raise ValueError(f"s: expected an (s_h, s_v) pair or an (N, 2) array of them, got shape {s.shape}")
    return s[:, 0], s[:, 1]


def grid_points(n_h: int, n_v: int) -> np.ndarray:
    """The n_h x n_v uniform grid of the unit square as (n_h n_v, 2) points, s_v fastest."""
    sh, sv = np.meshgrid(uniform_samples(n_h), uniform_samples(n_v), indexing="ij")
    return np.column_stack([sh.ravel(), sv.ravel()])


def basis_derivative(basis, s: float, order: int) -> np.ndarray:
    """phi(s), phi'(s) or phi''(s) as a vector of length n (the basis functions at one s)."""
    if order == 0:
        return basis(np.array([s]))[0]
    if order == 1:
        return basis.derivative(np.array([s]))[0]
    if order != 2:
        raise ValueError(f"derivative = {order}: expected 0, 1 or 2")
    n = basis.n
    if basis.kind == "bernstein":  # exact: B''_{k,m} = m (m - 1) (B_{k-2,m-2} - 2 B_{k-1,m-2} + B_{k,m-2})
        m = n - 1
        out = np.zeros(n)
        if m >= 2:
            lower = Basis("bernstein", m - 1)(np.array([s]))[0] if m - 1 >= 2 else np.ones(1)
            for k in range(m - 1):
                out[k] += lower[k]
                out[k + 1] -= 2 * lower[k]
                out[k + 2] += lower[k]
            out *= m * (m - 1)
        return out
    h = 1e-4  # central difference of the exact first derivative (RBF; the table is piecewise linear)
    lo, hi = max(s - h, 0.0), min(s + h, 1.0)
    return (basis.derivative(np.array([hi]))[0] - basis.derivative(np.array([lo]))[0]) / (hi - lo)
