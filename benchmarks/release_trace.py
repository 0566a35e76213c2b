"""Why a fast release fails: the measured CoP against the inverted pendulum's, along one rollout.

Runs one cell of an ensemble member (default: release5x at M = 120 N, h = 2 s) with the paper's
controller and, from the recorded Pinocchio configurations, computes the real whole-body CoM x(t)
(`pin.centerOfMass`), its acceleration (Savitzky-Golay, 51 ms window) and the pendulum's CoP

    p = x - z x'' / g + f z_hand / (m g)

and compares it with the CoP of MuJoCo's contact forces. Prints the agreement and a table around
the release; writes a figure (CoP measured and predicted, commanded and real CoM, sole edges).

Run: python benchmarks/release_trace.py ARTIFACT.json [--member release5x] [--cell 120,2]
     [--out docs/img/release_trace.png]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

G = 9.81


def trace(manifold, member: str, peak: float, rise: float) -> dict:
    """The rollout's series with the real CoM, its acceleration and the pendulum's CoP (x relative to the
    soles' midpoint) [m, m/s^2]."""
    import pinocchio as pin
    from scipy.signal import savgol_filter

    from stsopt.sim.ensemble import MEMBERS
    from stsopt.sim.reference import PostureReference
    from stsopt.sim.rollout import rollout
    from stsopt.sim.settings import SimSettings

    ref = PostureReference(manifold)
    model, data = ref.robot.model, ref.robot.model.createData()
    result = rollout(manifold, peak, rise, MEMBERS[member].settings(SimSettings()))
    series = result.series
    t = series["t"]
    dt = float(np.median(np.diff(t)))
    com, hand_z = [], []
    for q in series["q"]:
        com.append(pin.centerOfMass(model, data, q))
        pin.framesForwardKinematics(model, data, q)
        hand_z.append(np.mean([data.oMf[h].translation[2] for h in ref.hands]))
    com, hand_z = np.array(com), np.array(hand_z)
    window = max(5, int(0.05 / dt) | 1)
    accel = savgol_filter(com[:, 0], window, 3, deriv=2, delta=dt)
    x = com[:, 0] - series["mid_x"]
    force = series["force"]
    pendulum = x - com[:, 2] * accel / G + force * hand_z / (ref.robot.mass * G)
    commanded = np.array([ref.posture(q).com_x for q in series["q_cmd"]])
    return {"t": t, "force": force, "s": series["s"], "x": x, "x_cmd": commanded, "accel": accel,
            "cop": series["cop"][:, 0], "pendulum": pendulum, "result": result}


def main(argv=None) -> int:
    from stsopt.manifold.manifold import load_manifold

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("artifact")
    p.add_argument("--member", default="release5x")
    p.add_argument("--cell", default="120,2", help="M [N], h [s]")
    p.add_argument("--out", default=None, help="figure (PNG); none if not given")
    a = p.parse_args(argv)
    peak, rise = (float(v) for v in a.cell.split(","))
    manifold = load_manifold(a.artifact)
    edges = manifold.payload.get("problem", {}).get("zmp", {}).get("foot_edges", (-0.10, 0.10))
    tr = trace(manifold, a.member, peak, rise)
    ok = np.isfinite(tr["cop"])
    gap = np.abs(tr["pendulum"] - tr["cop"])[ok] * 1e3
    r = tr["result"]
    print(f"{a.member}, M = {peak:g} N, h = {rise:g} s: success {r.success}, fell {r.fell}")
    print(f"|pendulum CoP - measured CoP|: median {np.median(gap):.1f} mm, 95th percentile "
          f"{np.percentile(gap, 95):.1f} mm over {gap.size} samples")
    t = tr["t"]
    fall_start = rise + (1.0 if a.member == "plateau" else 0.0)
    print("| t [s] | f [N] | s | CoM commanded [mm] | CoM real [mm] | x'' [m/s^2] | pendulum CoP [mm] | CoP [mm] |")
    print("|---|---|---|---|---|---|---|---|")
    for when in np.arange(fall_start - 0.1, fall_start + 0.9, 0.05):
        i = min(int(np.searchsorted(t, when)), len(t) - 1)
        print(f"| {t[i]:.2f} | {tr['force'][i]:.0f} | {tr['s'][i]:.2f} | {tr['x_cmd'][i] * 1e3:.1f} | "
              f"{tr['x'][i] * 1e3:.1f} | {tr['accel'][i]:.2f} | {tr['pendulum'][i] * 1e3:.1f} | "
              f"{tr['cop'][i] * 1e3:.1f} |")
    if a.out:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from stsopt.files import write_atomic

        fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True, constrained_layout=True)
        top.plot(t, tr["force"], color="0.3")
        top.set_ylabel("hand force f [N]")
        top.set_title(f"{a.member}, M = {peak:g} N, h = {rise:g} s, paper controller")
        for edge in edges:
            bottom.axhline(edge * 1e3, color="k", lw=0.8, ls=":")
        bottom.plot(t, tr["cop"] * 1e3, label="CoP (MuJoCo contact forces)", color="C3")
        bottom.plot(t, tr["pendulum"] * 1e3, label="pendulum CoP of the real CoM", color="C0", ls="--")
        bottom.plot(t, tr["x_cmd"] * 1e3, label="CoM commanded, x_com(q_cmd)", color="C2")
        bottom.plot(t, tr["x"] * 1e3, label="CoM real", color="C1")
        bottom.set_ylabel("x from the soles' midpoint [mm]")
        bottom.set_xlabel("t [s]")
        bottom.set_xlim(max(0.0, rise - 1.0), min(t[-1], rise + 2.0))
        bottom.legend(loc="lower left", fontsize=8)
        from io import BytesIO

        buffer = BytesIO()
        fig.savefig(buffer, format="png", dpi=110)
        plt.close(fig)
        write_atomic(a.out, buffer.getvalue())
        print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
