"""Physics check in MuJoCo (issue 6): model, human force, success criterion, grid, CLI.

Every rollout here is short (a few simulated seconds; ~25x real time), so the
file runs in well under a minute.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from stsopt.cli.simulate import parse_cell, parse_grid
from stsopt.errors import StsoptError
from stsopt.sim.human import HumanForce, SimulationError
from stsopt.sim import (
    SimSettings,
    frozen_default,
    polygon_margin,
    rollout,
    run_grid,
    sim_model_for,
)
from stsopt.sim.report import render_strip, results_csv, without_timing
from stsopt.model.zmp import zmp_simplified

from conftest import ctrl_c_when_a_worker_starts, drawn_figure, run_simulate_cli as run_cli

SHORT = SimSettings(settle=0.5)


@pytest.fixture(scope="module")
def frozen(robust):
    return frozen_default(robust)


@pytest.fixture(scope="module")
def sim(robust):
    return sim_model_for(robust, SHORT)


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory, robust, functional):
    folder = tmp_path_factory.mktemp("sim_artifacts")
    return {"robust": robust.save(folder / "robust.json"), "functional": functional.save(folder / "functional.json")}


# --- the model -------------------------------------------------------------
def test_mass_com_and_frames_equal_pinocchio(sim, robust):
    import mujoco
    import pinocchio as pin

    robot = robust.load_robot()
    assert float(np.sum(sim.model.body_mass)) == pytest.approx(robot.mass, abs=1e-9)  # MuJoCo's own mass
    assert sim.mass == robot.mass
    assert robot.mass == pytest.approx(90.272, abs=1e-3)
    data = mujoco.MjData(sim.model)
    pdata = robot.model.createData()
    for s in (0.0, 0.37, 1.0):
        q = robust.configuration(s)
        np.testing.assert_allclose(sim.q_pin(sim.qpos(q)), q, atol=1e-15)
        data.qpos[:] = sim.qpos(q)
        mujoco.mj_forward(sim.model, data)
        np.testing.assert_allclose(data.subtree_com[sim.root_body], pin.centerOfMass(robot.model, pdata, q),
                                   atol=1e-9)
        pin.framesForwardKinematics(robot.model, pdata, q)
        for name, (body, local) in zip(sim.hand_frames, sim.hand_points):
            point = data.xpos[body] + data.xmat[body].reshape(3, 3) @ local
            np.testing.assert_allclose(point, pdata.oMf[robot.frame_id(name)].translation, atol=1e-9)
        for fid, g in zip(robot.sole_frames, sim.sole_geoms):  # box bottom centre = sole frame
            R = data.geom_xmat[g].reshape(3, 3)
            bottom = data.geom_xpos[g] - R[:, 2] * sim.sole_half[2]
            np.testing.assert_allclose(bottom, pdata.oMf[fid].translation, atol=1e-9)
            assert abs(bottom[2]) < 1e-9  # the feet are placed on the floor


def test_model_settings(sim):
    import mujoco

    m = sim.model
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert m.opt.impratio == 100.0
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    colliding = {g for g in range(m.ngeom) if m.geom_contype[g] or m.geom_conaffinity[g]}
    assert colliding == {sim.floor_geom, *sim.sole_geoms}  # no self-collision, only soles touch the floor
    for g in sim.sole_geoms:
        np.testing.assert_allclose(2 * m.geom_size[g], [0.20, 0.13, 0.01])
        assert m.geom_friction[g][0] == 1.0
    assert m.geom_friction[sim.floor_geom][0] == 1.0

    def gains(joint):
        a = sim.actuator_of_joint[joint]
        return m.actuator_gainprm[a][0], -m.actuator_biasprm[a][2]

    assert gains("leg_left_4_joint") == (5000.0, 100.0)
    assert gains("torso_2_joint") == (5000.0, 100.0)
    assert gains("arm_right_4_joint") == (500.0, 10.0)
    assert gains("head_1_joint") == (100.0, 2.0)
    assert sim.joint_class["gripper_left_joint"] == "arm"


# --- human force -----------------------------------------------------------
def test_human_force_profile():
    human = HumanForce(peak=150.0, rise_time=2.0, settle=1.0)
    assert human.duration == 5.0
    assert human.horizontal(-0.1) == 0.0
    assert human.horizontal(2.0) == pytest.approx(150.0)
    assert human.horizontal(1.0) == pytest.approx(150.0 * math.sin(math.pi / 4))
    assert human.horizontal(4.0) == pytest.approx(0.0, abs=1e-12)
    assert human.horizontal(4.2) == 0.0
    np.testing.assert_allclose(human.per_hand(2.0), [75.0, 0.0, 0.0])
    np.testing.assert_allclose(HumanForce(100.0, 1.0, vertical_ratio=-1.0).total(1.0), [100.0, 0.0, -100.0])
    noisy = HumanForce(100.0, 1.0, noise_std=5.0, seed=3)
    a = [noisy.sensor().read(0.5) for _ in range(2)]
    assert a[0] == a[1] != human.horizontal(0.5)  # seeded: each new sensor repeats the same noise
    with pytest.raises(SimulationError, match="rise time"):
        HumanForce(100.0, 0.0)
    with pytest.raises(SimulationError, match="M"):
        HumanForce(math.nan, 1.0)


def test_settings_are_validated():
    with pytest.raises(SimulationError, match="approach"):
        SimSettings(pre_roll=1.0, approach=2.0)
    with pytest.raises(SimulationError, match="setpoint"):
        SimSettings(setpoint="spline")
    with pytest.raises(SimulationError, match="timestep"):
        SimSettings(timestep=0.0)


def test_polygon_margin():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert polygon_margin(np.array([0.5, 0.2]), square) == pytest.approx(0.2)
    assert polygon_margin(np.array([1.3, 0.5]), square) == pytest.approx(-0.3)


def test_criterion_checks_in_order():
    """Checks 1-3 and lost contact end the rollout (fall); check 4 (support edge) only fails it."""
    from stsopt.sim.measure import Measurement
    from stsopt.sim.reference import Posture
    from stsopt.sim.settings import Criterion
    from stsopt.sim.verdict import Verdict, edge_reason, fall_reason

    crit = Criterion()
    ref = Posture(q=np.zeros(3), base_z=1.0, pitch=0.0, com_x=0.0, hand_x=0.3, hand_z=1.0)

    def state(**changes):
        base = dict(cop=np.array([0.01, 0.0]), fz_total=900.0, fz_soles=np.array([450.0, 450.0]),
                    cop_margin=0.05, soles_xy=np.array([[0.0, 0.1], [0.0, -0.1]]), mid=np.zeros(2),
                    sole_tilt=0.0, sole_lift=0.0, base_z=1.0, pitch=0.0, hands=np.zeros((2, 3)), com_x=0.0)
        return Measurement(**{**base, **changes})

    assert fall_reason(state(), ref, crit) == "" and edge_reason(state(), crit) == ""
    assert fall_reason(state(base_z=0.85, pitch=0.5), ref, crit).startswith("base height")  # first check wins
    assert fall_reason(state(pitch=-0.31), ref, crit).startswith("trunk pitch")
    assert fall_reason(state(sole_tilt=0.06), ref, crit).startswith("sole tilted")
    assert fall_reason(state(sole_lift=0.02), ref, crit) == "sole lifted 20.0 mm"
    assert fall_reason(state(fz_total=0.0), ref, crit) == "no sole contact"
    assert edge_reason(state(cop_margin=0.0005), crit) == "CoP at the support edge (margin 0.5 mm)"

    verdict = Verdict(crit, (-0.05, 0.05), np.array([[0.0, 0.1], [0.0, -0.1]]))
    assert verdict.update(0.0, state(), ref) is False and verdict.success
    assert verdict.update(0.1, state(cop=np.array([0.07, 0.0]), cop_margin=0.0), ref) is False
    assert not verdict.success and not verdict.fallen and verdict.failure_time == 0.1
    assert verdict.band_excess == pytest.approx(0.02) and verdict.cop_max == pytest.approx(0.07)
    assert verdict.update(0.2, state(pitch=0.4, soles_xy=np.array([[0.003, 0.1], [0.0, -0.1]])), ref) is True
    assert verdict.fallen and verdict.fall_time == 0.2
    assert verdict.failure_reason.startswith("CoP at the support edge")  # the first violation is kept
    assert verdict.max_slip == pytest.approx(0.003) and verdict.max_pitch == pytest.approx(0.4)


# --- rollouts --------------------------------------------------------------
@pytest.mark.parametrize("which", ["frozen", "robust", "functional"])
def test_zero_force_stands(which, request, sim):
    manifold = request.getfixturevalue(which)
    # the servos alone (the paper's controller): the stabilized default moves the CoM off the servos' sag
    result = rollout(manifold, 0.0, 1.0, replace(SHORT, settle=2.0), sim=sim, controller="paper")
    assert result.success and not result.fell, result.failure_reason
    assert result.worst_cop_margin > 0.02  # the robust s = 0 posture stands near -delta by design
    lo, hi = result.cop_range
    assert hi - lo < 0.01  # settled: the CoP does not wander
    assert result.max_slip < 1e-3


def test_frozen_tips_under_a_150N_pull(frozen, sim):
    result = rollout(frozen, 150.0, 1.5, replace(SHORT, after_failure=0.5), sim=sim)
    assert not result.success and result.fell
    assert 0.0 < result.failure_time < result.fall_time <= 3.0
    assert "CoP" in result.failure_reason  # first the feet roll over their front edge, then it falls
    force_at_failure = 150.0 * math.sin(math.pi * result.failure_time / 3.0)
    assert 70.0 < force_at_failure < 130.0  # facts.md: ~100 N tips the frozen robot, 70 N holds
    S = result.series
    assert np.nanmax(np.abs(S["pitch"] - S["pitch_ref"])) > 0.1  # it really tipped forward
    assert np.nanmax(S["cop"][:, 0]) > 0.095  # CoP at the toes (foot edge +0.10 m)


def test_frozen_holds_70N(frozen, sim):
    result = rollout(frozen, 70.0, 1.5, SHORT, sim=sim, record=False)
    assert result.success, result.failure_reason


@pytest.fixture(scope="module")
def robust_slow_ramp(robust, sim):
    """The robust manifold under a slow 150 N ramp (h = 10 s; 20.5 s simulated)."""
    return rollout(robust, 150.0, 10.0, SHORT, sim=sim)


def test_robust_holds_a_slow_150N_ramp(robust_slow_ramp):
    r = robust_slow_ramp
    assert r.success and not r.fell, r.failure_reason
    assert r.worst_cop_margin > 0.002
    assert r.flags["invalid_input"] == 0 and r.flags["saturated"] == 0
    assert np.nanmax(r.series["s"]) == pytest.approx(0.75, abs=1e-3)


def test_quasistatic_cop_matches_static_zmp(robust_slow_ramp, robust, sim):
    """CoP from MuJoCo contact forces vs stsopt's static ZMP (Pinocchio CoM and hands) within 5 mm."""
    import pinocchio as pin

    S = robust_slow_ramp.series
    robot = robust.load_robot()
    data = robot.model.createData()
    hands = [robot.frame_id(h) for h in robust.hand_frames]
    window = np.flatnonzero((S["t"] >= 4.0) & (S["t"] <= 16.0))  # after the onset transient
    errors = []
    for k in window[::10]:
        q = sim.q_pin(S["qpos"][k])
        com = pin.centerOfMass(robot.model, data, q)
        pin.framesForwardKinematics(robot.model, data, q)
        hand_z = np.mean([data.oMf[h].translation[2] for h in hands])
        zmp = zmp_simplified(com[0], hand_z, S["force"][k], robot.mass) - S["mid_x"][k]
        errors.append(S["cop"][k, 0] - zmp)
    errors = np.abs(errors)
    assert len(errors) > 50
    assert errors.max() < 0.005, f"CoP vs static ZMP: {errors.max() * 1e3:.2f} mm"
    assert np.nanmax(S["force"][window]) > 140.0  # the check covers the large forces too


