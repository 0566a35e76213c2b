"""Problem files and overrides: bad input gets one clear line naming key, value, expectation."""

from __future__ import annotations

import pytest

import stsopt
from stsopt.errors import ProblemError, StsoptError
from stsopt.problem import parse_override

from conftest import DEFAULT_PROBLEM


def test_default_problem_has_the_papers_settings(problem):
    assert problem.force.f_max == 200.0
    assert problem.zmp.band == (-0.05, 0.05)
    assert problem.hands.radius == 0.10
    assert problem.basis.n == 11
    assert problem.sampling.manifold_samples == 21
    assert problem.sampling.force_samples == 21
    assert len(problem.joints.pairs) == 7


@pytest.mark.parametrize("key,value,message", [
    ("zmp.delta", 0.0, r"zmp.delta = 0.0: expected a band half-width > 0"),
    ("zmp.delta", -0.01, r"zmp.delta = -0.01: expected"),
    ("force.f_max", 0, r"force.f_max = 0.0: expected a finite force > 0"),
    ("basis.n", 1, r"basis.n = 1: expected an integer in \[2, 100\]"),
    ("hands.radius", -0.1, r"hands.radius = -0.1: expected a distance >= 0"),
    ("basis.n", "eleven", r"basis.n = 'eleven': expected an integer"),
    ("zmp.delta", "wide", r"zmp.delta = 'wide': expected a number"),
    ("variant", "fancy", r"variant = 'fancy': expected one of \['pointwise', 'functional', 'robust'\]"),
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
