"""Whole-body QP balance controllers: what a humanoid lab would run instead of a precomputed manifold.

`WholeBodyController` (`stsopt simulate --controller wbc`) is a differential
inverse-kinematics QP solved by pink (`pin-pink`, on Pinocchio like the rest
of stsopt; the QP solver through qpsolvers, DAQP by default) at
`WbcSettings.rate` (100 Hz). Every tick it solves for the joint velocity v
that best meets, in the least-squares sense of pink's weighted costs:

- both soles: hard equality constraints (contacts: their placement does not move);
- the CoM: its x (and y) at the point where the static ZMP of eq. 1 with the
  *measured* hand force stays at the support centre (the soles' midpoint),
  x_com = ((m g - f_z) x_c - f_x z_hand + f_z x_hand) / (m g), with x_c = 0 and the
  hands' height and x from the QP's own configuration;
- the posture: the robot's default posture;
- the hands: their placement at the force onset (the person's grip);

within the joint position and velocity limits. v is integrated over one tick
into the QP's configuration, whose active joints are the position references
of the same PD servos the manifold controllers drive (the QP integrates its
own reference, as position-controlled whole-body control on Talos does; it
reads the measured force, not the measured joints). The QP acts on the
manifold's active joints and the floating base (a Pinocchio reduced model:
the other joints locked at the default posture, where their servos hold them
for every controller), so both sides move the same joints.

`wbc+manifold` is the same QP with the manifold as its reference: q(s) as the
posture target and the manifold's CoM x_com(s) as the CoM target, s = f / f_max
of the measured force (the paper's map).

Why pink and not TSID or mink: stsopt's kinematics are Pinocchio's; pink's QP
is over velocities, whose integral is a position reference for the PD servos
that every controller here drives (TSID's is over accelerations and torques),
and its task Jacobians come from the same Pinocchio model that the tests
check against (mink would work on the MuJoCo model, i.e. the simulated robot
itself, an unfair advantage over the manifold that sees only Pinocchio's).
"""

from __future__ import annotations

import math

import numpy as np

from stsopt.model.zmp import GRAVITY
from stsopt.sim.control import Command, Controller, Observation
from stsopt.sim.human import SimulationError
from stsopt.sim.settings import WbcSettings

INSTALL_HINT = "pip install 'stsopt[wbc]' (pin-pink, qpsolvers, daqp)"


def import_pink():
    """The `pink` module (PyPI `pin-pink`) and `qpsolvers`, or a one-line `SimulationError` saying how to install."""
    try:
        import pink
        import qpsolvers
    except ImportError:
        raise SimulationError(f"controller wbc: needs the pink library: {INSTALL_HINT}") from None
    return pink, qpsolvers


def check_wbc(settings: WbcSettings):
    """pink, qpsolvers and the settings' QP solver are installed (else a one-line `SimulationError`); returns
    the `pink` module."""
    pink, qpsolvers = import_pink()
    if settings.solver not in qpsolvers.available_solvers:
        raise SimulationError(f"controller setting solver = {settings.solver!r}: expected one of the installed "
                              f"QP solvers ({', '.join(qpsolvers.available_solvers) or 'none'})")
    return pink


class WholeBodyModel:
    """The QP's robot: the manifold's Pinocchio model reduced to the floating base and the active joints.

    Attributes:
        model: the reduced Pinocchio model (the other joints locked at the default posture).
        full_model: the robot's model.
        q_default: the default posture placed on the feet, in the reduced model's coordinates.
        active_q: index in the reduced configuration of each active joint (in `joint_names` order).
        sole_frames, hand_frames: frame names.
        mass: total mass [kg].
    """

    def __init__(self, manifold):
        import pinocchio as pin

        self.pin = pin
        robot = manifold.load_robot()
        full = robot.model
        self.robot, self.full_model = robot, full
        self.joint_names = list(manifold.joint_names)
        keep = set(self.joint_names)
        locked = [j for j in range(1, full.njoints) if full.names[j] not in keep and full.joints[j].nq == 1]
        self.full_default = robot.place_root(np.asarray(manifold.default_posture, dtype=float))
        self.model = pin.buildReducedModel(full, locked, self.full_default)
        root = self.model.getJointId("root_joint") if self.model.existJointName("root_joint") else 1
        if self.model.joints[root].nq != 7:
            raise SimulationError("controller wbc: expected a robot with a free-flyer root joint")
        self._full_index = list(range(7))  # reduced configuration index -> full configuration index
        for j in range(1, self.model.njoints):
            if j != root:
                self._full_index.append(full.joints[full.getJointId(self.model.names[j])].idx_q)
        self.active_q = [self.model.joints[self.model.getJointId(n)].idx_q for n in self.joint_names]
        self.q_default = self.reduced(self.full_default)
        self.sole_frames = [full.frames[f].name for f in robot.sole_frames]
        self.hand_frames = list(manifold.hand_frames)
        self.mass = float(robot.mass)

    def reduced(self, q_full: np.ndarray) -> np.ndarray:
        """The reduced configuration of a full one (free flyer and active joints)."""
        return np.asarray(q_full, dtype=float)[self._full_index].copy()

    def full(self, q: np.ndarray) -> np.ndarray:
        """The full configuration of a reduced one (the locked joints at the default posture)."""
        out = self.full_default.copy()
        out[self._full_index] = q
        return out

    def with_active(self, active: np.ndarray) -> np.ndarray:
        """The default posture with these active joint values, placed on the feet (reduced coordinates)."""
        q = self.full_default.copy()
        q[[self._full_index[i] for i in self.active_q]] = active
        return self.reduced(self.robot.place_root(q, self.robot.create_data()))