# --- the grid --------------------------------------------------------------
@pytest.mark.parametrize("controller", ["paper", "stabilized"])
def test_grid_is_deterministic_and_independent_of_jobs(functional, frozen, controller):
    settings = replace(SHORT, settle=0.3)
    args = ([functional, frozen], [100.0, 200.0], [0.4])
    one = run_grid(*args, settings=settings, jobs=1, progress=False, controller=controller)
    again = run_grid(*args, settings=settings, jobs=1, progress=False, controller=controller)
    two = run_grid(*args, settings=settings, jobs=2, progress=False, controller=controller)
    text = [without_timing(results_csv(g, {}, {})) for g in (one, again, two)]
    assert text[0] == text[1] == text[2]
    assert len(text[0].splitlines()) == 1 + 4
    if controller == "paper":
        assert one.counts()["frozen"] == 0  # a 100 N step-like pull in 0.4 s tips the frozen robot



def test_a_ctrl_c_while_a_pool_worker_starts_is_held_until_the_worker_ignores_it(functional, monkeypatch, capfd,
                                                                                 tmp_path):
    """Ctrl-C reaches the whole process group: a worker hit before its initializer set SIGINT to ignored
    printed a KeyboardInterrupt traceback (and died); the signal is now held until the handlers are set."""
    sent = tmp_path / "sent"
    ctrl_c_when_a_worker_starts(monkeypatch, sent)
    grid = run_grid([functional], [100.0, 200.0], [0.4], settings=replace(SHORT, settle=0.3), jobs=2, progress=False)
    assert sent.exists() and len(grid.results[grid.labels[0]]) == 2
    err = capfd.readouterr().err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-2000:]


