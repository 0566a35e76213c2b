"""`compare` for a 2-D manifold: stability maps over the (horizontal, vertical) force box.

For every force (f_h, f_v) of the box the robot, once it has followed the
force, stands in the posture its manifold picks for that force: q(s_h, s_v)
for a 2-D manifold, q(f_h / f_max) for a 1-D one (it cannot see f_v). The
map is the static ZMP (paper eq. 1, the full model with the vertical force)
of that posture under that force; inside the support band is stable. Each
2-D variant is compared with the 1-D manifold of the same variant and
settings (`force.vertical = []`), and with its slice at f_v = 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from stsopt.analysis.evaluate import evaluate_dense_casadi, static_zmp
from stsopt.analysis.verify import verify
from stsopt.files import new_figure, save_figure, write_atomic
from stsopt.manifold.manifold import Manifold
from stsopt.problem.settings import Problem


@dataclass
class ForceBoxMap:
    """Static ZMP of a manifold over the force box.

    Attributes:
        f_h: horizontal forces [N], shape (n_h,).
        f_v: vertical forces [N] (positive up), shape (n_v,).
        zmp: static ZMP [m], shape (n_h, n_v).
        inside: fraction of the box with the ZMP in the band.
        worst_excess: largest distance of the ZMP outside the band [m].
    """

    f_h: np.ndarray
    f_v: np.ndarray
    zmp: np.ndarray
    inside: float
    worst_excess: float


def force_box_map(manifold: Manifold, f_max: float, vertical: tuple[float, float], band: tuple[float, float],
                  n_h: int = 81, n_v: int = 41) -> ForceBoxMap:
    """The static ZMP of `manifold`'s posture for each force of [0, f_max] x `vertical` (symbolic kinematics)."""
    f_h = np.linspace(0.0, f_max, n_h)
    f_v = np.linspace(vertical[0], vertical[1], n_v)
    fh_grid, fv_grid = np.meshgrid(f_h, f_v, indexing="ij")
    if manifold.dims == 2:
        points = manifold.s_of_force(fh_grid.ravel(), fv_grid.ravel())
        dense = evaluate_dense_casadi(manifold, points)
        zmp = static_zmp(manifold, dense, fh_grid.ravel(), fv_grid.ravel()).reshape(n_h, n_v)
    else:
        dense = evaluate_dense_casadi(manifold, manifold.s_of_force(f_h))
        zmp = static_zmp(manifold, dense, f_h[:, None] * np.ones((1, n_v)), f_v[None, :] * np.ones((n_h, 1)))
    excess = np.maximum(np.maximum(band[0] - zmp, zmp - band[1]), 0.0)
    return ForceBoxMap(f_h=f_h, f_v=f_v, zmp=zmp, inside=float((excess == 0.0).mean()),
                       worst_excess=float(excess.max()))


def surface_figure(maps: dict[str, ForceBoxMap], band: tuple[float, float], path: Path) -> Path:
    """One panel per manifold (ZMP over the force box, band contours) and the slice at f_v = 0."""
    from matplotlib.colors import TwoSlopeNorm

    names = list(maps)
    vmax = max(float(np.abs(m.zmp).max()) for m in maps.values())
    norm = TwoSlopeNorm(vmin=-vmax, vcenter=0.0, vmax=vmax)
    panels = len(names) + 1
    cols = min(panels, 4)
    rows = -(-panels // cols)
    fig, grid = new_figure(rows, cols, figsize=(2.6 * cols, 2.6 * rows + 0.3), squeeze=False)
    fig.subplots_adjust(left=0.08, right=0.9, bottom=0.1 + 0.04 / rows, top=0.9, wspace=0.4, hspace=0.55)
    axes = [list(grid.ravel())]
    for ax in axes[0][panels:]:
        ax.set_visible(False)
    mesh = None
    for ax, name in zip(axes[0], names):
        m = maps[name]
        mesh = ax.pcolormesh(m.f_h, m.f_v, m.zmp.T, cmap="RdBu_r", norm=norm, shading="auto")
        ax.contour(m.f_h, m.f_v, m.zmp.T, levels=sorted(band), colors="k", linewidths=1.0)
        ax.axhline(0.0, color="k", linestyle=":", linewidth=0.8)
        ax.set_title(f"{name}\n{100 * m.inside:.0f}% of the box in band", fontsize=8)
        ax.set_xlabel("horizontal force f_h [N]", fontsize=7)
        ax.tick_params(labelsize=7)
    for ax in axes[0][:len(names)]:
        ax.set_ylabel("vertical force f_v [N] (up > 0)", fontsize=7)
    ax = axes[0][len(names)]
    for name in names:
        m = maps[name]
        j = int(np.argmin(np.abs(m.f_v)))
        ax.plot(m.f_h, m.zmp[:, j], label=name, linewidth=1.2)
    for edge in band:
        ax.axhline(edge, color="k", linewidth=0.8)
    ax.set_title("slice at f_v = 0", fontsize=8)
    ax.set_xlabel("horizontal force f_h [N]", fontsize=7)
    ax.set_ylabel("static ZMP x [m]", fontsize=7)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=6)
    cbar = fig.colorbar(mesh, cax=fig.add_axes((0.925, 0.25, 0.012, 0.5)))
    cbar.set_label("static ZMP x [m]", fontsize=7)
    cbar.ax.tick_params(labelsize=6)
    fig.text(0.01, 0.02, f"black: band edges {band[0]:+g} / {band[1]:+g} m; posture q(s) of the manifold for "
             "the force (a 1-D manifold sees only f_h); static ZMP of paper eq. 1", fontsize=6)
    return save_figure(fig, path)


