"""The PyBullet engine (`SimSettings.engine = "pybullet"`): the same simulation as MuJoCo's, in Bullet.

Why PyBullet (and not Drake): it reads the example-robot-data URDF as it is
(Drake reads no STL meshes), and its default joint motors can be switched
off and replaced by explicit torques, so the servo model can be made the
same as MuJoCo's. The model, from the same URDF as Pinocchio's:

- floating base; visual and collision geometry dropped, one box per sole
  (`SimSettings.sole_size`, its bottom face on the sole frame) the only
  colliding geometry, on a plane; sole friction `SimSettings.friction`, floor
  1.0 (Bullet multiplies the two; MuJoCo takes the larger: both give
  `friction`); no rolling or spinning friction (MuJoCo: torsional 0.005,
  rolling 1e-4); Bullet's default link damping (0.04) off;
- inertias from the URDF (`URDF_USE_INERTIA_FROM_FILE`), links without
  one get 1e-6 kg as in MuJoCo;
- servos: Bullet's velocity motors get force 0 and are replaced by explicit
  PD torques `kp (q_ref - q) - (kv + d) qdot` computed every step with the gains
  of `SimSettings.gains` (`d`: the URDF joint damping, which MuJoCo also applies),
  `q_ref` clipped to the joint limits as MuJoCo's `ctrlrange`; the URDF joint
  friction (MuJoCo's `frictionloss`) is a velocity motor at zero speed whose
  force is that friction (Bullet's motors are solved as constraints, like
  MuJoCo's dry friction);
- an explicit PD servo diverges when `(kv + d) dt / I > 2` or `kp dt^2 / I > 4`
  (`I`: the joint's diagonal of the Pinocchio mass matrix at the default
  posture; MuJoCo's implicitfast integrator treats kv implicitly and does not
  have the first limit). Such joints (Talos's grippers: I = 1.2e-3 kg m^2) are
  locked at their default angle (`BulletModel.locked`);
- the human force: `applyExternalForce` at the hand frames, in world coordinates;
- the CoP from Bullet's contact normal forces (`getContactPoints`).

`SimSettings.integrator` and `impratio` are MuJoCo's and ignored here; mass
perturbations (`mass_scale`, `com_shift`) are not implemented (refused).
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stsopt.lru import LRUCache
from stsopt.manifold.manifold import Manifold
from stsopt.model.mujoco import MASSLESS_INERTIA, MASSLESS_MASS, root_link_name, urdf_text
from stsopt.model.feet import robot_feet
from stsopt.model.robot import Robot
from stsopt.sim.adapt import SOLE_THICKNESS, SoleBox, fitted, sole_box, with_servo_gains
from stsopt.sim.human import SimulationError
from stsopt.sim.measure import Measurement, convex_hull, pitch_of, polygon_margin
from stsopt.sim.mjcf import MODEL_CACHE_SIZE, joint_classes
from stsopt.sim.settings import SimSettings

#: fastest joint or base speed [rad/s, m/s] of a sound simulation (as `stsopt.sim.mujoco_world.MAX_SPEED`)
MAX_SPEED = 100.0
GRAVITY = 9.81


@contextlib.contextmanager
def _quiet_stdout():
    """Bullet's C code prints its build time at import (stderr) and `argv[0]=` at connection (stdout):
    keep them off the terminal (file descriptors 1 and 2 go to /dev/null meanwhile)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
        yield
    finally:
        for fd, copy in zip((1, 2), saved):
            os.dup2(copy, fd)
            os.close(copy)


def import_pybullet():
    """The `pybullet` module, or a one-line error saying how to install it."""
    try:
        with _quiet_stdout():
            import pybullet
    except ImportError:
        raise SimulationError("engine pybullet needs the PyBullet package: pip install 'stsopt[pybullet]'") from None
    return pybullet


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _rpy_matrix(rpy) -> np.ndarray:
    r, p, y = rpy
    return _rotation(np.array([0, 0, 1.0]), y) @ _rotation(np.array([0, 1.0, 0]), p) @ _rotation(np.array([1.0, 0, 0]), r)


def _matrix_rpy(R: np.ndarray) -> tuple[float, float, float]:
    return (math.atan2(R[2, 1], R[2, 2]), math.atan2(-R[2, 0], math.hypot(R[2, 1], R[2, 2])),
            math.atan2(R[1, 0], R[0, 0]))


