"""The simulated pressure regulator's dynamics (cctm_sim_driver/regulator.py, a pure class)
against closed forms: first-order lag, slew limit, saturation, refusals, noise, bias and
freeze. No ROS here, so `make mutate` runs these against the regulator's mutants; the node
is tested in test_sim_regulator.py."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from cctm_sim_driver.regulator import Regulator, SetpointResult


@pytest.fixture
def p_max(helical_arm):
    """The helical arm's upper pressure limit [Pa gauge], what the regulators are made with."""
    return helical_arm.pressure_limits[1]


def test_step_response_is_exact_first_order_at_sample_times(p_max):
    tau, target = 0.15, 200e3
    reg = Regulator(p_max, time_constant=tau, max_slew_rate=0.0, noise_stddev=0.0)
    assert reg.state == 0.0
    reg.set_setpoint(target)
    t, dt = 0.0, 0.01
    for _ in range(200):
        t += dt
        x = reg.step(dt)
        assert x == pytest.approx(target * (1.0 - math.exp(-t / tau)), rel=1e-12, abs=1e-7)
    # Irregular steps too: the discretisation is exact for any dt, so the sum of the steps counts.
    rng = np.random.default_rng(3)
    reg.set_setpoint(50e3)
    x0, t = reg.state, 0.0
    for dt in rng.uniform(0.0005, 0.05, size=100):
        t += dt
        x = reg.step(dt)
        assert x == pytest.approx(50e3 + (x0 - 50e3) * math.exp(-t / tau), rel=1e-12, abs=1e-7)


def test_zero_or_negative_dt_changes_nothing(p_max):
    reg = Regulator(p_max, noise_stddev=0.0)
    reg.set_setpoint(100e3)
    reg.step(0.02)
    x = reg.state
    assert reg.step(0.0) == x and reg.step(-1.0) == x and reg.step(float("nan")) == x


def test_slew_limit(p_max):
    rate, dt = 1e5, 0.01  # 1000 Pa per step
    reg = Regulator(p_max, time_constant=0.001, max_slew_rate=rate, noise_stddev=0.0)
    # The lag alone would jump (1 - e^-10) of the way each step: the limit holds it to 1000 Pa
    # until the last step (where the lag's own step is just below the limit).
    reg.set_setpoint(20e3)
    for k in range(1, 30):
        x = reg.step(dt)
        assert x == pytest.approx(1000.0 * k, abs=1e-6) if k < 20 else x == pytest.approx(20e3, abs=0.1)
    reg.set_setpoint(5e3)
    for k in range(1, 30):
        x = reg.step(dt)
        assert x == pytest.approx(20e3 - 1000.0 * k, abs=0.1) if k < 15 else x == pytest.approx(5e3, abs=0.1)
    # With a slower lag the limit only bites while the lag would be faster than the limit.
    tau, rate = 0.15, 5e5
    reg = Regulator(p_max, time_constant=tau, max_slew_rate=rate, noise_stddev=0.0)
    free = Regulator(p_max, time_constant=tau, max_slew_rate=0.0, noise_stddev=0.0)
    reg.set_setpoint(300e3)
    free.set_setpoint(300e3)
    clamped_steps = 0
    for _ in range(300):
        before = reg.state
        x = reg.step(dt)
        free.step(dt)
        assert abs(x - before) <= rate * dt * (1 + 1e-12)
        lag_step = -math.expm1(-dt / tau) * (300e3 - before)
        if lag_step > rate * dt:
            clamped_steps += 1
            assert x - before == pytest.approx(rate * dt)
        else:
            assert x - before == pytest.approx(lag_step)
    assert clamped_steps > 5
    assert reg.state == pytest.approx(300e3, abs=1.0) and free.state == pytest.approx(300e3, abs=1.0)


