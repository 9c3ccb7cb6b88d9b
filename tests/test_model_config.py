"""Config validation: each kind of bad file gives an error naming the file, the field and the problem."""

import math
import textwrap

import numpy as np
import pytest
from helpers import ARM_FILES, ARMS, CONFIG

from cctm_model import ArmModel, ConfigError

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
