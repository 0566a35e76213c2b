"""The registry of online controllers: `stsopt simulate --controller NAME` and `run_grid(controller=...)`.

`CONTROLLERS` maps a name to a factory `factory(manifold, posture, settings)
-> Controller` and a line of description; `make_controller` turns a name, a
factory or a `Controller` instance into the controller of one rollout. The
controllers themselves: `stsopt.sim.control` (the paper's, filtered, CoP
feedback), `stsopt.sim.governor` (`smoothed`), `stsopt.sim.stabilizer` (`stabilized`) and `stsopt.sim.wbc` (the
whole-body QP `wbc` and its hybrid with the manifold, `wbc+manifold`; they need
the optional `wbc` extra).
"""

from __future__ import annotations

from collections.abc import Callable

from stsopt.sim.control import Controller, CopFeedbackController, ManifoldController
from stsopt.sim.governor import smoothed
from stsopt.sim.human import SimulationError
from stsopt.sim.stabilizer import AnkleStabilizer
from stsopt.sim.wbc import wbc, wbc_manifold


def _paper(manifold, posture, settings) -> ManifoldController:
    return ManifoldController.from_manifold(manifold, posture=posture, rate=settings.control_rate,
                                            cutoff=settings.cutoff, max_rate=settings.max_rate)


def _filtered(manifold, posture, settings) -> ManifoldController:
    return ManifoldController.from_manifold(manifold, posture=posture, rate=settings.control_rate,
                                            cutoff=settings.cutoff or 1.0, max_rate=settings.max_rate)


def _cop(manifold, posture, settings) -> CopFeedbackController:
    return CopFeedbackController.from_manifold(manifold, posture=posture, rate=settings.control_rate,
                                               cutoff=settings.cutoff, max_rate=settings.max_rate)


#: the `smoothed` base of `stabilized`: a falling target tracked at 3 rad/s, not followed at once (a posture
#: that springs forward when a person lets go throws the CoP onto the heels; docs/simulation.md)
STABILIZED_BASE = {"direct_down": False, "omega_down": 3.0}


def _stabilized(manifold, posture, settings) -> AnkleStabilizer:
    """`smoothed` (`STABILIZED_BASE`) under the ankle stabilizer; on a 2-D manifold, which `smoothed` does not
    take, `paper`."""
    if manifold.dims == 1:
        base = smoothed(manifold, posture, settings, **STABILIZED_BASE)
    else:
        base = _paper(manifold, posture, settings)
    return AnkleStabilizer.from_manifold(manifold, base, settings)


#: the controller of `stsopt simulate`, `rollout`, `run_grid` and `run_ensemble` unless told otherwise
#: (docs/simulation.md, "An ankle stabilizer": the most successes and upright rollouts over the ensemble)
DEFAULT_CONTROLLER = "stabilized"

#: name -> (factory(manifold, posture, settings) -> Controller, one-line description)
CONTROLLERS: dict[str, tuple[Callable, str]] = {
    "paper": (_paper, "the paper's s = f / f_max, nothing else (SimSettings.cutoff / max_rate apply if set)"),
    "filtered": (_filtered, "s = f / f_max through a first-order low-pass (1 Hz unless SimSettings.cutoff)"),
    "cop": (_cop, "s = f / f_max - 1 /m x low-pass 2 Hz (CoP x - predicted static ZMP), clipped to [0, 1]"),
    "smoothed": (smoothed, "s tracks the force filtered 1 Hz on the rise, 2 Hz on the fall, as a critically damped "
                           "second-order system (12 rad/s) with an inverted-pendulum CoP bound on its acceleration; "
                           "a falling target followed at once"),
    "stabilized": (_stabilized, "(the default) `smoothed`, its posture released at 3 rad/s, with an ankle stabilizer "
                                "at 100 Hz: the real CoM's DCM driven onto the manifold's CoM, the desired CoP from "
                                "the force predicted 0.1 s ahead when it rises and 0.4 s when it falls, limited to "
                                "the sole less 2 cm at the heel, 0.5 cm at the toe, the ankle pitch targets "
                                "integrating the CoP error, the hand force's moment fed forward"),
    "wbc": (wbc, "a whole-body QP (pink, 100 Hz): soles fixed, the CoM where the static ZMP of the measured force "
                 "stays at the support centre, the default posture, the hands at the grip (SimSettings.wbc)"),
    "wbc+manifold": (wbc_manifold, "the same QP with the manifold as reference: q(s) as the posture target and "
                                   "x_com(s) as the CoM target, s = f / f_max"),
}


def controller_factory(spec) -> Callable:
    """The factory of a controller name in `CONTROLLERS`, or `spec` itself if it is callable."""
    if isinstance(spec, str):
        if spec not in CONTROLLERS:
            raise SimulationError(f"controller {spec!r}: expected one of {', '.join(CONTROLLERS)}")
        return CONTROLLERS[spec][0]
    if callable(spec):
        return spec
    raise SimulationError(f"controller {spec!r}: expected a name ({', '.join(CONTROLLERS)}), a factory "
                          f"(manifold, posture, settings) -> Controller or a Controller")


def make_controller(spec, manifold, posture, settings) -> Controller:
    """The controller of one rollout: `spec` is a name, a factory or a `Controller` instance (reset here)."""
    if isinstance(spec, Controller):
        spec.reset()
        return spec
    controller = controller_factory(spec)(manifold, posture, settings)
    if not (hasattr(controller, "step") and hasattr(controller, "last")):
        raise SimulationError(f"controller factory {spec!r} returned {type(controller).__name__}: expected an "
                              f"object with step(observation) -> Command and last (a Controller)")
    return controller
