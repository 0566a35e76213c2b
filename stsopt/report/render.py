"""Side views of the robot along a manifold, rendered with MuJoCo (stick-figure fallback).

The robot's meshes are rendered offscreen (`stsopt.model.mujoco.build_mujoco`,
`side_camera`); where rendering is unavailable a stick figure is drawn instead.

Markers, drawn in front of the robot (y = `MARKER_Y`) so that they are not hidden in its legs: CoM
(red sphere), static ZMP at the own force (dark green disc) on a strip of floor that shows the support
band (light green) and the foot edges (black bars), and the path of the hands over s (blue tube).
The camera (`CAMERA`) frames the robot from its soles to its head, 20 deg behind the pure side view.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stsopt.manifold.manifold import Manifold
from stsopt.analysis.evaluate import evaluate_dense, static_zmp

#: the camera of the posture strip (`stsopt.model.mujoco.side_camera`): 20 deg behind the pure side
#: view, so that the arm on the camera side stands clear of the thigh, slightly from above, so that
#: the floor markers show, and framed on the robot from the soles to the head
CAMERA = {"lookat_x": 0.0, "lookat_z": 0.72, "distance": 2.6, "azimuth": 70.0, "elevation": -12.0}
#: the markers are drawn at this y [m], between the robot and the camera (at their own y they hide in
#: the legs and hands), on a strip of floor with the band and the foot edges
MARKER_Y = -0.3
#: marker sizes [m], readable at a glance in a 420 x 560 tile: CoM sphere radius, ZMP disc radius,
#: hand path tube radius
COM_RADIUS, ZMP_RADIUS, PATH_RADIUS = 0.045, 0.04, 0.02
#: colours (RGBA 0-1): the band strip light green, the ZMP disc dark green, the foot edges black
BAND_RGBA, ZMP_RGBA, EDGE_RGBA = (0.45, 0.85, 0.45, 0.9), (0.0, 0.45, 0.05, 1.0), (0.05, 0.05, 0.05, 1.0)


@dataclass
class PostureViews:
    """Images of the robot at several values of s.

    Attributes:
        s: the values of s.
        images: one RGB array (H x W x 3, uint8) per s, or None for the stick figure.
        method: `"mujoco"` (meshes rendered offscreen) or `"stick"`.
        reason: why the fallback was used ('' for mujoco).
        com: world CoM at each s (N x 3) [m].
        zmp: static ZMP x at each s under its own force, f = s f_max (N) [m].
        hand_path: path of the first hand over s in [0, 1] (M x 3) [m].
        joints_xz: per s, the world positions of the joints (stick figure) [m].
    """

    s: np.ndarray
    images: list
    method: str
    reason: str
    com: np.ndarray
    zmp: np.ndarray
    hand_path: np.ndarray
    joints_xz: list


def _geometry(manifold: Manifold, s: np.ndarray):
    dense = evaluate_dense(manifold, s)
    zmp = static_zmp(manifold, dense, s * manifold.f_max)
    path_s = np.linspace(0.0, 1.0, 41)
    path = evaluate_dense(manifold, path_s)["hands"][:, 0, :]  # first hand
    return dense, zmp, path


def _stick_joints(manifold: Manifold, q_all: np.ndarray) -> list[np.ndarray]:
    import pinocchio as pin

    robot = manifold.load_robot()
    data = robot.model.createData()
    out = []
    for q in q_all:
        pin.forwardKinematics(robot.model, data, q)
        out.append(np.array([[data.oMi[j].translation for j in range(1, robot.model.njoints)]])[0])
    return out


def render_postures(manifold: Manifold, s_values=(0.0, 0.25, 0.5, 0.75, 1.0), width: int = 420,
                    height: int = 560, force_stick: bool = False) -> PostureViews:
    """Render the robot from the side at `s_values` (MuJoCo if possible)."""
    s = np.asarray(s_values, dtype=float)
    dense, zmp, path = _geometry(manifold, s)
    joints = _stick_joints(manifold, dense["q"])
    if force_stick:
        return PostureViews(s, [None] * len(s), "stick", "stick figure requested", dense["com"], zmp, path, joints)
    try:
        images = _mujoco_images(manifold, dense, zmp, path, width, height)
    except Exception as exc:  # any failure of the GL stack: fall back, and say why
        reason = f"MuJoCo offscreen rendering unavailable ({type(exc).__name__}: {str(exc)[:120]})"
        return PostureViews(s, [None] * len(s), "stick", reason, dense["com"], zmp, path, joints)
    return PostureViews(s, images, "mujoco", "", dense["com"], zmp, path, joints)


def _mujoco_images(manifold, dense, zmp, path, width, height):
    from stsopt.model.mujoco import build_mujoco, import_mujoco, side_camera

    mujoco = import_mujoco()
    robot = manifold.load_robot()
    mj = build_mujoco(robot)
    model = mj.model
    data = mujoco.MjData(model)
    renderer = mujoco.Renderer(model, height, width)
    camera = side_camera(**CAMERA)
    lo, hi = manifold.band
    edges = manifold.payload.get("problem", {}).get("zmp", {}).get("foot_edges") or (-0.10, 0.10)
    foot_edges = (float(edges[0]), float(edges[1]))
    images = []
    for k, q in enumerate(dense["q"]):
        data.qpos[:] = mj.qpos(q)
        mujoco.mj_forward(model, data)
        renderer.update_scene(data, camera=camera)
        scene = renderer.scene

        def add(geom_type, size, pos, rgba, mat=np.eye(3)):
            if scene.ngeom >= scene.maxgeom:
                return None
            g = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(g, geom_type, np.asarray(size, float), np.asarray(pos, float),
                                np.asarray(mat, float).ravel(), np.asarray(rgba, np.float32))
            scene.ngeom += 1
            return g

        strip = [0.5 * (lo + hi), MARKER_Y, 0.004]
        add(mujoco.mjtGeom.mjGEOM_BOX, [0.5 * (hi - lo), 0.1, 0.003], strip, BAND_RGBA)
        for edge in foot_edges:
            add(mujoco.mjtGeom.mjGEOM_BOX, [0.006, 0.1, 0.005], [edge, MARKER_Y, 0.005], EDGE_RGBA)
        com = dense["com"][k]
        add(mujoco.mjtGeom.mjGEOM_SPHERE, [COM_RADIUS, 0, 0], [com[0], MARKER_Y, com[2]], [0.9, 0.1, 0.1, 1])
        add(mujoco.mjtGeom.mjGEOM_CYLINDER, [ZMP_RADIUS, 0.008, 0], [zmp[k], MARKER_Y, 0.012], ZMP_RGBA)
        for a, b in zip(path[:-1], path[1:]):
            g = add(mujoco.mjtGeom.mjGEOM_CAPSULE, [PATH_RADIUS, 0, 0], [0, 0, 0], [0.1, 0.35, 1.0, 1])
            if g is not None:
                mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, PATH_RADIUS,
                                     np.array([a[0], MARKER_Y, a[2]]), np.array([b[0], MARKER_Y, b[2]]))
        images.append(renderer.render().copy())
    renderer.close()
    return images
