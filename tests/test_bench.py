"""stsopt bench: every solver on a tiny problem, the independent success check, aggregates, resume."""

from __future__ import annotations

import math

import numpy as np
import pytest

import stsopt
from stsopt import bench
from stsopt.bench import run as bench_run
from stsopt.cli import main
from stsopt.solver.adapters import SETTINGS, SOLVERS

from conftest import DEFAULT_PROBLEM, ctrl_c_when_a_worker_starts

TINY = "talos_robust_tiny"


@pytest.fixture(scope="module")
def tiny_rows():
    # the limit only guards against a hang (speed is measured by the bench, never asserted here): on the
    # tiny problem sqpmethod_qrqp takes 5.1 s and SLSQP 0.8 s on a quiet machine, but SLSQP was seen at
    # 9 s under a load of 6 and 10 s made the test fail there
    ctx = bench.BenchContext(base=stsopt.load_problem(DEFAULT_PROBLEM), time_limit=30.0, nlps={}, reuse={},
                             warm_x={})
    rows = [bench.run_one(ctx, TINY, name, "default", 0) for name in SOLVERS]
    return ctx, bench.finalize(rows)


def _within_ipopt(row: dict, ipopt: dict) -> bool:
    """Objective within the default setting's relative tolerance of IPOPT's, violation within its tolerance."""
    st = SETTINGS["default"]
    gap = max(st["objective_rel"] * abs(ipopt["objective"]), st["objective_abs"])
    return abs(row["objective"] - ipopt["objective"]) <= gap and row["violation"] <= st["violation"]


def test_every_solver_runs_or_says_why(tiny_rows):
    """No solver crashes; one that cannot run says why; one that fails says so itself, and the
    independent check agrees with every solver's own verdict on the tiny problem."""
    _, rows = tiny_rows
    by_solver = {r["solver"]: r for r in rows}
    assert set(by_solver) == set(SOLVERS)
    ipopt = by_solver["ipopt"]
    assert ipopt["success"] and ipopt["status"] == "Solve_Succeeded", ipopt
    for name, r in by_solver.items():
        if r["status"] == "not applicable":
            assert r["reason"] and not r["success"] and r["status_agrees"] == "", name
            continue
        assert r["status"] != "error", (name, r["reason"])      # a crash is not a result
        assert math.isfinite(r["solve_time"]) and r["iterations"] is not None, name
        assert r["status_agrees"] is True, (name, r["status"], r["solver_success"], r["success"])
        if r["success"]:
            assert _within_ipopt(r, ipopt), (name, r["objective"], r["violation"])
        else:
            assert r["solver_success"] is False, name          # the solver reported its own failure


def test_baseline_and_exact_slsqp_agree_with_ipopt(tiny_rows):
    """SLSQP (the baseline with finite differences, and with exact derivatives) reaches IPOPT's optimum."""
    _, rows = tiny_rows
    by_solver = {r["solver"]: r for r in rows}
    ipopt = by_solver["ipopt"]
    for name in ("slsqp_exact", "slsqp_fd"):
        r = by_solver[name]
        assert r["solver_success"] is True and r["status_agrees"] is True, r
        assert r["status"] == "Optimization terminated successfully", r
        assert _within_ipopt(r, ipopt), (name, r["objective"], ipopt["objective"], r["violation"])
        assert r["objective"] == pytest.approx(ipopt["objective"], rel=SETTINGS["default"]["objective_rel"])


def test_success_check_flags_an_injected_wrong_solution(tiny_rows):
    ctx, rows = tiny_rows
    good = next(r for r in rows if r["solver"] == "ipopt")
    nlp = ctx.reference(TINY)
    # a point the solver could have returned with "success": shift every control point by 0.2 rad
    weights = nlp.weights(ctx.nlp(TINY, True).complete(np.zeros((nlp.shape[0], nlp.shape[1])))) + 0.2
    objective, violation = bench.evaluate(ctx, TINY, weights)
    wrong = {**good, "objective": objective, "violation": violation, "solver_success": True}
    checked = bench.finalize([dict(good), wrong])
    assert checked[0]["success"] and not checked[1]["success"]
    assert checked[1]["status_agrees"] is False
    assert not bench.check_run(1e-3, good["objective"], True, good["objective"], "default")
    assert not bench.check_run(0.0, good["objective"] * 1.1, True, good["objective"], "default")
    assert not bench.check_run(0.0, good["objective"], False, good["objective"], "default")


