"""Writing rosbag2 bags through ``rosbags.rosbag2.Writer`` (mcap storage, metadata version 9).

Each topic's message definition is embedded in the mcap schema, so the bag describes itself,
and each chunk carries the CRC-32 of its records, so that damage inside a chunk is found by
rosbags (which then refuses the chunk, and the reader recovers what it can), by the ``mcap``
tools and by ``cctm-bag info --verify``.
metadata.yaml is the one ROS 2 Jazzy writes: version 9 (QoS profiles as YAML mappings with
policy names), ``ros_distro: jazzy``, ``custom_data`` a mapping (``{}`` when empty; rosbags
writes null there, which Jazzy's metadata parser does not take as a map). A bag may be split
into several .mcap files (``max_bag_duration``, ``max_bag_size``) and compressed with zstd,
per file or per message, as ``ros2 bag record`` does.
"""

from __future__ import annotations

import struct
from binascii import crc32
from collections import Counter
from pathlib import Path

import yaml

from .errors import BagError
from .typestore import ensure_type, make_typestore

__all__ = ["BagWriter", "ROSBAG2_VERSION", "ROS_DISTRO", "COMPRESSION_MODES"]

#: rosbag2 metadata version written: 9, ROS 2 Jazzy's (rosbag2 0.26; 8 was Iron's).
ROSBAG2_VERSION = 9
#: ``ros_distro`` written into metadata.yaml.
ROS_DISTRO = "jazzy"
#: ``compression_mode`` values (None = no compression); the format is always zstd.
COMPRESSION_MODES = ("file", "message")


def _write_pending_chunk(writer) -> None:
    """Close the mcap chunk a ``rosbags.rosbag2.Writer`` holds in memory and flush the file.

    rosbags has no public flush: its mcap storage writes a chunk only once 1 MiB has
    accumulated, and the rest only at close. This is the one place that reaches into its
    internals (rosbags 0.11: ``Writer.storage``, ``McapWriter.chunk/close_chunk/bio``); where
    they differ it does nothing, and a killed recorder loses what was not yet written.
    """
    storage = getattr(writer, "storage", None)
    chunk = getattr(storage, "chunk", None)
    if storage is None or not getattr(chunk, "msgs", None) or not hasattr(storage, "close_chunk"):
        return
    storage.close_chunk()
    storage.bio.flush()


def _record_chunk_crcs(writer) -> bool:
    """Make the mcap storage of a ``rosbags.rosbag2.Writer`` record each chunk's CRC.

    rosbags (0.11) has no option for it: its ``McapWriter.close_chunk`` writes CRC 0 ("none").
    Wrapped here, it is called as before, then the CRC-32 of the chunk's uncompressed records
    is written into the chunk header it has just written, after checking, from the chunk
    index entry it keeps (``McapWriter.chunks[-1]``: start offset, length, compressed and
    uncompressed sizes), that the header is where the mcap layout puts it. Where rosbags'
    internals differ, nothing is patched and the chunks carry no CRC. True when wrapped.
    """
    storage = getattr(writer, "storage", None)
    close = getattr(storage, "close_chunk", None)
    if close is None or not all(hasattr(storage, a) for a in ("chunk", "chunks", "bio", "compression")):
        return False

    def close_chunk_with_crc() -> None:
        records = storage.chunk.bio.getvalue()
        close()
        try:
            index = storage.chunks[-1].getvalue()
            start, length = struct.unpack_from("<QQ", index, 16)
            compressed, uncompressed = struct.unpack_from("<QQ", index, len(index) - 16)
        except (AttributeError, IndexError, struct.error):
            return
        header = (
            8 + 8 + 8 + 4 + 4 + len(storage.compression) + 8
        )  # times, size, crc, compression, records length
        if uncompressed != len(records) or length != 9 + header + compressed:
            return
        end = storage.bio.tell()
        storage.bio.seek(start + 9 + 24)  # opcode, record length, start/end time, uncompressed size
        storage.bio.write(struct.pack("<I", crc32(records)))
        storage.bio.seek(end)

    storage.close_chunk = close_chunk_with_crc
    return True


def _positive_or_none(value, what: str):
    if value is None:
        return None
    if not value > 0:
        raise BagError(f"{what} must be > 0, got {value!r}")
    return value


