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
        self.last_invalid: float | None = (
            None  # last ignored (non-finite) setpoint, None once a valid one follows
        )
        self.ignored_count = 0
        self.bias = 0.0  # added to the reading [Pa]
        self.frozen_value: float | None = None  # the reading while frozen [Pa gauge]
        self.last_reading: float | None = None

    # --- parameters ---------------------------------------------------------------------

    @property
    def time_constant(self) -> float:
        return self._tau

    @time_constant.setter
    def time_constant(self, tau: float):
        if not (math.isfinite(tau) and tau > 0):
            raise ValueError(f"time_constant must be a finite time > 0 s, got {tau!r}")
        self._tau = float(tau)

    @property
    def max_slew_rate(self) -> float:
        return self._slew

    @max_slew_rate.setter
    def max_slew_rate(self, rate: float):
        if not (math.isfinite(rate) and rate >= 0):
            raise ValueError(f"max_slew_rate must be a finite rate >= 0 Pa/s (0 = off), got {rate!r}")
        self._slew = float(rate)

    @property
    def noise_stddev(self) -> float:
        return self._noise

    @noise_stddev.setter
    def noise_stddev(self, sigma: float):
        if not (math.isfinite(sigma) and sigma >= 0):
            raise ValueError(f"noise_stddev must be a finite pressure >= 0 Pa, got {sigma!r}")
        self._noise = float(sigma)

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
        dx = -math.expm1(-dt / self._tau) * (self.target - self.state)  # (1 - e^(-dt/tau)) (target - x)
        if self._slew > 0:
            limit = self._slew * dt
            dx = min(max(dx, -limit), limit)
        self.state = min(max(self.state + dx, 0.0), self.p_max)
        return self.state

    # --- sensor ---------------------------------------------------------------------------

    def read(self) -> float:
        """The sensor reading [Pa gauge]: state + noise + bias, or the frozen value."""
        if self.frozen_value is not None:
            value = self.frozen_value
        else:
            noise = float(self.rng.normal(0.0, self._noise)) if self._noise > 0 else 0.0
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