class WholeBodyController(Controller):
    """The whole-body QP (see the module docstring); `manifold_reference` makes it `wbc+manifold`.

    Args:
        body: the `WholeBodyModel`.
        settings: its `WbcSettings`.
        lower, upper: joint limits of the active joints [rad].
        f_max: force at s = 1 [N] (for the flags and the manifold reference).
        initial: active joint values it starts from and stands at before the pull [rad].
        manifold_reference: None (`wbc`), or (posture(s) -> active joint values, x_com(s) -> CoM x [m]).
    """

    def __init__(self, body: WholeBodyModel, settings: WbcSettings, lower, upper, f_max: float, initial,
                 manifold_reference=None):
        pink = check_wbc(settings)
        from pink.tasks import ComTask, FrameTask, PostureTask

        self.pink, self.body, self.settings = pink, body, settings
        self.tick_rate = float(settings.rate)
        self.period = 1.0 / self.tick_rate
        self.lower, self.upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
        self.f_max = float(f_max)
        self.initial = np.clip(np.asarray(initial, dtype=float), self.lower, self.upper)
        self.manifold_reference = manifold_reference
        self.soles = [FrameTask(f, position_cost=1.0, orientation_cost=1.0) for f in body.sole_frames]
        self.com = ComTask(cost=np.array([settings.com_cost, settings.com_cost, 0.0]), gain=settings.com_gain)
        self.posture_task = PostureTask(cost=settings.posture_cost, gain=settings.posture_gain)
        self.hands = [FrameTask(f, position_cost=settings.hand_cost, orientation_cost=settings.hand_orientation_cost)
                      for f in body.hand_frames]
        self.data = body.model.createData()
        self.reset()

    # State ----------------------------------------------------------------
    def reset(self) -> None:
        """Back to the initial posture; the grip, the soles and the CoM targets taken there."""
        pink = self.pink
        q0 = self.body.with_active(self.initial)
        self.configuration = pink.Configuration(self.body.model, self.data, q0)
        for task in (*self.soles, *self.hands, self.com):
            task.set_target_from_configuration(self.configuration)
        self.com_start = self.com.target_com.copy()
        self.posture_task.set_target(q0)
        self._posture_target = q0.copy()
        self.n_steps = self.n_invalid_input = self.n_saturated = self.n_invalid_posture = self.n_clipped = 0
        self.q = self.initial.copy()
        self.last = Command(force=0.0, s=0.0, q=self.q.copy())

    @property
    def flags(self) -> dict[str, int]:
        return {"invalid_input": self.n_invalid_input, "saturated": self.n_saturated,
                "invalid_posture": self.n_invalid_posture, "clipped": self.n_clipped}

    # Task quantities (also what the tests check against numeric Pinocchio) -------------------------
    def hand_mean(self) -> np.ndarray:
        """Mean world position of the hand frames in the QP's configuration [m]."""
        return np.mean([self.configuration.get_transform_frame_to_world(f).translation
                        for f in self.body.hand_frames], axis=0)

    def com_target_x(self, force: float, vertical: float, s: float) -> float:
        """The CoM task's x target [m] (relative to the soles' midpoint) under the measured forces [N]."""
        if self.manifold_reference is not None:
            return float(self.manifold_reference[1](s))
        weight = self.body.mass * GRAVITY
        hand = self.hand_mean()
        return float((-force * hand[2] + vertical * hand[0]) / weight)  # eq. 1 solved for x_com at x_zmp = 0

    # One control tick -----------------------------------------------------
    def step(self, obs: Observation) -> Command:
        """One QP tick (the `Controller` protocol)."""
        pink = self.pink
        self.n_steps += 1
        try:
            f, f_v = float(obs.force), float(obs.force_vertical)
        except (TypeError, ValueError):
            f, f_v = math.nan, math.nan
        if not (math.isfinite(f) and math.isfinite(f_v)):
            self.n_invalid_input += 1
            self.last = Command(force=f, s=self.last.s, q=self.q.copy(), invalid_input=True)
            return self.last
        saturated = f > self.f_max
        self.n_saturated += saturated
        s = min(max(f / self.f_max, 0.0), 1.0)
        target = self.com_start.copy()
        target[0] = self.com_target_x(f, f_v, s)
        self.com.set_target(target)
        if self.manifold_reference is not None:  # pink's posture task ignores the floating base
            self._posture_target[self.body.active_q] = self.manifold_reference[0](s)
            self.posture_task.set_target(self._posture_target)
        try:
            v = pink.solve_ik(self.configuration, [self.com, self.posture_task, *self.hands], self.period,
                              solver=self.settings.solver, damping=self.settings.damping,
                              constraints=self.soles, safety_break=False)
        except pink.exceptions.NoSolutionFound:
            self.n_invalid_posture += 1
            self.last = Command(force=f, s=s, q=self.q.copy(), saturated=saturated, invalid_posture=True)
            return self.last
        self.configuration.integrate_inplace(v, self.period)
        q = self.configuration.q[self.body.active_q]
        clipped = bool(np.any(q < self.lower) or np.any(q > self.upper))
        self.n_clipped += clipped
        self.q = np.clip(q, self.lower, self.upper)
        self.last = Command(force=f, s=s, q=self.q.copy(), saturated=saturated, clipped=clipped)
        return self.last


