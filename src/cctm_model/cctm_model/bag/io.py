"""Reading and writing rosbag2 bags (a directory with metadata.yaml and .mcap storage).

Writing goes through ``rosbags.rosbag2.Writer`` (rosbag2 metadata version 8, the one ROS 2
Jazzy's ``ros2 bag`` reads), with each topic's message definition embedded in the mcap
schema so that the bag describes itself. Our cctm_msgs types are registered into the
``rosbags`` typestore from their .msg files (``share/cctm_msgs/msg/*.msg``, installed by
colcon); any other installed ROS type is found the same way.

Reading yields :class:`BagMessage` tuples (topic, msgtype, timestamp [ns, log time], raw
CDR bytes). An intact bag is read with ``rosbags.rosbag2.Reader``. A bag that rosbags
refuses (cut short, garbage bytes, no metadata.yaml because the recorder was killed) is read
by a recovery scan of the mcap records that keeps every record it can parse, resynchronises
after damage, and reports in :class:`ReadReport` how many bytes it skipped and how many
messages (of those metadata.yaml lists) it could not recover. No rclpy here.
"""

from __future__ import annotations

import os
import struct
import sys
import warnings
from binascii import crc32
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator, NamedTuple

import yaml

__all__ = [
    "BagError",
    "BagReadError",
    "BagWarning",
    "BagMessage",
    "TopicInfo",
    "ReadReport",
    "BagReader",
    "BagWriter",
    "make_typestore",
    "ensure_type",
    "find_msg_file",
    "scan_mcap",
]

#: rosbag2 metadata version written: 8 is ROS 2 Jazzy's (9 is newer and Jazzy refuses it).
ROSBAG2_VERSION = 8

MAGIC = b"\x89MCAP0\r\n"


class BagError(Exception):
    """A bag cannot be used as asked; the message names the bag and the problem."""


class BagReadError(BagError):
    """Nothing usable could be read from a bag (missing, not a bag, no readable data)."""


class BagWarning(UserWarning):
    """Something in a bag was skipped (unknown type, undecodable message, damaged bytes)."""


def _fingerprint(m: "BagMessage") -> tuple[str, int, int, int]:
    """Identifies a message well enough to skip what was handed out before a rescan."""
    return m.topic, m.timestamp, len(m.data), hash(m.data)


class BagMessage(NamedTuple):
    """One recorded message: the raw CDR bytes as received, and the log (receive) time [ns]."""

    topic: str
    msgtype: str
    timestamp: int
    data: bytes


@dataclass
class TopicInfo:
    """A topic of a bag: type, number of readable messages, embedded definition (may be '')."""

    name: str
    msgtype: str
    count: int = 0
    msgdef: str = ""
    msgdef_encoding: str = ""  # 'ros2msg', 'ros2idl' or '' (none embedded)


@dataclass
class ReadReport:
    """How a bag was read and what had to be skipped.

    mode: 'rosbags' (intact bag) or 'recovery scan'.
    messages_read: messages readable in the file (all topics).
    messages_expected: message count listed in metadata.yaml (None when it is unreadable).
    bytes_skipped: damaged or unparseable bytes that were skipped.
    unknown_type / undecodable: messages skipped when decoding, per topic.
    problems: human-readable notes, in the order found.
    """

    mode: str = "rosbags"
    messages_read: int = 0
    messages_expected: int | None = None
    bytes_skipped: int = 0
    unknown_type: Counter = field(default_factory=Counter)
    undecodable: Counter = field(default_factory=Counter)
    problems: list[str] = field(default_factory=list)

    @property
    def messages_missing(self) -> int | None:
        """Messages listed in metadata.yaml that could not be read (None if unknown)."""
        if self.messages_expected is None:
            return None
        return max(0, self.messages_expected - self.messages_read)

    @property
    def messages_skipped(self) -> int:
        """Messages lost or skipped: missing from the file, unknown type, or undecodable."""
        return (self.messages_missing or 0) + sum(self.unknown_type.values()) + sum(self.undecodable.values())

    @property
    def clean(self) -> bool:
        return not self.problems and self.bytes_skipped == 0 and self.messages_skipped == 0

    def summary(self) -> str:
        """One line: what was read and what was skipped."""
        exp = f" of {self.messages_expected} listed in metadata.yaml" if self.messages_expected is not None else ""
        parts = [f"{self.messages_read} messages read{exp} ({self.mode})"]
        if self.messages_missing:
            parts.append(f"{self.messages_missing} messages missing")
        if self.bytes_skipped:
            parts.append(f"{self.bytes_skipped} bytes skipped")
        if self.unknown_type:
            parts.append(f"{sum(self.unknown_type.values())} messages of unknown type skipped")
        if self.undecodable:
            parts.append(f"{sum(self.undecodable.values())} undecodable messages skipped")
        return ", ".join(parts)

    def note(self, text: str) -> None:
        self.problems.append(text)


