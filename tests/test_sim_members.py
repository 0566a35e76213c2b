"""Issue 20 (simulation side): the new ensemble members, the default grid from the artifacts' f_max,
and the controller's wall time per step in results.csv.

Tiny grids (one or two cells, 0.2 s of settling, no frozen reference): the file runs in seconds.
"""

from __future__ import annotations

import argparse
import csv
import math
from dataclasses import replace

import numpy as np
import pytest

import stsopt
from stsopt.cli import simulate as simulate_cli
from stsopt.cli.simulate import DEFAULT_GRID, ENSEMBLE_NAMES, add_simulate_parser, default_grid, parse_grid
from stsopt.errors import StsoptError
from stsopt.manifold.manifold import load_manifold
from stsopt.sim import SimSettings, rollout, run_grid
from stsopt.sim.ensemble import ENSEMBLES, MEMBER_FIELDS, MEMBERS, load_ensemble
from stsopt.sim.human import HumanForce, SimulationError
from stsopt.sim.report import TIMING_COLUMNS, results_csv, summary_markdown, without_timing
from stsopt.sim.rollout import step_time_stats

from conftest import DEFAULT_PROBLEM, SMALL_FUNCTIONAL
from conftest import run_simulate_cli as run_cli

TINY = SimSettings(settle=0.2)


@pytest.fixture(scope="module")
def small(small_artifact):
    return load_manifold(small_artifact)


@pytest.fixture(scope="module")
def artifact_120(tmp_path_factory):
    """The small functional problem with f_max = 120 N (another f_max than Talos's 200 N)."""
    nlp = stsopt.build(stsopt.load_problem(DEFAULT_PROBLEM).with_overrides({**SMALL_FUNCTIONAL, "force.f_max": 120.0}))
    path = tmp_path_factory.mktemp("artifact_120") / "f120.json"
    stsopt.Manifold.from_solution(nlp, stsopt.solve(nlp)).save(path)
    return path


# --- 1. the new members -----------------------------------------------------
def test_new_members_are_in_standard_with_their_fields():
    # with the physics step benchmarks/timestep_convergence.py picks for each (docs/simulation.md)
    expected = {"noise1N": {"noise_std": 1.0, "timestep": 0.0005}, "noise3N": {"noise_std": 3.0, "timestep": 0.0005},
                "noise5N": {"noise_std": 5.0, "timestep": 0.0005}, "release5x": {"fall_ratio": 0.2, "timestep": 0.001},
                "jerky": {"rise_time": 0.5, "timestep": 0.001},
                "noise3N+latency50": {"noise_std": 3.0, "latency": 0.05, "timestep": 0.001}}
    for name, fields in expected.items():
        assert name in ENSEMBLES["standard"], name
        assert MEMBERS[name].overrides == fields, name
        settings = load_ensemble(name)[0].settings(SimSettings())
        assert all(getattr(settings, k) == v for k, v in fields.items()), name
    assert len(ENSEMBLES["standard"]) == len(set(ENSEMBLES["standard"])) == 20
    assert all("," not in n for n in MEMBERS)
    assert "rise_time" in MEMBER_FIELDS


def test_cli_ensemble_names_are_the_ensembles():
    """The CLI's hard-coded lists (kept free of MuJoCo imports) are stsopt.sim.ensemble.ENSEMBLES."""
    assert {name: list(members) for name, members in ENSEMBLE_NAMES.items()} == ENSEMBLES
    parser = argparse.ArgumentParser(prog="stsopt")
    help_text = " ".join(add_simulate_parser(parser.add_subparsers(dest="command")).format_help().split())
    assert f"standard ({len(ENSEMBLES['standard'])} members)" in help_text


def test_rise_time_replaces_h_for_the_rise_only():
    jerky = SimSettings(rise_time=0.5).human(100.0, 3.0)
    assert (jerky.rise_time, jerky.fall, jerky.pull_time) == (0.5, 3.0, 3.5)
    assert jerky.horizontal(0.25) == pytest.approx(100.0 * math.sin(math.pi / 4))
    assert jerky.horizontal(0.5) == pytest.approx(100.0)
    assert jerky.horizontal(0.5 + 1.5) == pytest.approx(100.0 * math.cos(math.pi / 4))
    assert jerky.horizontal(3.6) == 0.0
    assert SimSettings(rise_time=0.5, fall_ratio=0.2).human(100.0, 3.0).fall == pytest.approx(0.6)
    assert SimSettings(rise_time=0.5).human(100.0, 0.5).sinusoid  # h = rise time: the paper's sine
    t = np.linspace(0.0, 4.0, 81)  # unset: the cell's h, as before the field existed
    for h, ratio in [(2.0, 1.0), (2.0, 0.5)]:
        old = HumanForce(100.0, h, fall_time=None if ratio == 1.0 else ratio * h)
        assert np.array_equal(SimSettings(fall_ratio=ratio).human(100.0, h).horizontal(t), old.horizontal(t))


