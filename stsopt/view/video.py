"""MP4 videos of recorded rollouts: MuJoCo offscreen rendering (`MUJOCO_GL=egl`), imageio's ffmpeg.

`rollout_video` renders a rollout recorded with `record=True` (`stsopt.sim.rollout`) from the side:
the simulated robot, the hand forces as red arrows (horizontal and vertical components), the support
band (green) and the foot edges (black) on the floor, the CoP from the contact forces (orange disc,
drawn in front of the feet at its x) and a caption with the label, t, f, s and the CoP's distance to the support edge. The
file is encoded to a temporary name in the target's folder and renamed when complete, so no partial
MP4 is ever seen. Shadows and reflections are off: 0.06 s a 640 x 480 frame instead of 0.22 s.

`sweep_video` does the same for a manifold without physics: q(s) for s from 0 to 1 and back.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: default frame rate [1/s] and size [px] (a 10 s rollout: 251 frames, 0.06-0.08 s each to render here)
FPS = 25
WIDTH, HEIGHT = 640, 480
#: arrow length per newton of hand force [m/N]
ARROW_SCALE = 1.0 / 150.0
#: the camera of the videos (`stsopt.model.mujoco.side_camera`): like the posture strip's, 20 deg
#: behind the pure side view (the arm on the camera side clear of the thigh), the robot filling the frame
CAMERA = {"lookat_x": 0.0, "lookat_z": 0.68, "distance": 2.75, "azimuth": 70.0, "elevation": -12.0}
#: the CoP, the ZMP and a strip of floor with the band and the foot edges are drawn at this y [m],
#: between the feet and the camera: the CoP's x shows, its y (about 0) would hide under the sole boxes
MARKER_Y = -0.3
#: radius of the CoP and ZMP discs [m] (readable in a 640 x 480 frame)
DISC_RADIUS = 0.04


@dataclass
class VideoStats:
    """What a video cost: frames, render and encode wall times [s], file size [bytes]."""

    frames: int
    render_time: float
    encode_time: float
    size: int


def _imageio():
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401 - the bundled ffmpeg binary
    except ImportError:
        return None
    return imageio


def video_unavailable() -> str:
    """Why videos cannot be written here ('' when they can): imageio with its ffmpeg is missing."""
    return "" if _imageio() is not None else "imageio and imageio-ffmpeg are not installed (pip install imageio-ffmpeg)"


class _Frames:
    """A MuJoCo renderer with the side camera and the marker geoms of one frame."""

    def __init__(self, sim, width: int, height: int):
        from stsopt.model.mujoco import import_mujoco, side_camera

        self.mujoco = mujoco = import_mujoco()
        self.sim = sim
        self.data = mujoco.MjData(sim.model)
        self.renderer = mujoco.Renderer(sim.model, height, width)
        flags = self.renderer.scene.flags  # without shadows and reflections: 0.06 instead of 0.22 s a frame
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self.camera = side_camera(**CAMERA)

    def add(self, geom_type, size, pos, rgba, mat=None):
        scene = self.renderer.scene
        if scene.ngeom >= scene.maxgeom:
            return None
        g = scene.geoms[scene.ngeom]
        self.mujoco.mjv_initGeom(g, geom_type, np.asarray(size, float), np.asarray(pos, float),
                                 np.eye(3).ravel() if mat is None else np.asarray(mat, float).ravel(),
                                 np.asarray(rgba, np.float32))
        scene.ngeom += 1
        return g

    def arrow(self, start: np.ndarray, end: np.ndarray, rgba=(0.85, 0.1, 0.1, 1.0), width: float = 0.022):
        mujoco = self.mujoco
        if np.linalg.norm(end - start) < 1e-4:
            return
        g = self.add(mujoco.mjtGeom.mjGEOM_ARROW, np.zeros(3), np.zeros(3), rgba)
        if g is not None:
            mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_ARROW, width, start, end)

    def floor(self, mid_x: float, band, foot_edges, cop=None):
        """The band and foot edges around x = `mid_x` on a strip of floor at y = `MARKER_Y`, and the CoP
        (x from the soles' midpoint) on it."""
        from stsopt.report.render import BAND_RGBA, EDGE_RGBA

        G = self.mujoco.mjtGeom
        lo, hi = band
        self.add(G.mjGEOM_BOX, [0.5 * (hi - lo), 0.1, 0.003], [mid_x + 0.5 * (lo + hi), MARKER_Y, 0.004], BAND_RGBA)
        for e in foot_edges:
            self.add(G.mjGEOM_BOX, [0.006, 0.1, 0.005], [mid_x + e, MARKER_Y, 0.005], EDGE_RGBA)
        if cop is not None and np.all(np.isfinite(cop)):
            self.disc(mid_x + cop[0], (1.0, 0.55, 0.0, 1.0))

    def disc(self, x: float, rgba) -> None:
        """A marker disc on the floor strip at `x` [m]."""
        self.add(self.mujoco.mjtGeom.mjGEOM_CYLINDER, [DISC_RADIUS, 0.008, 0.0], [x, MARKER_Y, 0.012], rgba)

    def render(self, qpos: np.ndarray, decorate) -> np.ndarray:
        mujoco, data = self.mujoco, self.data
        data.qpos[:] = qpos
        mujoco.mj_forward(self.sim.model, data)
        self.renderer.update_scene(data, camera=self.camera)
        decorate(self)
        return self.renderer.render().copy()

    def hand_points(self) -> list[np.ndarray]:
        from stsopt.sim.measure import hand_point

        return [hand_point(self.data, body, local) for body, local in self.sim.hand_points]

    def close(self):
        self.renderer.close()


def _caption(image: np.ndarray, lines: list[str]) -> np.ndarray:
    """`image` with `lines` of text on a white band at its top (Pillow, its default font)."""
    from PIL import Image, ImageDraw, ImageFont

    picture = Image.fromarray(image)
    draw = ImageDraw.Draw(picture)
    try:
        font = ImageFont.load_default(size=15)
    except TypeError:  # Pillow < 10.1: a fixed bitmap font
        font = ImageFont.load_default()
    draw.rectangle([0, 0, picture.width, 8 + 19 * len(lines)], fill=(255, 255, 255))
    for k, line in enumerate(lines):
        draw.text((8, 5 + 19 * k), line, fill=(20, 20, 20), font=font)
    return np.asarray(picture)


def write_mp4(path: str | Path, frames, fps: int) -> tuple[Path, float, int]:
    """Encode `frames` (an iterable of H x W x 3 uint8 arrays) to `path` (H.264, yuv420p).

    Written to a temporary name in the same folder and renamed when complete.

    Returns:
        (path, time spent in the encoder [s], number of frames).
    """
    from stsopt.files import output_mode

    imageio = _imageio()
    if imageio is None:
        raise RuntimeError(video_unavailable())
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.mp4")
    encode, count = 0.0, 0
    try:
        writer = imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7, macro_block_size=16,
                                    ffmpeg_log_level="error", pixelformat="yuv420p")
        try:
            for frame in frames:
                t0 = time.perf_counter()
                writer.append_data(frame)
                encode += time.perf_counter() - t0
                count += 1
        finally:
            t0 = time.perf_counter()
            writer.close()
            encode += time.perf_counter() - t0
        os.chmod(tmp, output_mode())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path, encode, count


