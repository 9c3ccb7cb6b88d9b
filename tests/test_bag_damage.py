"""Damaged bags (issue 10): a recovered record must be plausible or it is dropped and counted;
`cctm-bag play` plays a bag damaged in its middle to the end; `cctm-bag info` says what it
checked, and `info --verify` reads every chunk and record and finds the damage; BagWriter
records chunk CRCs."""

from __future__ import annotations

import shutil
import struct
import subprocess
import warnings
from binascii import crc32
from pathlib import Path

import numpy as np
import pytest
from helpers import summary_start

from cctm_model.bag import BagReader, BagWarning, BagWriter, make_typestore
from cctm_model.bag.reader import UNDECODABLE_PAYLOAD
from cctm_model.bag.recovery import TIME_OUTSIDE_BAG, TIME_OUTSIDE_CHUNK, UNKNOWN_CHANNEL, scan_mcap
from cctm_model.bag.verify import verify_bag
from cctm_model.ros.bag.cli import main as cctm_bag_main

SAMPLE = Path(__file__).resolve().parents[1] / "bags" / "spatial_50mm_sweep"
T0 = 10**9  # [ns] the first log time of the String bags below
YEAR_2527 = 17_700_000_000 * 10**9  # [ns] since the epoch: what the scan once accepted


@pytest.fixture(scope="module")
def typestore():
    return make_typestore()


def mcap_of(bag: Path) -> Path:
    (mcap,) = bag.glob("*.mcap")
    return mcap


def damaged_copy(src: Path, dst: Path, edit) -> Path:
    """Copy a bag directory and apply edit(bytearray) in place to its .mcap file."""
    shutil.copytree(src, dst)
    mcap = mcap_of(dst)
    b = bytearray(mcap.read_bytes())
    edit(b)
    mcap.write_bytes(bytes(b))
    return dst


def noise_at_the_middle(b: bytearray) -> None:
    """The issue's damage: 4 KiB of random bytes (seed 3) at offset size/2."""
    at = len(b) // 2
    b[at : at + 4096] = np.random.default_rng(3).integers(0, 256, 4096, dtype=np.uint8).tobytes()


def chunks(b) -> list[int]:
    """Offsets of the top-level Chunk records of an intact mcap."""
    out, pos, end = [], 8, summary_start(bytes(b))
    while pos < end:
        if b[pos] == 0x06:
            out.append(pos)
        pos += 9 + struct.unpack_from("<Q", b, pos + 1)[0]
    return out


def chunk_records(b, chunk: int) -> tuple[int, int]:
    """(offset, length) of the records of an uncompressed chunk (rosbags' default)."""
    (n,) = struct.unpack_from("<I", b, chunk + 9 + 28)
    assert n == 0  # the compression's name is '': none
    (length,) = struct.unpack_from("<Q", b, chunk + 9 + 32)
    return chunk + 9 + 32 + 8, length


def message_records(b) -> list[int]:
    """File offsets of the bodies of all Message records, in file order."""
    out = []
    for c in chunks(b):
        pos, length = chunk_records(b, c)
        end = pos + length
        while pos < end:
            if b[pos] == 0x05:
                out.append(pos + 9)
            pos += 9 + struct.unpack_from("<Q", b, pos + 1)[0]
    return out


def zero_crcs(b: bytearray) -> None:
    """As rosbags alone writes them (and as the sample bags are): no chunk CRC."""
    for c in chunks(b):
        b[c + 9 + 24 : c + 9 + 28] = bytes(4)


@pytest.fixture(scope="module")
def strings(tmp_path_factory, typestore) -> Path:
    """20 std_msgs/String 'm<k>' on /a at T0 + k ms, in two chunks (a flush after 10)."""
    String = typestore.types["std_msgs/msg/String"]
    path = tmp_path_factory.mktemp("damage") / "strings"
    with BagWriter(path, typestore=typestore) as w:
        w.add_topic("/a", "std_msgs/msg/String")
        for k in range(20):
            w.write_message("/a", T0 + k * 10**6, String(data=f"m{k}"))
            if k == 9:
                w.flush()
    assert len(chunks(mcap_of(path).read_bytes())) == 2
    return path


def read_all(path: Path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagWarning)
        with BagReader(path, **kw) as r:
            return [(m.timestamp, obj.data) for m, obj in r.decoded()], r.report


def info(capsys, *args) -> tuple[int, str]:
    code = cctm_bag_main(["info", *map(str, args)])
    return code, capsys.readouterr().out


# ---------------------------------------------------------------- implausible records


def _time_outside_bag(b, body):
    struct.pack_into("<Q", b, body + 6, YEAR_2527)