def test_setpoint_and_state_saturate_to_range(p_max):
    reg = Regulator(p_max, time_constant=0.05, max_slew_rate=0.0, noise_stddev=0.0)
    r = reg.set_setpoint(p_max + 120e3)
    assert r.accepted and r.saturated and r.target == p_max
    states = [reg.step(0.01) for _ in range(200)]
    assert max(states) <= p_max and states[-1] == pytest.approx(p_max, rel=1e-9)
    r = reg.set_setpoint(-20e3)
    assert r.accepted and r.saturated and r.target == 0.0
    states = [reg.step(0.01) for _ in range(300)]
    assert min(states) >= 0.0 and states[-1] == pytest.approx(0.0, abs=1e-6)
    r = reg.set_setpoint(100e3)
    assert r.accepted and not r.saturated and r.target == 100e3 and not reg.saturated


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")])
def test_non_finite_setpoints_are_ignored(p_max, bad):
    reg = Regulator(p_max, noise_stddev=0.0)
    reg.set_setpoint(120e3)
    r = reg.set_setpoint(bad)
    assert not r.accepted and r.target == 120e3 and reg.target == 120e3
    assert reg.ignored_count == 1 and (reg.last_invalid == bad or math.isnan(reg.last_invalid))
    for _ in range(100):
        reg.step(0.01)
    assert math.isfinite(reg.state) and reg.state == pytest.approx(120e3, rel=1e-2)
    reg.set_setpoint(80e3)
    assert reg.last_invalid is None and reg.ignored_count == 1 and reg.target == 80e3


def test_noise_is_on_the_reading_only_and_seeded(p_max):
    sigma = 300.0
    reg = Regulator(p_max, noise_stddev=sigma, rng=np.random.default_rng(11))
    reg.set_setpoint(150e3)
    for _ in range(200):
        reg.step(0.01)
    state = reg.state
    readings = np.array([reg.read() for _ in range(20000)])
    assert reg.state == state  # reading never disturbs the state
    assert abs(readings.mean() - state) < 5 * sigma / math.sqrt(readings.size)
    assert readings.std() == pytest.approx(sigma, rel=0.05)
    twin = Regulator(p_max, noise_stddev=sigma, rng=np.random.default_rng(11))
    twin.state = state
    np.testing.assert_array_equal([twin.read() for _ in range(50)], readings[:50])
    quiet = Regulator(p_max, noise_stddev=0.0)
    quiet.set_setpoint(10e3)
    quiet.step(0.1)
    assert quiet.read() == quiet.state


def test_bias_and_freeze_act_on_the_reading(p_max):
    reg = Regulator(p_max, time_constant=0.1, max_slew_rate=0.0, noise_stddev=0.0)
    reg.bias = 2500.0
    reg.freeze()  # before any reading: the current state plus bias
    assert reg.frozen and reg.read() == 2500.0
    reg.freeze(False)
    reg.set_setpoint(100e3)
    reg.step(0.5)
    assert reg.read() == reg.state + 2500.0
    last = reg.read()
    reg.freeze()
    reg.set_setpoint(20e3)
    for _ in range(50):
        reg.step(0.01)
        assert reg.read() == last
    reg.freeze()  # freezing again keeps the first value
    assert reg.read() == last
    reg.freeze(False)
    assert reg.read() == reg.state + 2500.0 and reg.state < 30e3


def test_invalid_construction_and_settings(p_max):
    with pytest.raises(ValueError):
        Regulator(0.0)
    with pytest.raises(ValueError):
        Regulator(p_max, time_constant=0.0)
    with pytest.raises(ValueError):
        Regulator(p_max, noise_stddev=-1.0)
    reg = Regulator(p_max)
    with pytest.raises(ValueError):
        reg.max_slew_rate = -5.0
    with pytest.raises(ValueError):
        reg.time_constant = float("nan")


# ------------------------------------------------- what the mutation run showed untested


