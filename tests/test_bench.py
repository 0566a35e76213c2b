"""stsopt bench: every solver on a tiny problem, the independent success check, aggregates, resume."""

from __future__ import annotations

import math

import numpy as np
import pytest

import stsopt
from stsopt import bench
from stsopt.cli import main
from stsopt.solvers import SOLVERS

from conftest import DEFAULT_PROBLEM

TINY = "talos_robust_tiny"


@pytest.fixture(scope="module")
def tiny_rows():
    ctx = bench.BenchContext(base=stsopt.load_problem(DEFAULT_PROBLEM), time_limit=60.0, nlps={}, reuse={},
                             warm_x={})
    rows = [bench.run_one(ctx, TINY, name, "default", 0) for name in SOLVERS]
    return ctx, bench.finalize(rows)


def test_every_solver_runs_or_says_why(tiny_rows):
    _, rows = tiny_rows
    by_solver = {r["solver"]: r for r in rows}
    assert set(by_solver) == set(SOLVERS)
    ipopt = by_solver["ipopt"]
    assert ipopt["success"], ipopt
    for name, r in by_solver.items():
        if r["status"] == "not applicable":
            assert r["reason"], name
        elif r["success"]:
            assert r["objective"] <= ipopt["objective"] * (1 + 5e-3) + 1e-12, name
        else:
            assert r["status"], name  # reported as failing, with the solver's status


def test_baseline_and_exact_slsqp_agree_with_ipopt(tiny_rows):
    _, rows = tiny_rows
    by_solver = {r["solver"]: r for r in rows}
    for name in ("slsqp_exact", "slsqp_fd"):
        assert by_solver[name]["success"], by_solver[name]


def test_success_check_flags_an_injected_wrong_solution(tiny_rows):
    ctx, rows = tiny_rows
    good = next(r for r in rows if r["solver"] == "ipopt")
    nlp = ctx.reference(TINY)
    # a point the solver could have returned with "success": shift every control point by 0.2 rad
    weights = nlp.weights(ctx.nlp(TINY, True).complete(np.zeros((nlp.shape[0], nlp.shape[1])))) + 0.2
    objective, violation = bench._evaluate(ctx, TINY, weights)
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
    calls = []
    monkeypatch.setattr(bench, "run_one", lambda *a, **k: calls.append(a) or {})
    assert main(argv) == 0
    assert calls == []  # everything was already done
    assert "resuming: 2 rows" in capsys.readouterr().err


@pytest.mark.parametrize("argv,message", [
    (["bench", "--solvers", "ipopt_fast", "--out", "x"], "unknown solver"),
    (["bench", "--problems", "talos", "--out", "x"], "unknown problem"),
    (["bench", "--settings", "extreme", "--out", "x"], "unknown setting"),
    (["bench", "--repeats", "0", "--out", "x"], "--repeats 0"),
    (["bench"], "--out DIR is required"),
])
def test_bench_bad_input(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err
