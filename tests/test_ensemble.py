"""Controllers as a protocol, the simulation ensemble and the simulator options (issue 12, parts 3 and 4).

Short rollouts (a 0.4-1 s pull, 0.3 s settling) on one or two cells: the file runs in about a minute.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace

import numpy as np
import pytest

from stsopt.cli.simulate import add_simulate_parser
from stsopt.errors import StsoptError
from stsopt.model.mujoco import import_mujoco
from stsopt.sim import (
    CONTROLLERS,
    DEFAULT_GAINS,
    Command,
    Controller,
    ManifoldController,
    Observation,
    SimSettings,
    parse_gains,
    rollout,
    run_grid,
    sim_model_for,
)
from stsopt.sim.ensemble import (
    ENSEMBLES,
    MEMBERS,
    Member,
    load_ensemble,
    member,
    run_ensemble,
)
from stsopt.sim.human import HumanForce, SimulationError
from stsopt.sim.report import ensemble_markdown, ensemble_results_csv, results_csv, without_timing

SHORT = SimSettings(settle=0.3)


# --- simulator options -----------------------------------------------------
def test_parse_gains():
    gains = {c: (kp, kv) for c, kp, kv in parse_gains("leg=20000/400,torso=20000/400,arm=500/10", DEFAULT_GAINS)}
    assert gains == {"leg": (20000.0, 400.0), "torso": (20000.0, 400.0), "arm": (500.0, 10.0), "other": (100.0, 2.0)}
    # without a base only the named classes: the others are the robot's (stsopt.sim.adapt.servo_gains)
    assert parse_gains("arm=500/10,leg=20000/400") == (("leg", 20000.0, 400.0), ("arm", 500.0, 10.0))
    assert {c: (kp, kv) for c, kp, kv in parse_gains(["legs=1/2"])}["torso"] == (1.0, 2.0)
    for bad, word in [("hip=1/2", "CLASS"), ("leg=1", "CLASS"), ("leg=-1/2", "KP > 0"), ("leg", "CLASS")]:
        with pytest.raises(SimulationError, match=word):
            parse_gains(bad)


def test_integrator_and_gains_reach_the_model(functional):
    mujoco = import_mujoco()

    settings = replace(SHORT, integrator="rk4", timestep=0.001, gains=parse_gains("legs=20000/400"))
    sim = sim_model_for(functional, settings)
    assert sim.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert sim.model.opt.timestep == 0.001
    leg = next(n for n, c in sim.joint_class.items() if c == "leg")
    a = sim.actuator_of_joint[leg]
    assert sim.model.actuator_gainprm[a][0] == 20000.0 and sim.model.actuator_biasprm[a][2] == -400.0
    with pytest.raises(SimulationError, match="integrator"):
        SimSettings(integrator="verlet")


def test_mass_scale_and_com_shift(functional):
    mujoco = import_mujoco()

    base = sim_model_for(functional, SHORT)
    heavy = sim_model_for(functional, replace(SHORT, mass_scale=1.1))
    shifted = sim_model_for(functional, replace(SHORT, com_shift=0.02))
    assert heavy.model.body_mass.sum() == pytest.approx(1.1 * base.model.body_mass.sum())
    coms = []
    for sim in (base, shifted):
        data = mujoco.MjData(sim.model)
        mujoco.mj_forward(sim.model, data)
        coms.append(data.subtree_com[sim.root_body].copy())
    assert coms[1][0] - coms[0][0] == pytest.approx(0.02, abs=1e-9)  # the root's frame is level at qpos0


def test_human_profiles():
    sine = HumanForce(100.0, 2.0)
    same = HumanForce(100.0, 2.0, fall_time=2.0)
    t = np.linspace(0.0, 4.0, 41)
    assert np.array_equal(sine.horizontal(t), same.horizontal(t)) and same.sinusoid
    fast = HumanForce(100.0, 2.0, fall_time=1.0, plateau=0.5)
    assert fast.duration == pytest.approx(2.0 + 0.5 + 1.0 + 2.0)
    assert fast.horizontal(2.25) == 100.0 and fast.horizontal(3.0) == pytest.approx(100 * math.cos(math.pi / 4))
    assert fast.horizontal(3.6) == 0.0
    tremor = HumanForce(100.0, 2.0, tremor=10.0, seed=3)
    f = tremor.horizontal(t)
    assert np.array_equal(f, HumanForce(100.0, 2.0, tremor=10.0, seed=3).horizontal(t))  # deterministic
    assert f[0] == 0.0 and abs(f[-1]) < 1e-9 and np.all(f >= 0) and np.max(np.abs(f - sine.horizontal(t))) > 1.0
    late = HumanForce(100.0, 2.0, latency=0.1).sensor()
    assert late.read(0.05) == 0.0 and late.read(1.1) == pytest.approx(sine.horizontal(1.0))
    with pytest.raises(SimulationError, match="latency"):
        HumanForce(100.0, 2.0, latency=-0.1)


# --- controllers -----------------------------------------------------------
def test_paper_controller_protocol_equals_update(functional):
    a = ManifoldController.from_manifold(functional)
    b = ManifoldController.from_manifold(functional)
    for f in [0.0, 30.0, float("nan"), 500.0, -5.0, 80.0]:
        ca, cb = a.step(Observation.of_force(f)), b.update(f)
        assert ca.s == cb.s and np.array_equal(ca.q, cb.q)
    assert a.flags == b.flags


def test_controllers_are_named_and_unknown_names_refused(functional):
    assert set(CONTROLLERS) == {"paper", "filtered", "cop", "smoothed", "stabilized", "wbc", "wbc+manifold"}
    with pytest.raises(SimulationError, match="controller 'mpc'"):
        rollout(functional, 100.0, 0.4, SHORT, controller="mpc", record=False)
    with pytest.raises(SimulationError, match="controller 'mpc'"):
        run_grid([functional], [100.0], [0.4], SHORT, controller="mpc", progress=False)


class _Constant(Controller):
    """A joint-space controller: always the posture at s = 0 (reported as s = 0.5), whatever it observes."""

    def __init__(self, manifold):
        self.q = np.asarray(manifold.active(0.0), dtype=float)
        self.seen: list[Observation] = []
        self.reset()

    def reset(self):
        self.last = Command(force=0.0, s=0.5, q=self.q.copy())

    def step(self, obs):
        self.seen.append(obs)
        self.last = Command(force=obs.force, s=0.5, q=self.q.copy())
        return self.last


def test_custom_controller_and_hook_see_the_rollout(functional):
    controller = _Constant(functional)
    steps = []
    result = rollout(functional, 60.0, 0.5, SHORT, controller=controller, record=True,
                     hook=lambda t, sim, data: steps.append(t))
    seen = controller.seen
    assert len(seen) == round(result.sim_time * 20) + 1  # 20 Hz, the first tick at t = 0 included
    assert seen[0].t == 0.0 and seen[1].t == pytest.approx(0.05)
    assert all(np.all(np.isfinite(o.cop)) and abs(o.cop[0]) < 0.1 for o in seen)
    assert all(o.base_position[2] > 0.5 and np.isclose(np.linalg.norm(o.base_quaternion), 1.0) for o in seen)
    assert all(math.isfinite(o.zmp_reference) for o in seen)
    assert max(o.force for o in seen) > 50.0
    assert np.allclose(result.series["s"], 0.5)
    assert result.row()["n_saturated"] == 0  # flags a controller does not count are 0
    assert len(steps) == round(result.sim_time / SHORT.timestep) + 1


def test_paper_controller_by_name_factory_and_instance_agree(functional):
    def factory(manifold, posture, settings):
        return ManifoldController.from_manifold(manifold, posture=posture, rate=settings.control_rate)

    rows = [rollout(functional, 150.0, 0.6, SHORT, controller=c, record=False).row()
            for c in ("paper", factory, ManifoldController.from_manifold(functional))]
    assert rows[0] == rows[1] == rows[2]


def test_cop_feedback_moves_s_against_the_cop_error(functional):
    cop = CONTROLLERS["cop"][0](functional, None, SHORT)
    paper = CONTROLLERS["paper"][0](functional, None, SHORT)

    def obs(e):
        return replace(Observation.of_force(50.0), cop=np.array([e, 0.0]), zmp_reference=0.0)

    for _ in range(20):
        ahead = cop.step(obs(0.03))
    assert ahead.s < paper.step(obs(0.03)).s  # CoP ahead of the prediction: the lean-back slows
    assert 0.0 <= ahead.s <= 1.0


# --- ensemble --------------------------------------------------------------
def test_named_ensembles():
    assert len(ENSEMBLES["standard"]) >= 14 and all(n in MEMBERS for v in ENSEMBLES.values() for n in v)
    from stsopt.sim.adapt import servo_gains

    # stiff and damped scale the robot's own gains: on Talos's (an artifact without a sim table) they are
    # the 20000/400 and 5000/400 that the members set before
    stiff = load_ensemble("stiff")[0].settings(SimSettings())
    assert {c: (kp, kv) for c, kp, kv in stiff.gain_scale} == {"leg": (4.0, 4.0), "torso": (4.0, 4.0)}
    fitted = {c: (kp, kv) for c, kp, kv in servo_gains({}, None, stiff)}
    assert fitted == {"leg": (20000.0, 400.0), "torso": (20000.0, 400.0), "arm": (500.0, 10.0), "other": (100.0, 2.0)}
    damped = load_ensemble("damped")[0].settings(SimSettings())
    assert {c: (kp, kv) for c, kp, kv in servo_gains({}, None, damped)}["torso"] == (5000.0, 400.0)
    # the scale applies to the base's gains too (--gains leg=1000/10 --ensemble stiff), and once only
    both = replace(stiff, gains=(("leg", 1000.0, 10.0),))
    once = servo_gains({}, None, both)
    assert {c: (kp, kv) for c, kp, kv in once}["leg"] == (4000.0, 40.0)
    assert servo_gains({}, None, replace(both, gains=once, gain_scale=())) == once
    assert load_ensemble("latency100")[0].settings(SimSettings()).latency == 0.1
    assert [m.name for m in load_ensemble("quick")] == ENSEMBLES["quick"]


@pytest.mark.parametrize("toml, message", [
    ('[[member]]\nname = "a"\nfriction = "high"\n', "member 'a': friction = 'high': expected float"),
    ('[[member]]\nname = "a"\nfricton = 0.5\n', "member 'a': unknown field 'fricton'"),
    ('[[member]]\nname = "a"\nmass_scale = -1.0\n', "member 'a'.*mass_scale"),
    ('[[member]]\nname = "a"\ngains = "leg=1"\n', "member 'a': gains 'leg=1'"),
    ('[[member]]\nname = "a"\ngain_scale = "knee=2/2"\n', "member 'a': gain_scale 'knee=2/2'"),
    ('[[member]]\nname = "a"\n[[member]]\nname = "a"\n', "given twice"),
    ('[[member]]\ndescription = "no name"\n', "member name None"),
    ('title = "x"\n', "unknown key"),
    ('[[member]\n', "cannot read"),
    ('[[member]]\nname = "a"\nnoise_std = 1e9\n', r"member 'a'.*noise_std.*\[0, 2000\] N"),
    ('[[member]]\nname = "a"\nvertical_ratio = 3.0\n', r"vertical_ratio.*\[-1, 1\]"),
    ('[[member]]\nname = "a"\ntimestep = 1e-7\n', r"timestep.*\[0.0001, 0.01\]"),
    ('[[member]]\nname = "a"\nlatency = 1e6\n', "latency"),
    ('[[member]]\nname = "a"\nseed = -3\n', "seed"),
    ('[[member]]\nname = "a"\ncutoff = 0.0\n', r"cutoff.*\(0, 1000\]"),
])
def test_bad_member_files(tmp_path, toml, message):
    path = tmp_path / "bad.toml"
    path.write_text(toml)
    with pytest.raises(SimulationError, match=message):
        load_ensemble(path)


def test_member_file_and_unknown_name(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('[[member]]\nname = "slippery"\ndescription = "ice"\nfriction = 0.3\n\n'
                    '[[member]]\nname = "stiff-late"\ngains = "legs=20000/400"\nlatency = 0.05\n')
    members = load_ensemble(path)
    assert [m.name for m in members] == ["slippery", "stiff-late"]
    assert members[0].settings(SimSettings()).friction == 0.3
    assert members[1].settings(SimSettings()).latency == 0.05
    with pytest.raises(SimulationError, match="not an ensemble name"):
        load_ensemble("no-such-ensemble")


def test_ensemble_is_independent_of_jobs(functional, robust):
    members = [MEMBERS["default"], member("late", "sensor 0.1 s late", latency=0.1),
               member("fast-release", fall_ratio=0.5, tremor=5.0)]
    args = ([functional, robust], [150.0], [0.5, 1.0], members, SHORT)
    one = run_ensemble(*args, jobs=1, progress=False)
    two = run_ensemble(*args, jobs=2, progress=False)
    text = [without_timing(ensemble_results_csv(e, {}, {})) for e in (one, two)]
    assert text[0] == text[1]
    assert len(text[0].splitlines()) == 1 + 3 * 2 * 2
    assert text[0].splitlines()[1].startswith("default,functional,")
    # the default member is the plain grid
    grid = run_grid([functional, robust], [150.0], [0.5, 1.0], SHORT, jobs=1, progress=False)
    assert without_timing(results_csv(one.grids["default"], {}, {})) == without_timing(results_csv(grid, {}, {}))
    table = ensemble_markdown(one, ("functional", "robust"))
    assert table.count("\n") == 2 + 3 and "| late | sensor 0.1 s late |" in table


def test_cli_ensemble_and_options(tmp_path, functional, capsys):
    art = functional.save(tmp_path / "functional.json")
    members = tmp_path / "m.toml"
    members.write_text('[[member]]\nname = "only"\nfriction = 0.8\n')
    parser = argparse.ArgumentParser(prog="stsopt")
    add_simulate_parser(parser.add_subparsers(dest="command"))
    argv = ["simulate", str(art), "--grid", "M=100,h=0.5", "--settle", "0.3", "--jobs", "1", "--no-frozen",
            "--ensemble", str(members), "--gains", "arm=600/12", "--out", str(tmp_path / "out")]
    args = parser.parse_args(argv)
    assert args.func(args) == 0
    out = tmp_path / "out"
    assert {p.name for p in out.iterdir()} >= {"results.csv", "ensemble.csv", "ensemble.md", "ensemble.png",
                                               "summary.md"}
    assert "arm 600/12" in (out / "summary.md").read_text()
    assert (out / "ensemble.csv").read_text().splitlines()[1].startswith("only,,functional,")
    for bad, message in [(["--ensemble", "nope"], "not an ensemble name"), (["--gains", "leg=x/y"], "--gains"),
                         (["--timestep", "0.5"], "--timestep")]:
        args = parser.parse_args(argv[:-6] + bad + ["--out", str(tmp_path / "bad")])
        with pytest.raises(StsoptError, match=message):
            args.func(args)
    with pytest.raises(SystemExit):
        parser.parse_args(argv + ["--controller", "mpc"])
    capsys.readouterr()


def test_member_dataclass_refuses_bad_overrides():
    with pytest.raises(SimulationError, match="member 'x'"):
        Member("x", overrides={"friction": -1.0}).settings(SimSettings())


_DASK_SCRIPT = """
import sys
from distributed import LocalCluster
from stsopt.cli import main
if __name__ == "__main__":
    with LocalCluster(n_workers=2, threads_per_worker=2, processes=True, dashboard_address=None) as cluster:
        sys.exit(main(sys.argv[1:] + ["--scheduler", cluster.scheduler_address]))