def test_a_grid_in_this_process_leaves_its_environment_alone(functional, monkeypatch):
    import os

    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    run_grid([functional], [100.0], [0.4], settings=replace(SHORT, settle=0.3), jobs=1, progress=False)
    assert "OMP_NUM_THREADS" not in os.environ  # was set to 1 for the rest of the caller's process


def test_figures_leave_pyplot_and_its_backend_alone(functional, tmp_path):
    """A notebook's own plots keep working: stsopt's figures chose the Agg backend for the whole process."""
    import matplotlib
    import matplotlib.pyplot as plt

    from stsopt.bench.report import performance_profiles
    from stsopt.sim.report import grid_figure

    backend = matplotlib.get_backend()
    matplotlib.use("svg")  # not Agg, so that a switch to Agg shows
    try:
        before = plt.get_fignums()
        grid = run_grid([functional], [100.0], [0.4], settings=replace(SHORT, settle=0.3), jobs=1, progress=False)
        grid_figure(grid, tmp_path / "grid.png")
        performance_profiles({"a": [1.0, 2.0], "b": [2.0, float("inf")]}, tmp_path / "profiles.png")
        assert matplotlib.get_backend() == "svg" and plt.get_fignums() == before
        for name in ("grid.png", "profiles.png"):
            assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    finally:
        matplotlib.use(backend)


