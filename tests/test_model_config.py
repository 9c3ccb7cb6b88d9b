"""Config validation: each kind of bad file gives an error naming the file, the field and the problem."""

import math
import textwrap

import numpy as np
import pytest
from helpers import ARM_FILES, CONFIG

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
    ("bad name", GOOD_ARM.replace("name: m2", "name: 'm 2'"), "actuators[1].name", "identifier"),
    ("string radius", GOOD_ARM.replace("radius: 0.0254, angle: 0.0", "radius: wide, angle: 0.0"), "actuators[0].radius", "must be a number"),
    ("negative radius", GOOD_ARM.replace("radius: 0.0254, angle: 0.0", "radius: -0.01, angle: 0.0"), "actuators[0].radius", ">= 0"),
    ("degrees", GOOD_ARM.replace("angle: 2.0944,", "angle: 120,"), "actuators[1].angle", "degrees?"),
    ("helix too steep", GOOD_ARM.replace("helix_angle: 0.2618", "helix_angle: 15"), "actuators[1].helix_angle", "pi/2"),
    ("mixed forms", GOOD_ARM.replace("rpy: [0.0, 0.0, 0.0]", "angle: 1.0"), "actuators[2]", "either"),
    ("short xyz", GOOD_ARM.replace("[0.0, -0.0127, -0.022]", "[0.0, 1.0]"), "actuators[2].xyz", "list of 3"),
    ("nan", GOOD_ARM.replace("radius: 0.0254, angle: 0.0", "radius: .nan, angle: 0.0"), "actuators[0].radius", "finite"),
    ("no position", GOOD_ARM.replace("{name: m1, radius: 0.0254, angle: 0.0}", "{name: m1}"), "actuators[0]", "needs a position"),
    ("missing muscle file", GOOD_ARM.replace(str(MUSCLE), "nowhere.yaml"), "muscle", "does not exist"),
    ("not yaml", "name: [unclosed\n", "<file>", "not valid YAML"),
    ("not a mapping", "- 1\n- 2\n", "arm", "must be a mapping"),
]


@pytest.mark.parametrize("label, text, field, problem", BAD_ARMS, ids=[b[0] for b in BAD_ARMS])
def test_bad_arm_files(tmp_path, label, text, field, problem):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        ArmModel.from_yaml(path)
    msg = str(err.value)
    assert str(path) in msg and field in msg and problem in msg, msg


BAD_MUSCLES = [
    ("missing stiffness", GOOD_MUSCLE.split("contraction:")[0].replace("stiffness: {axial: 1.0, shear: 10.0, torsion: 0.0, bending: 1.0e-4}\n", "") + "contraction:" + GOOD_MUSCLE.split("contraction:")[1], "stiffness", "required"),
    ("negative bending", GOOD_MUSCLE.replace("bending: 1.0e-4", "bending: -1.0"), "stiffness.bending", ">= 0"),
    ("zero axial", GOOD_MUSCLE.replace("axial: 1.0", "axial: 0.0"), "stiffness.axial", "> 0"),
    ("missing shear", GOOD_MUSCLE.replace("shear: 10.0, ", ""), "stiffness.shear", "required"),
    ("reversed range", GOOD_MUSCLE.replace("[0.0, 380000.0]", "[380000.0, 0.0]"), "contraction.pressure_range", "p_max > p_min"),
    ("not monotonic", GOOD_MUSCLE.replace("[0.45, -0.1]", "[0.45, 0.05, -0.2]"), "contraction.coefficients", "not monotonic"),
    ("negative length", GOOD_MUSCLE.replace("[0.45, -0.1]", "[0.05, -0.1]"), "contraction.coefficients", "> 0 m"),
    ("unknown model", GOOD_MUSCLE.replace("  pressure_scale", "  model: spline\n  pressure_scale"), "contraction.model", "unknown model"),
    ("empty coefficients", GOOD_MUSCLE.replace("[0.45, -0.1]", "[]"), "contraction.coefficients", "non-empty"),
    ("string coefficient", GOOD_MUSCLE.replace("[0.45, -0.1]", "[0.45, x]"), "contraction.coefficients[1]", "number"),
]


@pytest.mark.parametrize("label, text, field, problem", BAD_MUSCLES, ids=[b[0] for b in BAD_MUSCLES])
def test_bad_muscle_files(tmp_path, label, text, field, problem):
    muscle = write(tmp_path, text, "muscle.yaml")
    arm = write(tmp_path, GOOD_ARM.replace(str(MUSCLE), "muscle.yaml"))
    with pytest.raises(ConfigError) as err:
        ArmModel.from_yaml(arm)
    msg = str(err.value)
    assert str(muscle) in msg and field in msg and problem in msg, msg


def test_unreadable_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot be read"):
        ArmModel.from_yaml(tmp_path / "missing.yaml")