# --------------------------------------------------------------------------------- types


def _msg_search_roots() -> list[Path]:
    """Prefixes whose share/<pkg>/msg/*.msg hold ROS message definitions."""
    roots = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    roots.append(Path(sys.prefix))
    # Running from the source tree (tests before colcon install): <repo>/src/<pkg>/msg.
    for parent in Path(__file__).resolve().parents:
        if (parent / "src" / "cctm_msgs" / "msg").is_dir():
            roots.append(parent / "src")
            break
    return roots


def find_msg_file(msgtype: str) -> Path | None:
    """The installed .msg file of 'pkg/msg/Name' (None when not found)."""
    try:
        pkg, kind, name = msgtype.split("/")
    except ValueError:
        return None
    if kind != "msg":
        return None
    for root in _msg_search_roots():
        for candidate in (root / "share" / pkg / "msg" / f"{name}.msg", root / pkg / "msg" / f"{name}.msg"):
            if candidate.is_file():
                return candidate
    return None


def _referenced_types(fielddefs, name: str) -> set[str]:
    from rosbags.typesys.base import Nodetype

    out: set[str] = set()

    def walk(spec):
        kind, arg = spec
        if kind == Nodetype.NAME:
            out.add(arg)
        elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            walk(arg[0])

    for _, spec in fielddefs.get(name, ((), ()))[1]:
        walk(spec)
    return out


def ensure_type(typestore, msgtype: str) -> bool:
    """Make ``msgtype`` and the types it uses known to ``typestore``, from the installed
    .msg files when needed. False when some definition cannot be found."""
    from rosbags.typesys import get_types_from_msg

    pending, seen = [msgtype], set()
    while pending:
        name = pending.pop()
        if name in seen:
            continue
        seen.add(name)
        if name not in typestore.fielddefs:
            path = find_msg_file(name)
            if path is None:
                return False
            typestore.register(get_types_from_msg(path.read_text(), name))
        pending.extend(_referenced_types(typestore.fielddefs, name))
    return True


CCTM_TYPES = ("cctm_msgs/msg/EquilibriumState", "cctm_msgs/msg/TagObservations")


