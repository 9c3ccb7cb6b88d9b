"""Bag I/O (cctm_model.bag reader, writer, recovery, typestore): rosbag2 mcap bags written
through rosbags and read back with two independent readers (rosbags; mcap + mcap_ros2
decoding from the embedded definitions), and the damaged-bag cases: truncated, garbage
bytes, no metadata.yaml, unknown types."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import ARMS, first_chunk, summary_start

from cctm_model import ArmModel
from cctm_model.bag import BagError, BagReader, BagReadError, BagWarning, BagWriter, make_typestore
from cctm_model.bag.synthetic import SweepBagOptions, write_sweep_bag
from cctm_model.bag.typestore import find_msg_file

HELICAL = ARMS / "helical_50mm.yaml"


@pytest.fixture(scope="module")
def typestore():
    return make_typestore()


@pytest.fixture(scope="module")
def sweep(tmp_path_factory, typestore):
    """A helical sweep bag (3 pressure topics + camera/tags), written once per module."""
    arm = ArmModel.from_yaml(HELICAL)
    path = tmp_path_factory.mktemp("bags") / "sweep"
    bag = write_sweep_bag(path, arm, typestore=typestore, options=SweepBagOptions(steps=2, hold=0.5))
    return arm, bag


def raw_messages(path) -> list:
    with BagReader(path) as r:
        return list(r.messages())


def damaged_copy(src: Path, dst: Path, edit) -> Path:
    """Copy a bag directory and apply edit(bytes) -> bytes to its .mcap file."""
    shutil.copytree(src, dst)
    (mcap,) = dst.glob("*.mcap")
    mcap.write_bytes(edit(mcap.read_bytes()))
    return dst


# ------------------------------------------------------------------------- intact bags


def test_bag_layout_is_rosbag2_mcap_version_9(sweep):
    _, bag = sweep
    meta = yaml.safe_load((bag.path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap"
    assert meta["version"] == 9 and meta["ros_distro"] == "jazzy"  # what ROS 2 Jazzy's rosbag2 writes
    assert meta["message_count"] == bag.message_count
    assert meta["relative_file_paths"] == ["sweep.mcap"]
    types = {
        t["topic_metadata"]["name"]: t["topic_metadata"]["type"] for t in meta["topics_with_message_count"]
    }
    assert types == {
        "/regulators/m1/pressure": "sensor_msgs/msg/FluidPressure",
        "/regulators/m2/pressure": "sensor_msgs/msg/FluidPressure",
        "/regulators/m3/pressure": "sensor_msgs/msg/FluidPressure",
        "/camera/tags": "cctm_msgs/msg/TagObservations",
    }


def test_cctm_types_registered_from_installed_msg_files(typestore):
    path = find_msg_file("cctm_msgs/msg/TagObservations")
    assert path is not None and path.parts[-4:] == ("share", "cctm_msgs", "msg", "TagObservations.msg")
    # found through the ament index, i.e. under a prefix on AMENT_PREFIX_PATH
    prefixes = [Path(p).resolve() for p in os.environ["AMENT_PREFIX_PATH"].split(os.pathsep) if p]
    assert path.resolve().parents[3] in prefixes
    assert (
        find_msg_file("nosuch_msgs/msg/Thing") is None
        and find_msg_file("cctm_msgs/srv/SolvePressures") is None
    )
    assert "cctm_msgs/msg/EquilibriumState" in typestore.fielddefs
    # Same definition as rosidl generated: rosidl's type hash equals the one rosbags computes.
    import json

    generated = json.loads(path.with_suffix(".json").read_text())["type_hashes"]
    rosidl_hash = next(
        h["hash_string"] for h in generated if h["type_name"] == "cctm_msgs/msg/TagObservations"
    )
    assert typestore.hash_rihs01("cctm_msgs/msg/TagObservations") == rosidl_hash


def test_missing_cctm_definitions_are_a_clear_error():
    """Without the workspace's install on AMENT_PREFIX_PATH (env.sh not sourced) the
    typestore says what is missing and what to do."""
    code = "from cctm_model.bag import make_typestore\nmake_typestore()\n"
    for prefixes in (os.environ["VIRTUAL_ENV"], ""):  # only the venv's ROS packages; unset
        env = dict(os.environ, AMENT_PREFIX_PATH=prefixes)
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60
        )
        assert out.returncode != 0
        assert (
            "BagError: cannot find the message definitions of "
            "cctm_msgs/msg/EquilibriumState, cctm_msgs/msg/TagObservations" in out.stderr
        )
        assert "make build" in out.stderr and "source env.sh" in out.stderr


def test_two_independent_readers_decode_the_same_values(sweep):
    """rosbags (with our typestore) and mcap + mcap_ros2 (embedded definitions only)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    arm, bag = sweep
    with BagReader(bag.path) as r:
        assert r.report.mode == "rosbags" and r.report.clean
        assert r.message_count == bag.message_count
        ours = [(m.topic, m.timestamp, obj) for m, obj in r.decoded()]
        embedded = r.topics["/camera/tags"].msgdef
    assert "MSG: geometry_msgs/Pose" in embedded and "float64[] arc_positions" in embedded
    (mcap_file,) = bag.path.glob("*.mcap")
    with open(mcap_file, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        theirs = [
            (ch.topic, msg.log_time, ros)
            for _, ch, msg, ros in reader.iter_decoded_messages(log_time_order=True)
        ]
        schemas = {s.name: s for s in reader.get_summary().schemas.values()}
    assert schemas["cctm_msgs/msg/TagObservations"].encoding == "ros2msg"
    key = lambda x: (x[1], x[0])  # noqa: E731 - same (time, topic) order for both
    ours.sort(key=key)
    theirs.sort(key=key)
    assert [(t, ts) for t, ts, _ in ours] == [(t, ts) for t, ts, _ in theirs]
    n_tags = 0
    for (topic, ts, a), (_, _, b) in zip(ours, theirs):
        assert a.header.stamp.sec == b.header.stamp.sec and a.header.stamp.nanosec == b.header.stamp.nanosec
        if topic.endswith("/pressure"):
            assert a.fluid_pressure == b.fluid_pressure
            assert 101325.0 <= a.fluid_pressure <= 101325.0 + arm.pressure_limits[1]
        else:
            n_tags += 1
            assert list(a.tag_ids) == list(b.tag_ids) == [0, 1, 2, 3]
            np.testing.assert_array_equal(a.arc_positions, b.arc_positions)
            pa = np.array([[p.position.x, p.position.y, p.position.z] for p in a.poses])
            pb = np.array([[p.position.x, p.position.y, p.position.z] for p in b.poses])
            np.testing.assert_array_equal(pa, pb)
            # and the values are the model's backbone at the recorded pressure
            assert np.linalg.norm(pa[-1]) > 0.2
    assert n_tags == bag.counts["/camera/tags"]


def test_pressures_round_trip_exactly(sweep):
    arm, bag = sweep
    with BagReader(bag.path) as r:
        got = [obj.fluid_pressure - 101325.0 for m, obj in r.decoded(["/regulators/m1/pressure"])]
    levels = set(np.round(bag.levels[:, 0], 6))
    assert {round(x, 6) for x in got} == levels


def test_writer_refuses_existing_path_and_unknown_type(tmp_path, typestore):
    (tmp_path / "taken").mkdir()
    with pytest.raises(BagError, match="exists already"):
        BagWriter(tmp_path / "taken", typestore=typestore)
    with BagWriter(tmp_path / "b", typestore=typestore) as w:
        with pytest.raises(BagError, match="nosuch_msgs/msg/Thing"):
            w.add_topic("/x", "nosuch_msgs/msg/Thing")


# ---------------------------------------------------------------------- damaged bags


@pytest.mark.parametrize("fraction", [0.2, 0.5, 0.9])
def test_truncated_bag_yields_every_complete_message(sweep, tmp_path, fraction):
    _, bag = sweep
    original = raw_messages(bag.path)
    (mcap,) = bag.path.glob("*.mcap")
    start, end = first_chunk(mcap.read_bytes())
    at = start + int((end - start) * fraction)
    cut = damaged_copy(bag.path, tmp_path / "cut", lambda b: b[:at])
    with pytest.warns(BagWarning):
        with BagReader(cut) as r:
            got = list(r.messages())
            report = r.report
    assert report.mode == "recovery scan"
    assert got == original[: len(got)]  # file order is write order here: a prefix
    # Every message record that ends before the cut is recovered. The chunk holds the
    # schema and channel records, then the messages (9 + 22 header bytes + data each).
    sizes = np.cumsum([9 + 22 + len(m.data) for m in original])
    first = end - sizes[-1]
    assert len(got) == int(np.count_nonzero(first + sizes <= at))
    assert 0 < len(got) < len(original)
    assert report.messages_expected == len(original)
    assert report.messages_missing == len(original) - len(got)
    assert "cut off" in " ".join(report.problems)


def test_bag_cut_in_its_summary_loses_no_message(sweep, tmp_path):
    _, bag = sweep
    original = raw_messages(bag.path)
    cut = damaged_copy(bag.path, tmp_path / "cut", lambda b: b[: (summary_start(b) + len(b)) // 2])
    with pytest.warns(BagWarning):
        with BagReader(cut) as r:
            got = list(r.messages())
            report = r.report
    assert got == original
    assert report.messages_missing == 0 and report.bytes_skipped > 0
    assert any("summary section" in p for p in report.problems)


def test_garbage_bytes_in_the_middle_are_skipped(sweep, tmp_path):
    _, bag = sweep
    original = raw_messages(bag.path)
    rng = np.random.default_rng(3)

    def scribble(b: bytes) -> bytes:
        b = bytearray(b)
        at = int(len(b) * 0.4)
        b[at : at + 500] = rng.integers(0, 256, 500, dtype=np.uint8).tobytes()
        return bytes(b)

    bad = damaged_copy(bag.path, tmp_path / "garbage", scribble)
    with pytest.warns(BagWarning):
        with BagReader(bad) as r:
            got = list(r.decoded())
            report = r.report
    assert report.bytes_skipped > 0
    assert any("damaged" in p for p in report.problems)
    known = set(original)
    intact = [m for m, _ in got if m in known]
    assert len(intact) >= len(original) - 12  # a 500-byte scribble spoils only a few messages
    assert len(got) - len(intact) <= 2  # at most the messages around the damage decode as garbage
    assert report.messages_skipped >= len(original) - len(got) - 2


def test_garbage_appended_after_the_end(sweep, tmp_path):
    _, bag = sweep
    original = raw_messages(bag.path)
    bad = damaged_copy(bag.path, tmp_path / "tail", lambda b: b + b"\x00garbage" * 10)
    with pytest.warns(BagWarning):
        with BagReader(bad) as r:
            got = list(r.messages())
            assert r.report.bytes_skipped == 80
    assert got == original


def test_no_readable_data_is_an_error(sweep, tmp_path):
    _, bag = sweep
    rng = np.random.default_rng(0)
    bad = damaged_copy(
        bag.path, tmp_path / "noise", lambda b: rng.integers(0, 256, len(b), dtype=np.uint8).tobytes()
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagWarning)
        with pytest.raises(BagReadError, match="no readable messages"):
            BagReader(bad).open()
        empty = damaged_copy(bag.path, tmp_path / "empty", lambda b: b"")
        with pytest.raises(BagReadError, match="no readable messages"):
            BagReader(empty).open()
    with pytest.raises(BagReadError, match="no such bag"):
        BagReader(tmp_path / "nothing").open()
    (tmp_path / "dir").mkdir()
    with pytest.raises(BagReadError, match="no .mcap file"):
        BagReader(tmp_path / "dir").open()


def test_killed_writer_leaves_flushed_messages_readable(tmp_path):
    """A recorder that dies without closing (no metadata.yaml, no mcap footer): what it
    flushed is recovered, and the report says the loss cannot be counted."""
    script = textwrap.dedent(
        f"""
        import os
        from cctm_model.bag import BagWriter, make_typestore
        ts = make_typestore()
        String = ts.types["std_msgs/msg/String"]
        w = BagWriter({str(tmp_path / "killed")!r}, typestore=ts)
        w.add_topic("/chatter", "std_msgs/msg/String")
        for k in range(50):
            w.write_message("/chatter", 10**9 + k, String(data=f"m{{k}}"))
        w.flush()
        for k in range(50, 60):
            w.write_message("/chatter", 10**9 + k, String(data=f"m{{k}}"))
        os._exit(0)  # no close: as if killed
        """
    )
    subprocess.run([sys.executable, "-c", script], check=True, timeout=60)
    assert not (tmp_path / "killed" / "metadata.yaml").exists()
    with pytest.warns(BagWarning):
        with BagReader(tmp_path / "killed") as r:
            got = [obj.data for _, obj in r.decoded()]
            report = r.report
    assert got == [f"m{k}" for k in range(50)]
    assert report.messages_expected is None and report.messages_missing is None
    assert any("no metadata.yaml" in p for p in report.problems)


def test_messages_in_order_streams_in_log_time_order_and_sorts_after_recovery(tmp_path, typestore):
    """Written out of time order (receive times of two callbacks can interleave): playback
    order is log-time order, from an intact bag (streamed) and from a damaged one (scan)."""
    import inspect

    String = typestore.types["std_msgs/msg/String"]
    stamps = [10**9 + k * 10**6 for k in (5, 1, 4, 2, 3, 9, 0, 8, 6, 7)]
    with BagWriter(tmp_path / "shuffled", typestore=typestore) as w:
        w.add_topic("/a", "std_msgs/msg/String")
        w.add_topic("/b", "std_msgs/msg/String")
        for k, ts in enumerate(stamps):
            w.write_message("/a" if k % 2 else "/b", ts, String(data=str(ts)))
    want = sorted(stamps)
    with BagReader(tmp_path / "shuffled") as r:
        stream = r.messages_in_order()
        assert inspect.isgenerator(stream)  # lazy: nothing read before it is iterated
        assert [m.timestamp for m in stream] == want
        assert [m.timestamp for m in r.messages_in_order(["/a"], start=want[4])] == sorted(
            t for k, t in enumerate(stamps) if k % 2 and t >= want[4]
        )
    # Without its summary, the bag is read by the recovery scan, in file (= write) order.
    cut = damaged_copy(tmp_path / "shuffled", tmp_path / "cut", lambda b: b[: summary_start(b)])
    with pytest.warns(BagWarning):
        with BagReader(cut) as r:
            assert r.report.mode == "recovery scan"
            assert [m.timestamp for m in r.messages()] == stamps
            assert [m.timestamp for m in r.messages_in_order()] == want
            assert [m.data for m in r.messages_in_order(start=want[-1])] == [
                m.data for m in r.messages() if m.timestamp == want[-1]
            ]


def test_streamed_reading_does_not_hold_the_bag_in_memory(tmp_path, typestore):
    import tracemalloc

    String = typestore.types["std_msgs/msg/String"]
    payload = "x" * 100_000
    with BagWriter(tmp_path / "big", typestore=typestore) as w:
        w.add_topic("/a", "std_msgs/msg/String")
        for k in range(300):  # 30 MB in chunks of about 1 MB
            w.write_message("/a", 10**9 + k * 10**6, String(data=payload))
    with BagReader(tmp_path / "big") as r:
        tracemalloc.start()
        try:
            total = sum(len(m.data) for m in r.messages_in_order())
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
    assert total > 30e6
    assert peak < 8e6, (
        f"peak {peak / 1e6:.1f} MB of Python allocations while streaming a {total / 1e6:.0f} MB bag"
    )


# --------------------------------------------------------------------- unknown types


def _bag_with_foreign_type(path: Path, typestore, embed: bool) -> None:
    """A bag with foo_msgs/msg/Bar (not an installed type) and one ordinary topic."""
    from rosbags.typesys import get_types_from_msg

    foreign = make_typestore()
    definition = "float64 x\nstring label\n"
    foreign.register(get_types_from_msg(definition, "foo_msgs/msg/Bar"))
    Bar = foreign.types["foo_msgs/msg/Bar"]
    String = typestore.types["std_msgs/msg/String"]
    with BagWriter(path, typestore=foreign) as w:
        if embed:
            w.add_topic("/foo", "foo_msgs/msg/Bar")
        else:  # a type with no definition in the bag
            w.add_topic("/foo", "foo_msgs/msg/Bar", msgdef="", rihs01="RIHS01_" + "0" * 64)
        w.add_topic("/chatter", "std_msgs/msg/String")
        for k in range(5):
            w.write_message("/foo", 10**9 + 2 * k, Bar(x=0.5 * k, label=f"bar {k}"))
            w.write_message("/chatter", 10**9 + 2 * k + 1, String(data=f"s{k}"))


def test_unknown_type_without_definition_is_skipped_with_a_warning(tmp_path, typestore):
    _bag_with_foreign_type(tmp_path / "unknown", typestore, embed=False)
    with pytest.warns(BagWarning, match="foo_msgs/msg/Bar"):
        with BagReader(tmp_path / "unknown") as r:
            got = [(m.topic, obj.data) for m, obj in r.decoded()]
            report = r.report
    assert got == [("/chatter", f"s{k}") for k in range(5)]
    assert report.unknown_type == {"/foo": 5}
    assert report.messages_skipped == 5


def test_unknown_type_with_embedded_definition_is_decoded(tmp_path, typestore):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    _bag_with_foreign_type(tmp_path / "embedded", typestore, embed=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error", BagWarning)
        with BagReader(tmp_path / "embedded") as r:  # a fresh typestore: Bar only from the bag
            got = [(obj.x, obj.label) for m, obj in r.decoded(["/foo"])]
    assert got == [(0.5 * k, f"bar {k}") for k in range(5)]
    (mcap,) = (tmp_path / "embedded").glob("*.mcap")
    with open(mcap, "rb") as fh:
        decoded = make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(["/foo"])
        assert [(m.x, m.label) for _, _, _, m in decoded] == got


# ---------------------------------------------------------------------- cctm-bag info


def _cctm_bag() -> str:
    from ros_harness import executable

    return executable("cctm_model", "cctm-bag")


def test_info_command(sweep, tmp_path):
    _, bag = sweep
    out = subprocess.run([_cctm_bag(), "info", str(bag.path)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert (
        "integrity: not verified" in out.stdout and "integrity: ok" not in out.stdout
    )  # summary only: see test_bag_damage
    n = bag.counts["/camera/tags"]
    assert any(
        line.split()[:3] == ["/camera/tags", str(n), "cctm_msgs/msg/TagObservations"]
        for line in out.stdout.splitlines()
    )
    # steps of 0.5 s, pressures at 20 Hz: the last sample 50 ms before the end of the sweep
    assert f"duration:  {len(bag.levels) * 0.5 - 0.05:.3f} s" in out.stdout
    cut = damaged_copy(bag.path, tmp_path / "cut", lambda b: b[: len(b) // 2])
    out = subprocess.run([_cctm_bag(), "info", str(cut)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "PROBLEMS" in out.stdout and "messages missing" in out.stdout and "recovery scan" in out.stdout
    noise = damaged_copy(bag.path, tmp_path / "noise", lambda b: os.urandom(len(b)))
    out = subprocess.run([_cctm_bag(), "info", str(noise)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "no readable messages" in out.stderr and "Traceback" not in out.stderr
