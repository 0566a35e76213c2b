"""Do the verdicts hold outside MuJoCo? MuJoCo against PyBullet (issue 22, docs/simulation.md).

Three parts:

    # 1. the frozen default posture at rest for 5 s in both engines: CoP of each, their difference, drift
    python benchmarks/engine_compare.py rest conditional.json

    # 2. the grids: run `stsopt simulate` once per engine with --record (same artifacts and grid), then
    stsopt simulate c.json f.json r.json --no-frozen --record --out mj
    stsopt simulate c.json f.json r.json --no-frozen --record --engine pybullet --out pb
    python benchmarks/engine_compare.py grids mj pb      # results.csv and rollout_*.json of both folders
    #    (several folders per engine: --mujoco mj1 mj2 --pybullet pb1 pb2 ...)

    # 3. wall time per rollout of both engines in the same process (one cell per manifold)
    python benchmarks/engine_compare.py timing c.json f.json r.json [--cell 150,2.5] [--repeat 1]

`grids` prints, per manifold: the success counts in each engine, the per-cell
verdict agreement (% of cells and Cohen's kappa), the cells that disagree, the
RMS difference of the CoP traces at the recorded (middle) cell and the
fall-time differences of the cells where both engines fell.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from pathlib import Path

import numpy as np


def cohen_kappa(a: np.ndarray, b: np.ndarray) -> float:
    """Cohen's kappa of two boolean verdict vectors (1: perfect agreement, 0: chance); NaN when undefined."""
    a, b = np.asarray(a, dtype=bool), np.asarray(b, dtype=bool)
    observed = float(np.mean(a == b))
    pa, pb = float(np.mean(a)), float(np.mean(b))
    expected = pa * pb + (1 - pa) * (1 - pb)
    return math.nan if expected == 1.0 else (observed - expected) / (1.0 - expected)


def read_results(folders: list[str]) -> dict[str, dict[tuple[float, float], dict]]:
    """label -> (M, h) -> row of the results.csv files in `folders`."""
    out: dict = {}
    for folder in folders:
        with open(Path(folder) / "results.csv", newline="") as fh:
            for row in csv.DictReader(fh):
                out.setdefault(row["manifold"], {})[(float(row["M_N"]), float(row["h_s"]))] = row
    return out


def read_series(folders: list[str], label: str) -> dict | None:
    """The recorded series of `label` (rollout_LABEL.json) in `folders`, or None."""
    for folder in folders:
        path = Path(folder) / f"rollout_{label}.json"
        if path.is_file():
            doc = json.loads(path.read_text())
            return {"peak": doc["peak"], "rise_time": doc["rise_time"],
                    **{k: np.asarray(v, dtype=float) for k, v in doc["series"].items()}}
    return None


def _true(text: str) -> bool:
    return text.strip().lower() in ("1", "true", "yes")


