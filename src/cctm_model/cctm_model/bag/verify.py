"""Verifying a bag (``cctm-bag info --verify``): read every chunk and record, say what is lost.

Plain ``info`` reads the bag's summary (rosbags' index and metadata.yaml) and no message, so
it cannot see damage inside a chunk. :func:`verify_bag` reads the bag with the recovery scan
(``BagReader(full_scan=True)``) and checks what can be checked:

- each chunk's CRC, where the writer recorded one (``BagWriter`` does; rosbags alone and
  older bags record none, and then a chunk's contents are checked only by parsing them);
- that each chunk is complete (not cut off) and of the size its header states;
- that every chunk the summary's index lists was found intact;
- that every record parses and every message is plausible (known channel, log time in the
  bag's and its chunk's time range) and decodes;
- that each topic holds the messages metadata.yaml (else the file's statistics) lists.

``ok`` is true only when all of these hold and nothing had to be skipped.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from .errors import ReadReport
from .reader import BagReader, _read_metadata_yaml

__all__ = ["TopicLoss", "Verification", "verify_bag", "verify_reader"]

_INTACT = ("crc ok", "no crc")
_STATE_TEXT = {
    "crc ok": "CRC ok",
    "no crc": "without a CRC",
    "crc mismatch": "CRC MISMATCH",
    "size mismatch": "of the wrong size",
}


@dataclass
class TopicLoss:
    """A topic whose readable messages are fewer than the bag lists."""

    topic: str
    expected: int
    readable: int

    @property
    def lost(self) -> int:
        return self.expected - self.readable


@dataclass
class Verification:
    """What reading every chunk and record of a bag found.

    chunks: chunk states by count ('crc ok', 'no crc', 'crc mismatch', 'size mismatch', 'cut
    off', 'unreadable'); chunks_indexed: chunks the summaries list (None when a file's summary
    could not be read); chunks_missing: indexed chunks not found intact; lost: topics short
    of messages; counts_known: whether the listed message counts could be read at all.
    """

    report: ReadReport
    chunks: Counter = field(default_factory=Counter)
    chunks_indexed: int | None = 0
    chunks_missing: int = 0
    lost: list[TopicLoss] = field(default_factory=list)
    counts_known: bool = True

    @property
    def ok(self) -> bool:
        damaged = any(state not in _INTACT for state in self.chunks)
        return (
            self.report.clean and not damaged and not self.chunks_missing and not self.lost
            and self.counts_known and self.chunks_indexed is not None
        )  # fmt: skip

    def lines(self) -> list[str]:
        """The ``info --verify`` integrity section."""
        r = self.report
        n = sum(self.chunks.values())
        crc = self.chunks["crc ok"] + self.chunks["crc mismatch"]
        if self.ok:
            what = (
                f"CRC checked on {crc} of {n}"
                if crc
                else "none with a CRC: contents checked by parsing and decoding only"
            )
            return [
                "integrity: ok (verified: every chunk and record read, every message decoded; "
                f"{n} chunks, {what})"
            ]
        out = [f"integrity: DAMAGED (verified: every chunk and record read): {r.summary()}"]
        states = ", ".join(f"{k} {_STATE_TEXT.get(state, state)}" for state, k in sorted(self.chunks.items()))
        indexed = (
            "the index is unreadable"
            if self.chunks_indexed is None
            else f"{self.chunks_indexed} indexed, {self.chunks_missing} of them not found intact"
        )
        out.append(f"  chunks: {n} found ({states or 'none'}); {indexed}")
        if self.lost:
            out.append("  lost:   " + ", ".join(f"{t.topic} {t.lost} of {t.expected}" for t in self.lost))
        elif not self.counts_known:
            out.append(
                "  lost:   unknown (no readable message counts: "
                "metadata.yaml and the file's statistics are missing)"
            )
        if r.dropped:
            out.append(
                "  dropped: " + ", ".join(f"{k} ({reason})" for reason, k in sorted(r.dropped.items()))
            )
        out += [f"  - {p}" for p in r.problems]
        return out


def _listed_counts(reader: BagReader) -> dict[str, int] | None:
    """Messages per topic the bag lists: metadata.yaml, else the files' statistics records."""
    if reader.path.is_dir():
        info, _ = _read_metadata_yaml(reader.path)
        if info is not None:
            try:
                return {
                    t["topic_metadata"]["name"]: int(t["message_count"])
                    for t in info["topics_with_message_count"]
                }
            except Exception:  # noqa: BLE001 - a damaged entry: fall back to the statistics
                pass
    counts: Counter = Counter()
    for _, scan in reader.scans:
        if scan.statistics is None:
            return None
        for cid, n in scan.statistics.channel_counts.items():
            channel = scan.channels.get(cid)
            if channel is None:
                return None
            counts[channel.topic] += n
    return dict(counts) if reader.scans else None


def verify_reader(reader: BagReader) -> Verification:
    """The verification of a bag opened with ``BagReader(path, full_scan=True)``."""
    if not reader.full_scan:
        raise ValueError("verify_reader needs a BagReader opened with full_scan=True")
    v = Verification(reader.report)
    for _, scan in reader.scans:
        v.chunks.update(state for _, state in scan.chunks)
        if scan.chunk_index is None or v.chunks_indexed is None:
            v.chunks_indexed = None
        else:
            intact = {offset for offset, state in scan.chunks if state in _INTACT}
            v.chunks_indexed += len(scan.chunk_index)
            v.chunks_missing += sum(1 for offset in scan.chunk_index if offset not in intact)
    listed = _listed_counts(reader)
    if listed is None:
        v.counts_known = False
    else:
        for topic, n in sorted(listed.items()):
            have = reader.topics[topic].count if topic in reader.topics else 0
            if have < n:
                v.lost.append(TopicLoss(topic, n, have))
    return v


def verify_bag(path: str | Path) -> Verification:
    """Read every chunk and record of the bag at ``path``; see the module doc. Raises
    BagReadError as BagReader does (no such bag, nothing readable)."""
    with BagReader(path, full_scan=True) as reader:
        return verify_reader(reader)
