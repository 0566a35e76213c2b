"""Learned coordination (synergies): C = P B with B a decision variable (`joints.synergies = r`).

P (d x m) is the fixed mirror coordination of `stsopt.model.coordination`
(one column per `[left, right]` pair, entries +-1, and one per single joint).
With B (m x r) free, C = P B keeps q_right = sign * q_left for every pair by
construction, whatever B is. The columns of C have unit norm (r equality
rows `unit_norm`), which fixes the scale between C and W; the sign and the
order of the synergies stay free (`canonical` picks them after the solve).
q(s) = P B W phi(s)^T is bilinear in (B, W).

Joint limits: C is no longer a signed copy per joint, so the limits become
constraint rows on C W at the control points (by the convex hull of the
basis they hold for every s). The regularization lambda ||B W - V0||^2 is
the fixed pairs' lambda ||W - V0||^2 written in the same pair coordinates
V = B W (V0: the default posture), so r = m learned and the fixed pairs pose
the same problem. Units: joint values [rad].
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import casadi as ca
import numpy as np

from stsopt.model.coordination import Coordination
from stsopt.nlp.constraints import ConstraintBlock
from stsopt.problem.settings import Problem

#: name of B among the NLP's variables (`ManifoldNLP.variable_slice`)
VARIABLE = "synergies"


@dataclass
class Synergy:
    """The learned-coordination pieces of one NLP.

    Attributes:
        pairs: P, the fixed mirror coordination (d x m).
        rank: r, the number of synergies.
        b: MX symbol of vec(B) (column-major, m r entries).
        c_expr: C = P B as an MX expression (d x r).
        b0: initial B (m x r).
        v_default: the default posture in pair coordinates (m,) [rad].
        coordination: the joints with C0 = P B0 (`learned = True`, coordinates `synergy_1..r`).
    """

    pairs: np.ndarray
    rank: int
    b: ca.MX
    c_expr: ca.MX
    b0: np.ndarray
    v_default: np.ndarray
    coordination: Coordination

    @property
    def size(self) -> int:
        return int(self.b.numel())

    def b_matrix(self, values) -> np.ndarray:
        """B (m x r) from the values of vec(B)."""
        return np.asarray(values, dtype=float).reshape((self.pairs.shape[1], self.rank), order="F")

    def learned(self, values) -> Coordination:
        """The coordination with C = P B for the values of vec(B)."""
        return Coordination(joints=self.coordination.joints, coordinates=list(self.coordination.coordinates),
                            matrix=self.pairs @ self.b_matrix(values), learned=True)

    def regularization(self, w: ca.MX) -> ca.MX:
        """||B W - V0||^2 over the control points [rad^2] (w: W, r x n)."""
        n = w.shape[1]
        v = ca.mtimes(ca.reshape(self.b, self.pairs.shape[1], self.rank), w)
        return ca.sumsqr(v - ca.repmat(ca.DM(self.v_default), 1, n))

    def unit_norm_block(self) -> ConstraintBlock:
        """||C e_k||^2 = 1 for each synergy k (r equality rows)."""
        expr = ca.sum1(self.c_expr**2).T - 1.0
        return ConstraintBlock(expr, np.zeros(self.rank), np.zeros(self.rank),
                               [f"unit_norm[{name}]" for name in self.coordination.coordinates])

    def with_seed(self, seed: int) -> "Synergy":
        """The same symbols with the initial B drawn for `joints.synergy_seed = seed` (`setup`'s draw)."""
        b0 = random_start(self.pairs, self.rank, np.random.default_rng(seed))
        start = Coordination(joints=list(self.coordination.joints), coordinates=list(self.coordination.coordinates),
                             matrix=self.pairs @ b0, learned=True)
        return dataclasses.replace(self, b0=b0, coordination=start)

    def variable(self, offset: int) -> dict:
        """B as an entry of `ManifoldNLP.user_variables` (bounds -1 <= B <= 1: implied by the unit norms)."""
        return {"name": VARIABLE, "size": self.size, "x0": self.b0.ravel(order="F").copy(),
                "lower": -np.ones(self.size), "upper": np.ones(self.size), "offset": offset}


def normalize(pairs: np.ndarray, b: np.ndarray, w: np.ndarray | None = None):
    """Scale each column of B to ||P b_k|| = 1 (and row k of W inversely: P B W is unchanged).

    Returns:
        B, or (B, W) when W is given.
    """
    norms = np.linalg.norm(pairs @ b, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    if w is None:
        return b / norms
    return b / norms, np.asarray(w, dtype=float) * norms[:, None]


def random_start(pairs: np.ndarray, rank: int, rng: np.random.Generator) -> np.ndarray:
    """A random B (m x r): standard normal entries, columns scaled to unit norm of P B."""
    return normalize(pairs, rng.standard_normal((pairs.shape[1], rank)))


def truncation_start(pairs: np.ndarray, v: np.ndarray, rank: int) -> tuple[np.ndarray, np.ndarray]:
    """The best rank-r (B, W) for pair coordinates V (m x n): P B W closest to P V in joint space.

    ||P (B W - V)|| = ||D^(1/2) (B W - V)|| with D = P^T P (diagonal for pairs and
    singles), so the truncated SVD U S V'^T of D^(1/2) V gives B = D^(-1/2) U_r
    (unit-norm columns of P B) and W = S_r V'_r^T.
    """
    d = np.sqrt(np.diag(pairs.T @ pairs))
    u, s, vt = np.linalg.svd(d[:, None] * np.asarray(v, dtype=float), full_matrices=False)
    b = u[:, :rank] / d[:, None]
    w = s[:rank, None] * vt[:rank]
    if rank > len(s):  # more synergies than control points: pad with unused directions
        extra = np.linalg.svd(np.eye(len(d)) - u @ u.T)[0][:, : rank - len(s)] / d[:, None]
        b, w = np.hstack([b, extra]), np.vstack([w, np.zeros((rank - len(s), w.shape[1]))])
    return normalize(pairs, b, w)


def canonical(pairs: np.ndarray, b: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The same P B W with unit-norm columns, ordered by ||row k of W|| (largest first), and the
    largest entry of each column of C positive (flipping b_k and w_k together changes nothing)."""
    b, w = normalize(pairs, np.asarray(b, dtype=float), w)
    order = np.argsort(-np.linalg.norm(w, axis=1), kind="stable")
    b, w = b[:, order], w[order]
    c = pairs @ b
    signs = np.sign(c[np.argmax(np.abs(c), axis=0), np.arange(c.shape[1])])
    signs[signs == 0] = 1.0
    return b * signs, w * signs[:, None]


def setup(coordination: Coordination, problem: Problem, q_default: np.ndarray) -> Synergy | None:
    """The synergy pieces for `problem` (None when `joints.synergies = 0`: the fixed pairs).

    Args:
        coordination: the fixed mirror coordination P.
        q_default: default values of the active joints [rad].
    """
    rank = problem.joints.synergies
    if not rank:
        return None
    pairs = np.asarray(coordination.matrix, dtype=float)
    b_sym = ca.MX.sym("B", pairs.shape[1] * rank)
    c_expr = ca.mtimes(ca.DM(pairs), ca.reshape(b_sym, pairs.shape[1], rank))
    names = [f"synergy_{k + 1}" for k in range(rank)]
    placeholder = Coordination(joints=list(coordination.joints), coordinates=names,
                               matrix=np.zeros((pairs.shape[0], rank)), learned=True)
    unseeded = Synergy(pairs=pairs, rank=rank, b=b_sym, c_expr=c_expr, b0=np.zeros((pairs.shape[1], rank)),
                       v_default=coordination.coordinate_values(q_default), coordination=placeholder)
    return unseeded.with_seed(problem.joints.synergy_seed)
