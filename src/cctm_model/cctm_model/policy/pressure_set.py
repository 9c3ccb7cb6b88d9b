"""Input policy of model_node as a pure class: measured pressures -> consistent pressure sets.

A pressure set is usable when every actuator's latest sample is finite, inside the muscle's
range (within ``tolerance``: regulator noise around the ends is clipped into it) and not
older than ``stale_timeout`` by receipt time; with ``sync_tolerance`` > 0 the samples' header
stamps must also lie within that window (sampled together). With ``every_set`` each actuator
must also have delivered a new sample since the last set was taken. Everything else is
reported, per actuator, as a level (OK / WARN / ERROR, the diagnostic_msgs values) with a
message. Times are integer nanoseconds, pressures pascals.

The class does no I/O and keeps no clock: the caller passes receipt times and "now", so every
rule is unit-testable without DDS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Sequence

import numpy as np

from ..topics import STANDARD_ATMOSPHERE

__all__ = ["Level", "InputCheck", "PressureSet", "PressureSetAssembler", "Transition"]


class Level(IntEnum):
    """Severity, with the values of diagnostic_msgs/DiagnosticStatus levels."""

    OK = 0
    WARN = 1
    ERROR = 2


@dataclass(frozen=True)
class InputCheck:
    """Verdict on one actuator's latest sample: ``short`` names the problem in a word or
    two, ``message`` says it whole; gauge [Pa] (clipped into range) when usable, age [s]."""

    level: Level
    short: str
    message: str
    gauge: float = math.nan
    age: float = math.nan


@dataclass(frozen=True)
class PressureSet:
    """gauges: (n,) gauge pressures [Pa] in the arm's actuator order, inside the range;
    stamp_ns: the newest header stamp among them [ns]; new: not handed out before."""

    gauges: np.ndarray
    stamp_ns: int
    new: bool = True


@dataclass(frozen=True)
class Transition:
    """One actuator's level changed (to be logged once): name, new level, message."""

    actuator: str
    level: Level
    message: str


_NO_DATA = InputCheck(Level.WARN, "no data yet", "no data yet")
_SYNC_OK = InputCheck(Level.OK, "ok", "")


class _Sample:
    """Latest sample of one actuator, as plain floats so that ``add`` stays cheap."""

    __slots__ = ("absolute", "stamp_ns", "received_ns", "count", "fresh", "value_check")

    def __init__(self):
        self.absolute = math.nan  # [Pa]
        self.stamp_ns = 0  # header stamp [ns]
        self.received_ns = 0  # receipt time [ns]
        self.count = 0
        self.fresh = False  # arrived since the last set was taken
        self.value_check = _NO_DATA  # verdict on the value alone (staleness is checked against now)


