"""The solution memory: warm starts from the nearest stored solution reach the cold optimum; the store
is safe under concurrent writers, skips damaged entries, and ships for the bundled problems."""

from __future__ import annotations

import multiprocessing

import numpy as np
import pytest

import stsopt
from conftest import shipped_entries, shipped_entry_at_own_values
from stsopt.solver import memory
from stsopt.solver import solve as solve_module
from stsopt.solver.solve import solve

#: A small robust problem (the bench's talos_robust_tiny): each solve takes a few iterations of 10 ms.
TINY = {"variant": "robust", "basis.n": 4, "sampling.manifold_samples": 6, "sampling.constraint_samples": 11,
        "sampling.force_samples": 5, "solver.compile": False, "solver.memory": True}


@pytest.fixture(scope="module")
def tiny(problem):
    return stsopt.build(problem.with_overrides(TINY))


#: IPOPT without its bound relaxation (1e-8 by default): optima compared at exactly the same bounds.
EXACT_BOUNDS = {"ipopt.bound_relax_factor": 0.0}


def _without_memory(nlp):
    """The same NLP with `solver.memory = false`."""
    import dataclasses

    settings = dataclasses.replace(nlp.problem.solver, memory=False)
    return dataclasses.replace(nlp, problem=dataclasses.replace(nlp.problem, solver=settings))


def test_warm_starts_from_memory_reach_the_cold_optimum_on_a_grid(problem):
    """The paper's robust problem on a 3 x 2 grid of (zmp.delta, force.f_max) values none of which is
    stored: each solve starts from the stored solution nearest to it (the shipped one, then the grid's
    own) and ends at the optimum a cold solve of the same values finds, or at a better one.

    (On `TINY`, a coarse 4-control-point problem, warm and cold solves of some values end in different
    local optima, 1e-4 to 5e-4 apart relatively: docs/bench.md.)"""
    base = stsopt.build(problem.with_overrides({"solver.compile": False, "solver.memory": True}))
    grid = [(d, f) for d in (0.046, 0.05, 0.054) for f in (193.0, 212.0)]  # none on the shipped grid
    starts, same = [], 0
    for delta, f_max in grid:
        nlp = base.with_values({"zmp.delta": delta, "force.f_max": f_max})
        warm = solve(nlp)
        cold = solve(_without_memory(nlp))
        assert warm.success and cold.success, (delta, f_max, warm.status, cold.status)
        assert "memory_start" not in cold.stats
        # the optimum is degenerate (many postures reach nearly the same cost), and IPOPT relaxes every bound
        # by 1e-8, which a cold and a warm solve use differently: at (0.046, 190), started from the shipped
        # grid's 0.045, the warm objective was 1.7e-7 above the cold one, yet both polished with exact bounds
        # (`EXACT_BOUNDS`) reached the same point (8e-10 apart, 4.9e-5 rad). So the optima are compared
        # polished: the warm one is never worse, and where it is the cold one they agree to IPOPT's
        # tolerance. (Measured 2026-12-24 on the values here: raw within 2.3e-10, polished within 5e-12.
        # In a fresh install of that day, before the grid, (0.046, 215) ended 7.7e-5 below the cold one:
        # another local optimum, a better one.)
        warm_exact = solve(nlp, warm_start=warm, options=EXACT_BOUNDS)
        cold_exact = solve(nlp, warm_start=cold, options=EXACT_BOUNDS)
        assert warm_exact.success and cold_exact.success, (delta, f_max)
        assert warm_exact.nlp_objective <= cold_exact.nlp_objective * (1 + 1e-8), (delta, f_max)
        if warm_exact.nlp_objective == pytest.approx(cold_exact.nlp_objective, rel=1e-8):
            assert warm.objective == pytest.approx(cold.objective, rel=1e-6), (delta, f_max)
            assert np.max(np.abs(warm_exact.weights - cold_exact.weights)) < 1e-4, (delta, f_max)
            same += 1
        assert warm.stats["memory_distance"] > 0.0
        starts.append(warm.stats["memory_start"])
    assert all(s.startswith(("stored solution ", "shipped solution ")) for s in starts), starts
    assert same >= len(grid) - 1  # measured: 5 of 6 at the cold optimum (6 of 6 in earlier installs)
    assert len(memory.entries(base, shipped=None)) == len(grid)  # every solve was stored


