"""The `smoothed` controller (`stsopt.sim.governor`): its pendulum model against numeric Pinocchio and the
static ZMP of `stsopt.analysis`, its CoP bound, its tracking, and bad settings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stsopt.analysis.evaluate import evaluate_dense, static_zmp
from stsopt.sim.control import Observation
from stsopt.sim.controllers import CONTROLLERS
from stsopt.sim.governor import LipmGovernor, ManifoldPendulum
from stsopt.sim.human import SimulationError


@pytest.fixture(scope="module")
def pendulum(functional):
    return ManifoldPendulum(functional)


def _governor(manifold, pendulum, **options):
    return LipmGovernor.from_manifold(manifold, rate=20.0, pendulum=pendulum, feet=(-0.10, 0.10), **options)


def test_the_pendulum_model_against_numeric_pinocchio(functional, pendulum, rng):
    s = np.sort(rng.uniform(0.0, 1.0, 7))
    dense = evaluate_dense(functional, s)
    model = np.array([pendulum.at(v) for v in s])
    np.testing.assert_allclose(model[:, 0], dense["com"][:, 0], atol=2e-5)  # interpolated between 201 values
    np.testing.assert_allclose(model[:, 3], dense["com"][:, 2], atol=2e-5)
    np.testing.assert_allclose(model[:, 4], dense["hands"][:, :, 2].mean(axis=1), atol=2e-5)
    h = 1e-4  # x_com' against central differences of numeric Pinocchio
    for v in s[(s > 0.01) & (s < 0.99)]:
        x = evaluate_dense(functional, np.array([v - h, v + h]))["com"][:, 0]
        assert pendulum.at(v)[1] == pytest.approx((x[1] - x[0]) / (2 * h), abs=2e-3)


def test_the_static_cop_is_the_static_zmp_of_the_analysis(functional, pendulum):
    s = np.linspace(0.0, 1.0, 11)
    forces = s * functional.f_max
    expected = static_zmp(functional, evaluate_dense(functional, s), forces)
    predicted = [pendulum.cop(v, 0.0, 0.0, f) for v, f in zip(s, forces)]
    np.testing.assert_allclose(predicted, expected, atol=5e-5)


def test_the_acceleration_bounds_put_the_cop_on_the_margin(functional, pendulum, rng):
    gov = _governor(functional, pendulum, margin=0.02)
    checked = 0
    for _ in range(40):
        s, s_dot, force = rng.uniform(0, 1), rng.normal(0, 0.5), rng.uniform(0, functional.f_max)
        lo, hi = gov.acceleration_bounds(s, s_dot, force)
        if not math.isfinite(lo):
            continue
        edges = sorted(pendulum.cop(s, s_dot, a, force) for a in (lo, hi))
        np.testing.assert_allclose(edges, [-0.08, 0.08], atol=1e-9)
        assert -0.08 - 1e-9 <= pendulum.cop(s, s_dot, 0.5 * (lo + hi), force) <= 0.08 + 1e-9
        checked += 1
    assert checked > 20


def test_it_tracks_a_force_step_without_overshoot_and_follows_a_release_at_once(functional, pendulum):
    gov = _governor(functional, pendulum)
    force = 0.5 * functional.f_max
    s_values = [gov.step(Observation.of_force(force, t=k / 20.0)).s for k in range(200)]
    target = gov.f_hat / functional.f_max
    assert max(s_values) <= 0.5 + 1e-9 and s_values[-1] == pytest.approx(0.5, abs=1e-3)
    assert all(b >= a - 1e-12 for a, b in zip(s_values, s_values[1:]))  # monotone: critically damped
    assert target == pytest.approx(0.5, abs=1e-6)
    after = gov.step(Observation.of_force(0.0, t=10.0)).s  # a release: the falling target at once
    assert after == pytest.approx(gov.f_hat / functional.f_max) and after < 0.5 - 0.05


def test_a_falling_target_tracked_at_omega_down(functional, pendulum):
    """Without `direct_down`, s falls as the critically damped tracker of natural frequency `omega_down`:
    from 0.5 to 0.25 in about 1.678 / omega_down seconds ((1 + x) e^-x = 1/2), a rise still at `omega`
    (the 20 Hz semi-implicit Euler steps take 0.55 s at 3 rad/s)."""
    force = 0.5 * functional.f_max

    def half_times(**options):
        # no filter lag, and feet so long that the CoP bound never binds: the tracker alone
        gov = LipmGovernor.from_manifold(functional, rate=20.0, pendulum=pendulum, feet=(-10.0, 10.0), up=1e3,
                                         down=1e3, **options)
        rise = [gov.step(Observation.of_force(force, t=k / 20.0)).s for k in range(60)]
        fall = [gov.step(Observation.of_force(0.0, t=3.0 + k / 20.0)).s for k in range(60)]
        first = lambda values, ok: next(k + 1 for k, v in enumerate(values) if ok(v)) / 20.0  # noqa: E731
        return first(rise, lambda v: v >= 0.25), first(fall, lambda v: v <= 0.25)

    rise, fall = half_times(direct_down=False, omega_down=3.0)
    assert fall == pytest.approx(1.678 / 3.0, rel=0.1)
    assert rise == pytest.approx(1.678 / 12.0, abs=0.06)  # at 20 Hz: within a tick or so
    assert half_times(direct_down=False)[1] == pytest.approx(1.678 / 12.0, abs=0.06)  # omega_down = omega


@pytest.mark.parametrize("options, message", [({"omega": 0.0}, "omega = 0.0"), ({"margin": -0.01}, "margin = -0.01"),
                                              ({"up": math.nan}, "up = nan"), ({"margin": 0.2}, "feet"),
                                              ({"omega_down": -1.0}, "omega_down = -1.0")])
def test_bad_settings_are_refused(functional, pendulum, options, message):
    with pytest.raises(SimulationError, match=message):
        _governor(functional, pendulum, **options)


def test_it_is_registered_and_documented_in_the_cli():
    from stsopt.cli.simulate import CONTROLLER_HELP

    assert "smoothed" in CONTROLLERS and set(CONTROLLER_HELP) == set(CONTROLLERS)


def test_a_3x3_grid_runs_with_it(tmp_path, functional):
    from stsopt.cli import main

    art = functional.save(tmp_path / "f.json")
    code = main(["simulate", str(art), "--grid", "M=100:200:3,h=1:4:3", "--settle", "0.3", "--no-frozen", "--jobs", "2",
                 "--controller", "smoothed", "--out", str(tmp_path / "sim")])
    assert code == 0
    assert len((tmp_path / "sim" / "results.csv").read_text().splitlines()) == 1 + 9
