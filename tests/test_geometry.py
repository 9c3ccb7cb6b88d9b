"""config.geometry (spec_with_geometry) against independent derivations: an actuator phase
is the arm file written with every angle turned, a base mount correction moves the base
tag's pose by C and nothing else, a tag roll turns the mount about its muscle; and
lie.matrix_to_rpy inverts rpy_to_matrix."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import yaml
from helpers import ARMS
from scipy.spatial.transform import Rotation

from cctm_model import ArmModel
from cctm_model.config import base_mount_correction, rotation_about_axis, spec_with_geometry
from cctm_model.lie.se3 import matrix_to_rpy, rpy_to_matrix, se3_exp

HELICAL = ARMS / "helical_50mm.yaml"


@pytest.fixture(scope="module")
def arm():
    return ArmModel.from_yaml(HELICAL)


def test_matrix_to_rpy_inverts_rpy_to_matrix(rng):
    for _ in range(200):
        rpy = rng.uniform([-math.pi, -math.pi / 2 + 1e-3, -math.pi], [math.pi, math.pi / 2 - 1e-3, math.pi])
        np.testing.assert_allclose(matrix_to_rpy(rpy_to_matrix(rpy)), rpy, atol=1e-9)
        # scipy's extrinsic xyz is URDF's roll-pitch-yaw
        R = Rotation.from_euler("xyz", rpy).as_matrix()
        np.testing.assert_allclose(rpy_to_matrix(matrix_to_rpy(R)), R, atol=1e-12)
    # at the gimbal lock the rotation is still reproduced
    R = rpy_to_matrix([0.3, math.pi / 2, -0.2])
    np.testing.assert_allclose(rpy_to_matrix(matrix_to_rpy(R)), R, atol=1e-9)


def written_with_angles(added) -> ArmModel:
    """The helical arm file with each actuator's polar angle increased by ``added`` [rad]."""
    d = yaml.safe_load(HELICAL.read_text())
    for a, x in zip(d["actuators"], added):
        a["angle"] += x
    d["muscle"] = str((HELICAL.parent / d["muscle"]).resolve())
    return ArmModel.from_dict(d)


def test_an_actuator_phase_turns_the_muscles_and_their_tags_rigidly(arm, rng):
    """Against the arm file with every angle turned: the same muscle positions and the same
    model (a muscle's roll about its own axis changes no stiffness, so the twists agree);
    the frames themselves turn rigidly, Rx(phase) g_oi (the polar form keeps its tilt axis
    radial but not the frame's roll, so the tags glued to them are compared rigidly)."""
    phase = 0.37
    written = written_with_angles([phase] * 3)
    turned = ArmModel(spec_with_geometry(arm.spec, actuator_phase=phase))
    R = rotation_about_axis(phase)
    for a, b, c in zip(turned.spec.actuators, written.spec.actuators, arm.spec.actuators):
        np.testing.assert_allclose(a.transform[:3, 3], b.transform[:3, 3], atol=1e-12)
        np.testing.assert_allclose(a.transform, R @ c.transform, atol=1e-15)
    p = rng.uniform(0, 380e3, (5, 3))
    np.testing.assert_allclose(turned.equilibrium_twist(p), written.equilibrium_twist(p), atol=1e-9)
    # and the whole arm turns rigidly about its axis: every tag at every pressure
    np.testing.assert_allclose(
        turned.tag_poses(turned.equilibrium_twist(p[0])),
        R @ arm.tag_poses(arm.equilibrium_twist(p[0])),
        atol=1e-12,
    )


def test_per_actuator_angles_turn_each_muscle_alone(arm, rng):
    angles = [0.01, -0.02, 0.03]
    spec = spec_with_geometry(arm.spec, actuator_angles=angles)
    written = written_with_angles(angles)
    for a, b, c, x in zip(spec.actuators, written.spec.actuators, arm.spec.actuators, angles):
        np.testing.assert_allclose(a.transform[:3, 3], b.transform[:3, 3], atol=1e-12)
        np.testing.assert_allclose(a.transform, rotation_about_axis(x) @ c.transform, atol=1e-15)
    p = rng.uniform(0, 380e3, (5, 3))
    np.testing.assert_allclose(ArmModel(spec).equilibrium_twist(p), written.equilibrium_twist(p), atol=1e-9)


