"""Learned coordination (issue 14, `joints.synergies = r`): C = P B is mirror-symmetric with unit-norm
columns, the learned solve verifies densely, the artifact keeps C through save/load, export and the
simulation, the NLP's derivatives match finite differences, and bad values are refused by name.

Small problems only (like `SMALL_FUNCTIONAL` in conftest): the file runs in about 20 s.
"""

from __future__ import annotations

import shutil
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

import stsopt
from stsopt.cli import main as cli_main
from stsopt.errors import ProblemError
from stsopt.nlp import synergies

from conftest import DEFAULT_PROBLEM, SMALL_FUNCTIONAL

#: the small problem with the paper's robust cost (solves in well under a second per start)
SMALL_ROBUST = {**SMALL_FUNCTIONAL, "variant": "robust"}


@pytest.fixture(scope="module")
def base():
    return stsopt.load_problem(DEFAULT_PROBLEM).with_overrides(SMALL_ROBUST)


@pytest.fixture(scope="module")
def learned(base):
    """(nlp, solution, manifold) of two learned synergies from three starts."""
    problem = base.with_overrides({"joints.synergies": 2, "joints.synergy_starts": 3, "joints.synergy_seed": 7})
    nlp, solution = stsopt.solve_problem(problem)
    return nlp, solution, stsopt.Manifold.from_solution(nlp, solution)


def test_learned_c_is_mirror_symmetric_with_unit_norm_columns(learned, coordination):
    nlp, solution, manifold = learned
    assert solution.success, solution.status
    c = manifold.coordination
    assert c.shape == (14, 2) and manifold.payload["coordinates"] == ["synergy_1", "synergy_2"]
    assert manifold.joint_names == coordination.joint_names
    p = coordination.matrix  # the fixed pairs: rows (left, right) of column i, entries 1 and the mirror sign
    for col in range(p.shape[1]):
        left, right = np.flatnonzero(p[:, col])
        sign = p[right, col] / p[left, col]
        assert abs(sign) == 1.0
        np.testing.assert_allclose(c[right], sign * c[left], rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(c, axis=0), 1.0, rtol=0, atol=1e-8)
    # in the span of P, and not one of the fixed pairs' columns
    b = np.linalg.lstsq(p, c, rcond=None)[0]
    np.testing.assert_allclose(p @ b, c, atol=1e-12)
    assert np.count_nonzero(np.abs(c) > 1e-6) > 4


def test_learned_solve_verifies_densely_and_reports_its_starts(learned):
    _, solution, manifold = learned
    report = stsopt.verify(manifold)
    assert report.passed, report.lines()
    starts = solution.stats["starts"]
    assert [s["start"] for s in starts] == ["fixed pairs", "random 1", "random 2"]
    best = solution.stats["best_start"]
    assert starts[best]["success"]
    assert starts[best]["nlp_objective"] == min(s["nlp_objective"] for s in starts if s["success"])
    assert solution.objective == pytest.approx(starts[best]["objective"], rel=1e-9)  # canonical form: same q(s)
    assert solution.solve_time >= sum(s["solve_time"] for s in starts)


def test_seeded_starts_are_reproducible(base):
    problem = base.with_overrides({"joints.synergies": 2, "joints.synergy_seed": 3})
    a, b = stsopt.build(problem), stsopt.build(problem)
    np.testing.assert_array_equal(a.x0, b.x0)
    other = stsopt.build(problem.with_overrides({"joints.synergy_seed": 4}))
    assert not np.allclose(a.x0[a.variable_slice("synergies")], other.x0[other.variable_slice("synergies")])


def test_artifact_round_trip_keeps_c(learned, tmp_path):
    _, _, manifold = learned
    path = manifold.save(tmp_path / "learned.json")
    again = stsopt.load_manifold(path)
    np.testing.assert_array_equal(again.coordination, manifold.coordination)
    np.testing.assert_array_equal(again.weights, manifold.weights)
    assert again.payload["problem"]["joints"]["synergies"] == 2
    s = np.linspace(0.0, 1.0, 11)
    np.testing.assert_array_equal(again.active(s), manifold.active(s))


