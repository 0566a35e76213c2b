"""Rerun recordings (issue 23): `stsopt simulate --log rrd`, read back with Rerun's own reader
(`rerun.chunk.RrdReader`) and checked against the rollout recording and numeric Pinocchio."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

pytest.importorskip("rerun.chunk")
from rerun.chunk import RrdReader  # noqa: E402

from conftest import run_simulate_cli  # noqa: E402
from stsopt.sim.recording import load_recording  # noqa: E402
from stsopt.sim.rerun_log import ARROW_M_PER_N  # noqa: E402


def read_rrd(path) -> dict:
    """entity path -> {column name -> list of values}, the rows of every chunk of the first recording."""
    out: dict = {}
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        columns = out.setdefault(chunk.entity_path, {})
        for name in batch.schema.names:
            column = batch.column(name)
            values = column.cast("int64").to_pylist() if name == "t" else column.to_pylist()
            columns.setdefault(name, []).extend(values)
    return out


def by_time(entity: dict, component: str) -> tuple[np.ndarray, list]:
    """(times [s], values) of one component, sorted by the timeline `t`."""
    t = np.array(entity["t"], dtype=float) * 1e-9
    order = np.argsort(t, kind="stable")
    values = entity[component]
    return t[order], [values[i] for i in order]


@pytest.fixture(scope="module")
def simulated(small_artifact, tmp_path_factory):
    out = tmp_path_factory.mktemp("rrd") / "sim"
    assert run_simulate_cli(["simulate", str(small_artifact), "--grid", "M=60,h=0.4", "--settle", "0.2",
                             "--vertical-ratio", "0.2", "--jobs", "1", "--no-frozen", "--record", "--log", "rrd",
                             "--log", "mcap", "--out", str(out)]) == 0
    return out


def test_rrd_holds_the_robot_and_the_rollout(simulated):
    rec = load_recording(simulated / "rollout_functional.json")
    S = rec.series
    assert (simulated / "rollout_functional.mcap").is_file()  # both formats from one --log list
    entities = read_rrd(simulated / "rollout_functional.rrd")
    model = rec.manifold.load_robot().model
    data = model.createData()
    # the robot from its URDF: meshes logged as static assets
    assert sum("Asset3D:blob" in cols for cols in entities.values()) > 10

    t, base = by_time(entities["/transforms/base"], "Transform3D:translation")
    np.testing.assert_allclose(t, S["t"], atol=1e-9)
    np.testing.assert_allclose(np.array(base).reshape(-1, 3), S["q"][:, 0:3], atol=1e-6)  # float32 in rerun
    _, quat = by_time(entities["/transforms/base"], "Transform3D:quaternion")
    np.testing.assert_allclose(np.array(quat).reshape(-1, 4), S["q"][:, 3:7], atol=1e-6)

    # a joint transform is the child link's placement in its parent link at the recorded angles (Pinocchio)
    knee = model.getJointId("leg_left_4_joint")
    parent = model.parents[knee]
    _, rotations = by_time(entities["/transforms/leg_left_4_joint"], "Transform3D:quaternion")
    _, translations = by_time(entities["/transforms/leg_left_4_joint"], "Transform3D:translation")
    for k in (0, len(S["t"]) // 2, len(S["t"]) - 1):
        pin.forwardKinematics(model, data, S["q"][k])
        relative = data.oMi[parent].inverse() * data.oMi[knee]
        x, y, z, w = np.array(rotations[k]).ravel()
        np.testing.assert_allclose(pin.Quaternion(w, x, y, z).toRotationMatrix(), relative.rotation, atol=2e-6)
        np.testing.assert_allclose(np.array(translations[k]).ravel(), relative.translation, atol=1e-6)

    # CoP and static ZMP on the floor, in the world; the hand force arrows from the hand frames
    _, cop = by_time(entities["/world/cop"], "Points3D:positions")
    cop = np.array(cop).reshape(-1, 3)
    np.testing.assert_allclose(cop[:, 0] - S["mid_x"], S["cop"][:, 0], atol=1e-6)
    _, zmp = by_time(entities["/world/zmp_static"], "Points3D:positions")
    np.testing.assert_allclose(np.array(zmp).reshape(-1, 3)[:, 0] - S["mid_x"], S["zmp_static"], atol=1e-6)
    hand = rec.manifold.hand_frames[0]
    _, origins = by_time(entities[f"/world/hand_force/{hand}"], "Arrows3D:origins")
    _, vectors = by_time(entities[f"/world/hand_force/{hand}"], "Arrows3D:vectors")
    vectors = np.array(vectors).reshape(-1, 3) / ARROW_M_PER_N
    np.testing.assert_allclose(vectors[:, 0], S["force_x"] / 2, atol=1e-3)
    np.testing.assert_allclose(vectors[:, 2], S["force_z"] / 2, atol=1e-3)
    k = len(S["t"]) // 2
    pin.framesForwardKinematics(model, data, S["q"][k])
    np.testing.assert_allclose(np.array(origins[k]).ravel(), data.oMf[model.getFrameId(hand)].translation, atol=1e-6)

    # the plots
    _, s = by_time(entities["/plots/s"], "Scalars:scalars")
    np.testing.assert_allclose(np.array(s).ravel(), S["s"], atol=1e-6)
    _, force = by_time(entities["/plots/force"], "Scalars:scalars")
    np.testing.assert_allclose(np.array(force).ravel(), S["force_x"], atol=1e-6)


def test_without_the_rerun_sdk_one_line(small_artifact, tmp_path, capsys, monkeypatch):
    import sys

    from stsopt.cli import main

    monkeypatch.setitem(sys.modules, "rerun.urdf", None)  # import fails as if not installed
    assert main(["simulate", str(small_artifact), "--grid", "M=60,h=0.4", "--log", "rrd",
                 "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--log rrd" in err and "pip install 'stsopt[rerun]'" in err, err
    assert list(tmp_path.iterdir()) == []
