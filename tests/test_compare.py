"""Comparison of variants: metric functions, the paper's claims on Talos, report and figures, bad input."""

from __future__ import annotations

import copy
import os
import re
import struct
from pathlib import Path

import numpy as np
import pytest

import stsopt
from stsopt.analysis import metrics
from stsopt.cli import main
from stsopt.report.compare import comparable_metrics, compare
from stsopt.report.figures import DPI

from conftest import DEFAULT_PROBLEM, drawn_figure


# Metric functions on hand-built data ----------------------------------------
def test_joint_jumps_and_total_variation():
    q = np.array([[0.0, 0.0], [0.1, 0.0], [0.5, 0.2], [0.4, 0.2]])
    np.testing.assert_allclose(metrics.joint_jumps(q), [0.4, 0.2])
    np.testing.assert_allclose(metrics.total_variation(q), [0.1 + 0.4 + 0.1, 0.2])


@pytest.mark.parametrize("a,b,expected", [
    (0.0, 0.001, 50.0),      # ZMP 0 at p=0, leaves +0.05 at 50 N
    (-0.05, 0.001, 100.0),   # starts at the back edge: [0, 100] N
    (-0.2, 0.001, 50.0),     # enters the band at 150 N, would leave at 250 N: [150, 200] N
    (0.0, 0.0, 200.0),       # force has no effect, inside
    (0.07, 0.0, 0.0),        # force has no effect, outside
    (0.1, -0.001, 100.0),    # negative slope: [50, 150] N
])
def test_tolerated_force_range(a, b, expected):
    got = metrics.tolerated_force_range([a], [b], (-0.05, 0.05), 200.0)[0]
    assert got == pytest.approx(expected, abs=1e-9)


def test_tolerated_force_range_grid_agrees_with_exact():
    rng = np.random.default_rng(3)
    a = rng.uniform(-0.1, 0.1, 50)
    b = rng.uniform(0, 0.0015, 50)
    p = np.linspace(0, 200, 4001)
    grid = a[:, None] + b[:, None] * p[None, :]
    exact = metrics.tolerated_force_range(a, b, (-0.05, 0.05), 200.0)
    np.testing.assert_allclose(metrics.tolerated_force_range_grid(grid, p, (-0.05, 0.05)), exact, atol=0.1)


def test_band_excess_and_limit_margin():
    np.testing.assert_allclose(metrics.band_excess([-0.07, 0.0, 0.08], (-0.05, 0.05)), [0.02, 0.0, 0.03])
    q = np.array([[0.0, 1.0], [0.5, 1.9]])
    margin, joint = metrics.limit_margin(q, np.array([-1.0, 0.0]), np.array([1.0, 2.0]))
    assert margin == pytest.approx(0.1) and joint == 1


@pytest.fixture(scope="module")
def talos_comparison(tmp_path_factory):
    problem = stsopt.load_problem(DEFAULT_PROBLEM)
    out = tmp_path_factory.mktemp("compare")
    return compare(problem, out, progress=lambda msg: None)


@pytest.mark.slow
def test_metrics_of_a_hand_built_manifold(talos_comparison):
    """A 5-entry table: coordinate 0 jumps by 0.3 rad between entries 2 and 3, others still."""
    base = talos_comparison.results["functional"].manifold
    payload = copy.deepcopy(base.payload)
    v0 = np.array(payload["weights"])[:, 0]
    w = np.tile(v0[:, None], (1, 5))
    w[0, 3:] += 0.3
    w[2, :] += np.array([0.0, 0.05, 0.1, 0.05, 0.0])
    payload.update(basis={"kind": "table", "n": 5, "width": 0.0}, weights=w.tolist(), variant="pointwise")
    payload["problem"]["sampling"]["manifold_samples"] = 5
    m = stsopt.Manifold(payload)
    got = metrics.manifold_metrics(m, metrics.evaluate(m, dense=401))
    assert got.max_jump == pytest.approx(0.3, abs=1e-12)
    assert got.max_jump_joint == payload["joint_names"][0]          # left joint of coordinate 0
    assert got.per_joint_jump[payload["joint_names"][4]] == pytest.approx(0.05, abs=1e-12)
    # total variation: 0.3 on each twin of coordinate 0, 0.2 on each twin of coordinate 2
    assert got.per_joint_variation[payload["joint_names"][0]] == pytest.approx(0.3, abs=1e-9)
    assert got.per_joint_variation[payload["joint_names"][5]] == pytest.approx(0.2, abs=1e-9)
    assert got.total_variation == pytest.approx(2 * 0.3 + 2 * 0.2, abs=1e-9)