def _encode(path, images, fps: int, frames, render: list[float]):
    """Encode the generated `images` into `path`, close the renderer `frames`, and report
    (path, "", VideoStats) with the render time accumulated in `render[0]` [s]."""
    try:
        out, encode, count = write_mp4(path, images, fps)
    finally:
        frames.close()
    return out, "", VideoStats(frames=count, render_time=render[0], encode_time=encode, size=out.stat().st_size)


def rollout_video(manifold, result, path: str | Path, settings=None, foot_edges=(-0.10, 0.10), fps: int = FPS,
                  width: int = WIDTH, height: int = HEIGHT) -> tuple[Path | None, str, VideoStats | None]:
    """The MP4 of a recorded rollout (see the module docstring).

    Args:
        manifold: the simulated manifold (its robot is rendered).
        result: a `RolloutResult` with its series (`rollout(..., record=True)`).
        path: the .mp4 file.
        settings: the `SimSettings` of the rollout (sole boxes).
        foot_edges: back and front foot edges from the soles' midpoint [m].

    Returns:
        (path, '', stats), or (None, why, None) when no GL stack or no encoder is available.
    """
    from stsopt.sim.mjcf import sim_model_for

    S = result.series
    if S is None or len(S["t"]) == 0:
        return None, "the rollout has no recorded series", None
    if video_unavailable():
        return None, video_unavailable(), None
    sim = sim_model_for(manifold, settings, visual=True)
    try:
        frames = _Frames(sim, width, height)
    except Exception as exc:  # noqa: BLE001 - the GL stack is optional (EGL, OSMesa): say why and go on
        return None, f"MuJoCo offscreen rendering unavailable ({type(exc).__name__}: {str(exc)[:120]})", None
    t = S["t"]
    picks = np.searchsorted(t, np.arange(t[0], t[-1] + 1e-9, 1.0 / fps), side="right") - 1
    n_hands = max(len(sim.hand_points), 1)
    fz_all = S.get("force_vertical", np.zeros_like(S["force"]))
    render = [0.0]

    def decorate(k):
        def draw(fr):
            per = np.array([S["force"][k], 0.0, fz_all[k]]) / n_hands
            fr.floor(float(S["mid_x"][k]), manifold.band, foot_edges, S["cop"][k])
            for p in fr.hand_points():
                fr.arrow(p, p + ARROW_SCALE * per)
        return draw

    def images():
        for k in picks:
            t0 = time.perf_counter()
            image = frames.render(sim.qpos(S["q"][k]), decorate(k))
            margin = S["cop_margin"][k]
            image = _caption(image, [
                f"{result.label}: M = {result.peak:g} N, h = {result.rise_time:g} s "
                f"({'success' if result.success else 'fell' if result.fell else 'failure'})",
                f"t = {t[k]:5.2f} s   f = {S['force'][k]:5.1f} N   s = {S['s'][k]:.3f}   CoP to support edge "
                + (f"{margin * 100:+.1f} cm" if np.isfinite(margin) else "-")])
            render[0] += time.perf_counter() - t0
            yield image

    return _encode(path, images(), fps, frames, render)