@pytest.mark.parametrize("chosen", [None, "glfw"])
def test_mujoco_is_imported_headless_without_changing_the_environment(chosen):
    """MUJOCO_GL=egl was set for the rest of the caller's process (and its children); it is now set
    for MuJoCo's import only, and a back-end the user chose is kept."""
    import os
    import subprocess
    import sys

    code = ("import os, sys; from stsopt.model.mujoco import import_mujoco; import_mujoco(); "
            "gl = next(m for n, m in sys.modules.items() if n.endswith('gl_context')); "  # what MuJoCo read
            "print(os.environ.get('MUJOCO_GL'), gl._MUJOCO_GL)")
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    if chosen:
        env["MUJOCO_GL"] = chosen
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.split() == [str(chosen), chosen or "egl"]


def test_a_sweep_of_model_settings_keeps_a_bounded_number_of_models(functional, monkeypatch):
    """One model was kept per friction (or gains, masses) value a study ever simulated."""
    from stsopt.lru import LRUCache
    from stsopt.sim import mjcf
    from stsopt.sim.mjcf import MODEL_CACHE_SIZE

    monkeypatch.setattr(mjcf, "_MODEL_CACHE", LRUCache(MODEL_CACHE_SIZE))
    first = sim_model_for(functional, replace(SHORT, friction=0.5))
    assert sim_model_for(functional, replace(SHORT, friction=0.5)) is first  # a grid's rollouts share it
    for k in range(MODEL_CACHE_SIZE + 4):
        model = sim_model_for(functional, replace(SHORT, friction=0.6 + 0.01 * k))
        assert model.model.geom_friction[model.floor_geom][0] == pytest.approx(0.6 + 0.01 * k)
    assert len(mjcf._MODEL_CACHE) == MODEL_CACHE_SIZE
    assert sim_model_for(functional, replace(SHORT, friction=0.5)) is not first  # the oldest went first


