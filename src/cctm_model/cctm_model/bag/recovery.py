"""Recovery scan of a damaged .mcap file: every record that can be parsed, in file order.

Used for what ``rosbags`` refuses: a file cut short (recorder killed, disk full), garbage
bytes, a damaged chunk. The scan walks the records, decompresses chunks (as far as their
bytes go when cut off), resynchronises after damage on the next plausible record, and counts
the bytes it had to skip. Only Schema, Channel and Message records are needed to recover
messages; the rosbag2 metadata record gives the message count the bag should have.

A record that parses is not yet a message: after damage the scan can land on bytes that
happen to look like a record. A recovered Message record must be plausible or it is dropped
and counted in ``McapScan.dropped`` (by reason): its channel must be defined in the file,
its log time inside the bag's time range (given by the caller from metadata.yaml, else the
one the file's rosbag2 metadata or statistics record states) and inside the time range its
chunk's header states. (Whether its payload decodes is checked by the reader, which has the
typestore.) The scan also notes what it found of each chunk (``McapScan.chunks``: CRC
checked, none recorded, mismatch, cut off, unreadable) and of the summary's chunk index and
statistics, for ``cctm-bag info --verify``.

(Over 400 lines: one record scanner of the mcap format, its record kinds and their checks
together.)
"""

from __future__ import annotations

import struct
from binascii import crc32
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, NamedTuple

__all__ = [
    "MAGIC",
    "McapScan",
    "Schema",
    "Channel",
    "Statistics",
    "scan_mcap",
    "TIME_OUTSIDE_BAG",
    "TIME_OUTSIDE_CHUNK",
    "UNKNOWN_CHANNEL",
]

MAGIC = b"\x89MCAP0\r\n"

_u16 = struct.Struct("<H").unpack_from
_u32 = struct.Struct("<I").unpack_from
_u64 = struct.Struct("<Q").unpack_from
_msg_head = struct.Struct("<HIQQ").unpack_from  # channel, sequence, log time, publish time
_chunk_head = struct.Struct("<QQQI").unpack_from  # start, end, uncompressed size, crc
_statistics_head = struct.Struct("<QHIIIIQQI").unpack_from  # counts, start, end, channel map length

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_CHUNK_INDEX, OP_STATISTICS, OP_METADATA, OP_DATA_END = 0x08, 0x0B, 0x0C, 0x0F
_TOP_OPS = frozenset(range(0x01, 0x11))
_CHUNK_OPS = frozenset({OP_SCHEMA, OP_CHANNEL, OP_MESSAGE})
_COMPRESSIONS = ("", "zstd", "lz4")

# Why a parsed Message record was dropped (the keys of McapScan.dropped).
TIME_OUTSIDE_BAG = "log time outside the bag's time range"
TIME_OUTSIDE_CHUNK = "log time outside its chunk's time range"
UNKNOWN_CHANNEL = "channel not defined in the file"


class Schema(NamedTuple):
    """An mcap Schema record: the message type, its definition's encoding and text."""

    name: str
    encoding: str  # 'ros2msg', 'ros2idl', ...
    data: str


class Channel(NamedTuple):
    """An mcap Channel record: a topic and the id of its schema."""

    topic: str
    schema_id: int
    message_encoding: str


class Statistics(NamedTuple):
    """The summary's Statistics record: what the writer says it wrote."""

    message_count: int
    chunk_count: int
    start_time: int  # [ns] first log time
    end_time: int  # [ns] last log time
    channel_counts: dict[int, int]  # channel id -> messages


@dataclass
class McapScan:
    """What the recovery scan of one .mcap file found.

    messages: (channel id, log time [ns], raw CDR) in file order, only plausible ones (see
    the module doc); schemas, channels: by id; dropped: parsed Message records left out, by
    reason (TIME_OUTSIDE_BAG, TIME_OUTSIDE_CHUNK, UNKNOWN_CHANNEL); problems: human-readable
    notes on what was damaged, in file order; chunks: (offset, state) of every Chunk record
    found, state one of 'crc ok', 'no crc', 'crc mismatch', 'size mismatch', 'cut off',
    'unreadable'; chunk_index: chunk offsets the summary lists (None: no summary read);
    statistics: the summary's Statistics record (None: not read).
    """

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    bytes_skipped: int = 0
    dropped: Counter = field(default_factory=Counter)
    problems: list[str] = field(default_factory=list)
    rosbag2_metadata: str | None = None  # the serialized metadata.yaml rosbag2 stores in the file
    chunks: list[tuple[int, str]] = field(default_factory=list)
    chunk_index: list[int] | None = None
    statistics: Statistics | None = None
    time_range: tuple[int, int] | None = None  # [ns] inclusive: the bag's, as given or as the file states

    @property
    def orphans(self) -> int:
        """Messages on channels never defined in the file."""
        return self.dropped[UNKNOWN_CHANNEL]


