"""cctm-bag record / play on a live graph: the probe publishes known sequences; the recorder
stores them as received, with the receive time as log time; the player republishes them
(rate, topic selection, remap, namespace, start offset, /clock, loop); SIGINT, --duration and
SIGKILL leave readable bags.

These are wiring tests: they wait on conditions (a message seen, a flushed file holding what
was sent), never on a time window, and assert no latency. When each message is due
(rate, offset, pause, step, /clock ticks, --delay) is tested on an injected clock in
test_bag_play_timing.py."""

from __future__ import annotations

import shutil
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from helpers import first_chunk, flushed
from ros_harness import executable, settled, wait_until

from cctm_model.bag import BagReader, BagWarning, BagWriter, make_typestore

GAPS = [0.03, 0.08, 0.15, 0.05, 0.11]  # [s] between consecutive published messages (the recorded pattern)


def cctm_bag() -> str:
    return executable("cctm_model", "cctm-bag")


def start(procs, *args, label="cctm-bag"):
    return procs.run([cctm_bag(), *map(str, args)], label)


def stop_cleanly(procs, proc) -> str:
    rc = procs.stop(proc)
    log = procs.log_of(proc)
    assert rc == 0, log
    assert "Traceback" not in log, log
    return log


def wait_exit(procs, proc, timeout=30.0) -> str:
    proc.wait(timeout)
    log = procs.log_of(proc)
    assert proc.returncode == 0, log
    assert "Traceback" not in log, log
    return log


def subscribed(*pubs) -> bool:
    return all(p.get_subscription_count() > 0 for p in pubs)


def read(path: Path) -> list:
    with BagReader(path) as r:
        assert r.report.clean, r.report.problems
        return sorted(r.messages(), key=lambda m: m.timestamp)


@pytest.fixture
def two_topic_bag(tmp_path):
    """/a and /b (std_msgs/String), 11 messages each over 1.0 s, written offline."""
    ts = make_typestore()
    String = ts.types["std_msgs/msg/String"]
    t0 = 1_700_000_000 * 10**9
    with BagWriter(tmp_path / "ab", typestore=ts) as w:
        w.add_topic("/a", "std_msgs/msg/String")
        w.add_topic("/b", "std_msgs/msg/String")
        for k in range(11):
            w.write_message("/a", t0 + k * 100_000_000, String(data=f"a{k}"))
            w.write_message("/b", t0 + k * 100_000_000 + 50_000_000, String(data=f"b{k}"))
    return tmp_path / "ab", t0


# ----------------------------------------------------------------------------- tests


