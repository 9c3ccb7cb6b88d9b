"""Pressure setpoints that move towards a commanded target inside limits (pure Python, no rclpy).

The policy behind inverse_node's setpoints: a target (gauge Pa, one per actuator) is held;
each tick moves the current setpoints towards it by at most max_slew_rate * dt, and never
out of [pressure_min, pressure_max]. Setpoints start from pressure_min (vented muscles).

Why no setpoint ever leaves the limits: the limits are finite with pressure_min <
pressure_max (checked before they are stored); target and current are only ever assigned
through ``_clip`` into the limits in force; a limit change clips both at once; and everything
refused (NaN or infinite target, NaN dt, bad limits) raises before any state changes, so no
NaN (which a clip would let through) can get in.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["SetpointRamp", "check_limits"]


def check_limits(pressure_min: float, pressure_max: float) -> tuple[float, float]:
    """(pressure_min, pressure_max) [Pa gauge] as floats; ValueError unless both are finite
    and pressure_min < pressure_max."""
    p_min, p_max = float(pressure_min), float(pressure_max)
    if not (math.isfinite(p_min) and math.isfinite(p_max)):
        raise ValueError(f"pressure limits must be finite, got [{p_min}, {p_max}] Pa")
    if not p_min < p_max:
        raise ValueError(f"pressure_min ({p_min:.0f} Pa) must be below pressure_max ({p_max:.0f} Pa)")
    return p_min, p_max


class SetpointRamp:
    """Setpoints of n actuators [Pa gauge] slewing towards a held target inside limits.

    n: number of actuators.
    limits: (pressure_min, pressure_max) [Pa gauge], see ``check_limits``.
    max_slew_rate: fastest setpoint change [Pa/s], finite >= 0; 0 = jump to the target.

    ``target`` and ``current`` are None until the first ``set_target``.
    """

    def __init__(self, n: int, limits: tuple[float, float], max_slew_rate: float = 0.0):
        if not n >= 1:
            raise ValueError(f"needs at least one actuator, got n={n!r}")
        self._n = int(n)
        self._limits = check_limits(*limits)
        self.max_slew_rate = max_slew_rate
        self._target: np.ndarray | None = None  # the commanded pressures, clipped [Pa gauge]
        self._current: np.ndarray | None = None  # the setpoints in force [Pa gauge]

    # --- limits and slew rate -----------------------------------------------------------

    @property
    def limits(self) -> tuple[float, float]:
        """(pressure_min, pressure_max) [Pa gauge]."""
        return self._limits

    @limits.setter
    def limits(self, limits: tuple[float, float]) -> None:
        """New limits; the target and the current setpoints are clipped into them at once
        (safety before the slew limit: this step may exceed max_slew_rate * dt)."""
        self._limits = check_limits(*limits)
        if self._target is not None:
            self._target = self._clip(self._target)
            self._current = self._clip(self._current)

    @property
    def max_slew_rate(self) -> float:
        """Fastest setpoint change [Pa/s]; 0 = jump to the target."""
        return self._slew

    @max_slew_rate.setter
    def max_slew_rate(self, rate: float) -> None:
        rate = float(rate)
        if not (math.isfinite(rate) and rate >= 0):
            raise ValueError(f"max_slew_rate must be a finite rate >= 0 Pa/s (0 = jump), got {rate!r}")
        self._slew = rate

    # --- target and setpoints -----------------------------------------------------------

    @property
    def target(self) -> np.ndarray | None:
        """The held target [Pa gauge] (n,), inside the limits; None before the first one."""
        return None if self._target is None else self._target.copy()

    @property
    def current(self) -> np.ndarray | None:
        """The setpoints in force [Pa gauge] (n,), inside the limits; None before the first target."""
        return None if self._current is None else self._current.copy()

    def set_target(self, pressures) -> np.ndarray:
        """Hold ``pressures`` [Pa gauge] (n,), clipped into the limits, and return the clipped
        target. ValueError for a wrong shape or a non-finite entry (nothing changes then).
        The first target starts the setpoints at pressure_min (vented muscles)."""
        p = np.asarray(pressures, dtype=float)
        if p.shape != (self._n,):
            raise ValueError(f"target must have shape ({self._n},), got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError(f"target must be finite, got {p.tolist()} Pa")
        self._target = self._clip(p)
        if self._current is None:
            self._current = self._clip(np.full(self._n, self._limits[0]))
        return self._target.copy()

    def step(self, dt: float) -> np.ndarray | None:
        """Advance the setpoints by dt [s] towards the target, each by at most
        max_slew_rate * dt (all the way if max_slew_rate is 0), and return them [Pa gauge]
        (n,); None before the first target. ValueError unless dt is finite and >= 0
        (nothing changes then)."""
        dt = float(dt)
        if not (math.isfinite(dt) and dt >= 0):
            raise ValueError(f"dt must be a finite time >= 0 s, got {dt!r}")
        if self._target is None:
            return None
        if self._slew > 0:
            limit = self._slew * dt  # may be inf for absurd dt: then the target is reached
            # current + (target - current) can round one ulp past a target at a limit: clip.
            self._current = self._clip(self._current + np.clip(self._target - self._current, -limit, limit))
        else:
            self._current = self._clip(self._target)
        return self._current.copy()

    def _clip(self, p: np.ndarray) -> np.ndarray:
        return np.clip(p, *self._limits)
