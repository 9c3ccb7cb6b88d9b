"""Dynamics of one simulated pressure regulator, in gauge pascals (pure Python, no rclpy).

The regulator tracks its setpoint like a first-order lag with a slew-rate limit, inside the
range it can physically produce ([0, p_max] gauge: no vacuum, no more than the muscle's
rated pressure). Its pressure sensor adds Gaussian noise, and for fault-injection tests it
can read with a bias or freeze at the value it last read. The noise, bias and freeze act on
the reading only, never on the physical state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Regulator", "SetpointResult"]


@dataclass(frozen=True)
class SetpointResult:
    """Outcome of a setpoint request: accepted (maybe saturated to [0, p_max]) or ignored."""

    accepted: bool
    saturated: bool
    target: float  # the setpoint in force afterwards [Pa gauge]


class _Setting:
    """A float setting of the regulator, checked when set: finite and > 0 (``positive``) or
    >= 0, else ValueError "<name> must be <requirement>, got <value>"; stored as _<name>."""

    def __init__(self, positive: bool, requirement: str):
        self.positive = positive
        self.requirement = requirement

    def __set_name__(self, owner, name: str):
        self.name = name
        self.stored = "_" + name

    def __get__(self, obj, objtype=None):
        return self if obj is None else getattr(obj, self.stored)

    def __set__(self, obj, value: float):
        if not (math.isfinite(value) and (value > 0 if self.positive else value >= 0)):
            raise ValueError(f"{self.name} must be {self.requirement}, got {value!r}")
        setattr(obj, self.stored, float(value))


class Regulator:
    """One pressure regulator.

    p_max: highest pressure it produces [Pa gauge] (the muscle's range maximum).
    time_constant: first-order lag tau [s], > 0.
    max_slew_rate: largest |dp/dt| [Pa/s]; 0 turns the limit off.
    noise_stddev: sensor noise 1-sigma [Pa], >= 0.
    rng: numpy Generator for the sensor noise (seeded for reproducible runs).
    """

    def __init__(
        self,
        p_max: float,
        time_constant: float = 0.15,
        max_slew_rate: float = 1.0e6,
        noise_stddev: float = 300.0,
        rng: np.random.Generator | None = None,
    ):
        if not (math.isfinite(p_max) and p_max > 0):
            raise ValueError(f"p_max must be a finite pressure > 0 Pa, got {p_max!r}")
        self.p_max = float(p_max)
        self.time_constant = time_constant
        self.max_slew_rate = max_slew_rate
        self.noise_stddev = noise_stddev
        self.rng = rng if rng is not None else np.random.default_rng()
        self.state = 0.0  # physical pressure [Pa gauge]; starts at atmospheric
        self.target = 0.0  # saturated setpoint in force [Pa gauge]
        self.requested = 0.0  # last valid setpoint as requested, before saturation [Pa gauge]
        self.saturated = False  # the setpoint in force was clipped to [0, p_max]
        # The last ignored (non-finite) setpoint, None once a valid one follows.
        self.last_invalid: float | None = None
        self.ignored_count = 0
        self.bias = 0.0  # added to the reading [Pa]
        self.frozen_value: float | None = None  # the reading while frozen [Pa gauge]
        self.last_reading: float | None = None

    # --- parameters ---------------------------------------------------------------------

    time_constant = _Setting(positive=True, requirement="a finite time > 0 s")
    max_slew_rate = _Setting(positive=False, requirement="a finite rate >= 0 Pa/s (0 = off)")
    noise_stddev = _Setting(positive=False, requirement="a finite pressure >= 0 Pa")

    # --- setpoint and dynamics ----------------------------------------------------------

    def set_setpoint(self, p: float) -> SetpointResult:
        """Request gauge pressure p [Pa]. Non-finite requests are ignored (the previous
        setpoint stays); others are saturated to [0, p_max]."""
        p = float(p)
        if not math.isfinite(p):
            self.last_invalid = p
            self.ignored_count += 1
            return SetpointResult(False, self.saturated, self.target)
        self.last_invalid = None
        self.requested = p
        self.target = min(max(p, 0.0), self.p_max)
        self.saturated = self.target != p
        return SetpointResult(True, self.saturated, self.target)

    def step(self, dt: float) -> float:
        """Advance the state by dt [s] and return it [Pa gauge].

        Exact discretisation of the lag tau x' = target - x over dt, then the slew clamp
        |dx| <= max_slew_rate dt, then the physical range. dt <= 0 changes nothing.
        """
        if not dt > 0:  # also catches NaN
            return self.state
        # (1 - e^(-dt/tau)) (target - x)
        dx = -math.expm1(-dt / self._time_constant) * (self.target - self.state)
        if self._max_slew_rate > 0:
            limit = self._max_slew_rate * dt
            dx = min(max(dx, -limit), limit)
        self.state = min(max(self.state + dx, 0.0), self.p_max)
        return self.state

    # --- sensor ---------------------------------------------------------------------------

    def read(self) -> float:
        """The sensor reading [Pa gauge]: state + noise + bias, or the frozen value."""
        if self.frozen_value is not None:
            value = self.frozen_value
        else:
            noise = float(self.rng.normal(0.0, self._noise_stddev)) if self._noise_stddev > 0 else 0.0
            value = self.state + noise + self.bias
        self.last_reading = value
        return value

    @property
    def frozen(self) -> bool:
        return self.frozen_value is not None

    def freeze(self, on: bool = True) -> None:
        """Freeze the reading at its last value (the state plus bias if it never read);
        unfreezing resumes live readings. Freezing twice keeps the first value."""
        if not on:
            self.frozen_value = None
        elif self.frozen_value is None:
            self.frozen_value = self.last_reading if self.last_reading is not None else self.state + self.bias