def test_record_play_record_gives_the_same_messages(ros, tmp_path):
    from geometry_msgs.msg import Pose
    from sensor_msgs.msg import FluidPressure
    from std_msgs.msg import String

    from cctm_msgs.msg import TagObservations

    procs, probe = ros
    topics = ["/regulators/m1/pressure", "/camera/tags", "/chatter"]
    pubs = [
        probe.publisher(FluidPressure, topics[0]),
        probe.publisher(TagObservations, topics[1]),
        probe.publisher(String, topics[2]),
    ]
    rec1 = start(procs, "record", "-o", tmp_path / "rec1", "--topics", *topics, label="record1")
    # The recorder subscribes to topics it has found on the graph, so it knows our writers
    # when its readers exist; once they see its readers, nothing is lost.
    wait_until(lambda: subscribed(*pubs), 20, "the recorder's subscriptions")

    published = []  # (wall time [ns] just before publishing, topic index, value)
    for k in range(30):
        i = k % 3
        if i == 0:
            msg = FluidPressure(fluid_pressure=101325.0 + 1000.0 * k, variance=0.5)
        elif i == 1:
            pose = Pose()
            pose.position.x = 0.01 * k
            msg = TagObservations(
                tag_ids=[k],
                arc_positions=[1.0],
                poses=[pose],
                position_stddev=[0.0],
                orientation_stddev=[0.0],
            )
        else:
            msg = String(data=f"message {k}")
        published.append((time.time_ns(), i, k))
        pubs[i].publish(msg)
        time.sleep(GAPS[k % len(GAPS)])
    wait_until(
        lambda: len(flushed(tmp_path / "rec1")) == 30, 30, "the recorder to have flushed all 30 messages"
    )
    stopped = time.time_ns()
    stop_cleanly(procs, rec1)

    first = read(tmp_path / "rec1")
    # every message once (order per topic is checked by the values below; DDS does not order
    # across topics)
    assert sorted(topics.index(m.topic) for m in first) == sorted(i for _, i, _ in published)
    with BagReader(tmp_path / "rec1") as r:
        values = {m.topic: [] for m in first}
        for m, obj in r.decoded():
            values[m.topic].append(obj)
    assert [p.fluid_pressure for p in values[topics[0]]] == [101325.0 + 1000.0 * k for k in range(0, 30, 3)]
    assert [t.poses[0].position.x for t in values[topics[1]]] == [0.01 * k for k in range(1, 30, 3)]
    assert [s.data for s in values[topics[2]]] == [f"message {k}" for k in range(2, 30, 3)]
    # The log time is the receive time (wall clock): after the message was published, before
    # the recorder was stopped. Causal bounds only, whatever the load.
    for topic_index, topic in enumerate(topics):
        sent = [t for t, i, _ in published if i == topic_index]
        logged = [m.timestamp for m in first if m.topic == topic]
        assert all(s <= t <= stopped for s, t in zip(sent, logged)), (topic, sent, logged)
    # the recorder's bag (flushed chunk by chunk) decodes with the independent mcap reader too
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (mcap,) = (tmp_path / "rec1").glob("*.mcap")
    with open(mcap, "rb") as fh:
        decoded = list(
            make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(log_time_order=True)
        )
    assert [(ch.topic, msg.log_time, msg.data) for _, ch, msg, _ in decoded] == [
        (m.topic, m.timestamp, m.data) for m in first
    ]
    assert [ros.poses[0].position.x for _, ch, _, ros in decoded if ch.topic == topics[1]] == [
        0.01 * k for k in range(1, 30, 3)
    ]

    wait_until(lambda: not any(p.get_subscription_count() for p in pubs), 10, "the first recorder to leave")
    rec2 = start(procs, "record", "-o", tmp_path / "rec2", "--topics", *topics, label="record2")
    wait_until(lambda: subscribed(*pubs), 20, "the second recorder's subscriptions")
    wait_exit(procs, start(procs, "play", tmp_path / "rec1", "--wait-for-subscribers", 10, label="play"))
    wait_until(
        lambda: len(flushed(tmp_path / "rec2")) == 30,
        30,
        "the second recorder to have flushed the 30 replayed messages",
    )
    stop_cleanly(procs, rec2)

    second = read(tmp_path / "rec2")
    # bytes equal, in order on each topic (DDS orders per writer, not across topics: on this
    # loaded machine one late datagram repair can let a later message of another topic pass)
    for topic in topics:
        assert [m.data for m in second if m.topic == topic] == [m.data for m in first if m.topic == topic], (
            topic
        )
    assert len(second) == len(first)
    # the player republishes in log-time order: on each topic the replayed log times keep the
    # recorded order (the spacing itself is test_bag_play_timing's)
    for topic in topics:
        stamps = [m.timestamp for m in second if m.topic == topic]
        assert stamps == sorted(stamps), topic