def test_the_nearest_entry_is_the_closest_in_values(tiny):
    for delta in (0.04, 0.06):
        nlp = tiny.with_values({"zmp.delta": delta})
        sol = solve(_without_memory(nlp))
        memory.remember(nlp, sol.x, sol.multipliers["lam_x"], sol.multipliers["lam_g"], sol.nlp_objective)
    entry, dist = memory.nearest(tiny.with_values({"zmp.delta": 0.045}), shipped=None)
    assert np.allclose(entry.values, memory.value_vector(tiny.with_values({"zmp.delta": 0.04})))
    query = memory.value_vector(tiny.with_values({"zmp.delta": 0.045}))
    assert dist == pytest.approx(memory.distance(query, entry.values)) and dist > 0.0
    assert dist < memory.distance(query, memory.value_vector(tiny.with_values({"zmp.delta": 0.06})))
    _, dist = memory.nearest(tiny.with_values({"zmp.delta": 0.06}), shipped=None)
    assert dist == 0.0


def test_a_failed_warm_solve_is_solved_again_cold_and_the_better_kept(tiny, monkeypatch):
    """A warm solve that fails (here: one iteration allowed) falls back to a cold solve, which is kept;
    the stats say so."""
    first = solve(tiny.with_values({"zmp.delta": 0.04}))
    assert first.success
    original = solve_module._solve_nlpsol

    def one_warm_iteration(nlp, x0, options, progress, start):
        if start is not None:
            options = {**(options or {}), "ipopt.max_iter": 1}
        return original(nlp, x0, options, progress, start)

    monkeypatch.setattr(solve_module, "_solve_nlpsol", one_warm_iteration)
    nlp = tiny.with_values({"zmp.delta": 0.06})
    sol = solve(nlp)
    cold = original(nlp, None, None, None, None)
    assert sol.success and sol.nlp_objective == pytest.approx(cold.nlp_objective, rel=1e-9)
    assert "the warm solve failed (Maximum_Iterations_Exceeded); kept the cold solve" in sol.stats["memory_start"]


def test_a_re_solve_returns_the_stored_optimum(tiny):
    """The same values again (distance 0): IPOPT accepts the stored point at once (`RESOLVE_OPTIONS`),
    so solving an NLP twice gives the same manifold."""
    first = solve(tiny)
    again = solve(tiny)
    assert again.stats["memory_start"].startswith("stored solution ") and again.stats["memory_distance"] == 0.0
    assert again.success and again.iterations <= 1
    np.testing.assert_allclose(again.weights, first.weights, atol=1e-8)
    assert again.nlp_objective == pytest.approx(first.nlp_objective, rel=1e-10)


def test_a_stored_solution_is_replaced_only_by_a_better_one(tiny):
    sol = solve(_without_memory(tiny))
    lam_x, lam_g = sol.multipliers["lam_x"], sol.multipliers["lam_g"]
    path = memory.remember(tiny, sol.x, lam_x, lam_g, sol.nlp_objective)
    worse = tiny.x0
    assert memory.remember(tiny, worse, lam_x, lam_g, sol.nlp_objective + 1e-3) == path
    (entry,) = memory.entries(tiny, shipped=None)
    np.testing.assert_array_equal(entry.x, sol.x)  # the better one stayed
    assert memory.remember(tiny, worse, lam_x, lam_g, sol.nlp_objective - 1e-3) == path
    (entry,) = memory.entries(tiny, shipped=None)
    np.testing.assert_array_equal(entry.x, worse)


def test_a_long_session_holds_no_more_entries_than_the_store(tiny, monkeypatch):
    """Every entry ever loaded stayed in memory (a notebook sweep of 10^4 values: gigabytes); those the
    store dropped (beyond MAX_ENTRIES) or replaced are forgotten when it is listed again."""
    import os

    monkeypatch.setattr(memory, "MAX_ENTRIES", 3)
    lam_x, lam_g = np.zeros(tiny.x.numel()), np.zeros(tiny.g.numel())
    folder = memory.store_dir(tiny)
    for k in range(8):
        nlp = tiny.with_values({"zmp.delta": 0.04 + 0.001 * k})
        memory.remember(nlp, tiny.x0, lam_x, lam_g, 1.0 + k)
        memory.remember(nlp, tiny.x0, lam_x, lam_g, 0.5 + k)  # replaced by a better one
        memory.entries(nlp, shipped=None)
    loaded = [key for key in memory._LOADED if key[0].startswith(str(folder) + os.sep)]
    assert len(list(folder.glob("*.npz"))) == 3 and len(loaded) == 3, loaded