class _Damage(Exception):
    """A record that cannot be parsed."""


def _string(buf, pos: int, end: int) -> tuple[str, int]:
    if pos + 4 > end:
        raise _Damage("string length past record end")
    (n,) = _u32(buf, pos)
    if pos + 4 + n > end:
        raise _Damage("string past record end")
    return bytes(buf[pos + 4 : pos + 4 + n]).decode("utf-8"), pos + 4 + n


def _decompress(data: bytes, compression: str, complete: bool) -> bytes:
    """A chunk's records; of a cut-off chunk, as much as its bytes allow."""
    if compression == "":
        return data
    if compression == "zstd":
        try:
            from compression import zstd  # Python >= 3.14
        except ImportError:
            from backports import zstd
        if complete:
            try:
                return zstd.decompress(data)
            except Exception:  # noqa: BLE001 - damaged: fall back to the streaming decoder
                pass
        return zstd.ZstdDecompressor().decompress(data)
    if compression == "lz4":
        import lz4.frame

        if complete:
            try:
                return lz4.frame.decompress(data)
            except Exception:  # noqa: BLE001 - damaged: fall back to the streaming decoder
                pass
        return lz4.frame.LZ4FrameDecompressor().decompress(data)
    raise _Damage(f"unknown chunk compression {compression!r}")


def _in_range(t: int, span: tuple[int, int] | None) -> bool:
    return span is None or span[0] <= t <= span[1]


def _plausible(buf, pos: int, end: int, scan: McapScan, in_chunk: bool, chain: bool = True) -> bool:
    """Could a record start at ``pos``? Used to resynchronise after damaged bytes; with
    ``chain``, the record after it must be plausible too."""
    if end - pos < 9:
        return False
    op = buf[pos]
    if op not in (_CHUNK_OPS if in_chunk else _TOP_OPS):
        return False
    (length,) = _u64(buf, pos + 1)
    body, body_end = pos + 9, pos + 9 + length
    try:
        if op == OP_MESSAGE:
            if length < 22 or body_end > end:
                return False
            channel, _, log_time, _ = _msg_head(buf, body)
            if channel not in scan.channels or not _in_range(log_time, scan.time_range):
                return False
        elif op == OP_CHUNK:
            if length < 40 or body + 40 > end:
                return False
            start, stop, _, _ = _chunk_head(buf, body)
            compression, p = _string(buf, body + 28, min(end, body_end))
            if compression not in _COMPRESSIONS or start > stop or p + 8 > end:
                return False
            (records_len,) = _u64(buf, p)
            if p + 8 + records_len != body_end:
                return False
            return True  # a chunk may run past a truncated end: accept without chaining
        elif op == OP_SCHEMA:
            if body_end > end or length < 14:
                return False
            p = body + 2
            _, p = _string(buf, p, body_end)
            encoding, p = _string(buf, p, body_end)
            if encoding not in ("ros2msg", "ros2idl", "omgidl", ""):
                return False
        elif op == OP_CHANNEL:
            if body_end > end or length < 16:
                return False
            topic, p = _string(buf, body + 4, body_end)
            if not topic:
                return False
        elif body_end > end or length > 1 << 32:
            return False
    except (_Damage, UnicodeDecodeError, struct.error):
        return False
    if chain and body_end < end:
        return _plausible(buf, body_end, end, scan, in_chunk, chain=False)
    return True


def _resync(buf, pos: int, end: int, scan: McapScan, in_chunk: bool) -> int:
    """The offset of the next plausible record after ``pos`` (``end`` when there is none)."""
    ops = _CHUNK_OPS if in_chunk else _TOP_OPS
    for q in range(pos + 1, end):
        if buf[q] in ops and _plausible(buf, q, end, scan, in_chunk):
            return q
    return end


