"""Problem files and overrides: bad input gets one clear line naming key, value, expectation."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import stsopt
from stsopt.errors import ProblemError, StsoptError
from stsopt.problem import bundled_problems, parse_override

from conftest import DEFAULT_PROBLEM, ROOT


def test_default_problem_has_the_papers_settings(problem):
    assert problem.force.f_max == 200.0
    assert problem.zmp.band == (-0.05, 0.05)
    assert problem.hands.radius == 0.10
    assert problem.basis.n == 11
    assert problem.sampling.manifold_samples == 21
    assert problem.sampling.force_samples == 21
    assert len(problem.joints.pairs) == 7


@pytest.mark.parametrize("key,value,message", [
    ("zmp.delta", 0.0, r"zmp.delta = 0.0: expected a band half-width \[m\] in \(0, 1\]"),
    ("zmp.delta", -0.01, r"zmp.delta = -0.01: expected"),
    ("force.f_max", 0, r"force.f_max = 0.0: expected a force \[N\] in \(0, 10000\]"),
    ("basis.n", 1, r"basis.n = 1: expected an integer in \[2, 100\]"),
    ("hands.radius", -0.1, r"hands.radius = -0.1: expected a distance \[m\] in \[0, 2\]"),
    ("basis.n", "eleven", r"basis.n = 'eleven': expected an integer"),
    ("zmp.delta", "wide", r"zmp.delta = 'wide': expected a number"),
    ("variant", "fancy", r"variant = 'fancy': expected one of \['pointwise', 'functional', 'robust', 'conditional'\]"),
    ("zmp.dleta", 0.04, r"zmp.dleta: unknown setting \(close matches: delta\)"),
    ("zmpp.delta", 0.04, r"zmpp.delta: unknown setting \(close matches: zmp\)"),
    ("cost.force_weights", [1.0, 2.0], r"cost.force_weights = '2 weights': expected one weight per force sample \(21\)"),
])
def test_bad_overrides(problem, key, value, message):
    with pytest.raises(ProblemError, match=message):
        problem.with_overrides({key: value})


def _write(tmp_path, text):
    path = tmp_path / "p.toml"
    path.write_text(text)
    return path


def test_malformed_toml(tmp_path):
    with pytest.raises(ProblemError, match="malformed TOML"):
        stsopt.load_problem(_write(tmp_path, "[zmp\ndelta = 0.05\n"))


def test_unknown_key_in_file(tmp_path):
    text = DEFAULT_PROBLEM.read_text().replace("radius = 0.10", "radiu = 0.10")
    with pytest.raises(ProblemError, match=r"hands.radiu: unknown setting \(close matches: radius\)"):
        stsopt.load_problem(_write(tmp_path, text))


def test_wrong_type_in_file(tmp_path):
    text = DEFAULT_PROBLEM.read_text().replace("f_max = 200.0", 'f_max = "200 N"')
    with pytest.raises(ProblemError, match=r"force.f_max = '200 N': expected a number"):
        stsopt.load_problem(_write(tmp_path, text))


def test_missing_file(tmp_path):
    with pytest.raises(ProblemError, match="cannot read problem file"):
        stsopt.load_problem(tmp_path / "nope.toml")


@pytest.mark.parametrize("key,value,message", [
    ("joints.pairs", [["leg_left_4_joint", "leg_rigth_4_joint"]], r"no such joint in talos \(close matches: leg_right_4_joint"),
    ("robot.hands", ["gripper_left_jiont"], r"'gripper_left_jiont' is no frame of talos \(close matches: gripper_left_joint"),
    ("robot.name", "tallos", r"robot.name = 'tallos': unknown example-robot-data robot \(close matches: talos"),
])
def test_unknown_names_list_close_matches(problem, key, value, message):
    with pytest.raises(StsoptError, match=message):
        stsopt.build(problem.with_overrides({key: value}))


def test_parse_override_values():
    assert parse_override("zmp.delta=0.04") == ("zmp.delta", 0.04)
    assert parse_override("basis.kind=rbf") == ("basis.kind", "rbf")
    assert parse_override("cost.force_weights=[1, 2]") == ("cost.force_weights", [1, 2])
    with pytest.raises(ProblemError, match="expected key=value"):
        parse_override("zmp.delta")


def test_override_changes_only_that_field(problem):
    p2 = problem.with_overrides({"zmp.delta": 0.04, "solver.options.ipopt.max_iter": 10})
    assert p2.zmp.band == (-0.04, 0.04)
    assert p2.solver.options == {"ipopt.max_iter": 10}
    assert problem.zmp.delta == 0.05


def test_a_setting_is_read_by_the_name_it_is_overridden_by(problem):
    p2 = problem.with_overrides({"zmp.delta": 0.04, "force.f_max": 180.0, "variant": "robust"})
    assert (p2.setting("zmp.delta"), p2.setting("force.f_max"), p2.setting("variant")) == (0.04, 180.0, "robust")


# NumPy values in overrides (a sweep over np.arange / np.linspace) -------------

def test_numpy_sweep_values_are_accepted(problem):
    deltas = [problem.with_overrides({"zmp.delta": d}).zmp.delta for d in np.arange(0.03, 0.06, 0.01)]
    assert deltas == pytest.approx([0.03, 0.04, 0.05]) and all(type(d) is float for d in deltas)


def test_numpy_scalars_and_arrays_become_python_values(problem):
    p2 = problem.with_overrides({
        "zmp.delta": np.float32(0.04),                    # shortest decimal form, not 0.0399999991
        "force.f_max": np.int64(150),
        "basis.n": np.int64(7),
        "sampling.force_samples": np.float64(11.0),       # an integral float is an integer, as in TOML
        "solver.lifted": np.bool_(False),
        "zmp.foot_edges": np.array([-0.10, 0.12]),
        "robot.hands": ("gripper_left_joint", "gripper_right_joint"),
        "joints.pairs": np.array(problem.joints.pairs),
        "cost.force_weights": np.ones(11),
        "solver.options.ipopt.max_iter": np.int64(50),
        "robot.posture.arm_left_4_joint": np.float64(-0.5),
    })
    assert p2.zmp.delta == 0.04 and type(p2.zmp.delta) is float
    assert p2.force.f_max == 150.0 and type(p2.force.f_max) is float
    assert p2.basis.n == 7 and type(p2.basis.n) is int
    assert p2.sampling.force_samples == 11 and type(p2.sampling.force_samples) is int
    assert p2.solver.lifted is False
    assert p2.zmp.foot_edges == [-0.10, 0.12] and all(type(v) is float for v in p2.zmp.foot_edges)
    assert p2.robot.hands == ["gripper_left_joint", "gripper_right_joint"]
    assert p2.joints.pairs == problem.joints.pairs and all(type(n) is str for pair in p2.joints.pairs for n in pair)
    assert p2.cost.force_weights == [1.0] * 11
    assert p2.solver.options == {"ipopt.max_iter": 50} and type(p2.solver.options["ipopt.max_iter"]) is int
    assert type(p2.robot.posture["arm_left_4_joint"]) is float
    json.dumps(p2.to_dict())  # plain Python values all through: artifacts can store them


@pytest.mark.parametrize("key,value,message", [
    ("zmp.delta", np.float64("nan"), r"zmp.delta = nan: expected a finite number"),
    ("zmp.delta", np.float32("inf"), r"zmp.delta = inf: expected a finite number"),
    ("zmp.delta", np.bool_(True), r"zmp.delta = True: expected a number"),
    ("zmp.delta", np.array([0.04, 0.05]), r"zmp.delta = \[0.04, 0.05\]: expected a number"),
    ("zmp.delta", np.str_("wide"), r"zmp.delta = 'wide': expected a number"),
    ("basis.n", np.float64(7.5), r"basis.n = 7.5: expected an integer"),
    ("solver.lifted", np.int64(1), r"solver.lifted = 1: expected true or false"),
    ("robot.name", np.int64(3), r"robot.name = 3: expected a string"),
    ("zmp.foot_edges", np.array(["back", "front"]), r"zmp.foot_edges\[0\] = 'back': expected a number"),
    ("zmp.foot_edges", np.array([np.nan, 0.1]), r"zmp.foot_edges\[0\] = nan: expected a finite number"),
    ("zmp.foot_edges", np.float64(0.1), r"zmp.foot_edges = 0.1: expected a list"),
    ("basis.n", np.int64(1), r"basis.n = 1: expected an integer in \[2, 100\]"),
])
def test_bad_numpy_overrides(problem, key, value, message):
    with pytest.raises(ProblemError, match=message):
        problem.with_overrides({key: value})


# Bundled problems: load by name from any folder --------------------------------

def test_bundled_problems_are_the_repository_problem_files():
    names = bundled_problems()
    assert names == sorted(p.stem for p in (ROOT / "problems").glob("*.toml"))
    assert {"talos_sts", "romeo_sts"} <= set(names)


@pytest.mark.parametrize("name", ["talos_sts", "talos_sts.toml", Path("talos_sts")])
def test_load_bundled_problem_by_name_from_any_folder(tmp_path, monkeypatch, problem, name):
    monkeypatch.chdir(tmp_path)
    loaded = stsopt.load_problem(name)
    assert loaded.name == "talos_sts"
    assert loaded == stsopt.load_problem(DEFAULT_PROBLEM)  # the same settings as problems/talos_sts.toml


def test_existing_file_wins_over_bundled_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "talos_sts.toml").write_text(DEFAULT_PROBLEM.read_text().replace("delta = 0.05", "delta = 0.03"))
    assert stsopt.load_problem("talos_sts.toml").zmp.delta == 0.03
    assert stsopt.load_problem("talos_sts").zmp.delta == 0.05  # no file named talos_sts: the bundled one
    (tmp_path / "talos_sts").mkdir()  # a folder of that name (e.g. an output folder) is no problem file
    assert stsopt.load_problem("talos_sts").zmp.delta == 0.05


def test_unknown_bundled_name_lists_the_bundled_problems(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ProblemError) as info:
        stsopt.load_problem("talso_sts")
    message = str(info.value)
    assert "talso_sts: cannot read problem file (no such file) and no bundled problem is named 'talso_sts'" in message
    assert "close matches: talos_sts" in message
    assert "from any folder: " + ", ".join(bundled_problems()) in message
    with pytest.raises(ProblemError, match=r"no bundled problem is named 'nope' \(no close match; .*talos_sts"):
        stsopt.load_problem("nope.toml")


def test_missing_path_is_not_looked_up_among_bundled(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # problems/talos_sts.toml does not exist here
    with pytest.raises(ProblemError, match=r"cannot read problem file .*bundled problems.*talos_sts"):
        stsopt.load_problem("problems/talos_sts.toml")


def test_cli_default_problem_is_the_bundled_one(tmp_path, monkeypatch):
    from stsopt.cli.common import default_problem_path

    monkeypatch.chdir(tmp_path)
    assert stsopt.load_problem(default_problem_path()).name == "talos_sts"
