"""check_weights: the one weights rule for the solver and inverse_node's default_weights."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import ARMS

from cctm_model import ArmModel
from cctm_model.inverse.twist import check_weights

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


# --------------------------------------------------- feasibility does not depend on the scale

SCALES = [1e-200, 1e-100, 1e-8, 1.0, 1e8, 1e100, 1e200]
UNREACHABLE = np.array([0.3, 0.05, -0.02, 0.4, 1.0, -0.8])  # far outside what three muscles reach


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize("base", [[1, 1, 1, 1, 1, 1], [1, 0, 0, 0, 0.5, 2]])
def test_a_common_scale_of_the_weights_changes_nothing(scale, base):
    """Weights 1e-200 made every twist "reached" (the weighted residual underflows) and
    1e200 none; only the weights' ratios may matter: same pressures, residual, feasibility."""
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    reachable = arm.equilibrium_twist([120e3, 40e3, 250e3])
    for xi in (reachable, UNREACHABLE):
        ref = arm.solve_pressures(xi, weights=base)
        sol = arm.solve_pressures(xi, weights=scale * np.asarray(base, dtype=float))
        np.testing.assert_allclose(sol.pressures, ref.pressures, rtol=1e-9, atol=1e-6)
        assert sol.residual == pytest.approx(ref.residual, rel=1e-9, abs=1e-15)
        assert sol.feasible == ref.feasible
    assert not arm.solve_pressures(UNREACHABLE, weights=scale * np.asarray(base, dtype=float)).feasible


def test_the_residual_is_in_twist_units_with_the_largest_weight_one():
    """residual = ||(w / max w) (twist - desired)||: with unit weights the plain 2-norm of the
    twist error [m, rad per unit s], with [2, 0, 0, 0, 0, 0] the |vx| error in metres."""
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    sol = arm.solve_pressures(UNREACHABLE)
    assert sol.residual == pytest.approx(float(np.linalg.norm(sol.twist - UNREACHABLE)), rel=1e-12)
    xi = UNREACHABLE.copy()
    xi[0] = 10.0  # far longer than the arm: extension cannot reach it
    only_vx = arm.solve_pressures(xi, weights=[2, 0, 0, 0, 0, 0])
    assert only_vx.residual == pytest.approx(abs(only_vx.twist[0] - 10.0), rel=1e-12)
    assert not only_vx.feasible


def test_the_loaded_inverse_is_scale_invariant_too():
    arm = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    xi = arm.equilibrium_twist(np.array([100e3, 60e3, 150e3]))
    weights = np.array([1.0, 0, 0, 0, 1, 1])
    ref = arm.solve_pressures_loaded(xi, gravity=(0.0, 0.0, -9.81), weights=weights)
    for scale in (1e-200, 1e200):
        sol = arm.solve_pressures_loaded(xi, gravity=(0.0, 0.0, -9.81), weights=scale * weights)
        np.testing.assert_allclose(sol.pressures, ref.pressures, rtol=1e-9, atol=1e-6)
        assert (
            sol.residual == pytest.approx(ref.residual, rel=1e-6, abs=1e-12) and sol.feasible == ref.feasible
        )
    full = arm.solve_pressures_loaded(xi, gravity=(0.0, 0.0, -9.81), weights=1e-200 * np.ones(6))
    assert not full.feasible  # the sag cannot be cancelled in all six components, at any scale
