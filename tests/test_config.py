"""Config validation: each kind of bad file gives an error naming the file, the field and the problem."""

import copy
import math
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from helpers import ARM_FILES, ARMS, CONFIG

from cctm_model import ArmModel, ConfigError
from cctm_model.config import (
    INT32_MAX,
    MuscleSpec,
    Stiffness,
    arm_from_dict,
    installed_configs,
    load_arm,
    load_muscle,
    muscle_from_dict,
    muscle_parameters,
    muscle_with_parameters,
    package_share,
    resolve_config,
    tags_from_dict,
)
from cctm_model.kinematics.muscle import ContractionModel

MUSCLE = (CONFIG / "muscle.yaml").resolve()

GOOD_ARM = f"""\
name: test_arm
muscle: {MUSCLE}
actuators:
  - {{name: m1, radius: 0.0254, angle: 0.0}}
  - {{name: m2, radius: 0.0254, angle: 2.0944, helix_angle: 0.2618}}
  - {{name: m3, xyz: [0.0, -0.0127, -0.022], rpy: [0.0, 0.0, 0.0]}}
"""

GOOD_MUSCLE = """\
stiffness: {axial: 1.0, shear: 10.0, torsion: 0.0, bending: 1.0e-4}
contraction:
  pressure_scale: 380000.0
  coefficients: [0.45, -0.1]
  pressure_range: [0.0, 380000.0]
"""