def _time_outside_chunk(b, body):
    struct.pack_into("<Q", b, body + 6, T0 + 2 * 10**6)  # in the bag's range, in the first chunk's


def _unknown_channel(b, body):
    struct.pack_into("<H", b, body, 77)


def _undecodable(b, body):
    b[body + 22 + 8 : body + 22 + 11] = b"\xff\xfe\xff"  # 'm14' as invalid UTF-8


@pytest.mark.parametrize(
    "edit, reason",
    [
        (_time_outside_bag, TIME_OUTSIDE_BAG),
        (_time_outside_chunk, TIME_OUTSIDE_CHUNK),
        (_unknown_channel, UNKNOWN_CHANNEL),
        (_undecodable, UNDECODABLE_PAYLOAD),
    ],
    ids=["time-outside-bag", "time-outside-chunk", "unknown-channel", "undecodable"],
)
@pytest.mark.parametrize("how", ["crc-then-scan", "full-scan-no-crc"])
def test_implausible_records_are_dropped_and_counted(strings, tmp_path, edit, reason, how):
    """One well-formed Message record made implausible: with chunk CRCs rosbags refuses the
    chunk and the recovery scan takes over; without them the scan is asked for directly."""

    def damage(b):
        if how == "full-scan-no-crc":
            zero_crcs(b)
        edit(b, message_records(b)[14])

    bad = damaged_copy(strings, tmp_path / "bad", damage)
    got, report = read_all(bad, full_scan=how == "full-scan-no-crc")
    assert got == [(T0 + k * 10**6, f"m{k}") for k in range(20) if k != 14]
    assert report.dropped == {reason: 1}
    assert "1 implausible records dropped" in report.summary()
    assert report.messages_missing == 1 and not report.clean
    assert any("dropped as implausible" in p and reason in p for p in report.problems)


def test_scan_without_a_time_range_uses_the_one_the_file_states(strings, tmp_path):
    """A bare .mcap (no metadata.yaml): its rosbag2 metadata record gives the range. The
    first chunk's header is damaged too (end before start), so its range is not used."""
    b = bytearray(mcap_of(strings).read_bytes())
    zero_crcs(b)
    _time_outside_bag(b, message_records(b)[3])
    struct.pack_into("<QQ", b, chunks(b)[0] + 9, T0 + 10**9, T0)
    bare = tmp_path / "bare.mcap"
    bare.write_bytes(bytes(b))
    scan = scan_mcap(bare)
    assert scan.time_range == (T0, T0 + 19 * 10**6)
    assert [t for _, t, _ in scan.messages] == [T0 + k * 10**6 for k in range(20) if k != 3]
    assert scan.dropped == {TIME_OUTSIDE_BAG: 1}


# --------------------------------------------------------- the sample bag of the issue


@pytest.fixture(scope="module")
def sample_damaged(tmp_path_factory) -> Path:
    return damaged_copy(SAMPLE, tmp_path_factory.mktemp("sample") / "damaged", noise_at_the_middle)


def test_sample_bag_damaged_in_its_middle_reads_only_plausible_messages(sample_damaged):
    with BagReader(SAMPLE) as r:
        lo, hi = r.start_time, r.end_time
        listed = r.message_count
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagWarning)
        with BagReader(sample_damaged) as r:
            stamps = [m.timestamp for m in r.messages_in_order()]
            report = r.report
    assert all(lo <= t <= hi for t in stamps)
    assert 0.99 * listed < len(stamps) < listed
    assert report.messages_read == len(stamps) and report.messages_missing == listed - len(stamps)


def test_sample_bag_damaged_in_its_middle_plays_to_the_end(sample_damaged):
    """It used to wait forever for a recovered record decades past the bag's end. The
    timeout is a hang check, not a speed limit: the bag lasts 17 s, played at rate 50."""
    from ros_harness import executable, next_domain_id, ros_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagWarning)
        with BagReader(sample_damaged) as r:
            for _ in r.messages():
                pass
            summary, readable = r.report.summary(), r.report.messages_read
    args = [
        executable("cctm_model", "cctm-bag"),
        "play",
        str(sample_damaged),
        "--rate",
        "50",
        "--wait-for-subscribers",
        "0",
        "--delay",
        "0",
    ]
    out = subprocess.run(args, capture_output=True, text=True, timeout=180, env=ros_env(next_domain_id()))
    assert out.returncode == 0, out.stdout + out.stderr
    assert f"done: {readable} messages published, 1 complete pass(es)" in out.stdout, out.stdout
    assert f"warning: damaged bag: {summary}" in out.stdout, out.stdout
    assert "implausible records dropped" in summary  # the record that hung play, counted


# ------------------------------------------------------------------------- info


