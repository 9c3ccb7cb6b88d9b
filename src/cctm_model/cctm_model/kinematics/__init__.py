"""The parts of an arm: the muscle's free contraction l(p) (muscle) and the backbone's
geometry of a constant twist (backbone)."""

from .backbone import (
    BackboneShape,
    backbone_poses,
    backbone_shape,
)
from .muscle import (
    ContractionModel,
    NotMonotonicError,
    fit_contraction,
)

__all__ = [
    "BackboneShape",
    "ContractionModel",
    "NotMonotonicError",
    "backbone_poses",
    "backbone_shape",
    "fit_contraction",
]