@pytest.mark.parametrize("value, message", [
    (0.0, r"rise_time = 0.0: expected a finite number in \(0, 60\] s"), (-1.0, "rise_time"),
    (100.0, "rise_time"), (math.nan, "rise_time"), ("fast", "rise_time")])
def test_bad_rise_time_is_refused(value, message):
    with pytest.raises(SimulationError, match=message):
        SimSettings(rise_time=value)


def test_rise_time_in_a_member_file(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('[[member]]\nname = "snatch"\nrise_time = 0.3\nfall_ratio = 0.5\n')
    settings = load_ensemble(path)[0].settings(SimSettings())
    assert (settings.rise_time, settings.fall_ratio) == (0.3, 0.5)
    for bad, message in [('rise_time = "fast"', "member 'x': rise_time = 'fast': expected float"),
                         ("rise_time = 0.0", r"member 'x'.*rise_time.*\(0, 60\] s")]:
        path.write_text(f'[[member]]\nname = "x"\n{bad}\n')
        with pytest.raises(SimulationError, match=message):
            load_ensemble(path)


def test_jerky_member_reaches_the_rollout(small):
    """The applied force of a jerky cell peaks at 0.5 s and lasts 0.5 s + h; the result keeps the cell's h."""
    settings = replace(load_ensemble("jerky")[0].settings(TINY), after_failure=5.0)
    result = rollout(small, 40.0, 1.0, settings, record=True)
    t, force = result.series["t"], result.series["force"]
    assert t[int(np.argmax(force))] == pytest.approx(0.5, abs=0.011)
    assert force.max() == pytest.approx(40.0, abs=0.1)
    assert result.rise_time == 1.0
    assert result.sim_time == pytest.approx(0.5 + 1.0 + 0.2)  # after_failure: to the end even after a fall


# --- 2. the default grid ----------------------------------------------------
def test_default_grid_follows_f_max():
    grid, spec = default_grid({"talos.json": 200.0})
    paper = parse_grid(DEFAULT_GRID)
    assert spec == DEFAULT_GRID and all(np.array_equal(grid[k], paper[k]) for k in ("M", "h"))  # unchanged
    grid, spec = default_grid({"romeo.json": 60.0, "romeo2.json": 60.0})
    assert spec == "M=30:60:11,h=1:4:7"
    np.testing.assert_allclose(grid["M"], np.linspace(30.0, 60.0, 11), rtol=0, atol=0)
    np.testing.assert_allclose(grid["h"], np.linspace(1.0, 4.0, 7), rtol=0, atol=0)
    with pytest.raises(StsoptError, match=r"different f_max \(talos.json 200 N, romeo.json 60 N\).*give --grid"):
        default_grid({"talos.json": 200.0, "romeo.json": 60.0})
    with pytest.raises(StsoptError, match=r"big.json: f_max = 5000 N .*give --grid"):
        default_grid({"big.json": 5000.0})


def test_cli_default_grid_uses_the_artifacts_f_max(tmp_path, artifact_120, monkeypatch):
    """Without --grid, an artifact of f_max 120 N runs M = 60 ... 120 N (the count and h shrunk for speed)."""
    monkeypatch.setattr(simulate_cli, "DEFAULT_M_COUNT", 2)
    monkeypatch.setattr(simulate_cli, "DEFAULT_H", (0.4, 0.4, 1))
    out = tmp_path / "sim"
    code = run_cli(["simulate", str(artifact_120), "--settle", "0.2", "--no-frozen", "--jobs", "1",
                    "--out", str(out)])
    assert code in (0, 1)
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert [(float(r["M_N"]), float(r["h_s"])) for r in rows] == [(60.0, 0.4), (120.0, 0.4)]
    # an explicit --grid is taken as given, whatever f_max is
    code = run_cli(["simulate", str(artifact_120), "--grid", "M=150,h=0.4", "--settle", "0.2", "--no-frozen",
                    "--jobs", "1", "--out", str(tmp_path / "explicit")])
    rows = list(csv.DictReader((tmp_path / "explicit" / "results.csv").open()))
    assert [(float(r["M_N"]), float(r["h_s"])) for r in rows] == [(150.0, 0.4)]


def test_cli_artifacts_of_different_f_max_need_a_grid(tmp_path, artifact_120, small_artifact, capsys):
    out = tmp_path / "o"
    with pytest.raises(StsoptError, match=r"different f_max .*200 N.*120 N.*give --grid, e\.g\. --grid M=60:200:11"):
        run_cli(["simulate", str(small_artifact), str(artifact_120), "--out", str(out)])
    with pytest.raises(StsoptError, match=r"--cell '500,2': outside the grid; expected M in \[60, 120\] N"):
        run_cli(["simulate", str(artifact_120), "--cell", "500,2", "--out", str(out)])
    with pytest.raises(StsoptError, match="--cell '150': expected M,h"):  # its form before any artifact is read
        run_cli(["simulate", str(tmp_path / "missing.json"), "--cell", "150", "--out", str(out)])
    assert not out.exists()
    capsys.readouterr()


# --- 3. control time per step -----------------------------------------------
def test_step_time_stats():
    assert step_time_stats([0.001] * 99 + [0.003]) == (pytest.approx(1.0), pytest.approx(1.02))
    assert all(math.isnan(v) for v in step_time_stats([]))


def test_control_time_per_rollout(small):
    settings = TINY
    grid = run_grid([small], [60.0], [0.4], settings, jobs=1, progress=False)
    [result] = grid.results[small.variant]
    assert 0.0 < result.control_ms_median <= result.control_ms_p99 < math.inf
    assert "control_ms_median" not in result.row() and "control_ms_p99" not in result.row()  # deterministic
    text = results_csv(grid, {}, {})
    header = text.splitlines()[0].split(",")
    assert header[-2:] == [name for name, _ in TIMING_COLUMNS] == ["control_ms_median", "control_ms_p99"]
    assert without_timing(text).splitlines()[0] == ",".join(header[:-2])
    assert without_timing(text) == without_timing(results_csv(run_grid([small], [60.0], [0.4], settings, jobs=1,
                                                                       progress=False), {}, {}))
    summary = summary_markdown(grid, settings, {}, [])
    assert "control step median / p99 [ms]" in summary and "control_ms_p99" in summary
    with pytest.raises(ValueError, match="control_ms_median,control_ms_p99"):
        without_timing("a,b\n1,2\n")


def test_cli_results_csv_has_finite_positive_control_times(tmp_path, small_artifact, capsys):
    for extra, name in [([], "grid"), (["--ensemble", "noise1N"], "ensemble")]:
        out = tmp_path / name
        code = run_cli(["simulate", str(small_artifact), "--grid", "M=100,h=1", "--settle", "0.2", "--no-frozen",
                        "--jobs", "1", *extra, "--out", str(out)])
        assert code == 0
        rows = list(csv.DictReader((out / "results.csv").open()))
        assert len(rows) == 1
        for row in rows:
            median, p99 = float(row["control_ms_median"]), float(row["control_ms_p99"])
            assert math.isfinite(median) and math.isfinite(p99) and 0.0 < median <= p99
        assert "control step median / p99 [ms]" in (out / "summary.md").read_text()
    assert rows[0]["member"] == "noise1N"
    capsys.readouterr()


def test_a_robot_that_falls_before_the_pull_is_named():
    """`stsopt simulate` says when every rollout of a manifold failed at the force onset (the robot does not
    stand at q(0) in the simulation), instead of only counting 0/77."""
    from types import SimpleNamespace

    from stsopt.cli.simulate import falls_at_rest
    from stsopt.sim.settings import SimSettings

    def rollouts(time, reason="sole tilted 0.149 rad"):
        return [SimpleNamespace(success=False, failure_time=time, failure_reason=reason) for _ in range(4)]

    result = SimpleNamespace(results={"fallen": rollouts(0.0), "later": rollouts(1.2),
                                      "mixed": rollouts(0.0)[:3] + [SimpleNamespace(success=True, failure_time=float("nan"),
                                                                                    failure_reason="")]})
    lines = falls_at_rest(result, SimSettings())
    assert len(lines) == 1 and lines[0].startswith("stsopt: note: fallen: every rollout failed at the force onset "
                                                   "(sole tilted 0.149 rad at t = 0.000 s)")
    assert "its sole boxes and servo gains: the [simulate] line of its robot" in lines[0]


def test_a_robot_that_does_not_stand_at_rest_is_refused_before_any_rollout(monkeypatch, small_artifact):
    """`simulate` runs the frozen default posture for 5 s with no force first; a robot that falls there (not one
    whose CoP only touches an edge, as Romeo's default posture does) is
    refused with one line naming the cause (a humanoid written from the docs fell at t = 0 without a word)."""
    from types import SimpleNamespace

    import stsopt.sim
    from stsopt.cli.simulate import REST_CHECK, check_stands_at_rest
    from stsopt.errors import SimulationError
    from stsopt.manifold.manifold import load_manifold
    from stsopt.sim.settings import SimSettings

    manifold = load_manifold(small_artifact)
    check_stands_at_rest(manifold, SimSettings())  # Talos stands: nothing raised
    seen = {}

    def fallen(m, peak, rise, settings, **kw):
        seen.update(peak=peak, duration=2 * rise + settings.settle)
        return SimpleNamespace(success=False, fell=True, unstable=False, failure_reason="sole tilted 0.149 rad",
                               failure_time=0.0)

    monkeypatch.setattr(stsopt.sim, "rollout", fallen)
    with pytest.raises(SimulationError, match=r"robot 'talos': its default posture falls .*sole tilted "
                                              r"0.149 rad at t = 0.00 s of 5 s.*sole boxes 0.2 x 0.13 m, x in \[-0.1, 0.1\] m "
                                              r"\(zmp.foot_edges, zmp.foot_width\); servos kp/kv leg 5000/100"):
        check_stands_at_rest(manifold, SimSettings())
    assert seen == {"peak": 0.0, "duration": REST_CHECK}
