"""The viewer's numbers, the rollout recording, the videos and `stsopt view`'s bad input (issue 15).

The page in a real browser is tests/test_view_browser.py.
"""

from __future__ import annotations

import re

import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import stsopt
from stsopt.cli.main import main
from stsopt.errors import SimulationError
from stsopt.model.zmp import GRAVITY, zmp_full
from stsopt.sim import SimSettings, rollout, sim_model_for
from stsopt.sim.recording import is_recording, load_recording, save_recording
from stsopt.view.posture import PostureView

ROOT = Path(__file__).resolve().parent.parent
#: a short pull with a vertical component: 1.2 s of force, 0.2 s after it
SHORT = SimSettings(settle=0.2, vertical_ratio=0.3)


@pytest.fixture(scope="module")
def manifold(small_artifact):
    return stsopt.load_manifold(small_artifact)


@pytest.fixture(scope="module")
def short_rollout(manifold):
    return rollout(manifold, 80.0, 0.6, SHORT, record=True)


# --- what the viewer shows ---------------------------------------------------------------------
def test_posture_against_pinocchio(functional):
    """s, q, CoM, hands, static ZMP, margin, displacement and joints against independent computations."""
    import pinocchio as pin

    view = PostureView(functional)
    robot = functional.load_robot()
    data = robot.model.createData()
    hand_ids = [robot.frame_id(n) for n in functional.hand_frames]
    data0 = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data0, robot.place_root(robot.q_default))
    defaults = np.array([data0.oMf[h].translation for h in hand_ids])
    lo, hi = functional.band
    for force in (0.0, 37.0, 150.0, 200.0, 260.0):
        p = view.at(force)
        s = min(force / functional.f_max, 1.0)
        assert p.s == pytest.approx(s, abs=1e-12)
        np.testing.assert_allclose(p.q, functional.configuration(s), atol=1e-12)
        com = pin.centerOfMass(robot.model, data, p.q)
        pin.framesForwardKinematics(robot.model, data, p.q)
        hands = np.array([data.oMf[h].translation for h in hand_ids])
        np.testing.assert_allclose(p.com, com, atol=1e-12)
        np.testing.assert_allclose(p.hands, hands, atol=1e-12)
        zmp = com[0] + force * hands[:, 2].mean() / (robot.mass * GRAVITY)  # the paper's eq. 2 by hand
        assert p.zmp == pytest.approx(zmp, abs=1e-12)
        assert p.margin == pytest.approx(min(zmp - lo, hi - zmp), abs=1e-12)
        assert p.hand_displacement == pytest.approx(np.linalg.norm(hands - defaults, axis=1).max(), abs=1e-12)
        values = [v for _, v, _, _ in p.joints]
        np.testing.assert_allclose(values, functional.active(s), atol=1e-12)
        assert all(low <= v <= up for _, v, low, up in p.joints)
    assert view.at(260.0).margin < 0 < view.at(150.0).margin  # beyond f_max the posture saturates
    p = view.at(150.0)
    text = p.readout(functional.band, view.radius)
    assert "s = 0.750" in text and functional.joint_names[0] in text
    # rendered by a Markdown reader (python-markdown, as MkDocs uses; viser renders GitHub Markdown):
    # each quantity its own paragraph, the margin named for what it measures, the joints a table
    import markdown

    html = markdown.markdown(text, extensions=["tables"])
    paragraphs = re.findall(r"<p>(.*?)</p>", html, flags=re.S)
    assert len(paragraphs) == 4 and all("\n" not in para for para in paragraphs), paragraphs
    assert paragraphs[2] == f"ZMP to band edge: {p.margin * 100:+.1f} cm (inside)", paragraphs
    assert html.count("<tr>") == 1 + len(functional.joint_names), html


def test_the_page_has_a_vertical_slider_for_a_2d_manifold(manifold, surface):
    """Server side (no browser): a 1-D and a 2-D manifold on one page; both sliders reach the lanes."""
    from stsopt.view.app import Viewer

    lo, hi = surface.vertical_range
    viewer = Viewer([("one-d", manifold), ("two-d", surface)], port=0)
    try:
        assert viewer.vertical is not None and (viewer.vertical.min, viewer.vertical.max) == (lo, hi)
        viewer.force.value = 120.0
        viewer.vertical.value = 0.5 * hi
        viewer.refresh()
        one, two = viewer.manifold_lanes
        assert one.posture.force[0] == 120.0 and one.posture.s == pytest.approx(120.0 / manifold.f_max)
        assert two.posture.force == (120.0, 0.5 * hi)
        assert two.posture.s == pytest.approx(surface.s_of_force(120.0, 0.5 * hi))
        assert "f = 120 N" in one.readout.content and f"fv = {0.5 * hi:.0f} N" in two.readout.content
    finally:
        viewer.close()
    single = Viewer([("one-d", manifold)], port=0)
    try:
        assert single.vertical is None and single.force is not None
    finally:
        single.close()


