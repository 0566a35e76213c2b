"""The 2-D manifold q(s_h, s_v) over horizontal and vertical hand force (issue 14).

Independent checks: the tensor-product basis against finite differences and its
own 1-D factors; paper eq. 1 against a 3-D static wrench balance of numeric
Pinocchio positions; the solved 2-D manifold against numeric Pinocchio on a
dense 201 x 41 grid (`verify`).
"""

from __future__ import annotations

import numpy as np
import pytest

import stsopt
from stsopt.errors import ProblemError
from stsopt.manifold.basis import Basis, TensorBasis, basis_from_dict, grid_points
from stsopt.manifold.manifold import InputError, load_manifold
from stsopt.model.zmp import GRAVITY, zmp_full

SURFACE = "talos_sts_2d"


@pytest.fixture(scope="module")
def tensor():
    return TensorBasis(Basis("bernstein", 6), Basis("bernstein", 3))


def test_tensor_basis_is_a_partition_of_unity(tensor, rng):
    pts = rng.uniform(0.0, 1.0, (500, 2))
    phi = tensor(pts)
    assert phi.shape == (500, 18)
    assert np.all(phi >= 0.0)
    np.testing.assert_allclose(phi.sum(axis=1), 1.0, atol=1e-13)


def test_tensor_basis_convex_hull(tensor, rng):
    """q(s_h, s_v) stays inside the box of its control points everywhere on the square."""
    weights = rng.normal(size=(4, tensor.n))
    q = tensor(rng.uniform(0.0, 1.0, (2000, 2))) @ weights.T
    assert np.all(q <= weights.max(axis=1) + 1e-12) and np.all(q >= weights.min(axis=1) - 1e-12)


def test_tensor_basis_is_the_product_of_its_factors(tensor, rng):
    pts = rng.uniform(0.0, 1.0, (7, 2))
    h, v = tensor.horizontal(pts[:, 0]), tensor.vertical(pts[:, 1])
    for i in range(7):
        np.testing.assert_allclose(tensor(pts[i]), np.kron(h[i], v[i])[None, :], rtol=0, atol=1e-15)


@pytest.mark.parametrize("axis", [0, 1])
def test_tensor_basis_derivatives_against_finite_differences(tensor, rng, axis):
    pts = rng.uniform(0.05, 0.95, (20, 2))
    step = np.zeros(2)
    step[axis] = 1e-6
    fd = (tensor(pts + step) - tensor(pts - step)) / 2e-6
    np.testing.assert_allclose(tensor.derivative(pts, axis), fd, atol=1e-7)


def test_tensor_basis_symbolic_matches_numeric(tensor, rng):
    import casadi as ca

    sh, sv = ca.SX.sym("sh"), ca.SX.sym("sv")
    phi, dh, dv = tensor.symbolic(sh, sv)
    fn = ca.Function("phi", [sh, sv], [ca.vertcat(*phi), ca.vertcat(*dh), ca.vertcat(*dv)])
    for p in rng.uniform(0.0, 1.0, (5, 2)):
        out = [np.array(o).ravel() for o in fn(p[0], p[1])]
        np.testing.assert_allclose(out[0], tensor(p)[0], atol=1e-14)
        np.testing.assert_allclose(out[1], tensor.derivative(p, 0)[0], atol=1e-12)
        np.testing.assert_allclose(out[2], tensor.derivative(p, 1)[0], atol=1e-12)
    assert basis_from_dict(tensor.to_dict()) == tensor


def test_grid_points_order():
    pts = grid_points(3, 2)
    np.testing.assert_array_equal(pts, [[0, 0], [0, 1], [0.5, 0], [0.5, 1], [1, 0], [1, 1]])


def test_full_zmp_against_a_static_wrench_balance(robot, rng):
    """Eq. 1 against a 3-D balance of forces and moments with numeric Pinocchio positions.

    Gravity at the CoM, half the hand force at each hand frame, and a ground
    reaction at (x_p, y_p, 0) with no moment about x and y: solve for x_p.
    """
    import pinocchio as pin

    model, data = robot.model, robot.model.createData()
    q = robot.place_root(robot.q_default.copy())
    hands = [robot.frame_id(n) for n in ("gripper_left_joint", "gripper_right_joint")]
    for _ in range(5):
        q_try = q.copy()
        q_try[7:] += rng.normal(scale=0.05, size=model.nq - 7)
        q_try = robot.place_root(q_try)
        com = pin.centerOfMass(model, data, q_try)
        pin.framesForwardKinematics(model, data, q_try)
        hand_pos = [data.oMf[h].translation.copy() for h in hands]
        fx, fz = rng.uniform(0, 200), rng.uniform(-150, 150)
        weight = robot.mass * GRAVITY
        forces = [(np.array([0.0, 0.0, -weight]), com)] + [(np.array([fx, 0.0, fz]) / 2, h) for h in hand_pos]
        total_f = sum(f for f, _ in forces)
        total_m = sum(np.cross(r, f) for f, r in forces)
        reaction = -total_f  # acts at p = (x_p, y_p, 0); its moment p x R must cancel total_m in x and y
        # (p x R)_x = y_p R_z, (p x R)_y = -x_p R_z
        x_p = total_m[1] / reaction[2]
        hand_x = np.mean([h[0] for h in hand_pos])
        hand_z = np.mean([h[2] for h in hand_pos])
        assert zmp_full(com[0], hand_x, hand_z, fx, fz, robot.mass) == pytest.approx(x_p, abs=1e-12)


