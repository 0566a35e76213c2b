"""Physics check in MuJoCo: rollouts of the manifold controller under human forces.

The simulation model is built from the manifold's robot (same URDF, same
Pinocchio model, joints mapped by name), so another robot's problem gives
another simulation. Model settings (measured, see docs/simulation.md):

- floating base (MuJoCo free joint on the root link): exact Pinocchio mass and CoM;
- one box per sole, 0.20 x 0.13 x 0.01 m, its bottom face on the sole frame,
  the only robot geometry that collides (self-collision and every other
  robot-floor contact off); floor plane with friction 1.0;
- elliptic friction cone, impratio 100, integrator implicitfast, 2 ms steps;
- position servos on every one-dof joint: legs and torso kp 5000 / kv 100,
  arms 500 / 10, everything else (head, grippers) 100 / 2. The classes come
  from the kinematic tree, not from joint names: a joint on the path from the
  root to a sole is a leg joint, one on the path to every hand is a torso
  joint, one on the path to some hands an arm joint;
- the human force acts at the hand *frames* (``mj_applyFT`` at the frame
  point), not at the links' centres of mass.

Success criterion of a rollout (checked at ``monitor_rate`` from the moment the
force starts until the end of the settling period); the robot fails at the
first violation of any of:

1. base height: |z_base - z_base,ref| <= ``base_height_tol`` (0.10 m), where
   the reference is the commanded posture placed on the feet (Pinocchio);
2. trunk pitch: |pitch_base - pitch_ref| <= ``pitch_tol`` (0.30 rad);
3. both soles flat on the floor: tilt <= ``sole_tilt_max`` (0.05 rad) and the
   sole plane at most ``sole_lift_max`` (0.01 m) above the floor;
4. the centre of pressure from the MuJoCo contact forces lies inside the
   support polygon (convex hull of both soles) by at least
   ``cop_margin_min`` (1 mm), i.e. the feet are not rolling about an edge;
   no contact force at all also fails.

A violation of 1-3 (or lost contact) means the robot fell or is falling: the
rollout stops there (``fell``). A rollout that only touched the support edge
(4) is a failure too, but it continues, so the result also says whether the
robot recovered (``fell`` False) or fell later.

Each rollout also records the worst CoP margin, whether the CoP left the
problem's band [delta-, delta+] (relative to the soles' midpoint), the
largest sole slip and the controller's flags.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from stsopt.sim.human import HumanForce, SimulationError
from stsopt.manifold.manifold import Manifold
from stsopt.model.mujoco import add_sky, import_mujoco, pin_from_qpos, qpos_from_pin, robot_spec, set_render_lighting
from stsopt.model.robot import Robot
from stsopt.model.zmp import zmp_full

__all__ = [
    "Criterion", "FrozenManifold", "GridResult", "RolloutResult", "SimModel", "SimSettings", "SimulationError",
    "build_sim_model", "exported_posture", "frozen_default", "rollout", "run_grid", "sim_model_for",
]

#: servo gains (kp [N m / rad], kv [N m s / rad]) per joint class (facts.md, measured on Talos)
DEFAULT_GAINS = (("leg", 5000.0, 100.0), ("torso", 5000.0, 100.0), ("arm", 500.0, 10.0), ("other", 100.0, 2.0))


@dataclass(frozen=True)
class Criterion:
    """Thresholds of the success criterion (see the module docstring).

    Attributes:
        base_height_tol: largest |base height - reference| [m].
        pitch_tol: largest |base pitch - reference| [rad].
        sole_tilt_max: largest sole tilt from horizontal [rad].
        sole_lift_max: largest height of a sole plane above the floor [m].
        cop_margin_min: smallest distance of the CoP inside the support polygon [m].
    """

    base_height_tol: float = 0.10
    pitch_tol: float = 0.30
    sole_tilt_max: float = 0.05
    sole_lift_max: float = 0.01
    cop_margin_min: float = 0.001


@dataclass(frozen=True)
class SimSettings:
    """Simulation settings (all immutable; defaults are the documented model).

    Attributes:
        timestep: physics step [s].
        control_rate: controller rate [Hz] (paper: 20).
        monitor_rate: rate of the criterion checks and of the recorded series [Hz].
        pre_roll: time at zero force before the human force starts [s]: the robot
            stands at its default posture, moves to q(0) in ``approach`` seconds
            (in the middle of the pre-roll) and stands still at q(0).
        approach: duration of the move from the default posture to q(0) [s].
        settle: time after the force returns to zero [s].
        sole_size: box of each sole (length x, width y, thickness z) [m].
        friction: sliding friction of soles and floor.
        impratio: MuJoCo frictional-to-normal impedance ratio.
        gains: (class, kp, kv) per joint class ``leg``, ``torso``, ``arm``, ``other``.
        gain_overrides: (joint name, kp, kv) for single joints.
        effort_limits: clamp servo torques to the URDF effort limits.
        cutoff, max_rate: controller low-pass [Hz] and rate limit [1/s] (None: off).
        setpoint: how the servos receive the 20 Hz commands: ``"interpolate"`` ramps the
            servo targets linearly from the previous command to the new one over one
            control period (what a robot's joint controller does with a setpoint stream;
            one period of delay), ``"hold"`` steps them (zero-order hold).
        vertical_ratio, noise_std, seed: human-force options (off by default).
        after_failure: keep simulating this long after a failure [s] (for figures).
        criterion: success thresholds.
    """

    timestep: float = 0.002
    control_rate: float = 20.0
    monitor_rate: float = 100.0
    pre_roll: float = 4.0
    approach: float = 2.0
    settle: float = 2.0
    sole_size: tuple[float, float, float] = (0.20, 0.13, 0.01)
    friction: float = 1.0
    impratio: float = 100.0
    gains: tuple = DEFAULT_GAINS
    gain_overrides: tuple = ()
    effort_limits: bool = False
    cutoff: float | None = None
    max_rate: float | None = None
    setpoint: str = "interpolate"
    vertical_ratio: float = 0.0
    noise_std: float = 0.0
    seed: int = 0
    after_failure: float = 0.0
    criterion: Criterion = field(default_factory=Criterion)

    def __post_init__(self):
        positive = {"timestep": self.timestep, "control_rate": self.control_rate,
                    "monitor_rate": self.monitor_rate, "friction": self.friction, "impratio": self.impratio}
        for key, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise SimulationError(f"simulation setting {key} = {value!r}: expected a finite number > 0")
        if not (math.isfinite(self.approach) and 0 <= self.approach <= self.pre_roll):
            raise SimulationError(f"simulation setting approach = {self.approach!r}: expected a time "
                                  f"between 0 and pre_roll = {self.pre_roll!r} [s]")
        for key in ("pre_roll", "settle", "after_failure"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0):
                raise SimulationError(f"simulation setting {key} = {value!r}: expected a finite number >= 0")
        if len(self.sole_size) != 3 or min(self.sole_size) <= 0:
            raise SimulationError(f"sole_size = {self.sole_size!r}: expected three lengths > 0 [m]")
        if self.setpoint not in ("interpolate", "hold"):
            raise SimulationError(f"setpoint = {self.setpoint!r}: expected 'interpolate' or 'hold'")
        classes = {g[0] for g in self.gains}
        if classes != {"leg", "torso", "arm", "other"}:
            raise SimulationError(f"gains: classes {sorted(classes)}; expected arm, leg, other, torso")

    def human(self, peak: float, rise_time: float, n_hands: int = 2) -> HumanForce:
        """The human force of one grid cell with these settings' options."""
        return HumanForce(peak=peak, rise_time=rise_time, settle=self.settle, vertical_ratio=self.vertical_ratio,
                          noise_std=self.noise_std, seed=self.seed, n_hands=n_hands)

    def model_key(self) -> tuple:
        """The settings the compiled model depends on (for caching)."""
        return (self.timestep, self.sole_size, self.friction, self.impratio, self.gains, self.gain_overrides,
                self.effort_limits)


