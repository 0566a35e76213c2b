"""The viewer's web page: manifolds at a force and replayed rollouts, on Pinocchio's `ViserVisualizer`.

`Viewer` starts a `viser.ViserServer` and puts one lane per item side by side along +x (1.6 m
apart, seen from the side), each with the robot's meshes (`pinocchio.visualize.ViserVisualizer` on the robot's visual
model) and overlays on the floor and in the air:

- a manifold (`ManifoldLane`): the robot at q(s) for the force of the slider (two sliders, horizontal
  and vertical, when a manifold is 2-D), the CoM (red) with a line down to the floor, the static ZMP
  (green inside the band, red outside), the support band (green) and foot edges (black) on the
  floor, the hand force arrows (red), the mean hand path over s (blue) and a readout of s, the ZMP and
  its margin, the hand displacement and the joints against their limits;
- a recording (`ReplayLane`, `stsopt simulate --record`): the simulated robot at the time of the time
  slider (play/pause), the applied hand forces (horizontal and vertical), the CoP from the contact
  forces (orange), the static ZMP of the simulated state, the band and the foot edges.

The CoM, ZMP, CoP and hand path are drawn in the sagittal plane y = `MARKER_Y` (-0.4 m, between the
robot and the initial camera; at their own y they would hide inside the legs and hands).
Every lane takes the same force (or time); "show" picks all lanes or one. Nothing here parses
command lines: `stsopt.cli.view` does.
"""

from __future__ import annotations

import contextlib
import io
import threading
import time

import numpy as np

#: distance between lanes along +x [m]
LANE_SPACING = 1.6
#: length of the force arrows per newton of each hand's share [m/N] (200 N over two hands: 0.3 m each)
ARROW_SCALE = 0.003
#: the CoM, ZMP, CoP and hand path are drawn in the sagittal plane y = MARKER_Y [m], between the robot
#: and the initial camera (at their real y they hide inside the legs and hands); the band and the foot
#: edges on the floor reach it
MARKER_Y = -0.4
#: colours (RGB 0-255)
RED, GREEN, BLUE, ORANGE, BLACK = (220, 40, 40), (40, 170, 60), (40, 90, 230), (245, 140, 0), (20, 20, 20)
BAND_COLOR = (90, 200, 110)
#: replay speed: frames per second of the play loop
PLAY_FPS = 25.0


def _viser():
    import viser

    return viser


class Lane:
    """One item of the page: a robot under its own root frame, `index` lanes along +x.

    Attributes:
        label: the item's name on the page.
        root: the scene node of the lane (everything of the lane is below it).
    """

    def __init__(self, server, index: int, label: str, robot):
        import pinocchio as pin
        from pinocchio.visualize import ViserVisualizer

        self.server, self.index, self.label, self.robot = server, index, label, robot
        self.root = f"/lane{index}"
        self.frame = server.scene.add_frame(self.root, position=(LANE_SPACING * index, 0.0, 0.0), show_axes=False)
        server.scene.add_label(f"{self.root}/name", label, position=(0.0, 0.0, 1.75), anchor="bottom-center")
        self.viz = ViserVisualizer(robot.model, pin.GeometryModel(), robot.visual_model)
        self.viz.initViewer(viewer=server)
        self.viz.loadViewerModel(rootNodeName=f"{self.root}/robot")
        self.readout = None

    def show(self, visible: bool) -> None:
        self.frame.visible = visible
        if self.readout is not None:
            self.readout.visible = visible

    def floor(self, band: tuple[float, float], foot_edges: tuple[float, float], x0: float = 0.0):
        """The support band (green) and the foot edges (black) on the floor, around x = `x0` [m]."""
        lo, hi = band
        scene, root = self.server.scene, self.root
        y0, y1 = MARKER_Y - 0.08, 0.25
        self.band = scene.add_box(f"{root}/band", dimensions=(hi - lo, y1 - y0, 0.002), color=BAND_COLOR,
                                  opacity=0.55, position=(x0 + 0.5 * (lo + hi), 0.5 * (y0 + y1), 0.001))
        edges = np.array([[[x0 + e, y0, 0.003], [x0 + e, y1, 0.003]] for e in foot_edges])
        self.edges = scene.add_line_segments(f"{root}/foot_edges", edges, BLACK, thickness=0.008)

    def arrows(self, hands: np.ndarray, force: tuple[float, float]):
        """Hand force arrows: the total force shared by the hands (arrow length `ARROW_SCALE` m/N)."""
        fx, fz = force
        per = np.array([fx, 0.0, fz]) / max(len(hands), 1)
        points = np.array([[h, h + ARROW_SCALE * per] for h in hands])
        name = f"{self.root}/forces"
        if np.linalg.norm(per) < 1e-6:  # no force: a zero-length arrow draws a head only
            points[:, 1] = points[:, 0] + np.array([1e-4, 0.0, 0.0])
        self.server.scene.add_arrows(name, points, RED, shaft_radius=0.012, head_radius=0.03, head_length=0.06)