def test_surface_settings_are_checked():
    base = stsopt.load_problem(SURFACE)
    assert base.dims == 2
    cases = [
        ({"force.vertical": [60.0, -60.0]}, "force.vertical"),
        ({"force.vertical": [0.0]}, "force.vertical"),
        ({"zmp.model": "simplified"}, "zmp.model"),
        ({"variant": "pointwise"}, "variant"),
        ({"force.vertical_ratio": 0.3}, "force.vertical_ratio"),
        ({"basis.n_vertical": 1}, "basis.n_vertical"),
        ({"conditional.force_model": "profiles"}, "conditional.force_model"),
        ({"joints.synergies": 2}, "joints.synergies"),
        ({"sampling.vertical_constraint_samples": 1}, "sampling.vertical_constraint_samples"),
    ]
    for overrides, field in cases:
        with pytest.raises(ProblemError, match=field.replace(".", r"\.")):
            base.with_overrides(overrides)
    with pytest.raises(ProblemError, match="nearly cancels the weight"):
        stsopt.build(base.with_overrides({"force.vertical": [-900.0, 900.0]}))


@pytest.fixture(scope="module")
def surface_solved():
    problem = stsopt.load_problem(SURFACE).with_overrides({"variant": "robust"})
    nlp = stsopt.build(problem)
    solution = stsopt.solve(nlp)
    return nlp, solution, stsopt.Manifold.from_solution(nlp, solution)


def test_surface_manifold_verifies_on_a_dense_grid(surface_solved):
    nlp, solution, manifold = surface_solved
    assert solution.success
    report = stsopt.verify(manifold, samples=201, vertical_samples=41)
    assert report.samples == 201 * 41
    assert report.passed, report.lines()
    assert report.zmp_excess <= 1e-3 and report.hand_excess <= 1e-3 and report.limit_violation == 0.0


def test_surface_nlp_against_numeric_pinocchio(surface_solved):
    """The NLP's own-force ZMP rows equal eq. 1 from numeric Pinocchio at the constraint points."""
    nlp, solution, manifold = surface_solved
    _, g = nlp.evaluate(solution.x)
    rows = g[nlp.rows["zmp_band"]]
    pts = nlp.constraint_samples
    dense = stsopt.analysis.evaluate.evaluate_dense(manifold, pts)
    lo, hi = manifold.vertical_range
    expected = stsopt.analysis.evaluate.static_zmp(manifold, dense, pts[:, 0] * manifold.f_max,
                                                   lo + pts[:, 1] * (hi - lo))
    np.testing.assert_allclose(rows, expected, atol=1e-9)


def test_surface_artifact_round_trip_and_api(surface_solved, tmp_path):
    _, _, manifold = surface_solved
    path = manifold.save(tmp_path / "surface.json")
    loaded = load_manifold(path)
    assert loaded.dims == 2 and manifold.dims == 2
    lo, hi = loaded.vertical_range
    assert (lo, hi) == tuple(stsopt.load_problem(SURFACE).force.vertical)
    np.testing.assert_array_equal(loaded.weights, manifold.weights)
    assert loaded.s_of_force(100.0, lo + 0.25 * (hi - lo)) == pytest.approx((0.5, 0.25))
    assert loaded.s_of_force(500.0, hi + 100.0) == (1.0, 1.0)
    pts = loaded.s_of_force(np.array([0.0, 100.0]), np.array([lo, hi]))
    np.testing.assert_allclose(pts, [[0.0, 0.0], [0.5, 1.0]])
    q_pair = loaded.configuration((0.5, 0.25))
    q_many = loaded.configuration(np.array([[0.5, 0.25], [1.0, 1.0]]))
    assert q_pair.shape == (loaded.load_robot().model.nq,) and q_many.shape == (2, q_pair.size)
    np.testing.assert_allclose(q_many[0], q_pair, atol=1e-15)
    with pytest.raises(InputError, match="pair"):
        loaded.configuration(0.5)
    with pytest.raises(InputError):
        loaded.s_of_force(float("nan"), 0.0)