"""


def test_dask_local_cluster_gives_the_same_results_csv(tmp_path, functional, robust):
    """`--scheduler` on a LocalCluster of 2 workers with 2 threads each (the default of `dask worker`
    is several threads, which share a worker's manifolds) gives the results.csv of --jobs 1 (in a
    subprocess: the cluster's threads and processes stay out of the test process)."""
    import subprocess
    import sys

    pytest.importorskip("distributed")
    arts = [str(functional.save(tmp_path / "functional.json")), str(robust.save(tmp_path / "robust.json"))]
    common = ["simulate", *arts, "--grid", "M=150,h=0.5:1:2", "--settle", "0.3", "--no-frozen"]
    script = tmp_path / "dask_run.py"
    script.write_text(_DASK_SCRIPT)
    runs = {}
    for name, cmd in [("dask", [sys.executable, str(script), *common, "--ensemble", "latency50", "--out"]),
                      ("local", [sys.executable, "-m", "stsopt.cli", *common, "--ensemble", "latency50", "--jobs", "1",
                                 "--out"])]:
        run = subprocess.run([*cmd, str(tmp_path / name)], capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, run.stderr[-2000:]
        runs[name] = without_timing((tmp_path / name / "results.csv").read_text())
    assert runs["dask"] == runs["local"]
    assert len(runs["dask"].splitlines()) == 1 + 2 * 2


def test_unreachable_scheduler_is_refused(tmp_path, functional):
    import subprocess
    import sys

    pytest.importorskip("distributed")
    art = functional.save(tmp_path / "functional.json")
    code = ("import sys, stsopt.sim.grid as g; g.SCHEDULER_TIMEOUT = 2.0; from stsopt.cli import main; "
            "sys.exit(main(sys.argv[1:]))")
    run = subprocess.run([sys.executable, "-c", code, "simulate", str(art), "--grid", "M=100,h=0.4", "--no-frozen",
                          "--scheduler", "tcp://127.0.0.1:1", "--out", str(tmp_path / "out")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and "cannot connect" in run.stderr, run.stderr[-2000:]
