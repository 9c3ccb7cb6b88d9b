"""Inverse model: desired twist -> gauge pressures inside the limits.

The forward model is linear in the free lengths, xi = (A^+ D) l, and each length is confined
to the interval the pressure range reaches, so the best pressures solve a bounded linear
least-squares problem in l (scipy's BVLS), followed by the contraction inverse p = q(l).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import lsq_linear

if TYPE_CHECKING:
    from .model import ArmModel

__all__ = ["PressureSolution", "solve_pressures"]


@dataclass(frozen=True)
class PressureSolution:
    """pressures: gauge [Pa], always inside the arm's limits; lengths: free lengths [m];
    twist: the equilibrium twist at those pressures; residual: weighted 2-norm of
    (twist - desired); feasible: residual <= tolerance."""

    pressures: np.ndarray
    lengths: np.ndarray
    twist: np.ndarray
    residual: float
    feasible: bool
    message: str


def _weights(weights) -> np.ndarray:
    if weights is None:
        return np.ones(6)
    w = np.asarray(weights, dtype=float).reshape(-1)
    if w.size == 0:
        return np.ones(6)
    if w.size != 6:
        raise ValueError(f"weights must have 6 entries [vx vy vz wx wy wz], got {w.size}")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError(f"weights must be finite and >= 0, got {w.tolist()}")
    if not np.any(w > 0):
        raise ValueError("at least one weight must be > 0")
    return w


def _limits(arm: "ArmModel", limits) -> tuple[float, float]:
    full = arm.pressure_limits
    if limits is None:
        return full
    p_min, p_max = (float(x) for x in limits)
    if not (np.isfinite(p_min) and np.isfinite(p_max)) or p_min >= p_max or p_min < full[0] or p_max > full[1]:
        raise ValueError(f"limits must satisfy {full[0]:.6g} <= p_min < p_max <= {full[1]:.6g} Pa, got {limits}")
    return p_min, p_max


def solve_pressures(
    arm: "ArmModel", xi_desired, weights=None, tolerance: float = 1e-6, limits: tuple[float, float] | None = None
) -> PressureSolution:
    """Bounded least squares min ||W (A^+ D l - xi_desired)|| over reachable lengths.

    ``limits`` (p_min, p_max) [Pa] narrows the muscle's pressure range (default: all of it).
    Raises ValueError for a non-finite or mis-shaped request (nothing is solved then).
    """
    xi_d = np.asarray(xi_desired, dtype=float)
    if xi_d.shape != (6,):
        raise ValueError(f"desired twist must have shape (6,), got {xi_d.shape}")
    if not np.all(np.isfinite(xi_d)):
        raise ValueError(f"desired twist must be finite, got {xi_d.tolist()}")
    w = _weights(weights)
    p_min, p_max = _limits(arm, limits)
    ends = arm.contraction.length(np.array([p_min, p_max]))
    lo, hi = float(ends.min()), float(ends.max())
    M = arm.twist_map
    bounds = (np.full(arm.n_actuators, lo), np.full(arm.n_actuators, hi))
    with np.errstate(over="ignore", invalid="ignore"):  # absurd requests (1e300) overflow the cost only
        res = lsq_linear(w[:, None] * M, w * xi_d, bounds=bounds, method="bvls", tol=1e-14)
    lengths = np.clip(np.nan_to_num(res.x, nan=hi), lo, hi)
    # The clip guards the guarantee against rounding in q(l); q already maps into the range.
    pressures = np.clip(arm.contraction.pressure(lengths), p_min, p_max)
    lengths = arm.free_lengths(pressures)
    twist = arm.twist_from_lengths(lengths)
    with np.errstate(over="ignore"):
        residual = float(np.linalg.norm(w * (twist - xi_d)))
    feasible = bool(residual <= tolerance)
    at_limit = [n for n, p in zip(arm.actuator_names, pressures) if p <= p_min or p >= p_max]
    if feasible:
        message = "desired twist reached"
    else:
        message = f"desired twist not reachable: closest reachable twist has residual {residual:.3g}"
        if at_limit:
            message += f" (at pressure limit: {', '.join(at_limit)})"
    return PressureSolution(pressures, lengths, twist, residual, feasible, message)
