"""Estimation from measurements: twists from tag poses and the camera->base transform (tag_fit), a muscle's contraction from bench data (muscle)."""

from .muscle import (
    LENGTH_UNITS,
    MUSCLE_TEMPLATE,
    PRESSURE_UNITS,
    ContractionFit,
    fit_free_contraction,
    fitted_muscle_yaml,
    read_calibration_csv,
)
from .tag_fit import (
    DEFAULT_LOSS_SCALE,
    DEFAULT_OUTLIER_THRESHOLD,
    DEFAULT_ROTATION_WEIGHT,
    BaseTransformEstimate,
    FitError,
    TagFit,
    UnknownTagWarning,
    estimate_base_transform,
    fit_tags,
    fit_twist_to_positions,
    tag_mounts,
    tag_poses,
)

__all__ = [
    "BaseTransformEstimate",
    "ContractionFit",
    "DEFAULT_LOSS_SCALE",
    "DEFAULT_OUTLIER_THRESHOLD",
    "DEFAULT_ROTATION_WEIGHT",
    "FitError",
    "LENGTH_UNITS",
    "MUSCLE_TEMPLATE",
    "PRESSURE_UNITS",
    "TagFit",
    "UnknownTagWarning",
    "estimate_base_transform",
    "fit_free_contraction",
    "fit_tags",
    "fit_twist_to_positions",
    "fitted_muscle_yaml",
    "read_calibration_csv",
    "tag_mounts",
    "tag_poses",
]
