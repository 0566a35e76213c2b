"""Robot model: a Pinocchio model from example-robot-data, looked up by name.

The world frame is anchored at the feet (paper, assumption 1): both soles flat
on the ground, the origin at the midpoint of the soles at the default posture,
x forward, z up. The anchor sole is kept at its ground placement; the free-flyer
root is placed so that this holds for any joint configuration.
"""

from __future__ import annotations

import functools
import threading
from dataclasses import dataclass

import numpy as np

from stsopt.errors import RobotError, close_matches
from stsopt.problem.sections import RobotSettings

#: Pinocchio joint models an *active* joint may have (one dof, exp(S q) motion).
SUPPORTED_ACTIVE_JOINTS = {
    "JointModelRX": "revolute",
    "JointModelRY": "revolute",
    "JointModelRZ": "revolute",
    "JointModelRevoluteUnaligned": "revolute",
    "JointModelPX": "prismatic",
    "JointModelPY": "prismatic",
    "JointModelPZ": "prismatic",
    "JointModelPrismaticUnaligned": "prismatic",
}

#: how far apart [m and rad] the simulation allows the two soles at the postures it starts from (its sole
#: boxes are flat: a sole tilted more rocks on an edge from the start; `stsopt.sim.reference.check_flat_soles`)
SIMULATION_SOLE_TOLERANCE = 1e-3


@dataclass(frozen=True)
class ActiveJoint:
    """One active joint.

    Attributes:
        name: Pinocchio joint name.
        joint_id: index in `model.joints`.
        idx_q: index in the configuration vector.
        kind: `revolute` or `prismatic`.
        axis: unit axis in the joint frame.
        lower: position limits [rad or m].
        upper: position limits [rad or m].
    """

    name: str
    joint_id: int
    idx_q: int
    kind: str
    axis: tuple[float, float, float]
    lower: float
    upper: float


