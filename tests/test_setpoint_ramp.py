"""SetpointRamp, inverse_node's setpoint policy, without DDS: every rule, then a randomized
check that no setpoint ever leaves the limits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cctm_model.policy.setpoint_ramp import SetpointRamp, check_limits

LIMITS = (40e3, 300e3)  # [Pa gauge]


def state(ramp: SetpointRamp):
    return ramp.limits, ramp.max_slew_rate, ramp.target, ramp.current


def assert_same_state(a, b):
    assert a[:2] == b[:2]
    for x, y in zip(a[2:], b[2:]):
        assert (x is None and y is None) or np.array_equal(x, y), (x, y)


def test_nothing_is_commanded_before_the_first_target():
    ramp = SetpointRamp(3, LIMITS, 1e5)
    assert ramp.target is None and ramp.current is None
    assert ramp.step(0.02) is None
    assert ramp.current is None


def test_the_first_target_ramps_up_from_pressure_min():
    ramp = SetpointRamp(3, LIMITS, 1e5)
    ramp.set_target([250e3, 60e3, 180e3])
    np.testing.assert_array_equal(ramp.current, [40e3] * 3)  # vented muscles
    np.testing.assert_allclose(ramp.step(0.1), [50e3, 50e3, 50e3], rtol=0, atol=1e-9)


def test_every_step_moves_at_most_slew_times_dt_then_holds_the_target():
    slew, dt = 4e5, 0.025  # 10 kPa per step
    ramp = SetpointRamp(3, LIMITS, slew)
    target = np.array([290e3, 45e3, 170e3])
    ramp.set_target(target)
    out = [ramp.current] + [ramp.step(dt) for _ in range(40)]
    steps = np.abs(np.diff(out, axis=0))
    assert steps.max() <= slew * dt * (1 + 1e-12)
    # Each actuator moves at the full rate until it arrives: 25 steps for 250 kPa.
    np.testing.assert_allclose(steps[:25, 0], slew * dt, rtol=1e-12)
    np.testing.assert_array_equal(out[25], target)
    for p in out[25:]:
        np.testing.assert_array_equal(p, target)  # held, re-sent unchanged
    # The step size follows dt: half the period, half the step (5 kPa).
    ramp.set_target([40e3] * 3)
    np.testing.assert_allclose(target - ramp.step(dt / 2), [5e3] * 3, rtol=1e-12)


def test_rounding_never_pushes_a_setpoint_past_a_limit():
    # Found by search: in floating point 41465.58493556708 + (p_max - 41465.58493556708) > p_max.
    p_min, p_max = 41465.58493556708, 320345.0715366188
    assert p_min + (p_max - p_min) > p_max
    ramp = SetpointRamp(1, (p_min, p_max), 1e9)
    ramp.set_target([p_max])  # starts at p_min
    assert ramp.step(1.0)[0] == p_max


def test_a_new_target_mid_ramp_turns_the_ramp_around():
    ramp = SetpointRamp(1, LIMITS, 1e5)
    ramp.set_target([300e3])
    for _ in range(5):
        ramp.step(0.1)
    np.testing.assert_allclose(ramp.current, [90e3])
    ramp.set_target([60e3])
    np.testing.assert_allclose(ramp.step(0.1), [80e3])
    np.testing.assert_allclose(ramp.step(0.1), [70e3])
    np.testing.assert_allclose(ramp.step(0.1), [60e3])
    np.testing.assert_allclose(ramp.step(0.1), [60e3])


def test_slew_rate_zero_jumps_to_the_target():
    ramp = SetpointRamp(2, LIMITS, 0.0)
    ramp.set_target([280e3, 50e3])
    np.testing.assert_array_equal(ramp.step(0.02), [280e3, 50e3])
    ramp.set_target([45e3, 299e3])
    np.testing.assert_array_equal(ramp.step(0.0), [45e3, 299e3])  # dt does not matter


def test_a_slew_rate_change_applies_from_the_next_step():
    ramp = SetpointRamp(1, LIMITS, 1e5)
    ramp.set_target([300e3])
    np.testing.assert_allclose(ramp.step(0.1), [50e3])
    ramp.max_slew_rate = 2e5
    np.testing.assert_allclose(ramp.step(0.1), [70e3])
    ramp.max_slew_rate = 0.0
    np.testing.assert_array_equal(ramp.step(0.1), [300e3])


def test_dt_zero_holds_the_setpoints():
    ramp = SetpointRamp(1, LIMITS, 1e5)
    ramp.set_target([300e3])
    ramp.step(0.1)
    np.testing.assert_allclose(ramp.step(0.0), [50e3])


def test_targets_are_clipped_into_the_limits():
    ramp = SetpointRamp(3, LIMITS, 0.0)
    np.testing.assert_array_equal(ramp.set_target([1e12, -1e12, 100e3]), [300e3, 40e3, 100e3])
    np.testing.assert_array_equal(ramp.target, [300e3, 40e3, 100e3])
    np.testing.assert_array_equal(ramp.step(0.02), [300e3, 40e3, 100e3])


def test_lowering_the_limits_clamps_target_and_current_at_once():
    ramp = SetpointRamp(3, LIMITS, 1e4)  # slow: the clamp must not wait for the slew limit
    ramp.set_target([300e3, 40e3, 150e3])
    for _ in range(1000):
        ramp.step(0.1)
    np.testing.assert_array_equal(ramp.current, [300e3, 40e3, 150e3])
    ramp.limits = (100e3, 200e3)
    np.testing.assert_array_equal(ramp.current, [200e3, 100e3, 150e3])  # before any step
    np.testing.assert_array_equal(ramp.target, [200e3, 100e3, 150e3])
    np.testing.assert_array_equal(ramp.step(0.1), [200e3, 100e3, 150e3])
    # The clamped target is the one held: widening the limits again does not bring back
    # the old one (a new request does).
    ramp.limits = LIMITS
    np.testing.assert_array_equal(ramp.step(0.1), [200e3, 100e3, 150e3])
    # Also mid-ramp: the current setpoints above the new maximum come down at once.
    ramp.set_target([300e3] * 3)
    for _ in range(120):
        ramp.step(0.1)
    np.testing.assert_allclose(ramp.current, [300e3, 220e3, 270e3])
    ramp.limits = (40e3, 180e3)
    np.testing.assert_array_equal(ramp.current, [180e3] * 3)


def test_limits_changed_before_any_target_apply_to_the_start():
    ramp = SetpointRamp(2, LIMITS, 1e5)
    ramp.limits = (100e3, 200e3)
    ramp.set_target([300e3, 0.0])
    np.testing.assert_array_equal(ramp.current, [100e3, 100e3])
    np.testing.assert_array_equal(ramp.target, [200e3, 100e3])


@pytest.mark.parametrize(
    "bad", [[math.nan, 0.0, 0.0], [0.0, math.inf, 0.0], [-math.inf, 0.0, 0.0], [1.0, 2.0], [[1.0, 2.0, 3.0]]]
)
def test_bad_targets_are_refused_and_change_nothing(bad):
    ramp = SetpointRamp(3, LIMITS, 1e5)
    with pytest.raises(ValueError):
        ramp.set_target(bad)
    assert ramp.target is None and ramp.current is None  # refused first: still nothing commanded
    ramp.set_target([200e3, 100e3, 50e3])
    ramp.step(0.1)
    before = state(ramp)
    with pytest.raises(ValueError, match="finite|shape"):
        ramp.set_target(bad)
    assert_same_state(state(ramp), before)
    np.testing.assert_allclose(ramp.step(0.1), [60e3, 60e3, 50e3])  # still heading for the old target


@pytest.mark.parametrize(
    "limits, match",
    [
        ((200e3, 100e3), "must be below pressure_max"),
        ((100e3, 100e3), "must be below pressure_max"),
        ((math.nan, 100e3), "finite"),
        ((0.0, math.inf), "finite"),
        ((-math.inf, 0.0), "finite"),
    ],
)
def test_bad_limits_are_refused_and_change_nothing(limits, match):
    with pytest.raises(ValueError, match=match):
        check_limits(*limits)
    with pytest.raises(ValueError, match=match):
        SetpointRamp(3, limits)
    ramp = SetpointRamp(3, LIMITS, 1e5)
    ramp.set_target([300e3, 40e3, 100e3])
    ramp.step(0.1)
    before = state(ramp)
    with pytest.raises(ValueError, match=match):
        ramp.limits = limits
    assert_same_state(state(ramp), before)


def test_limit_messages_name_the_parameters():
    with pytest.raises(
        ValueError, match=r"^pressure_min \(300000 Pa\) must be below pressure_max \(200000 Pa\)$"
    ):
        check_limits(300e3, 200e3)
    assert check_limits(1, 2) == (1.0, 2.0)


@pytest.mark.parametrize("dt", [math.nan, math.inf, -0.01, -math.inf])
def test_bad_dt_is_refused_and_changes_nothing(dt):
    ramp = SetpointRamp(2, LIMITS, 1e5)
    ramp.set_target([300e3, 100e3])
    before = state(ramp)
    with pytest.raises(ValueError, match="dt"):
        ramp.step(dt)
    assert_same_state(state(ramp), before)


@pytest.mark.parametrize("rate", [-1.0, math.nan, math.inf])
def test_bad_slew_rates_are_refused_and_change_nothing(rate):
    with pytest.raises(ValueError, match="max_slew_rate"):
        SetpointRamp(2, LIMITS, rate)
    ramp = SetpointRamp(2, LIMITS, 1e5)
    with pytest.raises(ValueError, match="max_slew_rate"):
        ramp.max_slew_rate = rate
    assert ramp.max_slew_rate == 1e5


def test_needs_at_least_one_actuator():
    with pytest.raises(ValueError, match="actuator"):
        SetpointRamp(0, LIMITS)


def test_returned_arrays_are_copies():
    """Callers cannot move the setpoints past the class's checks by writing into its arrays."""
    ramp = SetpointRamp(2, LIMITS, 1e5)
    ramp.set_target([300e3, 100e3])[:] = math.nan
    ramp.target[:] = 1e12
    ramp.current[:] = -1e12
    ramp.step(0.1)[:] = math.nan
    np.testing.assert_array_equal(ramp.target, [300e3, 100e3])
    np.testing.assert_allclose(ramp.current, [50e3, 50e3])