def test_a_settled_state_is_never_given_to_another_model(functional):
    """The pre-roll's state is cached by the model's id: a model freed meanwhile (the model cache drops
    old ones) let a new model with the same id start from the old model's state. The cache now keeps
    the model alive, so its id stays its own."""
    import gc
    import weakref

    from stsopt.sim.mjcf import build_sim_model
    from stsopt.sim.reference import PostureReference
    from stsopt.sim.rollout import settled_state

    settings = replace(SHORT, friction=0.77)
    sim = build_sim_model(functional.load_robot(), functional.hand_frames, settings)
    ref = PostureReference(functional)
    settled_state(sim, ref, functional.active(0.0), settings)
    alive = weakref.ref(sim)
    del sim
    gc.collect()
    assert alive() is not None

# --- CLI -------------------------------------------------------------------
def test_parse_grid():
    g = parse_grid("M=100:200:11,h=1:4:7")
    np.testing.assert_allclose(g["M"], np.linspace(100, 200, 11))
    np.testing.assert_allclose(g["h"], [1, 1.5, 2, 2.5, 3, 3.5, 4])
    np.testing.assert_allclose(parse_grid("h=2, M=150")["M"], [150.0])
    assert parse_cell("150,2.5") == (150.0, 2.5)


@pytest.mark.parametrize("text, message", [
    ("M=100:200:11", "h is missing"), ("M=100:200:11,h=1:4:7,x=1", "unknown key 'x'"),
    ("M=100:200,h=1", "fields"), ("M=a:200:3,h=1", "not numeric"), ("M=100:200:0,h=1", "COUNT"),
    ("M=200:100:3,h=1", "START <= STOP"), ("M=100:200:2.5,h=1", "not an integer"), ("M=-5,h=1", r"in \(0, 2000\]"),
    ("M=100,M=200,h=1", "twice"), ("M100,h=1", "no '='"), ("", "empty"),
])
def test_bad_grid_strings(text, message):
    with pytest.raises(StsoptError, match=message):
        parse_grid(text)


def test_cli_errors(tmp_path, artifacts):
    with pytest.raises(StsoptError, match="no such manifold file"):
        run_cli(["simulate", str(tmp_path / "missing.json"), "--out", str(tmp_path / "o")])
    afile = tmp_path / "file"
    afile.write_text("x")
    with pytest.raises(StsoptError, match="is a file"):
        run_cli(["simulate", str(artifacts["robust"]), "--out", str(afile)])
    with pytest.raises(StsoptError, match="cannot create"):
        run_cli(["simulate", str(artifacts["robust"]), "--out", str(afile / "sub")])
    with pytest.raises(StsoptError, match="--grid"):
        run_cli(["simulate", str(artifacts["robust"]), "--grid", "M=1:2", "--out", str(tmp_path / "o")])
    with pytest.raises(StsoptError, match="--jobs"):
        run_cli(["simulate", str(artifacts["robust"]), "--jobs", "0", "--out", str(tmp_path / "o")])
    with pytest.raises(StsoptError, match="--cell"):
        run_cli(["simulate", str(artifacts["robust"]), "--cell", "150", "--out", str(tmp_path / "o")])
    with pytest.raises(StsoptError, match="no such manifold file"):  # a folder that is no export
        run_cli(["simulate", str(afile.parent), "--out", str(tmp_path / "o")])
    assert not (tmp_path / "o").exists()  # bad input is refused before any output


