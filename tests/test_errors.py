"""One error hierarchy (cctm_model.errors): every error of the pure core is a CctmError,
which is a ValueError, and the modules that raise them give the same classes."""

from __future__ import annotations

import pytest

import cctm_model
from cctm_model import errors

ERRORS = [
    "ConfigError",
    "NotMonotonicError",
    "FitError",
    "MultiSectionError",
    "CalibrationError",
    "SolverError",
]


@pytest.mark.parametrize("name", ERRORS)
def test_every_core_error_is_a_cctm_error_and_a_value_error(name):
    cls = getattr(errors, name)
    assert issubclass(cls, errors.CctmError) and issubclass(cls, ValueError)
    assert getattr(cctm_model, name) is cls


@pytest.mark.parametrize(
    "module, name",
    [
        ("cctm_model.config", "ConfigError"),
        ("cctm_model.kinematics.muscle", "NotMonotonicError"),
        ("cctm_model.estimation.tag_fit", "FitError"),
        ("cctm_model.arm.multi_section", "MultiSectionError"),
        ("cctm_model.calibration.calibrate", "CalibrationError"),
    ],
)
def test_the_raising_modules_give_the_same_class(module, name):
    import importlib

    assert getattr(importlib.import_module(module), name) is getattr(errors, name)


def test_real_failures_raise_them(helical_arm):
    with pytest.raises(errors.ConfigError, match="<dict>"):
        cctm_model.ArmModel.from_dict({"name": "x"})
    with pytest.raises(errors.SolverError):
        helical_arm.equilibrium([100e3, 100e3, 100e3], gravity=(0.0, 0.0, -1e4))
    with pytest.raises(errors.CctmError):
        helical_arm.fit_tags([6], [[[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]])
    from cctm_model.bag import BagError

    assert not issubclass(BagError, errors.CctmError)  # bag I/O stays apart