def write(tmp_path, text, name="arm.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_the_issue_example_loads(tmp_path):
    arm = ArmModel.from_yaml(write(tmp_path, GOOD_ARM))
    assert arm.actuator_names == ["m1", "m2", "m3"]
    np.testing.assert_allclose(arm.spec.actuators[0].position, [0, 0.0254, 0])
    g2 = arm.spec.actuators[1].transform
    radial = np.array([0, math.cos(2.0944), math.sin(2.0944)])
    np.testing.assert_allclose(g2[:3, 3], 0.0254 * radial)
    np.testing.assert_allclose(g2[:3, :3] @ radial, radial, atol=1e-15)  # tilt is about the radial axis
    assert g2[:3, :3][:, 0] @ np.array([1, 0, 0]) == pytest.approx(math.cos(0.2618))
    np.testing.assert_allclose(arm.spec.actuators[2].position, [0.0, -0.0127, -0.022])


def test_relative_muscle_path_and_inline_muscle(tmp_path):
    write(tmp_path, GOOD_MUSCLE, "muscle.yaml")
    (tmp_path / "arms").mkdir()
    arm = ArmModel.from_yaml(write(tmp_path, GOOD_ARM.replace(str(MUSCLE), "../muscle.yaml"), "arms/a.yaml"))
    assert arm.contraction.coefficients == (0.45, -0.1)
    import yaml

    d = yaml.safe_load(GOOD_ARM)
    d["muscle"] = yaml.safe_load(GOOD_MUSCLE)
    assert ArmModel.from_dict(d).actuator_names == ["m1", "m2", "m3"]


def test_shipped_arms_share_one_muscle_file():
    muscles = {ArmModel.from_yaml(p).spec.muscle.source for p in ARM_FILES}
    assert len(ARM_FILES) == 6 and len(muscles) == 1


BAD_ARMS = [
    ("missing name", GOOD_ARM.replace("name: test_arm\n", ""), "name", "required key is missing"),
    ("unknown key", GOOD_ARM + "colour: red\n", "colour", "unknown key"),
    ("no actuators", GOOD_ARM.split("actuators:")[0] + "actuators: []\n", "actuators", "non-empty list"),
    ("duplicate names", GOOD_ARM.replace("name: m2", "name: m1"), "actuators[1].name", "duplicate"),
    ("bad name", GOOD_ARM.replace("name: m2", "name: 'm 2'"), "actuators[1].name", "ROS name token"),
    (
        "string radius",
        GOOD_ARM.replace("radius: 0.0254, angle: 0.0", "radius: wide, angle: 0.0"),
        "actuators[0].radius",
        "must be a number",
    ),
    (
        "negative radius",
        GOOD_ARM.replace("radius: 0.0254, angle: 0.0", "radius: -0.01, angle: 0.0"),
        "actuators[0].radius",
        ">= 0",
    ),
    ("degrees", GOOD_ARM.replace("angle: 2.0944,", "angle: 120,"), "actuators[1].angle", "degrees?"),
    (
        "helix too steep",
        GOOD_ARM.replace("helix_angle: 0.2618", "helix_angle: 15"),
        "actuators[1].helix_angle",
        "pi/2",
    ),
    ("mixed forms", GOOD_ARM.replace("rpy: [0.0, 0.0, 0.0]", "angle: 1.0"), "actuators[2]", "either"),
    ("short xyz", GOOD_ARM.replace("[0.0, -0.0127, -0.022]", "[0.0, 1.0]"), "actuators[2].xyz", "list of 3"),
    (
        "nan",
        GOOD_ARM.replace("radius: 0.0254, angle: 0.0", "radius: .nan, angle: 0.0"),
        "actuators[0].radius",
        "finite",
    ),
    (
        "no position",
        GOOD_ARM.replace("{name: m1, radius: 0.0254, angle: 0.0}", "{name: m1}"),
        "actuators[0]",
        "needs a position",
    ),
    ("missing muscle file", GOOD_ARM.replace(str(MUSCLE), "nowhere.yaml"), "muscle", "does not exist"),
    ("not yaml", "name: [unclosed\n", "<file>", "not valid YAML"),
    ("not a mapping", "- 1\n- 2\n", "arm", "must be a mapping"),
    ("negative mass", GOOD_ARM + "mass: -0.1\n", "mass", ">= 0"),
    ("string tip mass", GOOD_ARM + "tip_mass: heavy\n", "tip_mass", "must be a number"),
    ("nan mass", GOOD_ARM + "mass: .nan\n", "mass", "finite"),
]


@pytest.mark.parametrize("label, text, field, problem", BAD_ARMS, ids=[b[0] for b in BAD_ARMS])
def test_bad_arm_files(tmp_path, label, text, field, problem):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        ArmModel.from_yaml(path)
    msg = str(err.value)
    assert str(path) in msg and field in msg and problem in msg, msg


BAD_MUSCLES = [
    (
        "missing stiffness",
        GOOD_MUSCLE.split("contraction:")[0].replace(
            "stiffness: {axial: 1.0, shear: 10.0, torsion: 0.0, bending: 1.0e-4}\n", ""
        )
        + "contraction:"
        + GOOD_MUSCLE.split("contraction:")[1],
        "stiffness",
        "required",
    ),
    (
        "negative bending",
        GOOD_MUSCLE.replace("bending: 1.0e-4", "bending: -1.0"),
        "stiffness.bending",
        ">= 0",
    ),
    ("zero axial", GOOD_MUSCLE.replace("axial: 1.0", "axial: 0.0"), "stiffness.axial", "> 0"),
    ("missing shear", GOOD_MUSCLE.replace("shear: 10.0, ", ""), "stiffness.shear", "required"),
    (
        "reversed range",
        GOOD_MUSCLE.replace("[0.0, 380000.0]", "[380000.0, 0.0]"),
        "contraction.pressure_range",
        "p_max > p_min",
    ),
    (
        "not monotonic",
        GOOD_MUSCLE.replace("[0.45, -0.1]", "[0.45, 0.05, -0.2]"),
        "contraction.coefficients",
        "not monotonic",
    ),
    (
        "negative length",
        GOOD_MUSCLE.replace("[0.45, -0.1]", "[0.05, -0.1]"),
        "contraction.coefficients",
        "> 0 m",
    ),
    (
        "unknown model",
        GOOD_MUSCLE.replace("  pressure_scale", "  model: spline\n  pressure_scale"),
        "contraction.model",
        "unknown model",
    ),
    (
        "empty coefficients",
        GOOD_MUSCLE.replace("[0.45, -0.1]", "[]"),
        "contraction.coefficients",
        "non-empty",
    ),
    (
        "string coefficient",
        GOOD_MUSCLE.replace("[0.45, -0.1]", "[0.45, x]"),
        "contraction.coefficients[1]",
        "number",
    ),
    ("zero axial stiffness", GOOD_MUSCLE + "axial_stiffness: 0.0\n", "axial_stiffness", "> 0"),
    (
        "string axial stiffness",
        GOOD_MUSCLE + "axial_stiffness: stiff\n",
        "axial_stiffness",
        "must be a number",
    ),
]


@pytest.mark.parametrize("label, text, field, problem", BAD_MUSCLES, ids=[b[0] for b in BAD_MUSCLES])
def test_bad_muscle_files(tmp_path, label, text, field, problem):
    muscle = write(tmp_path, text, "muscle.yaml")
    arm = write(tmp_path, GOOD_ARM.replace(str(MUSCLE), "muscle.yaml"))
    with pytest.raises(ConfigError) as err:
        ArmModel.from_yaml(arm)
    msg = str(err.value)
    assert str(muscle) in msg and field in msg and problem in msg, msg


def test_load_parameters_defaults_and_values(tmp_path):
    # Absent keys: the massless arm of the paper and the nominal k_a.
    muscle = write(tmp_path, GOOD_MUSCLE, "muscle.yaml")
    bare = ArmModel.from_yaml(write(tmp_path, GOOD_ARM.replace(str(MUSCLE), str(muscle))))
    assert (bare.spec.mass, bare.spec.tip_mass, bare.spec.muscle.axial_stiffness) == (0.0, 0.0, 400.0)
    write(tmp_path, GOOD_MUSCLE + "axial_stiffness: 250.0\n", "muscle.yaml")
    arm = ArmModel.from_yaml(
        write(tmp_path, GOOD_ARM.replace(str(MUSCLE), str(muscle)) + "mass: 0.3\ntip_mass: 0.05\n")
    )
    assert (arm.spec.mass, arm.spec.tip_mass, arm.spec.muscle.axial_stiffness) == (0.3, 0.05, 250.0)
    # with_stiffness and with_muscle keep the masses; with_stiffness can change k_a.
    stiffer = arm.with_stiffness(bending=2e-4, axial_stiffness=500.0)
    assert (stiffer.spec.mass, stiffer.spec.tip_mass, stiffer.spec.muscle.axial_stiffness) == (
        0.3,
        0.05,
        500.0,
    )
    assert stiffer.spec.muscle.stiffness.bending == 2e-4
    other = arm.with_muscle(MUSCLE)
    assert (other.spec.mass, other.spec.tip_mass, other.spec.muscle.axial_stiffness) == (0.3, 0.05, 400.0)


def test_shipped_files_have_load_parameters():
    for path in ARM_FILES:
        text = path.read_text()
        assert "\nmass:" in text and "\ntip_mass:" in text and "NOMINAL" in text, path
        assert 0.1 <= ArmModel.from_yaml(path).spec.mass <= 1.0, path
    assert "axial_stiffness:" in (CONFIG / "muscle.yaml").read_text()


def test_unreadable_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot be read"):
        ArmModel.from_yaml(tmp_path / "missing.yaml")


# ------------------------------------------------------------------------------ tags

GOOD_TAGS = """\
tags:
  offset: {xyz: [0.0, -0.0117, 0.0425], rpy: [0.0, 0.0, 0.0]}
  base: 6
  markers:
    - {id: 6, actuator: m1, s: 0.0}
    - {id: 7, actuator: m1, s: 0.5}
    - {id: 30, actuator: m2, s: 0.6, offset: {xyz: [0.0, 0.0, 0.05], rpy: [0.1, 0.2, 0.3]}}
    - {id: 40, s: 1.0}
"""


def test_tag_section_loads(tmp_path):
    from scipy.spatial.transform import Rotation

    arm = ArmModel.from_yaml(write(tmp_path, GOOD_ARM + GOOD_TAGS))
    tags = arm.tags
    assert tags.ids == [6, 7, 30, 40] and tags.base == 6 and tags.base_marker.id == 6
    assert [m.actuator for m in tags.markers] == [0, 0, 1, None]
    assert [m.actuator_name for m in tags.markers] == ["m1", "m1", "m2", None]
    assert [m.s for m in tags.markers] == [0.0, 0.5, 0.6, 1.0]
    np.testing.assert_array_equal(tags.marker(7).offset[:3, 3], [0.0, -0.0117, 0.0425])
    np.testing.assert_array_equal(tags.marker(7).offset[:3, :3], np.eye(3))
    override = tags.marker(30).offset
    np.testing.assert_allclose(
        override[:3, :3], Rotation.from_euler("xyz", [0.1, 0.2, 0.3]).as_matrix(), atol=1e-15
    )
    np.testing.assert_array_equal(override[:3, 3], [0.0, 0.0, 0.05])
    assert tags.index(40) == 3 and 40 in tags and 41 not in tags
    with pytest.raises(KeyError, match="41"):
        tags.index(41)
    with pytest.raises(ValueError):
        tags.marker(6).offset[0, 0] = 2.0  # immutable
    assert ArmModel.from_yaml(write(tmp_path, GOOD_ARM, "plain.yaml")).tags is None


def test_shipped_arms_have_tag_layouts():
    for path in ARM_FILES:
        arm = ArmModel.from_yaml(path)
        tags = arm.tags
        assert len(tags.markers) == 8 and tags.base == 6 and tags.base_marker.s == 0.0, path
        by_muscle = {}
        for m in tags.markers:
            by_muscle.setdefault(m.actuator_name, []).append(m.s)
        assert len(by_muscle) == 2 and all(len(s) == 4 for s in by_muscle.values()), path
    helical = ArmModel.from_yaml(ARMS / "helical_50mm.yaml").tags
    assert [(m.id, m.actuator_name, m.s) for m in helical.markers] == [
        (i, m, s)
        for ids, m in (((6, 7, 8, 9), "m3"), ((30, 31, 32, 33), "m2"))
        for i, s in zip(ids, (0.0, 0.2693, 0.5738, 0.855))
    ]
    for m in helical.markers:
        np.testing.assert_array_equal(m.offset[:3, 3], [0.0, -0.0117, 0.0425])
        np.testing.assert_array_equal(m.offset[:3, :3], np.eye(3))


T = GOOD_ARM + GOOD_TAGS
BAD_TAGS = [
    (
        "unknown actuator",
        T.replace("actuator: m2, s: 0.6", "actuator: m9, s: 0.6"),
        "tags.markers[2].actuator",
        "unknown actuator 'm9'",
    ),
    ("duplicate id", T.replace("id: 30", "id: 7"), "tags.markers[2].id", "duplicate tag id 7"),
    ("id above int32", T.replace("id: 40", "id: 2147483648"), "tags.markers[3].id", "int32"),
    ("negative id", T.replace("id: 40", "id: -1"), "tags.markers[3].id", "int32"),
    ("float id", T.replace("id: 40", "id: 4.5"), "tags.markers[3].id", "integer"),
    ("s above 1", T.replace("s: 1.0}", "s: 1.2}"), "tags.markers[3].s", "[0, 1]"),
    ("negative s", T.replace("s: 0.5}", "s: -0.1}"), "tags.markers[1].s", "[0, 1]"),
    (
        "short xyz",
        T.replace("xyz: [0.0, -0.0117, 0.0425]", "xyz: [0.0, 0.01]"),
        "tags.offset.xyz",
        "list of 3",
    ),
    (
        "long rpy",
        T.replace("rpy: [0.1, 0.2, 0.3]", "rpy: [0.1, 0.2, 0.3, 0.4]"),
        "tags.markers[2].offset.rpy",
        "list of 3",
    ),
    (
        "nan offset",
        T.replace("xyz: [0.0, 0.0, 0.05]", "xyz: [0.0, .nan, 0.05]"),
        "tags.markers[2].offset.xyz[1]",
        "finite",
    ),
    (
        "degrees",
        T.replace("rpy: [0.1, 0.2, 0.3]", "rpy: [0.1, 90, 0.3]"),
        "tags.markers[2].offset.rpy[1]",
        "degrees?",
    ),
    (
        "unknown offset key",
        T.replace("rpy: [0.1, 0.2, 0.3]}", "rpy: [0.1, 0.2, 0.3], scale: 2}"),
        "tags.markers[2].offset.scale",
        "unknown key",
    ),
    (
        "unknown marker key",
        T.replace("{id: 40, s: 1.0}", "{id: 40, s: 1.0, size: 0.04}"),
        "tags.markers[3].size",
        "unknown key",
    ),
    (
        "unknown tags key",
        T.replace("  base: 6\n", "  base: 6\n  family: 36h11\n"),
        "tags.family",
        "unknown key",
    ),
    ("missing s", T.replace("{id: 40, s: 1.0}", "{id: 40}"), "tags.markers[3].s", "required"),
    ("no markers", GOOD_ARM + "tags:\n  markers: []\n", "tags.markers", "non-empty"),
    ("base not a marker", T.replace("base: 6", "base: 5"), "tags.base", "not among the markers"),
    ("base not at s = 0", T.replace("base: 6", "base: 7"), "tags.base", "must be at s = 0"),
    (
        "offset not a mapping",
        T.replace(
            "  offset: {xyz: [0.0, -0.0117, 0.0425], rpy: [0.0, 0.0, 0.0]}", "  offset: [0.0, 0.0, 0.04]"
        ),
        "tags.offset",
        "mapping",
    ),
]


@pytest.mark.parametrize("label, text, field, problem", BAD_TAGS, ids=[b[0] for b in BAD_TAGS])
def test_bad_tag_sections(tmp_path, label, text, field, problem):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        ArmModel.from_yaml(path)
    msg = str(err.value)
    assert str(path) in msg and field in msg and problem in msg, msg


# ----------------------------------------------------------------- names, encodings, keys

BAD_NAMES = {
    "umlaut": "mü",
    "hyphen": "m-1",
    "leading digit": "1m",
    "leading underscore": "_m",
    "space": "m 1",
    "dot": "m.1",
    "slash": "m/1",
    "empty": "",
    "newline": "m1\n",
    "fullwidth letter": "ｍ1",
    "arabic digit": "m١",
}


# ASCII ids: mutmut re-selects tests by node id, and pytest's escaped non-ASCII ids
# ('m\xfc') are not found again on a command line (the mutant's run then ends "suspicious").
@pytest.mark.parametrize("name", BAD_NAMES.values(), ids=BAD_NAMES.keys())
def test_actuator_names_must_be_ros_name_tokens(tmp_path, name):
    path = tmp_path / "arm.yaml"
    path.write_text(
        GOOD_ARM.replace("name: m2", f"name: {name!r}".replace("'", '"') if name else 'name: ""'),
        encoding="utf-8",
    )
    with pytest.raises(ConfigError) as err:
        ArmModel.from_yaml(path)
    assert (err.value.source, err.value.field) == (str(path), "actuators[1].name")
    assert "ROS name token" in err.value.problem and "[A-Za-z][A-Za-z0-9_]*" in err.value.problem


def test_a_name_that_is_not_a_string_is_refused(tmp_path):
    path = write(tmp_path, GOOD_ARM.replace("name: m2", "name: 12"))
    with pytest.raises(ConfigError, match=r"actuators\[1\]\.name: .*got 12"):
        ArmModel.from_yaml(path)


GOOD_NAMES = ["m", "M2", "muscle_a", "m__1", "m1_"]


@pytest.mark.parametrize("name", GOOD_NAMES)
def test_names_the_config_accepts_make_valid_topics(tmp_path, name):
    """Every accepted name gives topics rclpy accepts; the issue's ``mü`` does not."""
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.validate_topic_name import validate_topic_name

    from cctm_model.topics import PRESSURE, SETPOINT, regulator_topic

    arm = ArmModel.from_yaml(write(tmp_path, GOOD_ARM.replace("name: m2", f"name: {name}")))
    assert arm.actuator_names[1] == name
    for kind in (PRESSURE, SETPOINT):
        validate_topic_name(regulator_topic(name, kind))
    with pytest.raises(InvalidTopicNameException):
        validate_topic_name(regulator_topic("mü", PRESSURE))


def test_a_file_that_is_not_utf8_names_the_file(tmp_path):
    path = tmp_path / "arm.yaml"
    path.write_bytes(GOOD_ARM.replace("name: m2", "name: m\xfc").encode("latin-1"))
    with pytest.raises(ConfigError) as err:
        ArmModel.from_yaml(path)
    assert str(err.value).startswith(f"{path}: <file>: is not UTF-8 text (byte 0xfc at offset "), err.value
    assert "line 5" in str(err.value)


def test_a_muscle_file_that_is_not_utf8_names_the_muscle_file(tmp_path):
    muscle = tmp_path / "muscle.yaml"
    muscle.write_bytes(("# caf\xe9\n" + GOOD_MUSCLE).encode("latin-1"))
    with pytest.raises(ConfigError) as err:
        ArmModel.from_yaml(write(tmp_path, GOOD_ARM.replace(str(MUSCLE), "muscle.yaml")))
    assert (err.value.source, err.value.field) == (str(muscle), "<file>") and "not UTF-8" in err.value.problem


MIXED_KEYS = [
    ("int and str at the top", GOOD_ARM + "1: x\nfoo: y\n", "foo", "unknown key (allowed: "),
    ("an int key only", GOOD_ARM + "1: x\n", "1", "unknown key 1 (int: keys are names)"),
    ("null and bool keys", GOOD_ARM + "null: x\ntrue: y\n", "None", "unknown key None (NoneType"),
    (
        "in an actuator",
        GOOD_ARM.replace(
            "{name: m1, radius: 0.0254, angle: 0.0}", "{name: m1, radius: 0.0254, angle: 0.0, 2: a, bar: b}"
        ),
        "actuators[0].bar",
        "unknown key",
    ),
    (
        "in the tags",
        GOOD_ARM + "tags:\n  markers: [{id: 1, s: 0.5}]\n  3: x\n  zed: y\n",
        "tags.zed",
        "unknown key",
    ),
]


@pytest.mark.parametrize("label, text, field, problem", MIXED_KEYS, ids=[m[0] for m in MIXED_KEYS])
def test_unknown_keys_of_mixed_types(tmp_path, label, text, field, problem):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        ArmModel.from_yaml(path)
    assert (err.value.source, err.value.field) == (str(path), field), err.value
    assert err.value.problem.startswith(problem), err.value


def test_unknown_keys_of_mixed_types_in_a_muscle(tmp_path):
    muscle = write(tmp_path, GOOD_MUSCLE.replace("contraction:", "7: x\nzz: y\ncontraction:"), "muscle.yaml")
    with pytest.raises(ConfigError) as err:
        ArmModel.from_yaml(write(tmp_path, GOOD_ARM.replace(str(MUSCLE), "muscle.yaml")))
    assert (err.value.source, err.value.field) == (str(muscle), "zz")


@pytest.mark.parametrize("rpy, index", [("[0, 0, 90]", 2), ("[180.0, 0.0, 0.0]", 0), ("[0, -45, 0]", 1)])
def test_actuator_rpy_in_degrees_is_refused(tmp_path, rpy, index):
    path = write(tmp_path, GOOD_ARM.replace("rpy: [0.0, 0.0, 0.0]", f"rpy: {rpy}"))
    with pytest.raises(ConfigError) as err:
        ArmModel.from_yaml(path)
    assert (err.value.source, err.value.field) == (str(path), f"actuators[2].rpy[{index}]")
    assert "must be in radians" in err.value.problem and err.value.problem.endswith("degrees?")


def test_actuator_rpy_in_radians_is_kept(tmp_path):
    arm = ArmModel.from_yaml(
        write(tmp_path, GOOD_ARM.replace("rpy: [0.0, 0.0, 0.0]", "rpy: [0.0, 0.0, 1.5707963267948966]"))
    )
    np.testing.assert_allclose(
        arm.spec.actuators[2].transform[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15
    )


# ------------------------------------------------------------ every message, whole
# Every error names the file, the field and the problem, so each message is checked whole,
# against hand-written files and dicts; defaults, boundaries and the config look-up
# (resolve_config, package_share, installed_configs) against hand-made installs. Expected values
# are written out by hand, never taken from the implementation. (docs/mutation.md, section
# config.)


DELETE = object()

HAND_MUSCLE = {
    "name": "hand_muscle",
    "description": "a muscle written for these tests",
    "source": "hand",
    "stiffness": {"axial": 0.5, "shear": 0.25, "torsion": 0.0, "bending": 2e-4},
    "axial_stiffness": 0.75,
    "contraction": {
        "model": "polynomial",
        "coefficients": [0.45, -0.1],
        "pressure_range": [0.0, 300000.0],
        "pressure_scale": 300000.0,
        "source": "by hand",
    },
}

ARM = {
    "name": "hand_arm",
    "description": "an arm written for these tests",
    "muscle": HAND_MUSCLE,
    "actuators": [
        {"name": "m1", "radius": 0.02, "angle": math.pi / 6},
        {"name": "m2", "radius": 0.0, "angle": 0.0, "helix_angle": 0.3},
        {"name": "m3", "xyz": [0.01, -0.02, 0.03], "rpy": [0.1, 0.2, 0.3]},
    ],
    "mass": 0.0,
    "tip_mass": 0.5,
}

TAGS = {
    "offset": {"xyz": [0.0, -0.01, 0.04]},
    "base": 0,
    "markers": [
        {"id": 0, "actuator": "m1", "s": 0.0},
        {"id": 7, "actuator": "m3", "s": 1.0},
        {"id": INT32_MAX, "s": 0.5, "offset": {"xyz": [0.0, 0.0, 0.05], "rpy": [0.0, 0.0, math.pi / 2]}},
    ],
}


def edited(base, *changes):
    """A deep copy of ``base`` with each (path, value) applied; DELETE removes the key."""
    d = copy.deepcopy(base)
    for path, value in changes:
        node = d
        for key in path[:-1]:
            node = node[key]
        if value is DELETE:
            del node[path[-1]]
        else:
            node[path[-1]] = value
    return d


def message(call, *args, **kwargs) -> str:
    with pytest.raises(ConfigError) as err:
        call(*args, **kwargs)
    e = err.value
    assert str(e) == f"{e.source}: {e.field}: {e.problem}"
    return str(e)


def Rx(a):
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def Ry(a):
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def Rz(a):
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


# ------------------------------------------------------------------ the error itself


def test_config_error_keeps_its_parts_and_joins_them():
    e = ConfigError("arms/x.yaml", "actuators[1].angle", "must be a number")
    assert (e.source, e.field, e.problem) == ("arms/x.yaml", "actuators[1].angle", "must be a number")
    assert str(e) == "arms/x.yaml: actuators[1].angle: must be a number"
    assert isinstance(e, ValueError)


# ------------------------------------------------------------------ good input, every field


def test_a_full_muscle_mapping_loads_with_every_field():
    m = muscle_from_dict(copy.deepcopy(HAND_MUSCLE), "m.yaml")
    assert isinstance(m, MuscleSpec)
    assert (m.name, m.source, m.axial_stiffness) == ("hand_muscle", "m.yaml", 0.75)
    assert m.stiffness == Stiffness(axial=0.5, shear=0.25, torsion=0.0, bending=2e-4)
    c = m.contraction
    assert (c.coefficients, c.pressure_range, c.pressure_scale, c.source) == (
        (0.45, -0.1),
        (0.0, 300000.0),
        300000.0,
        "by hand",
    )
    assert c.length_at(150000.0) == pytest.approx(0.4, abs=1e-15)  # 0.45 - 0.1 * 0.5


def test_a_minimal_muscle_takes_the_defaults():
    d = edited(
        HAND_MUSCLE,
        (("name",), DELETE),
        (("source",), DELETE),
        (("description",), DELETE),
        (("axial_stiffness",), DELETE),
        (("contraction", "model"), DELETE),
        (("contraction", "pressure_scale"), DELETE),
        (("contraction", "source"), DELETE),
        (("contraction", "coefficients"), [0.45, -1e-7]),
    )
    m = muscle_from_dict(d)
    assert (m.name, m.source, m.axial_stiffness) == ("muscle", "<inline>", 400.0)
    assert (m.contraction.pressure_scale, m.contraction.source) == (1.0, "")
    assert m.contraction.length_at(1e5) == pytest.approx(0.44, abs=1e-15)  # p in Pa: 0.45 - 1e-7 * 1e5


def test_a_muscle_source_that_is_not_a_string_is_kept_as_text():
    m = muscle_from_dict(edited(HAND_MUSCLE, (("contraction", "source"), 5)))
    assert m.contraction.source == "5"


def test_a_full_arm_mapping_loads_with_every_field():
    arm = arm_from_dict(edited(ARM, (("tags",), copy.deepcopy(TAGS))), "arm.yaml")
    assert (arm.name, arm.source, arm.mass, arm.tip_mass, arm.chain) == ("hand_arm", "arm.yaml", 0.0, 0.5, ())
    assert arm.muscle.source == "arm.yaml (muscle)" and arm.muscle.name == "hand_muscle"
    assert [a.name for a in arm.actuators] == ["m1", "m2", "m3"]
    g1, g2, g3 = (a.transform for a in arm.actuators)
    for g in (g1, g2, g3):
        assert g.shape == (4, 4)
        np.testing.assert_array_equal(g[3], [0.0, 0.0, 0.0, 1.0])
    # polar: radius (0, cos, sin)(angle), no tilt without helix_angle
    np.testing.assert_allclose(g1[:3, 3], [0.0, 0.02 * math.sqrt(3) / 2, 0.01], rtol=0, atol=1e-16)
    np.testing.assert_array_equal(g1[:3, :3], np.eye(3))
    # radius 0 at angle 0: the radial axis is +y, the tilt turns about it
    np.testing.assert_array_equal(g2[:3, 3], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(g2[:3, :3], Ry(0.3), rtol=0, atol=1e-15)
    # general form: URDF rpy, R = Rz(yaw) Ry(pitch) Rx(roll)
    np.testing.assert_array_equal(g3[:3, 3], [0.01, -0.02, 0.03])
    np.testing.assert_allclose(g3[:3, :3], Rz(0.3) @ Ry(0.2) @ Rx(0.1), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(arm.actuators[2].position, [0.01, -0.02, 0.03])
    tags = arm.tags
    assert tags.base == 0 and tags.ids == [0, 7, INT32_MAX]
    assert [(t.actuator, t.actuator_name, t.s) for t in tags.markers] == [
        (0, "m1", 0.0),
        (2, "m3", 1.0),
        (None, None, 0.5),
    ]
    default = np.eye(4)
    default[:3, 3] = [0.0, -0.01, 0.04]
    np.testing.assert_array_equal(tags.markers[0].offset, default)
    np.testing.assert_array_equal(tags.markers[1].offset, default)
    own = np.eye(4)
    own[:3, :3] = Rz(math.pi / 2)
    own[:3, 3] = [0.0, 0.0, 0.05]
    np.testing.assert_allclose(tags.markers[2].offset, own, rtol=0, atol=1e-16)
    for t in tags.markers:
        with pytest.raises(ValueError):
            t.offset[0, 3] = 1.0  # mounts are read-only


def test_an_arm_without_optional_fields_takes_the_defaults():
    arm = arm_from_dict(edited(ARM, (("mass",), DELETE), (("tip_mass",), DELETE), (("description",), DELETE)))
    assert (arm.source, arm.mass, arm.tip_mass, arm.tags) == ("<dict>", 0.0, 0.0, None)
    assert arm.muscle.source == "<dict> (muscle)"


def test_masses_below_one_kilogram_and_zero_are_accepted():
    arm = arm_from_dict(edited(ARM, (("mass",), 0.25), (("tip_mass",), 0.0)))
    assert (arm.mass, arm.tip_mass) == (0.25, 0.0)


def test_tags_without_a_default_mount_sit_on_the_frame_itself():
    tags = {"markers": [{"id": 3, "s": 0.25}, {"id": 4, "actuator": "m2", "s": 0.75}]}
    arm = arm_from_dict(edited(ARM, (("tags",), tags)))
    assert arm.tags.base is None and arm.tags.base_marker is None
    for t in arm.tags.markers:
        np.testing.assert_array_equal(t.offset, np.eye(4))
    assert [(t.actuator, t.actuator_name) for t in arm.tags.markers] == [(None, None), (1, "m2")]


def test_a_mount_without_rpy_is_not_rotated():
    tags = {"markers": [{"id": 3, "s": 0.25, "offset": {"xyz": [0.1, 0.2, 0.3]}}]}
    offset = arm_from_dict(edited(ARM, (("tags",), tags))).tags.markers[0].offset
    want = np.eye(4)
    want[:3, 3] = [0.1, 0.2, 0.3]
    np.testing.assert_array_equal(offset, want)


@pytest.mark.parametrize("angle", [4 * math.pi, -4 * math.pi])
def test_angles_up_to_four_pi_are_radians(angle):
    d = edited(ARM, (("actuators", 0, "angle"), angle), (("actuators", 2, "rpy"), [angle, 0.0, 0.0]))
    arm = arm_from_dict(d)
    np.testing.assert_allclose(arm.actuators[0].transform[:3, 3], [0.0, 0.02, 0.0], rtol=0, atol=1e-16)
    np.testing.assert_allclose(arm.actuators[2].transform[:3, :3], np.eye(3), rtol=0, atol=1e-15)


def test_a_steep_helix_below_a_quarter_turn_is_kept():
    arm = arm_from_dict(edited(ARM, (("actuators", 1, "helix_angle"), -1.5)))
    np.testing.assert_allclose(arm.actuators[1].transform[:3, :3], Ry(-1.5), rtol=0, atol=1e-15)


def test_a_general_mount_without_rpy_is_not_rotated():
    arm = arm_from_dict(edited(ARM, (("actuators", 2, "rpy"), DELETE)))
    np.testing.assert_array_equal(arm.actuators[2].transform[:3, :3], np.eye(3))


def test_tag_ids_and_positions_at_their_bounds():
    tags = {"markers": [{"id": 0, "s": 0.0}, {"id": INT32_MAX, "s": 1.0}]}
    layout = arm_from_dict(edited(ARM, (("tags",), tags))).tags
    assert layout.ids == [0, INT32_MAX] and [t.s for t in layout.markers] == [0.0, 1.0]


def test_tag_layout_lookup():
    layout = arm_from_dict(edited(ARM, (("tags",), copy.deepcopy(TAGS)))).tags
    assert [layout.index(i) for i in (0, 7, INT32_MAX)] == [0, 1, 2]
    assert layout.marker(7).actuator_name == "m3" and layout.marker(INT32_MAX).s == 0.5
    assert 7 in layout and INT32_MAX in layout and 8 not in layout
    with pytest.raises(KeyError) as err:
        layout.index(8)
    assert err.value.args[0] == f"tag id 8 is not in the layout (ids: [0, 7, {INT32_MAX}])"


def test_tags_from_dict_alone_is_single_section():
    """Called without the section arguments: s in [0, 1], tags on any actuator."""
    layout = tags_from_dict({"markers": [{"id": 1, "actuator": "b", "s": 1.0}]}, ["a", "b"], "t.yaml")
    assert [(t.actuator, t.s) for t in layout.markers] == [(1, 1.0)]
    assert message(tags_from_dict, {"markers": [{"id": 1, "s": 1.5}]}, ["a"], "t.yaml") == (
        "t.yaml: tags.markers[0].s: must be a normalised arc position in [0, 1], got 1.5"
    )


# ------------------------------------------------------------------ multi-section arms


def section(name, actuators, **more):
    return {"name": name, "muscle": copy.deepcopy(HAND_MUSCLE), "actuators": actuators, **more}


TWO = {
    "name": "two",
    "sections": [
        section(
            "lower",
            [{"name": "a1", "radius": 0.02, "angle": 0.0}, {"name": "a2", "radius": 0.02, "angle": math.pi}],
            description="first",
        ),
        section(
            "upper",
            [{"name": "b1", "radius": 0.01, "angle": math.pi / 2}],
            link={"xyz": [0.0, 0.0, 0.0], "rpy": [0.0, 0.0, 0.5]},
        ),
    ],
}


def test_a_two_section_arm_loads_with_every_field():
    d = edited(
        TWO,
        (("sections", 1, "muscle", "name"), "upper_muscle"),
        (("description",), "two sections"),
        (("mass",), 0.5),
    )
    arm = arm_from_dict(d, "two.yaml")
    assert [s.name for s in arm.chain] == ["lower", "upper"] and arm.sections == arm.chain
    assert arm.muscle.name == "hand_muscle" and arm.chain[1].muscle.name == "upper_muscle"
    assert arm.chain[1].muscle.source == "two.yaml (sections[1].muscle)"
    assert [a.name for a in arm.actuators] == ["a1", "a2", "b1"]
    assert [[a.name for a in s.actuators] for s in arm.chain] == [["a1", "a2"], ["b1"]]
    np.testing.assert_array_equal(arm.chain[0].link, np.eye(4))
    link = np.eye(4)
    link[:3, :3] = Rz(0.5)
    np.testing.assert_allclose(arm.chain[1].link, link, rtol=0, atol=1e-16)
    with pytest.raises(ValueError):
        arm.chain[1].link[0, 3] = 1.0
    assert arm.mass == 0.5


def test_tags_of_a_two_section_arm_lie_in_their_actuators_section():
    tags = {
        "markers": [
            {"id": 1, "actuator": "a1", "s": 1.0},
            {"id": 2, "actuator": "b1", "s": 1.0},
            {"id": 3, "actuator": "b1", "s": 2.0},
            {"id": 4, "s": 1.5},
        ]
    }
    arm = arm_from_dict(edited(TWO, (("tags",), tags)), "two.yaml")
    assert [(t.actuator_name, t.actuator, t.s) for t in arm.tags.markers] == [
        ("a1", 0, 1.0),
        ("b1", 2, 1.0),
        ("b1", 2, 2.0),
        (None, None, 1.5),
    ]


TWO_BAD = [
    (
        "outside its section",
        [{"id": 1, "actuator": "a2", "s": 1.5}],
        "two.yaml: tags.markers[0].s: actuator 'a2' is in section 0 (from 0), whose whole-arm arc "
        "positions are [0, 1]; got 1.5",
    ),
    (
        "before its section",
        [{"id": 1, "actuator": "b1", "s": 0.5}],
        "two.yaml: tags.markers[0].s: actuator 'b1' is in section 1 (from 0), whose whole-arm arc "
        "positions are [1, 2]; got 0.5",
    ),
    (
        "beyond the arm",
        [{"id": 1, "s": 2.5}],
        "two.yaml: tags.markers[0].s: must be a whole-arm arc position in [0, 2] (2 sections), got 2.5",
    ),
]


@pytest.mark.parametrize("label, markers, want", TWO_BAD, ids=[b[0] for b in TWO_BAD])
def test_bad_tags_of_a_two_section_arm(label, markers, want):
    assert message(arm_from_dict, edited(TWO, (("tags",), {"markers": markers})), "two.yaml") == want


# ------------------------------------------------------------------ every error, whole

ALLOWED_ARM = "actuators, description, mass, muscle, name, tags, tip_mass"
ALLOWED_MUSCLE = "axial_stiffness, contraction, description, name, source, stiffness"
NAME_RULE = (
    "must be a ROS name token, an ASCII letter then ASCII letters, digits or _ "
    "([A-Za-z][A-Za-z0-9_]*, used in topic names)"
)
M = "arm.yaml (muscle)"

ARM_ERRORS = [
    ("arm not a mapping", ["a"], "arm.yaml: arm: must be a mapping, got list"),
    (
        "unknown key",
        edited(ARM, (("colour",), "red")),
        f"arm.yaml: colour: unknown key (allowed: {ALLOWED_ARM})",
    ),
    (
        "two unknown keys",
        edited(ARM, (("zz",), 1), (("aa",), 2)),
        f"arm.yaml: aa: unknown key (allowed: {ALLOWED_ARM})",
    ),
    (
        "a number key and a name",
        edited(ARM, ((1,), "x"), (("zz",), "y")),
        f"arm.yaml: zz: unknown key (allowed: {ALLOWED_ARM})",
    ),
    (
        "a number key",
        edited(ARM, ((1,), "x")),
        f"arm.yaml: 1: unknown key 1 (int: keys are names) (allowed: {ALLOWED_ARM})",
    ),
    ("missing name", edited(ARM, (("name",), DELETE)), "arm.yaml: name: required key is missing"),
    ("missing muscle", edited(ARM, (("muscle",), DELETE)), "arm.yaml: muscle: required key is missing"),
    (
        "missing actuators",
        edited(ARM, (("actuators",), DELETE)),
        "arm.yaml: actuators: required key is missing",
    ),
    ("empty name", edited(ARM, (("name",), "")), "arm.yaml: name: must be a non-empty string, got ''"),
    ("number name", edited(ARM, (("name",), 5)), "arm.yaml: name: must be a non-empty string, got 5"),
    ("negative mass", edited(ARM, (("mass",), -0.1)), "arm.yaml: mass: must be >= 0.0, got -0.1"),
    ("negative tip mass", edited(ARM, (("tip_mass",), -0.1)), "arm.yaml: tip_mass: must be >= 0.0, got -0.1"),
    ("true mass", edited(ARM, (("mass",), True)), "arm.yaml: mass: must be a number, got True"),
    (
        "infinite tip mass",
        edited(ARM, (("tip_mass",), math.inf)),
        "arm.yaml: tip_mass: must be finite, got inf",
    ),
    (
        "muscle a number",
        edited(ARM, (("muscle",), 5)),
        "arm.yaml: muscle: must be a path or a mapping, got 5",
    ),
    ("actuators empty", edited(ARM, (("actuators",), [])), "arm.yaml: actuators: must be a non-empty list"),
    (
        "actuators a mapping",
        edited(ARM, (("actuators",), {"name": "m1", "radius": 0.02, "angle": 0.0})),
        "arm.yaml: actuators: must be a non-empty list",
    ),
    (
        "actuator not a mapping",
        edited(ARM, (("actuators", 1), "m2")),
        "arm.yaml: actuators[1]: must be a mapping, got str",
    ),
    (
        "actuator name",
        edited(ARM, (("actuators", 1, "name"), "m 2")),
        f"arm.yaml: actuators[1].name: {NAME_RULE}, got 'm 2'",
    ),
    (
        "actuator without name",
        edited(ARM, (("actuators", 1, "name"), DELETE)),
        f"arm.yaml: actuators[1].name: {NAME_RULE}, got None",
    ),
    (
        "duplicate actuator",
        edited(ARM, (("actuators", 2, "name"), "m1")),
        "arm.yaml: actuators[2].name: duplicate actuator name 'm1' (names are unique across the arm)",
    ),
    (
        "both forms",
        edited(ARM, (("actuators", 2, "angle"), 1.0)),
        "arm.yaml: actuators[2]: give either radius/angle[/helix_angle] or xyz[/rpy], not both",
    ),
    (
        "no position",
        edited(ARM, (("actuators", 0), {"name": "m1"})),
        "arm.yaml: actuators[0]: needs a position: radius and angle, or xyz",
    ),
    (
        "helix angle and xyz",
        edited(ARM, (("actuators", 2, "helix_angle"), 0.1)),
        "arm.yaml: actuators[2]: give either radius/angle[/helix_angle] or xyz[/rpy], not both",
    ),
    (
        "helix angle alone",
        edited(ARM, (("actuators", 0), {"name": "m1", "helix_angle": 0.1})),
        "arm.yaml: actuators[0].angle: required key is missing",
    ),
    (
        "polar unknown key",
        edited(ARM, (("actuators", 0, "rpy_x"), 1)),
        "arm.yaml: actuators[0].rpy_x: unknown key (allowed: angle, helix_angle, name, radius)",
    ),
    (
        "polar without angle",
        edited(ARM, (("actuators", 0, "angle"), DELETE)),
        "arm.yaml: actuators[0].angle: required key is missing",
    ),
    (
        "polar without radius",
        edited(ARM, (("actuators", 0, "radius"), DELETE)),
        "arm.yaml: actuators[0].radius: required key is missing",
    ),
    (
        "string radius",
        edited(ARM, (("actuators", 0, "radius"), "wide")),
        "arm.yaml: actuators[0].radius: must be a number, got 'wide'",
    ),
    (
        "negative radius",
        edited(ARM, (("actuators", 0, "radius"), -0.01)),
        "arm.yaml: actuators[0].radius: must be >= 0.0, got -0.01",
    ),
    (
        "nan radius",
        edited(ARM, (("actuators", 0, "radius"), math.nan)),
        "arm.yaml: actuators[0].radius: must be finite, got nan",
    ),
    (
        "string angle",
        edited(ARM, (("actuators", 0, "angle"), "up")),
        "arm.yaml: actuators[0].angle: must be a number, got 'up'",
    ),
    (
        "degrees",
        edited(ARM, (("actuators", 0, "angle"), 13.0)),
        "arm.yaml: actuators[0].angle: must be in radians (|angle| <= 4 pi), got 13.0: degrees?",
    ),
    (
        "string helix",
        edited(ARM, (("actuators", 1, "helix_angle"), "x")),
        "arm.yaml: actuators[1].helix_angle: must be a number, got 'x'",
    ),
    (
        "helix a quarter turn",
        edited(ARM, (("actuators", 1, "helix_angle"), math.pi / 2)),
        "arm.yaml: actuators[1].helix_angle: must be in radians with |helix_angle| < pi/2, got "
        "1.5707963267948966",
    ),
    (
        "helix steeper",
        edited(ARM, (("actuators", 1, "helix_angle"), -2.0)),
        "arm.yaml: actuators[1].helix_angle: must be in radians with |helix_angle| < pi/2, got -2.0",
    ),
    (
        "general unknown key",
        edited(ARM, (("actuators", 2, "scale"), 1)),
        "arm.yaml: actuators[2].scale: unknown key (allowed: name, rpy, xyz)",
    ),
    (
        "general without xyz",
        edited(ARM, (("actuators", 2, "xyz"), DELETE)),
        "arm.yaml: actuators[2].xyz: required key is missing",
    ),
    (
        "short xyz",
        edited(ARM, (("actuators", 2, "xyz"), [0.0, 1.0])),
        "arm.yaml: actuators[2].xyz: must be a list of 3 numbers, got [0.0, 1.0]",
    ),
    (
        "text xyz",
        edited(ARM, (("actuators", 2, "xyz"), "abc")),
        "arm.yaml: actuators[2].xyz: must be a list of 3 numbers, got 'abc'",
    ),
    (
        "string in xyz",
        edited(ARM, (("actuators", 2, "xyz"), [0.0, "x", 0.0])),
        "arm.yaml: actuators[2].xyz[1]: must be a number, got 'x'",
    ),
    (
        "long rpy",
        edited(ARM, (("actuators", 2, "rpy"), [0.0, 0.0, 0.0, 0.0])),
        "arm.yaml: actuators[2].rpy: must be a list of 3 numbers, got [0.0, 0.0, 0.0, 0.0]",
    ),
    (
        "string in rpy",
        edited(ARM, (("actuators", 2, "rpy"), [0.0, 0.0, None])),
        "arm.yaml: actuators[2].rpy[2]: must be a number, got None",
    ),
    (
        "rpy in degrees",
        edited(ARM, (("actuators", 2, "rpy"), [0.0, 90, 0.0])),
        "arm.yaml: actuators[2].rpy[1]: must be in radians (|angle| <= 4 pi), got 90.0: degrees?",
    ),
    # the inline muscle: its source names the arm file and the field
    (
        "inline muscle",
        edited(ARM, (("muscle", "stiffness", "axial"), 0.0)),
        f"{M}: stiffness.axial: must be > 0, got 0.0",
    ),
    (
        "muscle unknown key",
        edited(ARM, (("muscle", "colour"), 1)),
        f"{M}: colour: unknown key (allowed: {ALLOWED_MUSCLE})",
    ),
    (
        "muscle without contraction",
        edited(ARM, (("muscle", "contraction"), DELETE)),
        f"{M}: contraction: required key is missing",
    ),
    (
        "muscle without stiffness",
        edited(ARM, (("muscle", "stiffness"), DELETE)),
        f"{M}: stiffness: required key is missing",
    ),
    (
        "stiffness not a mapping",
        edited(ARM, (("muscle", "stiffness"), 1.0)),
        f"{M}: stiffness: must be a mapping, got float",
    ),
    (
        "stiffness unknown key",
        edited(ARM, (("muscle", "stiffness", "radial"), 1.0)),
        f"{M}: stiffness.radial: unknown key (allowed: axial, bending, shear, torsion)",
    ),
    (
        "stiffness without shear",
        edited(ARM, (("muscle", "stiffness", "shear"), DELETE)),
        f"{M}: stiffness.shear: required key is missing",
    ),
    (
        "stiffness without axial",
        edited(ARM, (("muscle", "stiffness", "axial"), DELETE)),
        f"{M}: stiffness.axial: required key is missing",
    ),
    (
        "stiffness without torsion",
        edited(ARM, (("muscle", "stiffness", "torsion"), DELETE)),
        f"{M}: stiffness.torsion: required key is missing",
    ),
    (
        "stiffness without bending",
        edited(ARM, (("muscle", "stiffness", "bending"), DELETE)),
        f"{M}: stiffness.bending: required key is missing",
    ),
    (
        "string axial",
        edited(ARM, (("muscle", "stiffness", "axial"), "x")),
        f"{M}: stiffness.axial: must be a number, got 'x'",
    ),
    (
        "negative shear",
        edited(ARM, (("muscle", "stiffness", "shear"), -0.5)),
        f"{M}: stiffness.shear: must be >= 0.0, got -0.5",
    ),
    (
        "negative torsion",
        edited(ARM, (("muscle", "stiffness", "torsion"), -0.5)),
        f"{M}: stiffness.torsion: must be >= 0.0, got -0.5",
    ),
    (
        "negative bending",
        edited(ARM, (("muscle", "stiffness", "bending"), -0.5)),
        f"{M}: stiffness.bending: must be >= 0.0, got -0.5",
    ),
    (
        "string shear",
        edited(ARM, (("muscle", "stiffness", "shear"), "x")),
        f"{M}: stiffness.shear: must be a number, got 'x'",
    ),
    (
        "string torsion",
        edited(ARM, (("muscle", "stiffness", "torsion"), "x")),
        f"{M}: stiffness.torsion: must be a number, got 'x'",
    ),
    (
        "string bending",
        edited(ARM, (("muscle", "stiffness", "bending"), "x")),
        f"{M}: stiffness.bending: must be a number, got 'x'",
    ),
    (
        "contraction not a mapping",
        edited(ARM, (("muscle", "contraction"), [1])),
        f"{M}: contraction: must be a mapping, got list",
    ),
    (
        "contraction unknown key",
        edited(ARM, (("muscle", "contraction", "order"), 5)),
        f"{M}: contraction.order: unknown key (allowed: coefficients, model, pressure_range, "
        "pressure_scale, source)",
    ),
    (
        "contraction without coefficients",
        edited(ARM, (("muscle", "contraction", "coefficients"), DELETE)),
        f"{M}: contraction.coefficients: required key is missing",
    ),
    (
        "contraction without range",
        edited(ARM, (("muscle", "contraction", "pressure_range"), DELETE)),
        f"{M}: contraction.pressure_range: required key is missing",
    ),
    (
        "unknown model",
        edited(ARM, (("muscle", "contraction", "model"), "spline")),
        f"{M}: contraction.model: unknown model 'spline' (supported: polynomial)",
    ),
    (
        "empty coefficients",
        edited(ARM, (("muscle", "contraction", "coefficients"), [])),
        f"{M}: contraction.coefficients: must be a non-empty list of numbers, got []",
    ),
    (
        "one coefficient",
        edited(ARM, (("muscle", "contraction", "coefficients"), 0.45)),
        f"{M}: contraction.coefficients: must be a non-empty list of numbers, got 0.45",
    ),
    (
        "string coefficient",
        edited(ARM, (("muscle", "contraction", "coefficients"), [0.45, "x"])),
        f"{M}: contraction.coefficients[1]: must be a number, got 'x'",
    ),
    (
        "short range",
        edited(ARM, (("muscle", "contraction", "pressure_range"), [0.0])),
        f"{M}: contraction.pressure_range: must be a list of 2 numbers, got [0.0]",
    ),
    (
        "string in range",
        edited(ARM, (("muscle", "contraction", "pressure_range"), [0.0, "max"])),
        f"{M}: contraction.pressure_range[1]: must be a number, got 'max'",
    ),
    (
        "empty range",
        edited(ARM, (("muscle", "contraction", "pressure_range"), [1e5, 1e5])),
        f"{M}: contraction.pressure_range: must be [p_min, p_max] with p_max > p_min, got [100000.0, "
        "100000.0]",
    ),
    (
        "reversed range",
        edited(ARM, (("muscle", "contraction", "pressure_range"), [3e5, 0.0])),
        f"{M}: contraction.pressure_range: must be [p_min, p_max] with p_max > p_min, got [300000.0, 0.0]",
    ),
    (
        "zero scale",
        edited(ARM, (("muscle", "contraction", "pressure_scale"), 0.0)),
        f"{M}: contraction.pressure_scale: must be > 0, got 0.0",
    ),
    (
        "string scale",
        edited(ARM, (("muscle", "contraction", "pressure_scale"), "x")),
        f"{M}: contraction.pressure_scale: must be a number, got 'x'",
    ),
    (
        "free length below zero",
        edited(ARM, (("muscle", "contraction", "coefficients"), [0.05, -0.1])),
        f"{M}: contraction.coefficients: free length must stay > 0 m on the pressure range (minimum -0.05 m)",
    ),
    (
        "free length reaching zero",
        edited(ARM, (("muscle", "contraction", "coefficients"), [0.5, -0.5])),
        f"{M}: contraction.coefficients: free length must stay > 0 m on the pressure range (minimum 0 m)",
    ),
    (
        "zero axial stiffness",
        edited(ARM, (("muscle", "axial_stiffness"), 0.0)),
        f"{M}: axial_stiffness: must be > 0, got 0.0",
    ),
    (
        "string axial stiffness",
        edited(ARM, (("muscle", "axial_stiffness"), "x")),
        f"{M}: axial_stiffness: must be a number, got 'x'",
    ),
    # tags
    ("tags not a mapping", edited(ARM, (("tags",), [1])), "arm.yaml: tags: must be a mapping, got list"),
    (
        "tags unknown key",
        edited(ARM, (("tags",), {"markers": [{"id": 1, "s": 0.0}], "family": "36h11"})),
        "arm.yaml: tags.family: unknown key (allowed: base, markers, offset)",
    ),
    (
        "tags without markers",
        edited(ARM, (("tags",), {"base": 1})),
        "arm.yaml: tags.markers: required key is missing",
    ),
    (
        "no markers",
        edited(ARM, (("tags",), {"markers": []})),
        "arm.yaml: tags.markers: must be a non-empty list",
    ),
    (
        "markers a mapping",
        edited(ARM, (("tags",), {"markers": {"id": 1, "s": 0.0}})),
        "arm.yaml: tags.markers: must be a non-empty list",
    ),
    (
        "marker not a mapping",
        edited(ARM, (("tags",), {"markers": [5]})),
        "arm.yaml: tags.markers[0]: must be a mapping, got int",
    ),
    (
        "marker unknown key",
        edited(ARM, (("tags",), {"markers": [{"id": 1, "s": 0.0, "size": 0.04}]})),
        "arm.yaml: tags.markers[0].size: unknown key (allowed: actuator, id, offset, s)",
    ),
    (
        "marker without id",
        edited(ARM, (("tags",), {"markers": [{"s": 0.0}]})),
        "arm.yaml: tags.markers[0].id: required key is missing",
    ),
    (
        "marker without s",
        edited(ARM, (("tags",), {"markers": [{"id": 1}]})),
        "arm.yaml: tags.markers[0].s: required key is missing",
    ),
    (
        "true id",
        edited(ARM, (("tags",), {"markers": [{"id": True, "s": 0.0}]})),
        f"arm.yaml: tags.markers[0].id: must be an integer in [0, {INT32_MAX}] (int32 tag id), got True",
    ),
    (
        "float id",
        edited(ARM, (("tags",), {"markers": [{"id": 1.0, "s": 0.0}]})),
        f"arm.yaml: tags.markers[0].id: must be an integer in [0, {INT32_MAX}] (int32 tag id), got 1.0",
    ),
    (
        "negative id",
        edited(ARM, (("tags",), {"markers": [{"id": -1, "s": 0.0}]})),
        f"arm.yaml: tags.markers[0].id: must be an integer in [0, {INT32_MAX}] (int32 tag id), got -1",
    ),
    (
        "id above int32",
        edited(ARM, (("tags",), {"markers": [{"id": 2**31, "s": 0.0}]})),
        f"arm.yaml: tags.markers[0].id: must be an integer in [0, {INT32_MAX}] (int32 tag id), got "
        "2147483648",
    ),
    (
        "duplicate id",
        edited(ARM, (("tags",), {"markers": [{"id": 4, "s": 0.0}, {"id": 4, "s": 0.5}]})),
        "arm.yaml: tags.markers[1].id: duplicate tag id 4",
    ),
    (
        "string s",
        edited(ARM, (("tags",), {"markers": [{"id": 4, "s": "tip"}]})),
        "arm.yaml: tags.markers[0].s: must be a number, got 'tip'",
    ),
    (
        "s above 1",
        edited(ARM, (("tags",), {"markers": [{"id": 4, "s": 1.5}]})),
        "arm.yaml: tags.markers[0].s: must be a normalised arc position in [0, 1], got 1.5",
    ),
    (
        "negative s",
        edited(ARM, (("tags",), {"markers": [{"id": 4, "s": -0.25}]})),
        "arm.yaml: tags.markers[0].s: must be a normalised arc position in [0, 1], got -0.25",
    ),
    (
        "unknown actuator",
        edited(ARM, (("tags",), {"markers": [{"id": 4, "actuator": "m9", "s": 0.5}]})),
        "arm.yaml: tags.markers[0].actuator: unknown actuator 'm9' (actuators: m1, m2, m3)",
    ),
    (
        "base not a marker",
        edited(ARM, (("tags",), {"base": 5, "markers": [{"id": 4, "s": 0.0}, {"id": 2, "s": 0.5}]})),
        "arm.yaml: tags.base: tag id 5 is not among the markers (ids: [2, 4])",
    ),
    (
        "base not at s = 0",
        edited(ARM, (("tags",), {"base": 2, "markers": [{"id": 4, "s": 0.0}, {"id": 2, "s": 0.5}]})),
        "arm.yaml: tags.base: the base tag 2 must be at s = 0, got s = 0.5",
    ),
    (
        "default mount not a mapping",
        edited(ARM, (("tags",), {"offset": [0.0], "markers": [{"id": 4, "s": 0.0}]})),
        "arm.yaml: tags.offset: must be a mapping, got list",
    ),
    (
        "mount unknown key",
        edited(
            ARM, (("tags",), {"offset": {"xyz": [0, 0, 0], "scale": 2}, "markers": [{"id": 4, "s": 0.0}]})
        ),
        "arm.yaml: tags.offset.scale: unknown key (allowed: rpy, xyz)",
    ),
    (
        "mount without xyz",
        edited(ARM, (("tags",), {"offset": {"rpy": [0, 0, 0]}, "markers": [{"id": 4, "s": 0.0}]})),
        "arm.yaml: tags.offset.xyz: required key is missing",
    ),
    (
        "mount short xyz",
        edited(ARM, (("tags",), {"markers": [{"id": 4, "s": 0.0, "offset": {"xyz": [0.0]}}]})),
        "arm.yaml: tags.markers[0].offset.xyz: must be a list of 3 numbers, got [0.0]",
    ),
    (
        "mount rpy a number",
        edited(
            ARM, (("tags",), {"markers": [{"id": 4, "s": 0.0, "offset": {"xyz": [0, 0, 0], "rpy": 0.5}}]})
        ),
        "arm.yaml: tags.markers[0].offset.rpy: must be a list of 3 numbers, got 0.5",
    ),
    (
        "mount rpy text",
        edited(
            ARM, (("tags",), {"markers": [{"id": 4, "s": 0.0, "offset": {"xyz": [0, 0, 0], "rpy": "abc"}}]})
        ),
        "arm.yaml: tags.markers[0].offset.rpy: must be a list of 3 numbers, got 'abc'",
    ),
    (
        "mount long rpy",
        edited(
            ARM,
            (
                ("tags",),
                {"markers": [{"id": 4, "s": 0.0, "offset": {"xyz": [0, 0, 0], "rpy": [0, 0, 0, 0]}}]},
            ),
        ),
        "arm.yaml: tags.markers[0].offset.rpy: must be a list of 3 numbers, got [0, 0, 0, 0]",
    ),
    (
        "mount rpy in degrees",
        edited(
            ARM,
            (
                ("tags",),
                {"markers": [{"id": 4, "s": 0.0, "offset": {"xyz": [0, 0, 0], "rpy": [0, 0, 13.0]}}]},
            ),
        ),
        "arm.yaml: tags.markers[0].offset.rpy[2]: must be in radians (|angle| <= 4 pi), got 13.0: degrees?",
    ),
    (
        "mount rpy a string",
        edited(
            ARM,
            (("tags",), {"markers": [{"id": 4, "s": 0.0, "offset": {"xyz": [0, 0, 0], "rpy": [0, "x", 0]}}]}),
        ),
        "arm.yaml: tags.markers[0].offset.rpy[1]: must be a number, got 'x'",
    ),
    (
        "mount xyz a string",
        edited(ARM, (("tags",), {"markers": [{"id": 4, "s": 0.0, "offset": {"xyz": [0, 0, "x"]}}]})),
        "arm.yaml: tags.markers[0].offset.xyz[2]: must be a number, got 'x'",
    ),
]


@pytest.mark.parametrize("label, d, want", ARM_ERRORS, ids=[e[0] for e in ARM_ERRORS])
def test_every_arm_error_names_file_field_and_problem(label, d, want):
    assert message(arm_from_dict, d, "arm.yaml") == want


def test_errors_of_a_mapping_without_a_source_name_the_dict():
    assert (
        message(arm_from_dict, edited(ARM, (("name",), "")))
        == "<dict>: name: must be a non-empty string, got ''"
    )
    assert (
        message(muscle_from_dict, edited(HAND_MUSCLE, (("axial_stiffness",), -1.0)))
        == "<inline>: axial_stiffness: must be > 0, got -1.0"
    )


def test_muscle_errors_name_the_muscle_file():
    assert message(muscle_from_dict, [1], "m.yaml") == "m.yaml: muscle: must be a mapping, got list"
    assert (
        message(muscle_from_dict, edited(HAND_MUSCLE, ((3,), "x")), "m.yaml")
        == f"m.yaml: 3: unknown key 3 (int: keys are names) (allowed: {ALLOWED_MUSCLE})"
    )


def test_a_not_monotonic_polynomial_is_refused_with_the_contractions_reason():
    coefficients, p_range = [0.45, 0.05, -0.2], [0.0, 1.0]
    with pytest.raises(ValueError) as direct:  # the contraction model's own words
        ContractionModel(tuple(coefficients), tuple(p_range), 1.0)
    d = edited(
        HAND_MUSCLE,
        (("contraction", "coefficients"), coefficients),
        (("contraction", "pressure_range"), p_range),
        (("contraction", "pressure_scale"), 1.0),
    )
    assert message(muscle_from_dict, d, "m.yaml") == f"m.yaml: contraction.coefficients: {direct.value}"
    assert "not monotonic" in str(direct.value)


SECTION_ERRORS = [
    (
        "one section",
        edited(TWO, (("sections",), TWO["sections"][:1])),
        "two.yaml: sections: must be a list of 2 or more sections (a one-section arm uses the "
        "single-section form: muscle and actuators at the top level)",
    ),
    (
        "sections a mapping",
        edited(TWO, (("sections",), {"a": 1, "b": 2, "c": 3})),
        "two.yaml: sections: must be a list of 2 or more sections (a one-section arm uses the "
        "single-section form: muscle and actuators at the top level)",
    ),
    (
        "section not a mapping",
        edited(TWO, (("sections", 1), "upper")),
        "two.yaml: sections[1]: must be a mapping, got str",
    ),
    (
        "section unknown key",
        edited(TWO, (("sections", 1, "mass"), 0.1)),
        "two.yaml: sections[1].mass: unknown key "
        "(allowed: actuators, description, link, link_mass, muscle, name)",
    ),
    (
        "section without name",
        edited(TWO, (("sections", 1, "name"), DELETE)),
        "two.yaml: sections[1].name: required key is missing",
    ),
    (
        "section without muscle",
        edited(TWO, (("sections", 1, "muscle"), DELETE)),
        "two.yaml: sections[1].muscle: required key is missing",
    ),
    (
        "section without actuators",
        edited(TWO, (("sections", 1, "actuators"), DELETE)),
        "two.yaml: sections[1].actuators: required key is missing",
    ),
    (
        "section name",
        edited(TWO, (("sections", 1, "name"), "up per")),
        "two.yaml: sections[1].name: must be a ROS name token ([A-Za-z][A-Za-z0-9_]*), got 'up per'",
    ),
    (
        "section name a number",
        edited(TWO, (("sections", 1, "name"), 2)),
        "two.yaml: sections[1].name: must be a ROS name token ([A-Za-z][A-Za-z0-9_]*), got 2",
    ),
    (
        "duplicate section",
        edited(TWO, (("sections", 1, "name"), "lower")),
        "two.yaml: sections[1].name: duplicate section name 'lower'",
    ),
    (
        "section muscle",
        edited(TWO, (("sections", 1, "muscle", "stiffness", "axial"), 0.0)),
        "two.yaml (sections[1].muscle): stiffness.axial: must be > 0, got 0.0",
    ),
    (
        "section muscle a number",
        edited(TWO, (("sections", 1, "muscle"), 1)),
        "two.yaml: sections[1].muscle: must be a path or a mapping, got 1",
    ),
    (
        "section actuators empty",
        edited(TWO, (("sections", 1, "actuators"), [])),
        "two.yaml: sections[1].actuators: must be a non-empty list",
    ),
    (
        "section actuator",
        edited(TWO, (("sections", 1, "actuators", 0, "radius"), -1.0)),
        "two.yaml: sections[1].actuators[0].radius: must be >= 0.0, got -1.0",
    ),
    (
        "actuator name taken in another section",
        edited(TWO, (("sections", 1, "actuators", 0, "name"), "a2")),
        "two.yaml: sections[1].actuators[0].name: duplicate actuator name 'a2' (names are unique across "
        "the arm)",
    ),
    (
        "link not a mapping",
        edited(TWO, (("sections", 1, "link"), 0.02)),
        "two.yaml: sections[1].link: must be a mapping, got float",
    ),
    (
        "link rpy in degrees",
        edited(TWO, (("sections", 1, "link", "rpy"), [0, 0, 60])),
        "two.yaml: sections[1].link.rpy[2]: must be in radians (|angle| <= 4 pi), got 60.0: degrees?",
    ),
    (
        "with a muscle",
        edited(TWO, (("muscle",), copy.deepcopy(HAND_MUSCLE))),
        "two.yaml: muscle: not allowed with sections: (each section gives its own muscle and actuators)",
    ),
    (
        "with actuators",
        edited(TWO, (("actuators",), [])),
        "two.yaml: actuators: not allowed with sections: (each section gives its own muscle and actuators)",
    ),
    (
        "unknown key",
        edited(TWO, (("colour",), "red")),
        "two.yaml: colour: unknown key (allowed: description, mass, name, sections, tags, tip_mass)",
    ),
    ("without a name", edited(TWO, (("name",), DELETE)), "two.yaml: name: required key is missing"),
]


@pytest.mark.parametrize("label, d, want", SECTION_ERRORS, ids=[e[0] for e in SECTION_ERRORS])
def test_every_section_error_names_file_field_and_problem(label, d, want):
    assert message(arm_from_dict, d, "two.yaml") == want


# ------------------------------------------------------------------ files


MUSCLE_YAML = """\
name: file_muscle
stiffness: {axial: 1.0, shear: 10.0, torsion: 0.0, bending: 1.0e-4}
contraction:
  coefficients: [0.45, -0.1]
  pressure_range: [0.0, 300000.0]
  pressure_scale: 300000.0
"""

ARM_YAML = """\
name: file_arm
muscle: {muscle}
actuators:
  - {{name: m1, radius: 0.02, angle: 0.0}}
"""


def test_an_arm_file_and_its_muscle_relative_to_it(tmp_path, monkeypatch):
    (tmp_path / "arms").mkdir()
    (tmp_path / "muscle.yaml").write_text(MUSCLE_YAML)
    arm_file = tmp_path / "arms" / "a.yaml"
    arm_file.write_text(ARM_YAML.format(muscle="../muscle.yaml"))
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")  # from here ../muscle.yaml is not the muscle
    arm = load_arm(arm_file)
    assert (arm.name, arm.source) == ("file_arm", str(arm_file))
    assert (
        arm.muscle.name == "file_muscle" and Path(arm.muscle.source) == tmp_path / "arms" / "../muscle.yaml"
    )
    m = load_muscle(tmp_path / "muscle.yaml")
    assert (m.name, m.source) == ("file_muscle", str(tmp_path / "muscle.yaml"))


def test_section_muscle_paths_are_relative_to_the_arm_file(tmp_path, monkeypatch):
    (tmp_path / "arms").mkdir()
    (tmp_path / "muscle.yaml").write_text(MUSCLE_YAML)
    arm_file = tmp_path / "arms" / "two.yaml"
    arm_file.write_text(
        "name: two\nsections:\n"
        "  - {name: lower, muscle: ../muscle.yaml, actuators: [{name: a1, radius: 0.02, angle: 0.0}]}\n"
        "  - {name: upper, muscle: ../muscle.yaml, actuators: [{name: b1, radius: 0.02, angle: 0.0}]}\n"
    )
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    arm = load_arm(arm_file)
    assert [(s.name, s.muscle.name) for s in arm.chain] == [
        ("lower", "file_muscle"),
        ("upper", "file_muscle"),
    ]
    assert Path(arm.chain[1].muscle.source) == tmp_path / "arms" / "../muscle.yaml"


def test_a_muscle_path_of_a_mapping_is_relative_to_the_working_directory(tmp_path, monkeypatch):
    (tmp_path / "muscle.yaml").write_text(MUSCLE_YAML)
    monkeypatch.chdir(tmp_path)
    arm = arm_from_dict(edited(ARM, (("muscle",), "muscle.yaml")))
    assert arm.muscle.name == "file_muscle" and arm.muscle.source == "muscle.yaml"


def test_a_missing_muscle_file_names_the_arm_and_the_path(tmp_path):
    want = f"arm.yaml: muscle: file {str(tmp_path / 'nowhere.yaml')!r} does not exist"
    assert message(arm_from_dict, edited(ARM, (("muscle",), "nowhere.yaml")), "arm.yaml", tmp_path) == want


def test_an_unresolvable_muscle_reference_names_the_arm_and_the_field():
    msg = message(arm_from_dict, edited(ARM, (("muscle",), "package://no_such_pkg/m.yaml")), "arm.yaml")
    assert msg.startswith("arm.yaml: muscle: ROS package 'no_such_pkg' is not installed (")


def test_unreadable_and_undecodable_files(tmp_path):
    missing = tmp_path / "missing.yaml"
    assert message(load_arm, missing) == f"{missing}: <file>: cannot be read: No such file or directory"
    latin = tmp_path / "latin.yaml"
    latin.write_bytes(b"name: a\n# caf\xe9\n")
    assert (
        message(load_muscle, latin) == f"{latin}: <file>: is not UTF-8 text (byte 0xe9 at offset 13, line 2)"
    )
    first = tmp_path / "first.yaml"
    first.write_bytes(b"\xff")
    assert message(load_arm, first) == f"{first}: <file>: is not UTF-8 text (byte 0xff at offset 0, line 1)"
    broken = tmp_path / "broken.yaml"
    broken.write_text("name: [unclosed\n")
    msg = message(load_arm, broken)
    assert msg.startswith(f"{broken}: <file>: is not valid YAML: ") and "flow sequence" in msg


# ------------------------------------------------------------------ looking configs up


def fake_install(prefix: Path, files=()) -> Path:
    """A real ament install of a package named cctm_model under ``prefix``: its index marker
    and share directory, with ``files`` (paths inside share/cctm_model) written empty."""
    index = prefix / "share" / "ament_index" / "resource_index" / "packages"
    index.mkdir(parents=True)
    (index / "cctm_model").write_text("")
    share = prefix / "share" / "cctm_model"
    share.mkdir(parents=True)
    for f in files:
        (share / f).parent.mkdir(parents=True, exist_ok=True)
        (share / f).write_text("")
    return share


def test_installed_configs_lists_the_yaml_files_of_each_kind(tmp_path, monkeypatch):
    share = fake_install(
        tmp_path,
        [
            "config/arms/b.yaml",
            "config/arms/a.yaml",
            "config/arms/notes.txt",
            "config/muscle.yaml",
            "config/soft.yaml",
        ],
    )
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path))
    assert package_share("cctm_model") == share
    assert installed_configs() == ["a", "b"]
    assert installed_configs("muscle") == ["muscle", "soft"]


def test_an_install_without_configs_says_none_are_installed(tmp_path, monkeypatch):
    share = fake_install(tmp_path)
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    assert installed_configs() == []
    assert message(resolve_config, "helical_50mm") == (
        "helical_50mm: <file>: no file of this name and no installed arm config 'helical_50mm' in "
        f"{share / 'config' / 'arms'} (installed: none)"
    )


def test_an_unknown_name_lists_the_installed_arms(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    share = package_share("cctm_model")
    names = ", ".join(
        sorted(p.stem for p in ARMS.glob("*.yaml"))
    )  # the repository's arms, installed by make build
    assert message(resolve_config, "helical_5mm") == (
        "helical_5mm: <file>: no file of this name and no installed arm config 'helical_5mm' in "
        f"{share / 'config' / 'arms'} (installed: {names})"
    )


def test_bare_names_find_the_installed_configs_of_their_kind(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    share = package_share("cctm_model")
    assert resolve_config("helical_50mm") == share / "config" / "arms" / "helical_50mm.yaml"
    assert resolve_config("muscle", "muscle") == share / "config" / "muscle.yaml"
    assert load_arm("spatial_50mm").source == str(share / "config" / "arms" / "spatial_50mm.yaml")
    assert load_muscle("muscle").source == str(share / "config" / "muscle.yaml")
    assert resolve_config("package://cctm_model/config/muscle.yaml") == share / "config" / "muscle.yaml"


def test_paths_stay_paths(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "helical_50mm").write_text("")
    assert resolve_config("helical_50mm") == Path("helical_50mm")  # a file of that name wins
    assert resolve_config("nowhere/a.yaml") == Path("nowhere/a.yaml")  # not a name: returned as it is
    assert resolve_config("a.yaml", "muscle", "/x") == Path("/x/a.yaml")
    assert resolve_config("/y/a.yaml", "muscle", "/x") == Path("/y/a.yaml")
    assert resolve_config(Path("spatial_50mm")) == Path("spatial_50mm")
    assert resolve_config(Path("a.yaml"), "arm", "/x") == Path("/x/a.yaml")
    assert resolve_config(Path("/y/a.yaml"), "arm", "/x") == Path("/y/a.yaml")


def test_bad_references():
    with pytest.raises(ValueError) as err:
        resolve_config("a", "urdf")
    assert str(err.value) == "kind must be one of arm, muscle, got 'urdf'"
    assert (
        message(resolve_config, 5)
        == "5: <file>: must be a path, package://<package>/<path> or a name, got int"
    )
    form = "must be package://<package>/<path inside its share directory>"
    for ref in ("package://cctm_model", "package://cctm_model//", "package:///config/muscle.yaml"):
        assert message(resolve_config, ref) == f"{ref}: <file>: {form}"
    share = package_share("cctm_model")
    assert (
        message(resolve_config, "package://cctm_model/X")
        == f"package://cctm_model/X: <file>: {share / 'X'} does not exist"
    )


def test_an_unknown_package_names_the_index_it_searched(tmp_path, monkeypatch):
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path))
    with pytest.raises(LookupError) as err:
        package_share("no_such_pkg")
    assert str(err.value) == f"ROS package 'no_such_pkg' is not installed (AMENT_PREFIX_PATH={tmp_path})"
    assert message(resolve_config, "package://no_such_pkg/a.yaml") == (
        "package://no_such_pkg/a.yaml: <file>: ROS package 'no_such_pkg' is not installed "
        f"(AMENT_PREFIX_PATH={tmp_path})"
    )


def test_without_an_index_a_name_says_what_is_missing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    hint = "AMENT_PREFIX_PATH is not set; source env.sh or install/setup.bash"
    with pytest.raises(LookupError) as err:
        package_share("cctm_model")
    assert str(err.value) == f"ROS package 'cctm_model' is not installed ({hint})"
    assert installed_configs() == []
    assert (
        message(resolve_config, "helical_50mm")
        == "helical_50mm: <file>: no file of this name, and no installed arm config: ROS package "
        f"'cctm_model' is not installed ({hint})"
    )


def test_without_ament_index_python_the_lookup_says_so(monkeypatch):
    monkeypatch.setitem(sys.modules, "ament_index_python.packages", None)  # as if not installed
    with pytest.raises(LookupError) as err:
        package_share("cctm_model")
    assert str(err.value) == "ament_index_python is not installed (it finds installed ROS packages)"


# ------------------------------------------------------------------ calibration parameters


def hand_muscle():
    return muscle_from_dict(copy.deepcopy(HAND_MUSCLE), "m.yaml")


def test_muscle_parameters_are_the_stiffness_and_the_axial_stiffness():
    assert muscle_parameters(hand_muscle()) == {
        "bending": 2e-4,
        "shear": 0.25,
        "torsion": 0.0,
        "length_scale": 1.0,
        "axial_stiffness": 0.75,
    }


def test_muscle_with_parameters_replaces_what_it_is_given():
    m = hand_muscle()
    new = muscle_with_parameters(
        m,
        {"bending": 3e-4, "shear": 2, "torsion": 0.0, "length_scale": 2.0, "axial_stiffness": 500},
        name="fitted",
    )
    assert new.name == "fitted" and new.source == "m.yaml"
    assert new.stiffness == Stiffness(axial=0.5, shear=2.0, torsion=0.0, bending=3e-4)
    assert (
        type(new.stiffness.shear) is float
        and type(new.axial_stiffness) is float
        and new.axial_stiffness == 500.0
    )
    c = new.contraction
    assert (c.coefficients, c.pressure_range, c.pressure_scale, c.source) == (
        (0.9, -0.2),
        (0.0, 300000.0),
        300000.0,
        "by hand",
    )


def test_muscle_with_parameters_keeps_what_it_is_not_given():
    m = hand_muscle()
    same = muscle_with_parameters(m, {})
    assert same == m
    torsion = muscle_with_parameters(m, {"torsion": 0.5})
    assert torsion.name == "hand_muscle" and torsion.stiffness == Stiffness(
        axial=0.5, shear=0.25, torsion=0.5, bending=2e-4
    )
    assert torsion.contraction == m.contraction and torsion.axial_stiffness == 0.75


BAD_PARAMETERS = [
    (
        {"foo": 1.0, "bending": 1.0, "bar": 2.0},
        "unknown muscle parameter(s) 'foo', 'bar' (choose from bending, shear, torsion, length_scale, "
        "axial_stiffness)",
    ),
    ({"bending": 0.0}, "bending must be finite and > 0, got 0.0"),
    ({"shear": math.nan}, "shear must be finite and > 0, got nan"),
    ({"length_scale": math.inf}, "length_scale must be finite and > 0, got inf"),
    ({"axial_stiffness": -1.0}, "axial_stiffness must be finite and > 0, got -1.0"),
    ({"torsion": -0.5}, "torsion must be finite and >= 0, got -0.5"),
    ({"torsion": math.inf}, "torsion must be finite and >= 0, got inf"),
]


@pytest.mark.parametrize("values, want", BAD_PARAMETERS, ids=[str(v) for v, _ in BAD_PARAMETERS])
def test_bad_muscle_parameters_are_refused_by_name(values, want):
    with pytest.raises(ValueError) as err:
        muscle_with_parameters(hand_muscle(), values)
    assert str(err.value) == want
