"""Writing rosbag2 bags through ``rosbags.rosbag2.Writer`` (mcap storage, metadata version 8).

Each topic's message definition is embedded in the mcap schema, so the bag describes itself.
"""

from __future__ import annotations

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