def test_rate_topic_selection_remap_and_namespace(ros, two_topic_bag):
    """--topics /a --remap /a:=/renamed: /a goes out as /renamed only, /b not at all; then
    /b alone at rate 2 (the positive control: the /b subscription hears it when it is
    played); --namespace /arm1 moves both topics, none is left at the root. What the rate
    does to the timing is test_bag_play_timing's."""
    from std_msgs.msg import String

    procs, probe = ros
    bag, _ = two_topic_bag
    renamed = probe.collect(String, "/renamed")
    plain_a = probe.collect(String, "/a")
    plain_b = probe.collect(String, "/b")
    in_ns = {t: probe.collect(String, f"/arm1/{t}") for t in ("a", "b")}

    def data(msgs):
        return [m.data for m in list(msgs)]

    wait_exit(
        procs,
        start(
            procs,
            "play",
            bag,
            "--topics",
            "/a",
            "--remap",
            "/a:=/renamed",
            "--wait-for-subscribers",
            10,
            label="play_remap",
        ),
    )
    wait_until(lambda: len(renamed) == 11, 10, "all of /a on /renamed")
    assert data(renamed) == [f"a{k}" for k in range(11)]
    settled(probe, ["/a", "/b"], lambda: data(plain_a) + data(plain_b))
    assert data(plain_a) == ["marker /a"] and data(plain_b) == [
        "marker /b"
    ]  # /a was renamed, /b not selected
    plain_a.clear(), plain_b.clear()

    wait_exit(
        procs,
        start(
            procs, "play", bag, "--rate", 2, "--topics", "/b", "--wait-for-subscribers", 10, label="play_b"
        ),
    )
    wait_until(lambda: len(plain_b) == 11, 10, "all of /b")
    assert data(plain_b) == [f"b{k}" for k in range(11)]
    plain_b.clear()

    log = wait_exit(
        procs,
        start(procs, "play", bag, "--namespace", "/arm1", "--wait-for-subscribers", 10, label="play_ns"),
    )
    assert "playing /a [std_msgs/msg/String] reliable volatile as /arm1/a" in log, log
    wait_until(lambda: len(in_ns["a"]) == 11 and len(in_ns["b"]) == 11, 10, "both topics in /arm1")
    assert data(in_ns["a"]) == [f"a{k}" for k in range(11)] and data(in_ns["b"]) == [
        f"b{k}" for k in range(11)
    ]
    settled(probe, ["/a", "/b", "/renamed"], lambda: data(plain_a) + data(plain_b) + data(renamed))
    assert (
        data(plain_a) == ["marker /a"]
        and data(plain_b) == ["marker /b"]
        and renamed[-1].data == "marker /renamed"
    )


def test_clock_and_start_offset(ros, two_topic_bag):
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    procs, probe = ros
    bag, t0 = two_topic_bag
    clock = probe.collect(Clock, "/clock", qos=200)
    got_a = probe.collect(String, "/a")
    wait_exit(
        procs,
        start(
            procs,
            "play",
            bag,
            "--topics",
            "/a",
            "--start-offset",
            0.45,
            "--clock",
            50,
            "--wait-for-subscribers",
            10,
            label="play",
        ),
    )
    wait_until(lambda: len(got_a) == 6, 10, "the messages after the offset")
    assert [m.data for m in got_a] == [f"a{k}" for k in range(5, 11)]
    stamps = np.array([c.clock.sec * 10**9 + c.clock.nanosec for c in clock])
    # /clock carries the bag time from the offset on (its rate and values against wall time
    # are test_bag_play_timing's): several ticks, never going back, inside the played span
    assert len(stamps) >= 2 and np.all(np.diff(stamps) >= 0)
    # a tick taken late is a little past the last message (1.0 s); wall time would be decades off
    assert stamps[0] >= t0 + 450_000_000 and stamps[-1] < t0 + 2_000_000_000


def test_loop_until_sigint(ros, two_topic_bag):
    from std_msgs.msg import String

    procs, probe = ros
    bag, _ = two_topic_bag
    got = probe.collect(String, "/b")
    player = start(
        procs,
        "play",
        bag,
        "--loop",
        "--rate",
        4,
        "--topics",
        "/b",
        "--wait-for-subscribers",
        10,
        label="play",
    )
    wait_until(lambda: len(got) >= 25, 20, "more than two passes")
    log = stop_cleanly(procs, player)
    assert "interrupted" in log
    assert [m.data for m in got[:22]] == [f"b{k}" for k in range(11)] * 2


