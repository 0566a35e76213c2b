"""The command line: exit codes, one-line errors, no traceback, no partial files."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

import stsopt
from stsopt.cli import main

from conftest import DEFAULT_PROBLEM

SMALL = ["--no-compile", "--set", "basis.n=4", "--set", "sampling.manifold_samples=6",
         "--set", "sampling.constraint_samples=11", "--set", "sampling.force_samples=5"]


def run(argv, capsys):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_solve_then_verify(tmp_path, capsys):
    path = tmp_path / "m.json"
    # --compile: compiled NLP functions now (cached by the NLP's structure)
    code, out, err = run(["solve", str(DEFAULT_PROBLEM), "--variant", "functional", "--out", str(path), "--compile",
                          *SMALL[1:]], capsys)
    assert code == 0, err
    assert "compiling the NLP functions" in err
    assert "functional" in out and "verified" in out and path.exists()
    code, out, err = run(["verify", str(path)], capsys)
    assert code == 0 and "ok  ZMP band excess" in out and out.strip().endswith("verified")


def test_solve_says_where_it_started_and_no_memory_starts_cold(capsys):
    argv = ["solve", "--variant", "functional", *SMALL, "--set", "zmp.delta=0.0437"]
    assert run(argv, capsys)[0] == 0  # stores its solution (the memory is on by default)
    code, _, err = run(argv, capsys)
    assert code == 0 and re.search(r"; start: stored solution \S+ at distance 0\n", err), err
    code, _, err = run([*argv, "--no-memory"], capsys)
    assert code == 0 and "start:" not in err and "Solve_Succeeded" in err, err


def test_verify_fails_with_exit_1_beyond_tolerance(tmp_path, capsys):
    path = tmp_path / "m.json"
    # a robust manifold constrained at 3 values of s only (0, 0.5, 1): between them the hands
    # leave their radius by a fraction of a millimetre, within the default 1 mm, beyond 0 mm
    assert run(["solve", "--variant", "robust", "--out", str(path), *SMALL[:3],
                "--set", "sampling.constraint_samples=3", "--set", "sampling.manifold_samples=3"], capsys)[0] == 0
    code, out, _ = run(["verify", str(path)], capsys)
    assert code == 0 and out.strip().endswith("verified"), out
    code, out, _ = run(["verify", str(path), "--zmp-tol", "0", "--hand-tol", "0"], capsys)
    assert code == 1 and "NOT verified" in out
    hand = re.search(r"FAIL hand displacement excess +([\d.]+) mm +\(at s = ([\d.]+);", out)
    assert hand, out
    excess, s = float(hand[1]), float(hand[2])
    assert 0.01 < excess < 1.0 and min(abs(s - c) for c in (0.0, 0.5, 1.0)) > 0.05, out


@pytest.mark.parametrize("argv,message", [
    (["solve", "--set", "zmp.delta=0"], "zmp.delta = 0.0: expected a band half-width [m] in (0, 1]"),
    (["solve", "--set", "force.f_max=-1"], "force.f_max = -1.0: expected a force [N] in (0, 10000]"),
    (["solve", "--set", "basis.n=1"], "basis.n = 1: expected an integer in [2, 100]"),
    (["solve", "--set", "hands.radius=-0.1"], "hands.radius = -0.1: expected a distance [m] in [0, 2]"),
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


def test_python_m_stsopt_runs_the_command():
    out = subprocess.run([sys.executable, "-m", "stsopt", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == f"stsopt {stsopt.__version__}", out


@pytest.mark.parametrize("argv,line", [
    # a sub-command's usage error: its name once, its own --help
    (["solve", "--variant", "foo"], "stsopt: error: solve: argument --variant: invalid choice: 'foo' (choose from "
                                    "'pointwise', 'functional', 'robust', 'conditional') (see stsopt solve --help)"),
    # an unknown option of a sub-command: that command's --help and its closest options, not stsopt --help
    (["solve", "--sett", "x"], "stsopt: error: solve: unrecognized arguments: --sett (close matches: --set, --out, "
                               "--samples, --help) (see stsopt solve --help)"),
    (["--bogus"], "stsopt: error: unrecognized arguments: --bogus (see stsopt --help)"),
])
def test_usage_errors_name_the_command_once(argv, line, capsys):
    assert main(argv) == 2
    assert capsys.readouterr().err.strip() == line


@pytest.mark.parametrize("line,expected", [
    ("stsopt sol", ["solve"]),
    ("stsopt solve --variant c", ["conditional"]),
    ("stsopt simulate --con", ["--controller"]),
    ("stsopt compare talos_sts_", ["talos_sts_2d"]),  # the bundled problems (PROBLEM's completer)
])
def test_shell_completion(line, expected, tmp_path):
    """What bash gets from argcomplete (as `register-python-argcomplete stsopt` sets it up)."""
    pytest.importorskip("argcomplete")
    answer = tmp_path / "completions.txt"
    env = {**os.environ, "_ARGCOMPLETE": "1", "_ARGCOMPLETE_IFS": "\n", "COMP_LINE": line,
           "COMP_POINT": str(len(line)), "_ARGCOMPLETE_STDOUT_FILENAME": str(answer)}
    out = subprocess.run([sys.executable, "-m", "stsopt"], env=env, cwd=tmp_path, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert answer.read_text().split() == expected


@pytest.mark.slow
def test_run_simulates_and_links_the_simulation(tmp_path, capsys):
    """`stsopt run` (what `make run` does): the comparison, then the MuJoCo grid into DIR/sim, linked from report.md."""
    small = ["--set", "basis.n=4", "--set", "sampling.manifold_samples=6", "--set", "sampling.constraint_samples=11",
             "--set", "sampling.force_samples=5", "--set", "conditional.manifold_samples=6",
             "--set", "conditional.force_samples=5", "--set", "solver.compile=false"]
    out = tmp_path / "out"
    assert main(["run", *small, "--sim-grid", "M=100,h=2", "--out", str(out)]) == 0
    report = (out / "report.md").read_text()
    links = re.findall(r"\]\(([^)]+)\)", report)
    assert {"sim/summary.md", "sim/results.csv", "sim/grid.png", "sim/timeseries.png"} <= set(links), links
    assert all((out / link).exists() for link in links), [link for link in links if not (out / link).exists()]
    rows = (out / "sim" / "results.csv").read_text().splitlines()[1:]
    assert sorted(row.split(",")[0] for row in rows) == ["conditional", "frozen", "functional", "robust"], rows
    capsys.readouterr()
    assert main(["run", *small, "--sim-grid", "M=100", "--out", str(tmp_path / "bad")]) == 2  # before any solve
    assert "--grid" in capsys.readouterr().err and not (tmp_path / "bad").exists()


def test_console_script_help_lists_commands():
    out = subprocess.run([sys.executable, "-m", "stsopt.cli", "--help"], capture_output=True, text=True)
    assert out.returncode == 0
    for command in ("solve", "verify", "run"):
        assert command in out.stdout


@pytest.mark.parametrize("argv,message", [
    (["solve", "--set", "cost.smoothing=nan"], "cost.smoothing = nan: expected a finite number"),
    (["solve", "--set", "robot.posture.leg_left_4_joint=inf"], "expected a finite number"),
    (["solve", "--set", "robot.soles=['left_sole_link','left_sole_link']"], "exactly two different sole frame names"),
    (["solve", "--set", "robot.soles=['left_sole_link','gripper_left_joint']"], "is not flat on the ground plane"),
    (["solve", "--set", "basis.n=100000000"], "basis.n = 100000000: expected an integer in [2, 100]"),
    (["solve", "--set", "joints.pairs=[['leg_left_4_joint','leg_rihgt_4_joint']]"], "close matches: leg_right_4_joint"),
    (["solve", "--set", "name=a/b"], "name = 'a/b': expected letters"),
    (["solve", "--samples", "0"], "--samples 0: expected an integer in [2, 200001]"),
    (["solve", "--no-compile", "--option", "ipopt.linear_solver=ma57", "--set", "basis.n=4"],
     "returned Invalid_Option"),
    (["solve", "--option", "ipopt.no_such_option=1", *SMALL], "casadi refused them"),
])
def test_more_bad_input_exits_2(argv, message, capsys):
    code, out, err = run(argv, capsys)
    assert code == 2, err
    assert message in err, err
    assert "Traceback" not in err


def test_malformed_and_wrongly_typed_files_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[zmp\n")
    code, _, err = run(["solve", str(bad)], capsys)
    assert code == 2 and "malformed TOML" in err
    bad.write_text(DEFAULT_PROBLEM.read_text().replace("n = 11", 'n = "eleven"'))
    code, _, err = run(["solve", str(bad)], capsys)
    assert code == 2 and "basis.n = 'eleven': expected an integer" in err


def test_out_is_a_folder_or_unwritable(tmp_path, capsys):
    code, _, err = run(["solve", "--out", str(tmp_path)], capsys)
    assert code == 2 and "is a folder" in err
    blocker = tmp_path / "file"
    blocker.write_text("")
    code, _, err = run(["solve", "--out", str(blocker / "m.json")], capsys)
    assert code == 2 and f"folder {blocker} is a file, not a folder" in err, err


def test_not_converged_exits_3_without_artifact(tmp_path, capsys):
    """Two IPOPT iterations from the default posture: still feasible, not optimal."""
    path = tmp_path / "m.json"
    code, _, err = run(["solve", "--option", "ipopt.max_iter=2", "--out", str(path), *SMALL], capsys)
    assert code == 3, err
    assert "stsopt: not converged: " in err and "status Maximum_Iterations_Exceeded after 2 iterations" in err, err
    assert "infeasible" not in err
    assert not path.exists()


def test_verify_catches_a_real_violation(tmp_path, capsys):
    """A manifold pushed 0.05 rad beyond a joint limit at one control point fails with exit 1."""
    import numpy as np

    import stsopt

    path = tmp_path / "m.json"
    assert run(["solve", "--variant", "functional", "--out", str(path), *SMALL], capsys)[0] == 0
    m = stsopt.load_manifold(path)
    payload = dict(m.payload)
    weights = np.array(payload["weights"])
    knee = m.joint_names.index("leg_left_4_joint")
    col = int(np.flatnonzero(np.array(payload["coordination"])[knee])[0])
    weights[col, -1] = -0.05  # knee lower limit is 0
    payload["weights"] = weights.tolist()
    stsopt.Manifold(payload).save(path)
    code, out, _ = run(["verify", str(path)], capsys)
    assert code == 1 and "FAIL joint-limit violation" in out and "leg_left_4_joint" in out


def test_sweep_command_writes_table_and_figure(tmp_path, capsys):
    out = tmp_path / "sw"
    code, stdout, err = run(["sweep", *SMALL, "--set", "zmp.delta=0.04,0.05", "--set", "force.f_max=150,200",
                             "--samples", "201", "--out", str(out)], capsys)
    assert code == 0, err
    assert "4/4 solved and verified" in stdout and "sweep 4/4" in err
    rows = (out / "sweep.csv").read_text().splitlines()
    assert rows[0].startswith("zmp.delta,force.f_max,objective") and len(rows) == 5
    assert (out / "sweep.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("sets, message", [
    (["--set", "zmp.delta=0.04"], "at least one swept value list"),
    (["--set", "zmp.delta=0.04,-1"], "zmp.delta"),
    (["--set", "zmp.delta=0.04,0.05", "--set", "force.f_max=1,2", "--set", "basis.n=4,5"], "expected one or two"),
])
def test_sweep_command_refuses_bad_grids(tmp_path, capsys, sets, message):
    code, _, err = run(["sweep", *SMALL, *sets, "--out", str(tmp_path / "x")], capsys)
    assert code == 2 and message in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()
