"""The MuJoCo model of the simulation, built from the manifold's robot.

Same URDF, same Pinocchio model, joints mapped by name (through
`stsopt.model.mujoco.scene_spec`, the one MuJoCo model builder), so another
robot's problem gives another simulation. Model settings (measured, see
docs/simulation.md):

- floating base (MuJoCo free joint on the root link): exact Pinocchio mass and CoM;
- one box per sole, 0.01 m thick, its bottom face on the sole frame, its length and width from
  the artifact's problem (`zmp.foot_edges`, `zmp.foot_width`, filled from the robot's foot
  collision geometry when not given: `stsopt.sim.adapt`; Talos: 0.20 x 0.13 m), the only robot
  geometry that collides (self-collision and every other robot-floor contact off); floor plane
  with friction 1.0;
- elliptic friction cone, impratio 100, integrator implicitfast, 2 ms steps (`SimSettings.integrator`,
  `SimSettings.timestep`);
- position servos on every one-dof joint, gains per joint class from the problem's `sim.gains`
  or scaled from the robot's mass and CoM height (`stsopt.sim.adapt`); Talos: legs and torso
  kp 5000 / kv 100, arms 500 / 10, everything else (head, grippers) 100 / 2. The classes come
  from the kinematic tree, not from joint names: a joint on the path from the
  root to a sole is a leg joint, one on the path to every hand is a torso
  joint, one on the path to some hands an arm joint;
- the human force acts at the hand *frames* (`mj_applyFT` at the frame
  point), not at the links' centres of mass;
- a massless moving link (Romeo's fingers: links on joints without mass in the
  URDF, which MuJoCo cannot simulate) gets 1e-6 kg and 1e-9 kg m^2
  (`stsopt.model.mujoco.give_massless_bodies_mass`), and its joints an armature
  of 10 max(kv dt, kp dt^2) so that their servos stay stable at any step; the
  kinematics are unchanged and the mass differs from Pinocchio's by 1e-6 kg per link.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stsopt.errors import RobotError
from stsopt.lru import LRUCache
from stsopt.manifold.manifold import Manifold
from stsopt.model.mujoco import (
    FLOOR_FRICTION,
    FLOOR_NAME,
    MASSLESS_MASS,
    compile_scene,
    import_mujoco,
    pin_from_qpos,
    qpos_from_pin,
    scene_spec,
)
from stsopt.model.robot import Robot
from stsopt.model.feet import robot_feet
from stsopt.sim.adapt import SOLE_THICKNESS, SoleBox, fitted, sole_box, with_servo_gains
from stsopt.sim.human import SimulationError
from stsopt.sim.settings import INTEGRATORS, SimSettings


@dataclass
class SimModel:
    """Compiled MuJoCo model of a robot with its Pinocchio maps.

    Attributes:
        model: `mujoco.MjModel`.
        robot: the Pinocchio `Robot`.
        qpos_of_pin: (Pinocchio idx_q, MuJoCo qposadr) of every one-dof joint.
        actuator_of_joint: joint name -> actuator index.
        joint_class: joint name -> `leg`, `torso`, `arm` or `other`.
        root_body: MuJoCo body id of the free-floating root link.
        floor_geom: geom id of the floor.
        sole_geoms: geom ids of the sole boxes (order of `robot.sole_frames`).
        sole_half: half sizes of the sole boxes [m].
        sole_centre: centre of each sole box in its sole frame [m] (x from the foot edges, z half its thickness).
        hand_points: (body id, point in the body frame) of each hand frame.
        hand_frames: names of the hand frames.
        settings: the settings the model was built with.
    """

    model: object
    robot: Robot
    qpos_of_pin: list[tuple[int, int]]
    actuator_of_joint: dict[str, int]
    joint_class: dict[str, str]
    root_body: int
    floor_geom: int
    sole_geoms: list[int]
    sole_half: np.ndarray
    sole_centre: np.ndarray
    hand_points: list[tuple[int, np.ndarray]]
    hand_frames: list[str]
    settings: SimSettings

    @property
    def mass(self) -> float:
        """Total mass of the robot [kg] (`Robot.mass`; the MuJoCo model has the same)."""
        return self.robot.mass

    def qpos(self, q_pin: np.ndarray) -> np.ndarray:
        """MuJoCo `qpos` of a Pinocchio configuration (quaternion order converted)."""
        return qpos_from_pin(self.model.qpos0, self.qpos_of_pin, q_pin)

    def q_pin(self, qpos: np.ndarray) -> np.ndarray:
        """Pinocchio configuration of a MuJoCo `qpos`."""
        return pin_from_qpos(self.robot.q_default, self.qpos_of_pin, qpos)


def joint_classes(robot: Robot, hands: Sequence[str]) -> dict[str, str]:
    """Class of each one-dof joint from the kinematic tree.

    A joint on the path from the root to a sole is `leg`, one on the path to
    every hand `torso`, one on the path to some hands `arm`, any other `other`.
    """
    model = robot.model

    def chain(frame_id: int) -> set[int]:
        out, j = set(), model.frames[frame_id].parentJoint
        while j > 1:
            out.add(j)
            j = model.parents[j]
        return out

    legs = set().union(*(chain(f) for f in robot.sole_frames))
    arm_chains = [chain(robot.frame_id(h)) for h in hands]
    torso = set.intersection(*arm_chains) if arm_chains else set()
    arms = set().union(*arm_chains) - torso if arm_chains else set()
    classes = {}
    for j in range(2, model.njoints):
        if model.joints[j].nq != 1:
            continue
        name = model.names[j]
        classes[name] = ("leg" if j in legs else "torso" if j in torso else "arm" if j in arms else "other")
    return classes


def _add_soles(spec, robot: Robot, attach, half: np.ndarray, local_centre: np.ndarray,
               friction: list[float]) -> list[str]:
    """One collision box per sole frame, its bottom face on the frame, its centre at `local_centre` in
    the sole frame; returns the geom names."""
    mujoco = import_mujoco()
    names = []
    for k, fid in enumerate(robot.sole_frames):
        body, placement = attach(fid)
        centre = placement.translation + placement.rotation @ local_centre
        quat = robot.pin.Quaternion(placement.rotation)
        name = f"stsopt_sole_{k}"
        spec.body(body).add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=half.tolist(),
                                 pos=centre.tolist(), quat=[quat.w, quat.x, quat.y, quat.z],
                                 friction=friction, contype=1, conaffinity=0, mass=0.0,
                                 rgba=[0.15, 0.35, 0.85, 0.55])
        names.append(name)
    return names


def _add_servos(spec, robot: Robot, classes: dict[str, str], joints_in_spec, settings: SimSettings) -> list[str]:
    """A position servo on every one-dof joint, gains by class (and overrides); returns the joint names."""
    mujoco = import_mujoco()
    gains = {c: (kp, kv) for c, kp, kv in settings.gains}
    overrides = {n: (kp, kv) for n, kp, kv in settings.gain_overrides}
    unknown = sorted(set(overrides) - set(classes))
    if unknown:
        raise SimulationError(f"gain_overrides: {', '.join(unknown)} is not a one-dof joint of {robot.name}")
    actuated = []
    for jid in range(2, robot.model.njoints):
        name = robot.model.names[jid]
        if name not in classes:
            continue
        if name not in joints_in_spec:
            raise RobotError(f"joint {name!r} of {robot.name} is missing from the MuJoCo model")
        kp, kv = overrides.get(name, gains[classes[name]])
        iq = robot.model.joints[jid].idx_q
        lo, hi = robot.model.lowerPositionLimit[iq], robot.model.upperPositionLimit[iq]
        act = spec.add_actuator(name=f"stsopt_servo_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=kp, kv=kv)
        if np.isfinite(lo) and np.isfinite(hi) and lo < hi:
            act.ctrllimited = True
            act.ctrlrange = [float(lo), float(hi)]
        if settings.effort_limits:
            effort = float(robot.model.effortLimit[robot.model.joints[jid].idx_v])
            if np.isfinite(effort) and effort > 0:
                act.forcelimited = True
                act.forcerange = [-effort, effort]
        actuated.append(name)
    return actuated


def _stabilise_massless_joints(spec, classes: dict[str, str], settings: SimSettings) -> list[str]:
    """Armature 10 max(kv dt, kp dt^2) on the joints of the links given `MASSLESS_MASS`: a servo on a
    1e-9 kg m^2 link would diverge (explicit kp, and kv in the Euler and RK4 integrators)."""
    gains = {c: (kp, kv) for c, kp, kv in settings.gains}
    overrides = {n: (kp, kv) for n, kp, kv in settings.gain_overrides}
    dt = settings.timestep
    names = []
    for body in spec.bodies:
        if body.name == "world" or body.mass != MASSLESS_MASS:
            continue
        for joint in body.joints:
            kp, kv = overrides.get(joint.name, gains[classes.get(joint.name, "other")])
            joint.armature = max(float(joint.armature), 10.0 * max(kv * dt, kp * dt * dt))
            names.append(joint.name)
    return names


def _perturb_mass(model, root_body: int, settings: SimSettings, mujoco) -> None:
    """`SimSettings.mass_scale` and `com_shift` on the compiled model (nothing at the defaults)."""
    if settings.mass_scale == 1.0 and settings.com_shift == 0.0:
        return
    model.body_mass[1:] *= settings.mass_scale
    model.body_inertia[1:] *= settings.mass_scale
    if settings.com_shift:
        total = float(model.body_mass[1:].sum())
        model.body_ipos[root_body][0] += settings.com_shift * total / float(model.body_mass[root_body])
    mujoco.mj_setConst(model, mujoco.MjData(model))


def build_sim_model(robot: Robot, hands: Sequence[str], settings: SimSettings | None = None,
                    visual: bool = False, sole: SoleBox | None = None) -> SimModel:
    """Compile the physics model of `robot` (see the module docstring for its settings).

    Args:
        robot: Pinocchio robot (its URDF, sole frames and default posture are used).
        hands: Pinocchio frames where the human force acts.
        settings: simulation settings (default `SimSettings()`); joint classes without gains in it
            get the robot's scaled gains (`stsopt.sim.adapt.scaled_gains`).
        visual: keep the visual meshes and add a sky (for rendering only).
        sole: the sole box (default: `settings.sole_size`, else the robot's foot collision geometry).
    """
    settings = settings or SimSettings()
    settings = with_servo_gains({"sim": {}}, robot, settings)
    if sole is None:
        sole = (sole_box({}, settings) if settings.sole_size is not None else
                SoleBox(*robot_feet(robot), SOLE_THICKNESS, "the robot's foot collision geometry"))
    mujoco = import_mujoco()
    friction = [settings.friction, *FLOOR_FRICTION[1:]]
    spec, root = scene_spec(robot, visual, friction=friction)

    opt = spec.option
    opt.timestep = settings.timestep
    opt.integrator = getattr(mujoco.mjtIntegrator, INTEGRATORS[settings.integrator])
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = settings.impratio

    body_of_joint = {joint.name: joint.parent.name for joint in spec.joints}

    def attach(frame_id: int):
        """(MuJoCo body name, placement of the frame in that body) of a Pinocchio frame."""
        frame = robot.model.frames[frame_id]
        jid = frame.parentJoint
        body = root if jid == 1 else body_of_joint.get(robot.model.names[jid])
        if body is None:
            raise RobotError(f"frame {frame.name!r}: its joint {robot.model.names[jid]!r} is not in the MuJoCo model")
        return body, frame.placement

    half = sole.half
    centre = np.array([sole.centre_x, 0.0, half[2]])
    sole_names = _add_soles(spec, robot, attach, half, centre, friction)
    classes = joint_classes(robot, hands)
    actuated = _add_servos(spec, robot, classes, body_of_joint, settings)
    _stabilise_massless_joints(spec, classes, settings)

    compiled = compile_scene(robot, spec, root)
    model = compiled.model
    _perturb_mass(model, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, root), settings, mujoco)

    def name2id(kind, name):
        return mujoco.mj_name2id(model, kind, name)

    hand_points = []
    for hname in hands:
        body, placement = attach(robot.frame_id(hname))
        hand_points.append((name2id(mujoco.mjtObj.mjOBJ_BODY, body), np.array(placement.translation)))
    return SimModel(
        model=model, robot=robot, qpos_of_pin=compiled.qpos_of_pin,
        actuator_of_joint={n: name2id(mujoco.mjtObj.mjOBJ_ACTUATOR, f"stsopt_servo_{n}") for n in actuated},
        joint_class=classes, root_body=name2id(mujoco.mjtObj.mjOBJ_BODY, root),
        floor_geom=name2id(mujoco.mjtObj.mjOBJ_GEOM, FLOOR_NAME),
        sole_geoms=[name2id(mujoco.mjtObj.mjOBJ_GEOM, n) for n in sole_names], sole_half=half,
        sole_centre=centre, hand_points=hand_points, hand_frames=list(hands), settings=settings)


#: simulation models kept (the most recently used): a study sweeping friction or gains builds one per value
MODEL_CACHE_SIZE = 16
_MODEL_CACHE = LRUCache(MODEL_CACHE_SIZE)  # the robot's model is kept alive by its entry: its id stays unique


def sim_model_for(manifold: Manifold, settings: SimSettings | None = None, visual: bool = False) -> SimModel:
    """The (cached) simulation model of a manifold's robot, its sole boxes and servo gains from the
    manifold's problem (`stsopt.sim.adapt.fitted`)."""
    settings, sole = fitted(manifold, settings or SimSettings())
    robot = manifold.load_robot()
    key = (id(robot), tuple(manifold.hand_frames), settings.model_key(), sole, visual)
    return _MODEL_CACHE.get(key, lambda: build_sim_model(robot, manifold.hand_frames, settings, visual=visual,
                                                          sole=sole))
