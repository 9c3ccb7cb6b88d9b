"""cctm-bag against ros2 bag (Jazzy): the metadata Jazzy writes (version 9, ros_distro,
QoS per topic), splitting and zstd compression, topic regex and exclusions, playback end,
start paused, pause/step from the keyboard in a real terminal (tmux), recorded QoS honoured
on replay (a transient-local topic replays latched), record with --use-sim-time."""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
import textwrap
import uuid
import warnings
from pathlib import Path

import pytest
import yaml
from ros_harness import executable, settled, wait_until

from cctm_model.bag import BagError, BagReader, BagWarning, BagWriter, make_typestore

T0 = 1_700_000_000 * 10**9
ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"


def cctm_bag() -> str:
    return executable("cctm_model", "cctm-bag")


def qos(reliability="reliable", durability="volatile", depth=1):
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    inf = QosTime(2147483647, 4294967295)
    return Qos(
        QosHistory.KEEP_LAST,
        depth,
        QosReliability[reliability.upper()],
        QosDurability[durability.upper()],
        inf,
        inf,
        QosLiveliness.AUTOMATIC,
        inf,
        False,
    )


def write_bag(path, topics: dict, n=11, period=100_000_000, **kw) -> Path:
    """std_msgs/String topics {name: qos list}, n messages each, ``period`` [ns] apart
    (topic i shifted by i*period/len); data '<last name component><k>'."""
    ts = make_typestore()
    String = ts.types["std_msgs/msg/String"]
    with BagWriter(path, typestore=ts, **kw) as w:
        for name, profiles in topics.items():
            w.add_topic(name, "std_msgs/msg/String", profiles)
        for k in range(n):
            for i, name in enumerate(topics):
                w.write_message(
                    name,
                    T0 + k * period + i * period // len(topics),
                    String(data=f"{name.rsplit('/', 1)[-1]}{k}"),
                )
    return Path(path)


def strings(path) -> list[tuple[str, int, str]]:
    with BagReader(path) as r:
        assert r.report.clean, r.report.problems
        return [(m.topic, m.timestamp, obj.data) for m, obj in r.decoded()]