def test_gradient_and_jacobian_match_finite_differences(base, rng):
    nlp = stsopt.build(base.with_overrides({"joints.synergies": 3}))
    k_b = nlp.variable_slice("synergies")
    assert nlp.synergy is not None and "unit_norm" in nlp.rows and "joint_limit" in nlp.rows
    x = nlp.x0 + 0.05 * rng.standard_normal(nlp.x.numel())
    grad = ca.Function("grad", [nlp.x, nlp.p], [ca.gradient(nlp.f, nlp.x), ca.jacobian(nlp.g, nlp.x)])
    g_f, jac = (np.array(v) for v in grad(x, nlp.p_value))
    h = 1e-6
    for _ in range(3):  # directional derivatives, one direction touching only B
        for d in (rng.standard_normal(nlp.x.numel()), np.zeros(nlp.x.numel())):
            if not d.any():
                d[k_b] = rng.standard_normal(k_b.stop - k_b.start)
            (f1, g1), (f0, g0) = nlp.evaluate(x + h * d), nlp.evaluate(x - h * d)
            assert (f1 - f0) / (2 * h) == pytest.approx(float(g_f.ravel() @ d), rel=1e-6, abs=1e-9)
            np.testing.assert_allclose((g1 - g0) / (2 * h), jac @ d, rtol=1e-5, atol=1e-7)


def test_conditional_lifted_part_follows_b(base, rng):
    """The conditional cost's lifted variables (q', x_com at the cost samples) depend on C = P B:
    `complete` fills them from W and the B in the tail, so the lift rows hold for any B."""
    problem = base.with_overrides({"variant": "conditional", "conditional.manifold_samples": 11,
                                   "conditional.force_samples": 11, "joints.synergies": 3})
    nlp = stsopt.build(problem)
    k_b = nlp.variable_slice("synergies")
    x = nlp.x0.copy()
    x[k_b] = synergies.random_start(nlp.synergy.pairs, 3, rng).ravel(order="F")
    x = nlp.complete(nlp.weights(x) + 0.01 * rng.standard_normal(nlp.shape), user=x)
    _, g = nlp.evaluate(x)
    for name in ("lift", "lift_velocity", "lift_com"):
        np.testing.assert_allclose(g[nlp.rows[name]], 0.0, atol=1e-12, err_msg=name)
    _, g0 = nlp.evaluate(nlp.x0)
    np.testing.assert_allclose(g0[nlp.rows["lift_com"]], 0.0, atol=1e-12)


def test_unit_norm_rows_and_limits_on_c_w(base):
    nlp = stsopt.build(base.with_overrides({"joints.synergies": 3}))
    x = nlp.x0.copy()
    syn = nlp.synergy
    _, g = nlp.evaluate(x)
    np.testing.assert_allclose(g[nlp.rows["unit_norm"]], 0.0, atol=1e-12)  # the start is normalized
    x[nlp.variable_slice("synergies")] *= 2.0  # ||C e_k||^2 = 4
    _, g = nlp.evaluate(x)
    np.testing.assert_allclose(g[nlp.rows["unit_norm"]], 3.0, atol=1e-12)
    n = nlp.basis.n
    assert nlp.rows["joint_limit"].stop - nlp.rows["joint_limit"].start == 14 * n
    assert np.isinf(nlp.lbx[: syn.rank * n]).all()  # W is free: the limits are rows on C W
    np.testing.assert_array_equal(nlp.lbx[nlp.variable_slice("synergies")], -1.0)


def test_seven_learned_synergies_reach_the_fixed_pairs_optimum(base):
    """r = 7 spans the fixed pairs' space: the same regularized problem, so the same optimum."""
    fixed_nlp, fixed = stsopt.solve_problem(base)
    nlp, learned = stsopt.solve_problem(base.with_overrides({"joints.synergies": 7, "joints.synergy_starts": 2}))
    assert fixed.success and learned.success
    assert learned.nlp_objective == pytest.approx(fixed.nlp_objective, rel=1e-6)
    for start in learned.stats["starts"]:  # the random start too
        assert start["success"] and start["objective"] == pytest.approx(fixed.objective, rel=1e-3)


def test_structure_key_and_with_values(base):
    nlp = stsopt.build(base.with_overrides({"joints.synergies": 2}))
    assert nlp.structure["joints"]["synergies"] == 2
    assert "synergy_starts" not in nlp.structure["joints"]
    same = nlp.with_values({"zmp.delta": 0.04, "joints.synergy_starts": 5})
    assert same.x.numel() == nlp.x.numel() and same.synergy is nlp.synergy
    reseeded = nlp.with_values({"joints.synergy_seed": 5})  # the same symbols, the new seed's start B
    assert reseeded.synergy.b is nlp.synergy.b
    assert np.abs(reseeded.synergy.b0 - nlp.synergy.b0).max() > 0.1
    np.testing.assert_array_equal(reseeded.x0[reseeded.variable_slice("synergies")],
                                  stsopt.build(base.with_overrides({"joints.synergies": 2, "joints.synergy_seed": 5})).x0[
                                      nlp.variable_slice("synergies")])
    with pytest.raises(ProblemError, match="joints.synergies"):
        nlp.with_values({"joints.synergies": 3})
    fixed = stsopt.build(base)
    assert fixed.synergy is None and fixed.structure != nlp.structure