# --- the recording -----------------------------------------------------------------------------
def test_recording_round_trip(tmp_path, manifold, short_rollout):
    from stsopt.model.mujoco import pin_from_qpos

    sim = sim_model_for(manifold, SHORT)
    path = save_recording(tmp_path / "rollout.json", manifold, short_rollout, sim, (-0.1, 0.1))
    assert is_recording(path) and not is_recording(tmp_path / "missing.json")
    rec = load_recording(path)
    S = short_rollout.series
    assert len(rec.series["t"]) == len(S["t"]) and rec.duration == pytest.approx(S["t"][-1])
    np.testing.assert_allclose(rec.series["force_x"], S["force"], atol=1e-6)
    np.testing.assert_allclose(rec.series["force_z"], 0.3 * S["force"], atol=1e-6)  # both components
    assert rec.series["force_x"].max() == pytest.approx(80.0, abs=0.5)
    k = len(S["t"]) // 2
    q = rec.series["q"][k]
    np.testing.assert_allclose(q[:3], S["qpos"][k][:3], atol=1e-6)  # base position
    np.testing.assert_allclose(q[3:7], S["qpos"][k][[4, 5, 6, 3]], atol=1e-6)  # (w,x,y,z) -> (x,y,z,w)
    np.testing.assert_allclose(q, pin_from_qpos(manifold.load_robot().q_default, sim.qpos_of_pin, S["qpos"][k]),
                               atol=1e-6)
    np.testing.assert_allclose(rec.series["cop"], np.nan_to_num(S["cop"]), atol=1e-6)
    assert rec.index_at(S["t"][k] + 1e-4) == k and rec.index_at(-99.0) == 0
    assert rec.success == short_rollout.success and rec.manifold.joint_names == manifold.joint_names


