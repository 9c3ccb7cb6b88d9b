"""Calibration of an arm's parameters from many pressure steps with tag measurements (calibrate)."""

from .calibrate import (
    PARAMETERS,
    ARM_PARAMETERS,
    LOADED_PARAMETERS,
    DEFAULT_FIT,
    CalibrationError,
    TagStep,
    CalibratedStep,
    Calibration,
    parse_fit,
    apply_parameters,
    calibrated_muscle,
    calibrate,
    check_identifiable,
    muscle_yaml,
    arm_yaml,
)

__all__ = [
    "ARM_PARAMETERS",
    "CalibratedStep",
    "Calibration",
    "CalibrationError",
    "DEFAULT_FIT",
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