# ---------------------------------------------------------------------------
# The frozen reference
# ---------------------------------------------------------------------------
class FrozenManifold(Manifold):
    """The robot frozen at its default posture: q(s) = default for every s.

    The reference of the grid (the paper's premise: without moving, a pull of
    about 100 N tips Talos). Same robot, joints, f_max and band as the
    manifold it is made from.
    """

    def _default_active(self) -> np.ndarray:
        robot = self.load_robot()
        iq = [robot.model.joints[robot.joint_id(n)].idx_q for n in self.joint_names]
        return self.default_posture[iq].copy()

    def active(self, s) -> np.ndarray:
        q = self._default_active()
        return q if np.ndim(s) == 0 else np.tile(q, (len(np.atleast_1d(s)), 1))

    def active_derivative(self, s) -> np.ndarray:
        return np.zeros_like(self.active(s))


def frozen_default(manifold: Manifold) -> FrozenManifold:
    """The frozen default-posture reference for ``manifold``'s robot and problem."""
    payload = dict(manifold.payload)
    payload["variant"] = "frozen"
    payload["solver"] = {}
    return FrozenManifold(payload)


def _reference_of(kind: str, payload: dict) -> Manifold:
    return FrozenManifold(payload) if kind == "frozen" else Manifold(payload)


def _kind_of(manifold: Manifold) -> str:
    return "frozen" if isinstance(manifold, FrozenManifold) else "manifold"