@pytest.mark.parametrize("damage, message", [
    (lambda t: t[: len(t) // 2], "truncated or corrupt"),
    (lambda t: t.replace('"force_z":[', '"force_z":[1,'), "series.force_z"),
    (lambda t: t.replace('"format_version":1', '"format_version":7'), "format version 7"),
])
def test_a_damaged_recording_is_one_line(tmp_path, manifold, short_rollout, damage, message, capsys):
    path = save_recording(tmp_path / "rollout.json", manifold, short_rollout, sim_model_for(manifold, SHORT),
                          (-0.1, 0.1))
    path.write_text(damage(path.read_text()))
    with pytest.raises(SimulationError, match=message):
        load_recording(path)
    assert main(["view", str(path), "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and message.split()[0] in err


# --- stsopt view's bad input ---------------------------------------------------------------------
def test_port_errors_are_one_line(small_artifact, capsys):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert main(["view", str(small_artifact), "--port", str(port)]) == 2
        err = capsys.readouterr().err
        assert err == (f"stsopt: error: --port {port}: already in use on 127.0.0.1; choose another port, or "
                       f"--port 0 for any free one\n")
    for args, text in [(["--port"], "expected one argument"), (["--port", "x"], "invalid int value"),
                       (["--port", "70000"], "expected an integer in [0, 65535]"),
                       (["--host", "no.such.host.invalid"], "--host 'no.such.host.invalid'"),
                       (["--force", "nan"], "--force nan")]:
        assert main(["view", str(small_artifact), *args]) == 2, args
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and text in err, (args, err)


def test_view_refuses_missing_and_repeated_artifacts(tmp_path, small_artifact, capsys):
    assert main(["view", str(tmp_path / "nope.json")]) == 2
    assert "no such manifold file" in capsys.readouterr().err
    assert main(["view", str(small_artifact), str(small_artifact)]) == 2
    assert "given twice" in capsys.readouterr().err


# --- videos -----------------------------------------------------------------------------------
def _frames(path: Path) -> list[np.ndarray]:
    import imageio.v2 as imageio

    with imageio.get_reader(path) as reader:
        return [np.asarray(f) for f in reader]


def _red(image: np.ndarray) -> int:
    """Pixels of the force arrows' red."""
    r, g, b = (image[..., c].astype(int) for c in range(3))
    return int(((r > 150) & (g < 70) & (b < 70)).sum())


def test_rollout_video(tmp_path, manifold, short_rollout):
    from stsopt.view.video import rollout_video

    path, reason, stats = rollout_video(manifold, short_rollout, tmp_path / "r.mp4", SHORT, fps=10, width=320,
                                        height=240)
    if path is None and "offscreen" in reason:
        pytest.skip(f"no offscreen GL here: {reason}")
    assert reason == "" and path == tmp_path / "r.mp4"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.mp4"]  # no temporary file left
    frames = _frames(path)
    duration = short_rollout.series["t"][-1] - short_rollout.series["t"][0]
    assert len(frames) == stats.frames == int(np.floor(duration * 10 + 1e-9)) + 1
    assert frames[0].shape == (240, 320, 3)
    assert np.median(frames[0][:20]) >= 250 and frames[0][:20].min() < 100  # the caption: dark text on white
    peak = int(np.argmax(short_rollout.series["force"][::10][: len(frames)]))
    assert _red(frames[0]) <= 3 and _red(frames[peak]) >= 20  # no force at t = 0, arrows at the peak
    assert np.abs(frames[peak].astype(int) - frames[0].astype(int)).mean() > 1.0


def test_a_failed_encoding_leaves_no_file(tmp_path):
    from stsopt.view.video import write_mp4

    def frames():
        yield np.zeros((64, 64, 3), np.uint8)
        raise RuntimeError("renderer died")

    with pytest.raises(RuntimeError, match="renderer died"):
        write_mp4(tmp_path / "x.mp4", frames(), 10)
    assert list(tmp_path.iterdir()) == []


def test_simulate_record_and_video(tmp_path, small_artifact):
    """Through the command: --record and --video write one file each per manifold of the cell."""
    out = tmp_path / "sim"
    code = subprocess.run([sys.executable, "-m", "stsopt.cli", "simulate", str(small_artifact), "--grid",
                           "M=60,h=0.4", "--settle", "0.2", "--jobs", "1", "--record", "--video", "--out", str(out)],
                          capture_output=True, text=True, cwd=tmp_path,
                          env={**__import__("os").environ, "PYTHONPATH": str(ROOT)})
    assert code.returncode == 0, code.stderr
    for label in ("functional", "frozen"):
        rec = load_recording(out / f"rollout_{label}.json")
        assert rec.peak == 60.0 and rec.series["force_x"].max() == pytest.approx(60.0, abs=0.5)
        assert (out / f"rollout_{label}.mp4").stat().st_size > 10_000
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == [".stsopt-output.json"]  # the manifest only
    assert "rollout_functional.mp4" in (out / "summary.md").read_text()


def test_sweep_video(tmp_path, manifold):
    from stsopt.view.video import sweep_video

    path, reason, stats = sweep_video(manifold, tmp_path / "s.mp4", seconds=1.0, fps=8, width=320, height=240)
    if path is None and "offscreen" in reason:
        pytest.skip(f"no offscreen GL here: {reason}")
    frames = _frames(path)
    assert len(frames) == stats.frames == 8
    middle = frames[len(frames) // 2 - 1]  # near s = 1
    assert _red(frames[0]) <= 3 and _red(middle) >= 20  # f = 0 at s = 0: no arrows
    assert np.abs(middle.astype(int) - frames[0].astype(int)).mean() > 1.0  # the posture moved


def test_the_page_replays_a_recording(tmp_path, manifold, short_rollout):
    """Server side: the time slider picks the recorded step, play advances it, the readout follows."""
    from stsopt.view.app import Viewer

    path = save_recording(tmp_path / "rollout.json", manifold, short_rollout, sim_model_for(manifold, SHORT),
                          (-0.1, 0.1))
    rec = load_recording(path)
    viewer = Viewer([("m", manifold)], [("replay", rec)], port=0)
    try:
        lane = viewer.replay_lanes[0]
        assert viewer.time is not None and viewer.time.max == pytest.approx(rec.duration, abs=0.01)
        viewer.time.value = 0.5
        viewer.refresh()
        k = rec.index_at(0.5)
        assert lane.k == k and rec.series["t"][k] <= 0.5 < rec.series["t"][k + 1]
        np.testing.assert_allclose(lane.viz.data.oMi[1].translation, rec.series["q"][k][:3], atol=1e-9)
        assert f"fx = {rec.series['force_x'][k]:.0f} N" in lane.readout.content
        assert f"fz = {rec.series['force_z'][k]:.0f} N" in lane.readout.content
        paragraphs = lane.readout.content.split("\n\n")  # one quantity a paragraph: none run together
        assert f"CoP to support edge: {rec.series['cop_margin'][k] * 100:+.1f} cm" in paragraphs, paragraphs
        assert all("\n" not in para for para in paragraphs), paragraphs
        viewer.time.value = 0.0
        viewer.toggle_play()
        import time

        deadline = time.monotonic() + 30.0  # it plays at the wall clock's rate: a loaded machine starts late
        while viewer.time.value <= 0.1 and time.monotonic() < deadline:
            time.sleep(0.05)
        viewer.toggle_play()
        assert 0.1 < viewer.time.value <= rec.duration  # it played
    finally:
        viewer.close()


def test_view_serves_the_page_and_stops_on_ctrl_c(small_artifact):
    """Without a browser: the page answers over HTTP and Ctrl-C (SIGINT) exits 0 with one line."""
    import signal
    import urllib.request

    proc = subprocess.Popen([sys.executable, "-m", "stsopt.cli", "view", str(small_artifact), "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**__import__("os").environ, "PYTHONPATH": str(ROOT)})
    try:
        line = proc.stdout.readline()
        assert line.startswith("[view] http://127.0.0.1:"), line + proc.stderr.read()
        url = line.split()[1]
        page = urllib.request.urlopen(url, timeout=10).read().decode()
        assert "<html" in page.lower() and "script" in page.lower()
        proc.send_signal(signal.SIGINT)  # the ready line promises that Ctrl-C is handled from then on
        code, err = proc.wait(timeout=20), proc.stderr.read()
        assert code == 0, err
        assert err.strip() == "[view] stopped"
        assert proc.stdout.read() == ""  # viser's banner and "Server stopped" are kept off stdout
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_video_flags_refuse_what_they_cannot_do(tmp_path, small_artifact, capsys):
    assert main(["compare", "--set", "basis.n=4,5", "--video", "--out", str(tmp_path / "c")]) == 2
    assert "not with a sweep" in capsys.readouterr().err
    assert main(["simulate", str(small_artifact), "--ensemble", "quick", "--video", "--out", str(tmp_path / "s")]) == 2
    assert "not with --ensemble" in capsys.readouterr().err
    assert not (tmp_path / "c").exists() and not (tmp_path / "s").exists()


@pytest.fixture(scope="module")
def surface():
    """The bundled 2-D problem's functional manifold (issue 14), solved without compiling (about 2 s)."""
    problem = stsopt.load_problem("talos_sts_2d").with_overrides({"variant": "functional", "solver.compile": False})
    nlp = stsopt.build(problem)
    return stsopt.Manifold.from_solution(nlp, stsopt.solve(nlp))


def test_a_real_2d_manifold_in_the_viewer(surface):
    """Issue 14's Manifold: the pair goes through s_of_force and configuration, the vertical force into eq. 1."""
    from stsopt.view.app import Viewer

    assert surface.dims == 2
    lo, hi = surface.vertical_range
    view = PostureView(surface)
    p = view.at(120.0, hi)
    assert p.s == pytest.approx(surface.s_of_force(120.0, hi)) and p.s[1] == pytest.approx(1.0)
    np.testing.assert_allclose(p.q, surface.configuration(p.s), atol=1e-12)
    mass = surface.load_robot().mass
    assert p.zmp == pytest.approx(zmp_full(p.com[0], p.hands[:, 0].mean(), p.hands[:, 2].mean(), 120.0, hi, mass),
                                  abs=1e-12)
    assert not np.allclose(view.at(120.0, lo).q, p.q)  # the vertical force moves the posture
    viewer = Viewer([("2-D", surface)], port=0)
    try:
        assert (viewer.vertical.min, viewer.vertical.max) == (lo, hi)
        viewer.force.value, viewer.vertical.value = 120.0, hi
        viewer.refresh()
        assert viewer.manifold_lanes[0].posture.s == pytest.approx(p.s)
        assert f"fv = {hi:.0f} N" in viewer.manifold_lanes[0].readout.content
    finally:
        viewer.close()
