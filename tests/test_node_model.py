"""model_node over real DDS: the probe plays the pressure regulators of the helical arm and
listens to the equilibrium outputs and /diagnostics; the node runs in its own process."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, PoseStamped, TwistStamped
from helpers import ARMS
from ros_harness import wait_until
from sensor_msgs.msg import FluidPressure
from std_msgs.msg import Header
from visualization_msgs.msg import Marker, MarkerArray

from cctm_model.ros.convert import matrix_from_pose, ns_to_stamp, twist_from_msg
from cctm_model.topics import STANDARD_ATMOSPHERE, stamp_to_ns
from cctm_msgs.msg import EquilibriumState

ARM_FILE = ARMS / "helical_50mm.yaml"
ATM = STANDARD_ATMOSPHERE
OK, WARN, ERROR = 0, 1, 2
# Generous: the machine is loaded (2 cores, other test runs); these bound waiting only.
STARTUP = 60.0
WAIT = 30.0


@pytest.fixture
def names(helical_arm):
    """The arm's actuator names, in its order (m1, m2, m3)."""
    return helical_arm.actuator_names


# --------------------------------------------------------------------------- helpers


def start_model(procs, params=None, ros_args=None):
    p = {"arm_config": str(ARM_FILE)}
    p.update(params or {})
    return procs.start("cctm_model", "model_node", p, ros_args=ros_args)


def level(st) -> int:
    return st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)


def latest_status(diags: list, name: str, after: int = 0):
    """The newest DiagnosticStatus called ``name`` among diags[after:], or None."""
    for arr in reversed(diags[after:]):
        for st in arr.status:
            if st.name == name:
                return st
    return None


def wait_status(diags, name, lvl, *words, after=0, timeout=WAIT):
    """Wait for the newest status ``name`` to have level ``lvl`` and contain ``words``."""

    deadline = time.monotonic() + timeout
    while True:
        st = latest_status(diags, name, after)
        if st is not None and level(st) == lvl and all(w in st.message for w in words):
            return st
        if time.monotonic() > deadline:
            last = None if st is None else (level(st), st.message)
            pytest.fail(
                f"timed out after {timeout:.1f} s waiting for {name} at level {lvl} with {words}; "
                f"last: {last}"
            )
        time.sleep(0.02)


class Regulators:
    """Publishes each actuator's pressure (absolute Pa) at ``rate`` Hz from a thread;
    ``values[name]`` sets the value, None pauses that actuator."""

    def __init__(self, probe, names, prefix="", rate=20.0, gauge=None):
        self.pubs = {a: probe.publisher(FluidPressure, f"{prefix}regulators/{a}/pressure") for a in names}
        g = gauge if gauge is not None else [100e3, 200e3, 50e3]
        self.values = {a: ATM + x for a, x in zip(names, g)}
        self.stamp_offsets = {a: 0 for a in names}  # [ns] added to that actuator's stamp
        self.sent = {a: 0 for a in names}
        self.log: list[tuple[int, dict]] = []  # (stamp [ns], {actuator: absolute Pa}) per round sent
        self.period = 1.0 / rate
        self._stop = threading.Event()
        self._thread = None

    def wait_matched(self):
        wait_until(
            lambda: all(p.get_subscription_count() > 0 for p in self.pubs.values()),
            STARTUP,
            "model_node subscriptions",
        )

    def start(self):
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def _run(self):
        while not self._stop.is_set():
            now = time.time_ns()
            sent = {}
            for a, pub in self.pubs.items():
                v = self.values[a]
                if v is not None:
                    msg = FluidPressure(fluid_pressure=float(v), variance=0.0)
                    msg.header.stamp = ns_to_stamp(now + self.stamp_offsets[a])
                    pub.publish(msg)
                    self.sent[a] += 1
                    sent[a] = v
            self.log.append((now, sent))
            time.sleep(self.period)

    def rounds_since(self, stamp_ns: int) -> list[tuple[int, dict]]:
        """The rounds sent with a stamp at or after ``stamp_ns``."""
        return [(t, sent) for t, sent in list(self.log) if t >= stamp_ns]

    def stop(self):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)


def assert_clean_stop(procs, proc):
    assert procs.stop(proc) == 0, procs.log_of(proc)
    assert "Traceback" not in procs.log_of(proc)


def listen(probe, prefix=""):
    return (
        probe.collect(TwistStamped, f"{prefix}equilibrium/twist"),
        probe.collect(EquilibriumState, f"{prefix}equilibrium/state"),
        probe.collect(PoseArray, f"{prefix}equilibrium/backbone"),
        probe.collect(MarkerArray, f"{prefix}equilibrium/markers"),
    )


def stamp_of(msg) -> int:
    """[ns] of a message's header (of its first marker, for a MarkerArray)."""
    header = msg.header if hasattr(msg, "header") else msg.markers[0].header
    return stamp_to_ns(header.stamp)


def wait_flowing(pubs, *outputs, gauge=(50e3, 50e3, 50e3)) -> list[int]:
    """Send a set (one stamp for every actuator) every 0.5 s until each of ``outputs`` (lists
    from probe.collect) holds a reply; return the stamps sent [ns].

    The node's publishers being on the probe's graph does not mean they have matched the
    probe's subscriptions yet (discovery runs both ways, and on a loaded machine takes
    seconds), and what they publish before that is lost to the probe.
    """
    sent: list[int] = []

    def replied() -> bool:
        return all(any(m_stamp in sent for m_stamp in map(stamp_of, list(out))) for out in outputs)

    deadline = time.monotonic() + STARTUP
    while True:
        stamp = time.time_ns()
        sent.append(stamp)
        for pub, g in zip(pubs, gauge):
            msg = FluidPressure(fluid_pressure=float(g + ATM))
            msg.header.stamp = ns_to_stamp(stamp)
            pub.publish(msg)
        resend = time.monotonic() + 0.5
        while time.monotonic() < resend:
            if replied():
                return sent
            time.sleep(0.02)
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {STARTUP:.1f} s waiting for the node's outputs to reach the probe")