# ---------------------------------------------------------------------------
# The MuJoCo model
# ---------------------------------------------------------------------------
@dataclass
class SimModel:
    """Compiled MuJoCo model of a robot with its Pinocchio maps.

    Attributes:
        model: ``mujoco.MjModel``.
        robot: the Pinocchio :class:`~stsopt.model.robot.Robot`.
        qpos_of_pin: (Pinocchio idx_q, MuJoCo qposadr) of every one-dof joint.
        actuator_of_joint: joint name -> actuator index.
        joint_class: joint name -> ``leg``, ``torso``, ``arm`` or ``other``.
        root_body: MuJoCo body id of the free-floating root link.
        floor_geom: geom id of the floor.
        sole_geoms: geom ids of the sole boxes (order of ``robot.sole_frames``).
        hand_points: (body id, point in the body frame) of each hand frame.
        hand_frames: names of the hand frames.
        mass: total mass [kg].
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
    hand_points: list[tuple[int, np.ndarray]]
    hand_frames: list[str]
    mass: float
    settings: SimSettings

    def qpos(self, q_pin: np.ndarray) -> np.ndarray:
        """MuJoCo ``qpos`` of a Pinocchio configuration (quaternion order converted)."""
        return qpos_from_pin(self.model.qpos0, self.qpos_of_pin, q_pin)

    def q_pin(self, qpos: np.ndarray) -> np.ndarray:
        """Pinocchio configuration of a MuJoCo ``qpos``."""
        return pin_from_qpos(self.robot.q_default, self.qpos_of_pin, qpos)


def _joint_classes(robot: Robot, hands: Sequence[str]) -> dict[str, str]:
    """Class of each one-dof joint from the kinematic tree (root->sole, root->hands)."""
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


def build_sim_model(robot: Robot, hands: Sequence[str], settings: SimSettings | None = None,
                    visual: bool = False) -> SimModel:
    """Compile the physics model of ``robot`` (see the module docstring for its settings).

    Args:
        robot: Pinocchio robot (its URDF, sole frames and default posture are used).
        hands: Pinocchio frames where the human force acts.
        settings: simulation settings (default :class:`SimSettings`).
        visual: keep the visual meshes and add a sky (for rendering only).
    """
    from stsopt.errors import RobotError

    settings = settings or SimSettings()
    mujoco = import_mujoco()
    pin = robot.pin
    spec, root = robot_spec(robot, visual)

    # robot geometry never collides: delete it for physics, keep it (non-colliding) to render
    for geom in list(spec.geoms):
        if visual:
            geom.contype = 0
            geom.conaffinity = 0
        else:
            spec.delete(geom)
    if not visual:
        for mesh in list(spec.meshes):
            spec.delete(mesh)

    opt = spec.option
    opt.timestep = settings.timestep
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = settings.impratio

    friction = [settings.friction, 0.005, 0.0001]
    spec.worldbody.add_geom(name="stsopt_floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5.0, 5.0, 0.05],
                            friction=friction, contype=1, conaffinity=1, rgba=[0.82, 0.84, 0.86, 1.0])
    spec.worldbody.add_light(pos=[0.5, -1.5, 3.0], dir=[-0.2, 0.5, -1.0], diffuse=[0.7, 0.7, 0.7])
    if visual:
        add_sky(spec)
        set_render_lighting(spec)

    body_of_joint = {}
    for joint in spec.joints:
        body_of_joint[joint.name] = joint.parent.name

    def attach(frame_id: int):
        """(MuJoCo body name, placement of the frame in that body) of a Pinocchio frame."""
        frame = robot.model.frames[frame_id]
        jid = frame.parentJoint
        body = root if jid == 1 else body_of_joint.get(robot.model.names[jid])
        if body is None:
            raise RobotError(f"frame {frame.name!r}: its joint {robot.model.names[jid]!r} is not in the MuJoCo model")
        return body, frame.placement

    half = 0.5 * np.asarray(settings.sole_size, dtype=float)
    sole_names = []
    for k, fid in enumerate(robot.sole_frames):
        body, placement = attach(fid)
        centre = placement.translation + placement.rotation @ np.array([0.0, 0.0, half[2]])
        quat = pin.Quaternion(placement.rotation)
        name = f"stsopt_sole_{k}"
        spec.body(body).add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=half.tolist(),
                                 pos=centre.tolist(), quat=[quat.w, quat.x, quat.y, quat.z],
                                 friction=friction, contype=1, conaffinity=0, mass=0.0,
                                 rgba=[0.15, 0.35, 0.85, 0.55])
        sole_names.append(name)

    classes = _joint_classes(robot, hands)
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
        if name not in body_of_joint:
            raise RobotError(f"joint {name!r} of {robot.name} is missing from the MuJoCo model")
        kp, kv = overrides.get(name, gains[classes[name]])
        iq = robot.model.joints[jid].idx_q
        lo, hi = robot.model.lowerPositionLimit[iq], robot.model.upperPositionLimit[iq]
        act = spec.add_actuator(name=f"stsopt_servo_{name}", target=name,
                                trntype=mujoco.mjtTrn.mjTRN_JOINT)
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

    model = spec.compile()
    name2id = lambda kind, n: mujoco.mj_name2id(model, kind, n)
    pairs = []
    for jid in range(2, robot.model.njoints):
        if robot.model.joints[jid].nq != 1:
            continue
        mj_id = name2id(mujoco.mjtObj.mjOBJ_JOINT, robot.model.names[jid])
        pairs.append((int(robot.model.joints[jid].idx_q), int(model.jnt_qposadr[mj_id])))
    actuators = {n: name2id(mujoco.mjtObj.mjOBJ_ACTUATOR, f"stsopt_servo_{n}") for n in actuated}
    hand_points = []
    for hname in hands:
        body, placement = attach(robot.frame_id(hname))
        hand_points.append((name2id(mujoco.mjtObj.mjOBJ_BODY, body), np.array(placement.translation)))
    return SimModel(
        model=model, robot=robot, qpos_of_pin=pairs, actuator_of_joint=actuators, joint_class=classes,
        root_body=name2id(mujoco.mjtObj.mjOBJ_BODY, root),
        floor_geom=name2id(mujoco.mjtObj.mjOBJ_GEOM, "stsopt_floor"),
        sole_geoms=[name2id(mujoco.mjtObj.mjOBJ_GEOM, n) for n in sole_names], sole_half=half,
        hand_points=hand_points, hand_frames=list(hands), mass=float(np.sum(model.body_mass)),
        settings=settings)


_MODEL_CACHE: dict = {}


def sim_model_for(manifold: Manifold, settings: SimSettings | None = None, visual: bool = False) -> SimModel:
    """The (cached) simulation model of a manifold's robot."""
    settings = settings or SimSettings()
    robot = manifold.load_robot()
    key = (id(robot), tuple(manifold.hand_frames), settings.model_key(), visual)
    if key not in _MODEL_CACHE:
        _MODEL_CACHE[key] = build_sim_model(robot, manifold.hand_frames, settings, visual=visual)
    return _MODEL_CACHE[key]