def test_sigint_and_duration_leave_valid_bags(ros, tmp_path):
    from std_msgs.msg import String

    procs, probe = ros
    pub = probe.publisher(String, "/chatter")
    stop = threading.Event()

    def chatter():
        k = 0
        while not stop.is_set():
            pub.publish(String(data=f"c{k}"))
            k += 1
            time.sleep(0.02)

    talker = threading.Thread(target=chatter, daemon=True)
    talker.start()
    try:
        # --duration: stops by itself (every topic but the hidden ones, with --all). The
        # duration counts from start-up, discovery included; on a loaded machine DDS can miss
        # the first participant announcements and find /chatter only at the next periodic one
        # (seen: 3.5 s), so the duration leaves room for that and the check is that the
        # recorder subscribed well inside it.
        timed = start(
            procs, "record", "-o", tmp_path / "timed", "--all", "--duration", 10, label="record_timed"
        )
        wait_until(lambda: pub.get_subscription_count() > 0, 8, "the timed recorder's subscription")
        log = wait_exit(procs, timed, 30)
        assert "recording /chatter" in log and "wrote" in log, log
        # SIGINT while messages keep arriving
        wait_until(lambda: pub.get_subscription_count() == 0, 10, "the first recorder to leave")
        until_sigint = start(
            procs, "record", "-o", tmp_path / "sigint", "--topics", "/chatter", label="record_sigint"
        )
        wait_until(lambda: pub.get_subscription_count() > 0, 20, "the recorder's subscription")
        wait_until(lambda: len(flushed(tmp_path / "sigint")) >= 20, 30, "20 messages recorded and flushed")
        stop_cleanly(procs, until_sigint)
    finally:
        stop.set()
        talker.join()
    for name in ("sigint", "timed"):
        assert (tmp_path / name / "metadata.yaml").is_file()
        with BagReader(tmp_path / name) as r:
            assert r.report.mode == "rosbags" and r.report.clean
            assert r.topics["/chatter"].count >= 20
            data = [m.data for m in r.messages(["/chatter"])]
            assert len(set(data)) == len(data)
    with BagReader(tmp_path / "timed") as r:
        assert "/rosout" not in r.topics and "/parameter_events" not in r.topics  # --all hides them