def _floats(text: str | None, default) -> np.ndarray:
    return np.array([float(v) for v in text.split()]) if text else np.array(default, dtype=float)


def bullet_urdf(robot: Robot, soles: dict[str, tuple[np.ndarray, np.ndarray]], half: np.ndarray,
                locked: dict[str, float]) -> str:
    """The robot's URDF for Bullet: no visual or collision geometry, one box per sole, `locked` joints fixed.

    Args:
        robot: the Pinocchio robot (its URDF is read).
        soles: URDF link name -> (position, rotation) of the sole frame in that link.
        half: half sizes of the sole boxes [m].
        locked: joint name -> the angle it is locked at [rad].
    """
    root = ET.fromstring(urdf_text(robot))
    for link in root.findall("link"):
        for child in list(link):
            if child.tag in ("visual", "collision"):
                link.remove(child)
        if link.find("inertial") is None:
            inertial = ET.SubElement(link, "inertial")
            ET.SubElement(inertial, "mass", value=repr(MASSLESS_MASS))
            ET.SubElement(inertial, "inertia", ixx=repr(MASSLESS_INERTIA), iyy=repr(MASSLESS_INERTIA),
                          izz=repr(MASSLESS_INERTIA), ixy="0", ixz="0", iyz="0")
        if link.get("name") in soles:
            position, rotation = soles[link.get("name")]
            centre = position + rotation @ np.array([0.0, 0.0, half[2]])
            collision = ET.SubElement(link, "collision", name=f"stsopt_sole_{link.get('name')}")
            ET.SubElement(collision, "origin", xyz=" ".join(map(repr, centre.tolist())),
                          rpy=" ".join(map(repr, _matrix_rpy(rotation))))
            geometry = ET.SubElement(collision, "geometry")
            ET.SubElement(geometry, "box", size=" ".join(map(repr, (2 * half).tolist())))
    for joint in root.findall("joint"):
        name = joint.get("name")
        if name not in locked:
            continue
        origin = joint.find("origin")
        if origin is None:
            origin = ET.SubElement(joint, "origin")
        axis = joint.find("axis")
        R = _rpy_matrix(_floats(origin.get("rpy"), [0, 0, 0])) @ _rotation(
            _floats(axis.get("xyz") if axis is not None else None, [1, 0, 0]), locked[name])
        origin.set("rpy", " ".join(map(repr, _matrix_rpy(R))))
        joint.set("type", "fixed")
    return ET.tostring(root, encoding="unicode")


@dataclass
class BulletModel:
    """A robot prepared for PyBullet; its physics client is made lazily, once per process.

    Attributes:
        robot: the Pinocchio `Robot`.
        urdf: the URDF text Bullet loads (`bullet_urdf`).
        settings: the settings the model was built with.
        hand_frames: the Pinocchio frames where the human force acts.
        joints: the one-dof joints with a servo (Pinocchio names, in model order).
        locked: joints locked at their default angle (explicit servo unstable at this step).
        gains: (kp, kv + URDF damping) per servoed joint.
        limits: (lower, upper) of each servoed joint's target [rad].
        friction: URDF friction of each servoed joint [N m].
        effort: torque limit of each servoed joint [N m] (inf: none).
        sole_links, sole_poses: URDF link of each sole frame and the frame's (position, rotation) in it.
        hand_links, hand_points: URDF link of each hand frame and the frame's position in it [m].
        root_link: the URDF root link (the floating base).
        sole_half: half sizes of the sole boxes [m].
        mass: total mass of the Bullet model [kg] (set when its client is made).
    """

    robot: Robot
    urdf: str
    settings: SimSettings
    hand_frames: list[str]
    joints: list[str]
    locked: dict[str, float]
    gains: np.ndarray
    limits: np.ndarray
    friction: np.ndarray
    effort: np.ndarray
    sole_links: list[str]
    sole_poses: list[tuple[np.ndarray, np.ndarray]]
    hand_links: list[str]
    hand_points: list[np.ndarray]
    root_link: str
    sole_half: np.ndarray
    mass: float = 0.0
    _client: dict = field(default_factory=dict, repr=False)

    def world(self, joints: list[str]) -> BulletWorld:
        """A world of this model with these active joints (the worlds of a process share one body)."""
        return BulletWorld(self, self.client(), joints)

    def client(self) -> BulletClient:
        """This process's loaded Bullet scene (made at the first call in each process)."""
        pid = os.getpid()
        if pid not in self._client:
            self._client.clear()
            self._client[pid] = BulletClient(self)
            self.mass = self._client[pid].mass
        return self._client[pid]