def by_stamp(msgs, stamp_ns):
    return next((m for m in list(msgs) if stamp_of(m) == stamp_ns), None)


def assert_pose_close(pose, T, atol=1e-9):
    M = matrix_from_pose(pose)
    np.testing.assert_allclose(M[:3, 3], T[:3, 3], atol=atol)
    np.testing.assert_allclose(M[:3, :3], T[:3, :3], atol=1e-7)


# ----------------------------------------------------------------------------- tests


def test_outputs_match_the_core_for_random_pressure_sets(ros, helical_arm, names):
    lo, hi = helical_arm.pressure_limits
    procs, probe = ros
    num = 15
    proc = start_model(procs, {"num_samples": num, "stale_timeout": 5.0, "frame_id": "helix_base"})
    twists, states, backbones, markers = listen(probe)
    tips = probe.collect(PoseStamped, "equilibrium/tip")
    pubs = [probe.publisher(FluidPressure, f"regulators/{a}/pressure") for a in names]
    wait_until(lambda: all(p.get_subscription_count() > 0 for p in pubs), STARTUP, "model_node subscriptions")
    warm_up = wait_flowing(pubs, twists, states, backbones, markers, tips)

    rng = np.random.default_rng(5)
    sets = [rng.uniform(lo, hi, 3) for _ in range(5)] + [np.array([lo, hi, 0.5 * hi])]
    for k, gauge in enumerate(sets):
        # Distinct stamps per actuator; the newest is not always the last one sent.
        stamps = [
            1_700_000_000_000_000_000 + k * 10**9 + off for off in rng.permutation([10, 20_000, 3_000_000])
        ]
        for pub, g, st in zip(pubs, gauge, stamps):
            msg = FluidPressure(fluid_pressure=float(g + ATM), variance=0.0)
            msg.header.stamp = ns_to_stamp(int(st))
            pub.publish(msg)
        newest = int(max(stamps))
        tw = wait_until(lambda: by_stamp(twists, newest), WAIT, f"twist of set {k}")
        st = wait_until(lambda: by_stamp(states, newest), WAIT, f"state of set {k}")
        bb = wait_until(lambda: by_stamp(backbones, newest), WAIT, f"backbone of set {k}")
        mk = wait_until(
            lambda: next(
                (m for m in list(markers) if m.markers and stamp_to_ns(m.markers[0].header.stamp) == newest),
                None,
            ),
            WAIT,
            f"markers of set {k}",
        )
        tip = wait_until(lambda: by_stamp(tips, newest), WAIT, f"tip of set {k}")

        p = np.asarray(gauge) + ATM - ATM  # the node's own arithmetic: absolute - atmospheric
        xi = helical_arm.equilibrium_twist(p)
        np.testing.assert_allclose(twist_from_msg(tw.twist), xi, rtol=0, atol=1e-9)
        assert tw.header.frame_id == "helix_base"

        # equilibrium/state
        assert list(st.actuator_names) == names
        np.testing.assert_allclose(st.pressures, p, rtol=0, atol=1e-6)
        np.testing.assert_allclose(st.free_lengths, helical_arm.free_lengths(p), rtol=0, atol=1e-12)
        np.testing.assert_allclose(twist_from_msg(st.twist), xi, rtol=0, atol=1e-9)
        shape = helical_arm.shape(xi)
        for field in (
            "arc_length",
            "curvature",
            "bending_plane_angle",
            "torsion",
            "helix_radius",
            "helix_pitch",
        ):
            want, got = getattr(shape, field), getattr(st, field)
            assert (math.isnan(want) and math.isnan(got)) or got == pytest.approx(want, abs=1e-9), field
        assert_pose_close(st.tip_pose, helical_arm.tip_pose(xi))

        # equilibrium/backbone: num poses from s=0 to s=1, the last one is the tip
        assert len(bb.poses) == num and bb.header.frame_id == "helix_base"
        expected = helical_arm.backbone_poses(xi, num)
        for pose, T in zip(bb.poses, expected):
            assert_pose_close(pose, T)
        assert bb.poses[-1] == st.tip_pose
        assert_pose_close(bb.poses[0], np.eye(4))

        # equilibrium/tip: the state's tip pose, as a PoseStamped a viewer shows as axes
        assert tip.header.frame_id == "helix_base" and tip.pose == st.tip_pose

        # equilibrium/markers: a backbone strip and one strip per muscle centre-line
        strips = {(m.ns, m.id): m for m in mk.markers}
        assert set(strips) == {("backbone", 0)} | {("muscles", i) for i in range(3)}
        lines = helical_arm.actuator_centerlines(xi, num)
        for (ns, i), m in strips.items():
            assert m.type == Marker.LINE_STRIP and m.action == Marker.ADD
            assert m.header.frame_id == "helix_base" and not m.frame_locked
            assert 0 < m.scale.x < 0.05 and m.color.a > 0 and m.pose.orientation.w == 1.0
            pts = np.array([[q.x, q.y, q.z] for q in m.points])
            want = expected[:, :3, 3] if ns == "backbone" else lines[i]
            np.testing.assert_allclose(pts, want, atol=1e-9)

    # One output per complete set: nothing was published from a half-new set.
    assert len([t for t in list(twists) if stamp_of(t) not in warm_up]) == len(sets)
    assert_clean_stop(procs, proc)