class Robot:
    """A loaded robot with the frames and default posture of a problem.

    The robot is a *model*: nothing in it changes after construction, so one
    `Robot` is shared by every manifold, NLP and thread of a process (it is
    cached by `load_robot`). Pinocchio's scratch `Data` is never shared:
    methods that run kinematics take a `data` argument or use this thread's
    own (`thread_data`), as in Crocoddyl's model/data split.

    Args:
        settings: the problem's `[robot]` table.
    """

    def __init__(self, settings: RobotSettings):
        import pinocchio as pin

        self.pin = pin
        self.settings = settings
        self.name = settings.name
        loader = _load_example_robot(settings.name)
        wrapper = loader.robot
        #: URDF file and the folder that ``package://example-robot-data/robots/`` points to
        self.urdf_path = str(getattr(loader, "df_path", ""))
        self.package_root = str(getattr(loader, "model_path", ""))
        self.model = wrapper.model
        #: Pinocchio visual geometry (meshes of the URDF), for the viewer (`stsopt.view`)
        self.visual_model = getattr(wrapper, "visual_model", None)
        #: Pinocchio collision geometry, for the feet of the simulation (`stsopt.model.feet`)
        self.collision_model = getattr(wrapper, "collision_model", None)
        self._thread_local = threading.local()
        root = self.model.joints[1].shortname() if self.model.njoints > 1 else ""
        if root != "JointModelFreeFlyer":
            raise RobotError(
                f"robot.name = {settings.name!r}: expected a floating-base humanoid "
                f"(free-flyer root joint), got root joint {root or 'none'}")
        q0 = np.array(wrapper.q0, dtype=float).copy()
        joint_names = list(self.model.names)
        self.robot_version = _package_version("example-robot-data")
        for jname, value in settings.posture.items():
            jid = self.joint_id(jname, key=f"robot.posture.{jname}")
            if self.model.joints[jid].nq != 1:
                raise RobotError(f"robot.posture.{jname}: only one-dof joints can be set")
            idx = self.model.joints[jid].idx_q
            lo, hi = float(self.model.lowerPositionLimit[idx]), float(self.model.upperPositionLimit[idx])
            if not lo - 1e-9 <= float(value) <= hi + 1e-9:
                raise RobotError(f"robot.posture.{jname} = {float(value)!r}: outside the joint's limits "
                                 f"[{lo:.6g}, {hi:.6g}] of robot {settings.name!r}")
            q0[idx] = float(value)
        del joint_names
        self.q_default = q0
        self.hand_frames = [self.frame_id(n, "robot.hands") for n in settings.hands]
        self.sole_frames = [self.frame_id(n, "robot.soles") for n in settings.soles]
        self.anchor_frame = self.frame_id(settings.anchor_sole, "robot.anchor_sole")
        self.mass = float(sum(inertia.mass for inertia in self.model.inertias))
        self.ground_anchor = self._ground_anchor_placement()

    def fingerprint(self) -> str:
        """Hash of the model's inertias (masses, link CoMs, rotational inertias), joint
        placements (translations and rotations), frame placements and parents, limits
        and default posture: detects a changed URDF."""
        import hashlib

        model = self.model
        parts = [np.round([i.mass for i in model.inertias], 9),
                 np.round([i.lever for i in model.inertias], 9),
                 np.round([i.inertia for i in model.inertias], 9),
                 np.round([p.translation for p in model.jointPlacements], 9),
                 np.round([p.rotation for p in model.jointPlacements], 9),
                 np.round([f.placement.translation for f in model.frames], 9),
                 np.round([f.placement.rotation for f in model.frames], 9),
                 np.array([f.parentJoint for f in model.frames], dtype=float),
                 np.round(self.model.lowerPositionLimit[7:], 9), np.round(self.model.upperPositionLimit[7:], 9),
                 np.round(self.q_default, 12)]
        digest = hashlib.sha256()
        for part in parts:
            digest.update(np.ascontiguousarray(part, dtype=float).tobytes())
        digest.update(" ".join(self.model.names).encode())
        digest.update(" ".join(f.name for f in self.model.frames).encode())
        return digest.hexdigest()[:16]

    # Lookup ---------------------------------------------------------------
    def joint_id(self, name: str, key: str = "joint") -> int:
        """Index of joint `name`; unknown names list the close matches."""
        if not self.model.existJointName(name):
            raise RobotError(f"{key} = {name!r}: no such joint in {self.name} "
                             f"({close_matches(name, list(self.model.names)[1:])})")
        return int(self.model.getJointId(name))

    def frame_id(self, name: str, key: str = "frame") -> int:
        """Index of frame `name`; unknown names list the close matches."""
        if not self.model.existFrame(name):
            names = [f.name for f in self.model.frames]
            raise RobotError(f"{key}: {name!r} is no frame of {self.name} "
                             f"({close_matches(name, names)})")
        return int(self.model.getFrameId(name))

    def active_joint(self, name: str, key: str = "joints") -> ActiveJoint:
        """Describe an active joint; refuse joint types we cannot differentiate."""
        pin = self.pin
        jid = self.joint_id(name, key)
        jmodel = self.model.joints[jid]
        short = jmodel.shortname()
        if short not in SUPPORTED_ACTIVE_JOINTS:
            raise RobotError(
                f"{key}: joint {name!r} has type {short}; active joints must be one of "
                f"{sorted(SUPPORTED_ACTIVE_JOINTS)} (lock it instead by leaving it out)")
        data = self.model.createData()
        pin.computeJointJacobians(self.model, data, self.q_default)
        motion = pin.getJointJacobian(self.model, data, jid, pin.ReferenceFrame.LOCAL)[:, jmodel.idx_v]
        kind = SUPPORTED_ACTIVE_JOINTS[short]
        axis = motion[3:] if kind == "revolute" else motion[:3]
        axis = axis / np.linalg.norm(axis)
        return ActiveJoint(
            name=name, joint_id=jid, idx_q=int(jmodel.idx_q), kind=kind,
            axis=tuple(float(a) for a in axis),
            lower=float(self.model.lowerPositionLimit[jmodel.idx_q]),
            upper=float(self.model.upperPositionLimit[jmodel.idx_q]))

    # Scratch data ---------------------------------------------------------
    def create_data(self):
        """A new Pinocchio `Data` of this model, owned by the caller."""
        return self.model.createData()

    def thread_data(self):
        """This thread's own Pinocchio `Data` (made on first use): kinematics in two threads never
        write into the same buffers."""
        data = getattr(self._thread_local, "data", None)
        if data is None:
            data = self._thread_local.data = self.model.createData()
        return data

    # Numeric placement ----------------------------------------------------
    def soles_apart(self, q: np.ndarray) -> tuple[str, float, float]:
        """How far the non-anchor sole is from the anchor sole's ground plane at configuration `q`.

        Returns:
            (name of the non-anchor sole, its tilt from the anchor sole's plane [rad], its height
            above that plane [m]).
        """
        pin = self.pin
        q = np.array(q, dtype=float).copy()
        q[:7] = pin.SE3ToXYZQUAT(pin.SE3.Identity())
        data = self.create_data()
        pin.framesForwardKinematics(self.model, data, q)
        other_id = [f for f in self.sole_frames if f != self.anchor_frame][0]
        other_in_anchor = data.oMf[self.anchor_frame].actInv(data.oMf[other_id])
        tilt = float(np.linalg.norm(pin.log3(other_in_anchor.rotation)))
        return self.model.frames[other_id].name, tilt, float(other_in_anchor.translation[2])

    def _ground_anchor_placement(self):
        """World placement of the anchor sole: flat, the soles' midpoint at the origin."""
        pin = self.pin
        q = self.q_default.copy()
        q[:7] = pin.SE3ToXYZQUAT(pin.SE3.Identity())
        data = self.create_data()
        pin.framesForwardKinematics(self.model, data, q)
        other_id = [f for f in self.sole_frames if f != self.anchor_frame][0]
        other_in_anchor = data.oMf[self.anchor_frame].actInv(data.oMf[other_id])
        other, tilt, height = self.soles_apart(q)
        tol = self.settings.sole_tolerance
        if tilt > tol or abs(height) > tol:
            raise RobotError(
                f"robot.soles: at the default posture {other} is not flat on the ground plane of "
                f"{self.model.frames[self.anchor_frame].name} (height {height:+.5f} m, tilt {tilt:.4f} rad; "
                f"robot.sole_tolerance = {tol:g} m and rad); set robot.posture so both soles are flat (e.g. the "
                f"ankle roll joints); a larger tolerance solves, but the simulation refuses soles more than "
                f"{SIMULATION_SOLE_TOLERANCE:g} m or rad apart")
        midpoint = 0.5 * other_in_anchor.translation
        midpoint[2] = 0.0  # both soles on the ground plane z = 0 (checked above)
        return pin.SE3(np.eye(3), -midpoint)

    def place_root(self, q: np.ndarray, data=None) -> np.ndarray:
        """Configuration `q` with its free-flyer root moved so the anchor sole is on the ground.

        Args:
            data: Pinocchio scratch data to use (default: this thread's, `thread_data`).
        """
        pin = self.pin
        data = self.thread_data() if data is None else data
        q = np.array(q, dtype=float).copy()
        q[:7] = pin.SE3ToXYZQUAT(pin.SE3.Identity())
        pin.framesForwardKinematics(self.model, data, q)
        base_in_world = self.ground_anchor * data.oMf[self.anchor_frame].inverse()
        q[:7] = pin.SE3ToXYZQUAT(base_in_world)
        return q

    def full_configuration(self, active: list[ActiveJoint], values: np.ndarray) -> np.ndarray:
        """Default posture with the active joints set, root placed on the feet."""
        q = self.q_default.copy()
        for joint, v in zip(active, values):
            q[joint.idx_q] = v
        return self.place_root(q)


