"""Calibration of an arm's parameters from many pressure steps with tag measurements (calibrate)."""

from .calibrate import (
    ARM_PARAMETERS,
    DEFAULT_FIT,
    GEOMETRY_PARAMETERS,
    LOADED_PARAMETERS,
    PARAMETERS,
    CalibratedStep,
    Calibration,
    CalibrationError,
    TagStep,
    apply_parameters,
    arm_yaml,
    calibrate,
    calibrated_muscle,
    check_identifiable,
    muscle_yaml,
    parse_fit,
)

__all__ = [
    "ARM_PARAMETERS",
    "CalibratedStep",
    "Calibration",
    "CalibrationError",
    "DEFAULT_FIT",
    "GEOMETRY_PARAMETERS",
    "LOADED_PARAMETERS",
    "PARAMETERS",
    "TagStep",
    "apply_parameters",
    "arm_yaml",
    "calibrate",
    "calibrated_muscle",
    "check_identifiable",
    "muscle_yaml",
    "parse_fit",
]
