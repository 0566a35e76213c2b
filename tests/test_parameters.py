"""A problem's numbers as NLP parameters: with_values equals a fresh build; sweeps; fast dense checks."""

from __future__ import annotations

import csv

import numpy as np
import pytest

import stsopt
from stsopt.report.sweep import sweep
from stsopt.analysis.evaluate import evaluate_dense, evaluate_dense_casadi

SMALL = {"variant": "robust", "basis.n": 4, "sampling.manifold_samples": 6, "sampling.constraint_samples": 11,
         "sampling.force_samples": 5, "solver.compile": False}

VALUE_CHANGES = [
    {"zmp.delta": 0.037},
    {"zmp.center": 0.004},
    {"force.f_max": 163.0},
    {"cost.force_weights": [1.0, 2.0, 0.5, 0.0, 3.0]},
    {"cost.regularization": 3e-3},
    {"hands.radius": 0.07},
    {"limits.margin": 0.05},
]


@pytest.fixture(scope="module")
def small(problem):
    return problem.with_overrides(SMALL)


def _random_x(nlp, rng):
    return nlp.x0 + 0.05 * rng.standard_normal(nlp.x0.shape)


def _assert_same_nlp(moved, fresh, rng, draws: int) -> None:
    """`moved` (made by with_values) is the NLP `fresh` (a new build): the same structure, problem,
    parameters, bounds, initial guess, coordination, and f, g and cost at `draws` random points."""
    assert moved.structure == fresh.structure and moved.problem == fresh.problem
    for name in ("lbx", "ubx", "lbg", "ubg", "x0", "x_default", "p_value", "force_samples", "force_weights"):
        np.testing.assert_allclose(getattr(moved, name), getattr(fresh, name), rtol=0, atol=1e-15, err_msg=name)
    np.testing.assert_allclose(moved.coordination.matrix, fresh.coordination.matrix, rtol=0, atol=1e-15)
    for _ in range(draws):
        x = _random_x(fresh, rng)
        f_m, g_m = moved.evaluate(x)
        f_f, g_f = fresh.evaluate(x)
        assert f_m == pytest.approx(f_f, rel=1e-12, abs=1e-15)
        np.testing.assert_allclose(g_m, g_f, rtol=1e-12, atol=1e-15)
        assert moved.cost(x) == pytest.approx(fresh.cost(x), rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("base, change", [
    ({}, c) for c in VALUE_CHANGES] + [
    ({"variant": "functional"}, {"zmp.center": -0.01, "force.f_max": 150.0}),
    ({"cost.smoothing": 0.002}, {"cost.smoothing": 0.0007}),
    ({"zmp.model": "full", "force.vertical_ratio": -0.2}, {"force.vertical_ratio": 0.25, "force.f_max": 180.0}),
    ({"cost.integration": "exact"}, {"force.f_max": 170.0, "zmp.delta": 0.04}),
    ({"limits.mode": "samples"}, {"limits.margin": 0.02}),
])
def test_with_values_equals_a_fresh_build(small, base, change, rng):
    """Same f, g, bounds and initial guess as building the changed problem from scratch."""
    p0 = small.with_overrides(base)
    _assert_same_nlp(stsopt.build(p0).with_values(change), stsopt.build(p0.with_overrides(change)), rng, draws=3)


#: One case per entry of the value registry (`stsopt.nlp.parameters.VALUE_FIELDS`): the base
#: settings under which the field has an effect, and a new value for it.
CONDITIONAL = {"variant": "conditional", "conditional.manifold_samples": 7, "conditional.force_samples": 6}
PROFILES = {**CONDITIONAL, "conditional.force_model": "profiles"}
SURFACE = {"force.vertical": [-60.0, 60.0], "zmp.model": "full", "basis.n_vertical": 2,
           "sampling.vertical_samples": 2, "sampling.vertical_constraint_samples": 3,
           "sampling.vertical_force_samples": 2}
SYNERGIES = {"joints.synergies": 2}
REGISTRY_CASES = {
    "name": ({}, "renamed"),
    "zmp.center": ({}, 0.004),
    "zmp.delta": ({}, 0.037),
    "zmp.foot_edges": ({"zmp.release_margin": 0.01}, [-0.12, 0.09]),
    "zmp.foot_width": ({}, 0.11),
    "sim.gains": ({}, {"leg": [3000.0, 80.0]}),
    "zmp.release_margin": ({"zmp.release_margin": 0.01}, 0.02),
    "force.f_max": ({}, 163.0),
    "force.vertical_ratio": ({"zmp.model": "full"}, 0.2),
    "force.vertical": (SURFACE, [-40.0, 80.0]),
    "cost.force_weights": ({}, [1.0, 2.0, 0.5, 0.0, 3.0]),
    "cost.regularization": ({}, 3e-3),
    "cost.smoothing": ({"cost.smoothing": 0.002}, 0.0007),
    "hands.radius": ({}, 0.07),
    "limits.margin": ({}, 0.05),
    "conditional.force_sigma": (CONDITIONAL, 35.0),
    "conditional.com_velocity": (CONDITIONAL, 0.5),
    "conditional.com_acceleration": (CONDITIONAL, 0.05),
    "conditional.joint_velocity": (CONDITIONAL, 0.01),
    "conditional.latency": (PROFILES, 0.12),
    "conditional.profile_peaks": (PROFILES, [120.0, 180.0]),
    "conditional.profile_rise_times": (PROFILES, [1.5, 3.0]),
    "joints.highlight": ({}, "leg_left_4_joint"),
    "joints.synergy_seed": (SYNERGIES, 5),
    "joints.synergy_starts": (SYNERGIES, 2),
    "solver.name": ({}, "sqpmethod"),
    "solver.options": ({}, {"ipopt.max_iter": 77}),
    "solver.tolerance": ({}, 1e-5),
    "solver.compile": ({}, True),
    "solver.coarse_start": ({}, False),
    "solver.memory": ({}, False),
    "solver.memory_check": ({}, True),
}


def test_every_registry_entry_has_a_case():
    from stsopt.nlp.parameters import VALUE_FIELDS

    assert set(REGISTRY_CASES) == set(VALUE_FIELDS)


@pytest.mark.parametrize("field", sorted(REGISTRY_CASES))
def test_each_registry_value_through_with_values_equals_a_fresh_build(small, field, rng):
    """`with_values({field: new})` gives the NLP a fresh build of the changed problem gives: same
    parameters, bounds, initial guess (for learned synergies: the start B of the new seed), f and g."""
    base, value = REGISTRY_CASES[field]
    p0 = small.with_overrides(base)
    built = stsopt.build(p0)
    fresh = stsopt.build(p0.with_overrides({field: value}))
    _assert_same_nlp(built.with_values({field: value}), fresh, rng, draws=2)
    changed = [k for k in ("p_value", "lbx", "ubx", "lbg", "ubg", "x0")
               if not np.array_equal(getattr(built, k), getattr(fresh, k))]
    from stsopt.nlp.parameters import VALUE_SETTINGS

    if set(VALUE_SETTINGS[field]) & {"parameter", "bound"} - {"solve"} and field != "name":
        assert changed, f"{field} should change the parameters or bounds of this case"


def test_values_are_parameters_not_constants(small):
    """The NLP function's serialization (the compile-cache key) does not see the values."""
    a = stsopt.build(small).function().serialize()
    for change in VALUE_CHANGES:
        assert stsopt.build(small.with_overrides(change)).function().serialize() == a, change


def test_with_values_refuses_a_change_of_structure(small):
    nlp = stsopt.build(small)
    with pytest.raises(stsopt.ProblemError, match="basis.n"):
        nlp.with_values({"basis.n": 5})
    with pytest.raises(stsopt.ProblemError, match="cost.smoothed"):
        nlp.with_values({"cost.smoothing": 0.001})  # 0 -> softplus changes the formula


def test_pointwise_entries_share_one_structure(problem):
    from stsopt.nlp.builder import build
    from stsopt.solver.solve import table_entry

    p = problem.with_overrides({"variant": "pointwise", "sampling.manifold_samples": 5})
    single = build(p, samples=np.array([0.0]))
    other = build(p, samples=np.array([0.75]))
    moved = table_entry(single, 0.75)
    assert single.function().serialize() == other.function().serialize()
    np.testing.assert_array_equal(moved.p_value, other.p_value)
    assert moved.labels == other.labels
    x = moved.x0 + 0.01
    assert moved.evaluate(x)[0] == pytest.approx(other.evaluate(x)[0], rel=1e-12)


def test_dense_casadi_evaluation_matches_numeric_pinocchio(robust_solved, rng):
    _, _, manifold = robust_solved
    s = np.sort(np.concatenate([[0.0, 1.0], rng.uniform(0, 1, 60)]))
    a = evaluate_dense(manifold, s)
    b = evaluate_dense_casadi(manifold, s)
    for key in ("com", "hands", "soles", "active"):
        np.testing.assert_allclose(b[key], a[key], rtol=0, atol=1e-10, err_msg=key)
    r_pin = stsopt.verify(manifold, samples=401)
    r_cas = stsopt.verify(manifold, samples=401, method="casadi")
    assert r_pin.passed == r_cas.passed
    assert r_cas.zmp_excess == pytest.approx(r_pin.zmp_excess, abs=1e-10)
    assert r_cas.hand_excess == pytest.approx(r_pin.hand_excess, abs=1e-10)


def test_sweep_grid_matches_independent_solves(small, tmp_path):
    # cold solves only: this compares one NLP moved by with_values with fresh builds to 1e-9, which the
    # solution memory would blur (each solve would start from whatever the earlier ones stored)
    small = small.with_overrides({"solver.memory": False})
    grid = {"zmp.delta": np.array([0.04, 0.05]), "force.f_max": [160.0, 200.0, 240.0]}
    lines = []
    cold = sweep(small, grid, verify_samples=201, progress=lines.append, warm_start=False)
    assert cold.builds == 1 and len(cold.points) == 6
    assert len([line for line in lines if line.startswith("sweep ")]) == 6
    warm = sweep(small, grid, verify_samples=201)
    for point, warm_point in zip(cold.points, warm.points):
        own = stsopt.solve(stsopt.build(small.with_overrides(point.values)))
        assert point.solution.success and warm_point.solution.success and own.success
        assert point.verified and warm_point.verified
        # one NLP moved through the grid by with_values: the same solve as a fresh build
        np.testing.assert_allclose(point.solution.weights, own.weights, atol=1e-9, err_msg=str(point.values))
        # the robust optimum is degenerate (docs/method.md): a warm start may end in a neighbouring
        # local optimum of the regularized NLP (measured: at most 0.08% apart on this grid)
        assert warm_point.solution.nlp_objective == pytest.approx(own.nlp_objective, rel=5e-3), point.values
    obj = cold.grid("objective")
    assert obj.shape == (2, 3)
    assert np.all(obj[0] >= obj[1] - 1e-9)  # a narrower band never costs less
    assert np.all(np.diff(obj, axis=1) >= -1e-9)  # nor does a larger force range
    path = cold.write_csv(tmp_path / "sweep.csv")
    rows = list(csv.DictReader(path.open()))
    assert len(rows) == 6 and {"zmp.delta", "force.f_max", "objective", "mean_tolerated_force"} <= set(rows[0])
    png = cold.plot(tmp_path / "sweep.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_sweep_refuses_bad_grids_before_solving(small):
    with pytest.raises(stsopt.ProblemError, match="repeated"):
        sweep(small, {"zmp.delta": [0.04, 0.04]})
    with pytest.raises(stsopt.ProblemError, match="empty"):
        sweep(small, {"zmp.delta": []})
    with pytest.raises(stsopt.ProblemError, match="zmp.delta"):
        sweep(small, {"zmp.delta": [0.04, -1.0]})


def test_sweep_over_a_structural_and_a_value_setting(small):
    """The serpentine walk returns to an earlier structure: no warm start across structures."""
    result = sweep(small, {"zmp.delta": [0.04, 0.05], "limits.mode": ["control_points", "samples"]},
                   verify_samples=101)
    assert result.builds == 2 and all(p.solution.success for p in result.points)


def test_the_method_page_lists_every_registry_field():
    """docs/method.md's table of values names every field of the registry."""
    from pathlib import Path

    from stsopt.nlp.parameters import VALUE_FIELDS

    text = (Path(__file__).resolve().parent.parent / "docs" / "method.md").read_text()
    table = text[text.index("### A problem's numbers are parameters"):text.index("### Compiled NLP functions")]
    missing = [f for f in VALUE_FIELDS if f"`{f}`" not in table]
    assert not missing, f"docs/method.md does not list {missing}"
