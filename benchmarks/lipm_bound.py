"""How much CoP margin any ankle strategy can keep: a linear-inverted-pendulum bound per grid cell.

For each (M, h) cell of an ensemble member's force profile (the simulation's own `HumanForce`, so
`fall_ratio`, `rise_time` and `plateau` apply; noise and tremor are left out), the largest margin
mu [m] such that some CoP trajectory p(t), inside the sole
[heel + mu, toe - mu] at every instant, moves the pendulum

    x'' = (g / z) (x - p) + f(t) z_hand / (m z)

from rest at any x(0) in the sole to a capturable state after the settling time (capture point
x + x' / omega in [heel + mu, toe - mu]). It is computed exactly by a backward recursion of the
capture points from which that end is reachable (`viable_margin`, bisection on mu); a linear program
over the CoP trajectory (`margin_bound`, HiGHS) gives the same number on short profiles, where it is
well conditioned (the self-check). The pendulum's height z and the hands' height z_hand are
the manifold's at s = 0 and s = 1 (their mean); m is the robot's mass.

Two bounds per cell:
- *clairvoyant*: the CoP may anticipate the whole profile (an upper bound for any controller);
- *causal* (for a member whose profile branches from the default one after the onset, e.g. release5x
  at the peak): the same CoP trajectory must serve the default profile and the member's until the two
  first differ (a controller cannot know before the person lets go how fast they will).

A cell whose bound is below the success criterion's 1 mm cannot succeed with feet flat, without a
step, for any controller that acts through the CoP (angular momentum about the CoM aside). A bound
well above it says the limit is elsewhere (servos, the posture map), not in the foot's length.

Run: python benchmarks/lipm_bound.py ARTIFACT.json [--members release5x,jerky,asymmetric,default]
     [--grid 11x7] [--dt 0.01]
Prints, per member, the bound's distribution over the cells and how many cells are >= 1 mm.
A self-check first replays the LP's CoP trajectory through the pendulum's closed form (cosh / sinh)
and compares the LP with the recursion.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from scipy.linalg import expm
from scipy.optimize import linprog

G = 9.81


def pendulum(manifold):
    """(mass [kg], z_com [m], z_hand [m], heel [m], toe [m]) of a manifold's robot, relative to the soles' midpoint."""
    import pinocchio as pin

    from stsopt.sim.reference import PostureReference

    ref = PostureReference(manifold)
    z, zh = [], []
    for s in (0.0, 1.0):
        posture = ref.posture(manifold.active(s))
        z.append(float(pin.centerOfMass(ref.robot.model, ref.data, posture.q)[2]))
        zh.append(posture.hand_z)
    edges = manifold.payload.get("problem", {}).get("zmp", {}).get("foot_edges", (-0.10, 0.10))
    return ref.robot.mass, float(np.mean(z)), float(np.mean(zh)), float(edges[0]), float(edges[1])


def _maps(omega: float, dt: float, n: int):
    """Dense maps from the inputs u_k (x'' = omega^2 x + u, u constant over a step) to the state at n."""
    a = np.array([[0.0, 1.0], [omega ** 2, 0.0]])
    big = expm(np.block([[a, np.array([[0.0], [1.0]])], [np.zeros((1, 3))]]) * dt)
    step, b = big[:2, :2], big[:2, 2]
    powers = [np.eye(2)]
    for _ in range(n):
        powers.append(step @ powers[-1])
    # state_n = P^n [x0, 0] + sum_j P^(n-1-j) b u_j
    to_state = np.stack([powers[n - 1 - j] @ b for j in range(n)], axis=1)  # 2 x n
    return powers[n][:, 0], to_state


def _backward(interval, accel, dt, omega, heel, toe, mu):
    """The capture points at the start of a force sample `accel` [m/s^2] (f z_hand / (m z) per step) from
    which some CoP in [heel + mu, toe - mu] reaches `interval` at its end (the pendulum's divergent
    component xi = x + x' / omega obeys xi' = omega (xi - p) + a / omega)."""
    lo, hi = interval
    decay = np.exp(-omega * dt)
    for a in accel[::-1]:
        shift = a / omega ** 2
        lo = decay * lo + (1 - decay) * (heel + mu - shift)
        hi = decay * hi + (1 - decay) * (toe - mu - shift)
    return lo, hi


def viable_margin(forces: list[np.ndarray], dt: float, mass: float, z: float, z_hand: float, heel: float,
                  toe: float, shared: int = 0) -> float:
    """The largest CoP margin mu [m] for the force profiles `forces` [N] (sampled every `dt` [s], zero after
    their end), whose CoP must agree on their first `shared` steps: bisection on mu of the exact viability
    recursion `_backward` (well conditioned for any length, unlike the LP `margin_bound`)."""
    omega = np.sqrt(G / z)
    accel = [np.asarray(f) * z_hand / (mass * z) for f in forces]

    def feasible(mu):
        if heel + mu > toe - mu:
            return False
        lo, hi = -np.inf, np.inf
        for a in accel:
            l, h = _backward((heel + mu, toe - mu), a[shared:], dt, omega, heel, toe, mu)
            lo, hi = max(lo, l), min(hi, h)
        if lo > hi:
            return False
        lo, hi = _backward((lo, hi), accel[0][:shared], dt, omega, heel, toe, mu)
        return max(lo, heel + mu) <= min(hi, toe - mu)  # x(0) at rest: xi = x = p in the sole

    low, high = -(toe - heel), (toe - heel) / 2
    if not feasible(low):
        return -np.inf
    for _ in range(50):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if feasible(mid) else (low, mid)
    return low


def margin_bound(forces: list[np.ndarray], dt: float, mass: float, z: float, z_hand: float, heel: float,
                 toe: float, shared: int = 0, full: bool = False):
    """The largest CoP margin mu [m] (LP, HiGHS) for the force profiles `forces` [N] (one per scenario, same
    length, sampled every `dt` [s]) whose CoP trajectories must agree on their first `shared` steps; with
    `full`, also the CoP trajectories (scenarios x steps) [m] and x(0) [m]."""
    omega = np.sqrt(G / z)
    n = len(forces[0])
    x0_map, to_state = _maps(omega, dt, n)
    k = len(forces)
    # variables: p (k x n), x0, mu ; maximise mu
    nv = k * n + 2
    cost = np.zeros(nv)
    cost[-1] = -1.0
    rows, rhs = [], []

    def row():
        return np.zeros(nv)

    for i, f in enumerate(forces):
        a = f * z_hand / (mass * z)
        for j in range(n):  # heel + mu <= p <= toe - mu
            r = row(); r[i * n + j] = -1.0; r[-1] = 1.0; rows.append(r); rhs.append(-heel)
            r = row(); r[i * n + j] = 1.0; r[-1] = 1.0; rows.append(r); rhs.append(toe)
        # capture point at the end: xi = [1, 1/omega] . state, state = x0_map x0 + to_state (a - omega^2 p)
        c = np.array([1.0, 1.0 / omega])
        gain_p = -(omega ** 2) * (c @ to_state)
        const = c @ to_state @ a
        gain_x0 = c @ x0_map
        r = row(); r[i * n:(i + 1) * n] = -gain_p; r[-2] = -gain_x0; r[-1] = 1.0; rows.append(r); rhs.append(const - heel)
        r = row(); r[i * n:(i + 1) * n] = gain_p; r[-2] = gain_x0; r[-1] = 1.0; rows.append(r); rhs.append(toe - const)
    r = row(); r[-2] = -1.0; r[-1] = 1.0; rows.append(r); rhs.append(-heel)  # x0 in the sole (at rest)
    r = row(); r[-2] = 1.0; r[-1] = 1.0; rows.append(r); rhs.append(toe)
    eq, eq_rhs = [], []
    for i in range(1, k):
        for j in range(shared):
            r = row(); r[j] = 1.0; r[i * n + j] = -1.0; eq.append(r); eq_rhs.append(0.0)
    result = linprog(cost, A_ub=np.array(rows), b_ub=np.array(rhs), A_eq=np.array(eq) if eq else None,
                     b_eq=np.array(eq_rhs) if eq else None, bounds=[(None, None)] * nv, method="highs")
    if result.status != 0:
        raise RuntimeError(f"LP failed: {result.message}")
    if full:
        return float(result.x[-1]), result.x[:k * n].reshape(k, n), float(result.x[-2])
    return float(result.x[-1])


def self_check() -> None:
    """The LP's dynamics against the pendulum's closed form (cosh / sinh per step): replay its CoP
    trajectory for one release profile and check the capture point it claims."""
    mass, z, zh, heel, toe, dt = 90.0, 0.87, 0.66, -0.10, 0.10, 0.01
    t = (np.arange(400) + 0.5) * dt
    f = 200.0 * np.sin(np.pi * np.minimum(t, 1.0) / 2.0)
    falling = t >= 1.0
    f[falling] = 200.0 * np.clip(np.cos(np.pi * (t[falling] - 1.0) / 0.4), 0.0, None) * (t[falling] < 1.2)
    mu, p, x0 = margin_bound([f], dt, mass, z, zh, heel, toe, full=True)
    omega = np.sqrt(G / z)
    x, v = x0, 0.0
    for k in range(len(t)):
        rest = p[0][k] - f[k] * zh / (mass * G)  # x'' = omega^2 (x - rest)
        c, s = np.cosh(omega * dt), np.sinh(omega * dt)
        x, v = rest + (x - rest) * c + v / omega * s, (x - rest) * omega * s + v * c
    xi = x + v / omega
    assert heel + mu - 1e-6 <= xi <= toe - mu + 1e-6, (xi, mu)
    assert np.all(p[0] >= heel + mu - 1e-9) and np.all(p[0] <= toe - mu + 1e-9)
    assert mu > 0.0
    # the exact recursion agrees with the LP, for one profile and for two that branch at the peak
    other = 200.0 * np.sin(np.pi * np.minimum(t, 2.0) / 2.0) * (t < 2.0)
    assert abs(viable_margin([f], dt, mass, z, zh, heel, toe) - mu) < 1e-6
    both = margin_bound([f, other], dt, mass, z, zh, heel, toe, shared=100)
    assert abs(viable_margin([f, other], dt, mass, z, zh, heel, toe, shared=100) - both) < 1e-6, both


def main(argv=None) -> int:
    from stsopt.manifold.manifold import load_manifold
    from stsopt.sim.ensemble import MEMBERS
    from stsopt.sim.settings import SimSettings

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("artifact")
    p.add_argument("--members", default="default,asymmetric,release5x,jerky,plateau")
    p.add_argument("--grid", default="11x7", help="M x h cells (M from f_max / 2 to f_max, h from 1 to 4 s)")
    p.add_argument("--dt", type=float, default=0.01, help="LP time step [s]")
    a = p.parse_args(argv)
    self_check()
    manifold = load_manifold(a.artifact)
    mass, z, zh, heel, toe = pendulum(manifold)
    print(f"pendulum: m = {mass:.2f} kg, z = {z:.3f} m, z_hand = {zh:.3f} m, sole [{heel}, {toe}] m, "
          f"time step {a.dt} s")
    nm, nh = (int(v) for v in a.grid.split("x"))
    peaks = np.linspace(manifold.f_max / 2, manifold.f_max, nm)
    rises = np.linspace(1.0, 4.0, nh)
    base = SimSettings()
    default = MEMBERS["default"].settings(base)
    print("| member | clairvoyant bound: min / median / max [mm] | cells >= 1 mm | causal bound (branch where "
          "the profile leaves the default one): min / median / max [mm] | cells >= 1 mm |")
    print("|---|---|---|---|---|")
    for name in a.members.split(","):
        settings = MEMBERS[name].settings(base)
        clair, causal = [], []
        for m in peaks:
            for h in rises:
                human = settings.human(m, h)
                ref = default.human(m, h)
                length = max(human.duration, ref.duration)
                t = (np.arange(round(length / a.dt)) + 0.5) * a.dt
                f = np.array([human.horizontal(x) for x in t])
                clair.append(viable_margin([f], a.dt, mass, z, zh, heel, toe))
                f_ref = np.array([ref.horizontal(x) for x in t])
                apart = np.flatnonzero(np.abs(f - f_ref) > 1e-9)
                if name != "default" and apart.size and apart[0] > 0:  # the profiles branch after the onset
                    causal.append(viable_margin([f, f_ref], a.dt, mass, z, zh, heel, toe, shared=int(apart[0])))
        c = np.array(clair) * 1e3
        text = f"| {name} | {c.min():.1f} / {np.median(c):.1f} / {c.max():.1f} | {int((c >= 1).sum())} / {c.size} |"
        if causal:
            k = np.array(causal) * 1e3
            text += f" {k.min():.1f} / {np.median(k):.1f} / {k.max():.1f} | {int((k >= 1).sum())} / {k.size} |"
        else:
            text += " - | - |"
        print(text, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