def test_memory_off_and_given_starts_leave_the_store_alone(tiny, problem):
    assert problem.solver.memory is True  # the default
    solve(_without_memory(tiny))
    solve(tiny, x0=tiny.x0)
    assert memory.entries(tiny, shipped=None) == []
    assert "memory_start" not in solve(tiny, x0=tiny.x0).stats


def test_damaged_and_foreign_entries_are_skipped(tiny):
    sol = solve(tiny)
    folder = memory.store_dir(tiny)
    (good,) = folder.glob("*.npz")
    (folder / "truncated.npz").write_bytes(good.read_bytes()[:100])
    (folder / "garbage.npz").write_bytes(b"not a zip file")
    other = stsopt.build(tiny.problem.with_overrides({"basis.n": 5}))
    memory.remember(other, other.x0, np.zeros(other.x.numel()), np.zeros(other.g.numel()), 0.0,
                    root=folder.parent)
    (foreign,) = memory.store_dir(other).glob("*.npz")
    (folder / "foreign.npz").write_bytes(foreign.read_bytes())  # another structure's sizes
    found = memory.entries(tiny, shipped=None)
    assert [e.source for e in found] == [good]
    again = solve(tiny)
    assert again.success and again.stats["memory_start"].startswith(f"stored solution {good.name}")
    assert again.nlp_objective == pytest.approx(sol.nlp_objective, rel=1e-6)