# ---------------------------------------------------------------------------
# Measurements
# ---------------------------------------------------------------------------
def _pitch(R: np.ndarray) -> float:
    """Pitch (rotation about y, Z-Y-X convention) of a rotation matrix [rad]."""
    return math.atan2(-R[2, 0], math.hypot(R[2, 1], R[2, 2]))


def _hull(points: np.ndarray) -> np.ndarray:
    """Convex hull (counter-clockwise) of 2-D points, Andrew's monotone chain."""
    pts = sorted(map(tuple, np.asarray(points).tolist()))
    if len(pts) <= 2:
        return np.array(pts)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def polygon_margin(point: np.ndarray, polygon: np.ndarray) -> float:
    """Signed distance of ``point`` inside a convex CCW polygon [m] (negative outside).

    Inside, it is the exact distance to the boundary; outside, minus the
    largest distance beyond an edge line (a lower bound of the true distance).
    """
    best = math.inf
    n = len(polygon)
    for i in range(n):
        a, b = polygon[i], polygon[(i + 1) % n]
        edge = b - a
        length = math.hypot(edge[0], edge[1])
        if length == 0.0:
            continue
        # inward normal of a CCW polygon: edge rotated by +90 degrees
        d = (edge[0] * (point[1] - a[1]) - edge[1] * (point[0] - a[0])) / length
        best = min(best, d)
    return best


def sole_corners(sim: SimModel, data) -> np.ndarray:
    """World positions of the bottom corners of the sole boxes (n_soles x 4 x 3) [m]."""
    hx, hy, hz = sim.sole_half
    local = np.array([[sx * hx, sy * hy, -hz] for sx in (-1, 1) for sy in (-1, 1)])
    out = []
    for g in sim.sole_geoms:
        R = data.geom_xmat[g].reshape(3, 3)
        out.append(data.geom_xpos[g] + local @ R.T)
    return np.array(out)


def contact_cop(sim: SimModel, data, mujoco) -> tuple[np.ndarray, float, np.ndarray]:
    """Centre of pressure on the floor from the sole contact forces.

    Returns:
        (cop (x, y) [m] or NaNs without contact, total vertical force [N],
        vertical force per sole [N]).
    """
    wrench = np.zeros(6)
    total = 0.0
    moment = np.zeros(2)
    per_sole = np.zeros(len(sim.sole_geoms))
    floor = sim.floor_geom
    for i in range(data.ncon):
        con = data.contact[i]
        g1, g2 = con.geom1, con.geom2
        if g1 == floor:
            other = g2
        elif g2 == floor:
            other = g1
        else:
            continue
        if other not in sim.sole_geoms:
            continue
        mujoco.mj_contactForce(sim.model, data, i, wrench)
        frame = con.frame.reshape(3, 3)
        fz = abs(float(frame[:, 2] @ wrench[:3]))  # vertical component of the world force
        total += fz
        moment += fz * con.pos[:2]
        per_sole[sim.sole_geoms.index(other)] += fz
    if total <= 1e-9:
        return np.full(2, np.nan), 0.0, per_sole
    return moment / total, total, per_sole


# ---------------------------------------------------------------------------
# Rollout
# ---------------------------------------------------------------------------
@dataclass
class RolloutResult:
    """Outcome of one rollout.

    Attributes:
        label: manifold label.
        peak, rise_time: M [N] and h [s] of the human force.
        success: the success criterion held until the end.
        failure_time: time of the first violation after the force started [s] (NaN on success).
        failure_reason: which check failed first ('' on success).
        fell: checks 1-3 failed (base, pitch, soles) or contact was lost: the robot fell or
            is falling; the rollout stops then. A rollout that only touched the support edge
            (check 4) continues and may recover; it still is a failure.
        fall_time: time of the fall [s] (NaN if it did not fall).
        worst_cop_margin: smallest CoP margin inside the support polygon until the end or the fall [m].
        left_band: the CoP left the band [delta-, delta+] around the soles' midpoint.
        band_excess: largest distance of the CoP beyond the band [m].
        cop_range: (min, max) CoP x relative to the soles' midpoint [m].
        max_slip: largest horizontal displacement of a sole [m].
        max_base_error, max_pitch_error: largest |base height| and |pitch| deviations [m, rad].
        flags: controller flag counts (invalid_input, saturated, invalid_posture, clipped).
        sim_time: simulated time [s]; wall_time: its cost [s] (not deterministic).
        series: time series at the monitor rate (see :func:`rollout`), or None.
    """

    label: str
    peak: float
    rise_time: float
    success: bool
    failure_time: float
    failure_reason: str
    fell: bool
    fall_time: float
    worst_cop_margin: float
    left_band: bool
    band_excess: float
    cop_range: tuple[float, float]
    max_slip: float
    max_base_error: float
    max_pitch_error: float
    flags: dict
    sim_time: float
    wall_time: float
    series: dict | None = None

    def row(self) -> dict:
        """The deterministic summary (no wall time, no series) as a flat dict."""
        d = asdict(self)
        d.pop("series")
        d.pop("wall_time")
        flags = d.pop("flags")
        lo, hi = d.pop("cop_range")
        d.update(cop_min=lo, cop_max=hi, **{f"n_{k}": v for k, v in flags.items()})
        return d