def test_stale_regulator_stops_the_twist_until_it_returns(ros, helical_arm, names):
    procs, probe = ros
    # stale_timeout 2 s, far above the regulators' 50 ms: m1 and m3 stay fresh even when a
    # loaded machine holds the probe's thread back (the timeout rule is test_pressure_set's).
    proc = start_model(procs, {"stale_timeout": 2.0, "diagnostics_period": 0.5})
    diags = probe.collect(DiagnosticArray, "/diagnostics", qos=200)
    twists = probe.collect(TwistStamped, "equilibrium/twist", qos=500)
    regs = Regulators(probe, names)
    regs.wait_matched()

    # Before any data: WARN "no data yet", not publishing.
    st = wait_status(diags, "model_node: m1", WARN, "no data yet", timeout=STARTUP)
    assert st.hardware_id == "helical_50mm"
    wait_status(diags, "model_node: equilibrium", WARN, "not publishing")

    regs.start()
    try:
        wait_until(lambda: len(twists) >= 5, WAIT, "twists from good data")
        wait_status(diags, "model_node: equilibrium", OK, "publishing")
        for a in names:
            wait_status(diags, f"model_node: {a}", OK)

        mark = len(diags)
        regs.values["m2"] = None  # the m2 regulator drops out
        st = wait_status(diags, "model_node: m2", ERROR, "stale", after=mark)
        stale_seen = time.time_ns()  # the node has called m2 stale: no round from here on may be used
        assert "no pressure for" in st.message
        overall = wait_status(
            diags, "model_node: equilibrium", ERROR, "not publishing", "m2", "stale", after=mark
        )
        assert "m1" not in overall.message and "m3" not in overall.message
        assert level(latest_status(diags, "model_node: m1", mark)) == OK
        # m1 and m3 keep coming (20 rounds of them), and the level is held (re-sent every
        # diagnostics_period after those rounds), not a one-off.
        wait_until(
            lambda: len(regs.rounds_since(stale_seen)) >= 20, WAIT, "m1 and m3 rounds while m2 is stale"
        )
        mark = len(diags)
        wait_status(diags, "model_node: m2", ERROR, "stale", after=mark)
        bad = {t for t, sent in regs.rounds_since(stale_seen) if "m2" not in sent}
        assert len(bad) >= 20

        mark = len(diags)
        regs.values["m2"] = ATM + 150e3  # back
        # The twist of a round with m2 in it (stamps are per round): DDS keeps one topic in
        # order, so every twist the node made before it has reached the probe too.
        wait_until(
            lambda: any(
                stamp_of(t) in {r for r, sent in regs.rounds_since(stale_seen) if "m2" in sent}
                for t in list(twists)
            ),
            WAIT,
            "a twist after m2 returned",
        )
        wait_status(diags, "model_node: m2", OK, after=mark)
        wait_status(diags, "model_node: equilibrium", OK, "publishing", after=mark)
        assert not [stamp_of(t) for t in list(twists) if stamp_of(t) in bad], (
            "twist published from a round while m2 was stale"
        )
        xi = twist_from_msg(twists[-1].twist)
        np.testing.assert_allclose(xi, helical_arm.equilibrium_twist([100e3, 150e3, 50e3]), atol=1e-9)
    finally:
        regs.stop()
    assert_clean_stop(procs, proc)


def test_nan_and_out_of_range_pressures_are_errors_and_never_used(ros, helical_arm, names):
    lo, hi = helical_arm.pressure_limits
    procs, probe = ros
    proc = start_model(procs, {"stale_timeout": 2.0, "diagnostics_period": 0.5})
    diags = probe.collect(DiagnosticArray, "/diagnostics", qos=200)
    states = probe.collect(EquilibriumState, "equilibrium/state", qos=500)
    regs = Regulators(probe, names)
    regs.wait_matched()
    regs.start()
    good = [100e3, 200e3, 50e3]
    try:
        wait_until(lambda: len(states) >= 3, STARTUP, "states from good data")
        cases = [
            (math.nan, "pressure is nan"),
            (math.inf, "pressure is inf"),
            (ATM + 512e3, "pressure 512000 Pa outside [0, 380000] Pa"),
            (ATM - 10e3, "pressure -10000 Pa outside [0, 380000] Pa"),
        ]

        def is_bad(v) -> bool:
            return not (isinstance(v, float) and math.isfinite(v)) or v == value

        for value, words in cases:
            mark = len(diags)
            regs.values["m3"] = value
            wait_status(diags, "model_node: m3", ERROR, words, after=mark)
            wait_status(diags, "model_node: equilibrium", ERROR, "not publishing", "m3", after=mark)
            seen = time.time_ns()  # the node has m3 in error: no round from here on may give a state
            wait_until(
                lambda: sum(is_bad(sent.get("m3")) for _, sent in regs.rounds_since(seen)) >= 10,
                WAIT,
                f"rounds with m3 {value}",
            )
            bad = {t for t, sent in regs.rounds_since(seen) if is_bad(sent.get("m3"))}
            mark = len(diags)
            regs.values["m3"] = ATM + good[2]
            # A state from a round with the good m3 again; the state topic is in order, so
            # any state from the bad rounds would have arrived before it.
            wait_until(
                lambda: any(
                    stamp_of(m)
                    in {t for t, sent in regs.rounds_since(seen) if sent.get("m3") == ATM + good[2]}
                    for m in list(states)
                ),
                WAIT,
                f"recovery after {value}",
            )
            assert not [m.pressures for m in list(states) if stamp_of(m) in bad], (
                f"published from a round with m3 {value}"
            )
            wait_status(diags, "model_node: m3", OK, after=mark)
            wait_status(diags, "model_node: equilibrium", OK, after=mark)

        # Within pressure_tolerance (2000 Pa) of the range: clipped into it, not an error.
        for value, clipped in ((ATM - 1500.0, lo), (ATM + hi + 1500.0, hi)):
            n = len(states)
            regs.values["m3"] = value
            wait_until(
                lambda: len(states) > n + 2 and states[-1].pressures[2] == clipped,
                WAIT,
                f"clipped {value - ATM} Pa",
            )
            np.testing.assert_allclose(
                twist_from_msg(states[-1].twist),
                helical_arm.equilibrium_twist([*good[:2], clipped]),
                atol=1e-9,
            )
    finally:
        regs.stop()

    # Nothing computed from bad data was ever published.
    for s in list(states):
        p = np.asarray(s.pressures)
        assert np.all(np.isfinite(p)) and np.all((p >= lo) & (p <= hi)), p
        np.testing.assert_allclose(twist_from_msg(s.twist), helical_arm.equilibrium_twist(p), atol=1e-9)
    assert_clean_stop(procs, proc)


