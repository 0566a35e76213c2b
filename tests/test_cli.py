"""The command line: exit codes, one-line errors, no traceback, no partial files."""

from __future__ import annotations

import subprocess
import sys

import pytest

from stsopt.cli import main

from conftest import DEFAULT_PROBLEM

SMALL = ["--set", "basis.n=4", "--set", "sampling.manifold_samples=6",
         "--set", "sampling.constraint_samples=11", "--set", "sampling.force_samples=5"]


def run(argv, capsys):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_solve_then_verify(tmp_path, capsys):
    path = tmp_path / "m.json"
    code, out, err = run(["solve", str(DEFAULT_PROBLEM), "--variant", "functional", "--out", str(path), *SMALL],
                         capsys)
    assert code == 0, err
    assert "functional" in out and "verified" in out and path.exists()
    code, out, err = run(["verify", str(path)], capsys)
    assert code == 0 and "ok  ZMP band excess" in out and out.strip().endswith("verified")


def test_verify_fails_with_exit_1_beyond_tolerance(tmp_path, capsys):
    path = tmp_path / "m.json"
    # the pointwise table is only constrained at its entries: between them its ZMP
    # leaves the band by more than a 0 mm tolerance on the dense grid
    assert run(["solve", "--variant", "robust", "--out", str(path), *SMALL[:2],
                "--set", "sampling.constraint_samples=3", "--set", "sampling.manifold_samples=3"], capsys)[0] == 0
    code, out, _ = run(["verify", str(path), "--zmp-tol", "0", "--hand-tol", "0"], capsys)
    assert code == 1 and "NOT verified" in out


@pytest.mark.parametrize("argv,message", [
    (["solve", "--set", "zmp.delta=0"], "zmp.delta = 0.0: expected a band half-width > 0"),
    (["solve", "--set", "force.f_max=-1"], "force.f_max = -1.0: expected a finite force > 0"),
    (["solve", "--set", "basis.n=1"], "basis.n = 1: expected an integer >= 2"),
    (["solve", "--set", "hands.radius=-0.1"], "hands.radius = -0.1: expected a distance >= 0"),
    (["solve", "--set", "zmp.width=0.1"], "zmp.width: unknown setting"),
    (["solve", "--set", "robot.hands=['gripper_left_jnt']"], "close matches: gripper_left_joint"),
    (["solve", "missing.toml"], "cannot read problem file"),
    (["verify", "missing.json"], "no such manifold file"),
    (["solve", "--out", "/nonexistent/dir/m.json"], "does not exist"),
])
def test_bad_input_exits_2_with_one_line(argv, message, capsys):
    code, out, err = run(argv, capsys)
    assert code == 2
    assert message in err
    assert "Traceback" not in err
    errors = [line for line in err.strip().splitlines() if not line.startswith("[")]  # "[variant] ..." is progress
    assert len(errors) == 1 and errors[0].startswith("stsopt: error: "), err


def test_infeasible_problem_exits_3_and_writes_nothing(tmp_path, capsys):
    path = tmp_path / "m.json"
    code, out, err = run(["solve", "--variant", "functional", "--set", "force.f_max=1500", "--out", str(path),
                          *SMALL], capsys)
    assert code == 3
    assert "infeasible" in err and "worst constraints: zmp_band[s=1.0000]" in err
    assert not path.exists() and list(tmp_path.iterdir()) == []
    code, _, err = run(["solve", "--variant", "functional", "--set", "force.f_max=1500", "--out", str(path),
                        "--save-infeasible", *SMALL], capsys)
    assert code == 3 and path.exists()


def test_console_script_help_lists_commands():
    out = subprocess.run([sys.executable, "-m", "stsopt.cli", "--help"], capture_output=True, text=True)
    assert out.returncode == 0
    for command in ("solve", "verify", "run"):
        assert command in out.stdout
