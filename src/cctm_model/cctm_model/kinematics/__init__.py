"""The parts of an arm: the muscle's free contraction l(p) (muscle), its hysteresis (a play
operator on the free lengths, hysteresis) and the backbone's geometry of a constant twist
(backbone)."""

from .backbone import (
    BackboneShape,
    backbone_poses,
    backbone_shape,
)
from .hysteresis import PlayOperator
from .muscle import (
    ContractionModel,
    NotMonotonicError,
    fit_contraction,
)

__all__ = [
    "BackboneShape",
    "ContractionModel",
    "NotMonotonicError",
    "PlayOperator",
    "backbone_poses",
    "backbone_shape",
    "fit_contraction",
]
