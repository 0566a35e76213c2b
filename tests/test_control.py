"""The online controller: force -> s -> joint command, safe on any input stream.

Property-based (hypothesis) over arbitrary force streams with NaN, +-inf,
negative, huge values and steps: every command is finite and within the joint
limits, and the flags are raised exactly as specified.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stsopt.sim.control import ManifoldController
from stsopt.sim.human import SimulationError

F_MAX = 200.0
LOWER = np.array([-1.0, -0.5, 0.0])
UPPER = np.array([1.0, 0.5, 2.0])


def wild_posture(s):
    """A posture function that leaves the limits and returns NaN on part of [0, 1]."""
    if 0.40 < s < 0.45:
        return np.array([np.nan, 0.0, 1.0])
    return np.array([3.0 * s - 1.5, 0.7 * math.sin(9 * s), 2.5 * s])


FORCE = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1e3, max_value=1e3),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, -0.0, F_MAX,
                     np.nextafter(F_MAX, math.inf), 5e-324]),
)


@st.composite
def streams(draw):
    """Force streams: arbitrary values and steps (runs of a repeated value)."""
    parts = draw(st.lists(st.tuples(FORCE, st.integers(1, 8)), min_size=1, max_size=25))
    return [f for f, n in parts for _ in range(n)]


OPTIONS = st.fixed_dictionaries({
    "rate": st.sampled_from([20.0, 100.0, 7.5]),
    "cutoff": st.one_of(st.none(), st.floats(0.05, 50.0)),
    "max_rate": st.one_of(st.none(), st.floats(0.01, 100.0)),
})


def check_stream(controller: ManifoldController, stream, lower, upper):
    prev = controller.last
    counts = {"invalid_input": 0, "saturated": 0}
    for f in stream:
        cmd = controller.update(f)
        assert cmd.q.shape == lower.shape
        assert np.all(np.isfinite(cmd.q))
        assert np.all(cmd.q >= lower) and np.all(cmd.q <= upper)
        assert 0.0 <= cmd.s <= 1.0 and math.isfinite(cmd.s)
        finite = math.isfinite(f)
        assert cmd.invalid_input == (not finite)
        assert cmd.saturated == (finite and f > controller.f_max)
        if not finite:  # hold the last valid command
            np.testing.assert_array_equal(cmd.q, prev.q)
            assert cmd.s == prev.s
        elif controller.cutoff is None and controller.max_rate is None and not cmd.invalid_posture:
            assert cmd.s == pytest.approx(min(max(f, 0.0), controller.f_max) / controller.f_max, abs=1e-15)
            if f <= 0:
                assert cmd.s == 0.0
            if f > controller.f_max:
                assert cmd.s == 1.0
        if controller.max_rate is not None:
            assert abs(cmd.s - prev.s) <= controller.max_rate / controller.rate * (1 + 1e-12) + 1e-15
        if cmd.invalid_posture:
            np.testing.assert_array_equal(cmd.q, prev.q)
        counts["invalid_input"] += cmd.invalid_input
        counts["saturated"] += cmd.saturated
        prev = cmd
    assert controller.flags["invalid_input"] == counts["invalid_input"]
    assert controller.flags["saturated"] == counts["saturated"]


@settings(max_examples=300, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(stream=streams(), options=OPTIONS)
def test_wild_posture_any_stream_is_safe(stream, options):
    controller = ManifoldController(wild_posture, F_MAX, LOWER, UPPER, **options)
    check_stream(controller, stream, LOWER, UPPER)


@pytest.fixture(scope="module")
def robust_manifold(robust_solved):
    """The solved robust Talos manifold (conftest's session fixture: solved once per run)."""
    return robust_solved[2]


@settings(max_examples=150, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(stream=streams(), options=OPTIONS)
def test_manifold_controller_any_stream_is_safe(robust_manifold, stream, options):
    controller = ManifoldController.from_manifold(robust_manifold, **options)
    check_stream(controller, stream, controller.lower, controller.upper)
    assert controller.flags["invalid_posture"] == 0


def test_default_posture_is_manifold_active(robust_manifold):
    controller = ManifoldController.from_manifold(robust_manifold)
    for f in (0.0, 37.0, 100.0, 199.0):
        cmd = controller.update(f)
        expected = np.clip(robust_manifold.active(f / 200.0), controller.lower, controller.upper)
        np.testing.assert_allclose(cmd.q, expected, atol=1e-14)
    robot = robust_manifold.load_robot()
    knee = robot.model.joints[robot.joint_id("leg_left_4_joint")].idx_q
    assert controller.lower[robust_manifold.joint_names.index("leg_left_4_joint")] == \
        robot.model.lowerPositionLimit[knee]


def test_compiled_function_plugs_in(robust_manifold):
    """A CasADi Function (what the export produces) can replace Manifold.active."""
    import casadi as ca

    s = ca.MX.sym("s")
    q0, q1 = robust_manifold.active(0.0), robust_manifold.active(1.0)
    fun = ca.Function("q_of_s", [s], [ca.DM(q0) + s * ca.DM(q1 - q0)])
    controller = ManifoldController.from_manifold(robust_manifold, posture=fun)
    cmd = controller.update(100.0)
    np.testing.assert_allclose(cmd.q, np.clip(0.5 * (q0 + q1), controller.lower, controller.upper), atol=1e-12)


def test_nan_inf_hold_and_flag():
    controller = ManifoldController(wild_posture, F_MAX, LOWER, UPPER)
    good = controller.update(50.0)
    for bad in (math.nan, math.inf, -math.inf, None, "lots"):
        cmd = controller.update(bad)
        assert cmd.invalid_input
        np.testing.assert_array_equal(cmd.q, good.q)
        assert cmd.s == good.s
    assert controller.flags["invalid_input"] == 5


def test_negative_and_saturated():
    controller = ManifoldController(wild_posture, F_MAX, LOWER, UPPER)
    assert controller.update(-50.0).s == 0.0
    assert not controller.last.saturated
    cmd = controller.update(1e12)
    assert cmd.s == 1.0 and cmd.saturated
    assert not controller.update(F_MAX).saturated  # exactly f_max is not above it


def test_bad_posture_output_is_held():
    controller = ManifoldController(lambda s: np.ones(2), F_MAX, LOWER, UPPER, fallback=[0.0, 0.0, 1.0])
    np.testing.assert_array_equal(controller.q, [0.0, 0.0, 1.0])  # wrong length at s = 0: fallback
    cmd = controller.update(100.0)
    assert cmd.invalid_posture
    np.testing.assert_array_equal(cmd.q, [0.0, 0.0, 1.0])


def smooth_posture(s):
    return np.array([s - 0.5, 0.0, 1.0 + s])


def test_low_pass_and_rate_limit_smooth_a_step():
    lp = ManifoldController(smooth_posture, F_MAX, LOWER, UPPER, rate=20.0, cutoff=1.0)
    s = [lp.update(200.0).s for _ in range(40)]
    assert np.all(np.diff(s) > 0) and s[0] == pytest.approx(1 - math.exp(-2 * math.pi / 20))
    assert s[-1] == pytest.approx(1.0, abs=1e-4)
    rl = ManifoldController(smooth_posture, F_MAX, LOWER, UPPER, rate=20.0, max_rate=0.5)
    s = [rl.update(200.0).s for _ in range(45)]
    np.testing.assert_allclose(s[:39], 0.025 * np.arange(1, 40), atol=1e-12)
    assert s[-1] == 1.0


@pytest.mark.parametrize("kwargs, field", [
    ({"f_max": 0.0}, "f_max"), ({"f_max": math.nan}, "f_max"), ({"rate": -1.0}, "rate"),
    ({"cutoff": 0.0}, "cutoff"), ({"max_rate": math.inf}, "rate limit"),
    ({"lower": [0.0, 1.0, 0.0]}, "limits"), ({"upper": [1.0, 1.0]}, "limits"),
])
def test_bad_settings_are_refused(kwargs, field):
    args = {"posture": wild_posture, "f_max": F_MAX, "lower": LOWER, "upper": UPPER}
    args.update(kwargs)
    with pytest.raises(SimulationError, match=field):
        ManifoldController(**args)