class ManifoldLane(Lane):
    """A manifold at the force of the sliders (see the module docstring)."""

    def __init__(self, server, index: int, label: str, manifold):
        from stsopt.view.posture import PostureView

        self.view = PostureView(manifold)
        super().__init__(server, index, label, self.view.robot)
        self.manifold = manifold
        self.floor(manifold.band, self.view.foot_edges)
        scene, root = server.scene, self.root
        self.com = scene.add_icosphere(f"{root}/com", radius=0.03, color=RED)
        self.zmp_inside = scene.add_cylinder(f"{root}/zmp", radius=0.035, height=0.006, color=GREEN)
        self.zmp_outside = scene.add_cylinder(f"{root}/zmp_outside", radius=0.035, height=0.006, color=RED)
        self._path_fv = None
        self.posture = None

    def hand_path(self, f_v: float) -> None:
        """The mean hand position over s in [0, 1] (at the vertical force `f_v` on a 2-D manifold)."""
        key = round(f_v, 1) if self.view.dims == 2 else 0.0
        if key == self._path_fv:
            return
        path = self.view.hand_path(f_v)
        path[:, 1] = MARKER_Y
        self.server.scene.add_spline_catmull_rom(f"{self.root}/hand_path", path, color=BLUE, thickness=0.008)
        self._path_fv = key

    def update(self, f_h: float, f_v: float = 0.0) -> None:
        """Show the manifold at the total hand force (f_h, f_v) [N]."""
        p = self.view.at(f_h, f_v)
        self.posture = p
        self.viz.display(p.q)
        cx, cz = float(p.com[0]), float(p.com[2])
        self.com.position = (cx, MARKER_Y, cz)
        drop = np.array([[[cx, MARKER_Y, cz], [cx, MARKER_Y, 0.0]]])
        self.server.scene.add_line_segments(f"{self.root}/com_drop", drop, RED, thickness=0.004)
        for marker, shown in ((self.zmp_inside, p.inside), (self.zmp_outside, not p.inside)):
            marker.position = (p.zmp, MARKER_Y, 0.003)
            marker.visible = shown
        self.arrows(p.hands, p.force)
        self.hand_path(f_v)
        if self.readout is not None:
            self.readout.content = f"**{self.label}**\n\n" + p.readout(self.manifold.band, self.view.radius)


