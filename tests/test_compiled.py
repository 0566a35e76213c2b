"""Compiled NLP functions: keyed by the NLP's structure, always checked against the uncompiled NLP.

Regression tests for two defects of the settings-keyed cache (facts.md, Dec 2026):
a pointwise table reused its first entry's library for every entry, and two
user cost terms with the same default name shared a library.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import stsopt
from stsopt.solver import compiled
from stsopt.solver.compiled import CompiledMismatchError

#: a small robust problem (compiles in a few seconds)
#: Cold solves (`solver.memory = false`): these tests compare compiled with uncompiled solves of one NLP
#: to 1e-6 rad, a check of the compiled functions; with the memory the second solve would start from the
#: first's stored optimum and end elsewhere on this degenerate optimum (up to 2.5e-5 rad, measured).
SMALL = {"variant": "robust", "basis.n": 4, "sampling.manifold_samples": 6, "sampling.constraint_samples": 11,
         "sampling.force_samples": 5, "solver.memory": False}


def _libraries(cache: Path) -> set[Path]:
    return set(cache.glob("stsopt_nlp_*.so"))


@pytest.fixture(scope="module")
def small(problem):
    return problem.with_overrides(SMALL)


def test_pointwise_table_compiled_equals_uncompiled(problem, compile_cache):
    """Defect 1: every table entry must be solved with its own force, not the first entry's."""
    p = problem.with_overrides({"variant": "pointwise", "sampling.manifold_samples": 5})
    _, plain = stsopt.solve_problem(p.with_overrides({"solver.compile": False}))
    _, comp = stsopt.solve_problem(p.with_overrides({"solver.compile": True}))
    assert plain.success and comp.success, (plain.status, comp.status)
    assert comp.stats["compiled_entries"] == 5  # all entries ran on the compiled library ...
    np.testing.assert_allclose(comp.weights, plain.weights, atol=1e-6)  # ... each with its own force
    assert comp.objective == pytest.approx(plain.objective, rel=1e-6)
    # the entries differ by a parameter only: one library serves them all
    columns = np.abs(np.diff(comp.weights, axis=1)).max()
    assert columns > 0.05, "the entries should differ (the force changes along the table)"


def test_user_terms_with_the_same_name_get_their_own_library(small, compile_cache):
    """Defect 2: two NLPs that differ only in an add_cost term with the default name."""
    p = small.with_overrides({"zmp.delta": 0.046})
    results = []
    for sign in (+1.0, -1.0):
        for policy in (False, True):
            nlp = stsopt.build(p.with_overrides({"solver.compile": policy}))
            knee = nlp.coordination.joint_names.index("leg_left_4_joint")
            nlp.add_cost(0.05 * ca.sumsqr(nlp.active_at(1.0)[knee] - sign * 0.3))  # default name
            results.append(stsopt.solve(nlp))
    plain_a, comp_a, plain_b, comp_b = results
    assert all(r.success for r in results), [r.status for r in results]
    np.testing.assert_allclose(comp_a.weights, plain_a.weights, atol=1e-6)
    np.testing.assert_allclose(comp_b.weights, plain_b.weights, atol=1e-6)
    assert comp_a.stats["library"] != comp_b.stats["library"]
    assert np.abs(comp_a.weights - comp_b.weights).max() > 1e-3


def test_a_value_change_reuses_the_library_and_matches_uncompiled(small, compile_cache):
    first = stsopt.solve(stsopt.build(small.with_overrides({"solver.compile": True, "zmp.delta": 0.0475})))
    before = _libraries(compile_cache)
    changed = small.with_overrides({"solver.compile": True, "zmp.delta": 0.0437, "force.f_max": 180.0,
                                    "cost.regularization": 3e-4, "hands.radius": 0.09})
    again = stsopt.solve(stsopt.build(changed))
    assert first.stats["compiled"] and again.stats["compiled"]
    assert again.stats["library"] == first.stats["library"]
    assert not again.stats["compiled_now"] and again.stats["compile_time"] == 0.0
    assert _libraries(compile_cache) == before  # no second compile
    plain = stsopt.solve(stsopt.build(changed.with_overrides({"solver.compile": False})))
    assert plain.success and again.success
    np.testing.assert_allclose(again.weights, plain.weights, atol=1e-6)
    assert again.objective == pytest.approx(plain.objective, rel=1e-6)
    assert abs(again.objective - first.objective) > 1e-4  # the values did change the optimum


