"""Thinning a stream of updates to a rate, on an injected clock (pure Python, no rclpy).

The policy behind model_node's ``visualization_rate`` (backbone, markers and tip): every new
set is ``offer``-ed with the time it came; a periodic ``poll`` catches the last one up. Both
answer whether to show the latest update now. The rules, with period = 1 / rate:

- rate 0: every update is shown at once (``poll`` only shows one held from before the rate
  was set to 0);
- rate > 0: an update is shown at once when at least one period has passed since the last one
  shown (or none was shown yet); otherwise it is pending, and the first ``poll`` at least one
  period after the last shown one shows it. So two shows are never closer than one period,
  and the latest update is never left unshown for longer than one period plus one poll
  interval;
- nothing new since the last show: nothing to show;
- a clock that went back (before the last show) starts the period afresh: the update is shown.

Times are integers in nanoseconds, from whatever clock the caller uses; nothing here reads a
clock, so the rules are tested with made-up times.
"""

from __future__ import annotations

import math

__all__ = ["RateLimiter", "check_rate"]


def check_rate(rate: float) -> float:
    """``rate`` [Hz] as a float; ValueError unless it is finite and >= 0."""
    r = float(rate)
    if not (math.isfinite(r) and r >= 0.0):
        raise ValueError(f"rate must be a finite number >= 0 [Hz], got {rate!r}")
    return r


class RateLimiter:
    """At most ``rate`` shows per second of the latest update; rate 0 shows every update."""

    def __init__(self, rate: float):
        self.rate = rate
        self._last_ns: int | None = None  # when the last update was shown
        self._pending = False  # an update came that is not shown yet

    @property
    def rate(self) -> float:
        """[Hz], finite >= 0 (0 = every update)."""
        return self._rate

    @rate.setter
    def rate(self, value: float) -> None:
        r = check_rate(value)
        self._rate = r
        self._period_ns = round(1e9 / r) if r > 0 else 0

    @property
    def pending(self) -> bool:
        """True while an update has come that is not shown yet."""
        return self._pending

    def _due(self, now_ns: int) -> bool:
        """At least a period since the last show (always, at rate 0: the period is 0)."""
        last = self._last_ns
        return last is None or now_ns < last or now_ns - last >= self._period_ns

    def _show(self, now_ns: int) -> bool:
        self._last_ns = now_ns
        self._pending = False
        return True

    def offer(self, now_ns: int) -> bool:
        """A new update came at ``now_ns`` [ns]: True to show it now, False to hold it."""
        if self._due(now_ns):
            return self._show(now_ns)
        self._pending = True
        return False

    def poll(self, now_ns: int) -> bool:
        """The periodic check at ``now_ns`` [ns]: True to show the held update now."""
        if self._pending and self._due(now_ns):
            return self._show(now_ns)
        return False
