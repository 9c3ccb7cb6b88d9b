"""Multi-section arms: config, section twists, products of exponentials, backbone, tags.

Checked against constructions made here, independently of the core: each section's own
single-section ArmModel (built from a plain single-section dict), scipy's expm of the
hand-written hat matrix, and links written out as rotation matrices.
"""

import math
import textwrap

import numpy as np
import pytest
from helpers import ARM_FILES, ARMS, CONFIG, MULTI_SECTION_ARM_FILES, hat, linear_muscle, transform
from scipy.linalg import expm

from cctm_model import Arm, ArmModel, ConfigError
from cctm_model.arm.multi_section import MultiSectionArmModel, MultiSectionError

MUSCLE = (CONFIG / "muscle.yaml").resolve()
TWO = ARMS / "two_section_spatial.yaml"
THIRD = 2.0943951023931953


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def spatial(prefix, first):
    return [{"name": f"{prefix}{first + i}", "radius": 0.0254, "angle": i * THIRD} for i in range(3)]


def three_sections():
    """Three sections, each with another muscle (bending stiffness), links with rotation and offset."""
    return {
        "name": "three",
        "sections": [
            {
                "name": "a",
                "muscle": linear_muscle(bending=1e-4),
                "actuators": spatial("m", 1),
                "link": {"xyz": [0.0, 0.01, -0.02], "rpy": [0.0, 0.1, 0.0]},
            },
            {
                "name": "b",
                "muscle": linear_muscle(bending=2e-4),
                "actuators": spatial("m", 4),
                "link": {"xyz": [0.03, 0.0, 0.0], "rpy": [0.3, 0.0, 0.0]},
            },
            {
                "name": "c",
                "muscle": linear_muscle(bending=0.5e-4),
                "actuators": spatial("m", 7),
                "link": {"xyz": [0.0, 0.0, 0.01], "rpy": [0.0, 0.0, 0.2]},
            },
        ],
    }


# Links of three_sections(), written out: rpy (0, 0.1, 0) is a rotation about y, etc.
def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


THREE_LINKS = [
    transform(rot_y(0.1), (0.0, 0.01, -0.02)),
    transform(rot_x(0.3), (0.03, 0.0, 0.0)),
    transform(rot_z(0.2), (0.0, 0.0, 0.01)),
]


def section_alone(d, k):
    """Section k of a multi-section dict as a single-section arm of its own."""
    sec = d["sections"][k]
    return ArmModel.from_dict({"name": sec["name"], "muscle": sec["muscle"], "actuators": sec["actuators"]})


def product(links, twists):
    """L_0 expm(hat xi_0) L_1 expm(hat xi_1) ... by scipy."""
    g = np.eye(4)
    for L, xi in zip(links, twists):
        g = g @ L @ expm(hat(xi))
    return g


def random_pressures(arm, rng, n=None):
    lo, hi = arm.pressure_limits
    return rng.uniform(lo, hi, (arm.n_actuators,) if n is None else (n, arm.n_actuators))


# ------------------------------------------------------------------------------- config


def test_two_section_example_loads():
    arm = ArmModel.from_yaml(TWO)
    assert MULTI_SECTION_ARM_FILES == [TWO]
    # its own class, composed of its sections: both kinds are Arms, neither is the other
    assert isinstance(arm, MultiSectionArmModel) and isinstance(arm, Arm) and not isinstance(arm, ArmModel)
    assert [s.name for s in arm.sections] == ["lower", "upper"] and arm.n_sections == 2
    assert [s.actuator_names for s in arm.sections] == [["m1", "m2", "m3"], ["m4", "m5", "m6"]]
    assert arm.actuator_names == ["m1", "m2", "m3", "m4", "m5", "m6"] and arm.n_actuators == 6
    assert [s.start for s in arm.sections] == [0, 3] and arm.sections[1].slice == slice(3, 6)
    np.testing.assert_array_equal(arm.sections[0].link, np.eye(4))
    np.testing.assert_allclose(
        arm.sections[1].link, transform(rot_x(math.pi / 3), (0.02, 0.0, 0.0)), atol=1e-15
    )
    assert arm.pressure_limits == (0.0, 380000.0)
    # Each section is the paper's spatial arm: the same A and D.
    spatial50 = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    for s in arm.sections:
        np.testing.assert_allclose(s.A, spatial50.A, rtol=1e-12, atol=1e-18)
        np.testing.assert_allclose(s.D, spatial50.D, rtol=1e-12, atol=1e-18)
        assert s.contraction == spatial50.contraction