def _scan_records(
    buf, start: int, end: int, scan: McapScan, where: str, in_chunk: bool, span: tuple[int, int] | None = None
) -> Iterator[tuple[int, int, bytes]]:
    """Yield (channel id, log time, data) of the plausible Message records in buf[start:end];
    ``span``: the [start, end] log times the enclosing chunk's header states."""
    pos = start
    while pos < end:
        if end - pos < 9:
            scan.bytes_skipped += end - pos
            scan.problems.append(f"{where}: {end - pos} bytes of a cut-off record at offset {pos} skipped")
            return
        op = buf[pos]
        (length,) = _u64(buf, pos + 1)
        body, body_end = pos + 9, pos + 9 + length
        try:
            if op not in (_CHUNK_OPS if in_chunk else _TOP_OPS):
                raise _Damage(f"invalid record opcode 0x{op:02x}")
            if op == OP_CHUNK:
                yield from _scan_chunk(buf, pos, end, scan, where)
                if body_end > end:
                    return  # the file ends inside this chunk
                pos = body_end
                continue
            if body_end > end:
                # Cut-off record, or a damaged length field: look for a later record.
                nxt = _resync(buf, pos, end, scan, in_chunk)
                kind = "cut-off" if nxt == end else "damaged"
                scan.bytes_skipped += nxt - pos
                scan.problems.append(f"{where}: {kind} record at offset {pos}: {nxt - pos} bytes skipped")
                pos = nxt
                continue
            if op == OP_MESSAGE:
                message = _message(buf, body, body_end, scan, span)
                if message is not None:
                    yield message
            elif op in (OP_SCHEMA, OP_CHANNEL, OP_METADATA):
                _definition(op, buf, body, body_end, scan)
            elif op == OP_DATA_END:
                _scan_summary(buf, body_end, end, scan, where)
                return
            pos = body_end
        except (_Damage, UnicodeDecodeError, struct.error) as exc:
            nxt = _resync(buf, pos, end, scan, in_chunk)
            scan.bytes_skipped += nxt - pos
            scan.problems.append(
                f"{where}: damaged record at offset {pos} ({exc}): {nxt - pos} bytes skipped"
            )
            pos = nxt


def _message(buf, body: int, body_end: int, scan: McapScan, span) -> tuple[int, int, bytes] | None:
    """(channel id, log time, data) of the Message record body at ``body``, or None when it is
    dropped (counted in scan.dropped: unknown channel, log time outside the bag or chunk)."""
    if body_end - body < 22:
        raise _Damage("message record too short")
    channel, _, log_time, _ = _msg_head(buf, body)
    if channel not in scan.channels:
        scan.dropped[UNKNOWN_CHANNEL] += 1
    elif not _in_range(log_time, scan.time_range):
        scan.dropped[TIME_OUTSIDE_BAG] += 1
    elif not _in_range(log_time, span):
        scan.dropped[TIME_OUTSIDE_CHUNK] += 1
    else:
        return channel, log_time, bytes(buf[body + 22 : body_end])
    return None


def _definition(op: int, buf, body: int, body_end: int, scan: McapScan) -> None:
    """Read a Schema, Channel or Metadata record body into ``scan`` (_Damage when it is cut)."""
    if op == OP_SCHEMA:
        (sid,) = _u16(buf, body)
        name, p = _string(buf, body + 2, body_end)
        encoding, p = _string(buf, p, body_end)
        if p + 4 > body_end:
            raise _Damage("schema data past record end")
        (n,) = _u32(buf, p)
        if p + 4 + n > body_end:
            raise _Damage("schema data past record end")
        scan.schemas[sid] = Schema(name, encoding, bytes(buf[p + 4 : p + 4 + n]).decode("utf-8"))
    elif op == OP_CHANNEL:
        cid, sid = _u16(buf, body)[0], _u16(buf, body + 2)[0]
        topic, p = _string(buf, body + 4, body_end)
        encoding, p = _string(buf, p, body_end)
        scan.channels[cid] = Channel(topic, sid, encoding)
    elif op == OP_METADATA:
        name, p = _string(buf, body, body_end)
        if name == "rosbag2":
            p += 4  # byte length of the key/value map
            while p < body_end:
                key, p = _string(buf, p, body_end)
                value, p = _string(buf, p, body_end)
                if key == "serialized_metadata":
                    scan.rosbag2_metadata = value


def _scan_chunk(buf, pos: int, end: int, scan: McapScan, where: str) -> Iterator[tuple[int, int, bytes]]:
    """The Message records of the Chunk record at ``pos`` (which may run past ``end``)."""
    body = pos + 9
    (length,) = _u64(buf, pos + 1)
    if body + 40 > end:
        scan.bytes_skipped += end - pos
        scan.problems.append(f"{where}: cut-off chunk header at offset {pos}: {end - pos} bytes skipped")
        scan.chunks.append((pos, "cut off"))
        return
    t_start, t_end, usize, crc = _chunk_head(buf, body)
    try:
        compression, p = _string(buf, body + 28, end)
        if compression not in _COMPRESSIONS:
            raise _Damage(f"unknown chunk compression {compression!r}")
        (records_len,) = _u64(buf, p)
        data_start = p + 8
        data_end = data_start + records_len
        complete = data_end <= end and data_end == body + length
        if data_end > body + length:
            raise _Damage("chunk data past record end")
        try:
            raw = _decompress(bytes(buf[data_start : min(data_end, end)]), compression, complete)
        except _Damage:
            raise
        except Exception as exc:  # noqa: BLE001 - a decompressor's own error type
            raise _Damage(f"{compression} chunk cannot be decompressed: {exc}") from None
    except (_Damage, UnicodeDecodeError, struct.error):
        scan.chunks.append((pos, "unreadable"))
        raise
    label = f"{where}, chunk at offset {pos}"
    if not complete:
        state = "cut off"
        scan.problems.append(f"{label}: cut off after {len(raw)} of {usize} bytes")
    elif crc and crc32(raw) != crc:
        state = "crc mismatch"
        scan.problems.append(f"{label}: CRC mismatch (contents damaged)")
    elif len(raw) != usize:
        state = "size mismatch"
        scan.problems.append(f"{label}: {len(raw)} bytes, header says {usize}")
    else:
        state = "crc ok" if crc else "no crc"
    scan.chunks.append((pos, state))
    # The header's time range holds only if it is itself plausible (not damaged bytes).
    span = (
        (t_start, t_end)
        if t_start <= t_end and _in_range(t_start, scan.time_range) and _in_range(t_end, scan.time_range)
        else None
    )
    yield from _scan_records(raw, 0, len(raw), scan, label, in_chunk=True, span=span)


