"""Errors and warnings of the bag tools, and the report of what reading a bag skipped."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

__all__ = [
    "BagError",
    "BagReadError",
    "BagWarning",
    "MissingTopicError",
    "ActuatorMismatchError",
    "ReadReport",
]


class BagError(Exception):
    """A bag cannot be used as asked; the message names the bag and the problem."""


class BagReadError(BagError):
    """Nothing usable could be read from a bag (missing, not a bag, no readable data)."""


class MissingTopicError(BagError):
    """A topic the evaluation needs is not in the bag."""


class ActuatorMismatchError(BagError):
    """The arm config's actuators are not the ones the bag has pressure topics for."""


class BagWarning(UserWarning):
    """Something in a bag was skipped (unknown type, undecodable message, damaged bytes)."""


@dataclass
class ReadReport:
    """How a bag was read and what had to be skipped.

    mode: 'rosbags' (intact bag) or 'recovery scan'.
    messages_read: messages readable in the file (all topics).
    messages_expected: message count listed in metadata.yaml (None when it is unreadable).
    bytes_skipped: damaged or unparseable bytes that were skipped.
    unknown_type / undecodable: messages skipped when decoding, per topic.
    dropped: records the recovery scan parsed but left out as implausible, by reason (log
    time outside the bag's or its chunk's range, channel not defined, payload does not
    decode); they are not among messages_read.
    problems: human-readable notes, in the order found.
    """

    mode: str = "rosbags"
    messages_read: int = 0
    messages_expected: int | None = None
    bytes_skipped: int = 0
    unknown_type: Counter = field(default_factory=Counter)
    undecodable: Counter = field(default_factory=Counter)
    dropped: Counter = field(default_factory=Counter)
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
        return (
            not self.problems and self.bytes_skipped == 0 and self.messages_skipped == 0 and not self.dropped
        )

    def summary(self) -> str:
        """One line: what was read and what was skipped."""
        exp = (
            f" of {self.messages_expected} listed in metadata.yaml"
            if self.messages_expected is not None
            else ""
        )
        parts = [f"{self.messages_read} messages read{exp} ({self.mode})"]
        if self.messages_missing:
            parts.append(f"{self.messages_missing} messages missing")
        if self.bytes_skipped:
            parts.append(f"{self.bytes_skipped} bytes skipped")
        if self.unknown_type:
            parts.append(f"{sum(self.unknown_type.values())} messages of unknown type skipped")
        if self.undecodable:
            parts.append(f"{sum(self.undecodable.values())} undecodable messages skipped")
        if self.dropped:
            parts.append(f"{sum(self.dropped.values())} implausible records dropped")
        return ", ".join(parts)

    def note(self, text: str) -> None:
        self.problems.append(text)