def test_cli_end_to_end(tmp_path, artifacts, capsys):
    out = tmp_path / "sim"
    code = run_cli(["simulate", str(artifacts["robust"]), str(artifacts["functional"]), "--grid", "M=60:120:2,h=0.5",
                    "--jobs", "1", "--settle", "0.3", "--out", str(out)])
    assert code == 0
    for name in ("results.csv", "grid.png", "timeseries.png", "summary.md"):
        assert (out / name).stat().st_size > 0, name
    rows = (out / "results.csv").read_text().splitlines()
    assert len(rows) == 1 + 3 * 2  # robust, functional, frozen x 2 cells
    assert rows[0].startswith("manifold,variant,artifact,M_N,h_s,success,fell")
    printed = capsys.readouterr().out
    assert "frozen" in printed and "functional" in printed
    assert "\n6 rollouts in " in printed and " s on 1 process; results in " in printed, printed
    code = run_cli(["simulate", str(artifacts["robust"]), "--grid", "M=60,h=0.5", "--no-frozen", "--jobs", "2",
                    "--settle", "0.3", "--out", str(tmp_path / "one")])
    captured = capsys.readouterr()
    assert code == 0 and "1 rollout in " in captured.out and " s on 1 process; " in captured.out, captured.out
    assert "= 1 rollout on 1 process" in captured.err, captured.err  # a second worker would have nothing to do
    assert "1 worker process," in (tmp_path / "one" / "summary.md").read_text()


def _offscreen_gl() -> str:
    """'' if MuJoCo can open an offscreen renderer here (a one-geom model), else why not."""
    from stsopt.model.mujoco import import_mujoco

    mujoco = import_mujoco()
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='0.1'/></worldbody></mujoco>")
    try:
        mujoco.Renderer(model, 16, 16).close()
    except Exception as exc:  # noqa: BLE001 - no GL stack (EGL, OSMesa) on this machine
        return f"{type(exc).__name__}: {exc}"
    return ""


def test_render_strip(tmp_path, frozen):
    """With a GL stack the strip must be drawn; the fallback is only for machines without one."""
    result = rollout(frozen, 50.0, 0.3, replace(SHORT, settle=0.2))
    no_gl = _offscreen_gl()
    path, reason = render_strip(frozen, result, tmp_path / "frames.png", SHORT, frames=2, width=160, height=200)
    if no_gl:
        assert path is None and reason.startswith("MuJoCo offscreen rendering unavailable"), reason
        pytest.skip(f"no offscreen GL on this machine ({no_gl}); only the fallback was checked")
    assert path is not None, f"offscreen GL works here, but render_strip fell back: {reason}"
    assert reason == ""
    assert Path(path).stat().st_size > 1000
    assert render_strip(frozen, replace(result, series=None), tmp_path / "none.png", SHORT) == (
        None, "the rollout has no recorded series")


def test_compiled_export_drives_the_controller(tmp_path, functional, sim):
    """The export's compiled active_of_s plugs into the controller and gives the same rollout."""
    import shutil

    if shutil.which("gcc") is None and shutil.which("cc") is None:
        pytest.skip("no C compiler on PATH")
    from stsopt.export import export_manifold
    from stsopt.sim import exported_posture

    export_manifold(functional, tmp_path / "c", verify_samples=101)
    posture = exported_posture(tmp_path / "c", functional)
    settings = replace(SHORT, settle=0.3)
    compiled = rollout(functional, 120.0, 0.8, settings, posture=posture, sim=sim)
    python = rollout(functional, 120.0, 0.8, settings, sim=sim)
    a, b = compiled.row(), python.row()
    for key in a:  # the C code rounds differently (1e-16): same outcome, numbers equal to ~1e-12
        if isinstance(a[key], float):
            assert a[key] == pytest.approx(b[key], abs=1e-9, nan_ok=True), key
        else:
            assert a[key] == b[key], key
    np.testing.assert_allclose(compiled.series["q_cmd"], python.series["q_cmd"], atol=1e-12)


