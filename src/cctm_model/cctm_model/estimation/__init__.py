"""Estimation from measurements: twists from tag poses (tag_fit; capture after capture,
tracking) or backbone points (backbone_fit), the camera->base transform (extrinsic), a
muscle's contraction from bench data (muscle)."""

from .backbone_fit import fit_twist_to_positions
from .extrinsic import BaseTransformEstimate, estimate_base_transform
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
    FitError,
    TagFit,
    UnknownTagWarning,
    fit_tags,
    tag_mounts,
    tag_poses,
)
from .tracking import TagTracker
from .twist_problem import warm_up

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
    "TagTracker",
    "UnknownTagWarning",
    "estimate_base_transform",
    "fit_free_contraction",
    "fit_tags",
    "fit_twist_to_positions",
    "fitted_muscle_yaml",
    "read_calibration_csv",
    "tag_mounts",
    "tag_poses",
    "warm_up",
]