def test_invalid_parameter_sets_are_refused_and_valid_ones_apply(ros, names):
    procs, probe = ros
    proc = start_model(procs, {"stale_timeout": 2.0})
    backbones = probe.collect(PoseArray, "equilibrium/backbone", qos=500)
    regs = Regulators(probe, names)
    regs.wait_matched()
    wait_until(
        lambda: probe.node.count_publishers("equilibrium/backbone") > 0, STARTUP, "model_node publishers"
    )

    refused = [
        ({"num_samples": 1}, "num_samples"),
        ({"num_samples": 5000}, "num_samples"),
        ({"stale_timeout": -1.0}, "stale_timeout"),
        ({"frame_id": ""}, "non-empty"),
        ({"frame_id": "/arm_base"}, "must not start with '/'"),
        ({"atmospheric_pressure": 1.0}, "atmospheric_pressure"),
        ({"publish_rate": -5.0}, "publish_rate"),
        ({"num_samples": 7.5}, "type"),
        ({"arm_config": "/tmp/other.yaml"}, "read-only"),
    ]
    for change, words in refused:
        (res,) = probe.set_parameters("model_node", change)
        assert not res.successful, change
        assert words in res.reason, (change, res.reason)

    regs.start()
    try:
        wait_until(lambda: len(backbones) >= 2, WAIT, "backbones")
        assert len(backbones[-1].poses) == 20 and backbones[-1].header.frame_id == "arm_base"
        (res,) = probe.set_parameters("model_node", {"num_samples": 7})
        assert res.successful, res.reason
        (res,) = probe.set_parameters("model_node", {"frame_id": "base_link"})
        assert res.successful, res.reason
        wait_until(
            lambda: len(backbones[-1].poses) == 7 and backbones[-1].header.frame_id == "base_link",
            WAIT,
            "7 poses in base_link",
        )
    finally:
        regs.stop()
    assert_clean_stop(procs, proc)


def test_bad_arm_config_exits_with_code_2_naming_the_file(ros, tmp_path):
    procs, _ = ros
    missing = tmp_path / "no_such_arm.yaml"
    broken = tmp_path / "broken_arm.yaml"
    broken.write_text(f"name: broken\nmuscle: {ARMS.parent / 'muscle.yaml'}\nactuators: []\n")
    for path in (missing, broken):
        proc = start_model(procs, {"arm_config": str(path)})
        assert proc.wait(STARTUP) == 2
        log = procs.log_of(proc)
        assert str(path) in log, log
        assert "Traceback" not in log, log
    # And a pressure_topics list of the wrong length is refused at start too.
    proc = start_model(procs, {"pressure_topics": ["a/pressure", "b/pressure"]})
    assert proc.wait(STARTUP) == 2
    assert "pressure_topics" in procs.log_of(proc)


def test_namespace_remap_moves_every_topic_but_diagnostics(ros, helical_arm, names):
    procs, probe = ros
    proc = start_model(procs, {"stale_timeout": 2.0}, ros_args=["-r", "__ns:=/arm1"])
    diags = probe.collect(DiagnosticArray, "/diagnostics", qos=200)
    twists = probe.collect(TwistStamped, "/arm1/equilibrium/twist", qos=500)
    backbones = probe.collect(PoseArray, "/arm1/equilibrium/backbone", qos=500)
    tips = probe.collect(PoseStamped, "/arm1/equilibrium/tip")
    stray = probe.collect(TwistStamped, "/equilibrium/twist")
    regs = Regulators(probe, names, prefix="/arm1/")
    regs.wait_matched()
    assert all(probe.node.count_subscribers(f"/regulators/{a}/pressure") == 0 for a in names)
    regs.start()
    try:
        wait_until(
            lambda: len(twists) >= 3 and len(backbones) >= 3 and tips,
            WAIT,
            "twists on /arm1/equilibrium/twist",
        )
        # The arm's statuses carry its namespace (two arms never collide on /diagnostics) ...
        eq = wait_status(diags, "arm1/model_node: equilibrium", OK, "publishing")
        st = latest_status(diags, "arm1/model_node: m1")
        assert eq.hardware_id == st.hardware_id == "arm1/helical_50mm"
        assert any(kv.value == "/arm1/regulators/m1/pressure" for kv in st.values), st.values
        assert latest_status(diags, "model_node: equilibrium") is None
        # ... and so do its frames: arm1/arm_base, without tf2's forbidden leading '/'
        assert (
            twists[-1].header.frame_id
            == backbones[-1].header.frame_id
            == tips[-1].header.frame_id
            == "arm1/arm_base"
        )
    finally:
        regs.stop()
    np.testing.assert_allclose(
        twist_from_msg(twists[-1].twist), helical_arm.equilibrium_twist([100e3, 200e3, 50e3]), atol=1e-9
    )
    # Nothing on the root namespace's topic, and no publisher of it on the graph (where the
    # node's /arm1 publishers are, as their messages came).
    assert stray == []
    assert (
        probe.node.count_publishers("/equilibrium/twist") == 0
        and probe.node.count_publishers("/arm1/equilibrium/twist") > 0
    )
    assert_clean_stop(procs, proc)


