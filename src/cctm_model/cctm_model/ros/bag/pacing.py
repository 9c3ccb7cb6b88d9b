"""Playback timing without ROS: where bag time stands under pause, resume and step
(PlaybackControl), waiting for subscribers before the first message (wait_to_start), and
handing out each message when it is due, with /clock ticks between (paced).

The clock is injectable everywhere (``now``, ``sleep``, ``wait``), so tests run it without
sleeping; ``play`` (play.py) uses the monotonic clock.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Callable, Iterable

from ...topics import ns_to_seconds, seconds_to_ns

__all__ = ["PlaybackControl", "paced", "wait_to_start"]


class PlaybackControl:
    """Where playback is in bag time, under pause, resume and step (thread-safe, no ROS).

    Running, bag time advances from an anchor (wall [s], bag [ns]) at ``rate``; paused it
    stands still. ``step`` (only while paused) lets one message out, and bag time then
    stands at that message's. Resuming goes on from where bag time stands."""

    def __init__(self, rate: float = 1.0, start_paused: bool = False):
        if not rate > 0:
            raise ValueError(f"rate must be > 0, got {rate!r}")
        self.rate = rate
        self.paused = start_paused
        self._wall = 0.0
        self._bag = 0
        self._steps = 0
        self._cond = threading.Condition()

    def start(self, wall: float, bag: int) -> None:
        """A pass starts: bag time ``bag`` at wall time ``wall`` (paused or not)."""
        with self._cond:
            self._wall, self._bag, self._steps = wall, bag, 0

    def position(self, wall: float) -> int:
        """Bag time [ns] at wall time ``wall``."""
        with self._cond:
            if self.paused:
                return self._bag
            return self._bag + seconds_to_ns((wall - self._wall) * self.rate)

    def due(self, bag: int) -> float:
        """Wall time [s] at which bag time reaches ``bag`` (inf while paused)."""
        with self._cond:
            if self.paused:
                return math.inf
            return self._wall + ns_to_seconds(bag - self._bag) / self.rate

    def toggle(self, wall: float) -> bool:
        """Pause or resume at wall time ``wall``; returns whether now paused."""
        with self._cond:
            if self.paused:
                self._wall = wall
                self.paused = False
            else:
                self._bag = self._bag + seconds_to_ns((wall - self._wall) * self.rate)
                self.paused = True
            self._cond.notify_all()
            return self.paused

    def step(self) -> bool:
        """Ask for the next message now; ignored (False) unless paused."""
        with self._cond:
            if not self.paused:
                return False
            self._steps += 1
            self._cond.notify_all()
            return True

    def take_step(self, bag: int) -> bool:
        """Paused with a step asked for: use it for the message at ``bag`` [ns]."""
        with self._cond:
            if not (self.paused and self._steps):
                return False
            self._steps -= 1
            self._bag = max(self._bag, bag)
            return True

    def wait(self, timeout: float) -> None:
        """Sleep up to ``timeout`` [s], less if a key changes the state."""
        with self._cond:
            self._cond.wait(max(0.0, timeout))


def wait_to_start(
    ready: Callable[[], bool],
    wait_for_subscribers: float,
    delay: float,
    stop: threading.Event,
    *,
    now: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], object] | None = None,
) -> bool:
    """Before the first message: wait up to ``wait_for_subscribers`` [s] for ``ready()``
    (every topic has a subscriber), then ``delay`` [s] more (``--delay``). ``now`` and
    ``sleep`` are the clock (default: monotonic time, ``stop.wait``). Returns ``ready()``."""
    sleep = sleep or stop.wait
    deadline = now() + max(0.0, wait_for_subscribers)
    ok = ready()
    while not ok and now() < deadline and not stop.is_set():
        sleep(0.01)
        ok = ready()
    sleep(max(0.0, delay))
    return ok


def paced(
    messages: Iterable,
    control: PlaybackControl,
    stop: threading.Event,
    *,
    end: int | None = None,
    clock_period: float | None = None,
    publish_clock: Callable[[int], None] | None = None,
    now: Callable[[], float] = time.monotonic,
    wait: Callable[[float], object] | None = None,
):
    """Yield ``(message, stepped)`` for each of ``messages`` (bag order, ``.timestamp`` [ns])
    when it is due: when ``control`` says bag time has reached it (``rate``, pause), or at
    once for a step asked while paused (``stepped`` True). Stops after ``end`` [ns] or when
    ``stop`` is set (nothing is handed out after it). With ``publish_clock``, calls it with
    the bag time every ``clock_period`` [s] of wall time meanwhile (a tick missed under load
    is skipped, not caught up). ``now`` and ``wait`` (sleep up to [s]; default
    ``control.wait``, which a key wakes) are the clock, for tests."""
    wait = wait or control.wait
    next_clock = now()
    for m in messages:
        if end is not None and m.timestamp > end:
            return
        stepped = False
        while not stop.is_set():
            t = now()
            if publish_clock is not None and t >= next_clock:
                publish_clock(control.position(t))
                next_clock += clock_period
                if next_clock <= t:  # late (a loaded machine): the next tick a period from now
                    next_clock = t + clock_period
            if control.take_step(m.timestamp):
                stepped = True
                break
            target = control.due(m.timestamp)
            if t >= target:
                break
            wake = min(target, next_clock) if publish_clock is not None else target
            wait(min(wake - t, 0.05))
        if stop.is_set():
            return
        yield m, stepped
