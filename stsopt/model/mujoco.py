"""MuJoCo model of a problem's robot, from the same URDF as the Pinocchio model.

The one place where stsopt builds MuJoCo models: rendering
(`stsopt.report.render`) compiles `scene_spec` as it is, the simulation
(`stsopt.sim.mjcf`) adds its sole boxes, options and servos to the same
`scene_spec` before compiling it with `compile_scene`.

Joints are mapped to Pinocchio by name; the free-flyer root becomes a MuJoCo
free joint on the root link, which restores the root link's mass (MuJoCo fuses
a fixed-base root into the world) and gives the exact Pinocchio mass and CoM.
Quaternions: Pinocchio stores (x, y, z, w), MuJoCo (w, x, y, z).
"""

from __future__ import annotations

import os
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stsopt.errors import RobotError
from stsopt.model.robot import Robot

#: name of the floor geom of every scene
FLOOR_NAME = "stsopt_floor"
#: sliding, torsional and rolling friction of the floor (MuJoCo's defaults)
FLOOR_FRICTION = (1.0, 0.005, 0.0001)
#: mass [kg] and principal inertia [kg m^2] given to a massless moving subtree (MuJoCo refuses a
#: moving body without mass; Romeo's fingers are massless links on joints in its URDF)
MASSLESS_MASS = 1e-6
MASSLESS_INERTIA = 1e-9


def import_mujoco():
    """Import MuJoCo, with the headless EGL back-end on Linux unless the user chose one.

    MuJoCo reads `$MUJOCO_GL` once, when it is imported: the variable is set for that import only, so
    the caller's environment (and what its child processes inherit) is left as it was.
    """
    with _IMPORT_LOCK:  # threads (Dask's) import it at once: the first sets the variable, the rest wait
        first = "mujoco" not in sys.modules
        chosen = "MUJOCO_GL" in os.environ
        if first and not chosen and sys.platform.startswith("linux"):  # elsewhere MuJoCo refuses "egl"
            os.environ["MUJOCO_GL"] = "egl"
        try:
            import mujoco
        finally:
            if first and not chosen:
                os.environ.pop("MUJOCO_GL", None)
    return mujoco


_IMPORT_LOCK = threading.Lock()


@dataclass
class MujocoRobot:
    """A compiled MuJoCo model with the Pinocchio -> MuJoCo configuration map.

    Attributes:
        model: `mujoco.MjModel`.
        qpos_of_pin: list of (Pinocchio `idx_q`, MuJoCo `qposadr`) for the one-dof joints.
        root_body: name of the body carrying the free joint.
    """

    model: object
    qpos_of_pin: list[tuple[int, int]]
    root_body: str

    def qpos(self, q_pin: np.ndarray) -> np.ndarray:
        """MuJoCo `qpos` for a Pinocchio configuration (root + joints by name)."""
        return qpos_from_pin(self.model.qpos0, self.qpos_of_pin, q_pin)


def qpos_from_pin(qpos0: np.ndarray, qpos_of_pin: list[tuple[int, int]], q_pin: np.ndarray) -> np.ndarray:
    """MuJoCo `qpos` of a Pinocchio configuration.

    Root position, quaternion (x, y, z, w) -> (w, x, y, z), one-dof joints
    through `qpos_of_pin`; every other entry is taken from `qpos0`.
    """
    qpos = np.array(qpos0, dtype=float)
    qpos[0:3] = q_pin[0:3]
    x, y, z, w = q_pin[3:7]
    qpos[3:7] = (w, x, y, z)
    for iq, adr in qpos_of_pin:
        qpos[adr] = q_pin[iq]
    return qpos


def pin_from_qpos(q_default: np.ndarray, qpos_of_pin: list[tuple[int, int]], qpos: np.ndarray) -> np.ndarray:
    """Pinocchio configuration of a MuJoCo `qpos` (inverse of `qpos_from_pin`)."""
    q = np.array(q_default, dtype=float)
    q[0:3] = qpos[0:3]
    w, x, y, z = qpos[3:7]
    q[3:7] = (x, y, z, w)
    for iq, adr in qpos_of_pin:
        q[iq] = qpos[adr]
    return q


def urdf_text(robot: Robot) -> str:
    """The robot's URDF with its `package://` mesh paths made absolute."""
    if not robot.urdf_path or not Path(robot.urdf_path).is_file():
        raise RobotError(f"robot.name = {robot.name!r}: the example-robot-data URDF was not found")
    text = Path(robot.urdf_path).read_text()
    return text.replace("package://example-robot-data/robots/", robot.package_root.rstrip("/") + "/")


def root_link_name(robot: Robot) -> str:
    """The link the free-flyer root joint carries (its first body frame)."""
    for frame in robot.model.frames:
        if frame.parentJoint == 1 and frame.type == robot.pin.FrameType.BODY:
            return frame.name
    raise RobotError(f"{robot.name}: no body frame on the root joint")


def robot_spec(robot: Robot, visual: bool):
    """`MjSpec` of the robot's URDF with a free joint on its root link.

    Returns:
        (spec, name of the root body).
    """
    mujoco = import_mujoco()
    try:
        spec = mujoco.MjSpec.from_string(urdf_text(robot))
    except ValueError as exc:  # MuJoCo raises ValueError with the parser's message
        raise RobotError(f"robot.name = {robot.name!r}: MuJoCo cannot read its URDF ({exc})") from None
    spec.compiler.discardvisual = not visual
    root = root_link_name(robot)
    body = spec.body(root)
    if body is None:
        raise RobotError(f"MuJoCo model of {robot.name} has no body {root!r} for the free joint")
    body.add_freejoint()
    return spec, root


