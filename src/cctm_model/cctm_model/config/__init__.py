"""The arm description: muscle (muscle), arm, section and tag-layout specs (arm) read from
YAML files, and where config files are found (files)."""

from ..errors import ConfigError
from ._fields import INT32_MAX, NAME_TOKEN
from .arm import (
    ActuatorSpec,
    ArmSpec,
    SectionSpec,
    TagLayout,
    TagSpec,
    actuator_transform,
    arm_from_dict,
    load_arm,
    tags_from_dict,
)
from .files import CONFIG_DIRS, PACKAGE_PREFIX, installed_configs, package_share, resolve_config
from .geometry import base_mount_correction, rotation_about_axis, spec_with_geometry
from .muscle import (
    DEFAULT_AXIAL_STIFFNESS,
    MUSCLE_PARAMETERS,
    MuscleSpec,
    Stiffness,
    load_muscle,
    muscle_from_dict,
    muscle_parameters,
    muscle_with_parameters,
)

__all__ = [
    "ActuatorSpec",
    "ArmSpec",
    "CONFIG_DIRS",
    "ConfigError",
    "DEFAULT_AXIAL_STIFFNESS",
    "INT32_MAX",
    "MUSCLE_PARAMETERS",
    "MuscleSpec",
    "NAME_TOKEN",
    "PACKAGE_PREFIX",
    "SectionSpec",
    "Stiffness",
    "TagLayout",
    "TagSpec",
    "actuator_transform",
    "base_mount_correction",
    "rotation_about_axis",
    "spec_with_geometry",
    "arm_from_dict",
    "installed_configs",
    "load_arm",
    "load_muscle",
    "muscle_from_dict",
    "muscle_parameters",
    "muscle_with_parameters",
    "package_share",
    "resolve_config",
    "tags_from_dict",
]
