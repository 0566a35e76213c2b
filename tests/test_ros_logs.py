"""ROS 2 logs (issue 23): `stsopt simulate --log mcap` and `stsopt export --mcap`, read back with the
libraries' own readers (`mcap.reader` with `mcap_ros2.decoder`) and checked against the rollout
recording, results.csv, numeric Pinocchio and the compiled C export."""

from __future__ import annotations

import csv
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

pytest.importorskip("mcap_ros2")
from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402

from conftest import run_simulate_cli  # noqa: E402
from stsopt.manifold.manifold import load_manifold  # noqa: E402
from stsopt.sim.recording import load_recording  # noqa: E402

#: a short cell with a vertical force too (so every wrench component is exercised)
SIM_ARGS = ["--grid", "M=60,h=0.4", "--settle", "0.2", "--vertical-ratio", "0.2", "--jobs", "1"]


def read_log(path: Path) -> tuple[dict, dict, dict]:
    """(topic -> ROS 2 type, topic -> [(log time [s], decoded message)], metadata name -> dict) of an MCAP file."""
    types, messages, metadata = {}, {}, {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2"
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            types[channel.topic] = schema.name
            assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
            messages.setdefault(channel.topic, []).append((message.log_time * 1e-9, decoded))
        for record in reader.iter_metadata():
            metadata[record.name] = dict(record.metadata)
    return types, messages, metadata


def stamp(msg) -> float:
    """The header stamp [s] of a message (of its first transform for a TFMessage)."""
    header = msg.transforms[0].header if hasattr(msg, "transforms") else msg.header
    return header.stamp.sec + 1e-9 * header.stamp.nanosec


def xyz(v) -> np.ndarray:
    return np.array([v.x, v.y, v.z])


def q_from_messages(model, joint_state, tf) -> np.ndarray:
    """A Pinocchio configuration rebuilt from a JointState (by joint name) and the base transform alone."""
    q = pin.neutral(model)
    tr = tf.transforms[0].transform
    q[0:3] = xyz(tr.translation)
    q[3:7] = [tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w]
    for name, value in zip(joint_state.name, joint_state.position):
        q[model.joints[model.getJointId(name)].idx_q] = value
    return q


@pytest.fixture(scope="module")
def simulated(small_artifact, tmp_path_factory):
    out = tmp_path_factory.mktemp("ros") / "sim"
    # the paper's controller: its command is q(s), which the test checks the log against
    assert run_simulate_cli(["simulate", str(small_artifact), *SIM_ARGS, "--record", "--log", "mcap",
                             "--controller", "paper", "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("label", ["functional", "frozen"])
def test_rollout_log_equals_the_recording(simulated, label):
    rec = load_recording(simulated / f"rollout_{label}.json")
    S, n = rec.series, len(rec.series["t"])
    model = rec.manifold.load_robot().model
    data = model.createData()
    types, msgs, meta = read_log(simulated / f"rollout_{label}.mcap")
    hands = rec.manifold.hand_frames
    wrench_topics = [f"/hand_wrench/{h}" for h in hands]
    assert types == {"/joint_states": "sensor_msgs/msg/JointState", "/joint_commands": "sensor_msgs/msg/JointState",
                     "/tf": "tf2_msgs/msg/TFMessage", "/cop": "geometry_msgs/msg/PointStamped",
                     "/zmp_static": "geometry_msgs/msg/PointStamped", "/robot_description": "std_msgs/msg/String",
                     **{t: "geometry_msgs/msg/WrenchStamped" for t in wrench_topics}}
    for topic in set(types) - {"/robot_description"}:
        assert len(msgs[topic]) == n, topic
        times = np.array([stamp(m) for _, m in msgs[topic]])
        np.testing.assert_allclose(times, S["t"], atol=1e-9)
        np.testing.assert_allclose([t for t, _ in msgs[topic]], S["t"], atol=1e-9)  # log time = stamp
    urdf = Path(rec.manifold.load_robot().urdf_path).read_text()
    assert msgs["/robot_description"][0][1].data == urdf

    revolute = [model.names[j] for j in range(2, model.njoints)]
    sole_ids = [model.getFrameId(n) for n in rec.manifold.payload["problem"]["robot"]["soles"]]
    for k in range(n):
        js, cmd, tf = msgs["/joint_states"][k][1], msgs["/joint_commands"][k][1], msgs["/tf"][k][1]
        assert js.name == revolute and cmd.name == list(rec.manifold.joint_names)
        assert tf.transforms[0].header.frame_id == "world" and tf.transforms[0].child_frame_id == "base_link"
        q = q_from_messages(model, js, tf)
        np.testing.assert_allclose(q, S["q"][k], atol=2e-7)  # the recording keeps 7 decimals
        # the command is the manifold at the controller's s (the paper's controller, no noise)
        np.testing.assert_allclose(cmd.position, rec.manifold.active(float(S["s"][k])), atol=1e-5)
        # hand wrenches: rotated back to the world with Pinocchio's link placements, they add up to the force
        pin.framesForwardKinematics(model, data, q)
        total_f, total_tau = np.zeros(3), np.zeros(3)
        for topic, hand in zip(wrench_topics, hands):
            w = msgs[topic][k][1]
            link = data.oMf[model.getFrameId(w.header.frame_id)]
            f_world = link.rotation @ xyz(w.wrench.force)
            tau_world = link.rotation @ xyz(w.wrench.torque)
            lever = data.oMf[model.getFrameId(hand)].translation - link.translation  # the force acts at the hand
            np.testing.assert_allclose(tau_world, np.cross(lever, f_world), atol=1e-6)
            total_f += f_world
            total_tau += tau_world
        np.testing.assert_allclose(total_f, [S["force_x"][k], 0.0, S["force_z"][k]], atol=2e-6)
        # CoP and static ZMP in the world: the recording's values relative to the soles' midpoint
        cop, zmp = xyz(msgs["/cop"][k][1].point), xyz(msgs["/zmp_static"][k][1].point)
        assert msgs["/cop"][k][1].header.frame_id == "world" and cop[2] == 0.0 and zmp[2] == 0.0
        mid_y = np.mean([data.oMf[f].translation[1] for f in sole_ids])  # Pinocchio's soles
        np.testing.assert_allclose(cop[:2] - [S["mid_x"][k], mid_y], S["cop"][k], atol=1e-3)
        assert cop[0] - S["mid_x"][k] == pytest.approx(S["cop"][k][0], abs=2e-7)
        assert zmp[0] - S["mid_x"][k] == pytest.approx(S["zmp_static"][k], abs=2e-7)
        assert zmp[1] == pytest.approx(mid_y, abs=1e-3)
    assert float(S["force_z"].max()) == pytest.approx(12.0, abs=0.2)  # 0.2 x 60 N: the vertical part is there

    info = meta["stsopt"]
    assert info["label"] == label and json.loads(info["success"]) == rec.success
    assert json.loads(info["peak_N"]) == 60.0 and json.loads(info["band_m"]) == list(rec.band)


def test_rollout_log_agrees_with_results_csv(simulated):
    """The verdict in results.csv and its CoP range (until a fall) follow from the logged CoP."""
    rows = {r["manifold"]: r for r in csv.DictReader(open(simulated / "results.csv"))}
    assert sorted(rows) == ["frozen", "functional"]
    for label, row in rows.items():
        rec = load_recording(simulated / f"rollout_{label}.json")
        _, msgs, meta = read_log(simulated / f"rollout_{label}.mcap")
        info = meta["stsopt"]
        assert json.loads(info["success"]) == (row["success"] == "true")
        assert json.loads(info["fell"]) == (row["fell"] == "true")
        if row["success"] != "true":
            assert json.loads(info["failure_time_s"]) == pytest.approx(float(row["failure_time_s"]), rel=1e-5)
        # the criterion reads every monitor step from the onset until a fall (the grid stops there)
        end = float(row["fall_time_s"]) if row["fall_time_s"] else np.inf
        times = np.array([t for t, _ in msgs["/cop"]])
        x = np.array([m.point.x for _, m in msgs["/cop"]]) - rec.series["mid_x"]
        x = x[times <= end + 1e-9]
        assert x.min() == pytest.approx(float(row["cop_min_m"]), rel=1e-5, abs=1e-7)
        assert x.max() == pytest.approx(float(row["cop_max_m"]), rel=1e-5, abs=1e-7)


def test_log_is_refused_with_an_ensemble(small_artifact, tmp_path, capsys):
    code = run_cli_code(["simulate", str(small_artifact), "--ensemble", "quick", "--log", "mcap",
                         "--out", str(tmp_path / "e")], capsys)
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--log" in err and "--ensemble" in err
    assert not (tmp_path / "e").exists()


def run_cli_code(argv, capsys) -> int:
    from stsopt.cli import main

    return main(argv)


def test_without_the_mcap_packages_one_line(small_artifact, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "mcap_ros2.writer", None)  # import fails as if not installed
    for argv in (["simulate", str(small_artifact), *SIM_ARGS, "--log", "mcap", "--out", str(tmp_path / "s")],
                 ["export", str(small_artifact), "--mcap", "--out", str(tmp_path / "x")]):
        assert run_cli_code(argv, capsys) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and "pip install 'stsopt[ros]'" in err, err
    assert list(tmp_path.iterdir()) == []


# --- the manifold as a trajectory over s ------------------------------------------------------------
@pytest.fixture(scope="module")
def exported_mcap(small_artifact, tmp_path_factory):
    from stsopt.export import export_manifold

    out = tmp_path_factory.mktemp("ros-export") / "c"
    result = export_manifold(small_artifact, out, mcap=True)
    assert "manifold.mcap" in result.files
    return out


def test_export_trajectory_equals_the_compiled_export(exported_mcap):
    from stsopt.export import load_exported

    manifold = load_manifold(exported_mcap / "manifold.json")
    model = manifold.load_robot().model
    data = model.createData()
    lib = load_exported(exported_mcap)
    types, msgs, meta = read_log(exported_mcap / "manifold.mcap")
    assert types == {"/manifold/joint_states": "sensor_msgs/msg/JointState", "/manifold/s": "std_msgs/msg/Float64",
                     "/tf": "tf2_msgs/msg/TFMessage", "/robot_description": "std_msgs/msg/String"}
    s = np.array([m.data for _, m in msgs["/manifold/s"]])
    np.testing.assert_allclose(s, np.linspace(0.0, 1.0, 101), atol=1e-15)
    states = [m for _, m in msgs["/manifold/joint_states"]]
    np.testing.assert_allclose([stamp(m) for m in states], s, atol=1e-9)  # t = s seconds
    q = np.array([q_from_messages(model, js, tf) for js, (_, tf) in zip(states, msgs["/tf"])])
    np.testing.assert_allclose(q, lib.q_of_s(s), atol=1e-12)  # the C library's q_of_s, every joint and the base
    anchor = model.getFrameId(manifold.payload["problem"]["robot"]["anchor_sole"])
    for qk in q:  # the logged base puts the anchor sole flat on the floor
        pin.framesForwardKinematics(model, data, qk)
        assert abs(data.oMf[anchor].translation[2]) < 1e-9
        assert abs(data.oMf[anchor].rotation[2, 2] - 1.0) < 1e-9
    # the velocities are the derivative of the positions over the stamps (central differences)
    position = np.array([m.position for m in states])
    velocity = np.array([m.velocity for m in states])
    fd = (position[2:] - position[:-2]) / (s[2:] - s[:-2])[:, None]
    np.testing.assert_allclose(velocity[1:-1], fd, atol=2e-3 * max(1.0, np.abs(velocity).max()))
    moved = [states[0].name.index(n) for n in manifold.joint_names]
    still = sorted(set(range(len(states[0].name))) - set(moved))
    assert np.all(velocity[:, still] == 0.0) and np.abs(velocity[:, moved]).max() > 0.1
    np.testing.assert_allclose(velocity[:, moved], lib.dq_ds(s), atol=1e-12)
    info = meta["stsopt"]
    assert json.loads(info["samples"]) == 101 and json.loads(info["seconds_per_unit_s"]) == 1.0
    assert info["artifact_sha256"] == json.loads((exported_mcap / "export.json").read_text())["artifact_sha256"]


def test_export_lists_the_mcap_and_a_re_export_without_it_removes_it(exported_mcap, small_artifact, tmp_path):
    from stsopt.export import export_manifold
    from stsopt.files import file_sha256

    out = tmp_path / "c"
    shutil.copytree(exported_mcap, out, symlinks=True)
    meta = json.loads((out / "export.json").read_text())
    assert meta["files"]["manifold.mcap"] == file_sha256(out / "manifold.mcap")
    (out / "mine.txt").write_text("x")
    result = export_manifold(small_artifact, out)
    assert "manifold.mcap" not in result.files and not (out / "manifold.mcap").exists()
    assert (out / "mine.txt").read_text() == "x"


def test_export_refuses_a_foreign_mcap_file(small_artifact, tmp_path, capsys):
    out = tmp_path / "c"
    export_args = ["export", str(small_artifact), "--out", str(out)]
    assert run_cli_code(export_args, capsys) == 0
    (out / "manifold.mcap").write_bytes(b"someone else's")
    assert run_cli_code([*export_args, "--mcap"], capsys) == 2
    assert "manifold.mcap" in capsys.readouterr().err
    assert (out / "manifold.mcap").read_bytes() == b"someone else's"