def _subtree_mass(body) -> float:
    return float(body.mass) + sum(_subtree_mass(child) for child in body.bodies)


def massless_moving_bodies(spec) -> list:
    """Bodies on a joint whose whole subtree has no mass (MuJoCo cannot compile them)."""
    return [b for b in spec.bodies if b.name != "world" and len(b.joints) and _subtree_mass(b) < MASSLESS_MASS / 10]


def give_massless_bodies_mass(spec) -> list[str]:
    """Give every massless moving body (`massless_moving_bodies`) `MASSLESS_MASS` and `MASSLESS_INERTIA`;
    returns the names of their joints (the simulation adds armature to them)."""
    joints = []
    for body in massless_moving_bodies(spec):
        body.mass = MASSLESS_MASS
        body.fullinertia = [MASSLESS_INERTIA] * 3 + [0.0] * 3
        body.explicitinertial = True
        joints += [j.name for j in body.joints]
    return joints


def add_sky(spec) -> None:
    """A white-to-grey gradient sky (rendering only)."""
    mujoco = import_mujoco()
    spec.add_texture(name="stsopt_sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, rgb1=[1.0, 1.0, 1.0],
                     rgb2=[0.80, 0.84, 0.90], width=64, height=64)


def set_render_lighting(spec) -> None:
    """Headlight and an offscreen framebuffer large enough for the renderer [px]."""
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.55, 0.55, 0.55]
    spec.visual.global_.offwidth = 1600
    spec.visual.global_.offheight = 1200


def scene_spec(robot: Robot, visual: bool = True, friction=FLOOR_FRICTION):
    """`MjSpec` of the robot standing on a floor, before compilation.

    The robot's own geometry never collides: with `visual` it is kept, without
    collisions, to be rendered (and a sky and the render lighting are added);
    without `visual` it is deleted with its meshes. The floor is a plane
    named `FLOOR_NAME`, 5 m x 5 m each side of the origin, lit by one light.

    Args:
        robot: Pinocchio robot (its URDF is read).
        visual: keep the visual meshes and add a sky (for rendering).
        friction: (sliding, torsional, rolling) friction of the floor.

    Returns:
        (spec, name of the root body).
    """
    mujoco = import_mujoco()
    spec, root = robot_spec(robot, visual)
    give_massless_bodies_mass(spec)
    for geom in list(spec.geoms):
        if visual:
            geom.contype = 0
            geom.conaffinity = 0
        else:
            spec.delete(geom)
    if not visual:
        for mesh in list(spec.meshes):
            spec.delete(mesh)
    spec.worldbody.add_geom(name=FLOOR_NAME, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5.0, 5.0, 0.05],
                            friction=list(friction), contype=1, conaffinity=1, rgba=[0.82, 0.84, 0.86, 1.0])
    spec.worldbody.add_light(pos=[0.5, -1.5, 3.0], dir=[-0.2, 0.5, -1.0], diffuse=[0.7, 0.7, 0.7])
    if visual:
        add_sky(spec)
        set_render_lighting(spec)
    return spec, root


def compile_scene(robot: Robot, spec, root: str) -> MujocoRobot:
    """Compile a `scene_spec` and map the robot's one-dof joints to their `qpos` entries."""
    mujoco = import_mujoco()
    try:
        model = spec.compile()
    except ValueError as exc:  # MuJoCo's compiler error (e.g. a body it cannot simulate)
        raise RobotError(f"robot.name = {robot.name!r}: MuJoCo cannot compile its model "
                         f"({' '.join(str(exc).split())})") from None
    pairs = []
    for jid in range(2, robot.model.njoints):
        name = robot.model.names[jid]
        if robot.model.joints[jid].nq != 1:
            continue
        mj_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if mj_id < 0:
            raise RobotError(f"joint {name!r} of {robot.name} is missing from the MuJoCo model")
        pairs.append((int(robot.model.joints[jid].idx_q), int(model.jnt_qposadr[mj_id])))
    return MujocoRobot(model=model, qpos_of_pin=pairs, root_body=root)


def build_mujoco(robot: Robot, visual: bool = True) -> MujocoRobot:
    """The robot on the floor, compiled (`scene_spec` then `compile_scene`)."""
    spec, root = scene_spec(robot, visual)
    return compile_scene(robot, spec, root)


def side_camera(lookat_z: float = 0.62, distance: float = 2.7, azimuth: float = 90.0, elevation: float = -5.0,
                lookat_x: float = 0.0):
    """Free camera looking at the robot from its right side: x to the right (forward), z up.

    Args:
        lookat_z: height of the point looked at, above the origin [m].
        distance: distance from that point [m].
        azimuth: [deg] 90 looks along +y (a pure side view); less turns the camera towards the robot's
            back, so that the arms on the camera side stand clear of the thighs.
        elevation: [deg] negative looks down on the floor.
        lookat_x: forward position of the point looked at [m].

    Returns:
        a `mujoco.MjvCamera`.
    """
    mujoco = import_mujoco()
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = [lookat_x, 0.0, lookat_z]
    camera.distance = distance
    camera.azimuth = azimuth
    camera.elevation = elevation
    return camera