def _package_version(name: str) -> str:
    from importlib import metadata

    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "unknown"


@functools.lru_cache(maxsize=8)
def _load_example_robot(name: str):
    try:
        import example_robot_data as erd
    except ImportError as exc:  # pragma: no cover - dependency of the package
        raise RobotError(f"example-robot-data-loaders is not installed ({exc})") from None
    robots = sorted(getattr(erd, "ROBOTS", {}))
    if name not in robots:
        raise RobotError(f"robot.name = {name!r}: unknown example-robot-data robot "
                         f"({close_matches(name, robots)})")
    return erd.ROBOTS[name]()


@functools.lru_cache(maxsize=8)
def _cached_robot(key: tuple) -> Robot:
    name, hands, soles, anchor, posture, tol = key
    settings = RobotSettings(name=name, hands=list(hands), soles=list(soles),
                             anchor_sole=anchor, posture=dict(posture), sole_tolerance=tol)
    return Robot(settings)


def load_robot(settings: RobotSettings) -> Robot:
    """Load (and cache) the robot of a problem's `[robot]` table."""
    key = (settings.name, tuple(settings.hands), tuple(settings.soles),
           settings.anchor_sole, tuple(sorted(settings.posture.items())), settings.sole_tolerance)
    return _cached_robot(key)