def test_publish_rate_republishes_the_latest_set_and_stops_when_stale(ros, helical_arm, names):
    procs, probe = ros
    proc = start_model(procs, {"publish_rate": 20.0, "stale_timeout": 1.0, "diagnostics_period": 0.5})
    twists = probe.collect(TwistStamped, "equilibrium/twist", qos=500)
    diags = probe.collect(DiagnosticArray, "/diagnostics", qos=200)
    pubs = [probe.publisher(FluidPressure, f"regulators/{a}/pressure") for a in names]
    wait_until(lambda: all(p.get_subscription_count() > 0 for p in pubs), STARTUP, "model_node subscriptions")
    warm_up = wait_flowing(pubs, twists)
    stamp = time.time_ns()
    for pub, g in zip(pubs, [300e3, 10e3, 120e3]):
        msg = FluidPressure(fluid_pressure=g + ATM)
        msg.header.stamp = ns_to_stamp(stamp)
        pub.publish(msg)  # once only
    # Several publications of the one set at the timer's rate...
    wait_until(lambda: sum(stamp_of(t) == stamp for t in list(twists)) >= 4, WAIT, "repeated twists")
    mine = [t for t in list(twists) if stamp_of(t) == stamp]
    first = twists.index(mine[0])
    assert all(stamp_of(t) == stamp for t in twists[first:])  # the timer repeats the latest set only
    assert all(stamp_of(t) in warm_up for t in twists[:first])
    np.testing.assert_allclose(
        twist_from_msg(mine[0].twist), helical_arm.equilibrium_twist([300e3, 10e3, 120e3]), atol=1e-9
    )

    # ...until the set goes stale (1 s): then silence. The node says so, and says it again
    # (three more reports at diagnostics_period 0.5 s), its count of twists published held:
    # no repeat after the set went stale (the staleness rule itself is test_pressure_set's).
    def published(st) -> int:
        return int({kv.key: kv.value for kv in st.values}["published"])

    mark = len(diags)
    st = wait_status(diags, "model_node: equilibrium", ERROR, "not publishing", "stale", after=mark)
    held = published(st)
    assert held >= len(mine)
    for _ in range(3):
        mark = len(diags)
        st = wait_status(diags, "model_node: equilibrium", ERROR, "stale", after=mark)
        assert published(st) == held, f"{published(st) - held} twists published after the set went stale"
    # A new set, once: its twist comes after every repeat of the old one on the topic.
    stamp2 = time.time_ns()
    for pub, g in zip(pubs, [100e3, 200e3, 50e3]):
        msg = FluidPressure(fluid_pressure=g + ATM)
        msg.header.stamp = ns_to_stamp(stamp2)
        pub.publish(msg)
    wait_until(lambda: by_stamp(twists, stamp2), WAIT, "the twist of the next set")
    # Every twist published before it has come (one topic is in order): no more than the
    # node had counted when the set went stale.
    before = [t for t in list(twists) if stamp_of(t) != stamp2]
    assert len(before) <= held, (
        f"{len(before)} twists before the next set, {held} published when the set went stale"
    )
    assert_clean_stop(procs, proc)


def test_sync_tolerance_publishes_only_sets_sampled_together(ros, helical_arm, names):
    procs, probe = ros
    # stale_timeout 2 s: the regulators (20 ms) stay fresh on a loaded machine.
    proc = start_model(procs, {"sync_tolerance": 0.001, "stale_timeout": 2.0, "diagnostics_period": 0.2})
    twists, states, _, _ = listen(probe)
    diags = probe.collect(DiagnosticArray, "/diagnostics", qos=200)
    regs = Regulators(probe, names, rate=50.0)  # started below; until then, `send` plays them by hand
    regs.wait_matched()
    warm_up = wait_flowing([regs.pubs[a] for a in names], states)

    def n_states() -> int:
        return sum(stamp_of(m) not in warm_up for m in list(states))

    def send(names, gauges, stamp_ns):
        for a, g in zip(names, gauges):
            msg = FluidPressure(fluid_pressure=float(g + ATM))
            msg.header.stamp = ns_to_stamp(stamp_ns)
            regs.pubs[a].publish(msg)

    t0 = time.time_ns()
    send(names, [100e3, 200e3, 50e3], t0)
    wait_until(lambda: by_stamp(states, t0), WAIT, "the state of the first set")
    # m1 of the next sample arrives before m2, m3 of this one: a complete but mixed set.
    t1 = t0 + 10_000_000
    send(["m1"], [300e3], t1)
    send(["m2", "m3"], [210e3, 60e3], t0 + 500_000)  # within 1 ms of t0, 9.5 ms from t1
    send(["m2", "m3"], [220e3, 70e3], t1)
    # The mixed set would carry the stamp t1 too (its newest), and come first on the topic:
    # the first state stamped t1 is the one from the sample taken together.
    st = wait_until(lambda: by_stamp(states, t1), WAIT, "the state of the second sample")
    mixed = [
        list(m.pressures)
        for m in list(states)
        if stamp_of(m) == t1 and not np.allclose(m.pressures, [300e3, 220e3, 70e3], atol=1e-6)
    ]
    assert not mixed, f"a set spread over 9.5 ms was published with sync_tolerance 1 ms: {mixed}"
    np.testing.assert_allclose(st.pressures, [300e3, 220e3, 70e3], atol=1e-6)
    np.testing.assert_allclose(
        twist_from_msg(st.twist), helical_arm.equilibrium_twist([300e3, 220e3, 70e3]), atol=1e-9
    )
    assert n_states() == 2

    # Regulators that keep sampling 5 ms apart: WARN after stale_timeout, nothing published.
    regs.stamp_offsets["m3"] = 5_000_000
    mark = len(diags)
    regs.start()
    try:
        st = wait_status(diags, "model_node: equilibrium", WARN, "inputs not synchronized", after=mark)
        assert int({kv.key: kv.value for kv in st.values}["unsynchronized sets skipped"]) > 0

        def spread_of(st) -> str:
            return {kv.key: kv.value for kv in st.values}["stamp spread [s]"]

        # The spread is 5 ms between rounds (a report caught between two rounds shows the gap
        # to the previous one, however long the probe took): wait for a report of 5 ms.
        wait_until(
            lambda: (
                (x := latest_status(diags, "model_node: equilibrium", mark)) is not None
                and spread_of(x) == "0.0050"
            ),
            WAIT,
            "a report of the 5 ms stamp spread",
        )
        for a in names:
            assert level(latest_status(diags, f"model_node: {a}", mark)) == OK  # the data itself is fine
        assert n_states() == 2
        # Sampled together again: publishing resumes by itself.
        mark = len(diags)
        regs.stamp_offsets["m3"] = 0
        wait_until(lambda: n_states() >= 5, WAIT, "states once the stamps line up")
        wait_status(diags, "model_node: equilibrium", OK, "publishing", after=mark)
        newest = states[-1]
        np.testing.assert_allclose(newest.pressures, [100e3, 200e3, 50e3], atol=1e-6)
    finally:
        regs.stop()

    # 0 switches it off: the latest sample of each actuator, whatever the stamps.
    (res,) = probe.set_parameters("model_node", {"sync_tolerance": 0.0})
    assert res.successful, res.reason
    t2 = time.time_ns()
    send(names, [10e3, 20e3, 30e3], t2)
    wait_until(
        lambda: by_stamp(states, t2), WAIT, "the set after sync was switched off"
    )  # DDS orders per topic only
    send(["m2"], [40e3], t2 + 50_000_000)
    send(["m1", "m3"], [50e3, 60e3], t2 - 50_000_000)
    st = wait_until(lambda: by_stamp(states, t2 + 50_000_000), WAIT, "the mixed set, with sync off")
    np.testing.assert_allclose(st.pressures, [50e3, 40e3, 60e3], atol=1e-6)
    assert_clean_stop(procs, proc)