class BagWriter:
    """Writes a rosbag2 bag (mcap storage, metadata version 9) through rosbags.

    ``add_topic`` embeds the type's definition from the typestore (our cctm_msgs types and
    any installed ROS type are registered from their .msg files on demand). ``write`` takes
    raw CDR bytes, ``write_message`` a rosbags message object. Closing writes metadata.yaml;
    as a context manager the bag is closed (valid) even when the block raises.
    ``chunk_crcs`` says whether the chunks carry CRCs (see ``_record_chunk_crcs``).

    Splitting: with ``max_bag_duration`` [s] or ``max_bag_size`` [bytes], a message that would
    make the current file span ``max_bag_duration`` or more of log time, or that arrives when
    the messages in the current file add up to ``max_bag_size`` bytes or more (raw CDR, before
    compression), starts a new file; the files are ``<name>_0.mcap``, ``<name>_1.mcap``, ...
    as ros2 bag names them, and each holds every topic. A file being written is in the
    subdirectory ``<name>_<k>/`` until it is closed. Without splitting the bag has the one
    file ``<name>.mcap``.

    ``compression_mode``: None, ``'file'`` (each closed file becomes ``.mcap.zstd``) or
    ``'message'`` (each message's bytes zstd-compressed).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        typestore=None,
        custom_data: dict[str, str] | None = None,
        version: int = ROSBAG2_VERSION,
        max_bag_duration: float | None = None,
        max_bag_size: int | None = None,
        compression_mode: str | None = None,
    ):
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path} exists already: choose a new bag path (bags are never overwritten)")
        if compression_mode not in (None, *COMPRESSION_MODES):
            raise BagError(
                f"compression mode must be one of {', '.join(COMPRESSION_MODES)} (or none), "
                f"got {compression_mode!r}"
            )
        self.max_bag_duration = _positive_or_none(max_bag_duration, "max bag duration [s]")
        self.max_bag_size = _positive_or_none(max_bag_size, "max bag size [bytes]")
        self.compression_mode = compression_mode
        self.version = version
        self.typestore = typestore if typestore is not None else make_typestore()
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._split = self.max_bag_duration is not None or self.max_bag_size is not None
        self._topics: dict[str, tuple] = {}  # topic -> add_connection arguments, for each file
        self._connections: dict[str, object] = {}  # topic -> connection of the current file
        self._parts: list[dict] = []  # metadata of the closed files
        self._part_index = 0
        self._part_first: int | None = None  # [ns] first log time in the current file
        self._part_bytes = 0
        self.counts: Counter = Counter()
        self._closed = False
        if self._split:
            self.path.mkdir(parents=True)
        self._writer = self._open_part()

    # --- files ------------------------------------------------------------------------

    def _part_dir(self) -> Path:
        return self.path / f"{self.path.name}_{self._part_index}" if self._split else self.path

    def _open_part(self):
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

        writer = Writer(self._part_dir(), version=self.version, storage_plugin=StoragePlugin.MCAP)
        if self.compression_mode is not None:
            writer.set_compression(CompressionMode[self.compression_mode.upper()], CompressionFormat.ZSTD)
        for key, value in self.custom_data.items():
            writer.set_custom_data(key, value)
        writer.open()
        self.chunk_crcs = _record_chunk_crcs(writer)
        self._connections = {}
        for topic, (msgtype, qos, kwargs) in self._topics.items():
            self._connections[topic] = writer.add_connection(
                topic, msgtype, offered_qos_profiles=qos, **kwargs
            )
        self._part_first, self._part_bytes = None, 0
        return writer

    def _close_part(self) -> None:
        """Close the current file; with splitting, move it up into the bag directory."""
        self._writer.close()
        part = self._part_dir()
        info = yaml.safe_load((part / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        if self._split:
            for name in info["relative_file_paths"]:
                (part / name).rename(self.path / name)
            (part / "metadata.yaml").unlink()
            part.rmdir()
        self._parts.append(info)

    def _write_metadata(self) -> None:
        """metadata.yaml for the whole bag, from the closed files' own (rosbags writes one per
        file): the Jazzy fields, the files in order, per-topic counts summed."""
        first = self._parts[0]
        files = [
            f for p in self._parts for f in p["files"]
        ]  # a split starts a file with a message: none is empty
        counted = [f for f in files if f["message_count"]]
        start = min(
            (f["starting_time"]["nanoseconds_since_epoch"] for f in counted),
            default=first["starting_time"]["nanoseconds_since_epoch"],
        )
        end = max(
            (f["starting_time"]["nanoseconds_since_epoch"] + f["duration"]["nanoseconds"] for f in counted),
            default=start,
        )
        topics: dict[str, dict] = {}
        for p in self._parts:
            for t in p["topics_with_message_count"]:
                name = t["topic_metadata"]["name"]
                entry = topics.setdefault(name, {"topic_metadata": t["topic_metadata"], "message_count": 0})
                entry["message_count"] += t["message_count"]
        info = dict(first)
        info.update(
            version=self.version,
            relative_file_paths=[f["path"] for f in files],
            files=files,
            duration={"nanoseconds": end - start},
            starting_time={"nanoseconds_since_epoch": start},
            message_count=sum(f["message_count"] for f in files),
            topics_with_message_count=list(topics.values()),
            custom_data=dict(self.custom_data),
            ros_distro=ROS_DISTRO,
        )
        tmp = self.path / "metadata.yaml.tmp"
        tmp.write_text(
            yaml.safe_dump({"rosbag2_bagfile_information": info}, default_flow_style=False, sort_keys=False)
        )
        tmp.replace(self.path / "metadata.yaml")

    # --- writing ----------------------------------------------------------------------

    def add_topic(
        self,
        topic: str,
        msgtype: str,
        qos_profiles=(),
        *,
        msgdef: str | None = None,
        rihs01: str | None = None,
    ) -> None:
        """Declare a topic; its type's definition goes into the bag. ``msgdef``/``rihs01``
        override the typestore (a type the typestore does not know). ``qos_profiles``:
        rosbags ``Qos`` of the recorded publishers (metadata ``offered_qos_profiles``)."""
        if topic in self._topics:
            raise BagError(f"{self.path}: topic {topic} added twice")
        if msgdef is None and not ensure_type(self.typestore, msgtype):
            raise BagError(
                f"no message definition found for type {msgtype} (topic {topic}): not an installed ROS type"
            )
        kwargs = {"msgdef": msgdef, "rihs01": rihs01} if msgdef is not None else {"typestore": self.typestore}
        self._topics[topic] = (msgtype, list(qos_profiles), kwargs)
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, offered_qos_profiles=list(qos_profiles), **kwargs
        )

    def has_topic(self, topic: str) -> bool:
        return topic in self._topics

    @property
    def file_count(self) -> int:
        """Files written so far, the open one included."""
        return len(self._parts) + (0 if self._closed else 1)

    def _should_split(self, timestamp: int) -> bool:
        if not self._split or self._part_first is None:
            return False
        if self.max_bag_duration is not None and timestamp - self._part_first >= self.max_bag_duration * 1e9:
            return True
        return self.max_bag_size is not None and self._part_bytes >= self.max_bag_size

    def write(self, topic: str, timestamp: int, data: bytes) -> None:
        """Raw CDR bytes at log time ``timestamp`` [ns]."""
        if topic not in self._topics:
            raise BagError(f"{self.path}: topic {topic} was not added")
        timestamp = int(timestamp)
        if self._should_split(timestamp):
            self._close_part()
            self._part_index += 1
            self._writer = self._open_part()
        self._writer.write(self._connections[topic], timestamp, data)
        if self._part_first is None:
            self._part_first = timestamp
        self._part_bytes += len(data)
        self.counts[topic] += 1

    def write_message(self, topic: str, timestamp: int, msg) -> None:
        """A rosbags message object, serialized to CDR with the typestore."""
        msgtype = self._topics[topic][0]
        self.write(topic, timestamp, bytes(self.typestore.serialize_cdr(msg, msgtype)))

    def flush(self) -> None:
        """Put the messages written so far on disk as a complete mcap chunk, so that a
        writer killed without closing still leaves them readable (by the recovery scan)."""
        _write_pending_chunk(self._writer)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._close_part()
            self._write_metadata()

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