def test_one_dimensional_api_is_unchanged(functional):
    assert functional.dims == 1 and functional.vertical_range is None
    assert functional.s_of_force(100.0) == pytest.approx(0.5)
    assert functional.s_of_force(100.0, 0.0) == pytest.approx(0.5)
    with pytest.raises(InputError, match="f_v = 50.0: expected 0 for a 1-D manifold"):  # was ignored (issue 19)
        functional.s_of_force(100.0, 50.0)
    assert isinstance(functional.s_of_force(100.0), float)
    assert functional.configuration(0.5).shape == (functional.load_robot().model.nq,)


def test_controller_reads_both_force_components():
    from stsopt.sim.control import ManifoldController, Observation

    seen = []

    def posture(s):
        seen.append(s)
        return np.array([s[0], s[1]])

    ctl = ManifoldController(posture, 200.0, [-1.0, -1.0], [2.0, 2.0], vertical_range=(-100.0, 100.0))
    assert ctl.last.s_vertical == pytest.approx(0.5)  # zero force: s_v of f_v = 0
    cmd = ctl.step(Observation.of_force(100.0, vertical=-50.0))
    assert (cmd.s, cmd.s_vertical) == pytest.approx((0.5, 0.25))
    np.testing.assert_allclose(cmd.q, [0.5, 0.25])
    assert seen[-1] == pytest.approx((0.5, 0.25)) and not cmd.saturated
    cmd = ctl.update(50.0, vertical=250.0)
    assert cmd.s_vertical == 1.0 and cmd.saturated
    held = ctl.update(50.0, vertical=float("nan"))
    assert held.invalid_input and held.s_vertical == 1.0 and held.s == cmd.s
    one_d = ManifoldController(lambda s: np.array([s, s]), 200.0, [-1.0, -1.0], [2.0, 2.0])
    assert np.isnan(one_d.update(100.0, vertical=float("nan")).s_vertical)  # a 1-D controller ignores f_v
    with pytest.raises(stsopt.errors.SimulationError, match="vertical_range"):
        ManifoldController(posture, 200.0, [0.0], [1.0], vertical_range=(10.0, -10.0))


def test_sensor_reads_the_vertical_force():
    from stsopt.sim.human import HumanForce

    human = HumanForce(peak=150.0, rise_time=2.0, vertical_ratio=-0.5, latency=0.1)
    sensor = human.sensor()
    assert sensor.read_vertical(1.1) == pytest.approx(-0.5 * human.horizontal(1.0))
    assert human.total(1.0)[2] == pytest.approx(-0.5 * human.horizontal(1.0))


def test_vertical_ensemble_spans_the_ratios():
    from stsopt.sim.ensemble import load_ensemble

    members = load_ensemble("vertical")
    ratios = [dict(m.overrides).get("vertical_ratio", 0.0) for m in members]
    assert ratios == [-0.5, -0.25, 0.0, 0.25, 0.5]
    assert not any(m.name.startswith("R") for m in load_ensemble("standard"))


@pytest.mark.skipif(__import__("shutil").which("gcc") is None, reason="gcc is not installed")
def test_surface_export_takes_two_inputs_and_its_c_example_runs(surface_solved, tmp_path):
    """The compiled q_of_s(s_h, s_v) and s_of_f(f_h, f_v) against the Manifold; main.c built and run."""
    import re
    import subprocess

    from stsopt.export import export_manifold

    _, _, manifold = surface_solved
    result = export_manifold(manifold, tmp_path / "lib", prefix="surf", progress=lambda _: None)
    assert max(result.self_check.values()) <= 1e-12
    lib = stsopt.load_exported(result.out_dir)
    pts = np.array([[0.1, 0.9], [0.5, 0.25], [1.0, 0.0]])
    np.testing.assert_allclose(lib.q_of_s(pts[:, 0], pts[:, 1]), manifold.configuration(pts), atol=1e-12)
    lo, hi = manifold.vertical_range
    s_h, s_v = lib.s_of_f(150.0, lo + 0.75 * (hi - lo))
    assert (float(s_h), float(s_v)) == pytest.approx((0.75, 0.75))
    dq = np.asarray(lib.dq_ds(0.3, 0.6))
    np.testing.assert_allclose(dq[:, 1], manifold.active_derivative((0.3, 0.6), axis=1), atol=1e-12)
    exe = tmp_path / "example"
    folder = result.out_dir
    subprocess.run(["gcc", "-O2", "-Wall", "-Wextra", "-Werror", "-I", str(folder), "-o", str(exe),
                    str(folder / "main.c"), "-L", str(folder), f"-l{lib.metadata['base']}",
                    f"-Wl,-rpath,{folder}", "-lm"], check=True, capture_output=True, text=True)
    lines = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.splitlines()
    rows = [line for line in lines if line.startswith("f_h=")]
    assert len(rows) == 5
    for row in rows:
        f_h, f_v = (float(v) for v in re.findall(r"f_[hv]=(\S+)", row))
        q = np.array([float(v) for v in row.split(" q=")[1].split()])
        np.testing.assert_allclose(q, manifold.configuration(manifold.s_of_force(f_h, f_v)), atol=1e-12)
    assert lines[-1].startswith("f_v=nan status=1")