# --- issue 13: bad input and data safety --------------------------------------
@pytest.mark.parametrize("extra, message", [
    (["--grid", "M=2500,h=1"], r"M \(peak force \[N\]\) values must be finite and in \(0, 2000\]"),
    (["--grid", "M=100,h=100"], r"in \(0, 60\]"),
    (["--grid", "M=1:2:100,h=1:2:100"], "10000 cells; expected at most 2000"),
    (["--noise", "1e9"], r"--noise 1e\+09: expected a finite number in \[0, 2000\] N"),
    (["--noise", "nan"], "--noise nan"),
    (["--vertical-ratio", "2"], r"\[-1, 1\]"),
    (["--rate", "0"], r"--rate 0: expected a finite number in \[0.1, 1000\] Hz"),
    (["--rate", "1e6"], "--rate"),
    (["--settle", "1000"], r"--settle 1000: .*\[0, 60\] s"),
    (["--timestep", "1e-6"], r"--timestep 1e-06: .*\[0.0001, 0.01\] s"),
    (["--seed", "-1"], "--seed"),
    (["--jobs", "100000"], r"--jobs 100000: expected an integer in \[1, 256\]"),
    (["--grid", "M=60:120:2,h=0.5:1:2", "--cell", "500,0.7"],
     r"outside the grid; expected M in \[60, 120\] N and h in \[0.5, 1\] s"),
    (["--grid", "M=100:200:100,h=1:2:20", "--ensemble", "standard"], "rollouts.*expected at most 20000"),
])
def test_every_number_has_a_range(tmp_path, artifacts, extra, message):
    out = tmp_path / "o"
    with pytest.raises(StsoptError, match=message):
        run_cli(["simulate", str(artifacts["robust"]), "--out", str(out), *extra])
    assert not out.exists()


def test_same_artifact_twice_is_refused(tmp_path, artifacts):
    a = str(artifacts["robust"])
    with pytest.raises(StsoptError, match="given twice"):
        run_cli(["simulate", a, a, "--out", str(tmp_path / "o")])
    with pytest.raises(StsoptError, match="given twice"):  # the same file by another path
        run_cli(["simulate", a, str(Path(a).parent / "." / Path(a).name), "--out", str(tmp_path / "o")])
    assert not (tmp_path / "o").exists()


def test_same_variant_and_stem_get_distinct_labels(tmp_path, artifacts):
    import shutil

    from stsopt.cli.simulate import _labels
    from stsopt.manifold.manifold import load_manifold

    other = tmp_path / "copy"
    other.mkdir()
    copy = shutil.copy(artifacts["robust"], other / "robust.json")
    m = load_manifold(artifacts["robust"])
    assert _labels([m, m], [artifacts["robust"], copy]) == ["robust:robust", "robust:robust-2"]


def test_unstable_simulation_is_a_failure(tmp_path, artifacts, capsys):
    """A 10 ms step with 200000/5000 leg servos diverges: marked unstable, exit 1 with one line."""
    out = tmp_path / "unstable"
    code = run_cli(["simulate", str(artifacts["robust"]), "--grid", "M=100,h=0.5", "--timestep", "0.01",
                    "--gains", "leg=200000/5000", "--settle", "0", "--jobs", "1", "--out", str(out)])
    assert code == 1
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("stsopt:")]
    assert lines == [lines[0]] and "stsopt: unstable: 2 of 2 rollouts were numerically unstable" in lines[0]
    import csv

    rows = list(csv.DictReader((out / "results.csv").open()))
    assert [r["unstable"] for r in rows] == ["true", "true"]
    assert all(r["success"] == "false" and "numerically unstable" in r["failure_reason"] for r in rows)
    assert "numerically unstable" in (out / "summary.md").read_text()
    assert not Path("MUJOCO_LOG.TXT").exists()  # MuJoCo's warning is counted, not logged into the cwd