class ReplayLane(Lane):
    """A recorded rollout at the time of the time slider (see the module docstring)."""

    def __init__(self, server, index: int, label: str, recording):
        self.recording = recording
        robot = recording.manifold.load_robot()
        super().__init__(server, index, label, robot)
        S = recording.series
        self.floor(recording.band, recording.foot_edges, x0=float(S["mid_x"][0]))
        scene, root = server.scene, self.root
        self.cop = scene.add_cylinder(f"{root}/cop", radius=0.03, height=0.008, color=ORANGE)
        self.zmp = scene.add_cylinder(f"{root}/zmp", radius=0.02, height=0.010, color=GREEN)
        self.hand_ids = [robot.frame_id(n) for n in recording.manifold.hand_frames]
        self.k = None

    def update(self, t: float) -> None:
        """Show the recording at time `t` [s] (the last step at or before it)."""
        import pinocchio as pin

        rec, S = self.recording, self.recording.series
        k = rec.index_at(t)
        self.k = k
        q = S["q"][k]
        self.viz.display(q)
        pin.framesForwardKinematics(self.robot.model, self.viz.data, q)
        hands = np.array([self.viz.data.oMf[h].translation for h in self.hand_ids])
        mid = float(S["mid_x"][k])
        cop_x, cop_y = S["cop"][k]
        self.cop.position = (mid + cop_x, MARKER_Y, 0.004)
        self.zmp.position = (mid + float(S["zmp_static"][k]), MARKER_Y, 0.005)
        self.arrows(hands, (float(S["force_x"][k]), float(S["force_z"][k])))
        if self.readout is not None:
            verdict = "success" if rec.success else ("fell" if rec.fell else "failure") + (
                f" at t = {rec.failure_time:.2f} s" if np.isfinite(rec.failure_time) else "")
            self.readout.content = "\n\n".join([
                f"**{self.label}** (M = {rec.peak:g} N, h = {rec.rise_time:g} s: {verdict})",
                f"t = {S['t'][k]:.2f} s, fx = {S['force_x'][k]:.0f} N, fz = {S['force_z'][k]:.0f} N, "
                f"s = {S['s'][k]:.3f}" + (f", s_v = {S['s_vertical'][k]:.3f}" if rec.manifold.dims == 2 else ""),
                f"CoP x {cop_x * 100:+.1f} cm (contact forces)",
                f"CoP to support edge: {S['cop_margin'][k] * 100:+.1f} cm",
                f"static ZMP x {S['zmp_static'][k] * 100:+.1f} cm (simulated state)"])