def test_every_single_section_arm_is_one_section():
    for path in ARM_FILES:
        arm = ArmModel.from_yaml(path)
        assert type(arm) is ArmModel and arm.spec.chain == () and arm.n_sections == 1, path
        (sec,) = arm.sections
        assert sec.name == arm.name and sec.model is arm and sec.actuator_names == arm.actuator_names
        np.testing.assert_array_equal(sec.link, np.eye(4))
        np.testing.assert_array_equal(arm.links, np.eye(4)[None])


def write(tmp_path, text, name="arm.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


SECTIONS = f"""\
name: two
sections:
  - name: lower
    muscle: {MUSCLE}
    actuators:
      - {{name: m1, radius: 0.0254, angle: 0.0}}
      - {{name: m2, radius: 0.0254, angle: 3.14159}}
  - name: upper
    muscle: {MUSCLE}
    link: {{xyz: [0.01, 0.0, 0.0]}}
    actuators:
      - {{name: m3, radius: 0.0254, angle: 0.0}}
      - {{name: m4, radius: 0.0254, angle: 3.14159}}
"""


def test_link_defaults_to_identity_and_rpy_to_zero(tmp_path):
    arm = ArmModel.from_yaml(write(tmp_path, SECTIONS))
    np.testing.assert_array_equal(arm.links[0], np.eye(4))
    np.testing.assert_array_equal(arm.links[1], transform(np.eye(3), (0.01, 0.0, 0.0)))


@pytest.mark.parametrize(
    "label, edit, field, problem",
    [
        (
            "duplicate actuator across sections",
            ("name: m3,", "name: m1,"),
            "sections[1].actuators[0].name",
            "duplicate actuator name 'm1' (names are unique across the arm)",
        ),
        (
            "duplicate section",
            ("name: upper", "name: lower"),
            "sections[1].name",
            "duplicate section name 'lower'",
        ),
        (
            "bad section name",
            ("name: upper", "name: 'up per'"),
            "sections[1].name",
            "must be a ROS name token",
        ),
        (
            "link in degrees",
            ("xyz: [0.01, 0.0, 0.0]}", "xyz: [0.01, 0.0, 0.0], rpy: [0.0, 90.0, 0.0]}"),
            "sections[1].link.rpy[1]",
            "degrees?",
        ),
        (
            "link without xyz",
            ("{xyz: [0.01, 0.0, 0.0]}", "{rpy: [0.0, 0.0, 0.0]}"),
            "sections[1].link.xyz",
            "required key is missing",
        ),
        (
            "link not a mapping",
            ("{xyz: [0.01, 0.0, 0.0]}", "[0.01, 0.0, 0.0]"),
            "sections[1].link",
            "must be a mapping",
        ),
        ("unknown section key", ("    link:", "    joint: 1\n    link:"), "sections[1].joint", "unknown key"),
        (
            "missing muscle",
            (f"    muscle: {MUSCLE}\n    link:", "    link:"),
            "sections[1].muscle",
            "required key is missing",
        ),
        (
            "missing muscle file",
            (f"    muscle: {MUSCLE}\n    link:", "    muscle: nowhere.yaml\n    link:"),
            "sections[1].muscle",
            "does not exist",
        ),
        (
            "no actuators",
            (
                "      - {name: m3, radius: 0.0254, angle: 0.0}\n"
                "      - {name: m4, radius: 0.0254, angle: 3.14159}\n",
                "      []\n",
            ),
            "sections[1].actuators",
            "must be a non-empty list",
        ),
        (
            "top-level muscle too",
            ("sections:", f"muscle: {MUSCLE}\nsections:"),
            "muscle",
            "not allowed with sections:",
        ),
        (
            "top-level actuators too",
            ("sections:", "actuators: []\nsections:"),
            "actuators",
            "not allowed with sections:",
        ),
    ],
)
def test_bad_section_files(tmp_path, label, edit, field, problem):
    text = SECTIONS.replace(*edit)
    assert text != SECTIONS, label
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        ArmModel.from_yaml(path)
    assert err.value.source == str(path) and err.value.field == field, (label, str(err.value))
    assert problem in err.value.problem, (label, str(err.value))


def test_one_section_list_is_refused(tmp_path):
    one = SECTIONS[: SECTIONS.index("  - name: upper")]
    with pytest.raises(
        ConfigError,
        match=r"sections: must be a list of 2 or more sections "
        r"\(a one-section arm uses the single-section form",
    ):
        ArmModel.from_yaml(write(tmp_path, one))


TAGS = """\
tags:
  base: 6
  markers:
    - {id: 6, actuator: m1, s: 0.0}
    - {id: 7, actuator: m3, s: 1.5}
    - {id: 8, s: 2.0}
"""


def test_tag_arc_positions_are_whole_arm(tmp_path):
    arm = ArmModel.from_yaml(write(tmp_path, SECTIONS + TAGS))
    assert [m.s for m in arm.tags.markers] == [0.0, 1.5, 2.0]
    for bad, field, problem in [
        (
            "{id: 7, actuator: m3, s: 0.5}",
            "tags.markers[1].s",
            "actuator 'm3' is in section 1 (from 0), whose whole-arm arc positions are [1, 2]; got 0.5",
        ),
        (
            "{id: 7, actuator: m1, s: 1.5}",
            "tags.markers[1].s",
            "actuator 'm1' is in section 0 (from 0), whose whole-arm arc positions are [0, 1]; got 1.5",
        ),
        (
            "{id: 7, s: 2.5}",
            "tags.markers[1].s",
            "must be a whole-arm arc position in [0, 2] (2 sections), got 2.5",
        ),
    ]:
        with pytest.raises(ConfigError) as err:
            ArmModel.from_yaml(write(tmp_path, SECTIONS + TAGS.replace("{id: 7, actuator: m3, s: 1.5}", bad)))
        assert (err.value.field, err.value.problem) == (field, problem)


# ------------------------------------------------------------------------------- model


def test_section_twists_are_each_sections_own_model():
    d = three_sections()
    arm = ArmModel.from_dict(d)
    alone = [section_alone(d, k) for k in range(3)]
    rng = np.random.default_rng(1)
    P = random_pressures(arm, rng, 7)
    X = arm.section_twists(P)
    assert X.shape == (7, 3, 6)
    for k, model in enumerate(alone):
        np.testing.assert_allclose(
            X[:, k], model.equilibrium_twist(P[:, 3 * k : 3 * k + 3]), rtol=1e-13, atol=1e-15
        )
        np.testing.assert_allclose(arm.section_twists(P[0])[k], X[0, k], rtol=1e-14, atol=1e-15)
    # The muscles differ, so the same pressures bend the sections differently.
    same = np.tile(P[0, :3], 3)
    Xs = arm.section_twists(same)
    assert abs(Xs[0, 5]) > 0 and not np.allclose(Xs[0], Xs[1])
    np.testing.assert_allclose(
        arm.free_lengths(P),
        np.concatenate([m.free_lengths(P[:, 3 * k : 3 * k + 3]) for k, m in enumerate(alone)], axis=1),
    )
    np.testing.assert_allclose(
        arm.section_twists_from_lengths(arm.free_lengths(P)), X, rtol=1e-13, atol=1e-15
    )


def test_tip_pose_is_the_product_of_exponentials():
    for d, links in [
        (three_sections(), THREE_LINKS),
        (None, [np.eye(4), transform(rot_x(math.pi / 3), (0.02, 0.0, 0.0))]),
    ]:
        arm = ArmModel.from_dict(d) if d else ArmModel.from_yaml(TWO)
        alone = (
            [section_alone(d, k) for k in range(3)]
            if d
            else [ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")] * 2
        )
        rng = np.random.default_rng(2)
        P = random_pressures(arm, rng, 5)
        tips = arm.tip_pose_for_pressures(P)
        assert tips.shape == (5, 4, 4)
        for p, tip in zip(P, tips):
            xis = [m.equilibrium_twist(p[3 * k : 3 * k + 3]) for k, m in enumerate(alone)]
            expected = product(links, xis)
            np.testing.assert_allclose(tip, expected, atol=1e-12)
            np.testing.assert_allclose(arm.tip_pose_for_pressures(p), expected, atol=1e-12)
            np.testing.assert_allclose(arm.tip_pose(arm.section_twists(p)), expected, atol=1e-12)
            np.testing.assert_allclose(arm.evaluate(p).tip_pose, expected, atol=1e-12)


def test_two_section_tip_at_rest_is_both_lengths_and_the_spacer():
    arm = ArmModel.from_yaml(TWO)
    tip = arm.tip_pose_for_pressures(np.zeros(6))
    l0 = arm.sections[0].contraction.length_at(0.0)
    np.testing.assert_allclose(tip[:3, 3], [2 * l0 + 0.02, 0, 0], atol=1e-12)
    np.testing.assert_allclose(tip[:3, :3], rot_x(math.pi / 3), atol=1e-12)


def test_backbone_poses_through_all_sections():
    d = three_sections()
    arm = ArmModel.from_dict(d)
    rng = np.random.default_rng(3)
    p = random_pressures(arm, rng)
    X = arm.section_twists(p)
    bases = [THREE_LINKS[0]]
    for k in (1, 2):
        bases.append(bases[-1] @ expm(hat(X[k - 1])) @ THREE_LINKS[k])
    np.testing.assert_allclose(arm.section_bases(X), np.stack(bases), atol=1e-12)
    # Per section, at its own s.
    s = np.array([0.0, 0.3, 1.0])
    per = arm.section_poses(X, s=s)
    assert per.shape == (3, 3, 4, 4)
    np.testing.assert_allclose(arm.section_backbone_poses(p, s=s), per)
    for k in range(3):
        for j, sj in enumerate(s):
            np.testing.assert_allclose(per[k, j], bases[k] @ expm(sj * hat(X[k])), atol=1e-12)
    # Whole arm, s in [0, 3]: section k spans [k, k + 1]; an interior integer is the next section's base.
    whole = arm.backbone_poses(X, s=[0.0, 0.5, 1.0, 2.25, 3.0])
    np.testing.assert_allclose(whole[0], bases[0], atol=1e-12)
    np.testing.assert_allclose(whole[1], bases[0] @ expm(0.5 * hat(X[0])), atol=1e-12)
    np.testing.assert_allclose(whole[2], bases[1], atol=1e-12)
    np.testing.assert_allclose(whole[3], bases[2] @ expm(0.25 * hat(X[2])), atol=1e-12)
    np.testing.assert_allclose(whole[4], arm.tip_pose(X), atol=1e-12)
    default = arm.backbone_poses(X, num=7)
    np.testing.assert_allclose(default, arm.backbone_poses(X, s=np.linspace(0, 3, 7)))
    np.testing.assert_allclose(arm.backbone_poses_for_pressures(p, num=7), default)
    np.testing.assert_allclose(arm.evaluate(p, num=7).poses, default)
    # Batched like the rest of the model.
    P = random_pressures(arm, rng, 4)
    XB = arm.section_twists(P)
    np.testing.assert_allclose(arm.backbone_poses(XB, num=5)[2], arm.backbone_poses(XB[2], num=5), atol=1e-14)
    np.testing.assert_allclose(arm.section_poses(XB, num=5)[1], arm.section_poses(XB[1], num=5), atol=1e-14)
    with pytest.raises(ValueError, match=r"whole-arm arc parameters must lie in \[0, 3\]"):
        arm.backbone_poses(X, s=[3.5])
    with pytest.raises(ValueError, match=r"twists must have shape \(3, 6\) or \(N, 3, 6\)"):
        arm.backbone_poses(X[0])


def test_centerlines_and_shape_per_section():
    d = three_sections()
    arm = ArmModel.from_dict(d)
    rng = np.random.default_rng(4)
    p = random_pressures(arm, rng)
    X = arm.section_twists(p)
    bases = arm.section_bases(X)
    lines = arm.actuator_centerlines(X, num=6)
    assert lines.shape == (9, 6, 3)
    for k in range(3):
        alone = section_alone(d, k)
        own = alone.actuator_centerlines(X[k], num=6)  # in the section's own base frame
        np.testing.assert_allclose(
            lines[3 * k : 3 * k + 3], own @ bases[k][:3, :3].T + bases[k][:3, 3], atol=1e-12
        )
    shape = arm.shape(X)
    for k in range(3):
        one = section_alone(d, k).shape(X[k])
        assert shape.curvature[k] == pytest.approx(one.curvature) and shape.torsion[k] == pytest.approx(
            one.torsion, abs=1e-15
        )
    eq = arm.evaluate(p, num=6)
    np.testing.assert_allclose(eq.twist, X)
    np.testing.assert_allclose(eq.centerlines, lines)
    np.testing.assert_allclose(eq.shape.curvature, shape.curvature)


def test_tag_poses_ride_on_their_sections():
    arm = ArmModel.from_yaml(TWO)
    rng = np.random.default_rng(5)
    p = random_pressures(arm, rng)
    X = arm.section_twists(p)
    L1 = transform(rot_x(math.pi / 3), (0.02, 0.0, 0.0))
    mount = transform(np.eye(3), (0.0, -0.0117, 0.0425))

    def g_oi(angle):
        return transform(np.eye(3), (0.0, 0.0254 * math.cos(angle), 0.0254 * math.sin(angle)))

    upper_base = expm(hat(X[0])) @ L1
    expected = {
        6: g_oi(2 * THIRD) @ mount,
        7: expm(0.5 * hat(X[0])) @ g_oi(2 * THIRD) @ mount,
        8: expm(hat(X[0])) @ g_oi(2 * THIRD) @ mount,  # m3 at s = 1: the lower section's tip, before the link
        31: expm(0.75 * hat(X[0])) @ g_oi(THIRD) @ mount,
        40: upper_base @ g_oi(2 * THIRD) @ mount,  # m6 at s = 1: the upper section's base, after the link
        41: upper_base @ expm(0.5 * hat(X[1])) @ g_oi(2 * THIRD) @ mount,
        51: upper_base @ expm(0.75 * hat(X[1])) @ g_oi(THIRD) @ mount,
        60: upper_base @ expm(hat(X[1])) @ mount,  # on the backbone, at the tip
    }
    ids = list(expected)
    got = arm.tag_poses(X, ids)
    for k, i in enumerate(ids):
        np.testing.assert_allclose(got[k], expected[i], atol=1e-12, err_msg=str(i))
    np.testing.assert_allclose(arm.tag_poses(X)[arm.tags.index(60)], expected[60], atol=1e-12)
    XB = arm.section_twists(random_pressures(arm, rng, 3))
    np.testing.assert_allclose(arm.tag_poses(XB)[1], arm.tag_poses(XB[1]), atol=1e-14)
    with pytest.raises(ValueError, match="unknown tag id"):
        arm.tag_poses(X, [99])


def test_single_section_methods_are_not_attributes_and_say_what_to_use():
    """A multi-section arm inherits nothing it must refuse: the single-section names are
    missing attributes (hasattr is False) whose error names what to use instead."""
    arm = ArmModel.from_yaml(TWO)
    for name in ("A", "D", "twist_map", "equilibrium_twist", "solve_pressures", "fit_tags"):
        assert not hasattr(arm, name), name
        assert not hasattr(type(arm), name), name
    with pytest.raises(AttributeError, match="has no attribute 'no_such_thing'") as info:
        arm.no_such_thing
    assert not isinstance(info.value, MultiSectionError)
    p = np.zeros(6)
    for call, match in [
        (
            lambda: arm.equilibrium_twist(p),
            "equilibrium_twist .* for single-section arms; use section_twists",
        ),
        (lambda: arm.twist_from_lengths(arm.free_lengths(p)), "use section_twists_from_lengths"),
        (lambda: arm.A, "use arm.sections"),
        (lambda: arm.D, "use arm.sections"),
        (lambda: arm.twist_map, "use arm.sections"),
        (lambda: arm.solve_pressures(np.zeros(6)), "solve_pressures"),
        (lambda: arm.solve_pressures_loaded(np.zeros(6)), "loaded model"),
        (lambda: arm.fit_tags([6], np.eye(4)[None]), "fit_tags"),
        (lambda: arm.actuator_twists(np.zeros(6)), "actuator_twists"),
    ]:
        with pytest.raises(
            MultiSectionError, match=f"arm .two_section_spatial. has 2 sections: .*{match}"
        ) as info:
            call()
        assert isinstance(info.value, AttributeError)
    assert issubclass(MultiSectionError, ValueError)
    assert arm.solve_loaded(p, gravity=(9.81, 0, 0)).converged  # the loaded model covers chains now


def test_pressures_are_checked_per_actuator_and_section():
    d = three_sections()
    d["sections"][2]["muscle"] = linear_muscle(p_max=200e3)
    arm = ArmModel.from_dict(d)
    np.testing.assert_array_equal(arm.actuator_pressure_limits, [[0, 380e3]] * 6 + [[0, 200e3]] * 3)
    with pytest.raises(MultiSectionError, match="different pressure_limits"):
        arm.pressure_limits
    with pytest.raises(ValueError, match="outside .* for actuator\\(s\\) m8"):
        arm.free_lengths([0, 0, 0, 0, 0, 0, 0, 300e3, 0])
    arm.free_lengths([0, 0, 0, 0, 0, 300e3, 0, 200e3, 0])
    assert arm.pressure_problems([0, 0, 0, 0, 0, 300e3, 0, 250e3, math.nan]) == [
        "m8: pressure 250000 Pa outside [0, 200000] Pa",
        "m9: pressure is nan",
    ]
    assert arm.pressure_problems(np.zeros(3)) == ["expected 9 pressures, got 3"]
    with pytest.raises(ValueError, match=r"must have shape \(9,\) or \(N, 9\)"):
        arm.section_twists(np.zeros(6))
    with pytest.raises(ValueError, match="not finite for actuator\\(s\\) m2"):
        arm.tip_pose_for_pressures([0, math.inf, 0, 0, 0, 0, 0, 0, 0])


def test_with_stiffness_and_muscle_change_every_section():
    arm = ArmModel.from_dict(three_sections())
    stiffer = arm.with_stiffness(bending=4e-4)
    assert isinstance(stiffer, MultiSectionArmModel)
    assert [s.muscle.stiffness.bending for s in stiffer.sections] == [4e-4] * 3
    np.testing.assert_array_equal(stiffer.links, arm.links)
    other = arm.with_muscle(MUSCLE)
    assert all(s.contraction == other.sections[0].contraction for s in other.sections)
    assert other.pressure_limits == (0.0, 380000.0)


def test_single_section_arm_answers_the_section_api_like_its_own_methods():
    arm = ArmModel.from_yaml(ARMS / "helical_50mm.yaml")
    rng = np.random.default_rng(6)
    P = random_pressures(arm, rng, 4)
    xi = arm.equilibrium_twist(P)
    np.testing.assert_array_equal(arm.section_twists(P), xi[:, None])
    np.testing.assert_array_equal(arm.tip_pose_for_pressures(P), arm.tip_pose(xi))
    np.testing.assert_array_equal(arm.section_backbone_poses(P, num=5), arm.backbone_poses(xi, 5)[:, None])
    np.testing.assert_array_equal(arm.backbone_poses_for_pressures(P, num=5), arm.backbone_poses(xi, 5))
    np.testing.assert_array_equal(arm.actuator_pressure_limits, [arm.pressure_limits] * 3)
    np.testing.assert_allclose(arm.tip_pose_for_pressures(P[0]), expm(hat(xi[0])), atol=1e-12)


def test_offline_sweep_covers_multi_section_arms(tmp_path, capsys):
    from cctm_model.arm.sweep import one_at_a_time, sweep_table
    from cctm_model.cli.sweep import main

    arm = ArmModel.from_yaml(TWO)
    rows = sweep_table(arm, steps=2)
    index, P = one_at_a_time(arm, 2)
    assert len(rows) == 6 * 3
    X = arm.section_twists(P)
    for k, (row, i) in enumerate(zip(rows, index)):
        assert row["muscle"] == arm.actuator_names[i]
        np.testing.assert_allclose(row["twist"], X[k, i // 3])  # the swept muscle's own section
        np.testing.assert_allclose(row["tip"], arm.tip_pose_for_pressures(P[k])[:3, 3], atol=1e-12)
    one = ArmModel.from_yaml(ARMS / "spatial_50mm.yaml")
    for row, xi in zip(sweep_table(one, 2), one.equilibrium_twist(one_at_a_time(one, 2)[1])):
        np.testing.assert_array_equal(row["twist"], xi)
        assert row["curvature"] == one.shape(xi).curvature
    assert main(["--config-dir", str(CONFIG), "--steps", "1", "--plot", str(tmp_path / "all.png")]) == 0
    assert (
        "arm two_section_spatial (6 muscles)" in capsys.readouterr().out and (tmp_path / "all.png").exists()
    )


# ---------------------------------------------------------------- Jacobian and pose targets


def _vee(m):
    return np.array([m[0, 3], m[1, 3], m[2, 3], m[2, 1], m[0, 2], m[1, 0]])


def central_difference(f, p, h=10.0):
    """Body-twist central differences of a pose-valued f (scipy logm), column per pressure."""
    from scipy.linalg import logm

    T = f(p)
    cols = []
    for i in range(p.size):
        e = np.zeros(p.size)
        e[i] = h
        d = [_vee(np.real(logm(np.linalg.solve(T, f(p + sgn * e))))) for sgn in (1, -1)]
        cols.append((d[0] - d[1]) / (2 * h))
    return np.stack(cols, axis=-1)


def independent_pose(d, links, s_whole):
    """The whole-arm pose at s (expm products of each section's own model's twists)."""
    alone = [section_alone(d, k) for k in range(len(links))]

    def f(p):
        k = min(int(math.floor(s_whole)), len(links) - 1)
        xis = [m.equilibrium_twist(p[3 * j : 3 * j + 3]) for j, m in enumerate(alone)]
        g = np.eye(4)
        for j in range(k):
            g = g @ links[j] @ expm(hat(xis[j]))
        return g @ links[k] @ expm((s_whole - k) * hat(xis[k]))

    return f


def test_tip_and_backbone_jacobians_match_central_differences():
    d = three_sections()
    arm = ArmModel.from_dict(d)
    rng = np.random.default_rng(40)
    for _ in range(2):
        p = rng.uniform(100.0, 380e3 - 100.0, 9)
        J = arm.tip_jacobian(p)
        assert J.shape == (6, 9)
        fd = central_difference(independent_pose(d, THREE_LINKS, 3.0), p)
        np.testing.assert_allclose(J, fd, rtol=0, atol=1e-7 * np.abs(fd).max())
        for s in (0.0, 0.4, 1.0, 1.7, 2.0, 2.5):
            Jb = arm.backbone_jacobian(p, s)
            fd = central_difference(independent_pose(d, THREE_LINKS, s), p)
            np.testing.assert_allclose(Jb, fd, rtol=0, atol=1e-7 * max(np.abs(fd).max(), 1e-12))
            np.testing.assert_array_equal(Jb[:, 3 * (min(int(s), 2) + 1) :], 0.0)  # sections beyond s
        np.testing.assert_allclose(arm.backbone_jacobian(p, [0.4, 3.0])[1], J, rtol=1e-13, atol=1e-20)
    P = rng.uniform(0, 380e3, (3, 9))
    np.testing.assert_allclose(arm.tip_jacobian(P)[1], arm.tip_jacobian(P[1]), rtol=1e-13, atol=1e-20)
    with pytest.raises(MultiSectionError, match="twist_jacobian"):
        arm.twist_jacobian(p)
    with pytest.raises(ValueError, match=r"in \[0, 3\]"):
        arm.backbone_jacobian(p, 3.2)


def test_pose_targets_of_a_two_section_arm_are_reached():
    arm = ArmModel.from_yaml(TWO)
    rng = np.random.default_rng(41)
    lo, hi = arm.pressure_limits
    for _ in range(3):
        p = rng.uniform(lo, hi, 6)
        target = arm.tip_pose_for_pressures(p)
        sol = arm.solve_pressures_for_pose(target)
        assert sol.feasible, sol.message
        assert np.all((sol.pressures >= lo) & (sol.pressures <= hi)) and sol.pressures.shape == (6,)
        np.testing.assert_allclose(arm.tip_pose_for_pressures(sol.pressures), target, atol=1e-5)
        assert sol.position_error <= 1e-6
        pos = arm.solve_pressures_for_pose(target[:3, 3], position_only=True)
        assert pos.feasible and pos.position_error <= 1e-6, pos.message
    far = arm.solve_pressures_for_pose(np.array([2.0, 0.0, 0.0]), position_only=True)
    assert not far.feasible and np.all((far.pressures >= lo) & (far.pressures <= hi))


def test_armmodel_of_a_chain_spec_says_to_use_from_spec():
    spec = ArmModel.from_yaml(TWO).spec
    with pytest.raises(MultiSectionError, match="ArmModel.from_spec"):
        ArmModel(spec)
    arm = ArmModel.from_spec(spec)
    assert isinstance(arm, MultiSectionArmModel)
    assert [s.model.name for s in arm.sections] == ["lower", "upper"]
    assert all(type(s.model) is ArmModel for s in arm.sections)
    single = ArmModel.from_spec(ArmModel.from_yaml(ARMS / "spatial_50mm.yaml").spec)
    assert type(single) is ArmModel


def test_chain_poses_agree_with_the_section_models_composed_by_hand():
    """The one product of exponentials (cctm_model.lie.chain) against the sections' own
    models: B_0 = L_0, B_k = B_{k-1} exp(xi_{k-1}) L_k, tip = B_{S-1} exp(xi_{S-1})."""
    arm = ArmModel.from_yaml(TWO)
    p = np.linspace(0, 300e3, arm.n_actuators)
    B, T = np.eye(4), None
    for k, sec in enumerate(arm.sections):
        B = sec.link if k == 0 else T @ sec.link
        np.testing.assert_allclose(arm.section_bases(arm.section_twists(p))[k], B, atol=1e-14)
        T = B @ sec.model.tip_pose_for_pressures(p[sec.slice])
    np.testing.assert_allclose(arm.tip_pose_for_pressures(p), T, atol=1e-14)
