"""The numerical core's modules split along what they hold (issue 18) keep every name
importable where it was: the module a name moved out of still gives the same object, and
cctm_model.config exports every public name of the former config.spec."""

from __future__ import annotations

import importlib

import pytest

# (old module, name, module that holds it now)
MOVED_NAMES = [
    ("cctm_model.lie.se3", "skew", "cctm_model.lie.so3"),
    ("cctm_model.lie.se3", "so3_exp", "cctm_model.lie.so3"),
    ("cctm_model.lie.se3", "so3_log", "cctm_model.lie.so3"),
    ("cctm_model.lie.se3", "_exp_coefficients", "cctm_model.lie.so3"),
    ("cctm_model.lie.se3", "_SMALL_ANGLE", "cctm_model.lie.so3"),
    ("cctm_model.lie.se3", "pose_from_xyz_rpy", "cctm_model.lie.so3"),
    ("cctm_model.lie.se3", "matrix_to_quaternion", "cctm_model.lie.so3"),
    ("cctm_model.lie.se3", "quaternion_to_matrix", "cctm_model.lie.so3"),
    ("cctm_model.lie.se3", "so3_exp_quaternion", "cctm_model.lie.so3"),
    ("cctm_model.lie.se3", "rpy_to_matrix", "cctm_model.lie.so3"),
    ("cctm_model.lie.se3", "axis_angle_to_matrix", "cctm_model.lie.so3"),
    ("cctm_model.lie.se3", "se2_exp", "cctm_model.lie.se2"),
    ("cctm_model.lie.se3", "se2_adjoint", "cctm_model.lie.se2"),
    ("cctm_model.lie.se3", "se2_to_se3", "cctm_model.lie.se2"),
    ("cctm_model.estimation.tag_fit", "fit_twist_to_positions", "cctm_model.estimation.backbone_fit"),
    ("cctm_model.calibration.calibrate", "muscle_yaml", "cctm_model.calibration.files"),
    ("cctm_model.calibration.calibrate", "arm_yaml", "cctm_model.calibration.files"),
    ("cctm_model.calibration.calibrate", "parse_fit", "cctm_model.calibration.parameters"),
    ("cctm_model.calibration.calibrate", "apply_parameters", "cctm_model.calibration.parameters"),
    ("cctm_model.calibration.calibrate", "calibrated_muscle", "cctm_model.calibration.parameters"),
    ("cctm_model.calibration.calibrate", "check_identifiable", "cctm_model.calibration.parameters"),
    ("cctm_model.calibration.calibrate", "PARAMETERS", "cctm_model.calibration.parameters"),
    ("cctm_model.calibration.calibrate", "LOADED_NODES", "cctm_model.calibration.model_tags"),
    ("cctm_model.fitting", "estimate_base_transform", "cctm_model.estimation.extrinsic"),
    ("cctm_model.fitting", "BaseTransformEstimate", "cctm_model.estimation.extrinsic"),
    ("cctm_model.fitting", "fit_tags", "cctm_model.estimation.tag_fit"),
    ("cctm_model.fitting", "fit_twist_to_positions", "cctm_model.estimation.backbone_fit"),
    ("cctm_model.loaded", "solve_loaded", "cctm_model.statics.loaded"),
]


@pytest.mark.filterwarnings("ignore:cctm_model.(fitting|loaded) is deprecated:DeprecationWarning")
@pytest.mark.parametrize("old, name, new", MOVED_NAMES)
def test_a_moved_name_is_the_same_object_at_its_old_path(old, name, new):
    assert getattr(importlib.import_module(old), name) is getattr(importlib.import_module(new), name)


def test_an_unknown_name_of_tag_fit_is_an_attribute_error():
    tag_fit = importlib.import_module("cctm_model.estimation.tag_fit")
    with pytest.raises(AttributeError, match="no_such_name"):
        tag_fit.no_such_name
    with pytest.raises(ImportError):
        exec("from cctm_model.estimation.tag_fit import no_such_name", {})


# Every public name that cctm_model.config.spec defined before the split.
SPEC_NAMES = [
    "ActuatorSpec", "ArmSpec", "CONFIG_DIRS", "ConfigError", "DEFAULT_AXIAL_STIFFNESS", "INT32_MAX",
    "MUSCLE_PARAMETERS", "MuscleSpec", "NAME_TOKEN", "PACKAGE_PREFIX", "SectionSpec", "Stiffness",
    "TagLayout", "TagSpec", "actuator_transform", "arm_from_dict", "installed_configs", "load_arm",
    "load_muscle", "muscle_from_dict", "muscle_parameters", "muscle_with_parameters", "package_share",
    "resolve_config", "tags_from_dict",
]  # fmt: skip


def test_config_exports_every_name_of_the_former_spec_module():
    config = importlib.import_module("cctm_model.config")
    assert set(SPEC_NAMES) <= set(config.__all__)
    for name in SPEC_NAMES:
        assert getattr(config, name) is not None


@pytest.mark.parametrize(
    "module",
    [
        "cctm_model.config",
        "cctm_model.statics",
        "cctm_model.estimation",
        "cctm_model.calibration",
        "cctm_model.lie.se3",
        "cctm_model.lie.so3",
        "cctm_model.calibration.calibrate",
    ],
)
def test_every_name_in_all_is_defined(module):
    m = importlib.import_module(module)
    missing = [n for n in m.__all__ if not hasattr(m, n)]
    assert not missing