def sweep_video(manifold, path: str | Path, seconds: float = 4.0, fps: int = FPS, width: int = WIDTH,
                height: int = HEIGHT, label: str | None = None) -> tuple[Path | None, str, VideoStats | None]:
    """The MP4 of q(s) for s from 0 to 1 and back in `seconds`, with the static ZMP (green disc),
    the band, the foot edges, the hand force arrows of f = s f_max and a caption (s, f, the ZMP's distance to the band edge)."""
    from stsopt.model.mujoco import build_mujoco
    from stsopt.view.posture import PostureView

    if video_unavailable():
        return None, video_unavailable(), None
    view = PostureView(manifold)
    mj = build_mujoco(view.robot)
    try:
        frames = _Frames(mj, width, height)
    except Exception as exc:  # noqa: BLE001 - the GL stack is optional
        return None, f"MuJoCo offscreen rendering unavailable ({type(exc).__name__}: {str(exc)[:120]})", None
    n = max(2, round(seconds * fps))
    phase = np.linspace(0.0, 2.0, n)
    forces = manifold.f_max * np.where(phase <= 1.0, phase, 2.0 - phase)
    render = [0.0]

    def images():
        for f in forces:
            t0 = time.perf_counter()
            p = view.at(float(f))

            def draw(fr, p=p):
                fr.floor(0.0, manifold.band, view.foot_edges)
                fr.disc(p.zmp, (0.0, 0.45, 0.05, 1.0) if p.inside else (0.85, 0.1, 0.1, 1.0))
                per = np.array([p.force[0], 0.0, p.force[1]]) / max(len(p.hands), 1)
                for h in p.hands:
                    fr.arrow(h, h + ARROW_SCALE * per)

            image = frames.render(mj.qpos(p.q), draw)
            s = p.s if isinstance(p.s, tuple) else (p.s,)
            image = _caption(image, [f"{label or manifold.label}: q(s) for f = s f_max",
                                     f"s = {', '.join(f'{v:.3f}' for v in s)}   f = {f:5.1f} N   ZMP to band edge "
                                     f"{round(p.margin * 100, 1) + 0.0:+.1f} cm"])
            render[0] += time.perf_counter() - t0
            yield image

    return _encode(path, images(), fps, frames, render)