class _Reference:
    """What the rollout needs from a manifold: joint maps, Pinocchio reference placement."""

    def __init__(self, manifold: Manifold, sim: SimModel):
        import pinocchio as pin

        self.pin = pin
        self.manifold = manifold
        robot = manifold.load_robot()
        self.robot = robot
        self.iq = [robot.model.joints[robot.joint_id(n)].idx_q for n in manifold.joint_names]
        self.act = [sim.actuator_of_joint[n] for n in manifold.joint_names]
        self.qpos_adr = [dict(sim.qpos_of_pin)[i] for i in self.iq]
        self.default = np.asarray(manifold.default_posture, dtype=float)
        self.hands = [robot.frame_id(h) for h in manifold.hand_frames]
        self.data = robot.model.createData()

    def placed(self, active: np.ndarray) -> np.ndarray:
        q = self.default.copy()
        q[self.iq] = active
        return self.robot.place_root(q)

    def reference(self, active: np.ndarray) -> tuple[np.ndarray, float, float, float, float, float]:
        """(q, base height, base pitch, CoM x, mean hand x, mean hand z) of a command (Pinocchio)."""
        pin = self.pin
        q = self.placed(active)
        com = pin.centerOfMass(self.robot.model, self.data, q)
        pin.framesForwardKinematics(self.robot.model, self.data, q)
        hands = np.array([self.data.oMf[h].translation for h in self.hands])
        R = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()
        return q, float(q[2]), _pitch(R), float(com[0]), float(hands[:, 0].mean()), float(hands[:, 2].mean())


_SETTLED: dict = {}


