"""Results of `stsopt simulate`: results.csv, the grid figure, a cell's time series,
an optional rendered frame strip, and summary.md.

Figures are drawn outside pyplot (no backend chosen, nothing registered) and every file is written
atomically (temporary file, then rename). Every column of `results.csv` is
deterministic except the last two, `TIMING_COLUMNS` (the controller's wall time
per step, `control_ms_median` and `control_ms_p99` [ms]): without them
(`without_timing`) reruns and any `--jobs` give identical files.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from stsopt.files import new_figure, save_figure, write_atomic
from stsopt.manifold.manifold import Manifold
from stsopt.sim.controllers import DEFAULT_CONTROLLER
from stsopt.sim.grid import GridResult
from stsopt.sim.rollout import RolloutResult
from stsopt.sim.settings import SimSettings, gains_text

SUCCESS_COLOR = "#43a047"
FAILURE_COLOR = "#9e9e9e"

CSV_COLUMNS = [
    ("manifold", "label"), ("variant", None), ("artifact", None), ("M_N", "peak"), ("h_s", "rise_time"),
    ("success", "success"), ("fell", "fell"), ("failure_time_s", "failure_time"),
    ("fall_time_s", "fall_time"), ("failure_reason", "failure_reason"),
    ("worst_cop_margin_m", "worst_cop_margin"), ("left_band", "left_band"), ("band_excess_m", "band_excess"),
    ("cop_min_m", "cop_min"), ("cop_max_m", "cop_max"), ("max_slip_m", "max_slip"),
    ("max_base_error_m", "max_base_error"), ("max_pitch_error_rad", "max_pitch_error"),
    ("max_hand_drift_m", "max_hand_drift"),
    ("n_invalid_input", "n_invalid_input"), ("n_saturated", "n_saturated"),
    ("n_invalid_posture", "n_invalid_posture"), ("n_clipped", "n_clipped"), ("sim_time_s", "sim_time"),
    ("unstable", "unstable"),
]
#: the wall-time columns, last in results.csv (`RolloutResult` attributes; not deterministic)
TIMING_COLUMNS = [("control_ms_median", "control_ms_median"), ("control_ms_p99", "control_ms_p99")]


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        if math.isnan(value):
            return ""
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return f"{value:.6g}"
    text = str(value)
    return '"' + text.replace('"', '""') + '"' if ("," in text or '"' in text) else text


def results_csv(grid: GridResult, variants: dict[str, str], artifacts: dict[str, str]) -> str:
    """CSV text of every rollout of the grid (one row per manifold x cell)."""
    lines = [",".join(name for name, _ in CSV_COLUMNS + TIMING_COLUMNS)]
    for label in grid.labels:
        for result in grid.results[label]:
            row = result.row()
            row["variant"] = variants.get(label, "")
            row["artifact"] = artifacts.get(label, "")
            row.update({key: getattr(result, key) for _, key in TIMING_COLUMNS})
            lines.append(",".join(_fmt(row[key] if key else row[name]) for name, key in CSV_COLUMNS + TIMING_COLUMNS))
    return "\n".join(lines) + "\n"


def without_timing(text: str) -> str:
    """results.csv text (of a grid or an ensemble) without its last `TIMING_COLUMNS`: the deterministic
    part, byte for byte (the timing values are numbers or empty, never quoted)."""
    names = ",".join(name for name, _ in TIMING_COLUMNS)
    lines = text.splitlines()
    if not lines or not lines[0].endswith("," + names):
        raise ValueError(f"not a results.csv whose last columns are {names}")
    n = len(TIMING_COLUMNS)
    return "\n".join(line.rsplit(",", n)[0] for line in lines) + "\n"


def write_results_csv(grid: GridResult, path: str | Path, variants: dict[str, str] | None = None,
                      artifacts: dict[str, str] | None = None) -> Path:
    path = Path(path)
    write_atomic(path, results_csv(grid, variants or {}, artifacts or {}))
    return path


def _save_figure(fig, path: Path) -> Path:
    """Save a matplotlib figure atomically as PNG."""
    return save_figure(fig, path, dpi=130)


def _edges(values: np.ndarray) -> np.ndarray:
    """Cell edges around grid values (for pcolormesh)."""
    v = np.asarray(values, dtype=float)
    if len(v) == 1:
        step = max(abs(v[0]) * 0.1, 0.5)
        return np.array([v[0] - step, v[0] + step])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def grid_figure(grid: GridResult, path: str | Path) -> Path:
    """The paper's Fig. 4: M (columns) x h (rows), green success, gray failure, one panel per manifold.

    A cross marks the failed cells where the robot fell (base, trunk or soles
    out of bounds); gray cells without a cross only touched the support edge.
    """
    from matplotlib.colors import ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    n = len(grid.labels)
    fig, axes = new_figure(1, n, figsize=(4.2 * n + 0.6, 4.3), squeeze=False, sharey=True)
    cmap = ListedColormap([FAILURE_COLOR, SUCCESS_COLOR])
    xe, ye = _edges(grid.peaks), _edges(grid.rise_times)
    counts, upright = grid.counts(), grid.upright_counts()
    total = len(grid.peaks) * len(grid.rise_times)
    for ax, label in zip(axes[0], grid.labels):
        ok = grid.success_matrix(label)
        ax.pcolormesh(xe, ye, ok.astype(float), cmap=cmap, vmin=0, vmax=1, edgecolors="white", linewidth=1.5)
        fell = [(r.peak, r.rise_time) for r in grid.results[label] if r.fell]
        if fell:
            ax.plot(*zip(*fell), "x", color="#424242", markersize=6, mew=1.3)
        ax.set_title(f"{label}: {counts[label]}/{total} succeeded\n({upright[label]}/{total} did not fall)",
                     fontsize=10)
        ax.set_xlabel("peak force M [N]")
        ax.set_xticks(grid.peaks)
        ax.set_xticklabels([f"{v:g}" for v in grid.peaks], rotation=90 if len(grid.peaks) > 6 else 0,
                           fontsize=8)
        ax.set_yticks(grid.rise_times)
        ax.set_yticklabels([f"{v:g}" for v in grid.rise_times], fontsize=8)
        ax.set_xlim(xe[0], xe[-1])
        ax.set_ylim(ye[0], ye[-1])
    axes[0][0].set_ylabel("rise time h [s] (force lasts 2h)")
    handles = [Patch(color=SUCCESS_COLOR, label="success"), Patch(color=FAILURE_COLOR, label="failure"),
               Line2D([], [], marker="x", color="#424242", linestyle="", label="robot fell")]
    fig.legend(handles=handles, loc="lower center", ncol=3, frameon=False, fontsize=9)
    fig.suptitle("Human pull f(t) = M sin(\u03c0t / 2h), 0 \u2264 t \u2264 2h, then settling", fontsize=11)
    fig.tight_layout(rect=(0, 0.07, 1, 0.95))
    return _save_figure(fig, Path(path))


def shown_joints(items: list[tuple[Manifold, RolloutResult]], count: int = 4) -> list[str]:
    """The joints of the time-series figure, the same in every column: one joint per coordinate of the
    first manifold's C (its largest entry not yet shown; learned synergies have no zeros and share
    joints), a joint whose row of C is a shown row up to its sign (a mirror twin) skipped; those that
    move the most over all the rollouts first, only joints every manifold has."""
    manifold = items[0][0]
    names = manifold.joint_names
    C = np.asarray(manifold.coordination)
    firsts: list[int] = []
    for c in range(C.shape[1]):
        for row in np.argsort(-np.abs(C[:, c]), kind="stable"):
            if abs(C[row, c]) > 0 and not any(np.allclose(np.abs(C[row]), np.abs(C[f])) for f in firsts):
                firsts.append(int(row))
                break
    common = [i for i in firsts if all(names[i] in m.joint_names for m, _ in items)]
    span = {i: 0.0 for i in common}
    for m, result in items:
        q = result.series["q_cmd"]
        if len(q):
            for i in common:
                j = m.joint_names.index(names[i])
                span[i] += float(np.nanmax(q[:, j]) - np.nanmin(q[:, j]))
    common.sort(key=lambda i: -span[i])
    return [names[i] for i in common[:count]]


def _outside_legend(ax, handles=None) -> None:
    """The legend of a row, right of its last panel (never on the data)."""
    kwargs = {"handles": handles} if handles is not None else {}
    ax.legend(**kwargs, fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0,
              frameon=False)


def timeseries_figure(items: list[tuple[Manifold, RolloutResult]], path: str | Path,
                      foot_edges: tuple[float, float] | None = None) -> Path:
    """Time series of one cell, one column per manifold.

    Rows: force (applied, measured) [N]; s; the same key joints in every column, each in its own
    colour, commanded (dashed) vs actual (solid) [rad]; CoP x (contact forces) and the static ZMP of
    the simulated state against the band and the foot edges [m]; trunk (base) pitch actual vs
    reference [rad]. Each row's legend sits right of its last panel.
    """
    from matplotlib import rcParams
    from matplotlib.lines import Line2D

    n = len(items)
    fig, axes = new_figure(5, n, figsize=(4.2 * n + 2.6, 12.0), squeeze=False, sharex="col", layout="constrained")
    colors = rcParams["axes.prop_cycle"].by_key()["color"]
    joints = shown_joints(items)
    joint_colors = {name: colors[k % len(colors)] for k, name in enumerate(joints)}
    for col, (manifold, result) in enumerate(items):
        S = result.series
        t = S["t"]
        last = col == n - 1
        ax = axes[0][col]
        status = "success" if result.success else (
            f"failed at {result.failure_time:.2f} s" + (f", fell at {result.fall_time:.2f} s" if result.fell else ""))
        ax.set_title(f"{result.label}: M = {result.peak:g} N, h = {result.rise_time:g} s\n{status}", fontsize=10)
        ax.plot(t, S["force"], color=colors[0], label="applied f (total)")
        ax.plot(t, S["force_measured"], ":", color=colors[1], label="measured")
        ax.axhline(manifold.f_max, color="k", lw=0.8, ls="--", label="f_max")
        ax.set_ylabel("horizontal force [N]")

        ax = axes[1][col]
        ax.plot(t, S["s"], color=colors[2])
        ax.set_ylim(-0.05, 1.05)
        ax.set_ylabel("manifold position s")

        ax = axes[2][col]
        for name in joints:
            j = manifold.joint_names.index(name)
            ax.plot(t, S["q_cmd"][:, j], "--", color=joint_colors[name], lw=1.0)
            ax.plot(t, S["q_act"][:, j], "-", color=joint_colors[name], lw=1.2)
        ax.set_ylabel("joint angle [rad]")

        ax = axes[3][col]
        lo, hi = manifold.band
        ax.axhspan(lo, hi, color=SUCCESS_COLOR, alpha=0.15, label=f"band [{lo:+g}, {hi:+g}] m")
        if foot_edges is not None:
            for e in foot_edges:
                ax.axhline(e, color="k", lw=1.0, ls="--")
            ax.plot([], [], "k--", lw=1.0, label="foot edges")
        ax.plot(t, S["cop"][:, 0], lw=1.0, color=colors[0], label="CoP (contact forces)")
        ax.plot(t, S["zmp_static"], lw=1.0, alpha=0.8, color=colors[1], label="static ZMP\n(stsopt, simulated state)")
        span = max(abs(v) for v in (foot_edges or (lo, hi)))
        ax.set_ylim(-1.6 * span, 1.6 * span)  # the support region; a fall leaves it
        ax.set_ylabel("x from the soles' midpoint [m]")

        ax = axes[4][col]
        ax.plot(t, S["pitch"], color=colors[0], label="actual")
        ax.plot(t, S["pitch_ref"], "--", color=colors[1], label="reference\n(commanded posture)")
        ax.set_ylabel("trunk (base) pitch [rad]")
        ax.set_xlabel("time since the force started [s]")
        for row in axes[:, col]:
            if not result.success:
                row.axvline(result.failure_time, color="#c62828", lw=0.9, ls=":")
            if result.fell:
                row.axvline(result.fall_time, color="#c62828", lw=1.2)
            row.grid(alpha=0.3)
        if last:
            for r in (0, 3, 4):
                _outside_legend(axes[r][col])
            _outside_legend(axes[2][col], [Line2D([], [], color=joint_colors[name], label=name.replace("_joint", ""))
                                           for name in joints]
                            + [Line2D([], [], color="k", ls="--", lw=1.0, label="commanded"),
                               Line2D([], [], color="k", lw=1.2, label="actual")])
            fails = [Line2D([], [], color="#c62828", lw=0.9, ls=":", label="failure"),
                     Line2D([], [], color="#c62828", lw=1.2, label="fall")]
            _outside_legend(axes[1][col], fails)
    return _save_figure(fig, Path(path))


def render_strip(manifold: Manifold, result: RolloutResult, path: str | Path, settings: SimSettings,
                 frames: int = 6, width: int = 360, height: int = 480) -> tuple[Path | None, str]:
    """Side-view frames of a recorded rollout (MuJoCo offscreen renderer, `MUJOCO_GL=egl`).

    Only a missing GL stack (the renderer cannot be created) gives the
    fallback; an error in the model or in drawing propagates.

    Returns:
        (path, '') or (None, why rendering was unavailable).
    """
    from stsopt.model.mujoco import import_mujoco, side_camera
    from stsopt.sim.measure import hand_point
    from stsopt.sim.mjcf import sim_model_for

    S = result.series
    if S is None or len(S["t"]) == 0:
        return None, "the rollout has no recorded series"
    mujoco = import_mujoco()
    sim = sim_model_for(manifold, settings, visual=True)
    model = sim.model
    data = mujoco.MjData(model)
    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as exc:  # noqa: BLE001 - the GL stack is optional (EGL, OSMesa): say why and go on
        return None, f"MuJoCo offscreen rendering unavailable ({type(exc).__name__}: {str(exc)[:120]})"
    camera = side_camera(lookat_z=0.6, distance=2.9)
    picks = np.unique(np.linspace(0, len(S["t"]) - 1, frames).round().astype(int))
    images = []
    try:
        for k in picks:
            data.qpos[:] = sim.qpos(S["q"][k])
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=camera)
            scene = renderer.scene
            fx = float(S["force"][k]) / max(len(sim.hand_points), 1)
            for body, local in sim.hand_points:
                if fx <= 0 or scene.ngeom >= scene.maxgeom:
                    continue
                p = hand_point(data, body, local)
                g = scene.geoms[scene.ngeom]
                mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_ARROW, np.zeros(3), np.zeros(3), np.eye(3).ravel(),
                                    np.array([0.85, 0.1, 0.1, 1.0], np.float32))
                mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_ARROW, 0.02, p, p + np.array([fx / 150.0, 0, 0]))
                scene.ngeom += 1
            images.append(renderer.render().copy())
    finally:
        renderer.close()
    fig, axes = new_figure(1, len(images), figsize=(2.2 * len(images), 3.2), squeeze=False)
    for ax, k, img in zip(axes[0], picks, images):
        ax.imshow(img)
        ax.set_axis_off()
        ax.set_title(f"t = {S['t'][k]:.1f} s\nf = {S['force'][k]:.0f} N, s = {S['s'][k]:.2f}", fontsize=8)
    fig.suptitle(f"{result.label}: M = {result.peak:g} N, h = {result.rise_time:g} s "
                 f"({'success' if result.success else 'failure'}; red arrows: hand forces)", fontsize=9)
    fig.tight_layout()
    return _save_figure(fig, Path(path)), ""


def summary_markdown(grid: GridResult, settings: SimSettings, artifacts: dict[str, str], files: list[str],
                     command: str = "", controller: str = DEFAULT_CONTROLLER, robots: dict[str, str] | None = None) -> str:
    """summary.md: counts per manifold, settings, files, wall time; `robots`: robot name -> its sole boxes
    and servo gains (`stsopt.sim.adapt.fit_text`)."""
    total = len(grid.peaks) * len(grid.rise_times)
    counts, upright, unstable = grid.counts(), grid.upright_counts(), grid.unstable_counts()
    lines = ["# stsopt simulate", ""]
    if command:
        lines += [f"Command: `{command}`", ""]
    lines += [(f"Grid: M in {[float(f'{v:g}') for v in grid.peaks]} N x h in "
               f"{[float(f'{v:g}') for v in grid.rise_times]} s ({total} cells per manifold); "
               f"{grid.jobs} worker process{'' if grid.jobs == 1 else 'es'}, wall time {grid.wall_time:.1f} s."), "",
              ("| manifold | artifact | success | did not fall | unstable | median worst CoP margin [mm] | "
               "left the band | control step median / p99 [ms] |"),
              "|---|---|---|---|---|---|---|---|"]
    for label in grid.labels:
        rs = grid.results[label]
        margins = [r.worst_cop_margin for r in rs if math.isfinite(r.worst_cop_margin)]
        worst = f"{round(float(np.median(margins)) * 1e3, 1) + 0.0:.1f}" if margins else "-"
        lines.append(f"| {label} | {artifacts.get(label, '-') or '-'} | {counts[label]}/{total} | "
                     f"{upright[label]}/{total} | {unstable[label]}/{total} | {worst} | {sum(r.left_band for r in rs)}/{total} | "
                     f"{control_time_text(rs)} |")
    c = settings.criterion
    criterion = (f"Success criterion (docs/simulation.md): |base height - reference| <= "
                 f"{c.base_height_tol:g} m, |trunk pitch - reference| <= {c.pitch_tol:g} rad, sole tilt <= "
                 f"{c.sole_tilt_max:g} rad and lift <= {c.sole_lift_max:g} m, CoP at least "
                 f"{c.cop_margin_min * 1e3:g} mm inside the support polygon.")
    engine = (f"MuJoCo, {settings.integrator}" if settings.engine == "mujoco"
              else f"{settings.engine}, explicit PD servos")
    model = (f"Model: timestep {settings.timestep:g} s ({engine}), servos kp/kv "
             f"{gains_text(settings.gains) if settings.gains else 'per robot (below)'}"
             f"{', URDF effort limits' if settings.effort_limits else ''}, control {settings.control_rate:g} Hz "
             f"(setpoints: {settings.setpoint}, controller {controller}), pre-roll {settings.pre_roll:g} s, settle {settings.settle:g} s, "
             f"friction {settings.friction:g}, impratio {settings.impratio:g}, soles "
             f"{' x '.join(f'{v:g}' for v in settings.sole_size) + ' m' if settings.sole_size else 'per robot (below)'}.")
    worst = max((r for label in grid.labels for r in grid.results[label] if math.isfinite(r.control_ms_p99)),
                key=lambda r: r.control_ms_p99, default=None)
    timing = ("Control step: the wall time of each controller step (`time.perf_counter` around `Controller.step`), "
              "per rollout its median and 99th percentile (results.csv `control_ms_median`, `control_ms_p99`); "
              "the table gives their medians over the manifold's rollouts" +
              (f"; the largest p99 of a rollout was {worst.control_ms_p99:.3f} ms ({worst.label}, "
               f"M = {worst.peak:g} N, h = {worst.rise_time:g} s)." if worst is not None else ".") +
              " Wall times depend on the machine and its load.")
    lines += ["", criterion, "", model]
    if robots:
        lines += ["", "Per robot (`stsopt.sim.adapt`):", ""] + [f"- {name}: {text}" for name, text in robots.items()]
    lines += ["", timing]
    if sum(unstable.values()):
        lines += ["", (f"**{sum(unstable.values())} rollout(s) were numerically unstable** (NaN/inf state, a speed "
                       f"above 100 rad/s or m/s, or MuJoCo's instability warning; column `unstable` of results.csv): "
                       f"their verdict is a failure that says nothing about the manifold; use a smaller timestep or "
                       f"lower gains.")]
    lines += ["", "Files:", ""]
    lines += [f"- [{f}]({f})" for f in files]
    return "\n".join(lines) + "\n"


def control_time_text(results: list[RolloutResult]) -> str:
    """`0.081 / 0.190`: the medians over `results` of their control step median and p99 [ms] ('-': none)."""
    medians = [r.control_ms_median for r in results if math.isfinite(r.control_ms_median)]
    p99 = [r.control_ms_p99 for r in results if math.isfinite(r.control_ms_p99)]
    if not medians or not p99:
        return "-"
    return f"{float(np.median(medians)):.3f} / {float(np.median(p99)):.3f}"


# --- the ensemble ----------------------------------------------------------

def ensemble_results_csv(ensemble, variants: dict[str, str], artifacts: dict[str, str]) -> str:
    """results.csv of an ensemble: the grid's columns after a `member` column, members in order."""
    lines = ["member," + ",".join(name for name, _ in CSV_COLUMNS + TIMING_COLUMNS)]
    for m in ensemble.members:
        body = results_csv(ensemble.grids[m.name], variants, artifacts).splitlines()[1:]
        lines += [f"{_fmt(m.name)},{line}" for line in body]
    return "\n".join(lines) + "\n"