class Viewer:
    """The page: lanes of manifolds and recordings, the sliders, the readouts.

    Args:
        manifolds: (label, `Manifold`) pairs shown at the force of the sliders.
        recordings: (label, `Recording`) pairs replayed at the time of the time slider.
        host, port: where the server listens (port 0: any free port; `port` is the one bound).
        force: the initial horizontal force [N] (default: half of the largest f_max).
    """

    def __init__(self, manifolds=(), recordings=(), host: str = "127.0.0.1", port: int = 8080,
                 force: float | None = None):
        viser = _viser()
        with contextlib.redirect_stdout(io.StringIO()):  # viser's banner: `stsopt view` prints its own line
            self.server = viser.ViserServer(host=host, port=port, verbose=False, label="stsopt view")
        self.port = int(self.server.get_port())
        try:
            self._build(manifolds, recordings, force)
        except BaseException:  # a lane that cannot be built (or Ctrl-C while loading): no server left behind
            with contextlib.redirect_stdout(io.StringIO()):
                self.server.stop()
            raise

    def _build(self, manifolds, recordings, force) -> None:
        self.lock = threading.RLock()
        self.playing = threading.Event()
        self.stopped = threading.Event()
        server = self.server
        server.scene.set_up_direction("+z")
        server.scene.configure_default_lights(True, cast_shadow=False)  # shadows: 3x the frame time in software
        n = len(manifolds) + len(recordings)
        middle = 0.5 * LANE_SPACING * (n - 1)
        # from the robots' right side, the lanes in the left two thirds of the window (the panel is right)
        server.initial_camera.position = (middle + 0.2 + 0.25 * n, -2.4 - 0.9 * (n - 1), 1.0)
        server.initial_camera.look_at = (middle + 0.2 + 0.25 * n, 0.0, 0.6)
        server.scene.add_grid("/floor_grid", width=1.6 + LANE_SPACING * n, height=2.0, cell_size=0.25,
                              position=(middle, 0.0, 0.0))
        self.manifold_lanes = [ManifoldLane(server, i, label, m) for i, (label, m) in enumerate(manifolds)]
        self.replay_lanes = [ReplayLane(server, len(manifolds) + i, label, r)
                             for i, (label, r) in enumerate(recordings)]
        self.lanes = self.manifold_lanes + self.replay_lanes
        gui = server.gui
        gui.add_markdown("**stsopt view**: " + ", ".join(lane.label for lane in self.lanes))
        self.force = self.vertical = self.time = self.play = None
        if self.manifold_lanes:
            f_max = max(lane.manifold.f_max for lane in self.manifold_lanes)
            start = 0.5 * f_max if force is None else float(np.clip(force, 0.0, f_max))
            self.force = gui.add_slider("force f [N]", min=0.0, max=f_max, step=1.0, initial_value=round(start))
            self.force.on_update(lambda _: self.refresh())
            ranges = [lane.view.vertical_range for lane in self.manifold_lanes if lane.view.dims == 2]
            if ranges:
                lo, hi = min(r[0] for r in ranges), max(r[1] for r in ranges)
                self.vertical = gui.add_slider("vertical force fv [N]", min=lo, max=hi, step=1.0,
                                               initial_value=float(np.clip(0.0, lo, hi)))
                self.vertical.on_update(lambda _: self.refresh())
        if self.replay_lanes:
            duration = max(lane.recording.duration for lane in self.replay_lanes)
            start = min(float(lane.recording.series["t"][0]) for lane in self.replay_lanes)
            self.time = gui.add_slider("time t [s]", min=round(start, 2), max=round(duration, 2), step=0.01,
                                       initial_value=round(start, 2))
            self.time.on_update(lambda _: self.refresh())
            self.play = gui.add_button("play / pause")
            self.play.on_click(lambda _: self.toggle_play())
        if len(self.lanes) > 1:
            self.which = gui.add_dropdown("show", ["all, side by side"] + [lane.label for lane in self.lanes],
                                          initial_value="all, side by side")
            self.which.on_update(lambda _: self.select(self.which.value))
        for k, lane in enumerate(self.lanes):  # one folder each, the first one open
            with gui.add_folder(lane.label, expand_by_default=k == 0):
                lane.readout = gui.add_markdown("")
        self.refresh()
        self.player = threading.Thread(target=self._play_loop, name="stsopt-view-play", daemon=True)
        self.player.start()

    def refresh(self) -> None:
        """Every lane at the current force and time."""
        with self.lock, self.server.atomic():
            f_h = float(self.force.value) if self.force is not None else 0.0
            f_v = float(self.vertical.value) if self.vertical is not None else 0.0
            for lane in self.manifold_lanes:
                lane.update(f_h, f_v)
            t = float(self.time.value) if self.time is not None else 0.0
            for lane in self.replay_lanes:
                lane.update(t)

    def select(self, which: str) -> None:
        """Show every lane ("all, side by side") or only the one labelled `which`."""
        for lane in self.lanes:
            lane.show(which.startswith("all") or lane.label == which)

    def toggle_play(self) -> None:
        if self.playing.is_set():
            self.playing.clear()
        else:
            if self.time is not None and self.time.value >= self.time.max - 1e-9:
                self.time.value = self.time.min
            self.playing.set()

    def _play_loop(self) -> None:
        """While playing, advance the time slider by the wall time passed (real time), `PLAY_FPS` a second."""
        last = None
        while not self.stopped.is_set():
            if not self.playing.wait(timeout=0.2) or self.time is None:
                last = None
                continue
            now = time.monotonic()
            step = 1.0 / PLAY_FPS if last is None else now - last
            last = now
            t = min(self.time.value + step, self.time.max)
            self.time.value = round(t, 2)  # on_update refreshes the lanes
            if t >= self.time.max:
                self.playing.clear()
            time.sleep(max(0.0, 1.0 / PLAY_FPS - (time.monotonic() - now)))

    def close(self) -> None:
        """Stop the play loop and the server (idempotent)."""
        if self.stopped.is_set():
            return
        self.stopped.set()
        self.playing.clear()
        self.player.join(timeout=2.0)
        with contextlib.redirect_stdout(io.StringIO()):  # viser's "Server stopped"
            self.server.stop()
            # viser waits 1 s for its server thread; on a loaded machine the thread prints later
            thread = getattr(getattr(self.server, "_websock_server", None), "_server_thread", None)
            if thread is not None:
                thread.join(timeout=10.0)
