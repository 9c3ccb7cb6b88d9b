"""Reading rosbag2 bags (a directory with metadata.yaml and .mcap files, or a bare .mcap).

An intact bag is read with ``rosbags.rosbag2.Reader``, streamed chunk by chunk. A bag that
rosbags refuses (cut short, garbage bytes, no metadata.yaml because the recorder was killed),
or that fails part way through, is read by the recovery scan (``recovery.py``), which keeps
every message it can parse that is plausible: on a channel the file defines, with a log time
inside the bag's time range and its chunk's, and a payload that decodes (when the type is
known). What is not is dropped and counted; :class:`~cctm_model.bag.errors.ReadReport` says
how many bytes it skipped, how many records it dropped and why, and how many of the messages
metadata.yaml lists it could not recover.
"""

from __future__ import annotations

import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator, NamedTuple

import yaml

from ..topics import ns_to_seconds
from .errors import BagError, BagReadError, BagWarning, ReadReport
from .recovery import McapScan, Schema, scan_mcap
from .typestore import ensure_type, make_typestore, register_definition

#: Why a recovered message was dropped by the reader (a key of ReadReport.dropped, beside
#: those of recovery.py).
UNDECODABLE_PAYLOAD = "payload does not decode"

__all__ = ["BagMessage", "TopicInfo", "BagReader"]

_NO_SCHEMA = Schema("", "", "")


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
    qos: list = field(default_factory=list)  # rosbags Qos the recorded publishers offered (metadata.yaml)


def _fingerprint(m: BagMessage) -> tuple[str, int, int, int]:
    """Identifies a message well enough to skip what was handed out before a rescan."""
    return m.topic, m.timestamp, len(m.data), hash(m.data)


def _read_metadata_yaml(path: Path) -> tuple[dict | None, str | None]:
    """(rosbag2_bagfile_information, None), or (None, what is wrong with metadata.yaml)."""
    meta = path / "metadata.yaml"
    if not meta.is_file():
        return None, "no metadata.yaml (recording not closed?)"
    try:
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
        int(info["message_count"])
        return info, None
    except Exception as exc:  # noqa: BLE001 - any damage to the file means: unreadable
        return None, f"metadata.yaml unreadable ({type(exc).__name__}: {exc})"


def _time_range(info: dict | None) -> tuple[int, int] | None:
    """The [first, last] log time [ns] metadata.yaml states (None when it does not)."""
    try:
        t0 = int(info["starting_time"]["nanoseconds_since_epoch"])
        return t0, t0 + int(info["duration"]["nanoseconds"])
    except Exception:  # noqa: BLE001 - absent or damaged: the file's own statement is used
        return None


