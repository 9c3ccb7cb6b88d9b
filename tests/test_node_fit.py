"""fit_node over real DDS: the probe plays a tag detector on the helical arm's rig layout
(poses in a camera frame); the node fits the twist and publishes it as measured/*."""

from __future__ import annotations

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, TwistStamped
from helpers import ARMS
from ros_harness import wait_until

from cctm_model.lie.se3 import rpy_to_matrix
from cctm_model.ros.convert import matrix_from_pose, ns_to_stamp, poses_from_matrices, twist_from_msg
from cctm_model.topics import stamp_to_ns
from cctm_msgs.msg import EquilibriumState, TagObservations

ARM_FILE = ARMS / "helical_50mm.yaml"
STARTUP = 60.0
WAIT = 30.0
OK, WARN, ERROR = 0, 1, 2

# The camera 0.6 m in front of the arm, looking back at it (camera frame -> arm base frame).
CAMERA_IN_BASE = np.eye(4)
CAMERA_IN_BASE[:3, :3] = rpy_to_matrix([0.3, -0.2, 2.9])
CAMERA_IN_BASE[:3, 3] = [0.25, 0.6, -0.1]


@pytest.fixture
def xi_true(helical_arm):
    """The twist the captures are made of: the helical arm's equilibrium at (250, 40, 0) kPa."""
    return helical_arm.equilibrium_twist([250e3, 40e3, 0.0])


def capture(arm, xi, ids=None, frame_id="camera", stamp_ns=None):
    """What a detector reports: ``arm``'s layout's tags of twist ``xi``, in the camera frame."""
    ids = list(arm.tags.ids) if ids is None else list(ids)
    in_base = arm.tag_poses(xi, ids)
    poses = in_base if frame_id == "arm_base" else np.linalg.inv(CAMERA_IN_BASE) @ in_base
    msg = TagObservations(tag_ids=ids, poses=poses_from_matrices(poses))
    msg.header.frame_id = frame_id
    msg.header.stamp = ns_to_stamp(stamp_ns or time.time_ns())
    return msg


def start_fit(procs, params=None):
    p = {"arm_config": str(ARM_FILE)}
    p.update(params or {})
    return procs.start("cctm_model", "fit_node", p)


def by_stamp(msgs, stamp_ns):
    return next((m for m in list(msgs) if stamp_to_ns(m.header.stamp) == stamp_ns), None)


def send_until_answered(pub, msgs, make):
    """Publish captures (``make(stamp)``) every 0.3 s until one is answered on ``msgs``."""
    deadline = time.monotonic() + STARTUP
    while time.monotonic() < deadline:
        stamp = time.time_ns()
        pub.publish(make(stamp))
        t_end = time.monotonic() + 0.3
        while time.monotonic() < t_end:
            got = by_stamp(msgs, stamp)
            if got is not None:
                return got
            time.sleep(0.01)
    pytest.fail("fit_node never answered")


def test_fits_the_twist_of_a_camera_frame_capture_aligned_by_the_base_tag(ros, helical_arm, xi_true):
    procs, probe = ros
    proc = start_fit(procs, {"num_samples": 9})
    twists = probe.collect(TwistStamped, "measured/twist")
    states = probe.collect(EquilibriumState, "measured/state")
    backbones = probe.collect(PoseArray, "measured/backbone")
    pub = probe.publisher(TagObservations, "camera/tags")
    wait_until(lambda: pub.get_subscription_count() > 0, STARTUP, "fit_node subscription")
    tw = send_until_answered(pub, twists, lambda st: capture(helical_arm, xi_true, stamp_ns=st))
    np.testing.assert_allclose(twist_from_msg(tw.twist), xi_true, rtol=0, atol=1e-8)
    stamp = stamp_to_ns(tw.header.stamp)
    st = wait_until(lambda: by_stamp(states, stamp), WAIT, "measured/state")
    bb = wait_until(lambda: by_stamp(backbones, stamp), WAIT, "measured/backbone")
    assert tw.header.frame_id == st.header.frame_id == bb.header.frame_id == "arm_base"
    assert st.curvature == pytest.approx(helical_arm.shape(xi_true).curvature, abs=1e-8)
    assert len(st.pressures) == 0 and len(st.free_lengths) == 0  # a fit knows neither
    assert len(bb.poses) == 9
    np.testing.assert_allclose(matrix_from_pose(st.tip_pose), helical_arm.tip_pose(xi_true), atol=1e-8)

    # Tags missing (the base tag seen): still the twist.
    seen = [i for i in helical_arm.tags.ids if i not in (8, 31, 32)]
    tw = send_until_answered(pub, twists, lambda st: capture(helical_arm, xi_true, ids=seen, stamp_ns=st))
    np.testing.assert_allclose(twist_from_msg(tw.twist), xi_true, rtol=0, atol=1e-8)
    assert "Traceback" not in procs.log_of(proc)
    assert procs.stop(proc) == 0