@pytest.mark.slow
def test_paper_claims_on_talos(talos_comparison):
    res = {v: r.metrics for v, r in talos_comparison.results.items()}
    # the lookup table jumps, the functional representation does not
    assert res["pointwise"].max_jump > res["functional"].max_jump
    # the robust manifold tolerates more of the force range and leaves the band less
    assert res["robust"].mean_tolerated_force > res["functional"].mean_tolerated_force
    assert res["robust"].worst_excursion < res["functional"].worst_excursion
    assert talos_comparison.results["functional"].report.passed
    assert talos_comparison.results["robust"].report.passed
    # the lookup table is constrained at its entries only: it jumps between them (0.68 rad
    # here), and interpolating across a jump moves the ZMP out of the band a little (0.1 mm,
    # within the 1 mm tolerance) where the functional manifold stays inside
    table = talos_comparison.results["pointwise"]
    assert table.metrics.max_jump > 0.2
    assert table.report.zmp_excess > talos_comparison.results["functional"].report.zmp_excess


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


@pytest.mark.slow
def test_report_and_figures_are_written(talos_comparison):
    out = talos_comparison.out
    expected = {"joint_angles.png": (7.0, None), "zmp_own_force.png": (3.5, 3.3),
                "stability_maps.png": (7.0, 2.9), "postures.png": (7.0, None)}
    for name, (w_in, h_in) in expected.items():
        path = out / name
        assert path.stat().st_size > 10_000, name
        w, h = _png_size(path)
        assert w == round(w_in * DPI), (name, w)
        if h_in:
            assert h == round(h_in * DPI), (name, h)
    text = talos_comparison.report.read_text()
    links = re.findall(r"\]\(([^)]+)\)", text)
    assert len(links) >= 8
    for link in links:
        assert (out / link).exists(), link
    assert len((out / "metrics.csv").read_text().splitlines()) == 1 + len(talos_comparison.results)
    assert not list(out.glob(".*"))  # no temporary files left


@pytest.mark.slow
def test_report_gives_each_variants_settings(talos_comparison):
    """The settings table of report.md against what each variant's NLP was built with (and the
    artifact's weights for the basis size): the conditional variant samples more densely than the others."""
    text = talos_comparison.report.read_text()
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) == 6 and cells[0] in talos_comparison.results:
            rows[cells[0]] = cells
    assert set(rows) == set(talos_comparison.results), text[:1500]
    problem = stsopt.load_problem(DEFAULT_PROBLEM)
    for variant, (_, basis, cost, manifold_n, constraint_n, force_n) in rows.items():
        weights = np.asarray(talos_comparison.results[variant].manifold.payload["weights"])
        assert basis.endswith(f"n = {weights.shape[1]}"), (variant, basis, weights.shape)
        if variant == "pointwise":  # one table entry per manifold sample, constrained at its entries
            assert manifold_n == str(weights.shape[1]) and constraint_n == f"{manifold_n} (its entries)"
            continue
        nlp = stsopt.build(problem.with_variant(variant))
        assert manifold_n == str(len(nlp.cost_samples)), (variant, manifold_n)
        assert constraint_n == str(len(nlp.constraint_samples)), (variant, constraint_n)
        assert force_n == ("- (own force only)" if cost == "standard" else str(len(nlp.force_samples))), variant
    assert rows["conditional"][3] != rows["robust"][3]  # the header used to give the conditional counts for all


def test_joint_angles_draws_a_mirror_pair_once_with_tick_labels_on_every_panel(tmp_path):
    """Five joints, two of them mirror twins (one equal, one negated in every variant): three panels,
    titled with both names, each with its own force tick labels; a joint equal to another in one variant
    only is not a twin."""
    from types import SimpleNamespace

    from stsopt.report import figures

    rng = np.random.default_rng(3)
    names = ["a_joint", "a_twin_joint", "b_joint", "b_mirror_joint", "c_joint"]

    def evaluation(c_equals_a: bool):
        dense, samples = rng.normal(size=(101, 5)), rng.normal(size=(11, 5))
        for q in (dense, samples):
            q[:, 1], q[:, 3] = q[:, 0], -q[:, 2]
            if c_equals_a:
                q[:, 4] = q[:, 0]
        return SimpleNamespace(s_dense=np.linspace(0, 1, 101), q_dense=dense, s_samples=np.linspace(0, 1, 11),
                               q_samples=samples)

    evals = {"functional": evaluation(True), "robust": evaluation(False)}
    assert figures.mirror_twins(evals, names) == {1: (0, 1), 3: (2, -1)}
    fig, _ = drawn_figure(lambda: figures.joint_angles(evals, names, 200.0, "b_mirror_joint",
                                                       tmp_path / "joint_angles.png"))
    shown = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in shown] == ["a = a_twin", "b = -b_mirror", "c"]
    assert shown[1].title.get_fontweight() == "bold"  # the highlighted twin's pair
    for ax in shown:
        assert [t.get_text() for t in ax.get_xticklabels() if t.get_text()], ax.get_title()
        assert ax.get_xlabel() == "applied force f [N]"


