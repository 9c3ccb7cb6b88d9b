"""cctm_model: the equilibrium model of constant-curvature-and-torsion continuum arms.

Pure Python (numpy, scipy, PyYAML); importing it never imports rclpy. The layers, from the
bottom: ``lie`` (SO(3)/SE(3) math), ``kinematics`` (muscle, backbone), ``config`` (the arm
description), ``statics`` (loaded equilibrium), ``inverse`` (pressures for twists and poses),
``estimation`` (twists from tags), ``arm`` (the arm as one object), ``calibration``, ``bag``
(mcap I/O and evaluation), ``cli``; ``policy`` holds the nodes' pure policy classes and
``ros`` the nodes. ``errors`` and ``topics`` (the ROS naming contract) serve every layer.

    from cctm_model import ArmModel
    arm = ArmModel.from_yaml("config/arms/spatial_50mm.yaml")
    xi = arm.equilibrium_twist([200e3, 0.0, 0.0])   # gauge Pa -> twist [vx vy vz wx wy wz]
"""

from . import _moved
from .arm import TWIST_COMPONENTS, Arm, ArmEquilibrium, ArmModel, Equilibrium, MultiSectionArmModel
from .errors import (
    CalibrationError,
    CctmError,
    ConfigError,
    FitError,
    MultiSectionError,
    NotMonotonicError,
    RankDeficiencyWarning,
    SolverError,
    UnknownTagWarning,
)
from .estimation.extrinsic import BaseTransformEstimate
from .estimation.section_fit import SectionTagFit
from .estimation.tag_fit import TagFit
from .inverse import PoseSolution, PressureSolution
from .kinematics import BackboneShape, ContractionModel, backbone_shape, fit_contraction
from .statics import LoadedSolution

_moved.install()

__all__ = [
    "TWIST_COMPONENTS",
    "Arm",
    "ArmEquilibrium",
    "ArmModel",
    "BackboneShape",
    "BaseTransformEstimate",
    "CalibrationError",
    "CctmError",
    "ConfigError",
    "ContractionModel",
    "Equilibrium",
    "FitError",
    "LoadedSolution",
    "MultiSectionArmModel",
    "MultiSectionError",
    "NotMonotonicError",
    "PoseSolution",
    "PressureSolution",
    "RankDeficiencyWarning",
    "SectionTagFit",
    "SolverError",
    "TagFit",
    "UnknownTagWarning",
    "backbone_shape",
    "fit_contraction",
]
