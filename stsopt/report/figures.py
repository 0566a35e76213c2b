"""Comparison figures (Matplotlib, headless), readable at paper size.

Every function takes evaluated manifolds and a path, writes one PNG and
returns the path. Sizes are in inches at `DPI`.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.colors import TwoSlopeNorm

from stsopt.analysis.metrics import ManifoldEvaluation
from stsopt.files import new_figure, save_figure

DPI = 150
STYLE = {
    "pointwise": {"color": "#7f7f7f", "marker": "o", "markersize": 2.5, "linewidth": 1.0, "label": "pointwise (table)"},
    "functional": {"color": "#1f77b4", "linewidth": 1.6, "label": "functional (standard cost)"},
    "robust": {"color": "#d62728", "linewidth": 1.6, "label": "robust"},
    "conditional": {"color": "#2ca02c", "linewidth": 1.6, "label": "conditional (s-conditioned robust)"},
}
RC = {"font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "legend.fontsize": 7,
      "xtick.labelsize": 7, "ytick.labelsize": 7}


def _style(variant: str) -> dict:
    return dict(STYLE.get(variant, {"linewidth": 1.2, "label": variant}))


def _save(fig, path: Path) -> Path:
    return save_figure(fig, path, dpi=DPI)


def mirror_twins(evals: dict[str, ManifoldEvaluation], joint_names: list[str],
                 atol: float = 1e-9) -> dict[int, tuple[int, int]]:
    """Joints whose curve is another joint's, or its negative, in every variant (left/right mirror
    twins of a coordination matrix): {twin index: (index of the joint shown, sign)}, the first of
    each pair shown. Checked on the evaluated curves themselves, samples and dense."""
    twins: dict[int, tuple[int, int]] = {}
    for j in range(len(joint_names)):
        for i in range(j):
            if i in twins:
                continue
            for sign in (1, -1):
                if all(np.allclose(e.q_dense[:, j], sign * e.q_dense[:, i], rtol=0.0, atol=atol)
                       and np.allclose(e.q_samples[:, j], sign * e.q_samples[:, i], rtol=0.0, atol=atol)
                       for e in evals.values()):
                    twins[j] = (i, sign)
                    break
            if j in twins:
                break
    return twins


def joint_angles(evals: dict[str, ManifoldEvaluation], joint_names: list[str], f_max: float,
                 highlight: str, path: Path) -> Path:
    """Joint angle vs applied force, one panel per active joint (paper Fig. 3a).

    A mirror twin (`mirror_twins`: the right joint equal to the left one, or to its negative, in every
    variant) gets no panel of its own: its pair's panel is titled with both names. Every panel has
    its force tick labels.
    """
    twins = mirror_twins(evals, joint_names)
    pairs = {i: (j, sign) for j, (i, sign) in twins.items()}
    shown = [k for k in range(len(joint_names)) if k not in twins]
    n = len(shown)
    cols = min(4, n)
    rows = int(np.ceil(n / cols))
    with matplotlib.rc_context(RC):
        fig, axes = new_figure(rows, cols, figsize=(7.0, 1.6 * rows + 0.5), squeeze=False)
        for slot, k in enumerate(shown):
            ax = axes.flat[slot]
            name = joint_names[k]
            for variant, e in evals.items():
                st = _style(variant)
                if variant == "pointwise":
                    ax.plot(e.s_samples * f_max, e.q_samples[:, k], **st)
                else:
                    st.pop("marker", None)
                    ax.plot(e.s_dense * f_max, e.q_dense[:, k], **st)
            title = name.replace("_joint", "")
            if k in pairs:
                twin, sign = pairs[k]
                title += f" = {'' if sign > 0 else '-'}{joint_names[twin].replace('_joint', '')}"
            highlighted = highlight in (name, joint_names[pairs[k][0]] if k in pairs else None)
            ax.set_title(title, fontweight="bold" if highlighted else "normal")
            if highlighted:
                for spine in ax.spines.values():
                    spine.set_linewidth(2.0)
                    spine.set_color("#d62728")
            ax.grid(alpha=0.3)
            ax.set_xlim(0, f_max)
            if slot % cols == 0:
                ax.set_ylabel("angle [rad]")
            if slot + cols >= n:  # the lowest panel of its column
                ax.set_xlabel("applied force f [N]")
        for ax in axes.flat[n:]:
            ax.set_visible(False)
        handles, labels = axes.flat[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="upper center", ncol=len(labels), frameon=False)
        fig.tight_layout(rect=(0, 0, 1, 0.95))
        return _save(fig, path)


def zmp_own_force(evals: dict[str, ManifoldEvaluation], band, foot_edges, f_max: float, path: Path) -> Path:
    """Static ZMP at the own force vs force, with the band and the foot edges (paper Fig. 3b)."""
    with matplotlib.rc_context(RC):
        fig, ax = new_figure(figsize=(3.5, 3.3))
        ax.axhspan(band[0], band[1], color="#2ca02c", alpha=0.12, label=f"band [{band[0]:+.3f}, {band[1]:+.3f}] m")
        for edge in foot_edges:
            ax.axhline(edge, color="k", linestyle="--", linewidth=0.8)
        ax.plot([], [], color="k", linestyle="--", linewidth=0.8, label="foot edges")
        for variant, e in evals.items():
            st = _style(variant)
            st.pop("marker", None)
            ax.plot(e.s_dense * f_max, e.zmp_own, **st)
        ax.set_xlabel("applied force f = s f_max [N]")
        ax.set_ylabel("static ZMP x [m]")
        ax.set_xlim(0, f_max)
        lo = min(foot_edges[0], band[0]) - 0.01
        hi = max(foot_edges[1], band[1]) + 0.01
        ax.set_ylim(lo, hi)
        ax.grid(alpha=0.3)
        # below the axes: inside, it covers the curves of four variants
        handles, labels = ax.get_legend_handles_labels()
        fig.legend(handles, labels, loc="lower center", ncol=2, frameon=False, fontsize=6)
        fig.tight_layout(rect=(0, 0.2, 1, 1))
        return _save(fig, path)


def stability_maps(evals: dict[str, ManifoldEvaluation], band, f_max: float, path: Path) -> Path:
    """Static ZMP over (manifold position s, applied force p), band contour, per variant."""
    names = list(evals)
    vmax = max(np.abs(e.zmp_grid).max() for e in evals.values())
    norm = TwoSlopeNorm(vmin=-vmax, vcenter=0.0, vmax=vmax)
    with matplotlib.rc_context(RC):
        fig, axes = new_figure(1, len(names), figsize=(7.0, 2.9), sharey=True, squeeze=False)
        fig.subplots_adjust(left=0.08, right=0.86, bottom=0.24, top=0.84, wspace=0.14)
        for ax, name in zip(axes[0], names):
            e = evals[name]
            mesh = ax.pcolormesh(e.s_dense, e.forces, e.zmp_grid.T, cmap="RdBu_r", norm=norm, shading="auto")
            ax.contour(e.s_dense, e.forces, e.zmp_grid.T, levels=list(band), colors="k", linewidths=1.0)
            ax.plot([0, 1], [0, f_max], color="k", linestyle=":", linewidth=0.9)
            inside = ((e.zmp_grid >= band[0]) & (e.zmp_grid <= band[1])).mean()
            title = _style(name)["label"] if len(names) <= 3 else name  # four long labels overlap at 7 in
            ax.set_title(f"{title}\n{100 * inside:.0f}% of (s, p) in band")
            ax.set_xlabel("manifold position s")
            ax.set_xticks([0.0, 0.5, 1.0], ["0", "0.5", "1"])
        axes[0][0].set_ylabel("applied force p [N]")
        cbar = fig.colorbar(mesh, cax=fig.add_axes((0.88, 0.24, 0.015, 0.6)))
        cbar.set_label("static ZMP x [m]")
        fig.text(0.01, 0.015, f"solid: ZMP = {band[1]:+g} m, dashed: ZMP = {band[0]:+g} m (band edges); "
                 "dotted: own force p = s f_max", fontsize=6)
        return _save(fig, path)


def posture_strip(views: dict, band, path: Path) -> Path:
    """The robot at several s from the side, one row per variant (MuJoCo or stick figure)."""
    names = list(views)
    cols = len(next(iter(views.values())).s)
    with matplotlib.rc_context(RC):
        fig, axes = new_figure(len(names), cols, figsize=(7.0, 2.0 * len(names) + 0.3), squeeze=False)
        for r, name in enumerate(names):
            v = views[name]
            for c in range(cols):
                ax = axes[r][c]
                if v.images[c] is not None:
                    ax.imshow(v.images[c])
                    ax.set_xticks([])
                    ax.set_yticks([])
                else:
                    _stick(ax, v, c, band)
                title = f"s = {v.s[c]:.2f}"
                if c == 0:
                    ax.set_ylabel(_style(name)["label"])
                ax.set_title(title)
        fig.text(0.01, 0.005, "red: CoM; dark green disc: static ZMP at the own force; light green: band; "
                 "black bars: foot edges; blue: hand path over s (all drawn in front of the robot)", fontsize=6)
        fig.tight_layout(rect=(0, 0.02, 1, 1))
        return _save(fig, path)


def _stick(ax, views, c, band) -> None:
    joints = views.joints_xz[c]
    ax.plot(joints[:, 0], joints[:, 2], "o", color="#444444", markersize=1.5)
    ax.axhline(0.0, color="k", linewidth=0.8)
    ax.axvspan(band[0], band[1], ymax=0.03, color="#2ca02c", alpha=0.5)
    ax.plot(views.com[c, 0], views.com[c, 2], "o", color="#d62728", markersize=5)
    ax.plot(views.zmp[c], 0.0, "o", color="#2ca02c", markersize=5)
    ax.plot(views.hand_path[:, 0], views.hand_path[:, 2], color="#1f77b4", linewidth=1.2)
    ax.set_aspect("equal")
    ax.set_xlim(-0.6, 0.6)
    ax.set_ylim(-0.05, 1.6)
    ax.set_xlabel("x [m]")


def sweep_plot(key: str, values: list, rows: list[dict], path: Path) -> Path:
    """Metrics against the swept setting, one line per variant."""
    panels = [("max_jump", "largest jump [rad]"), ("mean_tolerated_force", "mean tolerated force [N]"),
              ("worst_excursion", "worst ZMP excursion [m]"), ("solve_time", "solve time [s]")]
    variants = sorted({r["variant"] for r in rows}, key=lambda v: list(STYLE).index(v) if v in STYLE else 9)
    numeric = all(isinstance(v, (int, float)) for v in values)
    x = np.asarray(values, dtype=float) if numeric else np.arange(len(values))
    with matplotlib.rc_context(RC):
        fig, axes = new_figure(1, len(panels), figsize=(7.0, 2.2))
        for ax, (metric, label) in zip(axes, panels):
            for variant in variants:
                y = [next(float(r[metric]) for r in rows if r["variant"] == variant and r["value"] == str(v))
                     for v in values]
                st = _style(variant)
                st.setdefault("marker", "o")
                st["markersize"] = 3
                ax.plot(x, y, **st)
            ax.set_xlabel(key)
            ax.set_ylabel(label)
            if not numeric:
                ax.set_xticks(x, [str(v) for v in values])
            ax.grid(alpha=0.3)
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="upper center", ncol=len(labels), frameon=False)
        fig.tight_layout(rect=(0, 0, 1, 0.88))
        return _save(fig, path)


SWEEP_PANELS = (("objective", "robust / standard cost [m$^2$]"), ("mean_tolerated_force", "mean tolerated force [N]"),
                ("solve_time", "solve time [s]"))


def sweep_heatmaps(result, path: Path) -> Path:
    """Objective, mean tolerated force and solve time over a sweep grid.

    Two swept settings: one heat map per quantity (first key on the y axis),
    cells that failed or did not verify hatched. One setting: curves.
    """
    keys = result.keys
    if len(keys) > 2:
        raise ValueError(f"sweep plot: {len(keys)} swept settings; a figure shows one or two")
    with matplotlib.rc_context(RC):
        fig, axes = new_figure(1, len(SWEEP_PANELS), figsize=(7.2, 2.5 if len(keys) == 2 else 2.2))
        ok = result.grid("success") * result.grid("verified")
        for ax, (column, label) in zip(axes, SWEEP_PANELS):
            values = result.grid(column)
            if len(keys) == 1:
                x = _axis_values(result.values[keys[0]])
                ax.plot(x, values, marker="o", markersize=3, color="#d62728")
                ax.plot(x[ok == 0], values[ok == 0], "x", color="k", label="failed / not verified")
                ax.set_xlabel(keys[0])
                ax.set_ylabel(label)
                ax.grid(alpha=0.3)
                continue
            ys, xs = _axis_values(result.values[keys[0]]), _axis_values(result.values[keys[1]])
            image = ax.pcolormesh(_edges(xs), _edges(ys), values, shading="flat", cmap="viridis")
            fig.colorbar(image, ax=ax, fraction=0.046, pad=0.04)
            bad = np.argwhere(ok == 0)
            if len(bad):
                ax.plot(xs[bad[:, 1]], ys[bad[:, 0]], "x", color="w", markersize=4)
            ax.set_xlabel(keys[1])
            ax.set_ylabel(keys[0])
            ax.set_title(label)
        fig.tight_layout()
        return _save(fig, path)


def _axis_values(values: list) -> np.ndarray:
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    return np.asarray(values, dtype=float) if numeric else np.arange(len(values), dtype=float)


def _edges(centres: np.ndarray) -> np.ndarray:
    """Cell edges around sorted or unsorted centres (midpoints; half a step beyond the ends)."""
    if len(centres) == 1:
        return np.array([centres[0] - 0.5, centres[0] + 0.5])
    mid = 0.5 * (centres[1:] + centres[:-1])
    return np.concatenate([[2 * centres[0] - mid[0]], mid, [2 * centres[-1] - mid[-1]]])