class BulletClient:
    """One PyBullet physics client (DIRECT) with the floor and the robot loaded and their maps."""

    def __init__(self, model: BulletModel):
        pb = import_pybullet()
        from pybullet_utils.bullet_client import BulletClient as Client

        self.pb, self.model = pb, model
        with _quiet_stdout():
            self.p = p = Client(connection_mode=pb.DIRECT)
        settings = model.settings
        p.setGravity(0.0, 0.0, -GRAVITY)
        p.setPhysicsEngineParameter(fixedTimeStep=settings.timestep, numSubSteps=0, deterministicOverlappingPairs=1)
        plane = p.createCollisionShape(pb.GEOM_PLANE)
        self.floor = p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=plane)
        p.changeDynamics(self.floor, -1, lateralFriction=1.0, restitution=0.0, rollingFriction=0.0,
                         spinningFriction=0.0)
        with tempfile.TemporaryDirectory(prefix="stsopt-bullet-") as folder:
            path = Path(folder) / "robot.urdf"
            path.write_text(model.urdf)
            self.body = p.loadURDF(str(path), useFixedBase=False,
                                   flags=pb.URDF_USE_INERTIA_FROM_FILE)
        link_of, joint_of = {}, {}
        for j in range(p.getNumJoints(self.body)):
            info = p.getJointInfo(self.body, j)
            joint_of[info[1].decode()] = j
            link_of[info[12].decode()] = j
        link_of[model.root_link] = -1
        missing = [n for n in model.joints if n not in joint_of]
        if missing:
            raise SimulationError(f"joints {', '.join(missing)} of {model.robot.name} are missing from the Bullet model")
        self.joint_index = [joint_of[n] for n in model.joints]
        self.sole_links = [link_of[n] for n in model.sole_links]
        self.hand_links = [link_of[n] for n in model.hand_links]
        self.links = list(range(p.getNumJoints(self.body)))
        for link in [-1, *self.links]:
            p.changeDynamics(self.body, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                             activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING)
        for link in self.sole_links:
            p.changeDynamics(self.body, link, lateralFriction=settings.friction, restitution=0.0,
                             rollingFriction=0.0, spinningFriction=0.0)
        self.masses = np.array([p.getDynamicsInfo(self.body, link)[0] for link in [-1, *self.links]])
        self.mass = float(self.masses.sum())
        info = p.getDynamicsInfo(self.body, -1)
        self.base_inertial = (np.array(info[3]), np.array(info[4]))  # CoM frame in the root link frame
        # velocity motors: zero force on every joint, the URDF friction on the servoed ones (dry friction)
        p.setJointMotorControlArray(self.body, self.links, pb.VELOCITY_CONTROL, targetVelocities=[0.0] * len(self.links),
                                    forces=[0.0] * len(self.links))
        p.setJointMotorControlArray(self.body, self.joint_index, pb.VELOCITY_CONTROL,
                                    targetVelocities=[0.0] * len(self.joint_index), forces=model.friction.tolist())


def _pose(position, quaternion) -> tuple[np.ndarray, np.ndarray]:
    """(position, rotation matrix) of a PyBullet pose (quaternion x, y, z, w)."""
    x, y, z, w = quaternion
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    return np.asarray(position, dtype=float), R


