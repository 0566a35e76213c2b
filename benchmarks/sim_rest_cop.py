"""Is the CoP oscillation at rest with stiff, damped leg servos physical or numerical?

Stands each manifold at s = 0 (zero force) for 6 s after the settled start and
reports the peak-to-peak CoP x and the dominant frequency of CoP x, for leg /
torso servos kv 100 and 400 (kp 5000), MuJoCo time steps 2, 1 and 0.5 ms and
the integrators implicitfast, implicit and rk4. The CoP is sampled at every
physics step (monitor rate = 1 / timestep), so high-frequency chatter is not
aliased.

    python benchmarks/sim_rest_cop.py conditional.json [more.json ...] [--jobs 2]
"""

from __future__ import annotations

import argparse
import itertools
from concurrent.futures import ProcessPoolExecutor

import numpy as np


def one(task):
    path, kv, dt, integrator = task
    from stsopt.manifold import load_manifold
    from stsopt.sim import DEFAULT_GAINS, SimSettings, rollout

    gains = tuple((n, 5000.0, kv) if n in ("leg", "torso") else (n, kp, kd) for n, kp, kd in DEFAULT_GAINS)
    settings = SimSettings(timestep=dt, integrator=integrator, gains=gains, monitor_rate=1.0 / dt, settle=4.0)
    m = load_manifold(path)
    try:
        r = rollout(m, 0.0, 1.0, settings, record=True)
    except Exception as exc:  # an explicit integrator may diverge
        return task, None, str(exc)[:60]
    t, cop = r.series["t"], r.series["cop"][:, 0]
    ok = np.isfinite(cop) & (t >= 0.5)
    if ok.sum() < 8:
        return task, None, f"only {int(ok.sum())} CoP samples (fell: {r.fell}, {r.failure_reason} at {r.failure_time:.2f} s)"
    x = cop[ok] - np.mean(cop[ok])
    spec = np.abs(np.fft.rfft(x))
    freq = np.fft.rfftfreq(len(x), d=float(np.median(np.diff(t[ok]))))
    f_dom = float(freq[1 + np.argmax(spec[1:])]) if len(x) > 2 else float("nan")
    # low-pass view: CoP averaged over 50 ms windows (what a 20 Hz look would see)
    win = max(1, round(0.05 / dt))
    smooth = np.convolve(cop[ok], np.ones(win) / win, mode="valid")
    return task, (float(np.ptp(cop[ok])), float(np.ptp(smooth)), f_dom, bool(r.success), bool(r.fell)), ""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("artifacts", nargs="+")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--kv", default="100,400")
    ap.add_argument("--dt", default="0.002,0.001,0.0005")
    ap.add_argument("--integrators", default="implicitfast,implicit,rk4")
    a = ap.parse_args()
    tasks = list(itertools.product(a.artifacts, [float(v) for v in a.kv.split(",")],
                                   [float(v) for v in a.dt.split(",")], a.integrators.split(",")))
    with ProcessPoolExecutor(a.jobs) as pool:
        results = list(pool.map(one, tasks))
    print("| manifold | leg kv | dt [ms] | integrator | CoP x p2p [mm] | p2p, 50 ms mean [mm] | dominant [Hz] | success | fell |")
    print("|---|---|---|---|---|---|---|---|---|")
    for (path, kv, dt, integ), res, err in results:
        name = path.rsplit("/", 1)[-1].removesuffix(".json")
        if res is None:
            print(f"| {name} | {kv:g} | {dt * 1e3:g} | {integ} | failed: {err} | | | | |")
        else:
            p2p, p2p_s, f, ok, fell = res
            print(f"| {name} | {kv:g} | {dt * 1e3:g} | {integ} | {p2p * 1e3:.1f} | {p2p_s * 1e3:.1f} | {f:.1f} | {ok} | {fell} |")


if __name__ == "__main__":
    main()