def metadata(path) -> dict:
    return yaml.safe_load((Path(path) / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def run_cli(*args, timeout=60) -> subprocess.CompletedProcess:
    return subprocess.run([cctm_bag(), *map(str, args)], capture_output=True, text=True, timeout=timeout)


# ------------------------------------------------------------------ writer (no ROS graph)


def test_metadata_is_what_jazzy_writes(tmp_path):
    bag = write_bag(tmp_path / "b", {"/latched": [qos("reliable", "transient_local", 1)], "/a": []}, n=3)
    meta = metadata(bag)
    assert meta["version"] == 9 and meta["ros_distro"] == "jazzy"
    assert meta["custom_data"] == {}  # a mapping: Jazzy's parser takes no null there
    topics = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    (profile,) = topics["/latched"]["topic_metadata"][
        "offered_qos_profiles"
    ]  # v9: a list of mappings, policy names
    assert (profile["reliability"], profile["durability"], profile["history"], profile["depth"]) == (
        "reliable",
        "transient_local",
        "keep_last",
        1,
    )
    assert topics["/a"]["topic_metadata"]["offered_qos_profiles"] == []
    assert {n: t["message_count"] for n, t in topics.items()} == {"/latched": 3, "/a": 3}
    with BagReader(bag) as r:  # and the reader gives the profiles back
        assert [(q.reliability.name, q.durability.name) for q in r.topics["/latched"].qos] == [
            ("RELIABLE", "TRANSIENT_LOCAL")
        ]


def test_split_by_duration_and_by_size(tmp_path):
    plain = strings(write_bag(tmp_path / "plain", {"/a": [], "/b": []}, period=200_000_000))
    by_time = write_bag(tmp_path / "t", {"/a": [], "/b": []}, period=200_000_000, max_bag_duration=0.75)
    meta = metadata(by_time)
    # messages every 0.1 s over 0-2.1 s; a message 0.75 s or more after a file's first starts
    # the next: 0-0.7 s, 0.8-1.5 s, 1.6-2.1 s
    assert meta["relative_file_paths"] == ["t_0.mcap", "t_1.mcap", "t_2.mcap"]
    assert [f["message_count"] for f in meta["files"]] == [8, 8, 6]
    assert sorted(p.name for p in by_time.iterdir()) == ["metadata.yaml", "t_0.mcap", "t_1.mcap", "t_2.mcap"]
    assert meta["message_count"] == 22 and meta["duration"]["nanoseconds"] == 2_100_000_000
    assert strings(by_time) == plain  # every message, in order, over the files
    # each message is 2 bytes of text + 8 of CDR: a new file every 5 messages at 50 bytes
    by_size = write_bag(tmp_path / "s", {"/a": []}, max_bag_size=50)
    assert [f["message_count"] for f in metadata(by_size)["files"]] == [5, 5, 1]
    assert [d for _, _, d in strings(by_size)] == [f"a{k}" for k in range(11)]
    with pytest.raises(BagError, match="max bag size"):
        BagWriter(tmp_path / "bad", max_bag_size=0)


def test_zstd_compression_per_file_and_per_message(tmp_path):
    plain = strings(write_bag(tmp_path / "plain", {"/a": []}))
    whole = write_bag(tmp_path / "f", {"/a": []}, compression_mode="file")
    meta = metadata(whole)
    assert (meta["compression_mode"], meta["compression_format"]) == ("file", "zstd")
    assert meta["relative_file_paths"] == ["f.mcap.zstd"]
    assert (whole / "f.mcap.zstd").read_bytes().startswith(ZSTD_MAGIC)
    assert strings(whole) == plain
    each = write_bag(tmp_path / "m", {"/a": []}, compression_mode="message")
    meta = metadata(each)
    assert (meta["compression_mode"], meta["compression_format"]) == ("message", "zstd")
    from mcap.reader import make_reader

    with open(each / "m.mcap", "rb") as fh:
        raw = [msg.data for _, _, msg in make_reader(fh).iter_messages()]
    assert len(raw) == 11 and all(d.startswith(ZSTD_MAGIC) for d in raw)
    assert strings(each) == plain  # decompressed on reading
    with pytest.raises(BagError, match="compression mode"):
        BagWriter(tmp_path / "bad", compression_mode="lz4")


def test_killed_splitting_writer_leaves_every_flushed_file_readable(tmp_path):
    """Killed in its second file: the first (closed) and what the second flushed are read."""
    script = textwrap.dedent(
        f"""
        import os
        from cctm_model.bag import BagWriter, make_typestore
        ts = make_typestore()
        String = ts.types["std_msgs/msg/String"]
        w = BagWriter({str(tmp_path / "killed")!r}, typestore=ts, max_bag_duration=1.0)
        w.add_topic("/c", "std_msgs/msg/String")
        for k in range(15):
            w.write_message("/c", 10**9 + k * 10**8, String(data=f"m{{k}}"))
        w.flush()
        w.write_message("/c", 10**9 + 15 * 10**8, String(data="lost"))
        os._exit(0)
        """
    )
    subprocess.run([sys.executable, "-c", script], check=True, timeout=60)
    assert (tmp_path / "killed" / "killed_0.mcap").is_file() and (tmp_path / "killed" / "killed_1").is_dir()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagWarning)
        with BagReader(tmp_path / "killed") as r:
            got = sorted((m.timestamp, obj.data) for m, obj in r.decoded())
    assert [d for _, d in got] == [f"m{k}" for k in range(15)]


def test_info_shows_the_offered_qos_of_each_topic(tmp_path):
    from cctm_model.ros.bag.cli import format_info

    bag = write_bag(
        tmp_path / "b",
        {"/latched": [qos("reliable", "transient_local", 1)], "/fast": [qos("best_effort")] * 2, "/none": []},
        n=2,
    )
    with BagReader(bag) as r:
        lines = format_info(r).splitlines()
    after = {
        lines[i].split()[0]: lines[i + 1].strip() for i in range(len(lines) - 1) if lines[i].startswith("  /")
    }
    assert after["/latched"] == "qos: reliable, transient_local, keep_last(1)"
    assert after["/fast"] == "qos: best_effort, volatile, keep_last(1) (2 publishers)"
    assert not after["/none"].startswith("qos")
    res = run_cli("info", bag)
    assert res.returncode == 0 and "qos: reliable, transient_local, keep_last(1)" in res.stdout, res.stderr


# ------------------------------------------------------------- play/record policy (pure)


def test_topic_selection_for_play():
    from cctm_model.ros.bag.play import select_topics

    bag = ["/a", "/b", "/arm1/pressure", "/arm1/setpoint"]
    assert select_topics(bag) == set(bag)
    assert select_topics(bag, topics=["/a", "b"]) == {"/a", "/b"}
    assert select_topics(bag, regex="^/arm1") == {"/arm1/pressure", "/arm1/setpoint"}
    assert select_topics(bag, topics=["a"], regex="point") == {"/a", "/arm1/setpoint"}  # union
    assert select_topics(bag, exclude_regex="arm") == {"/a", "/b"}
    assert select_topics(bag, regex="arm", exclude_topics=["/arm1/pressure"]) == {"/arm1/setpoint"}
    with pytest.raises(BagError, match="no topic /c in the bag"):
        select_topics(bag, topics=["/c"])
    with pytest.raises(BagError, match="no topic of the bag is left"):
        select_topics(bag, regex="nothing")
    with pytest.raises(ValueError, match="--regex '\\(' is not a regular expression"):
        select_topics(bag, regex="(")


def test_topic_selection_for_record():
    from cctm_model.ros.bag.record import make_selector

    graph = ["/arm1/regulators/m1/pressure", "/arm1/other", "/chatter", "/rosout", "/diagnostics"]

    def picked(*patterns, **kw):
        sel = make_selector(patterns or None, kw.pop("namespace", "/arm1"), **kw)
        return {t for t in graph if sel(t)}

    assert picked() == {"/arm1/regulators/m1/pressure", "/diagnostics"}  # the suite's default set
    assert picked(regex="chat") == {"/chatter"}  # a regex replaces the default set, as topics do
    assert picked("other", regex="chat") == {"/arm1/other", "/chatter"}
    assert picked(all_topics=True, exclude_regex="^/arm1") == {"/chatter", "/diagnostics"}
    assert picked(exclude_topics=["/diagnostics"]) == {
        "/arm1/regulators/m1/pressure"
    }  # on the default set too
    assert picked(all_topics=True, exclude_topics=["regulators/*/pressure"]) == {
        "/arm1/other",
        "/chatter",
        "/diagnostics",
    }
    with pytest.raises(ValueError, match="--exclude-regex"):
        make_selector(None, exclude_regex="[")


def test_playback_qos_end_and_control():
    from cctm_model.ros.bag.play import PlaybackControl, playback_end, playback_qos

    assert playback_qos([qos("reliable", "transient_local")] * 2) == (("reliable", "transient_local"), True)
    assert playback_qos([qos("best_effort")]) == (("best_effort", "volatile"), True)
    assert playback_qos([]) == (("reliable", "volatile"), True)
    assert playback_qos([qos("best_effort"), qos("reliable")]) == (("reliable", "volatile"), False)

    assert playback_end(T0, None, None) is None
    assert playback_end(T0, 0.5, None) == T0 + 500_000_000
    assert playback_end(T0, 0.5, T0 + 700_000_000) == T0 + 700_000_000  # the later one, as ros2 bag
    assert playback_end(T0, 0.9, T0 + 700_000_000) == T0 + 900_000_000
    with pytest.raises(ValueError, match="playback duration"):
        playback_end(T0, 0.0, None)

    c = PlaybackControl(rate=2.0)
    c.start(10.0, T0)
    assert c.due(T0 + 1_000_000_000) == pytest.approx(10.5)  # 1 s of bag at rate 2
    assert c.toggle(10.25) is True  # paused half-way: bag time stands at +0.5 s
    assert c.position(99.0) == T0 + 500_000_000 and c.due(T0 + 1_000_000_000) == float("inf")
    assert c.take_step(T0 + 600_000_000) is False  # no step asked for
    assert c.step() is True and c.take_step(T0 + 600_000_000) is True
    assert c.take_step(T0 + 700_000_000) is False  # one step, one message
    assert c.position(99.0) == T0 + 600_000_000  # bag time stands at the stepped message
    assert c.toggle(20.0) is False  # resume from there
    assert c.due(T0 + 1_000_000_000) == pytest.approx(20.2)
    assert c.step() is False  # stepping while running is ignored


def test_key_decoding():
    from cctm_model.ros.bag.keyboard import decode_keys

    assert decode_keys(b" ") == ["pause"]
    assert decode_keys(b"s\x1b[C S") == ["step", "step", "pause", "step"]
    assert decode_keys(b"xq\x1b[A") == []


def test_cli_options_mean_what_they_mean_in_ros2_bag(tmp_path):
    from cctm_model.ros.bag.cli import build_parser

    rec = build_parser().parse_args(
        ["record", "-o", "x", "-d", "5", "-b", "1000", "--duration", "7", "-e", "a", "-x", "b"]
    )
    assert (rec.max_bag_duration, rec.max_bag_size, rec.duration, rec.regex, rec.exclude_regex) == (
        5.0,
        1000,
        7.0,
        "a",
        "b",
    )
    rec = build_parser().parse_args(["record", "-o", "x", "--exclude", "b"])
    assert rec.exclude_regex == "b"
    play = build_parser().parse_args(["play", "bag", "-d", "2", "-p", "-x", "c"])
    assert (play.delay, play.start_paused, play.exclude_regex) == (2.0, True, "c")

    bag = write_bag(tmp_path / "ab", {"/a": [], "/b": []})
    cases = [
        (["record", "-o", tmp_path / "r", "--compression-mode", "lz4"], "invalid choice"),
        (["record", "-o", tmp_path / "r", "-b", "0"], "must be > 0"),
        (["record", "-o", tmp_path / "r", "--regex", "("], "--regex '(' is not a regular expression"),
        (["play", bag, "--regex", "^/c"], "no topic of the bag is left to play"),
        (["play", bag, "--playback-until-nsec", T0 - 1], "no messages between the start"),
        (["play", bag, "--playback-duration", "0"], "must be > 0"),
        (["play", bag, "--playback-until-sec", "1", "--playback-until-nsec", "1"], "not allowed with"),
    ]
    for args, message in cases:
        res = run_cli(*args)
        assert res.returncode == 2, (args, res.stdout, res.stderr)
        assert message in res.stderr, (args, res.stderr)
        assert "Traceback" not in res.stderr
    assert not (tmp_path / "r").exists()


# ------------------------------------------------------------------------- live graph


def collector(probe, topic, qos_profile=50) -> list:
    from std_msgs.msg import String

    got: list = []
    probe.node.create_subscription(String, topic, lambda m: got.append(m.data), qos_profile)
    return got


def test_transient_local_topic_replays_latched(ros, tmp_path):
    """/latched (recorded transient-local) at the bag's start, /tick for 2 s: a subscriber
    that joins after /latched was published still gets it, from the player's history."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    procs, probe = ros
    ts = make_typestore()
    String = ts.types["std_msgs/msg/String"]
    slow = tmp_path / "slow"
    with BagWriter(slow, typestore=ts) as w:
        w.add_topic("/latched", "std_msgs/msg/String", [qos("reliable", "transient_local", 1)])
        w.add_topic("/tick", "std_msgs/msg/String", [qos()])
        w.write_message("/latched", T0, String(data="map"))
        for k in range(21):
            w.write_message("/tick", T0 + k * 100_000_000, String(data=f"tick{k}"))
    ticks = collector(probe, "/tick")
    player = procs.run(
        [cctm_bag(), "play", str(slow), "--wait-for-subscribers", "10", "--disable-keyboard-controls"], "play"
    )
    wait_until(lambda: len(ticks) >= 5, 20, "playback under way")
    latched = collector(
        probe,
        "/latched",
        QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        ),
    )
    wait_until(lambda: latched == ["map"], 10, "the latched message for a late subscriber")
    proc_log = (player.wait(30), procs.log_of(player))[1]
    assert player.returncode == 0, proc_log
    assert "playing /latched [std_msgs/msg/String] reliable transient_local" in proc_log, proc_log


def test_playback_end_and_topic_regex(ros, tmp_path):
    procs, probe = ros
    bag = write_bag(tmp_path / "ab", {"/a": [], "/b": []})
    got_a, got_b = collector(probe, "/a"), collector(probe, "/b")
    common = ["--wait-for-subscribers", "10", "--disable-keyboard-controls"]
    # /a every 0.1 s from the start: 0.45 s of playback is a0..a4; -e picks /a only
    proc = procs.run(
        [cctm_bag(), "play", str(bag), "-e", "^/a$", "--playback-duration", "0.45", *common], "play_duration"
    )
    assert proc.wait(30) == 0, procs.log_of(proc)
    wait_until(lambda: len(got_a) == 5, 10, "a0..a4")
    settled(probe, ["/a", "/b"], lambda: got_a + got_b)
    assert got_a == [f"a{k}" for k in range(5)] + ["marker /a"] and got_b == ["marker /b"]
    got_a.clear(), got_b.clear()
    # until a bag timestamp, with an offset, /a excluded
    proc = procs.run(
        [
            cctm_bag(),
            "play",
            str(bag),
            "--exclude-regex",
            "a",
            "--start-offset",
            "0.2",
            "--playback-until-nsec",
            str(T0 + 600_000_000),
            *common,
        ],
        "play_until",
    )
    assert proc.wait(30) == 0, procs.log_of(proc)
    wait_until(lambda: len(got_b) == 4, 10, "b2..b5")  # b at 0.05 + 0.1 k: 0.25 .. 0.55
    settled(probe, ["/a", "/b"], lambda: got_a + got_b)
    assert got_b == [f"b{k}" for k in range(2, 6)] + ["marker /b"] and got_a == ["marker /a"]


def test_record_regex_exclude_sim_time_split_and_compression(ros, tmp_path):
    """/clock from the probe (sim time 100 s + 0.1 s a tick); /chatter and /chatter_skip;
    `record -e ^/chat -x skip --use-sim-time -d 1 --compression-mode message`: /chatter only,
    log times the /clock values, a file per second of sim time, messages zstd-compressed."""
    from builtin_interfaces.msg import Time
    from rclpy.duration import Duration
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    procs, probe = ros
    clock = probe.publisher(Clock, "/clock")
    clocks_seen = probe.collect(Clock, "/clock")  # the probe's own copies: delivery, observed
    chatter_seen = collector(probe, "/chatter")
    chatter, skip = probe.publisher(String, "/chatter"), probe.publisher(String, "/chatter_skip")
    rec = procs.run(
        [
            cctm_bag(),
            "record",
            "-o",
            str(tmp_path / "rec"),
            "-e",
            "^/chat",
            "-x",
            "skip",
            "--use-sim-time",
            "-d",
            "1",
            "--compression-mode",
            "message",
        ],
        "record",
    )
    wait_until(
        lambda: chatter.get_subscription_count() > 1 and clock.get_subscription_count() > 1,
        20,
        "the recorder's subscriptions",
    )
    sim = []
    for k in range(25):
        sim_ns = 100 * 10**9 + k * 100_000_000
        stamp = Time(sec=sim_ns // 10**9, nanosec=sim_ns % 10**9)
        # The clock first, then the message stamped with it, then the next clock. The
        # recorder's taking of each cannot be seen from here; the probe's copy arriving is the
        # nearest sign that a sample has gone out to every reader on this host (in place of a
        # sleep, it waits as long as a loaded machine needs), and the check below allows a
        # tick either way.
        clock.publish(Clock(clock=stamp))
        wait_until(lambda: any(c.clock == stamp for c in list(clocks_seen)), 30, f"/clock {k} delivered")
        chatter.publish(String(data=f"c{k}"))
        skip.publish(String(data="no"))
        sim.append(sim_ns)
        wait_until(lambda: f"c{k}" in chatter_seen, 30, f"c{k} delivered")
    # Every c<k> in the recorder's reader (reliable: acknowledged), which the recorder takes
    # before it closes. Not a wait on the flushed file as elsewhere: without metadata.yaml the
    # recovery scan cannot decode message-compressed payloads, so an unclosed bag reads empty.
    assert chatter.wait_for_all_acked(Duration(seconds=30)), (
        "the recorder did not acknowledge every /chatter message"
    )
    assert skip.get_subscription_count() == 0  # excluded all along (chatter, beside it, was recorded)
    rc = procs.stop(rec)
    log = procs.log_of(rec)
    assert rc == 0 and "Traceback" not in log, log
    got = strings(tmp_path / "rec")
    assert {t for t, _, _ in got} == {"/chatter"}, log
    assert [d for _, _, d in got] == [f"c{k}" for k in range(25)]
    stamps = [ts for _, ts, _ in got]
    # each log time is a /clock value, the one published just before the message; DDS does
    # not order across topics, so under load the recorder can take a /clock before or after
    # the message next to it: one tick either way (seen: c23 stamped with c24's clock)
    assert all(ts in sim and abs(sim.index(ts) - k) <= 1 for k, ts in enumerate(stamps)), stamps
    assert stamps == sorted(stamps) and sum(ts == s for ts, s in zip(stamps, sim)) >= 20, stamps
    meta = metadata(tmp_path / "rec")
    assert (meta["compression_mode"], meta["compression_format"], meta["ros_distro"]) == (
        "message",
        "zstd",
        "jazzy",
    )
    # -d 1: a message 1 s of sim time or more after a file's first starts the next
    expected, first = [], None
    for ts in stamps:
        if first is None or ts - first >= 10**9:
            expected.append(0)
            first = ts
        expected[-1] += 1
    assert [f["message_count"] for f in meta["files"]] == expected and len(expected) == 3, (expected, stamps)


# ----------------------------------------------------------------- keyboard, in tmux


@pytest.fixture
def tmux():
    """A private tmux server (own socket); its sessions and server are ended at teardown."""
    if shutil.which("tmux") is None:
        pytest.skip("no tmux")
    sock = f"cctm-test-{os.getpid()}-{uuid.uuid4().hex[:6]}"

    def run(*args, check=True):
        return subprocess.run(
            ["tmux", "-L", sock, *args], capture_output=True, text=True, check=check, timeout=20
        )

    yield run
    run("kill-server", check=False)


def test_pause_and_step_from_the_keyboard_in_a_terminal(ros, tmp_path, tmux):
    """play --start-paused in a tmux pane: nothing is published; s publishes one message at a
    time; space resumes the rest. With --disable-keyboard-controls the keys do nothing."""
    procs, probe = ros
    bag = write_bag(tmp_path / "ab", {"/a": []}, n=6)
    got = collector(probe, "/a")
    env = f"ROS_DOMAIN_ID={procs.domain_id} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST PYTHONUNBUFFERED=1"

    def start(name, *extra):
        play = [cctm_bag(), "play", str(bag), "--start-paused", "--wait-for-subscribers", "10", *extra]
        cmd = f"env {env} {shlex.join(play)}; echo EXIT=$?; sleep 60"
        tmux("new-session", "-d", "-s", name, "-x", "160", "-y", "40", cmd)

    def screen(name) -> str:
        return tmux("capture-pane", "-p", "-t", name).stdout

    start("keys")
    wait_until(
        lambda: "keyboard controls:" in screen("keys") and "paused" in screen("keys"),
        30,
        "the player, paused",
    )
    # What pause and step do to the timing (nothing goes out while paused, one message a
    # step) is test_bag_play_timing's; here: the keys reach the player.
    for k in range(2):
        tmux("send-keys", "-t", "keys", "s")
        wait_until(
            lambda: got == [f"a{j}" for j in range(k + 1)] and screen("keys").count("stepped: /a") == k + 1,
            10,
            f"step {k + 1}",
        )
    tmux("send-keys", "-t", "keys", "Space")
    wait_until(lambda: "EXIT=0" in screen("keys"), 20, "the rest played")
    assert got == [f"a{k}" for k in range(6)], screen("keys")
    assert "resumed" in screen("keys") and screen("keys").count("stepped: /a") == 2

    got.clear()
    start("nokeys", "--disable-keyboard-controls")
    wait_until(lambda: "paused" in screen("nokeys"), 30, "the player, paused")
    tmux("send-keys", "-t", "nokeys", "s")
    tmux("send-keys", "-t", "nokeys", "Space")
    tmux("send-keys", "-t", "nokeys", "C-c")  # ends it: it says what it published
    wait_until(lambda: "EXIT=0" in screen("nokeys"), 20, "the player to stop on Ctrl-C")
    assert "interrupted: 0 messages published" in screen("nokeys"), screen("nokeys")
    assert got == [] and "keyboard controls:" not in screen("nokeys")