def test_sigusr1_prints_the_stacks_and_the_node_keeps_running(ros):
    import os
    import signal

    procs, probe = ros
    proc = start_model(procs)
    wait_until(
        lambda: probe.node.count_publishers("equilibrium/twist") > 0, STARTUP, "model_node on the graph"
    )
    os.kill(proc.pid, signal.SIGUSR1)  # what bringup sends a child that does not stop
    wait_until(lambda: "most recent call first" in procs.log_of(proc), WAIT, "the stack dump in the log")
    assert proc.poll() is None  # only a report: the node runs on
    assert "in run_node" in procs.log_of(proc)  # the main thread's stack: spinning in runtime.run_node
    assert_clean_stop(procs, proc)


def test_kill_after_stack_dump_leaves_the_stacks_in_the_log(ros):
    from cctm_sim_driver.bringup import kill_after_stack_dump

    procs, probe = ros
    proc = start_model(procs)
    wait_until(
        lambda: probe.node.count_publishers("equilibrium/twist") > 0, STARTUP, "model_node on the graph"
    )
    kill_after_stack_dump(proc)  # what bringup does to a child that does not stop
    assert proc.returncode == -9
    assert "most recent call first" in procs.log_of(proc)


def test_visualization_rate_thins_backbone_and_markers_but_never_twist_and_state(ros, helical_arm, names):
    """Wiring of visualization_rate (its rule, on an injected clock, is test_rate_limit's):
    sets at 200 Hz each give a twist and a state; with a rate, backbone and markers are those
    of some of the published sets only, and the last set's shape comes; with rate 0, bursts
    of sets each get theirs. Rate changes at runtime take effect (the node runs the events
    executor: timers re-armed). Checked by stamps, waiting on conditions: no count in a time
    window, no rate measured."""
    procs, probe = ros
    proc = start_model(procs, {"visualization_rate": 10.0, "stale_timeout": 5.0})
    # Deep queues: a probe that falls behind under load loses nothing.
    twists, states, backbones, markers = (
        probe.collect(t, f"equilibrium/{name}", qos=5000)
        for t, name in (
            (TwistStamped, "twist"),
            (EquilibriumState, "state"),
            (PoseArray, "backbone"),
            (MarkerArray, "markers"),
        )
    )
    regs = Regulators(probe, names, rate=200.0)
    regs.wait_matched()
    wait_flowing(list(regs.pubs.values()), twists, states, backbones)

    def stamps(msgs, since):
        return [t for t in map(stamp_of, list(msgs)) if t >= since]

    def thinned(since, n=100):
        """Sets stamped since ``since``: the first n give a twist and a state each; some set's
        backbone is skipped (a later set's came, and the backbone topic is in order); every
        backbone and markers are of a published set (their twist comes)."""
        wait_until(lambda: len(stamps(twists, since)) >= n, STARTUP, f"{n} twists")
        first = set(sorted(stamps(twists, since))[:n])
        wait_until(lambda: first <= set(stamps(states, since)), STARTUP, f"the states of {n} twists")

        def skipped():
            tw, bb = stamps(twists, since), stamps(backbones, since)
            return bb and any(t not in bb and t < bb[-1] for t in tw)

        wait_until(skipped, STARTUP, "a set whose backbone was skipped")
        shown = set(stamps(backbones, since)) | set(stamps(markers, since))
        wait_until(
            lambda: shown <= set(stamps(twists, since)), STARTUP, "the twist of each set shown"
        )  # else never published

    regs.start()
    try:
        thinned(time.time_ns())
        (res,) = probe.set_parameters("model_node", {"visualization_rate": 0.0})
        assert res.successful, res.reason
        # Rate 0, by hand: the regulators paused (their last set answered), then bursts of 5
        # sets back to back, 1 ms apart in stamp: each set's backbone and markers come.
        values = dict(regs.values)
        regs.values.update({a: None for a in names})
        wait_until(lambda: regs.log and not regs.log[-1][1], STARTUP, "the regulators' thread to pause")
        last = max(t for t, sent in regs.log if len(sent) == len(names))
        wait_until(lambda: by_stamp(twists, last), STARTUP, "the twist of the regulators' last set")
        pubs = [regs.pubs[a] for a in names]
        for burst in range(3):
            t0 = time.time_ns()
            sent = [t0 + k * 1_000_000 for k in range(5)]
            for k, stamp in enumerate(sent):
                for pub, g in zip(pubs, [100e3 + 10e3 * k, 200e3, 50e3 + 20e3 * burst]):
                    msg = FluidPressure(fluid_pressure=float(g + ATM))
                    msg.header.stamp = ns_to_stamp(stamp)
                    pub.publish(msg)
            wait_until(
                lambda: all(set(sent) <= set(stamps(out, t0)) for out in (twists, backbones, markers)),
                STARTUP,
                f"the twist, backbone and markers of each set of burst {burst}",
            )
            assert set(stamps(twists, t0)) == set(sent)
        (res,) = probe.set_parameters("model_node", {"visualization_rate": 50.0})
        assert res.successful, res.reason
        since = time.time_ns()
        regs.values.update(values)
        thinned(since)
    finally:
        regs.stop()
    wait_until(lambda: not regs._thread.is_alive(), STARTUP, "the regulators' thread to end")
    wait_until(lambda: by_stamp(twists, regs.log[-1][0]), STARTUP, "the twist of the regulators' last set")
    # Two sets back to back, then nothing: the second comes within a period of the first
    # (or of a show just before), so it is held; the timer shows it all the same.
    t0 = time.time_ns()
    sent = [t0, t0 + 1_000_000]
    for stamp, g in zip(sent, ([30e3, 60e3, 90e3], [250e3, 20e3, 90e3])):
        for a, x in zip(names, g):
            regs.pubs[a].publish(
                FluidPressure(header=Header(stamp=ns_to_stamp(stamp)), fluid_pressure=x + ATM)
            )
    wait_until(lambda: set(sent) <= set(stamps(twists, t0)), STARTUP, "the twists of the two sets")
    bb = wait_until(lambda: by_stamp(backbones, sent[1]), STARTUP, "the last set's backbone")
    wait_until(lambda: by_stamp(markers, sent[1]), STARTUP, "the last set's markers")
    assert_pose_close(bb.poses[-1], helical_arm.tip_pose(helical_arm.equilibrium_twist([250e3, 20e3, 90e3])))
    assert_clean_stop(procs, proc)


