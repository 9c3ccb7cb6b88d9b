"""Inputs of the wrong type to the core's entry points: a dict or complex values where an
array of real numbers is expected is a ValueError naming the input, its type and shape
(numpy raises TypeError for them, or drops the imaginary part of a complex array)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import ARMS

from cctm_model import ArmModel
from cctm_model.arrays import real_array

ARM = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
C = ARM.contraction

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

# (label, call, what it names)
CALLS = [
    ("free_lengths", lambda v: ARM.free_lengths(v), "pressures"),
    ("equilibrium_twist", lambda v: ARM.equilibrium_twist(v), "pressures"),
    ("evaluate", lambda v: ARM.evaluate(v), "pressures"),
    ("twist_from_lengths", lambda v: ARM.twist_from_lengths(v), "lengths"),
    ("solve_loaded", lambda v: ARM.solve_loaded(v), "pressures"),
    ("contraction.length", lambda v: C.length(v), "pressures"),
    ("contraction.slope", lambda v: C.slope(v), "pressures"),
    ("contraction.pressure", lambda v: C.pressure(v), "lengths"),
    ("solve_pressures", lambda v: ARM.solve_pressures(v), "desired twist"),
    ("solve_pressures weights", lambda v: ARM.solve_pressures(np.zeros(6), weights=v), "weights"),
    ("backbone_poses", lambda v: ARM.backbone_poses(v), "twist"),
    ("tip_pose", lambda v: ARM.tip_pose(v), "twist"),
    ("shape", lambda v: ARM.shape(v), "twist"),
    ("actuator_twists", lambda v: ARM.actuator_twists(v), "twist"),
    ("centerlines_of", lambda v: ARM.centerlines_of(v), "poses"),
]


@pytest.mark.parametrize("bad", BAD, ids=list(BAD))
@pytest.mark.parametrize("label, call, what", CALLS, ids=[c[0] for c in CALLS])
def test_wrong_types_are_value_errors_naming_the_input(label, call, what, bad):
    value, described = BAD[bad]
    with pytest.raises(ValueError) as err:
        call(value)
    assert not isinstance(err.value, TypeError)
    assert str(err.value).startswith(f"{what} must "), err.value
    assert described in str(err.value), err.value


def test_pressure_problems_says_so_instead_of_raising():
    (problem,) = ARM.pressure_problems({"m1": 0.0})
    assert problem.startswith("pressures must be an array of real numbers, got a dict")
    (problem,) = ARM.pressure_problems([1j, 0, 0])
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
def test_loads_of_the_wrong_type(what, bad):
    value = (
        {"x": 0.0, "y": 0.0, "z": -9.81}
        if bad == "dict"
        else [0.0, 0.0, -9.81j] + ([0.0] * 3 if what == "tip_wrench" else [])
    )
    with pytest.raises(ValueError) as err:
        ARM.solve_loaded([1e5, 0.0, 0.0], **{what: value})
    assert str(err.value).startswith(f"{what} must ") and type(value).__name__ in str(err.value), err.value