def _settled_state(sim: SimModel, ref: _Reference, q_active: np.ndarray, settings: SimSettings) -> np.ndarray:
    """MuJoCo integration state at the force onset: the robot standing still at q(0).

    Like the robot before the person pulls: it is placed on the floor at its
    default posture (the robot's own standing posture), stands for
    (pre_roll - approach) / 2 seconds, moves its active joints to q(0) along a
    smooth cosine step in ``approach`` seconds, and holds q(0) for the rest of
    the pre-roll, at zero force. (Dropping the robot straight into q(0) instead
    starts a servo-sag transient that alone can roll the feet onto an edge.)
    The state is the same for every cell of a manifold, so it is computed once
    per process and reused (deterministic).
    """
    mujoco = import_mujoco()
    key = (id(sim), np.asarray(q_active, dtype=float).tobytes(), settings.pre_roll, settings.approach)
    if key not in _SETTLED:
        model = sim.model
        data = mujoco.MjData(model)
        q_default = ref.placed(ref.default[ref.iq])
        data.qpos[:] = sim.qpos(q_default)
        data.qvel[:] = 0.0
        for name, a in sim.actuator_of_joint.items():  # every servo holds the default posture
            data.ctrl[a] = q_default[ref.robot.model.joints[ref.robot.joint_id(name)].idx_q]
        start = np.array(ref.default[ref.iq])
        mujoco.mj_forward(model, data)
        dt = model.opt.timestep
        still = 0.5 * (settings.pre_roll - settings.approach)
        for k in range(round(settings.pre_roll / dt)):
            tau = (k * dt - still) / settings.approach if settings.approach > 0 else 1.0
            w = 0.5 - 0.5 * math.cos(math.pi * min(max(tau, 0.0), 1.0))
            data.ctrl[ref.act] = start + w * (q_active - start)
            mujoco.mj_step(model, data)
        size = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_INTEGRATION)
        state = np.empty(size)
        mujoco.mj_getState(model, data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        if len(_SETTLED) > 64:
            _SETTLED.clear()
        _SETTLED[key] = state
    return _SETTLED[key]


def rollout(manifold: Manifold, peak: float, rise_time: float, settings: SimSettings | None = None,
            posture: Callable | None = None, record: bool = True, label: str | None = None,
            sim: SimModel | None = None, human: HumanForce | None = None) -> RolloutResult:
    """Simulate the manifold controller under the human force of one (M, h) cell.

    Before t = 0 the robot stands at zero force for ``settings.pre_roll``
    seconds and moves from its default posture to q(0) (noise-free; computed
    once per manifold, see :func:`_settled_state`). Then, from t = 0, the controller runs at
    ``settings.control_rate``, the force f(t) = M sin(pi t / 2h) acts for 2h
    seconds, then ``settings.settle`` seconds at zero force.

    Args:
        manifold: the manifold (or :func:`frozen_default`).
        peak, rise_time: M [N] and h [s].
        settings: simulation settings.
        posture: s -> active joint values for the controller (default ``manifold.active``).
        record: keep the time series (``result.series``): ``t`` [s], ``force`` (applied
            total fx) and ``force_measured`` [N], ``s``, ``q_cmd`` and ``q_act`` (active
            joints) [rad], ``cop`` (x, y relative to the soles' midpoint) [m], ``cop_margin`` [m],
            ``zmp_static`` (stsopt's static ZMP of the simulated state) and ``zmp_reference``
            (of the commanded posture) [m], ``pitch`` and ``pitch_ref`` [rad], ``base_z`` and
            ``base_z_ref`` [m], ``fz_soles`` [N], ``qpos`` (MuJoCo) and ``mid_x`` [m].
        label: name in the result (default: the manifold's variant).
        sim: a prebuilt model (default: :func:`sim_model_for`).
        human: a custom force model (default: ``settings.human(peak, rise_time)``).
    """
    from stsopt.sim.control import ManifoldController

    settings = settings or SimSettings()
    mujoco = import_mujoco()
    sim = sim or sim_model_for(manifold, settings)
    human = human or settings.human(peak, rise_time, n_hands=len(manifold.hand_frames))
    crit = settings.criterion
    ref = _Reference(manifold, sim)
    controller = ManifoldController.from_manifold(manifold, posture=posture, rate=settings.control_rate,
                                                  cutoff=settings.cutoff, max_rate=settings.max_rate)
    sensor = human.sensor()
    model = sim.model
    data = mujoco.MjData(model)
    wall0 = time.perf_counter()

    cmd = controller.last
    _, z_ref, pitch_ref, com_ref, hx_ref, hz_ref = ref.reference(cmd.q)
    mujoco.mj_setState(model, data, _settled_state(sim, ref, cmd.q, settings),
                       mujoco.mjtState.mjSTATE_INTEGRATION)
    data.time = 0.0
    mujoco.mj_forward(model, data)
    sole_start = np.array([data.geom_xpos[g][:2] for g in sim.sole_geoms])

    dt = model.opt.timestep
    t_end = human.duration
    n_steps = round(t_end / dt)
    monitor_every = max(1, round(1.0 / (settings.monitor_rate * dt)))
    control_period = 1.0 / settings.control_rate
    next_control = 0.0
    tick = next_control
    target_from = np.array(cmd.q)
    interpolate = settings.setpoint == "interpolate"
    lo_band, hi_band = manifold.band
    zero3 = np.zeros(3)
    f_hand = np.zeros(3)
    n_hands = len(sim.hand_points)

    n_rec = n_steps // monitor_every + 2
    rec = None
    if record:
        d = len(ref.iq)
        rec = {k: np.full(n_rec, np.nan) for k in (
            "t", "force", "force_measured", "s", "cop_margin", "zmp_static", "zmp_reference", "pitch",
            "pitch_ref", "base_z", "base_z_ref", "mid_x")}
        rec.update(q_cmd=np.full((n_rec, d), np.nan), q_act=np.full((n_rec, d), np.nan),
                   cop=np.full((n_rec, 2), np.nan), fz_soles=np.full((n_rec, len(sim.sole_geoms)), np.nan),
                   qpos=np.full((n_rec, model.nq), np.nan))
    k_rec = 0
    measured = 0.0
    failure_time, failure_reason = math.nan, ""
    fallen, fall_time = False, math.nan
    stop_at = math.inf
    worst_margin, band_excess = math.inf, 0.0
    cop_min, cop_max = math.inf, -math.inf
    max_slip = max_base = max_pitch = 0.0

    for k in range(n_steps + 1):
        t = k * dt
        if t >= stop_at:
            break
        if t >= next_control - 1e-9:
            measured = sensor.read(t)
            target_from = np.array(data.ctrl[ref.act])
            cmd = controller.update(measured)
            _, z_ref, pitch_ref, com_ref, hx_ref, hz_ref = ref.reference(cmd.q)
            tick = next_control
            next_control += control_period
        if interpolate:
            w = min(1.0, (t - tick + dt) / control_period)
            data.ctrl[ref.act] = target_from + w * (cmd.q - target_from)
        else:
            data.ctrl[ref.act] = cmd.q
        fx_hand = human.horizontal(t) / n_hands
        data.qfrc_applied[:] = 0.0
        if fx_hand != 0.0:
            f_hand[0], f_hand[2] = fx_hand, human.vertical_ratio * fx_hand
            for body, local in sim.hand_points:
                point = data.xpos[body] + data.xmat[body].reshape(3, 3) @ local
                mujoco.mj_applyFT(model, data, f_hand, zero3, point, body, data.qfrc_applied)
        mujoco.mj_step(model, data)

        if k % monitor_every:
            continue
        # quantities of the state mj_step started from (contacts, positions are consistent)
        cop, fz_total, fz_soles = contact_cop(sim, data, mujoco)
        corners = sole_corners(sim, data)
        polygon = _hull(corners[:, :, :2].reshape(-1, 2))
        margin = polygon_margin(cop, polygon) if fz_total > 0 else -math.inf
        mid_x = float(np.mean([data.geom_xpos[g][0] for g in sim.sole_geoms]))
        R_base = data.xmat[sim.root_body].reshape(3, 3)
        base_z = float(data.xpos[sim.root_body][2])
        pitch = _pitch(R_base)
        f_total = human.total(t)
        hand_pts = np.array([data.xpos[b] + data.xmat[b].reshape(3, 3) @ p for b, p in sim.hand_points])
        com_x = float(data.subtree_com[sim.root_body][0])
        if record:
            rec["t"][k_rec] = t
            rec["force"][k_rec] = f_total[0]
            rec["force_measured"][k_rec] = measured
            rec["s"][k_rec] = cmd.s
            rec["q_cmd"][k_rec] = cmd.q
            rec["q_act"][k_rec] = data.qpos[ref.qpos_adr]
            rec["cop"][k_rec] = cop - np.array([mid_x, np.mean([data.geom_xpos[g][1] for g in sim.sole_geoms])])
            rec["cop_margin"][k_rec] = margin
            rec["zmp_static"][k_rec] = zmp_full(com_x, hand_pts[:, 0].mean(), hand_pts[:, 2].mean(),
                                                f_total[0], f_total[2], sim.mass) - mid_x
            rec["zmp_reference"][k_rec] = zmp_full(com_ref, hx_ref, hz_ref, f_total[0], f_total[2], sim.mass)
            rec["pitch"][k_rec], rec["pitch_ref"][k_rec] = pitch, pitch_ref
            rec["base_z"][k_rec], rec["base_z_ref"][k_rec] = base_z, z_ref
            rec["fz_soles"][k_rec] = fz_soles
            rec["qpos"][k_rec] = data.qpos
            rec["mid_x"][k_rec] = mid_x
            k_rec += 1
        if t < 0.0 or fallen:
            continue
        # criterion, from the force onset until the robot has fallen
        worst_margin = min(worst_margin, margin)
        if fz_total > 0:
            x_rel = float(cop[0]) - mid_x
            cop_min, cop_max = min(cop_min, x_rel), max(cop_max, x_rel)
            band_excess = max(band_excess, lo_band - x_rel, x_rel - hi_band)
        slip = float(np.max(np.linalg.norm(
            np.array([data.geom_xpos[g][:2] for g in sim.sole_geoms]) - sole_start, axis=1)))
        max_slip = max(max_slip, slip)
        base_err, pitch_err = abs(base_z - z_ref), abs(pitch - pitch_ref)
        max_base, max_pitch = max(max_base, base_err), max(max_pitch, pitch_err)
        tilt = max(math.acos(min(1.0, float(data.geom_xmat[g][8]))) for g in sim.sole_geoms)
        lift = float(np.max(corners[:, :, 2].mean(axis=1)))
        reason = ""
        if base_err > crit.base_height_tol:
            reason = f"base height off by {base_err:.3f} m"
        elif pitch_err > crit.pitch_tol:
            reason = f"trunk pitch off by {pitch_err:.3f} rad"
        elif tilt > crit.sole_tilt_max:
            reason = f"sole tilted {tilt:.3f} rad"
        elif lift > crit.sole_lift_max:
            reason = f"sole lifted {lift * 1e3:.1f} mm"
        elif fz_total <= 0.0:
            reason = "no sole contact"
        if reason:  # fallen (or falling): the rollout ends after ``after_failure``
            fallen, fall_time = True, t
            stop_at = t + settings.after_failure
        elif margin < crit.cop_margin_min:
            reason = f"CoP at the support edge (margin {margin * 1e3:.1f} mm)"
        if reason and math.isnan(failure_time):
            failure_time, failure_reason = t, reason

    series = None
    if record:
        series = {key: value[:k_rec] for key, value in rec.items()}
    success = math.isnan(failure_time)
    return RolloutResult(
        label=label or manifold.variant, peak=float(peak), rise_time=float(rise_time), success=success,
        failure_time=failure_time, failure_reason=failure_reason, fell=fallen, fall_time=fall_time,
        worst_cop_margin=float(worst_margin), left_band=bool(band_excess > 0.0),
        band_excess=float(max(band_excess, 0.0)),
        cop_range=(float(cop_min), float(cop_max)), max_slip=float(max_slip),
        max_base_error=float(max_base), max_pitch_error=float(max_pitch), flags=controller.flags,
        sim_time=float(min(k * dt, t_end)), wall_time=time.perf_counter() - wall0,
        series=series)


# ---------------------------------------------------------------------------
# Grid
# ---------------------------------------------------------------------------
@dataclass
class GridResult:
    """Results of a grid over (M, h) for several manifolds.

    Attributes:
        labels: manifold labels, in order.
        peaks, rise_times: grid values of M [N] and h [s].
        results: label -> list of :class:`RolloutResult` (M-major: index i_M * len(h) + i_h).
        wall_time: total wall time [s]; jobs: worker processes used.
    """

    labels: list[str]
    peaks: np.ndarray
    rise_times: np.ndarray
    results: dict[str, list[RolloutResult]]
    wall_time: float
    jobs: int

    def success_matrix(self, label: str) -> np.ndarray:
        """Success (len(h) x len(M), rows = h) of one manifold."""
        out = np.zeros((len(self.rise_times), len(self.peaks)), dtype=bool)
        for r in self.results[label]:
            i = int(np.argmin(np.abs(self.peaks - r.peak)))
            j = int(np.argmin(np.abs(self.rise_times - r.rise_time)))
            out[j, i] = r.success
        return out

    def counts(self) -> dict[str, int]:
        """Number of successful cells per manifold."""
        return {label: int(sum(r.success for r in self.results[label])) for label in self.labels}

    def upright_counts(self) -> dict[str, int]:
        """Number of cells per manifold where the robot did not fall (checks 1-3 held)."""
        return {label: int(sum(not r.fell for r in self.results[label])) for label in self.labels}


_WORKER: dict = {}


def exported_posture(path: str | os.PathLike, manifold: Manifold) -> Callable:
    """The compiled ``active_of_s`` of an export folder (``stsopt export``), checked against ``manifold``."""
    from stsopt.export.export import load_exported

    exported = load_exported(path)
    if list(exported.joint_names) != list(manifold.joint_names):
        raise SimulationError(f"{path}: the export's joints {exported.joint_names} differ from the "
                              f"manifold's {manifold.joint_names}")
    return exported.active_of_s


def _worker_init(references: list[tuple[str, str, dict, str | None]], settings: SimSettings) -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    refs = []
    for label, kind, payload, export in references:
        manifold = _reference_of(kind, payload)
        refs.append((label, manifold, exported_posture(export, manifold) if export else None))
    _WORKER["refs"] = refs
    _WORKER["settings"] = settings


def _run_task(task: tuple[int, int, float, float]) -> tuple[int, RolloutResult]:
    index, ref_index, peak, rise = task
    label, manifold, posture = _WORKER["refs"][ref_index]
    result = rollout(manifold, peak, rise, _WORKER["settings"], posture=posture, record=False, label=label)
    return index, result


class _Progress:
    def __init__(self, total: int, stream=None, every: float = 0.5):
        self.total, self.done, self.failed = total, 0, 0
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.perf_counter()
        self.last = -math.inf
        self.every = every
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def update(self, ok: bool) -> None:
        self.done += 1
        self.failed += not ok
        now = time.perf_counter()
        if self.done < self.total and now - self.last < (self.every if self.tty else 10 * self.every):
            return
        self.last = now
        elapsed = now - self.t0
        left = elapsed / self.done * (self.total - self.done)
        width = 30
        bar = "#" * int(width * self.done / self.total)
        line = (f"[simulate] [{bar:<{width}}] {self.done}/{self.total} rollouts, {self.failed} failed, "
                f"{elapsed:.1f} s elapsed, ~{left:.0f} s left")
        end = "\r" if self.tty and self.done < self.total else "\n"
        print(line, end=end, file=self.stream, flush=True)


def run_grid(manifolds: Sequence[Manifold], peaks: Sequence[float], rise_times: Sequence[float],
             settings: SimSettings | None = None, jobs: int = 1, labels: Sequence[str] | None = None,
             progress: bool = True, stream=None, exports: Sequence[str | None] | None = None) -> GridResult:
    """Run every (M, h) cell for every manifold, over ``jobs`` processes.

    Results do not depend on ``jobs`` (every rollout starts from a fresh state).

    Args:
        manifolds: manifolds (and :func:`frozen_default` references).
        peaks, rise_times: grid values of M [N] and h [s].
        settings: simulation settings.
        jobs: worker processes (1: run in this process).
        labels: names of the manifolds (default: their variants).
        progress: print a progress line on ``stream`` (default stderr).
        exports: per manifold, an export folder (``stsopt export``) whose compiled
            ``active_of_s`` the controller calls instead of ``Manifold.active``, or None.
    """
    import multiprocessing

    settings = settings or SimSettings()
    if not isinstance(jobs, int) or jobs < 1:
        raise SimulationError(f"jobs = {jobs!r}: expected an integer >= 1")
    labels = list(labels) if labels is not None else [m.variant for m in manifolds]
    if len(set(labels)) != len(labels):
        raise SimulationError(f"manifold labels {labels} are not unique")
    peaks = np.asarray(peaks, dtype=float)
    rise_times = np.asarray(rise_times, dtype=float)
    tasks = []
    for r, _ in enumerate(manifolds):
        for i, peak in enumerate(peaks):
            for j, rise in enumerate(rise_times):
                tasks.append((len(tasks), r, float(peak), float(rise)))
    exports = list(exports) if exports is not None else [None] * len(manifolds)
    if len(exports) != len(manifolds):
        raise SimulationError(f"exports: {len(exports)} entries for {len(manifolds)} manifolds")
    references = [(label, _kind_of(m), m.payload, None if e is None else str(e))
                  for label, m, e in zip(labels, manifolds, exports)]
    bar = _Progress(len(tasks), stream) if progress else None
    out: list[RolloutResult | None] = [None] * len(tasks)
    t0 = time.perf_counter()
    # longest rollouts first: better load balance, same results
    order = sorted(tasks, key=lambda task: -task[3])
    if jobs == 1:
        _worker_init(references, settings)
        for task in order:
            index, result = _run_task(task)
            out[index] = result
            if bar:
                bar.update(result.success)
    else:
        # fork (Linux): workers inherit the loaded modules and need no __main__ guard
        methods = multiprocessing.get_all_start_methods()
        ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
        with ctx.Pool(processes=jobs, initializer=_worker_init, initargs=(references, settings)) as pool:
            for index, result in pool.imap_unordered(_run_task, order, chunksize=1):
                out[index] = result
                if bar:
                    bar.update(result.success)
    results = {label: [] for label in labels}
    for task, result in zip(tasks, out):
        results[labels[task[1]]].append(result)
    return GridResult(labels=labels, peaks=peaks, rise_times=rise_times, results=results,
                      wall_time=time.perf_counter() - t0, jobs=jobs)