def ensemble_table_csv(ensemble) -> str:
    """ensemble.csv: member, description, manifold, success, did_not_fall, cells."""
    desc = {m.name: m.description for m in ensemble.members}
    lines = ["member,description,manifold,success,did_not_fall,cells"]
    lines += [",".join(_fmt(v) for v in (r["member"], desc[r["member"]], r["manifold"], r["success"],
                                         r["did_not_fall"], r["cells"])) for r in ensemble.table()]
    return "\n".join(lines) + "\n"


def ensemble_markdown(ensemble, compare: tuple[str, str] | None = None) -> str:
    """The ensemble table: one row per member, success / did-not-fall per manifold.

    With `compare = (a, b)` (e.g. conditional, functional) a last column says whether a >= b in success.
    """
    labels = ensemble.grids[ensemble.members[0].name].labels
    head = ["member", "what"] + [f"{label} success / upright" for label in labels]
    if compare:
        head.append(f"{compare[0]} >= {compare[1]}")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for m in ensemble.members:
        grid = ensemble.grids[m.name]
        cells = len(grid.peaks) * len(grid.rise_times)
        counts, upright = grid.counts(), grid.upright_counts()
        row = [m.name, m.description or "-"] + [f"{counts[label]}/{cells} / {upright[label]}/{cells}"
                                               for label in labels]
        if compare:
            a, b = compare
            row.append("yes" if counts[a] >= counts[b] else f"**no** ({counts[a]} < {counts[b]})")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def ensemble_figure(ensemble, path: str | Path) -> Path:
    """Success (solid) and did-not-fall (light) counts per member, one bar per manifold (from `ensemble.table()`)."""
    rows = ensemble.table()
    members = list(dict.fromkeys(r["member"] for r in rows))
    labels = list(dict.fromkeys(r["manifold"] for r in rows))
    cells = rows[0]["cells"]
    by = {(r["member"], r["manifold"]): r for r in rows}
    width = 0.8 / max(len(labels), 1)
    from matplotlib import rcParams

    colors = rcParams["axes.prop_cycle"].by_key()["color"]
    fig, ax = new_figure(figsize=(min(15.0, 3.0 + 0.8 * len(members)), 4.4))
    x = np.arange(len(members))
    for k, label in enumerate(labels):
        ok = [by[(n, label)]["success"] for n in members]
        up = [by[(n, label)]["did_not_fall"] for n in members]
        pos = x - 0.4 + width * (k + 0.5)
        ax.bar(pos, up, width, color=colors[k % len(colors)], alpha=0.3)
        ax.bar(pos, ok, width, color=colors[k % len(colors)], label=label)
    ax.set_xticks(x)
    ax.set_xticklabels(members, rotation=30, ha="right", fontsize=8)
    ax.set_ylim(0, cells * 1.2)
    ax.axhline(cells, color="k", lw=0.8, ls="--")
    ax.set_ylabel(f"cells out of {cells} (solid: success, light: did not fall)", fontsize=9)
    ax.set_title(f"Ensemble: {len(members)} members x {len(labels)} manifolds x {cells} cells", fontsize=10)
    ax.legend(fontsize=8, ncol=len(labels), loc="upper center")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return _save_figure(fig, Path(path))