_BODIES: dict[str, WholeBodyModel] = {}


def body_of(manifold) -> WholeBodyModel:
    """The manifold's `WholeBodyModel`, built once per robot and joint set per process."""
    key = f"{manifold.robot}:{','.join(manifold.joint_names)}:{np.asarray(manifold.default_posture).tobytes().hex()}"
    if key not in _BODIES:
        _BODIES[key] = WholeBodyModel(manifold)
    return _BODIES[key]


def _limits(manifold, body: WholeBodyModel) -> tuple[np.ndarray, np.ndarray]:
    full = body.full_model
    iq = [full.joints[full.getJointId(n)].idx_q for n in manifold.joint_names]
    return full.lowerPositionLimit[iq], full.upperPositionLimit[iq]


_REST: dict[tuple, np.ndarray] = {}

#: the QP at zero force has converged when no active joint moves more than this in one tick [rad]
REST_TOLERANCE = 1e-9
#: most ticks to get there
REST_TICKS = 5000


def rest_posture(body: WholeBodyModel, settings: WbcSettings, lower, upper, f_max: float) -> np.ndarray:
    """The active joints where the `wbc` QP comes to rest at zero force, from the default posture.

    The default posture's CoM is not exactly above the support centre (Talos: 5.7 mm in front of it), so
    the QP would move the CoM there in its first ticks, and that sudden shift alone swings the CoP by
    centimetres. Like a lab's robot, the controller starts at its own zero-force solution (the
    simulation's pre-roll moves the robot there before the pull). Computed once per model and settings.
    """
    key = (id(body), settings)
    if key not in _REST:
        ctrl = WholeBodyController(body, settings, lower, upper, f_max, initial=body.q_default[body.active_q])
        at_rest = Observation.of_force(0.0)
        for _ in range(REST_TICKS):
            before = ctrl.q.copy()
            ctrl.step(at_rest)
            if float(np.max(np.abs(ctrl.q - before))) < REST_TOLERANCE:
                break
        _REST[key] = ctrl.q.copy()
    return _REST[key]


def wbc(manifold, posture, settings) -> WholeBodyController:
    """The `wbc` controller of one rollout: it starts and stands at its own zero-force solution (`rest_posture`)."""
    if manifold.dims != 1:
        raise SimulationError("controller wbc: expected a 1-D manifold's problem (a horizontal pull)")
    body = body_of(manifold)
    lower, upper = _limits(manifold, body)
    initial = rest_posture(body, settings.wbc, lower, upper, manifold.f_max)
    return WholeBodyController(body, settings.wbc, lower, upper, manifold.f_max, initial=initial)


def wbc_manifold(manifold, posture, settings) -> WholeBodyController:
    """The `wbc+manifold` controller of one rollout: q(s) as the posture target, x_com(s) as the CoM target."""
    from stsopt.sim.governor import pendulum_of

    if manifold.dims != 1:
        raise SimulationError("controller wbc+manifold: expected a 1-D manifold q(s)")
    body = body_of(manifold)
    lower, upper = _limits(manifold, body)
    posture = posture or manifold.active
    pendulum = pendulum_of(manifold)
    reference = (lambda s: np.asarray(posture(s), dtype=float).ravel(), lambda s: pendulum.at(s)[0])
    return WholeBodyController(body, settings.wbc, lower, upper, manifold.f_max,
                               initial=np.asarray(posture(0.0), dtype=float).ravel(), manifold_reference=reference)
