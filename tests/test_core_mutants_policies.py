"""Tests that kill mutants `make mutate` found alive in the policy classes (tests/MUTATION.md):
each pins one behaviour the other policy tests left open."""

from __future__ import annotations

import numpy as np

from cctm_model.policy.setpoint_ramp import SetpointRamp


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
