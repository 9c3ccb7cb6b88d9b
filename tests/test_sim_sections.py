"""The simulator with a multi-section arm: the truth (truth.py) and its tags against an
independent product of exponentials, and regulator_sim + camera_sim over real DDS."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import ARMS, hat, transform
from ros_harness import wait_until
from scipy.linalg import expm

from cctm_model.lie.se3 import pose_from_xyz_rpy
from cctm_model.ros.convert import matrix_from_pose
from cctm_model.topics import STANDARD_ATMOSPHERE
from cctm_sim_driver.truth import TruthModel, capture_tags

TWO_FILE = ARMS / "two_section_spatial.yaml"
LINK = transform(
    np.array([[1, 0, 0], [0, 0.5, -math.sqrt(3) / 2], [0, math.sqrt(3) / 2, 0.5]]), (0.02, 0.0, 0.0)
)
MOUNT = transform(np.eye(3), (0.0, -0.0117, 0.0425))
THIRD = 2.0943951023931953
CAMERA = [0.5, 0.1, 0.7, 3.0, 0.1, 0.2]  # x y z [m], roll pitch yaw [rad]


def g_oi(angle):
    return transform(np.eye(3), (0.0, 0.0254 * math.cos(angle), 0.0254 * math.sin(angle)))


def expected_tags(spatial_arm, p):
    """Base-frame poses of tags 7 (m3, s 0.5), 8 (m3 at the lower tip), 41 (m6, s 1.5), 60 (tip)."""
    lower, upper = spatial_arm.equilibrium_twist(p[:3]), spatial_arm.equilibrium_twist(p[3:])
    base = expm(hat(lower)) @ LINK
    return {
        7: expm(0.5 * hat(lower)) @ g_oi(2 * THIRD) @ MOUNT,
        8: expm(hat(lower)) @ g_oi(2 * THIRD) @ MOUNT,
        41: base @ expm(0.5 * hat(upper)) @ g_oi(2 * THIRD) @ MOUNT,
        60: base @ expm(hat(upper)) @ MOUNT,
    }


def test_truth_of_a_multi_section_arm_and_its_tags(spatial_arm, two_section_arm):
    truth = TruthModel(two_section_arm)
    assert truth.is_nominal and truth.chain
    rng = np.random.default_rng(3)
    p = rng.uniform(0, 380e3, 6)
    np.testing.assert_allclose(truth.twist(p), two_section_arm.section_twists(p))
    shape = truth.shape(truth.lengths(p))
    np.testing.assert_allclose(shape.poses([2.0])[0], two_section_arm.tip_pose_for_pressures(p), atol=1e-12)
    camera = pose_from_xyz_rpy([0.3, 0.2, 0.6, 0.1, 0.2, 0.3])
    cap = capture_tags(two_section_arm, shape, camera, rng)
    assert cap.ids.tolist() == two_section_arm.tags.ids
    for i, T in expected_tags(spatial_arm, p).items():
        np.testing.assert_allclose(
            camera @ cap.poses[two_section_arm.tags.index(i)], T, atol=1e-12, err_msg=str(i)
        )
    # A truth stiffness applies to every section.
    stiff = TruthModel(two_section_arm, bending=3e-4)
    assert [s.muscle.stiffness.bending for s in stiff.arm.sections] == [3e-4, 3e-4]
    with pytest.raises(ValueError, match="2 sections: no truth gravity"):
        TruthModel(two_section_arm, gravity=(9.81, 0, 0))


def test_regulators_and_camera_of_a_multi_section_arm(spatial_arm, two_section_arm, ros):
    from sensor_msgs.msg import FluidPressure

    from cctm_msgs.msg import TagObservations

    procs, probe = ros
    common = {"arm_config": str(TWO_FILE)}
    reg = procs.start(
        "cctm_sim_driver",
        "regulator_sim",
        {**common, "noise_stddev": 0.0, "time_constant": 0.02, "max_slew_rate": 0.0, "rate": 50.0},
    )
    cam = procs.start(
        "cctm_sim_driver",
        "camera_sim",
        {**common, "position_noise": 0.0, "orientation_noise": 0.0, "rate": 10.0, "camera_pose": CAMERA},
    )
    names = two_section_arm.actuator_names
    readings = {a: probe.collect(FluidPressure, f"regulators/{a}/pressure", qos=200) for a in names}
    tags = probe.collect(TagObservations, "camera/tags")
    target = np.array([0.0, 0.0, 150e3, 0.0, 250e3, 0.0])
    pubs = {a: probe.publisher(FluidPressure, f"regulators/{a}/setpoint") for a in names}
    wait_until(
        lambda: all(p.get_subscription_count() > 0 for p in pubs.values()),
        20,
        "regulator_sim setpoint subscriptions",
    )

    def settled():
        for a, g in zip(names, target):
            pubs[a].publish(FluidPressure(fluid_pressure=float(g + STANDARD_ATMOSPHERE)))
        return all(
            r and abs(r[-1].fluid_pressure - STANDARD_ATMOSPHERE - g) < 1.0
            for r, g in zip(readings.values(), target)
        )

    wait_until(settled, 20, "every regulator of both sections at its setpoint", interval=0.1)
    camera = pose_from_xyz_rpy(CAMERA)
    want = expected_tags(spatial_arm, target)

    def matches():
        msgs = list(tags)[-3:]
        for m in msgs:
            ids = list(m.tag_ids)
            if set(want) <= set(ids):
                got = {i: camera @ matrix_from_pose(m.poses[ids.index(i)]) for i in want}
                if all(np.allclose(got[i], want[i], atol=1e-6) for i in want):
                    return m
        return None

    m = wait_until(matches, 20, "camera tags on both sections at the settled pressures")
    assert sorted(m.tag_ids) == sorted(two_section_arm.tags.ids) and m.header.frame_id == "camera"
    for proc in (reg, cam):
        assert procs.stop(proc) == 0 and "Traceback" not in procs.log_of(proc)