def test_without_the_base_tag_nothing_is_published_and_diagnostics_say_why(ros, helical_arm, xi_true):
    procs, probe = ros
    proc = start_fit(procs, {"diagnostics_period": 0.2})
    twists = probe.collect(TwistStamped, "measured/twist")
    diags = probe.collect(DiagnosticArray, "/diagnostics", qos=200)
    pub = probe.publisher(TagObservations, "camera/tags")
    wait_until(lambda: pub.get_subscription_count() > 0, STARTUP, "fit_node subscription")
    no_base = [i for i in helical_arm.tags.ids if i != helical_arm.tags.base]

    def errored():
        for arr in reversed(list(diags)):
            for s in arr.status:
                if s.name == "fit_node: fit":
                    return s if s.level[0] == ERROR and "base tag" in s.message else None
        return None

    unfitted = []  # stamps of the captures sent without the base tag or an extrinsic

    def send_no_base() -> bool:
        unfitted.append(time.time_ns())
        pub.publish(capture(helical_arm, xi_true, ids=no_base, stamp_ns=unfitted[-1]))
        return errored() is not None

    # A condition wait: a capture every 0.3 s (discovery may lose the first) until the ERROR.
    wait_until(send_no_base, 60, "an ERROR naming the base tag", interval=0.3)
    # With a known extrinsic the same capture is fitted (the positive control: its twist
    # comes after any twist of the captures before, on the one topic).
    (res,) = probe.set_parameters("fit_node", {"camera_to_base": [*CAMERA_IN_BASE[:3, 3], 0.3, -0.2, 2.9]})
    assert res.successful, res.reason
    tw = send_until_answered(pub, twists, lambda st: capture(helical_arm, xi_true, ids=no_base, stamp_ns=st))
    np.testing.assert_allclose(twist_from_msg(tw.twist), xi_true, rtol=0, atol=1e-8)
    assert not [m for m in list(twists) if stamp_to_ns(m.header.stamp) in unfitted], (
        "a twist fitted without the base tag"
    )
    # Detections already in the base frame are fitted as they are.
    tw = send_until_answered(
        pub, twists, lambda st: capture(helical_arm, xi_true, ids=no_base, frame_id="arm_base", stamp_ns=st)
    )
    np.testing.assert_allclose(twist_from_msg(tw.twist), xi_true, rtol=0, atol=1e-8)
    (res,) = probe.set_parameters("fit_node", {"camera_to_base": [1.0, 2.0, 3.0, 0.0, 0.0, 90.0]})
    assert not res.successful and "degrees" in res.reason
    assert procs.stop(proc) == 0


