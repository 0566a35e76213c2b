"""Bad input, issue 13 classes 4-6: every number has a range, no solver noise, checks before work.

Each test fails without its fix: the values below used to be accepted (and hang, crash or take
hours), to print CasADi's plugin search or NaN warnings, or to fail only after the solves.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import stsopt
from stsopt.cli import main
from stsopt.errors import ProblemError, RobotError
from stsopt.problem import sections
from stsopt.solver.solve import Solution, casadi_chatter, check_solver_name, raise_for_status

from conftest import DEFAULT_PROBLEM, SMALL_FUNCTIONAL

SMALL = ["--no-compile", "--set", "basis.n=4", "--set", "sampling.manifold_samples=6",
         "--set", "sampling.constraint_samples=11", "--set", "sampling.force_samples=5"]
#: compare has no --no-compile: the same through the problem
SMALL_COMPARE = [*SMALL[1:], "--set", "solver.compile=false", "--no-render"]
SMALL_OVERRIDES = SMALL_FUNCTIONAL
NAN, INF = float("nan"), float("inf")


def run(argv, capsys):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert "Traceback" not in err and "WARNING" not in err, err
    assert lines and lines[-1].startswith("stsopt: error: "), err
    assert sum(line.startswith("stsopt:") for line in lines) == 1, err
    return lines[-1]


# Class 4: ranges of the problem values ------------------------------------------------------
@pytest.mark.parametrize("key,value,bound", [
    ("force.f_max", 1e5, r"\(0, 10000\]"),
    ("force.f_max", 1e300, r"\(0, 10000\]"),
    ("force.f_max", -200.0, r"\(0, 10000\]"),
    ("force.vertical_ratio", 1.5, r"\[-1, 1\]"),
    ("zmp.delta", 5.0, r"\(0, 1\]"),
    ("zmp.center", 3.0, r"\[-1, 1\]"),
    ("zmp.foot_edges", [-5.0, 5.0], r"-1 <= back < front <= 1"),
    ("hands.radius", 50.0, r"\[0, 2\]"),
    ("basis.rbf_width", 1e9, r"\[0, 10\]"),
    ("cost.smoothing", 3.0, r"\[0, 1\]"),
    ("cost.regularization", 1e12, r"\[0, 1e\+06\]"),
    ("limits.margin", -0.1, r"\[0, 1\]"),
    ("limits.margin", 7.0, r"\[0, 1\]"),
    ("solver.tolerance", -1e-6, r"\(0, 0.01\]"),
    ("solver.tolerance", 0.0, r"\(0, 0.01\]"),
    ("solver.tolerance", 1.0, r"\(0, 0.01\]"),
    ("conditional.force_sigma", 1e9, r"\(0, 100000\]"),
    ("conditional.com_velocity", 1e9, r"\[0, 1e\+06\]"),
    ("sampling.manifold_samples", 10001, r"\[2, 1001\]"),
    ("sampling.constraint_samples", 5000, r"\[2, 2001\]"),
    ("sampling.force_samples", 2000, r"\[2, 1001\]"),
    ("conditional.manifold_samples", 5000, r"\[4, 1001\]"),
])
def test_problem_values_out_of_range_name_the_bound(problem, key, value, bound):
    with pytest.raises(ProblemError, match=rf"{key} = .*: expected .*{bound}"):
        problem.with_overrides({key: value})


@pytest.mark.parametrize("key", ["force.f_max", "force.vertical_ratio", "zmp.delta", "zmp.center", "hands.radius",
                                 "cost.smoothing", "cost.regularization", "limits.margin", "solver.tolerance",
                                 "robot.sole_tolerance", "conditional.force_sigma", "basis.rbf_width"])
@pytest.mark.parametrize("value", [NAN, INF, -INF, np.float64("nan"), np.float32("inf")])
def test_non_finite_values_are_refused(problem, key, value):
    with pytest.raises(ProblemError, match=rf"^{key} = "):
        problem.with_overrides({key: value})


def test_cost_terms_of_the_robust_cost_are_bounded(problem):
    # 1001 x 1001 samples each within range, but a million (s, force) terms take hours
    with pytest.raises(ProblemError, match=r"sampling.manifold_samples x sampling.force_samples = 1001 x 1001 = "
                                           r"1002001 cost terms: expected at most 250000"):
        problem.with_overrides({"sampling.manifold_samples": 1001, "sampling.force_samples": 1001})
    # the functional (standard) cost has no force samples in its sum; the pointwise table one entry at a time
    problem.with_overrides({"variant": "functional", "sampling.manifold_samples": 1001,
                            "sampling.force_samples": 1001})
    with pytest.raises(ProblemError, match=r"conditional.manifold_samples x conditional.force_samples"):
        problem.with_overrides({"variant": "conditional", "conditional.manifold_samples": 1001,
                                "conditional.force_samples": 1001})


def test_every_value_of_the_bundled_problems_is_in_range():
    from stsopt.problem import bundled_problems

    for name in bundled_problems():
        stsopt.load_problem(name)  # validates; the bounds must not refuse the shipped problems


def test_range_message_is_one_cli_line(capsys):
    code, out, err = run(["solve", "--set", "sampling.manifold_samples=10001", "--out", "x.json"], capsys)
    assert code == 2 and out == ""
    assert "[2, 1001]" in one_error_line(err)


def test_inactive_posture_outside_its_limits_names_joint_value_and_limits(problem):
    bad = problem.with_overrides({"robot.posture.arm_left_7_joint": 9.0})  # an inactive wrist joint
    with pytest.raises(RobotError, match=r"robot.posture.arm_left_7_joint = 9.0: outside the joint's limits "
                                         r"\[-0.698132, 0.698132\] of robot 'talos'"):
        stsopt.build(bad.with_overrides(SMALL_OVERRIDES))
    # inside the limits it is the default posture
    stsopt.build(problem.with_overrides({**SMALL_OVERRIDES, "robot.posture.arm_left_7_joint": 0.5}))


# Class 4: ranges of the command-line options ------------------------------------------------
@pytest.mark.parametrize("argv,message", [
    (["verify", "nothing.json", "--samples", "100000000"], r"--samples 100000000: expected an integer in \[2, 200001\]"),
    (["sweep", "--set", "zmp.delta=0.03,0.04", "--samples", "1", "--out", "S"], r"--samples 1: expected"),
    (["bench", "--out", "B", "--repeats", "0"], r"--repeats 0: expected an integer in \[1, 100\]"),
    (["bench", "--out", "B", "--repeats", "5000"], r"--repeats 5000: expected an integer in \[1, 100\]"),
    (["bench", "--out", "B", "--time-limit", "nan"], r"--time-limit nan: expected seconds in \(0, 3600\]"),
    (["bench", "--out", "B", "--time-limit", "inf"], r"--time-limit inf: expected seconds in \(0, 3600\]"),
    (["bench", "--out", "B", "--time-limit", "-1"], r"--time-limit -1: expected seconds"),
    (["bench", "--out", "B", "--time-limit", "86400"], r"--time-limit 86400: expected seconds in \(0, 3600\]"),
    (["sweep", "--set", f"zmp.delta={','.join(str(0.01 + 0.001 * i) for i in range(21))}",
      "--set", f"force.f_max={','.join(str(100 + i) for i in range(21))}", "--out", "S"],
     r"21 x 21 = 441 problems; expected at most 400"),
    (["compare", "--set", f"zmp.delta={','.join(str(0.01 + 0.001 * i) for i in range(51))}", "--out", "C"],
     r"51 values; expected at most 50"),
])
def test_cli_options_out_of_range(tmp_path, monkeypatch, capsys, argv, message):
    import re

    monkeypatch.chdir(tmp_path)
    code, out, err = run(argv, capsys)
    assert code == 2
    assert re.search(message, one_error_line(err)), err
    assert list(tmp_path.iterdir()) == []  # refused before any output


def test_usage_errors_are_one_line(capsys):
    code, _, err = run(["solve", "--variant", "nope"], capsys)
    assert code == 2 and "invalid choice: 'nope'" in one_error_line(err)
    code, _, err = run(["bench", "--repeats", "two"], capsys)
    assert code == 2 and "--repeats: invalid int value" in one_error_line(err)
    code, _, err = run(["frobnicate"], capsys)
    assert code == 2 and one_error_line(err)
    assert run(["--version"], capsys)[0] == 0


# Class 5: solver noise --------------------------------------------------------------------------
def test_bogus_solver_name_is_one_line_before_any_build(capsys, monkeypatch):
    import stsopt.nlp.builder as builder

    monkeypatch.setattr(builder, "build", lambda *a, **k: pytest.fail("built an NLP for a bogus solver"))
    code, out, err = run(["solve", "--variant", "functional", "--set", "solver.name=foo", *SMALL], capsys)
    assert code == 2
    line = one_error_line(err)
    assert "solver.name = 'foo': not a CasADi nlpsol plugin available here (available: ipopt" in line
    assert len(err.splitlines()) == 1 and "libcasadi_nlpsol" not in err


def test_bogus_solver_name_through_the_api_is_quiet(problem, capsys):
    nlp = stsopt.build(problem.with_overrides(SMALL_OVERRIDES))
    with pytest.raises(ProblemError, match=r"solver.name = 'ipopt_x': .*close matches: ipopt"):
        stsopt.solve(nlp.with_values(nlp.problem.with_overrides({"solver.name": "ipopt_x"})))
    assert capsys.readouterr().err == ""
    check_solver_name("sqpmethod")


def test_bad_solver_option_is_one_line_without_casadi_chatter(capsys):
    code, _, err = run(["solve", "--variant", "functional", "--set", "solver.options.ipopt.no_such_option=1", *SMALL],
                       capsys)
    assert code == 2
    line = one_error_line(err)
    assert "casadi refused them" in line and "No such IPOPT option: no_such_option" in line


def test_casadi_chatter_is_captured(capsys):
    import casadi as ca

    x = ca.MX.sym("x")
    with casadi_chatter() as lines:
        with pytest.raises(RuntimeError):
            ca.nlpsol("s", "no_such_plugin", {"x": x, "f": x ** 2})
    assert capsys.readouterr().err == ""
    assert any("libcasadi_nlpsol_no_such_plugin" in line for line in lines)


def _failed(status, worst, feasible=False, warnings=()):
    return Solution(x=np.zeros(1), weights=np.zeros((1, 1)), status=status, solver_success=False,
                    feasible=feasible, iterations=10, objective=1.0, max_violation=0.5, build_time=0.0,
                    solve_time=0.0, solver="ipopt", worst=list(worst),
                    stats={"casadi_warnings": list(warnings)})


def test_infeasible_under_a_huge_force_names_f_max(problem):
    big = problem.with_overrides({"force.f_max": 5000.0})
    with pytest.raises(stsopt.InfeasibleError, match=r"is infeasible: force.f_max = 5000 N \(5.\d x the robot's "
                                                     r"weight of \d+ N\) cannot be held with zmp.delta = 0.05 m"):
        raise_for_status(big, _failed("Infeasible_Problem_Detected", [("hand_radius[gripper_left_joint, s=1.0000]",
                                                                       0.5)]))
    # a violated joint limit is not blamed on the force
    with pytest.raises(stsopt.InfeasibleError) as info:
        raise_for_status(big, _failed("Infeasible_Problem_Detected", [("joint_limit[x]", 0.5)]))
    assert "force.f_max" not in str(info.value)


def test_invalid_numbers_blame_the_values_not_the_option_names(problem):
    warning = ('CasADi - 2026 WARNING("stsopt:nlp_grad_f failed: NaN detected for output grad_f_x, at (row 91, '
               'col 0).") [.../oracle_function.cpp:411]')
    with pytest.raises(ProblemError) as info:
        raise_for_status(problem, _failed("Invalid_Number_Detected", [], warnings=[warning]))
    text = str(info.value)
    assert text.startswith("problem values: ipopt met NaN or inf") and "force.f_max = 200 N" in text
    assert "NaN detected for output grad_f_x" in text and "option names" not in text


def test_huge_force_solve_is_one_line_naming_f_max(capsys):
    code, _, err = run(["solve", "--variant", "functional", "--set", "force.f_max=9000", *SMALL], capsys)
    assert code == 3, err
    lines = [line for line in err.splitlines() if line.startswith("stsopt:")]
    assert len(lines) == 1 and lines[0].startswith("stsopt: infeasible: ") and "force.f_max = 9000 N" in lines[0]
    assert "WARNING" not in err and "Traceback" not in err


# Class 6: checks before work ------------------------------------------------------------------
@pytest.fixture
def no_solving(monkeypatch):
    import stsopt.solver.solve as solve_module
    from stsopt.report import sweep as sweep_module

    def refuse(*_a, **_k):
        raise AssertionError("solved before the input was checked")

    monkeypatch.setattr(solve_module, "solve_problem", refuse)
    monkeypatch.setattr(sweep_module, "sweep", refuse)


def test_bad_highlight_fails_before_solving(tmp_path, capsys, no_solving):
    out = tmp_path / "cmp"
    code, _, err = run(["compare", "--set", "joints.highlight=arm_left_44_joint", "--out", str(out),
                        *SMALL_COMPARE], capsys)
    assert code == 2 and "joints.highlight = 'arm_left_44_joint': not an active joint" in one_error_line(err)
    assert not out.exists()
    code, _, err = run(["compare", "--set", "joints.highlight=nope", "--set", "basis.n=4,5", "--out", str(out),
                        "--no-render"], capsys)
    assert code == 2 and "joints.highlight = 'nope'" in one_error_line(err)
    assert not out.exists()


@pytest.mark.parametrize("item,message", [
    ("zmp.delta=0.03,0.03", "0.03 is swept twice"),
    ("basis.n=5,7,5", "5 is swept twice"),
    ("basis.n=5,5.0", "5.0 is swept twice"),
    ("zmp.delta=0.05,", "empty value in the sweep list"),
    ("zmp.delta=,0.05", "empty value in the sweep list"),
    ("zmp.delta=0.03,,0.05", "empty value in the sweep list"),
])
@pytest.mark.parametrize("command", ["compare", "sweep"])
def test_duplicate_or_empty_sweep_values_are_refused(tmp_path, capsys, no_solving, command, item, message):
    out = tmp_path / "o"
    small = SMALL_COMPARE if command == "compare" else SMALL
    code, _, err = run([command, "--set", item, "--out", str(out), *small], capsys)
    assert code == 2 and message in one_error_line(err)
    assert not out.exists()


def test_sweep_checks_every_combination_before_solving(tmp_path, capsys, no_solving):
    # each value alone is valid; 1001 x 1001 together exceed the cost-term bound
    out = tmp_path / "o"
    code, _, err = run(["sweep", "--variant", "robust", "--set", "sampling.manifold_samples=21,1001",
                        "--set", "sampling.force_samples=21,1001", "--out", str(out), "--no-compile"], capsys)
    assert code == 2 and "cost terms" in one_error_line(err)
    assert not out.exists()


def test_compare_from_an_artifact_of_other_settings_is_refused_before_solving(tmp_path, capsys, no_solving,
                                                                                small_artifact):
    out = tmp_path / "cmp"
    argv = ["compare", "--from", str(small_artifact), "--variants", "functional", "--out", str(out),
            *SMALL_COMPARE]
    code, _, err = run(argv + ["--set", "zmp.delta=0.04"], capsys)
    line = one_error_line(err)
    assert code == 2 and "solved with other settings than the problem's" in line
    assert "zmp.delta = 0.05 in the artifact, 0.04 in the problem" in line
    assert not out.exists()
    code, _, err = run(argv[:-len(SMALL_COMPARE)] + ["--no-render"], capsys)  # the full-size problem
    assert code == 2 and "basis.n = 4 in the artifact, 11 in the problem" in one_error_line(err)


def test_compare_from_an_artifact_of_the_same_settings_is_accepted(small_artifact):
    from stsopt.report.compare import settings_differences

    manifold = stsopt.load_manifold(small_artifact)
    problem = stsopt.load_problem(DEFAULT_PROBLEM).with_overrides(SMALL_OVERRIDES)
    assert settings_differences(problem, manifold) == []
    # the solver and the figure-only settings may differ; the variant is the artifact's
    assert settings_differences(problem.with_overrides({"solver.compile": True, "variant": "robust",
                                                        "joints.highlight": "leg_left_4_joint"}), manifold) == []


def test_help_explains_how_variants_and_from_combine(capsys):
    from stsopt.cli.main import build_parser

    text = " ".join(build_parser()._subparsers._group_actions[0].choices["compare"].format_help().split())
    assert "--variants and --from combine" in text and "plus the variant of each --from artifact" in text


def test_file_system_errors_are_one_line(tmp_path, capsys, monkeypatch):
    import stsopt.cli.bench as bench_cli

    def denied(_args):
        raise PermissionError(13, "Permission denied", str(tmp_path / "x"))

    monkeypatch.setattr(bench_cli, "cmd_bench", denied)
    code, _, err = run(["bench", "--list"], capsys)
    assert code == 2 and one_error_line(err) == f"stsopt: error: {tmp_path / 'x'}: Permission denied"


def test_bounds_are_module_constants():
    assert sections.MAX_MANIFOLD_SAMPLES == 1001 and sections.MAX_FORCE == 10_000.0
    assert math.isfinite(sections.MAX_COST_TERMS)