def test_a_late_viewer_gets_the_last_shape_at_once(ros, helical_arm, names):
    """backbone, markers and tip are latched (transient local, depth 1): a viewer that
    subscribes after the arm stopped moving (no new sets) still gets the last shape."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    procs, probe = ros
    proc = start_model(procs, {"stale_timeout": 5.0})
    twists = probe.collect(TwistStamped, "equilibrium/twist")
    pubs = [probe.publisher(FluidPressure, f"regulators/{a}/pressure") for a in names]
    wait_until(lambda: all(p.get_subscription_count() > 0 for p in pubs), STARTUP, "model_node subscriptions")
    watch = probe.collect(PoseStamped, "equilibrium/tip")  # volatile: sees only what is published from now on
    sent = wait_flowing(pubs, twists, watch, gauge=(250e3, 20e3, 90e3))
    # Every set sent is answered; once the last one's tip is out, the node publishes no new
    # shape (visualization_rate 30 Hz shows each set at most once), so what a viewer joining
    # now gets can only come from the latched history.
    last = sent[-1]
    wait_until(lambda: by_stamp(watch, last), STARTUP, "the last set's tip")

    latched = QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
    )
    markers = probe.collect(MarkerArray, "equilibrium/markers", qos=latched)
    backbones = probe.collect(PoseArray, "equilibrium/backbone", qos=latched)
    tips = probe.collect(PoseStamped, "equilibrium/tip", qos=latched)
    wait_until(lambda: markers and backbones and tips, STARTUP, "the latched shape for a late subscriber")
    xi = helical_arm.equilibrium_twist([250e3, 20e3, 90e3])
    assert stamp_of(markers[0]) == stamp_of(backbones[0]) == stamp_of(tips[0]) == last
    assert markers[0].markers[0].header.frame_id == "arm_base"
    np.testing.assert_allclose(
        [[p.x, p.y, p.z] for p in markers[0].markers[0].points],
        helical_arm.backbone_poses(xi, 20)[:, :3, 3],
        atol=1e-9,
    )
    assert_pose_close(tips[0].pose, helical_arm.tip_pose(xi))
    assert_clean_stop(procs, proc)


def test_a_dropped_parameter_service_response_is_held_and_resent(ros):
    """The response re-send works under model_node's executor too (its parameter services):
    a caller whose response reader can never match makes Fast DDS drop the response; the node
    holds it, and meanwhile answers an ordinary caller."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    procs, probe = ros
    proc = start_model(procs)
    request = GetParameters.Request(names=["num_samples"])
    assert (
        probe.call(GetParameters, "/model_node/get_parameters", request, timeout=STARTUP)
        .values[0]
        .integer_value
        == 20
    )
    unmatched = QoSProfile(
        depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
    )
    deaf = probe.node.create_client(GetParameters, "/model_node/get_parameters", qos_profile=unmatched)
    deaf.call_async(GetParameters.Request(names=["num_samples"]))
    wait_until(lambda: "holding the response" in procs.log_of(proc), WAIT, "the dropped response held")
    assert (
        probe.call(GetParameters, "/model_node/get_parameters", request, timeout=WAIT).values[0].integer_value
        == 20
    )
    assert_clean_stop(procs, proc)


