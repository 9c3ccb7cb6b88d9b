"""Inputs of the wrong type to the core's entry points: a dict or complex values where an
array of real numbers is expected is a ValueError naming the input, its type and shape
(numpy raises TypeError for them, or drops the imaginary part of a complex array)."""

from __future__ import annotations

import numpy as np
import pytest

from cctm_model.arrays import real_array

BAD = {
    "dict": ({"m1": 1e5, "m2": 0.0, "m3": 0.0}, "got a dict (a mapping) with keys ['m1', 'm2', 'm3']"),
    "complex list": (
        [1e5 + 1j, 0.0, 0.0],
        "must be real, got complex values (list of shape (3,), dtype complex128)",
    ),
    "complex array": (
        np.array([1e5, 0.0, 0.0]) + 0j,
        "must be real, got complex values (ndarray of shape (3,), dtype complex128)",
    ),
    "complex scalar": (
        np.complex128(1.0),
        "must be real, got complex values (complex128 of shape (), dtype complex128)",
    ),
    "strings": (["a", "b", "c"], "got a list of shape (3,) and dtype <U1"),
    "ragged": ([[1.0], [1.0, 2.0]], "of one shape, got a ragged list"),
}

# (label, call on the spatial arm, what it names)
CALLS = [
    ("free_lengths", lambda arm, v: arm.free_lengths(v), "pressures"),
    ("equilibrium_twist", lambda arm, v: arm.equilibrium_twist(v), "pressures"),
    ("evaluate", lambda arm, v: arm.evaluate(v), "pressures"),
    ("twist_from_lengths", lambda arm, v: arm.twist_from_lengths(v), "lengths"),
    ("solve_loaded", lambda arm, v: arm.solve_loaded(v), "pressures"),
    ("contraction.length", lambda arm, v: arm.contraction.length(v), "pressures"),
    ("contraction.slope", lambda arm, v: arm.contraction.slope(v), "pressures"),
    ("contraction.pressure", lambda arm, v: arm.contraction.pressure(v), "lengths"),
    ("solve_pressures", lambda arm, v: arm.solve_pressures(v), "desired twist"),
    ("solve_pressures weights", lambda arm, v: arm.solve_pressures(np.zeros(6), weights=v), "weights"),
    ("backbone_poses", lambda arm, v: arm.backbone_poses(v), "twist"),
    ("tip_pose", lambda arm, v: arm.tip_pose(v), "twist"),
    ("shape", lambda arm, v: arm.shape(v), "twist"),
    ("actuator_twists", lambda arm, v: arm.actuator_twists(v), "twist"),
    ("centerlines_of", lambda arm, v: arm.centerlines_of(v), "poses"),
]


@pytest.mark.parametrize("bad", BAD, ids=list(BAD))
@pytest.mark.parametrize("label, call, what", CALLS, ids=[c[0] for c in CALLS])
def test_wrong_types_are_value_errors_naming_the_input(spatial_arm, label, call, what, bad):
    value, described = BAD[bad]
    with pytest.raises(ValueError) as err:
        call(spatial_arm, value)
    assert not isinstance(err.value, TypeError)
    assert str(err.value).startswith(f"{what} must "), err.value
    assert described in str(err.value), err.value


def test_pressure_problems_says_so_instead_of_raising(spatial_arm):
    (problem,) = spatial_arm.pressure_problems({"m1": 0.0})
    assert problem.startswith("pressures must be an array of real numbers, got a dict")
    (problem,) = spatial_arm.pressure_problems([1j, 0, 0])
    assert problem.startswith("pressures must be real, got complex values")


@pytest.mark.parametrize(
    "value", [[1, 2, 3], (1.5, 2.5), np.arange(3), np.array([True, False]), 4, np.float32(2.0)]
)
def test_real_numbers_of_any_kind_pass(value):
    out = real_array(value, "x")
    assert out.dtype == float
    np.testing.assert_array_equal(out, np.asarray(value, dtype=float))


def test_a_float_array_is_not_copied():
    x = np.ones(3)
    assert real_array(x, "x") is x


@pytest.mark.parametrize("bad", ["dict", "complex list"])
@pytest.mark.parametrize("what", ["gravity", "tip_wrench"])
def test_loads_of_the_wrong_type(spatial_arm, what, bad):
    value = (
        {"x": 0.0, "y": 0.0, "z": -9.81}
        if bad == "dict"
        else [0.0, 0.0, -9.81j] + ([0.0] * 3 if what == "tip_wrench" else [])
    )
    with pytest.raises(ValueError) as err:
        spatial_arm.solve_loaded([1e5, 0.0, 0.0], **{what: value})
    assert str(err.value).startswith(f"{what} must ") and type(value).__name__ in str(err.value), err.value