def test_stable_rollouts_are_not_unstable(functional):
    result = rollout(functional, 60.0, 0.4, replace(SHORT, settle=0.2), record=False)
    assert not result.unstable


def test_a_failed_simulate_leaves_no_output_folder(tmp_path, artifacts, monkeypatch):
    import stsopt.sim
    from stsopt.cli import simulate

    assert not hasattr(simulate, "prepare_out_dir")  # the one in stsopt.files is used

    def boom(*args, **kwargs):
        raise StsoptError("boom")

    monkeypatch.setattr(stsopt.sim, "run_grid", boom)
    out = tmp_path / "new" / "sim"
    with pytest.raises(StsoptError, match="boom"):
        run_cli(["simulate", str(artifacts["robust"]), "--grid", "M=60,h=0.5", "--jobs", "1", "--out", str(out)])
    assert not (tmp_path / "new").exists()


def test_romeo_artifact_simulates(tmp_path):
    """Romeo's URDF has massless finger links on joints: they get a tiny mass (no MuJoCo error)."""
    import stsopt

    problem = stsopt.load_problem("romeo_sts").with_overrides({"basis.n": 5}).with_variant("functional")
    nlp = stsopt.build(problem)
    manifold = stsopt.Manifold.from_solution(nlp, stsopt.solve(nlp))
    path = manifold.save(tmp_path / "romeo.json")
    sim = sim_model_for(manifold, SHORT)
    assert float(np.sum(sim.model.body_mass)) == pytest.approx(manifold.load_robot().mass, abs=1e-4)
    out = tmp_path / "sim"
    code = run_cli(["simulate", str(path), "--grid", "M=50,h=0.5", "--settle", "0", "--jobs", "1", "--no-frozen",
                    "--out", str(out)])
    assert code == 0
    import csv

    assert [r["unstable"] for r in csv.DictReader((out / "results.csv").open())] == ["false"]


def test_timeseries_figure_same_joints_and_colours_nothing_clipped(tmp_path, robust, functional, frozen, sim):
    """timeseries.png: every column draws the same joints in the same colours; no label or legend leaves
    the figure, y-labels of neighbouring rows do not overlap, and no legend covers a panel."""
    from stsopt.sim import report

    items = [(m, rollout(m, 120.0, 0.6, SHORT, record=True, label=label))
             for m, label in ((robust, "robust"), (functional, "functional"), (frozen, "frozen"))]
    shown = report.shown_joints(items)
    assert len(shown) == 4 and len(set(shown)) == 4
    assert not any(name.replace("right", "left") in shown for name in shown if "right" in name)  # one per pair
    fig, renderer = drawn_figure(lambda: report.timeseries_figure(items, tmp_path / "timeseries.png",
                                                                   foot_edges=(-0.1, 0.1)), dpi=130)
    axes = np.array(fig.axes).reshape(5, len(items))
    colours = [[line.get_color() for line in ax.get_lines() if line.get_linestyle() == "-" and len(line.get_xdata()) > 2]
               for ax in axes[2]]
    assert all(c == colours[0] for c in colours) and len(set(colours[0])) == 4, colours
    box = fig.bbox
    for col in range(len(items)):
        labels = [axes[row][col].yaxis.label.get_window_extent(renderer) for row in range(5)]
        for bb in labels:
            assert box.x0 <= bb.x0 and bb.x1 <= box.x1 and box.y0 <= bb.y0 and bb.y1 <= box.y1, (col, bb)
        for a, b in zip(labels[:-1], labels[1:]):
            assert not a.overlaps(b), (col, a, b)
    panels = [ax.get_window_extent(renderer) for ax in fig.axes]
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    assert len(legends) == 5
    for legend in legends:
        bb = legend.get_window_extent(renderer)
        assert bb.x1 <= box.x1 and bb.y0 >= box.y0, bb
        assert not any(bb.overlaps(p) for p in panels), bb