class PressureSetAssembler:
    """Collects the latest pressure of each actuator and hands out consistent sets.

    actuator_names: in the arm's order. pressure_range: (p_min, p_max) gauge [Pa].
    atmosphere [Pa]: gauge = absolute - atmosphere. stale_timeout [s] > 0. tolerance [Pa] >= 0.
    sync_tolerance [s] >= 0 (0 = off). every_set: a set needs a new sample of every actuator.
    """

    def __init__(
        self,
        actuator_names: Sequence[str],
        pressure_range: tuple[float, float],
        *,
        atmosphere: float = STANDARD_ATMOSPHERE,
        stale_timeout: float = 0.5,
        tolerance: float = 0.0,
        sync_tolerance: float = 0.0,
        every_set: bool = True,
    ):
        lo, hi = (float(x) for x in pressure_range)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"pressure_range must be finite with p_min < p_max, got {pressure_range}")
        if len(actuator_names) == 0:
            raise ValueError("at least one actuator is needed")
        self.actuator_names = list(actuator_names)
        self.pressure_range = (lo, hi)
        self.atmosphere = atmosphere
        self.stale_timeout = stale_timeout
        self.tolerance = tolerance
        self.sync_tolerance = sync_tolerance
        self.every_set = bool(every_set)
        self._samples = [_Sample() for _ in self.actuator_names]
        self._logged: list[Level | None] = [None] * len(
            self.actuator_names
        )  # last level reported per actuator
        self._transitions: list[Transition] = []
        self._last: PressureSet | None = None  # the last set handed out
        self._last_taken_ns: int | None = None  # receipt clock [ns] when it was taken
        self._complete_ns: int | None = None  # receipt clock [ns] when every actuator had first reported
        self.sets = 0  # new sets handed out
        self.unsynchronized = 0  # completed sets refused for their stamp spread

    # --- settings (validated: a bad value raises ValueError and changes nothing) -----------

    @property
    def atmosphere(self) -> float:
        return self._atmosphere

    @atmosphere.setter
    def atmosphere(self, value: float) -> None:
        self._atmosphere = _positive("atmosphere", value)
        self._recheck()

    @property
    def stale_timeout(self) -> float:
        return self._stale_ns * 1e-9

    @stale_timeout.setter
    def stale_timeout(self, value: float) -> None:
        self._stale_ns = int(_positive("stale_timeout", value) * 1e9)

    @property
    def tolerance(self) -> float:
        return self._tolerance

    @tolerance.setter
    def tolerance(self, value: float) -> None:
        self._tolerance = _non_negative("tolerance", value)
        self._recheck()

    @property
    def sync_tolerance(self) -> float:
        return self._sync_ns * 1e-9

    @sync_tolerance.setter
    def sync_tolerance(self, value: float) -> None:
        self._sync_ns = int(round(_non_negative("sync_tolerance", value) * 1e9))

    def _recheck(self) -> None:
        # The verdicts on stored values depend on atmosphere and tolerance.
        for k, smp in enumerate(getattr(self, "_samples", ())):
            if smp.count:
                smp.value_check = self._check_value(smp.absolute)
                self._note(k, smp.value_check)
        self._last = None  # the cached set was computed under the old settings

    # --- input -------------------------------------------------------------------------

    def add(self, index: int, absolute: float, stamp_ns: int, received_ns: int) -> PressureSet | None:
        """Store actuator ``index``'s sample (absolute Pa, header stamp and receipt time [ns]).

        With ``every_set``, returns the new set this sample completes, or None."""
        smp = self._samples[index]
        smp.absolute = absolute = float(absolute)
        smp.stamp_ns = stamp_ns
        smp.received_ns = received_ns
        smp.count += 1
        smp.fresh = True
        smp.value_check = check = self._check_value(absolute)
        if check.level is not self._logged[index]:
            self._note(index, check)
        if self._complete_ns is None and all(s.count for s in self._samples):
            self._complete_ns = received_ns
        if not self.every_set:
            return None
        for s in self._samples:
            if not s.fresh or s.value_check.level:
                return None
        if received_ns - min(s.received_ns for s in self._samples) > self._stale_ns:
            return None  # an old sample completes nothing; the next check reports it stale
        if not self._synchronized():
            self.unsynchronized += 1
            return None
        return self._take(received_ns)

    def latest(self, now_ns: int) -> PressureSet | None:
        """The set to publish now at a fixed rate: a new one when every input is good (and,
        with sync, the stamps line up), else the last one while inputs are good but not
        synchronized; None when an input is missing, stale, or bad."""
        if any(c.level for c in self.checks(now_ns)):
            return None
        if self._synchronized():
            if self._last is not None and not any(s.fresh for s in self._samples):
                return PressureSet(self._last.gauges, self._last.stamp_ns, new=False)
            return self._take(now_ns)
        if self._last is None:
            return None
        self.unsynchronized += 1
        return PressureSet(self._last.gauges, self._last.stamp_ns, new=False)

    def _take(self, now_ns: int) -> PressureSet:
        gauges = np.array([s.value_check.gauge for s in self._samples])
        stamp = max(s.stamp_ns for s in self._samples)
        for s in self._samples:
            s.fresh = False
        self._last = PressureSet(gauges, stamp)
        self._last_taken_ns = now_ns
        self.sets += 1
        return self._last

    # --- checks ------------------------------------------------------------------------

    def _check_value(self, absolute: float) -> InputCheck:
        if not math.isfinite(absolute):
            return InputCheck(Level.ERROR, f"pressure is {absolute}", f"pressure is {absolute}")
        lo, hi = self.pressure_range
        gauge = absolute - self._atmosphere
        if gauge < lo - self._tolerance or gauge > hi + self._tolerance:
            return InputCheck(
                Level.ERROR,
                "out of range",
                f"gauge pressure {gauge:.0f} Pa outside [{lo:.0f}, {hi:.0f}] Pa (absolute {absolute:.0f} Pa)",
            )
        gauge = min(max(gauge, lo), hi)  # regulator noise around the ends of the range
        return InputCheck(Level.OK, "ok", f"gauge pressure {gauge:.0f} Pa", gauge=gauge)

    def check(self, index: int, now_ns: int) -> InputCheck:
        """The verdict on actuator ``index`` now (value and age)."""
        smp = self._samples[index]
        if smp.count == 0:
            return _NO_DATA
        age = (now_ns - smp.received_ns) * 1e-9
        if now_ns - smp.received_ns > self._stale_ns:
            return InputCheck(
                Level.ERROR,
                "stale",
                f"stale: no pressure for {age:.2f} s (stale_timeout {self.stale_timeout:g} s)",
                age=age,
            )
        c = smp.value_check
        return InputCheck(c.level, c.short, c.message, c.gauge, age)

    def checks(self, now_ns: int) -> list[InputCheck]:
        """Every actuator's verdict now; level changes are queued for :meth:`transitions`."""
        out = [self.check(k, now_ns) for k in range(len(self._samples))]
        for k, c in enumerate(out):
            if c.level is not self._logged[k]:
                self._note(k, c)
        return out

    def sync_check(self, now_ns: int, checks: list[InputCheck] | None = None) -> InputCheck:
        """WARN when good inputs have not formed a synchronized set for stale_timeout: since the
        last set taken, or, before the first, since every actuator had first reported.

        ``checks``: the verdicts of :meth:`checks` at ``now_ns``, when the caller has them."""
        checks = self.checks(now_ns) if checks is None else checks
        if self._sync_ns <= 0 or any(c.level for c in checks):
            return _SYNC_OK
        since = self._last_taken_ns if self._last_taken_ns is not None else self._complete_ns
        if since is None or now_ns - since <= self._stale_ns:
            return _SYNC_OK
        return InputCheck(
            Level.WARN,
            "unsynchronized",
            f"inputs not synchronized: stamps spread {self.stamp_spread():.4f} s > sync_tolerance "
            f"{self.sync_tolerance:g} s (no consistent set for {(now_ns - since) * 1e-9:.2f} s)",
        )

    def stamp_spread(self) -> float:
        """[s] newest minus oldest header stamp of the latest samples; NaN until every
        actuator has reported (a missing one has no stamp to spread from)."""
        if self._complete_ns is None:
            return math.nan
        stamps = [s.stamp_ns for s in self._samples]
        return (max(stamps) - min(stamps)) * 1e-9

    def _synchronized(self) -> bool:
        if self._sync_ns <= 0:
            return True
        stamps = [s.stamp_ns for s in self._samples]
        return max(stamps) - min(stamps) <= self._sync_ns

    # --- reporting ---------------------------------------------------------------------

    def _note(self, index: int, check: InputCheck) -> None:
        previous = self._logged[index]
        if check.level is previous:
            return
        # The start-up WARN ("no data yet") is expected: not worth a log line.
        if previous is not None or check.level is not Level.WARN:
            self._transitions.append(Transition(self.actuator_names[index], check.level, check.message))
        self._logged[index] = check.level

    @property
    def pending_transitions(self) -> bool:
        """Level changes are waiting in :meth:`transitions`."""
        return bool(self._transitions)

    def transitions(self) -> list[Transition]:
        """Level changes since the last call (each one to be logged once), oldest first."""
        out, self._transitions = self._transitions, []
        return out

    def samples(self, index: int) -> tuple[int, float]:
        """(messages received, latest absolute pressure [Pa]) of actuator ``index``."""
        smp = self._samples[index]
        return smp.count, smp.absolute


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return value


def _non_negative(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    return value