def test_shifted_geometric_mean_by_hand():
    assert bench.shifted_geometric_mean([1.0, 2.0, 4.0], shift=10.0) == pytest.approx((11 * 12 * 14) ** (1 / 3) - 10)
    assert bench.shifted_geometric_mean([3.0], shift=10.0) == pytest.approx(3.0)


def test_performance_profile_by_hand():
    prof = bench.performance_profile({"a": [1.0, 2.0], "b": [2.0, math.inf]}, np.array([1.0, 1.5, 2.0, 10.0]))
    np.testing.assert_allclose(prof["a"], [1.0, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(prof["b"], [0.0, 0.0, 0.5, 0.5])


def test_summary_normalises_best_to_one():
    rows = []
    for solver, t in (("fast", 1.0), ("slow", 3.0)):
        for problem in ("p1", "p2"):
            rows.append({"problem": problem, "solver": solver, "settings": "default", "repeat": 0,
                         "status": "ok", "success": True, "status_agrees": True, "solve_time": t})
    table = {t["solver"]: t for t in bench.summarize(rows, "default", 100.0)}
    assert table["fast"]["sgm_norm"] == pytest.approx(1.0)
    assert table["slow"]["sgm_norm"] == pytest.approx(3.0)  # SGM of [3, 3] is 3, of [1, 1] is 1


def test_bench_command_writes_report_and_resumes(tmp_path, capsys, monkeypatch):
    argv = ["bench", "--problems", TINY, "--solvers", "ipopt", "slsqp_exact", "--settings", "default",
            "--out", str(tmp_path)]
    assert main(argv) == 0
    rows = bench.read_rows(tmp_path / "results.csv")
    assert len(rows) == 2
    text = (tmp_path / "report.md").read_text()
    assert "| solver | success |" in text and "Machine:" in text and "blocksqp" in text
    first = capsys.readouterr().err
    assert "bench: 1 problems x 2 solvers x 1 settings x 1 repeats = 2 runs; expected about " in first
    assert first.index("bench: 1 problems") < first.index("[####")  # the estimate comes before the first run
    log = tmp_path / "calls.txt"  # the runs happen in the bench's worker process: it writes down its calls

    def stub(ctx, problem, solver, settings, repeat, on_solve=None):  # stands in for the solves run_bench would do
        with open(log, "a") as fh:
            fh.write(f"{solver} {repeat}\n")
        return {"problem": problem, "solver": solver, "settings": settings, "repeat": repeat,
                "status": "not applicable", "solver_success": False, "reason": "stub"}

    monkeypatch.setattr(bench_run, "run_one", stub)
    assert main(argv) == 0
    assert not log.exists()  # everything was already done
    err = capsys.readouterr().err
    assert "resuming: 2 rows" in err and "= 2 runs (2 done, 0 to run); expected about 0 s" in err
    assert main([*argv, "--repeats", "2"]) == 0
    assert log.read_text().split("\n") == ["ipopt 1", "slsqp_exact 1", ""]  # only the runs not in results.csv
    assert len(bench.read_rows(tmp_path / "results.csv")) == 4
    assert "= 4 runs (2 done, 2 to run)" in capsys.readouterr().err


def test_plan_line_states_size_and_expected_duration():
    line = bench.plan_line([TINY, "talos_robust"], ["ipopt", "slsqp_fd", "blocksqp"], ["default", "low"], 3, 20.0)
    assert line.startswith("bench: 2 problems x 3 solvers x 2 settings x 3 repeats = 36 runs; expected about ")
    assert line.endswith("(time limit 20 s per solve)")
    todo = [(TINY, "ipopt", "default", k) for k in range(2)]
    assert "= 36 runs (34 done, 2 to run); expected about" in bench.plan_line(
        [TINY, "talos_robust"], ["ipopt", "slsqp_fd", "blocksqp"], ["default", "low"], 3, 20.0, todo)
    assert [bench.format_duration(s) for s in (42.0, 1260.0, 9000.0)] == ["42 s", "21 min", "2.5 h"]


def test_expected_seconds_charges_at_most_the_time_limit():
    def expected(solver, problem="talos_robust_n7", time_limit=60.0, repeats=1):
        return bench.expected_seconds([(problem, solver, "default", k) for k in range(repeats)], time_limit)

    assert expected("slsqp_fd", repeats=4) > expected("slsqp_fd", repeats=2) > expected("ipopt", repeats=2)
    # a slow solver is charged the time limit, not its typical time
    # (and its stopped worker's successor rebuilds the problem)
    assert expected("slsqp_fd", time_limit=1.0) <= 2 * bench.PROBLEM_BUILD + bench.RUN_OVERHEAD + 1.0 + 1e-9
    # a run with a neighbour also solves warm: two solves
    assert expected("slsqp_fd", "talos_robust", 1.0) == pytest.approx(
        expected("slsqp_fd", "talos_robust_n7", 1.0) + 1.0 + bench.PROBLEM_BUILD)
    # the cold compile of ipopt_compiled, once per problem
    assert expected("ipopt_compiled", repeats=3) >= bench.COMPILE_TIME
    assert expected("blocksqp") == pytest.approx(bench.PROBLEM_BUILD)  # not applicable: nothing runs


@pytest.fixture
def planned(monkeypatch):
    """What cmd_bench would run, without running it."""
    seen = {}

    def fake(base, out, problems, solvers, settings, repeats=1, time_limit=120.0, progress=print):
        seen.update(problems=problems, solvers=solvers, settings=settings, repeats=repeats, time_limit=time_limit)
        return out / "report.md"

    monkeypatch.setattr(bench, "run_bench", fake)  # cmd_bench calls it through the package
    return seen


def test_quick_selects_the_quick_set(planned, tmp_path):
    assert main(["bench", "--quick", "--out", str(tmp_path)]) == 0
    assert planned == bench.QUICK
    assert set(bench.QUICK["problems"]) <= set(bench.DEFAULT_PROBLEMS)
    assert set(bench.QUICK["solvers"]) <= set(SOLVERS) and bench.QUICK["time_limit"] < 120.0


def test_explicit_options_override_quick(planned, tmp_path):
    assert main(["bench", "--quick", "--problems", TINY, "--solvers", "ipopt", "--repeats", "1",
                 "--out", str(tmp_path)]) == 0
    assert planned == {**bench.QUICK, "problems": [TINY], "solvers": ["ipopt"], "repeats": 1}
    assert main(["bench", "--quick", "--settings", "low", "--time-limit", "7", "--out", str(tmp_path)]) == 0
    assert planned == {**bench.QUICK, "settings": ["low"], "time_limit": 7.0}


def test_without_quick_everything_runs(planned, tmp_path):
    assert main(["bench", "--out", str(tmp_path)]) == 0
    assert planned == {"problems": bench.DEFAULT_PROBLEMS, "solvers": list(SOLVERS),
                       "settings": ["default"], "repeats": 1, "time_limit": 20.0}


def test_list_shows_the_quick_set(capsys):
    assert main(["bench", "--list"]) == 0
    out = capsys.readouterr().out
    assert "quick (--quick):" in out and "bench: " in out and "expected about" in out


@pytest.mark.parametrize("argv,message", [
    (["bench", "--solvers", "ipopt_fast", "--out", "x"], "unknown solver"),
    (["bench", "--problems", "talos", "--out", "x"], "unknown problem"),
    (["bench", "--settings", "extreme", "--out", "x"], "unknown setting"),
    (["bench", "--repeats", "0", "--out", "x"], "--repeats 0"),
    (["bench", "--quick", "--time-limit", "0", "--out", "x"], "--time-limit 0"),
    (["bench"], "--out DIR is required"),
])
def test_bench_bad_input(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def _sleepy_solver(monkeypatch, cold_sleep: float, warm_sleep: float) -> None:
    """Register `sleepy`: IPOPT's run after sleeping `cold_sleep` (no start) or `warm_sleep` (a start) seconds."""
    import time

    ipopt = SOLVERS["ipopt"]

    def run(nlp, st, x0, time_limit, reuse):
        time.sleep(cold_sleep if x0 is None else warm_sleep)  # ignores its time limit, like CasADi's SQP methods
        return ipopt.run(nlp, st, x0, time_limit, reuse)

    monkeypatch.setitem(SOLVERS, "sleepy", bench_run.Solver("sleepy", "sleeps, then IPOPT", run))


def test_a_solve_past_the_time_limit_is_stopped_and_charged_the_limit(monkeypatch, tmp_path):
    """A solver that ignores the limit is stopped in its worker process; the run is charged the limit,
    fails the check, and the next run (in a fresh worker) still solves."""
    from stsopt.bench.worker import TIMED_OUT

    _sleepy_solver(monkeypatch, cold_sleep=600.0, warm_sleep=0.0)
    lines = []
    bench.run_bench(stsopt.load_problem(DEFAULT_PROBLEM), tmp_path, [TINY], ["sleepy", "ipopt"], ["default"],
                    time_limit=2.0, progress=lines.append)  # ipopt's 0.1 s solve fits even on a loaded machine
    rows = {r["solver"]: r for r in bench.read_rows(tmp_path / "results.csv")}
    assert rows["sleepy"]["status"] == TIMED_OUT and float(rows["sleepy"]["solve_time"]) == 2.0
    assert rows["sleepy"]["success"] == "False" and rows["sleepy"]["solver_success"] == "False"
    assert rows["ipopt"]["status"] == "Solve_Succeeded" and rows["ipopt"]["success"] == "True"
    assert "1 solves stopped at the time limit" in lines[-1]


def test_a_warm_solve_past_the_time_limit_keeps_the_cold_result(monkeypatch, tmp_path):
    """Stopped in its warm solve, a run keeps its cold result and is charged the limit for the warm one."""
    _sleepy_solver(monkeypatch, cold_sleep=0.0, warm_sleep=600.0)
    monkeypatch.setitem(bench.NEIGHBOURS, TINY, TINY)
    bench.run_bench(stsopt.load_problem(DEFAULT_PROBLEM), tmp_path, [TINY], ["sleepy"], ["default"],
                    time_limit=2.0, progress=lambda line: None)
    (row,) = bench.read_rows(tmp_path / "results.csv")
    assert row["status"] == "Solve_Succeeded" and row["success"] == "True", row
    assert float(row["warm_time"]) == 2.0 and "warm solve stopped" in row["reason"]


def test_the_checks_between_the_solves_are_not_charged_to_the_time_limit(monkeypatch, tmp_path):
    """Only a solve has a deadline: a run whose cold-result check takes longer than the limit still succeeds."""
    import time

    evaluate = bench_run.evaluate

    def slow_evaluate(ctx, problem, weights):
        time.sleep(4.5)  # past time_limit + GRACE = 4 s (the limit leaves a loaded machine time to solve)
        return evaluate(ctx, problem, weights)

    monkeypatch.setattr(bench_run, "evaluate", slow_evaluate)
    bench.run_bench(stsopt.load_problem(DEFAULT_PROBLEM), tmp_path, [TINY], ["ipopt"], ["default"],
                    time_limit=3.0, progress=lambda line: None)
    (row,) = bench.read_rows(tmp_path / "results.csv")
    assert row["status"] == "Solve_Succeeded" and row["success"] == "True", row


def test_a_ctrl_c_while_the_worker_starts_is_held_until_the_worker_ignores_it(monkeypatch, capfd, tmp_path):
    """Ctrl-C reaches the whole process group: the bench's worker hit before it ignored SIGINT died with a
    KeyboardInterrupt traceback; the signal is now held until its handlers are set."""
    sent = tmp_path / "sent"
    ctrl_c_when_a_worker_starts(monkeypatch, sent)
    bench.run_bench(stsopt.load_problem(DEFAULT_PROBLEM), tmp_path, [TINY], ["ipopt"], ["default"],
                    time_limit=20.0, progress=lambda line: None)
    (row,) = bench.read_rows(tmp_path / "results.csv")
    assert sent.exists() and row["status"] == "Solve_Succeeded", row
    err = capfd.readouterr().err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-2000:]


def test_a_bench_leaves_no_temporary_folder(monkeypatch, tmp_path):
    """The memory solver's store of neighbours was a folder in /tmp per run, removed at exit by a worker
    process that exits without running its atexit: one left behind per run."""
    import tempfile

    temp = tmp_path / "tmp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    bench.run_bench(stsopt.load_problem(DEFAULT_PROBLEM), tmp_path / "out", [TINY], ["ipopt_compiled_memory"],
                    ["default"], repeats=2, time_limit=60.0, progress=lambda line: None)
    rows = bench.read_rows(tmp_path / "out" / "results.csv")
    assert [r["status"] for r in rows] == ["Solve_Succeeded"] * 2, rows
    assert list(temp.iterdir()) == []
