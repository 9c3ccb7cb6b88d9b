"""The nodes with a multi-section arm (config/arms/two_section_spatial.yaml) over real DDS:
model_node's section twists, whole-arm tip, backbone and markers; what the nodes refuse."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseArray, TwistStamped
from helpers import ARMS, hat, transform
from ros_harness import wait_until
from scipy.linalg import expm
from sensor_msgs.msg import FluidPressure
from visualization_msgs.msg import MarkerArray

from cctm_model.ros.convert import matrix_from_pose, ns_to_stamp, twist_from_msg
from cctm_model.topics import STANDARD_ATMOSPHERE, stamp_to_ns
from cctm_msgs.msg import EquilibriumState

TWO_FILE = ARMS / "two_section_spatial.yaml"
ATM = STANDARD_ATMOSPHERE
STARTUP = 60.0
WAIT = 30.0


def stamp_of(msg) -> int:
    header = msg.header if hasattr(msg, "header") else msg.markers[0].header
    return stamp_to_ns(header.stamp)


def send(pubs, gauge, stamp):
    for pub, g in zip(pubs, gauge):
        msg = FluidPressure(fluid_pressure=float(g + ATM))
        msg.header.stamp = ns_to_stamp(stamp)
        pub.publish(msg)


def wait_flowing(pubs, outputs, n):
    """Send sets every 0.5 s until every output list holds a reply (discovery both ways)."""
    sent = []
    deadline = time.monotonic() + STARTUP
    while time.monotonic() < deadline:
        sent.append(time.time_ns())
        send(pubs, np.full(n, 50e3), sent[-1])
        resend = time.monotonic() + 0.5
        while time.monotonic() < resend:
            if all(any(stamp_of(m) in sent for m in list(out)) for out in outputs):
                return sent
            time.sleep(0.02)
    pytest.fail("timed out waiting for model_node's outputs to reach the probe")


def by_stamp(msgs, stamp):
    return next((m for m in list(msgs) if stamp_of(m) == stamp), None)


def assert_pose_close(pose, T, atol=1e-9):
    M = matrix_from_pose(pose)
    np.testing.assert_allclose(M[:3, 3], T[:3, 3], atol=atol)
    np.testing.assert_allclose(M[:3, :3], T[:3, :3], atol=1e-7)


def start(procs, arm_file, params=None, node="model_node", package="cctm_model"):
    return procs.start(package, node, {"arm_config": str(arm_file), **(params or {})})


def test_model_node_publishes_each_section_and_the_whole_arm(ros, two_section_arm, spatial_arm):
    # spatial_arm (config/arms/spatial_50mm.yaml) is what each of the two sections is.
    procs, probe = ros
    num = 11
    proc = start(procs, TWO_FILE, {"num_samples": num, "stale_timeout": 5.0})
    twists = probe.collect(TwistStamped, "equilibrium/twist")
    states = probe.collect(EquilibriumState, "equilibrium/state")
    backbones = probe.collect(PoseArray, "equilibrium/backbone")
    markers = probe.collect(MarkerArray, "equilibrium/markers")
    names = two_section_arm.actuator_names
    pubs = [probe.publisher(FluidPressure, f"regulators/{a}/pressure") for a in names]
    wait_until(lambda: all(p.get_subscription_count() > 0 for p in pubs), STARTUP, "model_node subscriptions")
    wait_flowing(pubs, (twists, states, backbones, markers), len(names))

    link = transform(
        np.array([[1, 0, 0], [0, 0.5, -math.sqrt(3) / 2], [0, math.sqrt(3) / 2, 0.5]]), (0.02, 0.0, 0.0)
    )
    rng = np.random.default_rng(11)
    lo, hi = two_section_arm.pressure_limits
    for k in range(3):
        gauge = rng.uniform(lo, hi, 6)
        stamp = 1_700_000_000_000_000_000 + k * 10**9
        send(pubs, gauge, stamp)
        tw = wait_until(lambda: by_stamp(twists, stamp), WAIT, f"twist of set {k}")
        st = wait_until(lambda: by_stamp(states, stamp), WAIT, f"state of set {k}")
        bb = wait_until(lambda: by_stamp(backbones, stamp), WAIT, f"backbone of set {k}")
        mk = wait_until(
            lambda: next((m for m in list(markers) if m.markers and stamp_of(m) == stamp), None),
            WAIT,
            f"markers of set {k}",
        )

        p = gauge + ATM - ATM
        lower, upper = spatial_arm.equilibrium_twist(p[:3]), spatial_arm.equilibrium_twist(p[3:])
        tip = expm(hat(lower)) @ link @ expm(hat(upper))  # independent product of exponentials
        assert list(st.section_names) == ["lower", "upper"] and list(st.actuator_names) == names
        assert len(st.section_twists) == 2
        np.testing.assert_allclose(twist_from_msg(st.section_twists[0]), lower, atol=1e-9)
        np.testing.assert_allclose(twist_from_msg(st.section_twists[1]), upper, atol=1e-9)
        assert_pose_close(st.tip_pose, tip)
        # The whole arm's twist: the constant twist that reaches the tip.
        xi = twist_from_msg(tw.twist)
        np.testing.assert_allclose(twist_from_msg(st.twist), xi)
        np.testing.assert_allclose(expm(hat(xi)), tip, atol=1e-9)
        shape = spatial_arm.shape(xi)
        assert st.curvature == pytest.approx(shape.curvature, abs=1e-9) and st.arc_length == pytest.approx(
            shape.arc_length, abs=1e-12
        )
        # Backbone through both sections at whole-arm s = linspace(0, 2, num).
        X = np.stack([lower, upper])
        assert len(bb.poses) == num
        for pose, s in zip(bb.poses, np.linspace(0, 2, num)):
            want = expm(s * hat(lower)) if s < 1 else expm(hat(lower)) @ link @ expm((s - 1) * hat(upper))
            assert_pose_close(pose, want)
        assert bb.poses[-1] == st.tip_pose
        strips = {(m.ns, m.id): m for m in mk.markers}
        assert set(strips) == {("backbone", 0)} | {("muscles", i) for i in range(6)}
        lines = two_section_arm.actuator_centerlines(X, num)
        for i in range(6):
            pts = np.array([[q.x, q.y, q.z] for q in strips[("muscles", i)].points])
            np.testing.assert_allclose(pts, lines[i], atol=1e-9)
    assert procs.stop(proc) == 0 and "Traceback" not in procs.log_of(proc)


def test_single_section_state_has_one_section_named_after_the_arm(ros, helical_arm):
    procs, probe = ros
    arm_file = ARMS / "helical_50mm.yaml"
    proc = start(procs, arm_file, {"stale_timeout": 5.0})
    states = probe.collect(EquilibriumState, "equilibrium/state")
    pubs = [probe.publisher(FluidPressure, f"regulators/{a}/pressure") for a in helical_arm.actuator_names]
    wait_until(lambda: all(p.get_subscription_count() > 0 for p in pubs), STARTUP, "model_node subscriptions")
    sent = wait_flowing(pubs, (states,), 3)
    st = next(m for m in list(states) if stamp_of(m) in sent)
    assert list(st.section_names) == ["helical_50mm"] and len(st.section_twists) == 1
    assert st.section_twists[0] == st.twist
    np.testing.assert_allclose(
        twist_from_msg(st.twist), helical_arm.equilibrium_twist(np.full(3, 50e3)), atol=1e-9
    )
    assert procs.stop(proc) == 0


def test_what_the_nodes_refuse_for_a_multi_section_arm(ros, tmp_path):
    procs, _ = ros
    # model_node: no loaded model for several sections.
    proc = start(procs, TWO_FILE, {"gravity": [9.81, 0.0, 0.0]})
    assert proc.wait(STARTUP) == 2
    log = procs.log_of(proc)
    assert (
        "gravity: must stay zero: arm 'two_section_spatial' has 2 sections" in log and "Traceback" not in log
    ), log
    # Sections with different pressure ranges: the nodes' pressure checks need one range.
    text = TWO_FILE.read_text().replace("muscle: ../muscle.yaml", f"muscle: {ARMS.parent / 'muscle.yaml'}", 1)
    other = tmp_path / "muscle.yaml"
    other.write_text(
        (ARMS.parent / "muscle.yaml")
        .read_text()
        .replace("pressure_range: [0.0, 380000.0]", "pressure_range: [0.0, 300000.0]")
    )
    assert other.read_text() != (ARMS.parent / "muscle.yaml").read_text()
    mixed = tmp_path / "mixed.yaml"
    mixed.write_text(text.replace("muscle: ../muscle.yaml", f"muscle: {other}"))
    proc = start(procs, mixed)
    assert proc.wait(STARTUP) == 2
    assert "with different pressure ranges, which model_node does not support" in procs.log_of(proc)
    # Nodes that support single-section arms only say so and exit 2.
    for node in ("inverse_node", "fit_node"):
        proc = start(procs, TWO_FILE, node=node)
        assert proc.wait(STARTUP) == 2
        log = procs.log_of(proc)
        assert (
            f"has 2 sections (lower, upper): {node} supports single-section arms only" in log
            and "Traceback" not in log
        ), log
