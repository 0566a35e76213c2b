"""Settings of the simulation: the model, the controller's rate, the human force and the success thresholds."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from stsopt.problem.sections import SERVO_CLASSES
from stsopt.sim.human import HumanForce, SimulationError

#: servo gains (kp [N m / rad], kv [N m s / rad]) per joint class (facts.md, measured on Talos)
DEFAULT_GAINS = (("leg", 5000.0, 100.0), ("torso", 5000.0, 100.0), ("arm", 500.0, 10.0), ("other", 100.0, 2.0))

#: MuJoCo integrators by name (`SimSettings.integrator`)
INTEGRATORS = {"implicitfast": "mjINT_IMPLICITFAST", "implicit": "mjINT_IMPLICIT", "euler": "mjINT_EULER",
               "rk4": "mjINT_RK4"}

#: physics engines by name (`SimSettings.engine`; `stsopt.sim.engine`)
ENGINES = {"mujoco": "MuJoCo (default): implicitfast integrator, elliptic friction cone, position servos",
           "pybullet": "PyBullet (pip install 'stsopt[pybullet]'): explicit PD torques with the same gains"}

GAINS_HINT = ("expected CLASS=KP/KV[,CLASS=KP/KV...] with CLASS in leg, torso, arm, other "
              "(legs = leg and torso), KP > 0, KV >= 0, e.g. leg=20000/400,torso=20000/400,arm=500/10")


def parse_gains(text, base: tuple = (), what: str = "--gains") -> tuple:
    """`"leg=20000/400,torso=20000/400"` (or a list of such items) -> `base` with those classes set.

    `legs` sets both `leg` and `torso`. Returns (class, kp, kv) tuples of the classes in `base` or
    in `text`, in the order of `SERVO_CLASSES` (a class in neither is left to the robot:
    `stsopt.sim.adapt.servo_gains`).

    Raises:
        SimulationError: naming the offending item and what was expected.
    """
    gains = {name: (float(kp), float(kv)) for name, kp, kv in base}
    items = [text] if isinstance(text, str) else list(text)
    parts = [p.strip() for item in items for p in str(item).split(",")]
    for part in parts:
        name, sep, spec = part.partition("=")
        name = name.strip()
        classes = ["leg", "torso"] if name == "legs" else [name]
        if not sep or any(c not in SERVO_CLASSES for c in classes):
            raise SimulationError(f"{what} {part!r}: {GAINS_HINT}")
        try:
            kp, kv = (float(v) for v in spec.split("/"))
        except ValueError:
            raise SimulationError(f"{what} {part!r}: {GAINS_HINT}") from None
        if not (math.isfinite(kp) and math.isfinite(kv) and kp > 0 and kv >= 0):
            raise SimulationError(f"{what} {part!r}: expected KP > 0 and KV >= 0 (finite)")
        for c in classes:
            gains[c] = (kp, kv)
    return tuple((name, *gains[name]) for name in SERVO_CLASSES if name in gains)


def gains_text(gains: tuple) -> str:
    """`leg 5000/100, torso 5000/100, ...` (kp/kv per class)."""
    return ", ".join(f"{n} {kp:g}/{kv:g}" for n, kp, kv in gains)


#: allowed range (low, high, unit) of the numeric settings (CLI options and ensemble members alike);
#: the settings of `OPEN_BELOW` must be above their low bound. The bounds keep a grid from taking hours
#: (a 10 us step is 200 times the default's cost) and refuse values no experiment means.
RANGES = {
    "timestep": (1e-4, 0.01, "s"),
    "control_rate": (0.1, 1000.0, "Hz"),
    "monitor_rate": (1.0, 10000.0, "Hz"),
    "pre_roll": (0.0, 60.0, "s"),
    "approach": (0.0, 60.0, "s"),
    "settle": (0.0, 60.0, "s"),
    "friction": (0.0, 10.0, ""),
    "impratio": (0.0, 1e4, ""),
    "vertical_ratio": (-1.0, 1.0, ""),
    "noise_std": (0.0, 2000.0, "N"),
    "seed": (0, 2**32 - 1, ""),
    "latency": (0.0, 10.0, "s"),
    "fall_ratio": (0.0, 100.0, ""),
    "rise_time": (0.0, 60.0, "s"),
    "plateau": (0.0, 60.0, "s"),
    "tremor": (0.0, 2000.0, "N"),
    "mass_scale": (0.0, 10.0, ""),
    "com_shift": (-0.5, 0.5, "m"),
    "after_failure": (0.0, 60.0, "s"),
    "cutoff": (0.0, 1000.0, "Hz"),
    "max_rate": (0.0, 1000.0, "1/s"),
}
OPEN_BELOW = {"friction", "impratio", "fall_ratio", "rise_time", "mass_scale", "cutoff", "max_rate"}
#: the settings that may also be None (off)
OPTIONAL = {"cutoff", "max_rate", "rise_time"}


def range_text(key: str) -> str:
    """`a number in [0, 60] s` for a key of `RANGES`."""
    lo, hi, unit = RANGES[key]
    kind = "an integer" if key == "seed" else "a finite number"
    return f"{kind} in {'(' if key in OPEN_BELOW else '['}{lo:g}, {hi if key == 'seed' else format(hi, 'g')}]" + (
        f" {unit}" if unit else "")


@dataclass(frozen=True)
class WbcSettings:
    """Settings of the whole-body QP controllers `wbc` and `wbc+manifold` (`stsopt.sim.wbc`).

    Costs are pink's: a task's weight per unit of its error ([cost] / [m] or [cost] / [rad]).
    Gains are pink's task gains in (0, 1]: the fraction of a task's error corrected per control step
    (time constant period / gain).

    Attributes:
        rate: QP rate [Hz] (its own rate, not `SimSettings.control_rate`).
        com_cost: weight of the CoM's x and y error [cost / m].
        com_gain: gain of the CoM task (0.02 at 100 Hz: a 0.5 s time constant; picked by
            `benchmarks/wbc_tuning.py`, docs/simulation.md).
        posture_cost: weight of the posture error [cost / rad].
        posture_gain: gain of the posture task.
        hand_cost: weight of the hands' position error from the grip [cost / m].
        hand_orientation_cost: weight of the hands' orientation error [cost / rad].
        damping: pink's Tikhonov damping of the QP.
        solver: the QP solver's name in qpsolvers (e.g. daqp, proxqp, quadprog).
    """

    rate: float = 100.0
    com_cost: float = 10.0
    com_gain: float = 0.02
    posture_cost: float = 0.1
    posture_gain: float = 0.02
    hand_cost: float = 1.0
    hand_orientation_cost: float = 0.0
    damping: float = 1e-6
    solver: str = "daqp"

    def __post_init__(self):
        for key in WBC_KEYS:
            value = getattr(self, key)
            lo, hi, unit, open_below = WBC_RANGES[key]
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                    and lo <= value <= hi) or (open_below and value == lo):
                raise SimulationError(f"controller setting {key} = {value!r}: expected a finite number in "
                                      f"{'(' if open_below else '['}{lo:g}, {hi:g}]{' ' + unit if unit else ''}")
        if not (isinstance(self.solver, str) and self.solver):
            raise SimulationError(f"controller setting solver = {self.solver!r}: expected a QP solver name "
                                  f"of qpsolvers (e.g. daqp)")


#: (low, high, unit, low excluded) of each numeric `WbcSettings` field
WBC_RANGES = {
    "rate": (1.0, 1000.0, "Hz", False),
    "com_cost": (0.0, 1e6, "cost/m", False),
    "com_gain": (0.0, 1.0, "", True),
    "posture_cost": (0.0, 1e6, "cost/rad", False),
    "posture_gain": (0.0, 1.0, "", True),
    "hand_cost": (0.0, 1e6, "cost/m", False),
    "hand_orientation_cost": (0.0, 1e6, "cost/rad", False),
    "damping": (0.0, 1e3, "", False),
}
WBC_KEYS = tuple(WBC_RANGES)

WBC_HINT = ("expected KEY=VALUE[,KEY=VALUE...] with KEY in " + ", ".join((*WBC_KEYS, "solver")) +
            ", e.g. rate=200,com_gain=0.02")


def parse_wbc(text, base: WbcSettings | None = None, what: str = "--wbc") -> WbcSettings:
    """`"rate=200,com_gain=0.02"` (or a list of such items) -> `base` (default `WbcSettings()`) with those
    fields replaced.

    Raises:
        SimulationError: naming the offending item and what was expected.
    """
    base = base or WbcSettings()
    items = [text] if isinstance(text, str) else list(text)
    changes = {}
    for part in (p.strip() for item in items for p in str(item).split(",")):
        key, sep, value = (s.strip() for s in part.partition("="))
        if not sep or key not in (*WBC_KEYS, "solver") or not value:
            raise SimulationError(f"{what} {part!r}: {WBC_HINT}")
        if key == "solver":
            changes[key] = value
            continue
        try:
            changes[key] = float(value)
        except ValueError:
            raise SimulationError(f"{what} {part!r}: {key} must be a number; {WBC_HINT}") from None
    return replace(base, **changes)


@dataclass(frozen=True)
class Criterion:
    """Thresholds of the success criterion (the checks are in `stsopt.sim.verdict`).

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
        integrator: MuJoCo integrator, `implicitfast` (default), `implicit`, `euler` or `rk4`.
        control_rate: controller rate [Hz] (paper: 20).
        monitor_rate: rate of the criterion checks and of the recorded series [Hz].
        pre_roll: time at zero force before the human force starts [s]: the robot
            stands at its default posture, moves to q(0) in `approach` seconds
            (in the middle of the pre-roll) and stands still at q(0).
        approach: duration of the move from the default posture to q(0) [s].
        settle: time after the force returns to zero [s].
        sole_size: box of each sole (length x, width y, thickness z) [m], centred on the sole frame;
            None: from the artifact's problem (`zmp.foot_edges`, `zmp.foot_width`; `stsopt.sim.adapt`).
        friction: sliding friction of soles and floor.
        impratio: MuJoCo frictional-to-normal impedance ratio.
        gains: (class, kp, kv) of joint classes `leg`, `torso`, `arm`, `other` that replace the robot's
            (the problem's `sim.gains`, else scaled from the robot's mass: `stsopt.sim.adapt`); `()`: the robot's.
        gain_scale: (class, kp factor, kv factor) that multiply the gains of those classes, the robot's or
            `gains` (an ensemble member stiffer or better damped than whatever robot and base it runs on,
            e.g. `stiff`: legs x4 / x4).
        gain_overrides: (joint name, kp, kv) for single joints.
        effort_limits: clamp servo torques to the URDF effort limits.
        cutoff: controller low-pass cut-off [Hz] (None: off).
        max_rate: controller rate limit on s [1/s] (None: off).
        setpoint: how the servos receive the 20 Hz commands: `"interpolate"` ramps the
            servo targets linearly from the previous command to the new one over one
            control period (what a robot's joint controller does with a setpoint stream;
            one period of delay), `"hold"` steps them (zero-order hold).
        vertical_ratio: vertical human force fz = vertical_ratio * fx (off by default).
        noise_std: std of the noise on the measured force [N] (off by default).
        seed: seed of that noise (and of the tremor).
        latency: delay of the force sensor [s] (the controller reads f(t - latency)).
        fall_ratio: fall time of the pull / the cell's h (1: the paper's sinusoid; asymmetric otherwise).
        rise_time: rise time of the pull [s] in every cell, in place of the cell's h (None: h); the
            fall keeps the cell's h (times `fall_ratio`), so the cells still differ by h (a jerky pull).
        plateau: time the pull holds its peak between rise and fall [s].
        tremor: std of a human tremor on the applied force at the peak [N].
        mass_scale: every body's mass and inertia times this (the controller keeps the nominal model).
        com_shift: the whole-body CoM moved forward by this [m] (the root link's CoM moved by
            com_shift * total mass / root mass along the base x axis).
        after_failure: keep simulating this long after a fall [s] (for figures).
        criterion: success thresholds.
        engine: physics engine, a name of `ENGINES` (`mujoco` by default; `stsopt.sim.engine`).
        wbc: settings of the whole-body QP controllers (`wbc`, `wbc+manifold`).
    """

    timestep: float = 0.002
    integrator: str = "implicitfast"
    control_rate: float = 20.0
    monitor_rate: float = 100.0
    pre_roll: float = 4.0
    approach: float = 2.0
    settle: float = 2.0
    sole_size: tuple[float, float, float] | None = None
    friction: float = 1.0
    impratio: float = 100.0
    gains: tuple = ()
    gain_scale: tuple = ()
    gain_overrides: tuple = ()
    effort_limits: bool = False
    cutoff: float | None = None
    max_rate: float | None = None
    setpoint: str = "interpolate"
    vertical_ratio: float = 0.0
    noise_std: float = 0.0
    seed: int = 0
    latency: float = 0.0
    fall_ratio: float = 1.0
    rise_time: float | None = None
    plateau: float = 0.0
    tremor: float = 0.0
    mass_scale: float = 1.0
    com_shift: float = 0.0
    after_failure: float = 0.0
    criterion: Criterion = field(default_factory=Criterion)
    engine: str = "mujoco"
    wbc: WbcSettings = field(default_factory=WbcSettings)

    def __post_init__(self):
        for key, (lo, hi, unit) in RANGES.items():
            value = getattr(self, key)
            if value is None and key in OPTIONAL:
                continue
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                    and lo <= value <= hi) or (key in OPEN_BELOW and value == lo):
                raise SimulationError(f"simulation setting {key} = {value!r}: expected {range_text(key)}")
        positive = {"timestep": self.timestep, "control_rate": self.control_rate,
                    "monitor_rate": self.monitor_rate, "friction": self.friction, "impratio": self.impratio,
                    "fall_ratio": self.fall_ratio, "mass_scale": self.mass_scale}
        for key, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise SimulationError(f"simulation setting {key} = {value!r}: expected a finite number > 0")
        if not (math.isfinite(self.approach) and 0 <= self.approach <= self.pre_roll):
            raise SimulationError(f"simulation setting approach = {self.approach!r}: expected a time "
                                  f"between 0 and pre_roll = {self.pre_roll!r} [s]")
        if not math.isfinite(self.com_shift):
            raise SimulationError(f"simulation setting com_shift = {self.com_shift!r}: expected a finite number [m]")
        for key in ("pre_roll", "settle", "after_failure", "latency", "plateau", "tremor", "noise_std"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0):
                raise SimulationError(f"simulation setting {key} = {value!r}: expected a finite number >= 0")
        if self.sole_size is not None and (len(self.sole_size) != 3 or not min(self.sole_size) > 0):
            raise SimulationError(f"sole_size = {self.sole_size!r}: expected three lengths > 0 [m]")
        if self.engine not in ENGINES:
            raise SimulationError(f"engine = {self.engine!r}: expected one of {', '.join(ENGINES)}")
        if self.integrator not in INTEGRATORS:
            raise SimulationError(f"integrator = {self.integrator!r}: expected one of {', '.join(INTEGRATORS)}")
        if self.setpoint not in ("interpolate", "hold"):
            raise SimulationError(f"setpoint = {self.setpoint!r}: expected 'interpolate' or 'hold'")
        for key in ("gains", "gain_scale"):
            classes = [g[0] for g in getattr(self, key)]
            if len(set(classes)) != len(classes) or not set(classes) <= set(SERVO_CLASSES):
                raise SimulationError(f"{key}: classes {classes}; expected each of {', '.join(SERVO_CLASSES)} "
                                      f"at most once")

    def human(self, peak: float, rise_time: float, n_hands: int = 2) -> HumanForce:
        """The human force of the grid cell (M = `peak` [N], h = `rise_time` [s]) with these settings' options.

        The pull rises in `self.rise_time` (h when None) and falls in `fall_ratio` x h.
        """
        rise = rise_time if self.rise_time is None else self.rise_time
        fall = self.fall_ratio * rise_time
        return HumanForce(peak=peak, rise_time=rise, settle=self.settle, vertical_ratio=self.vertical_ratio,
                          noise_std=self.noise_std, seed=self.seed, n_hands=n_hands,
                          fall_time=None if fall == rise else fall,
                          plateau=self.plateau, tremor=self.tremor, latency=self.latency)

    def model_key(self) -> tuple:
        """The settings the compiled model depends on (for caching)."""
        return (self.engine, self.timestep, self.integrator, self.sole_size, self.friction, self.impratio, self.gains, self.gain_scale, self.gain_overrides,
                self.effort_limits, self.mass_scale, self.com_shift)