@pytest.mark.parametrize("seed", range(8))
def test_random_sequences_never_leave_the_limits(seed):
    """Random targets (absurd and non-finite ones too), limit changes (bad ones too), slew
    rates and dt: after every operation target and setpoints are inside the limits in force,
    each step moves by at most slew * dt towards the target, and a refused operation changes
    nothing."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 5))
    ramp = SetpointRamp(n, LIMITS, float(rng.choice([0.0, 1e5])))
    specials = [math.nan, math.inf, -math.inf, 1e300, -1e300]
    refused = 0
    for _ in range(3000):
        before = state(ramp)
        op = rng.choice(["target", "limits", "slew", "step", "step", "step"])
        try:
            if op == "target":
                p = rng.normal(150e3, 10.0 ** rng.uniform(3, 8), n)
                if rng.random() < 0.1:
                    p[rng.integers(n)] = rng.choice(specials)
                ramp.set_target(p)
            elif op == "limits":
                lo, hi = np.sort(rng.uniform(-50e3, 450e3, 2))
                if rng.random() < 0.15:
                    lo, hi = hi, rng.choice([lo, hi, math.nan, math.inf])  # inverted, empty or non-finite
                ramp.limits = (lo, hi)
            elif op == "slew":
                ramp.max_slew_rate = rng.choice([0.0, 10.0 ** rng.uniform(2, 7), -1.0, math.nan])
            else:
                dt = rng.choice([0.0, 10.0 ** rng.uniform(-4, 1), 1e6, math.nan, -0.02])
                ramp.step(dt)
                if ramp.current is not None:
                    moved = np.abs(ramp.current - before[3])
                    # (+ 1e-9 Pa: the rounding of current + step)
                    assert ramp.max_slew_rate == 0 or np.all(
                        moved <= ramp.max_slew_rate * dt * (1 + 1e-12) + 1e-9
                    )
                    # towards the target, never past it
                    assert np.all(np.abs(ramp.target - ramp.current) <= np.abs(ramp.target - before[3]))
        except ValueError:
            refused += 1
            assert_same_state(state(ramp), before)
        p_min, p_max = ramp.limits
        assert p_min < p_max
        for p in (ramp.target, ramp.current):
            if p is not None:
                assert p.shape == (n,) and np.all((p >= p_min) & (p <= p_max)), (op, p, ramp.limits)
    assert refused > 100 and ramp.current is not None  # both branches exercised


# ------------------------------------------------------------ defaults and small rates
# (docs/mutation.md, section setpoint_ramp.)


def test_setpoint_ramp_jumps_to_the_target_by_default():
    """max_slew_rate defaults to 0 (jump), not to some slow rate."""
    ramp = SetpointRamp(2, (0.0, 300e3))
    assert ramp.max_slew_rate == 0.0
    ramp.set_target([200e3, 50e3])
    np.testing.assert_array_equal(ramp.step(0.01), [200e3, 50e3])


def test_setpoint_ramp_slews_at_rates_below_one_pascal_per_second():
    """Any rate > 0 limits the step, also one below 1 Pa/s."""
    ramp = SetpointRamp(1, (0.0, 300e3), max_slew_rate=0.5)
    ramp.set_target([1000.0])
    np.testing.assert_allclose(ramp.step(2.0), [1.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ramp.step(4.0), [3.0], rtol=0, atol=1e-12)
