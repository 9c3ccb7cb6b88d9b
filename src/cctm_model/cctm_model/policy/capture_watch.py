"""Whether captures still arrive, on an injected clock (pure Python, no rclpy).

The policy behind fit_node's ``measurement_timeout``: every capture received is reported with
``captured(now_ns)``, whether it could be fitted or not (a capture that arrives means the
camera is alive; a failed fit is the fit's own report, not this one's). ``check(now_ns)``
judges the age of the last one, with timeout = ``measurement_timeout`` [s]:

- age <= timeout: OK;
- timeout < age <= ERROR_FACTOR x timeout: WARN "no capture for X s (measurement_timeout Y s)";
- age > ERROR_FACTOR x timeout (3 x): ERROR, the same message;
- before the first capture the age is counted from the start (``start_ns``): OK for the
  first timeout, then WARN "no capture yet" for good (never ERROR: a camera that has not
  started is reported as model_node reports an actuator with no data yet);
- timeout 0: not watched, always OK;
- a clock that went back (now before the last capture) counts as age 0: OK.

A new timeout applies at once to the age already reached (it is measured from the last
capture, not from the change). Times are integers in nanoseconds, from whatever clock the
caller uses; nothing here reads a clock, so the rules are tested with made-up times.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .pressure_set import Level

__all__ = ["ERROR_FACTOR", "CaptureCheck", "CaptureWatch", "check_timeout"]

ERROR_FACTOR = 3.0  # no capture for this many timeouts: ERROR (WARN from one timeout)


def check_timeout(timeout: float) -> float:
    """``timeout`` [s] as a float; ValueError unless it is finite and >= 0 (0 = off)."""
    t = float(timeout)
    if not (math.isfinite(t) and t >= 0.0):
        raise ValueError(f"measurement_timeout must be a finite number >= 0 [s] (0 = off), got {timeout!r}")
    return t


class CaptureCheck(NamedTuple):
    """The verdict now: level, message; age [s] of the last capture (since the start when
    there was none yet), NaN when not watched."""

    level: Level
    message: str
    age: float = math.nan


class CaptureWatch:
    """Ages the last capture against ``timeout`` [s] (0 = off); ``start_ns``: when watching
    began (the caller's start), the origin of the age before the first capture."""

    def __init__(self, timeout: float, start_ns: int):
        self.timeout = timeout
        self._start_ns = int(start_ns)
        self._last_ns: int | None = None  # when the last capture came
        self.captures = 0

    @property
    def timeout(self) -> float:
        """[s], finite >= 0 (0 = not watched)."""
        return self._timeout

    @timeout.setter
    def timeout(self, value: float) -> None:
        t = check_timeout(value)
        self._timeout = t
        self._timeout_ns = round(t * 1e9)

    @property
    def enabled(self) -> bool:
        return self._timeout_ns > 0

    def captured(self, now_ns: int) -> None:
        """A capture came at ``now_ns`` [ns] (fitted or not)."""
        self._last_ns = int(now_ns)
        self.captures += 1

    def age(self, now_ns: int) -> float:
        """[s] since the last capture, or since the start before the first; >= 0."""
        since = self._start_ns if self._last_ns is None else self._last_ns
        return max(0, now_ns - since) * 1e-9

    def check(self, now_ns: int) -> CaptureCheck:
        """The verdict at ``now_ns`` [ns]."""
        if not self.enabled:
            return CaptureCheck(Level.OK, "not watched (measurement_timeout 0)")
        since = self._start_ns if self._last_ns is None else self._last_ns
        age_ns = max(0, now_ns - since)
        age = age_ns * 1e-9
        if age_ns <= self._timeout_ns:
            if self._last_ns is None:
                return CaptureCheck(Level.OK, "waiting for the first capture", age)
            return CaptureCheck(Level.OK, f"last capture {age:.2f} s ago", age)
        if self._last_ns is None:
            return CaptureCheck(
                Level.WARN,
                f"no capture yet ({age:.2f} s since start, measurement_timeout {self._timeout:g} s)",
                age,
            )
        message = f"no capture for {age:.2f} s (measurement_timeout {self._timeout:g} s)"
        if age_ns > ERROR_FACTOR * self._timeout_ns:
            return CaptureCheck(Level.ERROR, message, age)
        return CaptureCheck(Level.WARN, message, age)