class BagReader:
    """A rosbag2 bag (directory with metadata.yaml and .mcap files, or a bare .mcap file).

    Use as a context manager. ``topics``, ``report``, ``custom_data``, ``start_time`` /
    ``end_time`` [ns] are available after opening; :meth:`messages` yields raw messages in
    storage order, :meth:`messages_in_order` in log-time order; :meth:`decoded` also decodes
    them, skipping (with a :class:`BagWarning`) types that are unknown and not defined in
    the bag.

    ``full_scan=True`` reads the bag with the recovery scan even when it is intact: every
    chunk and record is read, CRCs are checked where recorded, every payload is decoded;
    ``scans`` then holds what the scan found of each file (``cctm-bag info --verify``).
    """

    def __init__(self, path: str | Path, *, full_scan: bool = False):
        self.path = Path(path)
        self.full_scan = full_scan
        self.scans: list[tuple[Path, McapScan]] = []  # after a scan: per file, messages left out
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
        if self.full_scan:
            self._open_scan()
            return
        from rosbags.interfaces import MessageDefinitionFormat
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
        if self.path.is_dir():  # a bare .mcap file has no metadata.yaml, hence no custom data
            info, _ = _read_metadata_yaml(self.path)
            self.custom_data = dict((info or {}).get("custom_data") or {})
        for conn in reader.connections:
            info = self.topics.setdefault(conn.topic, TopicInfo(conn.topic, conn.msgtype))
            info.count += conn.msgcount
            if not info.qos:
                info.qos = list(getattr(conn.ext, "offered_qos_profiles", None) or [])
            if conn.msgdef.data and not info.msgdef:
                info.msgdef = conn.msgdef.data
                info.msgdef_encoding = (
                    "ros2idl" if conn.msgdef.format == MessageDefinitionFormat.IDL else "ros2msg"
                )
        if reader.message_count:
            self.start_time, self.end_time = reader.start_time, reader.end_time - 1

    def _mcap_files(self) -> list[Path]:
        if self.path.is_file():
            return [self.path]
        info, _ = _read_metadata_yaml(self.path)
        files = []
        if info:
            files = [
                self.path / Path(p).name
                for p in info.get("relative_file_paths", [])
                if (self.path / Path(p).name).is_file()
            ]
        # */*.mcap: the file a splitting writer (writer.py) had open when it was killed
        return files or sorted(self.path.glob("*.mcap")) + sorted(self.path.glob("*/*.mcap"))

    def _topic(self, topic: str, schema: Schema) -> TopicInfo:
        """The topic's entry, created on first sight; takes the first embedded definition."""
        info = self.topics.setdefault(topic, TopicInfo(topic, schema.name))
        if schema.data and not info.msgdef:
            info.msgdef, info.msgdef_encoding = schema.data, schema.encoding
        return info

    def _open_scan(self) -> None:
        self.report.mode = "full scan" if self.full_scan else "recovery scan"
        self.scans = []
        info = None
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
        candidates: list[BagMessage] = []
        dropped = self.report.dropped
        rosbag2_metadata = None
        for f in files:
            if f.suffix != ".mcap":
                raise BagReadError(
                    f"{f}: only mcap storage can be recovered (rosbags: {self.report.problems[-1]})"
                )
            scan = scan_mcap(f, _time_range(info))  # schema and channel ids are per file
            for cid, ts, data in scan.messages:
                channel = scan.channels[cid]
                schema = scan.schemas.get(channel.schema_id, _NO_SCHEMA)
                candidates.append(BagMessage(channel.topic, schema.name, ts, data))
            for channel in scan.channels.values():  # topics whose messages were all lost too
                self._topic(channel.topic, scan.schemas.get(channel.schema_id, _NO_SCHEMA))
            self.report.problems.extend(scan.problems)
            self.report.bytes_skipped += scan.bytes_skipped
            dropped.update(scan.dropped)
            rosbag2_metadata = scan.rosbag2_metadata or rosbag2_metadata
            scan.messages = []  # they are in candidates now
            self.scans.append((f, scan))
        # A payload that does not decode is damage, not a message (types the bag cannot
        # decode at all are kept: decoded() skips and counts them as of unknown type).
        messages: list[BagMessage] = []
        for m in candidates:
            if self.can_decode(m.topic):
                try:
                    self.decode(m)
                except Exception:  # noqa: BLE001 - any deserializer error: damaged bytes
                    dropped[UNDECODABLE_PAYLOAD] += 1
                    continue
            self.topics[m.topic].count += 1
            messages.append(m)
        if dropped:
            reasons = "; ".join(f"{reason}: {n}" for reason, n in sorted(dropped.items()))
            self.report.note(f"{sum(dropped.values())} recovered records dropped as implausible ({reasons})")
        if self.report.messages_expected is None and rosbag2_metadata:
            try:
                self.report.messages_expected = int(yaml.safe_load(rosbag2_metadata)["message_count"])
            except Exception:  # noqa: BLE001 - a damaged copy: the loss stays uncounted
                pass
        if not messages:
            raise BagReadError(
                f"{self.path}: no readable messages ({'; '.join(self.report.problems) or 'empty'})"
            )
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
        return ns_to_seconds(self.end_time - self.start_time)

    @property
    def message_count(self) -> int:
        """Messages available for reading (exact after a recovery scan)."""
        return sum(t.count for t in self.topics.values())

    def messages_in_order(
        self, topics: Iterable[str] | None = None, start: int | None = None
    ) -> Iterator[BagMessage]:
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
        # What rosbags handed out before the damage showed and the scan did not accept (bytes
        # in a chunk without CRC that decode to nothing plausible) is out already: count it.
        unchecked = sum(yielded.values())
        if unchecked:
            self.report.messages_read += unchecked
            self.report.note(
                f"{unchecked} message(s) read before the damage was found are not among the recovered "
                "plausible records (a chunk without CRC: they could not be checked)"
            )

    # --- decoding --------------------------------------------------------------------

    @property
    def typestore(self):
        """The typestore this bag decodes with: Jazzy's standard types, then the bag's own
        definitions, then the installed cctm_msgs for types the bag does not define. The
        bag's definition wins over the installed one: a bag recorded before a message gained
        a field decodes with the definition it was recorded with."""
        if self._typestore is None:
            self._typestore = make_typestore(with_cctm=False)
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
                    self.report.note(
                        f"topic {topic}: the bag's definition of {info.msgtype} cannot be parsed ({exc})"
                    )
            if not ok:
                ok = ensure_type(store, info.msgtype)
        if not ok:
            text = (
                f"topic {topic}: message type {info.msgtype if info else '?'} is unknown and the bag "
                "holds no definition of it: its messages are skipped"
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
            n = self.report.undecodable[topic]
            text = f"topic {topic}: {n} messages could not be decoded (first: {err})"
            self.report.note(text)
            warnings.warn(f"{self.path}: {text}", BagWarning, stacklevel=2)