def compare_surface(problem: Problem, out: Path, variants: list[str], command: str = "",
                    progress: Callable[[str], None] = print) -> dict:
    """Solve each variant of the 2-D `problem` and its 1-D counterpart, verify both, map both over the
    force box, and write the figure, `metrics.csv`, the artifacts and `report.md` into `out`.

    Returns:
        {"rows": the metrics rows, "report": path of report.md, "verified": every manifold verified}.
    """
    from stsopt.report.compare import csv_text, markdown_table  # noqa: PLC0415 (same room, one way)
    from stsopt.solver.solve import raise_for_status, solve_problem

    flat = problem.with_overrides({"force.vertical": []})
    vertical = tuple(problem.force.vertical)
    maps, rows, files, passed = {}, [], [], True
    for variant in variants:
        for label, prob in ((f"{variant} 2-D", problem), (f"{variant} 1-D", flat)):
            progress(f"[{label}] solving {problem.name} ...")
            p = prob.with_variant(variant)
            nlp, solution = solve_problem(p)
            raise_for_status(p, solution)
            manifold = Manifold.from_solution(nlp, solution)
            path = manifold.save(Path(out) / f"{problem.name}_{variant}_{'2d' if manifold.dims == 2 else '1d'}.json")
            files.append(path)
            report = verify(manifold)
            passed = passed and report.passed
            m = force_box_map(manifold, problem.force.f_max, vertical, problem.zmp.band)
            maps[label] = m
            j = int(np.argmin(np.abs(m.f_v)))
            rows.append({"manifold": label, "in_band": round(m.inside, 4), "worst_excess_m": m.worst_excess,
                         "slice_zmp_min_m": float(m.zmp[:, j].min()), "slice_zmp_max_m": float(m.zmp[:, j].max()),
                         "solve_time_s": solution.solve_time, "iterations": solution.iterations,
                         "verified": report.passed})
            progress(f"[{label}] {solution.status}, {solution.solve_time:.2f} s; {100 * m.inside:.0f}% of the "
                     f"force box in band; verified: {report.passed}")
    figure = surface_figure(maps, problem.zmp.band, Path(out) / "force_box_maps.png")
    write_atomic(Path(out) / "metrics.csv", csv_text(rows))
    columns = [("manifold", "manifold", "{}"), ("in_band", "box in band", "{:.1%}"),
               ("worst_excess_m", "worst excess [m]", "{:.4f}"), ("slice_zmp_min_m", "ZMP at f_v = 0: min [m]",
                                                                   "{:+.4f}"),
               ("slice_zmp_max_m", "max [m]", "{:+.4f}"), ("solve_time_s", "solve [s]", "{:.2f}"),
               ("verified", "verified", "{}")]
    text = "\n".join([
        f"# {problem.name}: 2-D manifold against 1-D, over the force box", "",
        f"Forces: f_h in [0, {problem.force.f_max:g}] N, f_v in [{vertical[0]:+g}, {vertical[1]:+g}] N "
        f"(up > 0). Band [{problem.zmp.band[0]:+g}, {problem.zmp.band[1]:+g}] m.", "",
        "Each manifold's posture for a force is the one its controller would send (a 1-D manifold sees only "
        "f_h); the map is the static ZMP of that posture under that force (paper eq. 1).", "",
        markdown_table(rows, columns), "",
        f"![force box maps]({figure.name})", "",
        f"Command: `{command}`" if command else "", ""])
    report = write_atomic(Path(out) / "report.md", text)
    return {"rows": rows, "report": report, "verified": passed, "files": files + [figure, report]}