def cmd_grids(args) -> None:
    mj, pb = read_results(args.mujoco), read_results(args.pybullet)
    print("| manifold | cells | MuJoCo success | PyBullet success | MuJoCo upright | PyBullet upright | agree [%] | "
          "kappa | RMS CoP difference at the recorded cell [mm] | fall-time difference [s] (both fell) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    details = []
    for label in [k for k in mj if k in pb]:
        cells = sorted(set(mj[label]) & set(pb[label]))
        if not cells:
            continue
        s_mj = np.array([_true(mj[label][c]["success"]) for c in cells])
        s_pb = np.array([_true(pb[label][c]["success"]) for c in cells])
        up_mj = sum(not (_true(mj[label][c]["fell"]) or _true(mj[label][c].get("unstable", "False"))) for c in cells)
        up_pb = sum(not (_true(pb[label][c]["fell"]) or _true(pb[label][c].get("unstable", "False"))) for c in cells)
        dt_fall = [float(pb[label][c]["fall_time_s"]) - float(mj[label][c]["fall_time_s"]) for c in cells
                   if _true(mj[label][c]["fell"]) and _true(pb[label][c]["fell"])]
        fall_text = (f"{len(dt_fall)} cells: mean {np.mean(dt_fall):+.2f}, median {np.median(dt_fall):+.2f}, "
                     f"max abs {np.max(np.abs(dt_fall)):.2f}" if dt_fall else "none fell in both")
        rms = "n/a"
        a, b = read_series(args.mujoco, label), read_series(args.pybullet, label)
        if a is not None and b is not None and (a["peak"], a["rise_time"]) == (b["peak"], b["rise_time"]):
            n = min(len(a["t"]), len(b["t"]))
            if np.allclose(a["t"][:n], b["t"][:n]):
                d = a["cop"][:n, 0] - b["cop"][:n, 0]
                rms = f"{1e3 * float(np.sqrt(np.mean(d * d))):.1f} (M = {a['peak']:g} N, h = {a['rise_time']:g} s, {n} samples)"
        print(f"| {label} | {len(cells)} | {int(s_mj.sum())} | {int(s_pb.sum())} | {up_mj} | {up_pb} | "
              f"{100 * float(np.mean(s_mj == s_pb)):.0f} | {cohen_kappa(s_mj, s_pb):.2f} | {rms} | {fall_text} |")
        for c, x, y in zip(cells, s_mj, s_pb):
            if x != y:
                details.append((label, c, mj[label][c], pb[label][c]))
    if details:
        print("\nCells that disagree (M [N], h [s]: MuJoCo | PyBullet failure reason and time):")
        for label, (M, h), r_mj, r_pb in details:
            def what(r):
                return "success" if _true(r["success"]) else f"{r['failure_reason']} at {float(r['failure_time_s']):.2f} s"
            print(f"- {label} M = {M:g}, h = {h:g}: MuJoCo {what(r_mj)} (worst margin {1e3 * float(r_mj['worst_cop_margin_m']):.1f} mm) "
                  f"| PyBullet {what(r_pb)} (worst margin {1e3 * float(r_pb['worst_cop_margin_m']):.1f} mm)")


def _settings(engine: str, **kw):
    from stsopt.sim import SimSettings

    return SimSettings(engine=engine, timestep=0.002 if engine == "mujoco" else 0.0005, **kw)


def cmd_rest(args) -> None:
    from stsopt.manifold import load_manifold
    from stsopt.sim import frozen_default, rollout

    manifold = frozen_default(load_manifold(args.artifact))
    series = {}
    for engine in ("mujoco", "pybullet"):
        t0 = time.perf_counter()
        # the default posture after the pre-roll, then 5 s at zero force (M = 0: the "pull" lasts 2h = 5 s)
        r = rollout(manifold, 0.0, 2.5, _settings(engine, settle=0.0), record=True, label=engine)
        wall = time.perf_counter() - t0
        S = r.series
        keep = S["t"] >= 0.0
        series[engine] = (S["t"][keep], S["cop"][keep, 0], S["qpos"][keep] if "qpos" in S else None, S["q"][keep])
        cop = S["cop"][keep, 0]
        first, last = cop[S["t"][keep] < 1.0], cop[S["t"][keep] > 4.0]
        print(f"{engine}: success {r.success}, CoP x from the soles' midpoint mean {1e3 * cop.mean():+.2f} mm, "
              f"range {1e3 * np.ptp(cop):.2f} mm, drift (mean of the last s - first s) "
              f"{1e3 * (last.mean() - first.mean()):+.3f} mm, base x drift "
              f"{1e3 * (S['q'][keep][-1, 0] - S['q'][keep][0, 0]):+.3f} mm, largest sole slip {1e3 * r.max_slip:.3f} mm, "
              f"wall {wall:.1f} s (with the pre-roll)")
    t_a, c_a, _, _ = series["mujoco"]
    t_b, c_b, _, _ = series["pybullet"]
    n = min(len(t_a), len(t_b))
    d = c_a[:n] - c_b[:n]
    print(f"CoP x, MuJoCo - PyBullet over 5 s: mean {1e3 * d.mean():+.2f} mm, largest |difference| "
          f"{1e3 * np.abs(d).max():.2f} mm ({n} samples at 100 Hz)")


def cmd_timing(args) -> None:
    from stsopt.manifold import load_manifold
    from stsopt.sim import rollout

    M, h = (float(v) for v in args.cell.split(","))
    print(f"| manifold | cell | MuJoCo [s] | PyBullet [s] | ratio | simulated [s] |")
    print("|---|---|---|---|---|---|")
    for path in args.artifacts:
        manifold = load_manifold(path)
        walls = {}
        for engine in ("mujoco", "pybullet"):
            settings = _settings(engine)
            rollout(manifold, M, h, settings, record=False)  # model and settled state built and cached
            times = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                r = rollout(manifold, M, h, settings, record=False)
                times.append(time.perf_counter() - t0)
            walls[engine] = (min(times), r.sim_time)
        print(f"| {manifold.variant} | M = {M:g} N, h = {h:g} s | {walls['mujoco'][0]:.2f} | {walls['pybullet'][0]:.2f} | "
              f"{walls['pybullet'][0] / walls['mujoco'][0]:.1f} | {walls['mujoco'][1]:.1f} / {walls['pybullet'][1]:.1f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("grids")
    g.add_argument("mujoco_dir", nargs="?")
    g.add_argument("pybullet_dir", nargs="?")
    g.add_argument("--mujoco", nargs="*", default=[])
    g.add_argument("--pybullet", nargs="*", default=[])
    r = sub.add_parser("rest")
    r.add_argument("artifact")
    t = sub.add_parser("timing")
    t.add_argument("artifacts", nargs="+")
    t.add_argument("--cell", default="150,2.5")
    t.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    if args.cmd == "grids":
        args.mujoco = ([args.mujoco_dir] if args.mujoco_dir else []) + args.mujoco
        args.pybullet = ([args.pybullet_dir] if args.pybullet_dir else []) + args.pybullet
        cmd_grids(args)
    elif args.cmd == "rest":
        cmd_rest(args)
    else:
        cmd_timing(args)


if __name__ == "__main__":
    main()