def test_a_foreign_library_is_refused_loudly(small, compile_cache):
    """A library that is not this NLP's, even with a forged seal for its name, must not report success
    (the post-check behind the seal; a plain copy is caught by the seal: test_cache_safety.py)."""
    good = stsopt.build(small.with_overrides({"solver.compile": True}))
    stsopt.solve(good)  # makes sure its library exists
    other = stsopt.build(small.with_overrides({"solver.compile": True, "variant": "functional"}))
    target = compiled.library_path(compiled.nlp_hash(other))
    source = compiled.library_path(compiled.nlp_hash(good))
    assert source.exists() and source != target
    backup = target.with_suffix(".bak")
    if target.exists():
        target.rename(backup)
    try:
        data = source.read_bytes()
        target.write_bytes(data[:data.rfind(compiled.SEAL)])
        compiled.seal_library(target)  # forged: sealed for the target's name
        with pytest.raises(CompiledMismatchError, match="disagrees"):
            stsopt.solve(other)
    finally:
        target.unlink(missing_ok=True)
        if backup.exists():
            backup.rename(target)


def test_structure_hash_is_stable_across_processes(small):
    nlp = stsopt.build(small)
    code = ("import stsopt; from stsopt.solver import compiled; import sys\n"
            f"p = stsopt.load_problem({str(small_path())!r}).with_overrides({SMALL!r})\n"
            "print(compiled.nlp_hash(stsopt.build(p)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == compiled.nlp_hash(nlp)
    # values do not enter the hash; structure does
    assert compiled.nlp_hash(stsopt.build(small.with_overrides({"zmp.delta": 0.03}))) == compiled.nlp_hash(nlp)
    assert compiled.nlp_hash(stsopt.build(small.with_overrides({"basis.n": 5}))) != compiled.nlp_hash(nlp)


def small_path() -> Path:
    return Path(__file__).resolve().parent.parent / "problems" / "talos_sts.toml"


def test_auto_solves_now_and_compiles_in_the_background(small, compile_cache, monkeypatch):
    p = small.with_overrides({"sampling.force_samples": 7, "solver.compile": "auto"})  # a structure of its own
    nlp = stsopt.build(p)
    library = compiled.library_path(compiled.nlp_hash(nlp))
    assert not library.exists()
    monkeypatch.setenv("STSOPT_BACKGROUND_COMPILE", "1")
    lines = []
    first = stsopt.solve(nlp, progress=lines.append)
    assert first.success and not first.stats["compiled"]
    assert first.stats["background_compile"] == str(library)
    assert any("background" in line for line in lines)
    deadline = time.monotonic() + 240
    while not library.exists() and time.monotonic() < deadline:
        time.sleep(0.5)
    assert library.exists(), (library.with_suffix(".log").read_text() if library.with_suffix(".log").exists() else "")
    second = stsopt.solve(stsopt.build(p.with_overrides({"zmp.delta": 0.045})))
    assert second.stats["compiled"] and second.stats["library"] == str(library)
    plain = stsopt.solve(stsopt.build(p.with_overrides({"zmp.delta": 0.045, "solver.compile": False})))
    np.testing.assert_allclose(second.weights, plain.weights, atol=1e-6)


def test_an_unwritable_cache_falls_back_with_one_line(small, tmp_path, monkeypatch):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("STSOPT_CACHE", str(blocker / "cache"))
    lines = []
    sol = stsopt.solve(stsopt.build(small.with_overrides({"solver.compile": True, "basis.n": 5})),
                       progress=lines.append)
    assert sol.success and not sol.stats["compiled"]
    assert len(lines) == 1 and "solving without compiled functions" in lines[0], lines
    auto = stsopt.solve(stsopt.build(small.with_overrides({"solver.compile": "auto", "basis.n": 5})))
    assert auto.success and "cannot create" in auto.stats["compile_fallback"]


def test_compile_policy_is_validated(small):
    with pytest.raises(stsopt.ProblemError, match="solver.compile"):
        small.with_overrides({"solver.compile": "sometimes"})
    with pytest.raises(stsopt.ProblemError, match="solver.compile"):
        small.with_overrides({"solver.compile": 1})


def test_compile_time_is_bounded(small, tmp_path, monkeypatch):
    """A compiler that hangs is stopped after $STSOPT_COMPILE_TIMEOUT seconds, and its temporary files
    (gcc's cc*.s in $TMPDIR) go with the build's staging folder: they were left in /tmp."""
    fake = tmp_path / "slowcc"
    fake.write_text('#!/bin/sh\n: > "${TMPDIR:-/tmp}/ccstsopt$$.s"\nsleep 30\n')
    fake.chmod(0o755)
    temp = tmp_path / "tmp"
    temp.mkdir()
    monkeypatch.setenv("TMPDIR", str(temp))
    monkeypatch.setenv("CC", str(fake))
    monkeypatch.setenv("STSOPT_COMPILE_TIMEOUT", "1")
    monkeypatch.setenv("STSOPT_CACHE", str(tmp_path / "cache"))
    nlp = stsopt.build(small.with_overrides({"basis.n": 3}))
    with pytest.raises(stsopt.StsoptError, match="longer than 1 s"):
        compiled.compile_nlp(nlp)
    assert not list((tmp_path / "cache").glob("*.so"))
    assert list(temp.iterdir()) == []
    assert [p.name for p in (tmp_path / "cache").iterdir() if p.name.startswith(".build-")] == []


def test_one_background_compile_at_a_time(small, tmp_path, monkeypatch):
    """A running background compile (its lock file is fresh) holds back the next one."""
    monkeypatch.setenv("STSOPT_BACKGROUND_COMPILE", "1")
    monkeypatch.setenv("STSOPT_CACHE", str(tmp_path))
    nlp = stsopt.build(small.with_overrides({"basis.n": 3}))  # first: an unlocked lock file is fresh for 10 s only
    (tmp_path / "stsopt_nlp_0123456789abcdef01234567.building").write_text("another NLP")
    assert compiled.background_compile(nlp) is None
    assert not list(tmp_path.glob("*.log"))  # nothing was started


def test_an_unloadable_cached_library_is_discarded_not_blamed_on_options(small, compile_cache):
    """A truncated (or foreign-machine) .so in the cache: the solve goes on uncompiled and the entry is removed."""
    nlp = stsopt.build(small.with_overrides({"solver.compile": "auto", "sampling.force_samples": 6}))
    library = compiled.library_path(compiled.nlp_hash(nlp))
    library.write_bytes(b"\x7fELF truncated")
    sol = stsopt.solve(nlp)
    assert sol.success and not sol.stats["compiled"]
    assert not library.exists()


def test_a_stale_lock_of_a_dead_compile_does_not_block(small, tmp_path, monkeypatch):
    import os
    import signal

    monkeypatch.setenv("STSOPT_BACKGROUND_COMPILE", "1")
    monkeypatch.setenv("STSOPT_CACHE", str(tmp_path))
    stale = tmp_path / "stsopt_nlp_0123456789abcdef01234567.building"
    stale.write_text("a compile that died")  # nobody holds its lock
    os.utime(stale, (time.time() - 3600, time.time() - 3600))
    proc = compiled.background_compile(stsopt.build(small.with_overrides({"basis.n": 3})))
    try:
        assert proc is not None and not stale.exists()
    finally:
        if proc is not None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_a_study_of_solver_options_keeps_a_bounded_number_of_solvers(small):
    """One IPOPT solver per options dict was kept for the NLP's life (shared by every with_values copy)."""
    nlp = stsopt.build(small.with_overrides({"basis.n": 3, "solver.memory": False}))
    first, _, _ = compiled.make_nlpsol(nlp, "ipopt", {"ipopt.tol": 1e-8}, compiled=False)
    assert compiled.make_nlpsol(nlp, "ipopt", {"ipopt.tol": 1e-8}, compiled=False)[0] is first  # reused
    for k in range(compiled.NLPSOL_KEPT + 3):
        compiled.make_nlpsol(nlp.with_values({"zmp.delta": 0.05}), "ipopt", {"ipopt.tol": 1e-7 * (k + 1)},
                             compiled=False)
    assert len(nlp.derived()["nlpsol"]) == compiled.NLPSOL_KEPT
    assert compiled.make_nlpsol(nlp, "ipopt", {"ipopt.tol": 1e-8}, compiled=False)[0] is not first