def test_info_without_verify_says_it_checked_only_the_summary(capsys, strings, sample_damaged):
    for bag in (strings, SAMPLE, sample_damaged):  # damage inside a chunk is not seen here
        code, out = info(capsys, bag)
        assert code == 0
        assert "integrity: not verified (only the summary and metadata.yaml were read" in out
        assert "integrity: ok" not in out


def test_info_verify_says_ok_only_on_intact_bags(capsys, strings):
    code, out = info(capsys, strings, "--verify")
    assert code == 0, out
    assert (
        "integrity: ok (verified: every chunk and record read, every message decoded; "
        "2 chunks, CRC checked on 2 of 2)" in out
    )
    code, out = info(capsys, SAMPLE, "--verify")  # written before BagWriter recorded CRCs
    assert code == 0, out
    assert "none with a CRC: contents checked by parsing and decoding only" in out


def test_info_verify_finds_the_damage_in_the_middle(capsys, sample_damaged):
    code, out = info(capsys, sample_damaged, "--verify")
    assert code == 1, out
    assert "integrity: DAMAGED (verified: every chunk and record read)" in out
    assert "messages missing" in out and "bytes skipped" in out
    assert "\n  lost:   /" in out and "\n  dropped: " in out and "damaged record" in out


def test_info_verify_finds_a_crc_mismatch_only_a_crc_can_show(capsys, strings, tmp_path):
    """'m5' -> 'n5': the record still parses and decodes; only the chunk CRC tells."""

    def flip(b):
        b[message_records(b)[5] + 22 + 8] = ord("n")

    bad = damaged_copy(strings, tmp_path / "flipped", flip)
    code, out = info(capsys, bad, "--verify")
    assert code == 1, out
    assert "1 CRC MISMATCH" in out and "CRC mismatch (contents damaged)" in out
    blind = damaged_copy(strings, tmp_path / "flipped-no-crc", lambda b: (zero_crcs(b), flip(b)))
    code, out = info(capsys, blind, "--verify")
    assert code == 0 and "integrity: ok" in out  # without a CRC the change is invisible


@pytest.mark.parametrize("where", ["in-a-chunk", "in-the-summary"])
def test_info_verify_finds_a_truncated_bag(capsys, strings, tmp_path, where):
    def cut(b):
        second = chunks(b)[1]
        at = second + 300 if where == "in-a-chunk" else (summary_start(bytes(b)) + len(b)) // 2
        del b[at:]

    bad = damaged_copy(strings, tmp_path / "cut", cut)
    with pytest.warns(BagWarning):
        v = verify_bag(bad)
    code, out = info(capsys, bad, "--verify")
    assert code == 1 and not v.ok, out
    assert "integrity: DAMAGED" in out
    if where == "in-a-chunk":
        assert "cut off" in out and "the index is unreadable" in out
        assert v.chunks == {"crc ok": 1, "cut off": 1} and v.chunks_indexed is None
        (loss,) = v.lost
        assert loss.topic == "/a" and loss.expected == 20 and 10 <= loss.readable < 20
    else:
        assert "summary section damaged or cut off" in out
        assert v.chunks == {"crc ok": 2} and not v.lost  # every message is still there


def test_info_verify_finds_a_lost_chunk(capsys, strings, tmp_path):
    """The second chunk's opcode overwritten: it is not found where the index says."""

    def lose(b):
        b[chunks(b)[1]] = 0x00

    bad = damaged_copy(strings, tmp_path / "lost", lose)
    with pytest.warns(BagWarning):
        v = verify_bag(bad)
    assert v.chunks_indexed == 2 and v.chunks_missing == 1 and not v.ok
    code, out = info(capsys, bad, "--verify")
    assert code == 1 and "2 indexed, 1 of them not found intact" in out, out


def test_info_verify_of_no_bag_is_exit_code_2(capsys, tmp_path):
    assert cctm_bag_main(["info", str(tmp_path / "nothing"), "--verify"]) == 2
    assert "no such bag" in capsys.readouterr().err


# ------------------------------------------------------------------------ writer


def test_writer_records_chunk_crcs(strings, tmp_path, typestore):
    from mcap.reader import make_reader

    b = mcap_of(strings).read_bytes()
    for c in chunks(b):
        pos, length = chunk_records(b, c)
        (crc,) = struct.unpack_from("<I", b, c + 9 + 24)
        assert crc != 0 and crc == crc32(b[pos : pos + length])
    with open(mcap_of(strings), "rb") as fh:  # the mcap library checks them too
        assert sum(1 for _ in make_reader(fh, validate_crcs=True).iter_messages()) == 20
    scan = scan_mcap(mcap_of(strings))
    assert [state for _, state in scan.chunks] == ["crc ok", "crc ok"]