def _writer(nlp, root, seed: int, count: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(count):
        delta = float(rng.uniform(0.03, 0.07))
        other = nlp.with_values({"zmp.delta": delta})
        x = np.full(nlp.x.numel(), delta)
        memory.remember(other, x, np.zeros(nlp.x.numel()), np.zeros(nlp.g.numel()), delta, root=root)


def test_concurrent_writers_leave_only_whole_entries(tiny, tmp_path, monkeypatch):
    """Four processes add 30 entries each to one store capped at 50: every entry left loads whole, is
    consistent (x = its zmp.delta), the cap holds and no staging file is left."""
    monkeypatch.setattr(memory, "MAX_ENTRIES", 50)
    ctx = multiprocessing.get_context("fork")
    workers = [ctx.Process(target=_writer, args=(tiny, tmp_path, seed, 30)) for seed in range(4)]
    for w in workers:
        w.start()
    for w in workers:
        w.join(timeout=120)
        assert w.exitcode == 0
    folder = memory.store_dir(tiny, tmp_path)
    files = sorted(folder.glob("*.npz"))
    assert 0 < len(files) <= 50
    assert not list(folder.glob(".entry-*"))
    found = memory.entries(tiny, root=tmp_path, shipped=None)
    assert len(found) == len(files)
    for entry in found:
        assert np.all(entry.x == entry.objective)  # x and objective written together


def test_the_shipped_store_starts_the_bundled_problems():
    """The bundled robust problem at its own values starts from the shipped solution (distance 0) and
    ends at a cold solve's optimum, with at most a few iterations."""
    nlp = stsopt.build(stsopt.load_problem("talos_sts").with_overrides({"variant": "robust", "solver.compile": False,
                                                                         "solver.memory": True}))
    own = shipped_entry_at_own_values(nlp)
    warm = solve(nlp)
    cold = solve(_without_memory(nlp))
    assert warm.stats["memory_start"].startswith("shipped solution ") and warm.stats["memory_distance"] == 0.0
    assert warm.success and warm.nlp_objective == pytest.approx(cold.nlp_objective, rel=1e-6)
    assert own.objective == pytest.approx(cold.nlp_objective, rel=1e-6)
    assert warm.iterations < cold.iterations


def test_the_test_suite_has_a_store_of_its_own(tmp_path_factory):
    """Every test runs with `$STSOPT_CACHE` in pytest's temporary folders (conftest.py), so the solution
    memory the tests fill is never the user's store (and no test sees another test's solutions)."""
    import os
    from pathlib import Path

    root = memory.user_root()
    assert root == Path(os.environ["STSOPT_CACHE"]) / "memory"
    assert Path(tmp_path_factory.getbasetemp()) in root.parents


def test_memory_check_keeps_the_better_of_the_warm_and_a_cold_solve(problem):
    """`solver.memory_check`: near zmp.delta = 0.04 the robust problem has several local optima and either
    start may land in the worse one (docs/bench.md); with the check the result is never worse than a
    cold solve, and the stats say which was kept."""
    base = stsopt.build(problem.with_overrides({"variant": "robust", "solver.compile": False,
                                                "solver.memory": True, "solver.memory_check": True}))
    assert solve(base).success  # stored (and checked against a cold solve of its own values)
    nlp = base.with_values({"zmp.delta": 0.040})
    checked = solve(nlp)
    cold = solve(_without_memory(nlp))
    assert checked.success and cold.success
    assert "checked against a cold solve" in checked.stats["memory_start"], checked.stats
    assert checked.stats["memory_check"] in ("warm", "cold")
    assert checked.nlp_objective <= cold.nlp_objective * (1 + 1e-9)
    unchecked = solve(nlp.with_values({"solver.memory_check": False}))
    assert "checked" not in unchecked.stats["memory_start"]


def test_the_shipped_grid_holds_cold_optima_along_zmp_delta_and_f_max(tmp_path):
    """The shipped store holds the bundled robust problem at its own values and at every multiple of
    `ship_memory.GRID` (zmp.delta and force.f_max, one at a time), each entry at exactly the values of
    that NLP and at a cold solve's optimum (or a better one); a never-seen value between two grid values
    starts from the nearer."""
    from stsopt.solver import ship_memory

    problem = stsopt.load_problem("talos_sts").with_overrides({"variant": "robust", "solver.compile": False})
    nlp = stsopt.build(problem.with_overrides({"solver.memory": True}))
    shipped = shipped_entries(nlp)
    grid = ship_memory.grid_values(problem)
    assert grid[0] == {} and len(grid) == 1 + sum(len(f) for f in ship_memory.GRID.values())
    for name, own in (("zmp.delta", problem.zmp.delta), ("force.f_max", problem.force.f_max)):
        line = sorted([own] + [v[name] for v in grid if name in v])
        assert line[0] == pytest.approx(0.9 * own) and line[-1] == pytest.approx(1.1 * own)
        assert max(np.diff(line)) <= 0.025 * own * (1 + 1e-9), name
    by_values = {e.values.tobytes(): e for e in shipped}
    assert len(by_values) == len(shipped) == len(grid)
    for values in grid:
        target = nlp.with_values(values)
        entry = by_values.get(memory.value_vector(target).tobytes())
        assert entry is not None, values  # stored at exactly these values
        cold = solve(_without_memory(target))
        assert cold.success and entry.objective <= cold.nlp_objective * (1 + 1e-6), values
    pairs = (({"zmp.delta": 0.0512}, {"zmp.delta": 0.05125}), ({"force.f_max": 208.0}, {"force.f_max": 210.0}))
    for between, nearer in pairs:
        entry, dist = memory.nearest(nlp.with_values(between), root=tmp_path)  # the shipped store alone
        assert dist > 0.0 and entry.values.tobytes() == memory.value_vector(nlp.with_values(nearer)).tobytes()


@pytest.mark.parametrize("name, variant", [
    ("talos_sts", "functional"), ("talos_sts", "conditional"),  # robust: with the grid, above
    ("romeo_sts", "robust"), ("romeo_sts", "functional"), ("romeo_sts", "conditional"),
    ("talos_sts_2d", "functional"), ("talos_sts_2d", "conditional"),  # robust: tests/test_coarse_start.py
])
def test_no_shipped_entry_is_staler_than_a_solve_of_today(name, variant):
    """Each bundled problem's shipped entry at its own values is no worse than what a solve without the
    memory finds today. A store made before a change of the solve path goes stale: the 2-D robust entry of
    2026-12-18 predated the coarse start, sat 0.125 % above it, and took every 2-D memory solve there."""
    nlp = stsopt.build(stsopt.load_problem(name).with_overrides({"variant": variant, "solver.memory": False,
                                                                 "solver.compile": False}))
    own = shipped_entry_at_own_values(nlp)
    today = solve(nlp)
    assert today.success and own.objective <= today.nlp_objective * (1 + 1e-6)
