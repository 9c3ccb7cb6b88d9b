"""check_weights: the one weights rule for the solver and inverse_node's default_weights."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import ARMS

from cctm_model import ArmModel
from cctm_model.inverse import check_weights

BAD = [
    ([1, 1, 1], "weights must have 6 entries [vx vy vz wx wy wz], got 3"),
    ([1] * 7, "weights must have 6 entries [vx vy vz wx wy wz], got 7"),
    ([1, 1, 1, 1, -1, 1], "weights must be finite and >= 0, got [1.0, 1.0, 1.0, 1.0, -1.0, 1.0]"),
    ([1, 1, 1, 1, 1, math.nan], "weights must be finite and >= 0, got [1.0, 1.0, 1.0, 1.0, 1.0, nan]"),
    ([1, 1, math.inf, 1, 1, 1], "weights must be finite and >= 0, got [1.0, 1.0, inf, 1.0, 1.0, 1.0]"),
    ([0] * 6, "at least one weight must be > 0"),
]


@pytest.mark.parametrize("weights, message", BAD)
def test_bad_weights_are_refused_with_the_solvers_message(weights, message):
    with pytest.raises(ValueError) as exc:
        check_weights(weights)
    assert str(exc.value) == message
    # The same words as solve_pressures, so the node says what the solver would.
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    with pytest.raises(ValueError) as core:
        arm.solve_pressures([0.4, 0, 0, 0, 0, 0], weights=weights)
    assert str(core.value) == message


def test_no_default_for_an_empty_list():
    """The solver's "no weights = all ones" is the caller's choice; an empty parameter is refused."""
    with pytest.raises(ValueError, match="got 0"):
        check_weights([])


def test_good_weights_come_back_as_floats():
    w = check_weights([0, 1, 1, 0.5, 2, 0])
    assert w.dtype == float and w.shape == (6,)
    np.testing.assert_array_equal(w, [0, 1, 1, 0.5, 2, 0])
