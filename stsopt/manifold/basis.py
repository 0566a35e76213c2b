"""Basis functions phi(s), s in [0, 1], of the functional representation.

All three bases are non-negative and sum to one at every s (partition of
unity), so a curve q(s) = sum_k phi_k(s) w_k lies in the convex hull of its
control points w_k: bounds imposed on the control points hold for every s.

- ``bernstein``: Bernstein polynomials of degree n - 1 (Bezier curve, the paper);
  interpolates the first and last control points.
- ``rbf``: Gaussian radial basis functions at n equally spaced centres,
  normalised to sum to one (the alternative the paper mentions).
- ``table``: piecewise-linear hat functions at n equally spaced nodes: the
  pointwise lookup table, linearly interpolated between its entries.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import comb

from stsopt.errors import ProblemError


@dataclass(frozen=True)
class Basis:
    """A basis of ``n`` functions on [0, 1].

    Attributes:
        kind: ``bernstein``, ``rbf`` or ``table``.
        n: number of functions (control points).
        width: RBF standard deviation in s (``rbf`` only).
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
        s = _as_samples(s)
        if self.kind == "bernstein":
            k = np.arange(self.n)
            deg = self.n - 1
            return comb(deg, k) * s[:, None] ** k * (1.0 - s[:, None]) ** (deg - k)
        if self.kind == "rbf":
            g = self._gaussians(s)
            return g / g.sum(axis=1, keepdims=True)
        if self.n == 1:
            return np.ones((len(s), 1))
        nodes = np.linspace(0.0, 1.0, self.n)
        h = nodes[1] - nodes[0]
        return np.clip(1.0 - np.abs(s[:, None] - nodes[None, :]) / h, 0.0, 1.0)

    def derivative(self, s) -> np.ndarray:
        """d Phi / ds, shape (len(s), n) [1/unit s]."""
        s = _as_samples(s)
        if self.kind == "bernstein":
            lower = Basis("bernstein", self.n - 1)(s) if self.n > 2 else np.ones((len(s), 1))
            deg = self.n - 1
            out = np.zeros((len(s), self.n))
            out[:, 1:] += deg * lower
            out[:, :-1] -= deg * lower
            return out
        if self.kind == "rbf":
            g = self._gaussians(s)
            centres = np.linspace(0.0, 1.0, self.n)
            dg = -g * (s[:, None] - centres[None, :]) / self.rbf_sigma**2
            total = g.sum(axis=1, keepdims=True)
            return dg / total - g * dg.sum(axis=1, keepdims=True) / total**2
        if self.n == 1:
            return np.zeros((len(s), 1))
        nodes = np.linspace(0.0, 1.0, self.n)
        h = nodes[1] - nodes[0]
        # one-sided (right) derivative at the nodes; the table has kinks there
        idx = np.minimum(np.floor(s / h + 1e-12).astype(int), self.n - 2)
        out = np.zeros((len(s), self.n))
        rows = np.arange(len(s))
        out[rows, idx] = -1.0 / h
        out[rows, idx + 1] = 1.0 / h
        return out

    def _gaussians(self, s: np.ndarray) -> np.ndarray:
        centres = np.linspace(0.0, 1.0, self.n)
        return np.exp(-0.5 * ((s[:, None] - centres[None, :]) / self.rbf_sigma) ** 2)

    def to_dict(self) -> dict:
        return {"kind": self.kind, "n": self.n, "width": self.width}


def _as_samples(s) -> np.ndarray:
    s = np.atleast_1d(np.asarray(s, dtype=float))
    if s.ndim != 1:
        raise ValueError("s must be a scalar or a 1-D array")
    if np.any(~np.isfinite(s)) or np.any(s < -1e-12) or np.any(s > 1 + 1e-12):
        bad = s[~np.isfinite(s) | (s < -1e-12) | (s > 1 + 1e-12)][0]
        raise ValueError(f"s = {bad}: expected values in [0, 1]")
    return np.clip(s, 0.0, 1.0)


def uniform_samples(count: int) -> np.ndarray:
    """``count`` equally spaced samples of [0, 1], both ends included."""
    return np.linspace(0.0, 1.0, count)