def test_defaults_and_the_initial_state(p_max):
    """Defaults: tau 0.15 s, slew 1 MPa/s, noise 300 Pa; at rest at 0 Pa gauge, nothing
    requested, nothing saturated or ignored, never read."""
    reg = Regulator(p_max)
    assert (reg.time_constant, reg.max_slew_rate, reg.noise_stddev) == (0.15, 1.0e6, 300.0)
    assert (reg.state, reg.target, reg.requested, reg.saturated) == (0.0, 0.0, 0.0, False)
    assert reg.last_invalid is None and reg.ignored_count == 0 and reg.last_reading is None
    assert reg.bias == 0.0 and not reg.frozen
    # an ignored request before any valid one reports the initial setpoint, not saturated
    assert reg.set_setpoint(float("nan")) == SetpointResult(False, False, 0.0)
    # without a generator given it makes its own, and the reading is noisy
    assert isinstance(reg.rng, np.random.Generator) and reg.read() != 0.0


def test_p_max_may_be_below_one_pascal_and_its_error_names_it():
    assert Regulator(0.5, noise_stddev=0.0).set_setpoint(1.0) == SetpointResult(True, True, 0.5)
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(
            ValueError, match="^" + re.escape(f"p_max must be a finite pressure > 0 Pa, got {bad!r}") + "$"
        ):
            Regulator(bad)


def test_the_generator_given_is_the_one_used(p_max):
    rng = np.random.default_rng(5)
    reg = Regulator(p_max, noise_stddev=100.0, rng=rng)
    assert reg.rng is rng
    values = [reg.read() for _ in range(3)]
    np.testing.assert_array_equal(values, np.random.default_rng(5).normal(0.0, 100.0, 3))


def test_ignored_requests_are_counted_and_keep_the_saturation_in_force(p_max):
    reg = Regulator(p_max, noise_stddev=0.0)
    assert reg.set_setpoint(p_max + 1.0).saturated
    for k in range(1, 4):
        r = reg.set_setpoint(float("inf"))
        assert r == SetpointResult(False, True, p_max) and reg.ignored_count == k
    assert reg.requested == p_max + 1.0  # the last valid request, before saturation
    reg.set_setpoint(2e5)
    assert reg.requested == 2e5 and reg.last_invalid is None


def test_a_zero_step_changes_nothing_and_slew_rates_below_one_pascal_per_second_hold(p_max):
    reg = Regulator(p_max, time_constant=0.01, max_slew_rate=0.5, noise_stddev=0.0)
    reg.set_setpoint(1e5)
    assert reg.step(0.0) == 0.0
    assert reg.step(1.0) == pytest.approx(0.5, rel=1e-12)  # 0.5 Pa/s for 1 s


def test_noise_is_zero_mean_with_its_sigma_and_none_below_any_sigma(p_max):
    """The reading is state + N(0, sigma) + bias, the generator's own draws; sigma 0.5 Pa is
    noise too (below 1 Pa), sigma 0 none (no draw)."""
    reg = Regulator(p_max, noise_stddev=0.5, rng=np.random.default_rng(7))
    reg.state, reg.bias = 1000.0, 10.0
    draws = np.random.default_rng(7).normal(0.0, 0.5, 4)
    np.testing.assert_array_equal([reg.read() for _ in range(4)], 1000.0 + draws + 10.0)
    assert reg.last_reading == 1000.0 + draws[-1] + 10.0
    rng = np.random.default_rng(8)
    quiet = Regulator(p_max, noise_stddev=0.0, rng=rng)
    quiet.state = 1000.0
    assert quiet.read() == 1000.0
    assert rng.normal() == np.random.default_rng(8).normal()  # no draw was taken


def test_freezing_holds_the_last_reading(p_max):
    reg = Regulator(p_max, noise_stddev=50.0, rng=np.random.default_rng(9))
    reg.state = 2e5
    last = reg.read()
    reg.state = 3e5
    reg.freeze()
    assert reg.read() == last and reg.frozen_value == last