def test_compare_maps_a_2d_problem_against_its_1d_manifold(tmp_path, capsys):
    """`stsopt compare` of a small 2-D problem: 2-D and 1-D artifacts, the maps, the table; the 2-D
    manifold keeps more of the force box in band than the 1-D one that cannot see f_v."""
    import csv

    from stsopt.cli import main as cli_main

    small = ["--set", "basis.n=5", "--set", "sampling.constraint_samples=21", "--set", "sampling.manifold_samples=11",
             "--set", "sampling.force_samples=11", "--set", "force.vertical=[-300, 300]",
             "--set", "sampling.vertical_constraint_samples=5"]
    code = cli_main(["compare", SURFACE, "--variants", "functional", "--out", str(tmp_path / "c"),
                     *small])
    out = capsys.readouterr().out
    assert code == 0 and "force box in band" in out  # both manifolds solved and verified
    rows = {r["manifold"]: r for r in csv.DictReader(open(tmp_path / "c" / "metrics.csv"))}
    assert set(rows) == {"functional 2-D", "functional 1-D"}
    assert float(rows["functional 2-D"]["in_band"]) > float(rows["functional 1-D"]["in_band"])
    for name in ("force_box_maps.png", "report.md", "talos_sts_2d_functional_2d.json", "talos_sts_2d_functional_1d.json"):
        assert (tmp_path / "c" / name).stat().st_size > 0
    assert cli_main(["compare", SURFACE, "--variants", "pointwise", "--out", str(tmp_path / "d")]) == 2


def test_metrics_of_a_2d_manifold_use_its_slice_at_zero_vertical_force(surface_solved):
    """The comparison metrics (and sweeps) of a 2-D manifold: the f_v = 0 slice, checked against
    eq. 1 evaluated by hand at those points."""
    from stsopt.analysis.evaluate import evaluate_dense
    from stsopt.analysis.metrics import evaluate, manifold_metrics

    _, _, manifold = surface_solved
    e = evaluate(manifold, dense=41, force_samples=11)
    s_v0 = manifold.s_of_force(0.0, 0.0)[1]
    pts = np.column_stack([e.s_dense, np.full(41, s_v0)])
    d = evaluate_dense(manifold, pts)
    hx, hz = d["hands"][:, :, 0].mean(axis=1), d["hands"][:, :, 2].mean(axis=1)
    np.testing.assert_allclose(e.zmp_own, zmp_full(d["com"][:, 0], hx, hz, e.s_dense * manifold.f_max, 0.0,
                                                   manifold.load_robot().mass), atol=1e-12)
    lo, hi = manifold.band
    assert np.all(e.zmp_own >= lo - 1e-3) and np.all(e.zmp_own <= hi + 1e-3)
    assert manifold_metrics(manifold, e).mean_tolerated_force > 0.0


def test_the_default_controller_runs_a_2d_manifold():
    """`stabilized` over the paper's map on a 2-D manifold (`smoothed` takes 1-D ones only): s_v follows the
    person's vertical force, and the robot stands a 100 N pull that also pushes down (the conditional
    surface; the robust one tips at the onset with either controller)."""
    from dataclasses import replace

    from stsopt.sim import SimSettings, rollout
    from stsopt.sim.controllers import make_controller

    nlp = stsopt.build(stsopt.load_problem(SURFACE).with_overrides({"variant": "conditional"}))
    manifold = stsopt.Manifold.from_solution(nlp, stsopt.solve(nlp))
    controller = make_controller("stabilized", manifold, None, SimSettings())
    assert controller.base.vertical_range == manifold.vertical_range
    settings = replace(SimSettings(settle=0.5), vertical_ratio=-0.3)
    result = rollout(manifold, 100.0, 1.0, settings)
    s_v = result.series["s_vertical"]
    assert np.all(np.isfinite(s_v)) and s_v.max() - s_v.min() > 0.05
    assert result.success, result.failure_reason