def test_atmospheric_pressure_is_what_the_node_subtracts(ros, helical_arm, names):
    """Absolute pressures minus the node's atmospheric_pressure (not the standard one) are the
    gauge values the model sees, at start-up and after a change at runtime."""
    procs, probe = ros
    proc = start_model(procs, {"atmospheric_pressure": 90_000.0, "stale_timeout": 10.0})
    twists, states, _, _ = listen(probe)
    pubs = [probe.publisher(FluidPressure, f"regulators/{a}/pressure") for a in names]
    wait_until(lambda: all(p.get_subscription_count() > 0 for p in pubs), STARTUP, "model_node subscriptions")
    gauge = np.array([150e3, 20e3, 60e3])
    for k, atm in enumerate([90_000.0, 97_000.0]):
        if k:
            (r,) = probe.set_parameters("model_node", {"atmospheric_pressure": atm})
            assert r.successful, r.reason
        stamp = 1_700_000_000_000_000_000 + k * 10**9
        for pub, g in zip(pubs, gauge):
            msg = FluidPressure(fluid_pressure=float(g + atm), variance=0.0)
            msg.header.stamp = ns_to_stamp(stamp)
            pub.publish(msg)
        st = wait_until(lambda: by_stamp(states, stamp), WAIT, f"state at atmosphere {atm}")
        np.testing.assert_allclose(st.pressures, gauge, rtol=0, atol=1e-6)
        np.testing.assert_allclose(
            twist_from_msg(st.twist), helical_arm.equilibrium_twist(gauge), rtol=0, atol=1e-9
        )
    assert_clean_stop(procs, proc)


def test_gravity_publishes_the_loaded_equilibrium_and_a_failed_solve_publishes_nothing(
    ros, helical_arm, names
):
    """With gravity the outputs are the loaded equilibrium (state.loaded, the loaded tip, the
    twist through it); back at zero the unloaded model; a load the solver cannot hold is a
    diagnostic and publishes nothing."""
    from cctm_model.lie.se3 import se3_exp

    procs, probe = ros
    g = [0.0, 0.0, -9.81]
    proc = start_model(
        procs,
        {
            "gravity": g,
            "tip_mass": 0.05,
            "visualization_rate": 0.0,
            "diagnostics_period": 0.2,
            "stale_timeout": 10.0,
        },
    )
    twists, states, backbones, _ = listen(probe)
    diags = probe.collect(DiagnosticArray, "/diagnostics", qos=200)
    pubs = [probe.publisher(FluidPressure, f"regulators/{a}/pressure") for a in names]
    wait_until(lambda: all(p.get_subscription_count() > 0 for p in pubs), STARTUP, "model_node subscriptions")
    gauge = (150e3, 20e3, 60e3)
    stamps = wait_flowing(pubs, states, gauge=gauge)
    st = next(m for m in list(states) if stamp_of(m) in stamps)
    want = helical_arm.with_masses(tip_mass=0.05).solve_loaded(
        np.array(gauge), gravity=g, num=39
    )  # (20 - 1) * 2 + 1 nodes: arm.equilibrium's at least 30
    assert want.converged and st.loaded
    tip = matrix_from_pose(st.tip_pose)
    np.testing.assert_allclose(tip, want.tip_pose, atol=1e-7)
    # The twist through the loaded tip, on the unloaded twist's branch (this arm turns more
    # than half a turn, so the principal log would be another twist): it is near the unloaded
    # one and exp of it is the loaded tip.
    xi = twist_from_msg(st.twist)
    np.testing.assert_allclose(se3_exp(xi), want.tip_pose, atol=1e-7)
    unloaded = helical_arm.equilibrium_twist(np.array(gauge))
    assert (
        np.linalg.norm(unloaded[3:]) > np.pi and np.linalg.norm(xi[3:] - unloaded[3:]) < 1.5
    )  # another branch is 2 pi away
    assert (
        np.linalg.norm(
            want.tip_pose[:3, 3] - helical_arm.tip_pose(helical_arm.equilibrium_twist(np.array(gauge)))[:3, 3]
        )
        > 1e-3
    )  # it sags
    bb = wait_until(lambda: by_stamp(backbones, stamp_of(st)), WAIT, "the loaded backbone")
    for pose, T in zip(bb.poses, want.poses[::2]):
        assert_pose_close(pose, T, atol=1e-7)

    (res,) = probe.set_parameters("model_node", {"gravity": [0.0, 0.0, 0.0]})
    assert res.successful, res.reason
    stamp = time.time_ns()
    for pub, p in zip(pubs, gauge):
        pub.publish(FluidPressure(header=Header(stamp=ns_to_stamp(stamp)), fluid_pressure=p + ATM))
    st = wait_until(lambda: by_stamp(states, stamp), WAIT, "the unloaded state")
    assert not st.loaded
    np.testing.assert_allclose(
        twist_from_msg(st.twist), helical_arm.equilibrium_twist(np.array(gauge)), atol=1e-9
    )

    (res,) = probe.set_parameters("model_node", {"gravity": [0.0, 0.0, -1.0e6]})  # no arm holds this
    assert res.successful, res.reason
    stamp = time.time_ns()
    for pub, p in zip(pubs, gauge):
        pub.publish(FluidPressure(header=Header(stamp=ns_to_stamp(stamp)), fluid_pressure=p + ATM))
    wait_status(diags, "model_node: equilibrium", WARN, "loaded equilibrium not converged")
    # Positive control: back to no load, a later set is answered; each topic is in order, so
    # anything published from the failed set would have come before it.
    (res,) = probe.set_parameters("model_node", {"gravity": [0.0, 0.0, 0.0]})
    assert res.successful, res.reason
    later = time.time_ns()
    for pub, p in zip(pubs, gauge):
        pub.publish(FluidPressure(header=Header(stamp=ns_to_stamp(later)), fluid_pressure=p + ATM))
    wait_until(
        lambda: by_stamp(states, later) and by_stamp(twists, later) and by_stamp(backbones, later),
        WAIT,
        "the set after the failed solve",
    )
    assert (
        by_stamp(states, stamp) is None
        and by_stamp(twists, stamp) is None
        and by_stamp(backbones, stamp) is None
    )
    (res,) = probe.set_parameters("model_node", {"gravity": [0.0, 0.0]})
    assert not res.successful and "3 finite values" in res.reason
    assert_clean_stop(procs, proc)