def make_typestore(*, with_cctm: bool = True):
    """A fresh ``rosbags`` typestore: ROS 2 Jazzy's standard types plus our cctm_msgs
    types from their .msg files (``BagError`` when those cannot be found)."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    if with_cctm:
        missing = [t for t in CCTM_TYPES if not ensure_type(store, t)]
        if missing:
            raise BagError(
                f"cannot find the message definitions of {', '.join(missing)} "
                "(share/cctm_msgs/msg/*.msg): build the workspace (make build) and source env.sh"
            )
    return store


def register_definition(typestore, msgtype: str, msgdef: str, encoding: str) -> None:
    """Register a type from a definition embedded in a bag (ros2msg or ros2idl text)."""
    from rosbags.typesys import get_types_from_idl, get_types_from_msg

    if encoding in ("ros2idl", "omgidl"):
        typestore.register(get_types_from_idl(msgdef))
    else:
        typestore.register(get_types_from_msg(msgdef, msgtype))


# --------------------------------------------------------------------- recovery scanning

_u16 = struct.Struct("<H").unpack_from
_u32 = struct.Struct("<I").unpack_from
_u64 = struct.Struct("<Q").unpack_from
_msg_head = struct.Struct("<HIQQ").unpack_from  # channel, sequence, log time, publish time
_chunk_head = struct.Struct("<QQQI").unpack_from  # start, end, uncompressed size, crc

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_METADATA, OP_DATA_END = 0x0C, 0x0F
_TOP_OPS = frozenset(range(0x01, 0x11))
_CHUNK_OPS = frozenset({OP_SCHEMA, OP_CHANNEL, OP_MESSAGE})
_COMPRESSIONS = ("", "zstd", "lz4")


class _Damage(Exception):
    """A record that cannot be parsed."""


def _string(buf, pos: int, end: int) -> tuple[str, int]:
    if pos + 4 > end:
        raise _Damage("string length past record end")
    (n,) = _u32(buf, pos)
    if pos + 4 + n > end:
        raise _Damage("string past record end")
    return bytes(buf[pos + 4 : pos + 4 + n]).decode("utf-8"), pos + 4 + n


@dataclass
class _ScanState:
    schemas: dict = field(default_factory=dict)  # id -> (name, encoding, data)
    channels: dict = field(default_factory=dict)  # id -> (topic, schema id, message encoding)
    bytes_skipped: int = 0
    orphans: int = 0  # messages on channels never defined
    problems: list = field(default_factory=list)
    rosbag2_metadata: str | None = None


def _decompress(data: bytes, compression: str, complete: bool) -> bytes:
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
            except Exception:
                pass
        return zstd.ZstdDecompressor().decompress(data)  # as much as the bytes allow
    if compression == "lz4":
        import lz4.frame

        if complete:
            try:
                return lz4.frame.decompress(data)
            except Exception:
                pass
        return lz4.frame.LZ4FrameDecompressor().decompress(data)
    raise _Damage(f"unknown chunk compression {compression!r}")


def _plausible(buf, pos: int, end: int, state: _ScanState, in_chunk: bool, chain: bool = True) -> bool:
    """Could a record start at ``pos``? Used to resynchronise after damaged bytes."""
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
            (channel,) = _u16(buf, body)
            if channel not in state.channels:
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
        return _plausible(buf, body_end, end, state, in_chunk, chain=False)
    return True


def _resync(buf, pos: int, end: int, state: _ScanState, in_chunk: bool) -> int:
    ops = _CHUNK_OPS if in_chunk else _TOP_OPS
    for q in range(pos + 1, end):
        if buf[q] in ops and _plausible(buf, q, end, state, in_chunk):
            return q
    return end


def _scan_records(buf, start: int, end: int, state: _ScanState, where: str, in_chunk: bool) -> Iterator[tuple[int, int, bytes]]:
    """Yield (channel id, log time, data) of the Message records in buf[start:end]."""
    pos = start
    while pos < end:
        if end - pos < 9:
            state.bytes_skipped += end - pos
            state.problems.append(f"{where}: {end - pos} bytes of a cut-off record at offset {pos} skipped")
            return
        op = buf[pos]
        (length,) = _u64(buf, pos + 1)
        body, body_end = pos + 9, pos + 9 + length
        try:
            if op not in (_CHUNK_OPS if in_chunk else _TOP_OPS):
                raise _Damage(f"invalid record opcode 0x{op:02x}")
            if op == OP_CHUNK:
                yield from _scan_chunk(buf, pos, end, state, where)
                if body_end > end:
                    return  # the file ends inside this chunk
                pos = body_end
                continue
            if body_end > end:
                # Cut-off record, or a damaged length field: look for a later record.
                nxt = _resync(buf, pos, end, state, in_chunk)
                kind = "cut-off" if nxt == end else "damaged"
                state.bytes_skipped += nxt - pos
                state.problems.append(f"{where}: {kind} record at offset {pos}: {nxt - pos} bytes skipped")
                pos = nxt
                continue
            if op == OP_MESSAGE:
                if length < 22:
                    raise _Damage("message record too short")
                channel, _, log_time, _ = _msg_head(buf, body)
                if channel in state.channels:
                    yield channel, log_time, bytes(buf[body + 22 : body_end])
                else:
                    state.orphans += 1
            elif op == OP_SCHEMA:
                (sid,) = _u16(buf, body)
                name, p = _string(buf, body + 2, body_end)
                encoding, p = _string(buf, p, body_end)
                if p + 4 > body_end:
                    raise _Damage("schema data past record end")
                (n,) = _u32(buf, p)
                if p + 4 + n > body_end:
                    raise _Damage("schema data past record end")
                state.schemas[sid] = (name, encoding, bytes(buf[p + 4 : p + 4 + n]).decode("utf-8"))
            elif op == OP_CHANNEL:
                cid, sid = _u16(buf, body)[0], _u16(buf, body + 2)[0]
                topic, p = _string(buf, body + 4, body_end)
                encoding, p = _string(buf, p, body_end)
                state.channels[cid] = (topic, sid, encoding)
            elif op == OP_METADATA:
                name, p = _string(buf, body, body_end)
                if name == "rosbag2":
                    p += 4  # byte length of the key/value map
                    while p < body_end:
                        key, p = _string(buf, p, body_end)
                        value, p = _string(buf, p, body_end)
                        if key == "serialized_metadata":
                            state.rosbag2_metadata = value
            elif op == OP_DATA_END:
                _scan_summary(buf, body_end, end, state, where)
                return
            pos = body_end
        except (_Damage, UnicodeDecodeError, struct.error) as exc:
            nxt = _resync(buf, pos, end, state, in_chunk)
            state.bytes_skipped += nxt - pos
            state.problems.append(f"{where}: damaged record at offset {pos} ({exc}): {nxt - pos} bytes skipped")
            pos = nxt


def _scan_chunk(buf, pos: int, end: int, state: _ScanState, where: str) -> Iterator[tuple[int, int, bytes]]:
    body = pos + 9
    (length,) = _u64(buf, pos + 1)
    if body + 40 > end:
        state.bytes_skipped += end - pos
        state.problems.append(f"{where}: cut-off chunk header at offset {pos}: {end - pos} bytes skipped")
        return
    _, _, usize, crc = _chunk_head(buf, body)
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
    label = f"{where}, chunk at offset {pos}"
    if not complete:
        state.problems.append(f"{label}: cut off after {len(raw)} of {usize} bytes")
    elif crc and crc32(raw) != crc:
        state.problems.append(f"{label}: CRC mismatch (contents damaged)")
    elif len(raw) != usize:
        state.problems.append(f"{label}: {len(raw)} bytes, header says {usize}")
    yield from _scan_records(raw, 0, len(raw), state, label, in_chunk=True)


def _scan_summary(buf, pos: int, end: int, state: _ScanState, where: str) -> None:
    """Walk the summary section to the footer and closing magic; count what does not fit."""
    while pos < end:
        if end - pos >= 9 and buf[pos] in _TOP_OPS:
            op = buf[pos]
            (length,) = _u64(buf, pos + 1)
            if pos + 9 + length <= end:
                pos += 9 + length
                if op == OP_FOOTER:
                    if bytes(buf[pos : pos + 8]) == MAGIC:
                        pos += 8
                    if pos < end:
                        state.bytes_skipped += end - pos
                        state.problems.append(f"{where}: {end - pos} bytes after the end of the mcap data skipped")
                    return
                continue
        state.bytes_skipped += end - pos
        state.problems.append(f"{where}: summary section damaged or cut off at offset {pos}: {end - pos} bytes skipped")
        return


def scan_mcap(path: str | Path, state: _ScanState | None = None) -> tuple[_ScanState, list[tuple[int, int, bytes]]]:
    """Recovery scan of one .mcap file: (state, [(channel id, log time, data)]) in file order."""
    path = Path(path)
    state = state or _ScanState()
    buf = path.read_bytes()
    where = path.name
    start = 0
    if buf[:8] == MAGIC:
        start = 8
    else:
        nxt = _resync(buf, -1, len(buf), state, False) if buf else 0
        state.bytes_skipped += nxt
        state.problems.append(f"{where}: does not start with the mcap magic: {nxt} bytes skipped")
        start = nxt
    messages = list(_scan_records(buf, start, len(buf), state, where, in_chunk=False))
    return state, messages


# --------------------------------------------------------------------------------- reader


def _read_metadata_yaml(path: Path) -> tuple[dict | None, str | None]:
    meta = path / "metadata.yaml"
    if not meta.is_file():
        return None, "no metadata.yaml (recording not closed?)"
    try:
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
        int(info["message_count"])
        return info, None
    except Exception as exc:  # noqa: BLE001 - any damage to the file means: unreadable
        return None, f"metadata.yaml unreadable ({type(exc).__name__}: {exc})"


class BagReader:
    """A rosbag2 bag (directory with metadata.yaml and .mcap files, or a bare .mcap file).

    Use as a context manager. ``topics``, ``report``, ``start_time``/``end_time`` [ns] are
    available after opening; :meth:`messages` yields raw messages in log-time order (an
    intact bag) or file order (recovery scan); :meth:`decoded` also decodes them, skipping
    (with a :class:`BagWarning`) types that are unknown and not defined in the bag.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.report = ReadReport()
        self.topics: dict[str, TopicInfo] = {}
        self.custom_data: dict[str, str] = {}
        self.start_time: int | None = None
        self.end_time: int | None = None
        self._reader = None
        self._scanned: list[BagMessage] | None = None
        self._typestore = None
        self._decodable: dict[str, bool] = {}

    # --- opening ---------------------------------------------------------------------

    def __enter__(self) -> "BagReader":
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def open(self) -> None:
        if not self.path.exists():
            raise BagReadError(f"{self.path}: no such bag (file or directory)")
        from rosbags.rosbag2 import Reader

        try:
            reader = Reader(self.path)
            reader.open()
        except Exception as exc:  # noqa: BLE001 - whatever rosbags objects to, try recovery
            self.report.note(f"rosbags could not open the bag ({type(exc).__name__}: {exc}); recovery scan")
            self._open_scan()
            return
        self._reader = reader
        self.report.mode = "rosbags"
        self.report.messages_expected = reader.message_count
        self.report.messages_read = sum(c.msgcount for c in reader.connections)
        custom = getattr(reader.storage, "metadata", None)
        self.custom_data = dict(getattr(custom, "custom", None) or {})
        for conn in reader.connections:
            info = self.topics.setdefault(conn.topic, TopicInfo(conn.topic, conn.msgtype))
            info.count += conn.msgcount
            if conn.msgdef.data and not info.msgdef:
                info.msgdef = conn.msgdef.data
                info.msgdef_encoding = "ros2idl" if conn.msgdef.format.name == "IDL" else "ros2msg"
        if reader.message_count:
            self.start_time, self.end_time = reader.start_time, reader.end_time - 1

    def _mcap_files(self) -> list[Path]:
        if self.path.is_file():
            return [self.path]
        info, _ = _read_metadata_yaml(self.path)
        files = []
        if info:
            files = [self.path / Path(p).name for p in info.get("relative_file_paths", []) if (self.path / Path(p).name).is_file()]
        return files or sorted(self.path.glob("*.mcap"))

    def _open_scan(self) -> None:
        self.report.mode = "recovery scan"
        if self.path.is_dir():
            info, problem = _read_metadata_yaml(self.path)
            if info is not None:
                self.report.messages_expected = int(info["message_count"])
                self.custom_data = dict(info.get("custom_data") or {})
            else:
                self.report.note(f"{problem}: the number of lost messages is unknown")
        files = self._mcap_files()
        if not files:
            raise BagReadError(f"{self.path}: not a rosbag2 mcap bag (no .mcap file found)")
        state = _ScanState()
        messages: list[BagMessage] = []
        for f in files:
            if f.suffix != ".mcap":
                raise BagReadError(f"{f}: only mcap storage can be recovered (rosbags: {self.report.problems[-1]})")
            before = len(state.problems)
            # Schema and channel ids are per file.
            state.channels.clear()
            state.schemas.clear()
            _, raw = scan_mcap(f, state)
            for cid, ts, data in raw:
                topic, sid, _ = state.channels[cid]
                name, encoding, msgdef = state.schemas.get(sid, ("", "", ""))
                info = self.topics.setdefault(topic, TopicInfo(topic, name))
                info.count += 1
                if msgdef and not info.msgdef:
                    info.msgdef, info.msgdef_encoding = msgdef, encoding
                messages.append(BagMessage(topic, name, ts, data))
            for cid, (topic, sid, _) in state.channels.items():
                name, encoding, msgdef = state.schemas.get(sid, ("", "", ""))
                info = self.topics.setdefault(topic, TopicInfo(topic, name))
                if msgdef and not info.msgdef:
                    info.msgdef, info.msgdef_encoding = msgdef, encoding
            self.report.problems.extend(state.problems[before:])
        if state.orphans:
            self.report.note(f"{state.orphans} messages on channels whose definition was lost were skipped")
        self.report.bytes_skipped = state.bytes_skipped
        if self.report.messages_expected is None and state.rosbag2_metadata:
            try:
                self.report.messages_expected = int(yaml.safe_load(state.rosbag2_metadata)["message_count"])
            except Exception:  # noqa: BLE001
                pass
        if not messages:
            raise BagReadError(f"{self.path}: no readable messages ({'; '.join(self.report.problems) or 'empty'})")
        self._scanned = messages
        self.report.messages_read = len(messages)
        self.start_time = min(m.timestamp for m in messages)
        self.end_time = max(m.timestamp for m in messages)
        for text in self.report.problems:
            warnings.warn(f"{self.path}: {text}", BagWarning, stacklevel=3)

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    # --- reading ---------------------------------------------------------------------

    @property
    def duration(self) -> float:
        """Time from the first to the last message [s] (0 for an empty bag)."""
        if self.start_time is None:
            return 0.0
        return (self.end_time - self.start_time) * 1e-9

    @property
    def message_count(self) -> int:
        """Messages available for reading (exact after a recovery scan)."""
        return sum(t.count for t in self.topics.values())

    def messages_in_order(self, topics: Iterable[str] | None = None, start: int | None = None) -> Iterator[BagMessage]:
        """Raw messages in log-time order from ``start`` [ns] on (inclusive), streamed: an
        indexed bag is read chunk by chunk (rosbags merges the chunks by time), so memory
        does not grow with the bag. After a recovery scan the bag is in memory anyway and is
        sorted there; if damage turns up mid-stream, the rest comes in file order."""
        keep = (lambda m: True) if start is None else (lambda m: m.timestamp >= start)  # noqa: E731
        if self._scanned is not None:
            yield from sorted((m for m in self.messages(topics) if keep(m)), key=lambda m: m.timestamp)
            return
        for m in self.messages(topics):
            if keep(m):
                yield m

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Raw messages, restricted to ``topics`` (names as recorded) when given, in storage
        order (time order within each chunk); see messages_in_order for playback."""
        wanted = None if topics is None else set(topics)
        if self._scanned is not None:
            for m in self._scanned:
                if wanted is None or m.topic in wanted:
                    yield m
            return
        if self._reader is None:
            raise BagError(f"{self.path}: bag is not open")
        conns = [c for c in self._reader.connections if wanted is None or c.topic in wanted]
        expected = sum(c.msgcount for c in conns)
        yielded: Counter = Counter()
        failure = None
        try:
            for conn, ts, data in self._reader.messages(conns) if conns else ():
                m = BagMessage(conn.topic, conn.msgtype, ts, bytes(data))
                yielded[_fingerprint(m)] += 1  # not the message: memory must not grow with the bag
                yield m
        except Exception as exc:  # noqa: BLE001 - damage inside an indexed file
            failure = f"rosbags failed while reading ({type(exc).__name__}: {exc})"
        if failure is None and sum(yielded.values()) < expected:
            # rosbags stops silently at some damaged chunk contents: count, do not trust.
            failure = f"rosbags returned {sum(yielded.values())} of the {expected} messages indexed"
        if failure is None:
            return
        self.report.note(f"{failure}; recovery scan of the rest")
        self._reader.close()
        self._reader = None
        self.topics.clear()
        self._open_scan()
        # The scan starts over: leave out what rosbags already handed out.
        for m in self._scanned:
            key = _fingerprint(m)
            if yielded[key]:
                yielded[key] -= 1
            elif wanted is None or m.topic in wanted:
                yield m

    # --- decoding --------------------------------------------------------------------

    @property
    def typestore(self):
        """The typestore this bag decodes with: Jazzy + cctm_msgs + the bag's own definitions."""
        if self._typestore is None:
            self._typestore = make_typestore()
        return self._typestore

    def can_decode(self, topic: str) -> bool:
        """True when the topic's type is known or defined in the bag (warns once if not)."""
        if topic in self._decodable:
            return self._decodable[topic]
        info = self.topics.get(topic)
        ok = False
        if info is not None and info.msgtype:
            store = self.typestore
            if info.msgtype in store.fielddefs:
                ok = True
            elif info.msgdef:
                try:
                    register_definition(store, info.msgtype, info.msgdef, info.msgdef_encoding)
                    ok = True
                except Exception as exc:  # noqa: BLE001
                    self.report.note(f"topic {topic}: the bag's definition of {info.msgtype} cannot be parsed ({exc})")
            if not ok:
                ok = ensure_type(store, info.msgtype)
        if not ok:
            text = (
                f"topic {topic}: message type {info.msgtype if info else '?'} is unknown and the bag holds no "
                "definition of it: its messages are skipped"
            )
            self.report.note(text)
            warnings.warn(f"{self.path}: {text}", BagWarning, stacklevel=3)
        self._decodable[topic] = ok
        return ok

    def decode(self, m: BagMessage):
        """Decode one raw message (raises on bad bytes)."""
        return self.typestore.deserialize_cdr(m.data, m.msgtype)

    def decoded(self, topics: Iterable[str] | None = None) -> Iterator[tuple[BagMessage, object]]:
        """(raw, decoded) pairs; unknown types and undecodable bytes are skipped and counted."""
        first_error: dict[str, str] = {}
        for m in self.messages(topics):
            if not self.can_decode(m.topic):
                self.report.unknown_type[m.topic] += 1
                continue
            try:
                obj = self.decode(m)
            except Exception as exc:  # noqa: BLE001 - damaged bytes: skip, count, go on
                self.report.undecodable[m.topic] += 1
                first_error.setdefault(m.topic, f"{type(exc).__name__}: {exc}")
                continue
            yield m, obj
        for topic, err in first_error.items():
            text = f"topic {topic}: {self.report.undecodable[topic]} messages could not be decoded (first: {err})"
            self.report.note(text)
            warnings.warn(f"{self.path}: {text}", BagWarning, stacklevel=2)


