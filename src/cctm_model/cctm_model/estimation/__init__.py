"""Estimation from measurements: twists from tag poses and the camera->base transform (tag_fit), a muscle's contraction from bench data (muscle)."""

from .muscle import (
    PRESSURE_UNITS,
    LENGTH_UNITS,
    read_calibration_csv,
    MUSCLE_TEMPLATE,
    ContractionFit,
    fit_free_contraction,
    fitted_muscle_yaml,
)
from .tag_fit import (
    DEFAULT_ROTATION_WEIGHT,
    DEFAULT_LOSS_SCALE,
    DEFAULT_OUTLIER_THRESHOLD,
    FitError,
    UnknownTagWarning,
    TagFit,
    BaseTransformEstimate,
    fit_twist_to_positions,
    tag_mounts,
    tag_poses,
    fit_tags,
    estimate_base_transform,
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