def test_default_topics_of_an_arm_namespace_with_the_python_api(ros, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import TwistStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import FluidPressure

    from cctm_model.ros.bag.record import RecordOptions, record
    from cctm_msgs.msg import TagObservations

    procs, probe = ros
    wanted = {
        "/arm1/regulators/m1/pressure": FluidPressure,
        "/arm1/regulators/m2/setpoint": FluidPressure,
        "/arm1/equilibrium/twist": TwistStamped,
        "/arm1/camera/tags": TagObservations,
        "/arm1/desired_twist": TwistStamped,
    }
    others = {
        "/regulators/m1/pressure": FluidPressure,  # another namespace
        "/arm1/regulators/m1/extra": FluidPressure,
        "/arm1/other": TwistStamped,
    }
    pubs = {t: probe.publisher(c, t) for t, c in {**wanted, **others}.items()}
    # /diagnostics published best-effort: a reliable subscription would never match it
    pubs["/diagnostics"] = probe.node.create_publisher(
        DiagnosticArray, "/diagnostics", QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    )
    stop = threading.Event()
    out: dict = {}
    lines: list = []
    worker = threading.Thread(
        target=lambda: out.setdefault(
            "result",
            record(
                None,
                tmp_path / "arm1",
                stop_event=stop,
                log=lines.append,
                options=RecordOptions(
                    namespace="/arm1", domain_id=procs.domain_id, install_signal_handlers=False
                ),
            ),
        ),
        daemon=True,
    )
    worker.start()
    recorded = [*wanted, "/diagnostics"]
    wait_until(lambda: subscribed(*(pubs[t] for t in recorded)), 20, "the recorder's subscriptions")
    for k in range(3):
        for topic, pub in pubs.items():
            pub.publish((wanted | others).get(topic, DiagnosticArray)())
    wait_until(
        lambda: len(flushed(tmp_path / "arm1")) == 3 * len(recorded),
        30,
        "the recorder to have flushed 3 of each recorded topic",
    )
    stop.set()
    worker.join(20)
    result = out["result"]
    assert set(result.topics) == set(recorded), lines
    assert result.counts == {t: 3 for t in recorded}
    assert result.stopped_by == "stop_event"
    with BagReader(tmp_path / "arm1") as r:
        assert {t: i.count for t, i in r.topics.items()} == {t: 3 for t in recorded}
        assert r.topics["/diagnostics"].msgtype == "diagnostic_msgs/msg/DiagnosticArray"
        assert all(i.msgdef for i in r.topics.values())  # definitions embedded


def test_truncated_bag_plays_what_is_readable_in_time_order(ros, two_topic_bag, tmp_path):
    from std_msgs.msg import String

    procs, probe = ros
    bag, _ = two_topic_bag
    cut = tmp_path / "cut"
    shutil.copytree(bag, cut)
    (mcap,) = cut.glob("*.mcap")
    data = mcap.read_bytes()
    pos, end = first_chunk(data)
    mcap.write_bytes(data[: (pos + end) // 2])  # cut in the middle of the chunk: a prefix survives
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagWarning)
        with BagReader(cut) as r:
            assert r.report.mode == "recovery scan"
            readable = [(m.timestamp, obj.data) for m, obj in r.decoded()]
    assert 0 < len(readable) < 22
    expected = [data for _, data in sorted(readable)]
    assert expected[:3] == ["a0", "b0", "a1"]
    got = []
    for topic in ("/a", "/b"):
        probe.node.create_subscription(String, topic, lambda m: got.append(m.data), 50)
    log = wait_exit(procs, start(procs, "play", cut, "--wait-for-subscribers", 10, label="play"))
    assert "warning" in log and "cut off" in log, log
    wait_until(lambda: len(got) == len(readable), 10, "every readable message")
    settled(probe, ["/a", "/b"], lambda: list(got))
    assert got[:-2] == expected and sorted(got[-2:]) == [
        "marker /a",
        "marker /b",
    ]  # a0 b0 a1 b1 ...: time order across the two topics, nothing more


def test_bad_arguments_are_clear_errors(tmp_path, two_topic_bag):
    """No graph needed: each refused before any ROS traffic, exit code 2, no traceback."""
    import subprocess

    bag, _ = two_topic_bag
    (tmp_path / "taken").mkdir()
    cases = [
        (["play", tmp_path / "nothing"], "no such bag"),
        (["play", bag, "--topics", "/nope"], "no topic /nope in the bag"),
        (["play", bag, "--remap", "/a=/b"], "FROM:=TO"),
        (["play", bag, "--start-offset", "5"], "no messages after the start offset"),
        (["play", bag, "--rate", "0"], "must be > 0"),
        (["record", "-o", tmp_path / "taken", "--duration", "1"], "exists already"),
        (["info", tmp_path / "nothing"], "no such bag"),
    ]
    for args, message in cases:
        res = subprocess.run([cctm_bag(), *map(str, args)], capture_output=True, text=True, timeout=60)
        assert res.returncode == 2, (args, res.stdout, res.stderr)
        assert message in res.stderr, (args, res.stderr)
        assert "Traceback" not in res.stderr


def test_a_recorder_killed_with_sigkill_keeps_everything_it_flushed(ros, tmp_path):
    """README: the recorder flushes about once a second, so a killed recorder loses at most
    the last second. Messages the running recorder has flushed (seen on disk before the
    kill, without any stop) survive a kill -9 in order, with what it flushed after them: the
    bag reads (recovery scan: no metadata.yaml) as a prefix of what was sent."""
    import os
    import signal

    from std_msgs.msg import String

    procs, probe = ros
    pub = probe.publisher(String, "/chatter")
    rec = start(procs, "record", "-o", tmp_path / "killed", "--topics", "/chatter", label="record")
    wait_until(lambda: pub.get_subscription_count() > 0, 20, "the recorder's subscription")
    for k in range(10):
        pub.publish(String(data=f"c{k}"))
    wait_until(
        lambda: len(flushed(tmp_path / "killed")) == 10, 30, "the first 10 on disk while the recorder runs"
    )
    for k in range(10, 20):
        pub.publish(String(data=f"c{k}"))
    os.killpg(rec.pid, signal.SIGKILL)
    rec.wait(10)
    assert rec.returncode == -signal.SIGKILL
    assert not (tmp_path / "killed" / "metadata.yaml").exists()  # it never closed the bag
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagWarning)
        with BagReader(tmp_path / "killed") as r:
            assert r.report.mode == "recovery scan"
            got = [obj.data for _, obj in r.decoded()]
    assert 10 <= len(got) <= 20 and got == [f"c{k}" for k in range(len(got))], got