def test_captures_are_tracked_and_a_lost_base_tag_keeps_the_last_camera_frame(ros, helical_arm):
    """A slow walk of captures: each is fitted (tracked from the last twist: the diagnostics
    count them); then one without the base tag is fitted in the camera frame of the last
    capture that saw it, and the diagnostics say so."""
    procs, probe = ros
    proc = start_fit(procs, {"diagnostics_period": 0.2})
    twists = probe.collect(TwistStamped, "measured/twist")
    diags = probe.collect(DiagnosticArray, "/diagnostics", qos=200)
    pub = probe.publisher(TagObservations, "camera/tags")
    wait_until(lambda: pub.get_subscription_count() > 0, STARTUP, "fit_node subscription")
    walk = [helical_arm.equilibrium_twist([200e3 + 2e3 * k, 40e3, 10e3 * k]) for k in range(6)]
    for xi in walk:
        tw = send_until_answered(pub, twists, lambda st, xi=xi: capture(helical_arm, xi, stamp_ns=st))
        np.testing.assert_allclose(twist_from_msg(tw.twist), xi, rtol=0, atol=1e-8)

    def values_where(cond):
        for arr in reversed(list(diags)):
            for s in arr.status:
                if s.name == "fit_node: fit":
                    values = {kv.key: kv.value for kv in s.values}
                    return values if cond(values) else None
        return None

    got = wait_until(lambda: values_where(lambda v: int(v.get("tracked fits", 0)) >= 4), WAIT, "tracked fits")
    assert int(got["fits"]) >= 6 and "last capture" not in got  # (a capture sent again counts too)
    no_base = [i for i in helical_arm.tags.ids if i != helical_arm.tags.base]
    xi = helical_arm.equilibrium_twist([215e3, 40e3, 60e3])
    tw = send_until_answered(pub, twists, lambda st: capture(helical_arm, xi, ids=no_base, stamp_ns=st))
    np.testing.assert_allclose(twist_from_msg(tw.twist), xi, rtol=0, atol=1e-8)
    got = wait_until(
        lambda: values_where(lambda v: "base tag" in v.get("last capture", "")), WAIT, "the note"
    )
    assert "full search" in got["last capture"]
    assert "Traceback" not in procs.log_of(proc)
    assert procs.stop(proc) == 0


def test_strain_model_linear_publishes_the_fitted_strains_own_tip_and_backbone(ros, helical_arm):
    """Captures of a strain linear in s: with strain_model linear, measured/state's tip and
    measured/backbone are that strain's (not exp of the mean twist), the twist its mean."""
    from cctm_model.estimation.linear_strain import linear_strain_poses

    procs, probe = ros
    proc = start_fit(procs, {"strain_model": "linear", "use_orientations": True, "num_samples": 5})
    states = probe.collect(EquilibriumState, "measured/state")
    backbones = probe.collect(PoseArray, "measured/backbone")
    pub = probe.publisher(TagObservations, "camera/tags")
    wait_until(lambda: pub.get_subscription_count() > 0, STARTUP, "fit_node subscription")
    xi0 = helical_arm.equilibrium_twist([150e3, 20e3, 60e3])
    x = np.concatenate([xi0, [0.0, 0.01, -0.005, 0.4, -0.3, 0.6]])
    s = np.array([m.s for m in helical_arm.tags.markers])
    in_base = linear_strain_poses(x, s) @ helical_arm.tag_mounts

    def make(stamp):
        msg = TagObservations(tag_ids=list(helical_arm.tags.ids), poses=poses_from_matrices(in_base))
        msg.header.frame_id, msg.header.stamp = "arm_base", ns_to_stamp(stamp)
        return msg

    st = send_until_answered(pub, states, make)
    np.testing.assert_allclose(twist_from_msg(st.twist), xi0 + 0.5 * x[6:], rtol=0, atol=1e-6)
    np.testing.assert_allclose(matrix_from_pose(st.tip_pose), linear_strain_poses(x, [1.0])[0], atol=1e-6)
    bb = wait_until(lambda: by_stamp(backbones, stamp_to_ns(st.header.stamp)), WAIT, "measured/backbone")
    want = linear_strain_poses(x, np.linspace(0.0, 1.0, 5))
    np.testing.assert_allclose([matrix_from_pose(p) for p in bb.poses], want, atol=1e-6)
    (res,) = probe.set_parameters("fit_node", {"strain_model": "quadratic"})
    assert not res.successful and "constant, linear" in res.reason
    assert "Traceback" not in procs.log_of(proc)
    assert procs.stop(proc) == 0


