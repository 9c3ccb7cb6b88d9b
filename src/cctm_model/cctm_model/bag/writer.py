"""Writing rosbag2 bags through ``rosbags.rosbag2.Writer`` (mcap storage, metadata version 8).

Each topic's message definition is embedded in the mcap schema, so the bag describes itself,
and each chunk carries the CRC-32 of its records, so that damage inside a chunk is found by
rosbags (which then refuses the chunk, and the reader recovers what it can), by the ``mcap``
tools and by ``cctm-bag info --verify``.
"""

from __future__ import annotations

import struct
from binascii import crc32
from collections import Counter
from pathlib import Path

from .errors import BagError
from .typestore import ensure_type, make_typestore

__all__ = ["BagWriter", "ROSBAG2_VERSION"]

#: rosbag2 metadata version written: 8 is ROS 2 Jazzy's (9 is newer and Jazzy refuses it).
ROSBAG2_VERSION = 8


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
        header = 8 + 8 + 8 + 4 + 4 + len(storage.compression) + 8  # times, size, crc, compression, records length
        if uncompressed != len(records) or length != 9 + header + compressed:
            return
        end = storage.bio.tell()
        storage.bio.seek(start + 9 + 24)  # opcode, record length, start/end time, uncompressed size
        storage.bio.write(struct.pack("<I", crc32(records)))
        storage.bio.seek(end)

    storage.close_chunk = close_chunk_with_crc
    return True


class BagWriter:
    """Writes a rosbag2 bag (mcap storage, metadata version 8) through rosbags.

    ``add_topic`` embeds the type's definition from the typestore (our cctm_msgs types and
    any installed ROS type are registered from their .msg files on demand). ``write`` takes
    raw CDR bytes, ``write_message`` a rosbags message object. Closing writes metadata.yaml;
    as a context manager the bag is closed (valid) even when the block raises.
    ``chunk_crcs`` says whether the chunks carry CRCs (see ``_record_chunk_crcs``).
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
        self.chunk_crcs = _record_chunk_crcs(self._writer)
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
        writer killed without closing still leaves them readable (by the recovery scan)."""
        _write_pending_chunk(self._writer)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._writer.close()

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