@pytest.mark.slow
def test_talos_mirror_pairs_keep_pitch_signs_and_flip_roll_and_yaw(talos_comparison):
    """Talos' URDF mirrors pitch joints with their sign and flips roll and yaw (verified facts): the
    pairs the figure finds on the solved curves."""
    from stsopt.report.figures import mirror_twins

    names = talos_comparison.results["functional"].manifold.joint_names
    evals = {v: r.evaluation for v, r in talos_comparison.results.items()}
    pairs = {names[j]: (names[i], sign) for j, (i, sign) in mirror_twins(evals, names).items()}
    flips = {"arm_right_1_joint", "arm_right_2_joint", "arm_right_3_joint"}
    assert pairs == {name: (name.replace("right", "left"), -1 if name in flips else 1)
                     for name in names if "right" in name}


def _offscreen_rendering_unavailable() -> str:
    """Why MuJoCo cannot render offscreen here (empty when it can)."""
    from stsopt.model.mujoco import import_mujoco

    mujoco = import_mujoco()
    try:
        renderer = mujoco.Renderer(mujoco.MjModel.from_xml_string("<mujoco/>"), 16, 16)
    except Exception as exc:  # noqa: BLE001 - any failure of the GL stack
        return f"MuJoCo offscreen rendering unavailable (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): {exc}"
    renderer.close()
    return ""


@pytest.mark.slow
def test_postures_are_rendered_with_mujoco(talos_comparison):
    reason = _offscreen_rendering_unavailable()
    if reason:
        pytest.skip(reason)
    assert talos_comparison.render_method == "mujoco"
    assert "Rendering: **mujoco** (MuJoCo offscreen, robot meshes)" in talos_comparison.report.read_text()


@pytest.mark.slow
def test_running_twice_gives_the_same_metrics(talos_comparison, tmp_path):
    problem = stsopt.load_problem(DEFAULT_PROBLEM)
    again = compare(problem, tmp_path, render=False, progress=lambda msg: None)
    assert comparable_metrics(again.out / "metrics.csv") == comparable_metrics(talos_comparison.out / "metrics.csv")


@pytest.mark.slow
def test_reuse_artifacts_with_from(talos_comparison, tmp_path, capsys):
    artifacts = [str(r.artifact) for r in talos_comparison.results.values()]
    code = main(["compare", "--from", *artifacts, "--no-render", "--out", str(tmp_path)])
    assert code == 0
    text = (tmp_path / "report.md").read_text()
    assert text.count("reused from --from") == len(artifacts)


SMALL = ["--set", "sampling.manifold_samples=6", "--set", "sampling.constraint_samples=11",
         "--set", "sampling.force_samples=5"]


def test_sweep_writes_table_and_plot(tmp_path, capsys):
    code = main(["compare", "--set", "basis.n=4,6", "--variants", "functional,robust", "--no-render",
                 "--out", str(tmp_path), *SMALL])
    assert code == 0, capsys.readouterr().err
    rows = (tmp_path / "sweep.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 2
    assert _png_size(tmp_path / "sweep.png")[0] == round(7.0 * DPI)
    text = (tmp_path / "report.md").read_text()
    for link in re.findall(r"\]\(([^)]+)\)", text):
        assert (tmp_path / link).exists(), link


@pytest.mark.parametrize("argv,message", [
    (["compare", "--variants", "fancy"], "--variants 'fancy': unknown variant"),
    (["compare", "--variants", ","], "--variants: empty list"),
    (["compare", "--set", "basis.n="], "empty sweep list"),
    (["compare", "--set", "basis.n=,"], "empty sweep list"),
    (["compare", "--set", "basis.n=3,5", "--set", "zmp.delta=0.03,0.04"], "only one setting can be swept"),
    (["compare", "--set", "basis.n=3,x"], "basis.n = 'x': expected an integer"),
])
def test_compare_bad_input_exits_2(argv, message, tmp_path, capsys):
    code = main([*argv, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err, err
    assert not (tmp_path / "o" / "report.md").exists()


def test_unwritable_output_folder_exits_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    code = main(["compare", "--variants", "functional", "--out", str(blocker / "sub")])
    err = capsys.readouterr().err
    assert code == 2 and "cannot create the folder" in err and err.count("\n") == 1