def test_a_base_mount_correction_moves_the_base_tag_only(arm):
    v = [0.25, -0.02, 0.01, 0.002, -0.001, 0.003]
    moved = ArmModel(spec_with_geometry(arm.spec, base_mount=v))
    k = arm.tags.index(arm.tags.base)
    C = np.eye(4)
    C[:3, :3] = Rotation.from_rotvec(v[:3]).as_matrix()
    C[:3, 3] = v[3:]
    np.testing.assert_allclose(base_mount_correction(v), C, atol=1e-15)
    np.testing.assert_allclose(moved.tag_mounts[k], C @ arm.tag_mounts[k], atol=1e-12)
    others = [j for j in range(len(arm.tags.markers)) if j != k]
    np.testing.assert_array_equal(moved.tag_mounts[others], arm.tag_mounts[others])
    # the muscles are untouched
    for a, b in zip(moved.spec.actuators, arm.spec.actuators):
        np.testing.assert_array_equal(a.transform, b.transform)


def test_a_tag_roll_turns_every_other_mount_about_its_muscle(arm):
    roll = 0.1
    rolled = ArmModel(spec_with_geometry(arm.spec, tag_mount_roll=roll))
    Rx = np.eye(4)
    Rx[1:3, 1:3] = [[math.cos(roll), -math.sin(roll)], [math.sin(roll), math.cos(roll)]]
    for j, (m, m2) in enumerate(zip(arm.tags.markers, rolled.tags.markers)):
        g_oi = arm.spec.actuators[m.actuator].transform
        if m.id == arm.tags.base:
            np.testing.assert_array_equal(m2.offset, m.offset)
        else:
            np.testing.assert_allclose(rolled.tag_mounts[j], g_oi @ Rx @ m.offset, atol=1e-15)


def test_tag_mount_errors_move_the_named_tags(arm):
    e = np.array([0.001, 0.0, -0.002, 0.03, -0.01, 0.02])
    spec = spec_with_geometry(arm.spec, tag_mount_errors={7: e})
    k = arm.tags.index(7)
    np.testing.assert_allclose(
        spec.tags.markers[k].offset, se3_exp(e) @ arm.tags.markers[k].offset, atol=1e-15
    )
    assert all(
        np.array_equal(a.offset, b.offset)
        for j, (a, b) in enumerate(zip(spec.tags.markers, arm.tags.markers))
        if j != k
    )
    assert not spec.tags.markers[k].offset.flags.writeable


def test_bad_geometry_is_refused(arm, two_section_arm):
    with pytest.raises(ValueError, match=r"unknown tag id\(s\) \[99\]"):
        spec_with_geometry(arm.spec, tag_mount_errors={99: np.zeros(6)})
    with pytest.raises(ValueError, match="actuator_angles must be 3 finite numbers"):
        spec_with_geometry(arm.spec, actuator_angles=[0.0, 0.1])
    with pytest.raises(ValueError, match="base_mount must be 6 finite numbers"):
        spec_with_geometry(arm.spec, base_mount=[0.1, math.nan, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="sections: geometry corrections cover one"):
        spec_with_geometry(two_section_arm.spec, actuator_phase=0.1)
    nobase = dataclasses.replace(arm.spec, tags=dataclasses.replace(arm.tags, base=None))
    with pytest.raises(ValueError, match="no base tag"):
        spec_with_geometry(nobase, base_mount=np.zeros(6))
    plain = dataclasses.replace(arm.spec, tags=None)
    with pytest.raises(ValueError, match="no tag layout"):
        spec_with_geometry(plain, tag_mount_roll=0.1)
    assert spec_with_geometry(plain, actuator_phase=0.1).tags is None
