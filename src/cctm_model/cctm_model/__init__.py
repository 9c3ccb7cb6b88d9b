"""cctm_model: the unloaded equilibrium model of constant-curvature-and-torsion continuum arms.

Pure Python (numpy, scipy, PyYAML); importing it never imports rclpy. The ROS nodes live in
``cctm_model.ros`` and the bag tools in ``cctm_model.bag``.

    from cctm_model import ArmModel
    arm = ArmModel.from_yaml("config/arms/spatial_50mm.yaml")
    xi = arm.equilibrium_twist([200e3, 0.0, 0.0])   # gauge Pa -> twist [vx vy vz wx wy wz]
"""

from .config import ConfigError
from .contraction import ContractionModel, NotMonotonicError, fit_contraction
from .geometry import BackboneShape, backbone_shape
from .inverse import PressureSolution
from .model import TWIST_COMPONENTS, ArmModel, RankDeficiencyWarning
from . import sections  # noqa: F401  registers the multi-section ArmModel
from .targets import PoseSolution

__all__ = [
    "ArmModel",
    "BackboneShape",
    "ConfigError",
    "ContractionModel",
    "NotMonotonicError",
    "PoseSolution",
    "PressureSolution",
    "RankDeficiencyWarning",
    "TWIST_COMPONENTS",
    "backbone_shape",
    "fit_contraction",
]