@pytest.mark.parametrize("value, expected", [
    (-1, r"joints.synergies = -1: expected 0 \(off: the fixed pairs\) or an integer in \[1, 7\]"),
    (8, r"joints.synergies = 8: expected 0 .* in \[1, 7\]"),
    (2.5, r"joints.synergies = 2.5: expected an integer"),
    (True, r"joints.synergies = True: expected an integer"),
    ("3", r"joints.synergies = '3': expected an integer"),
])
def test_bad_synergies_values_are_refused_by_name(base, value, expected):
    with pytest.raises(ProblemError, match=expected):
        base.with_overrides({"joints.synergies": value})


def test_other_bad_synergy_settings(base):
    with pytest.raises(ProblemError, match=r"joints.synergy_starts = 0: expected an integer in \[1, 100\]"):
        base.with_overrides({"joints.synergy_starts": 0})
    with pytest.raises(ProblemError, match=r"joints.synergy_seed = -2"):
        base.with_overrides({"joints.synergy_seed": -2})
    with pytest.raises(ProblemError, match=r"joints.synergies = 3: expected 0 with variant = 'pointwise'"):
        base.with_overrides({"joints.synergies": 3, "variant": "pointwise"})


def test_cli_solve_with_set_stores_the_learned_c(tmp_path, capsys):
    out = tmp_path / "syn.json"
    args = ["solve", "--variant", "robust", "--no-compile", "--out", str(out), "--samples", "201"]
    for key, value in {**SMALL_ROBUST, "joints.synergies": 2, "joints.synergy_starts": 1}.items():
        if key not in ("variant", "solver.compile"):
            args += ["--set", f"{key}={value}"]
    assert cli_main(args) == 0, capsys.readouterr().err
    manifold = stsopt.load_manifold(out)
    assert manifold.coordination.shape == (14, 2) and manifold.payload["coordinates"] == ["synergy_1", "synergy_2"]
    assert len(manifold.solver["stats"]["starts"]) == 1


def test_cli_bad_value_exits_2(tmp_path, capsys):
    code = cli_main(["solve", "--set", "joints.synergies=9", "--out", str(tmp_path / "m.json")])
    assert code == 2
    assert "joints.synergies = 9" in capsys.readouterr().err


def test_helpers_keep_the_product():
    rng = np.random.default_rng(1)
    p = np.kron(np.eye(3), np.array([[1.0], [-1.0]]))
    b, w = rng.standard_normal((3, 2)), rng.standard_normal((2, 5))
    b2, w2 = synergies.canonical(p, b, w)
    np.testing.assert_allclose(p @ b2 @ w2, p @ b @ w, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(p @ b2, axis=0), 1.0, atol=1e-15)
    assert np.linalg.norm(w2[0]) >= np.linalg.norm(w2[1])
    v = rng.standard_normal((3, 5))
    b3, w3 = synergies.truncation_start(p, v, 3)  # full rank: exact
    np.testing.assert_allclose(b3 @ w3, v, atol=1e-12)


def test_export_and_simulation_take_the_learned_c_unchanged(learned, tmp_path):
    """`stsopt export` of a learned artifact: its active_of_s equals Manifold.active; the compiled
    posture drives a short MuJoCo rollout the same as the Python manifold."""
    if shutil.which("gcc") is None and shutil.which("cc") is None:
        pytest.skip("no C compiler on PATH")
    from stsopt.export import load_exported
    from stsopt.sim import SimSettings, exported_posture, rollout, sim_model_for

    _, _, manifold = learned
    artifact = manifold.save(tmp_path / "learned.json")
    assert cli_main(["export", str(artifact), "--out", str(tmp_path / "c")]) == 0
    lib = load_exported(tmp_path / "c")
    s = np.linspace(0.0, 1.0, 201)
    np.testing.assert_allclose(lib.active_of_s(s), manifold.active(s), rtol=0, atol=1e-12)
    np.testing.assert_allclose(lib.q_of_s(s), manifold.configuration(s), rtol=0, atol=1e-10)

    settings = replace(SimSettings(), settle=0.3)
    sim = sim_model_for(manifold, settings)
    posture = exported_posture(tmp_path / "c", manifold)
    compiled = rollout(manifold, 100.0, 0.8, settings, posture=posture, sim=sim)
    python = rollout(manifold, 100.0, 0.8, settings, sim=sim)
    np.testing.assert_allclose(compiled.series["q_cmd"], python.series["q_cmd"], atol=1e-12)
    assert compiled.success == python.success