# --------------------------------------------------------------------------------- writer


class BagWriter:
    """Writes a rosbag2 bag (mcap storage, metadata version 8) through rosbags.

    ``add_topic`` embeds the type's definition from the typestore (our cctm_msgs types and
    any installed ROS type are registered from their .msg files on demand). ``write`` takes
    raw CDR bytes, ``write_message`` a rosbags message object. Closing writes metadata.yaml;
    as a context manager the bag is closed (valid) even when the block raises.
    """

    def __init__(self, path: str | Path, *, typestore=None, custom_data: dict[str, str] | None = None, version: int = ROSBAG2_VERSION):
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path} exists already: choose a new bag path (bags are never overwritten)")
        self.typestore = typestore if typestore is not None else make_typestore()
        self._writer = Writer(self.path, version=version, storage_plugin=StoragePlugin.MCAP)
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(str(key), str(value))
        self._writer.open()
        self._connections: dict[str, object] = {}
        self.counts: Counter = Counter()
        self._closed = False

    def add_topic(self, topic: str, msgtype: str, qos_profiles=(), *, msgdef: str | None = None, rihs01: str | None = None) -> None:
        """Declare a topic; its type's definition goes into the bag. ``msgdef``/``rihs01``
        override the typestore (a type the typestore does not know)."""
        if topic in self._connections:
            raise BagError(f"{self.path}: topic {topic} added twice")
        if msgdef is None and not ensure_type(self.typestore, msgtype):
            raise BagError(f"no message definition found for type {msgtype} (topic {topic}): not an installed ROS type")
        kwargs = {"msgdef": msgdef, "rihs01": rihs01} if msgdef is not None else {"typestore": self.typestore}
        self._connections[topic] = self._writer.add_connection(topic, msgtype, offered_qos_profiles=list(qos_profiles), **kwargs)

    def has_topic(self, topic: str) -> bool:
        return topic in self._connections

    def write(self, topic: str, timestamp: int, data: bytes) -> None:
        """Raw CDR bytes at log time ``timestamp`` [ns]."""
        self._writer.write(self._connections[topic], int(timestamp), data)
        self.counts[topic] += 1

    def write_message(self, topic: str, timestamp: int, msg) -> None:
        """A rosbags message object, serialized to CDR with the typestore."""
        conn = self._connections[topic]
        self.write(topic, timestamp, bytes(self.typestore.serialize_cdr(msg, conn.msgtype)))

    def flush(self) -> None:
        """Put the messages written so far on disk as a complete mcap chunk, so that a
        recorder killed without closing still leaves them readable (recovery scan). Uses
        the internals of rosbags' mcap writer (0.11): a no-op where they differ."""
        storage = getattr(self._writer, "storage", None)
        chunk = getattr(storage, "chunk", None)
        if storage is None or not getattr(chunk, "msgs", None) or not hasattr(storage, "close_chunk"):
            return
        storage.close_chunk()
        storage.bio.flush()

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._writer.close()

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