def test_a_camera_that_stops_turns_the_status_warn_then_error_and_ok_when_it_resumes(
    ros, helical_arm, xi_true
):
    procs, probe = ros
    proc = start_fit(procs, {"measurement_timeout": 0.3, "diagnostics_period": 0.2})
    twists = probe.collect(TwistStamped, "measured/twist")
    diags = probe.collect(DiagnosticArray, "/diagnostics", qos=200)
    pub = probe.publisher(TagObservations, "camera/tags")

    def fit_statuses(since=0):
        return [s for arr in list(diags)[since:] for s in arr.status if s.name == "fit_node: fit"]

    def seen(level, text, since=0):
        """A fit status of ``level`` whose message holds ``text``, received after ``since``."""
        return next((s for s in fit_statuses(since) if s.level[0] == level and text in s.message), None)

    def latest(level, text=""):
        got = fit_statuses()
        return got[-1] if got and got[-1].level[0] == level and text in got[-1].message else None

    # No capture yet: a WARN from the start, which names the timeout once it has passed.
    text = "s since start, measurement_timeout 0.3 s)"
    wait_until(lambda: seen(WARN, text), STARTUP, "WARN no capture yet past the timeout")
    assert seen(WARN, text).message.startswith("no capture yet (")
    wait_until(lambda: pub.get_subscription_count() > 0, STARTUP, "fit_node subscription")
    send_until_answered(pub, twists, lambda st: capture(helical_arm, xi_true, stamp_ns=st))

    def send_and_ok() -> bool:
        pub.publish(capture(helical_arm, xi_true))
        return latest(OK, "fitted") is not None

    # A few captures 0.05 s apart (well inside the timeout): OK.
    wait_until(send_and_ok, WAIT, "OK while captures come", interval=0.05)
    # The camera stops: WARN after a timeout, ERROR after three, with the last fit's message too.
    stopped = len(diags)
    warn = wait_until(lambda: seen(WARN, "no capture for", stopped), WAIT, "WARN no capture for")
    assert "(measurement_timeout 0.3 s)" in warn.message and "last capture: fitted" in warn.message
    error = wait_until(lambda: seen(ERROR, "no capture for", stopped), WAIT, "ERROR no capture for")
    assert "last capture: fitted" in error.message
    values = {kv.key: kv.value for kv in error.values}
    assert float(values["last capture age [s]"]) > 0.9 and values["measurement_timeout [s]"] == "0.3"

    # At runtime: 0 turns the watch off (the last fit's OK), a timeout again judges the age reached.
    (res,) = probe.set_parameters("fit_node", {"measurement_timeout": 0.0})
    assert res.successful, res.reason
    wait_until(lambda: latest(OK, "fitted"), WAIT, "OK with the watch off")
    (res,) = probe.set_parameters("fit_node", {"measurement_timeout": -1.0})
    assert not res.successful
    (res,) = probe.set_parameters("fit_node", {"measurement_timeout": 0.3})
    assert res.successful, res.reason
    wait_until(lambda: latest(ERROR, "no capture for"), WAIT, "ERROR with the watch back on")

    # The camera resumes: OK again.
    wait_until(send_and_ok, WAIT, "OK once captures resume", interval=0.05)
    log = procs.log_of(proc)
    # Each change of level is logged once, not at every check: WARN, ERROR, and ERROR again.
    assert 2 <= log.count("no capture for") <= 3, log
    assert "captures again" in log and "Traceback" not in log, log
    assert procs.stop(proc) == 0


def test_an_arm_without_a_tag_layout_exits_2_saying_so(ros, tmp_path):
    procs, _ = ros
    bare = tmp_path / "bare.yaml"
    # The arm file up to its tags section, with the muscle path made absolute.
    head = ARM_FILE.read_text().split("\ntags:")[0]
    bare.write_text(head.replace("muscle: ../muscle.yaml", f"muscle: {ARMS.parent / 'muscle.yaml'}") + "\n")
    proc = start_fit(procs, {"arm_config": str(bare)})
    assert proc.wait(STARTUP) == 2
    log = procs.log_of(proc)
    assert "no tag layout" in log and "Traceback" not in log, log