class BulletWorld:
    """The `World` protocol (`stsopt.sim.engine`) on a `BulletClient`."""

    def __init__(self, model: BulletModel, client: BulletClient, joints: list[str]):
        self.model, self.client = model, client
        self.p, self.pb, self.body = client.p, client.pb, client.body
        self.timestep = float(model.settings.timestep)
        index = {n: k for k, n in enumerate(model.joints)}
        missing = [n for n in joints if n not in index]
        if missing:
            raise SimulationError(f"active joints {', '.join(missing)} are locked or missing in the Bullet model "
                                  f"(locked: {', '.join(model.locked) or 'none'})")
        self.active = np.array([index[n] for n in joints], dtype=int)
        self.q_ref = np.zeros(len(model.joints))
        self.kp, self.kv = model.gains[:, 0], model.gains[:, 1]
        self.lo, self.hi = model.limits[:, 0], model.limits[:, 1]
        self.force = None
        robot = model.robot
        self.idx_q = np.array([robot.model.joints[robot.joint_id(n)].idx_q for n in model.joints], dtype=int)

    @property
    def native(self):
        return self

    # -- state ---------------------------------------------------------------------------------------
    def _joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        states = self.p.getJointStates(self.body, self.client.joint_index)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def _root_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(position, rotation) of the root link's URDF frame (Bullet gives its CoM frame)."""
        pos, quat = self.p.getBasePositionAndOrientation(self.body)
        p_com, R = _pose(pos, quat)
        c, _ = self.client.base_inertial
        _, R_local = _pose(np.zeros(3), self.client.base_inertial[1])
        R_link = R @ R_local.T
        return p_com - R_link @ c, R_link

    def reset(self, q: np.ndarray) -> None:
        p = self.p
        c, orn_local = self.client.base_inertial
        _, R_local = _pose(np.zeros(3), orn_local)
        _, R_link = _pose(np.zeros(3), q[3:7])
        R_com = R_link @ R_local
        p_com = np.asarray(q[0:3]) + R_link @ c
        p.resetBasePositionAndOrientation(self.body, p_com.tolist(), _quaternion(R_com))
        p.resetBaseVelocity(self.body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        for k, j in enumerate(self.client.joint_index):
            p.resetJointState(self.body, j, float(q[self.idx_q[k]]), 0.0)
        self.q_ref = np.array(q[self.idx_q], dtype=float)
        self.force = None

    def targets(self) -> np.ndarray:
        return self.q_ref[self.active].copy()

    def set_targets(self, values: np.ndarray) -> None:
        self.q_ref[self.active] = values

    def set_hand_force(self, force: np.ndarray | None) -> None:
        self.force = None if force is None else np.asarray(force, dtype=float)

    def hand_positions(self) -> np.ndarray:
        """World positions of the hand frames (n_hands x 3) [m]."""
        return np.array([self._link_point(link, point) for link, point in
                         zip(self.client.hand_links, self.model.hand_points)])

    def _link_frame(self, link: int) -> tuple[np.ndarray, np.ndarray]:
        if link == -1:
            return self._root_pose()
        state = self.p.getLinkState(self.body, link, computeForwardKinematics=1)
        return _pose(state[4], state[5])

    def _link_point(self, link: int, point: np.ndarray) -> np.ndarray:
        position, R = self._link_frame(link)
        return position + R @ point

    def step(self) -> None:
        p, pb = self.p, self.pb
        q, qd = self._joint_states()
        tau = self.kp * (np.clip(self.q_ref, self.lo, self.hi) - q) - self.kv * qd
        tau = np.clip(tau, -self.model.effort, self.model.effort)
        p.setJointMotorControlArray(self.body, self.client.joint_index, pb.TORQUE_CONTROL, forces=tau.tolist())
        if self.force is not None:
            for link, position in zip(self.client.hand_links, self.hand_positions()):
                p.applyExternalForce(self.body, link, self.force.tolist(), position.tolist(), pb.WORLD_FRAME)
        p.stepSimulation()

    def measure(self) -> Measurement:
        p, model, client = self.p, self.model, self.client
        fz_soles = np.zeros(len(client.sole_links))
        moment, total = np.zeros(2), 0.0
        for contact in p.getContactPoints(bodyA=self.body, bodyB=client.floor):
            link = contact[3]
            if link not in client.sole_links:
                continue
            # force on the robot: normal (contactNormalOnB points from the floor to the robot) and friction
            fz = (contact[9] * contact[7][2] + contact[10] * contact[11][2] + contact[12] * contact[13][2])
            total += fz
            moment += fz * np.asarray(contact[6][:2])
            fz_soles[client.sole_links.index(link)] += fz
        cop = moment / total if total > 1e-9 else np.full(2, np.nan)
        hx, hy, hz = model.sole_half
        local = np.array([[sx * hx, sy * hy, -hz] for sx in (-1, 1) for sy in (-1, 1)])
        corners, centres, tilts = [], [], []
        for link, (position, rotation) in zip(client.sole_links, model.sole_poses):
            frame_p, frame_R = self._link_frame(link)
            R = frame_R @ rotation
            centre = frame_p + frame_R @ position + R @ np.array([0.0, 0.0, hz])
            corners.append(centre + local @ R.T)
            centres.append(centre[:2])
            tilts.append(math.acos(min(1.0, float(R[2, 2]))))
        corners = np.array(corners)
        soles_xy = np.array(centres)
        polygon = convex_hull(corners[:, :, :2].reshape(-1, 2))
        root_p, root_R = self._root_pose()
        com = self._com()
        return Measurement(
            cop=cop, fz_total=float(total), fz_soles=fz_soles,
            cop_margin=polygon_margin(cop, polygon) if total > 0 else -math.inf,
            soles_xy=soles_xy, mid=np.array([float(np.mean(soles_xy[:, 0])), float(np.mean(soles_xy[:, 1]))]),
            sole_tilt=max(tilts), sole_lift=float(np.max(corners[:, :, 2].mean(axis=1))),
            base_z=float(root_p[2]), pitch=pitch_of(root_R), hands=self.hand_positions(), com_x=float(com[0]))

    def _com(self) -> np.ndarray:
        """Whole-body CoM from Bullet's link CoM positions [m]."""
        p = self.p
        positions = [p.getBasePositionAndOrientation(self.body)[0]]
        positions += [s[0] for s in p.getLinkStates(self.body, self.client.links, computeForwardKinematics=1)]
        masses = self.client.masses
        return masses @ np.array(positions) / masses.sum()

    def base_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        position, R = self._root_pose()
        v_com, omega = (np.array(v) for v in self.p.getBaseVelocity(self.body))
        c = R @ self.client.base_inertial[0]
        v_origin = v_com - np.cross(omega, c)
        x, y, z, w = _quaternion(R)
        return position, np.array([w, x, y, z]), np.concatenate([v_origin, R.T @ omega])

    def active_positions(self) -> np.ndarray:
        return self._joint_states()[0][self.active]

    def configuration(self) -> np.ndarray:
        q = np.array(self.model.robot.q_default, dtype=float)
        position, R = self._root_pose()
        q[0:3] = position
        q[3:7] = _quaternion(R)
        q[self.idx_q] = self._joint_states()[0]
        return q

    def warned(self) -> bool:
        return False

    def diverged(self, at_rest: bool = False) -> bool:
        q, qd = self._joint_states()
        pos, _ = self.p.getBasePositionAndOrientation(self.body)
        v, w = self.p.getBaseVelocity(self.body)
        values = np.concatenate([q, qd, pos, v, w])
        if not np.isfinite(values).all():
            return True
        if float(np.abs(np.concatenate([qd, v, w])).max()) > MAX_SPEED:
            return True
        return at_rest and float(self._root_pose()[0][2]) < 0.0

    def save(self):
        return self.p.saveState(), self.q_ref.copy()

    def restore(self, state) -> None:
        state_id, q_ref = state
        self.p.restoreState(stateId=state_id)
        self.q_ref = q_ref.copy()
        self.force = None


def _quaternion(R: np.ndarray) -> list[float]:
    """(x, y, z, w) of a rotation matrix."""
    import pinocchio as pin

    quat = pin.Quaternion(np.asarray(R, dtype=float))
    return [float(quat.x), float(quat.y), float(quat.z), float(quat.w)]


def _frame_link(robot: Robot, frame_name: str, child_link: dict[str, str], root: str,
                locked: dict[str, float]) -> tuple[str, np.ndarray, np.ndarray]:
    """(URDF link of the frame's nearest moving parent joint, frame position and rotation in that link).

    Bullet merges the links on fixed (and locked) joints into their parents (`URDF_MERGE_FIXED_LINKS`),
    so a frame on a locked joint is placed in the link of the next moving joint up the tree, through
    the locked joint's placement at its locked (default) angle.
    """
    import pinocchio as pin

    model = robot.model
    data = model.createData()
    pin.forwardKinematics(model, data, robot.q_default)
    frame = model.frames[robot.frame_id(frame_name)]
    jid, placement = frame.parentJoint, frame.placement
    while jid > 1 and model.names[jid] in locked:
        placement = data.liMi[jid] * placement
        jid = model.parents[jid]
    link = root if jid == 1 else child_link[model.names[jid]]
    return link, np.array(placement.translation), np.array(placement.rotation)


def build_bullet_model(robot: Robot, hands: Sequence[str], settings: SimSettings | None = None,
                       sole: SoleBox | None = None) -> BulletModel:
    """The PyBullet model of `robot` (see the module docstring); the physics client is made at first use.

    Joint classes without gains in `settings` get the robot's scaled gains, and `sole` is the sole box
    (default: `settings.sole_size`, else the robot's foot collision geometry), as `build_sim_model`.
    """
    import pinocchio as pin

    settings = settings or SimSettings()
    settings = with_servo_gains({"sim": {}}, robot, settings)
    if sole is None:
        sole = (sole_box({}, settings) if settings.sole_size is not None else
                SoleBox(*robot_feet(robot), SOLE_THICKNESS, "the robot's foot collision geometry"))
    if sole.centre_x != 0.0:
        raise SimulationError(f"engine pybullet: sole boxes not centred on the sole frames ({sole.text()}) are not "
                              f"implemented; give zmp.foot_edges symmetric about 0 or use --engine mujoco")
    import_pybullet()
    if settings.mass_scale != 1.0 or settings.com_shift != 0.0:
        raise SimulationError("engine pybullet: mass_scale and com_shift are not implemented; expected 1 and 0")
    root_urdf = ET.fromstring(urdf_text(robot))
    child_link = {j.get("name"): j.find("child").get("link") for j in root_urdf.findall("joint")}
    damping, friction_of = {}, {}
    for j in root_urdf.findall("joint"):
        dyn = j.find("dynamics")
        damping[j.get("name")] = float(dyn.get("damping", 0.0)) if dyn is not None else 0.0
        friction_of[j.get("name")] = float(dyn.get("friction", 0.0)) if dyn is not None else 0.0
    classes = joint_classes(robot, hands)
    gains_of = {c: (kp, kv) for c, kp, kv in settings.gains}
    overrides = {n: (kp, kv) for n, kp, kv in settings.gain_overrides}
    unknown = sorted(set(overrides) - set(classes))
    if unknown:
        raise SimulationError(f"gain_overrides: {', '.join(unknown)} is not a one-dof joint of {robot.name}")
    M = pin.crba(robot.model, robot.model.createData(), robot.q_default)
    dt = settings.timestep
    joints, locked, gains, limits, friction, effort = [], {}, [], [], [], []
    for jid in range(2, robot.model.njoints):
        name = robot.model.names[jid]
        if name not in classes:
            continue
        kp, kv = overrides.get(name, gains_of[classes[name]])
        kv_total = kv + damping.get(name, 0.0)
        iq, iv = robot.model.joints[jid].idx_q, robot.model.joints[jid].idx_v
        inertia = float(M[iv, iv])
        if kv_total * dt / inertia > 2.0 or kp * dt * dt / inertia > 4.0:
            locked[name] = float(robot.q_default[iq])
            continue
        lo, hi = robot.model.lowerPositionLimit[iq], robot.model.upperPositionLimit[iq]
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            lo, hi = -np.inf, np.inf
        limit = float(robot.model.effortLimit[iv])
        joints.append(name)
        gains.append((kp, kv_total))
        limits.append((lo, hi))
        friction.append(friction_of.get(name, 0.0))
        effort.append(limit if settings.effort_limits and np.isfinite(limit) and limit > 0 else np.inf)
    root = root_link_name(robot)
    half = sole.half
    soles = [_frame_link(robot, robot.model.frames[f].name, child_link, root, locked) for f in robot.sole_frames]
    hand_links = [_frame_link(robot, h, child_link, root, locked) for h in hands]
    urdf = bullet_urdf(robot, {link: (position, rotation) for link, position, rotation in soles}, half, locked)
    model = BulletModel(robot=robot, urdf=urdf, settings=settings, hand_frames=list(hands), joints=joints,
                        locked=locked, gains=np.array(gains), limits=np.array(limits), friction=np.array(friction),
                        effort=np.array(effort), sole_links=[s[0] for s in soles],
                        sole_poses=[(s[1], s[2]) for s in soles], hand_links=[h[0] for h in hand_links],
                        hand_points=[h[1] for h in hand_links], root_link=root, sole_half=half)
    model.client()
    return model


_MODEL_CACHE = LRUCache(MODEL_CACHE_SIZE)  # the robot's model is kept alive by its entry: its id stays unique


def bullet_model_for(manifold: Manifold, settings: SimSettings | None = None) -> BulletModel:
    """The (cached) PyBullet model of a manifold's robot."""
    settings, sole = fitted(manifold, settings or SimSettings(engine="pybullet"))
    robot = manifold.load_robot()
    key = (id(robot), tuple(manifold.hand_frames), settings.model_key(), sole)
    return _MODEL_CACHE.get(key, lambda: build_bullet_model(robot, manifold.hand_frames, settings, sole=sole))