def _scan_summary(buf, pos: int, end: int, scan: McapScan, where: str) -> None:
    """Walk the summary section to the footer and closing magic; count what does not fit."""
    scan.chunk_index = []  # the summary is reached: None would mean it was not
    while pos < end:
        if end - pos >= 9 and buf[pos] in _TOP_OPS:
            op = buf[pos]
            (length,) = _u64(buf, pos + 1)
            if pos + 9 + length <= end:
                try:
                    if op == OP_CHUNK_INDEX and length >= 32:
                        scan.chunk_index.append(_u64(buf, pos + 9 + 16)[0])
                    elif op == OP_STATISTICS and length >= 46:
                        n, _, _, _, _, chunks, t0, t1, map_len = _statistics_head(buf, pos + 9)
                        p, stop = pos + 9 + 46, min(pos + 9 + 46 + map_len, pos + 9 + length)
                        counts = {}
                        while p + 10 <= stop:
                            counts[_u16(buf, p)[0]] = _u64(buf, p + 2)[0]
                            p += 10
                        scan.statistics = Statistics(n, chunks, t0, t1, counts)
                except struct.error:  # a damaged summary record: what it says stays unknown
                    pass
                pos += 9 + length
                if op == OP_FOOTER:
                    if bytes(buf[pos : pos + 8]) == MAGIC:
                        pos += 8
                    if pos < end:
                        scan.bytes_skipped += end - pos
                        scan.problems.append(
                            f"{where}: {end - pos} bytes after the end of the mcap data skipped"
                        )
                    return
                continue
        scan.bytes_skipped += end - pos
        scan.problems.append(
            f"{where}: summary section damaged or cut off at offset {pos}: {end - pos} bytes skipped"
        )
        return


def _stated_time_range(scan: McapScan) -> tuple[int, int] | None:
    """The [first, last] log time [ns] the file itself states: its rosbag2 metadata record,
    else its summary statistics (None when neither was read)."""
    if scan.rosbag2_metadata:
        try:
            import yaml

            info = yaml.safe_load(scan.rosbag2_metadata)
            t0 = int(info["starting_time"]["nanoseconds_since_epoch"])
            return t0, t0 + int(info["duration"]["nanoseconds"])
        except Exception:  # noqa: BLE001 - a damaged copy: try the statistics
            pass
    st = scan.statistics
    if st is not None and st.message_count and st.start_time <= st.end_time:
        return st.start_time, st.end_time
    return None


def scan_mcap(path: str | Path, time_range: tuple[int, int] | None = None) -> McapScan:
    """Recovery scan of one .mcap file (read whole into memory); see the module doc.
    ``time_range``: the bag's [first, last] log time [ns], from metadata.yaml when it is
    readable; without it the range the file states (found at its end) is used."""
    path = Path(path)
    scan = McapScan(time_range=time_range)
    buf = path.read_bytes()
    where = path.name
    if buf[:8] == MAGIC:
        start = 8
    else:
        start = _resync(buf, -1, len(buf), scan, False) if buf else 0
        scan.bytes_skipped += start
        scan.problems.append(f"{where}: does not start with the mcap magic: {start} bytes skipped")
    scan.messages = list(_scan_records(buf, start, len(buf), scan, where, in_chunk=False))
    if time_range is None:
        stated = _stated_time_range(scan)
        if stated is not None:
            scan.time_range = stated
            kept = [m for m in scan.messages if stated[0] <= m[1] <= stated[1]]
            if len(kept) < len(scan.messages):
                scan.dropped[TIME_OUTSIDE_BAG] += len(scan.messages) - len(kept)
                scan.messages = kept
    return scan
