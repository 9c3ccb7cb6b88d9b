"""Free-contraction model of a pneumatic artificial muscle: gauge pressure [Pa] -> length [m].

The paper ("System Characterization") fits a fifth-order polynomial to measured free
lengths. Polynomials are stored in a scaled variable x = p / pressure_scale so that the
coefficients are plain metres and well conditioned.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

from ..arrays import real_array
from ..errors import NotMonotonicError

__all__ = ["ContractionModel", "fit_contraction", "NotMonotonicError"]

# Inputs of q(l) up to this many values are inverted one by one in Python floats: for the few
# lengths of one configuration that is several times faster than the vectorised iteration,
# and it performs the same IEEE operations, so both give identical results.
_SCALAR_INVERSE_MAX = 16
_NEWTON_ITERATIONS = 30


def _horner(coef_high_first, x):
    """Polynomial value by Horner's rule for a float or an array x, highest coefficient first.

    The same operations in the same order as numpy.polynomial.polynomial.polyval, so floats
    and arrays give bit-identical values.
    """
    y = x * 0.0 + coef_high_first[0]
    for c in coef_high_first[1:]:
        y = y * x + c
    return y


@dataclass(frozen=True)
class ContractionModel:
    """l(p) = sum_k coefficients[k] * (p / pressure_scale)**k, valid for p in pressure_range.

    coefficients: metres, lowest order first. pressure_scale, pressure_range: gauge Pa.
    """

    coefficients: tuple[float, ...]
    pressure_range: tuple[float, float]
    pressure_scale: float = 1.0
    source: str = ""
    _length_coefs: tuple = field(init=False, repr=False, compare=False)
    _slope_coefs: tuple = field(init=False, repr=False, compare=False)
    _length_range: tuple = field(init=False, repr=False, compare=False)
    _table: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        coeffs = tuple(float(c) for c in self.coefficients)
        p_min, p_max = (float(x) for x in self.pressure_range)
        object.__setattr__(self, "coefficients", coeffs)
        object.__setattr__(self, "pressure_range", (p_min, p_max))
        object.__setattr__(self, "pressure_scale", float(self.pressure_scale))
        if not coeffs or not all(np.isfinite(coeffs)):
            raise ValueError("coefficients must be a non-empty list of finite numbers")
        if not (np.isfinite(p_min) and np.isfinite(p_max) and p_max > p_min):
            raise ValueError(
                f"pressure_range must be [p_min, p_max] with p_max > p_min, got {self.pressure_range}"
            )
        if not (np.isfinite(self.pressure_scale) and self.pressure_scale > 0):
            raise ValueError(f"pressure_scale must be > 0, got {self.pressure_scale}")
        _set_polynomials(self)
        self._check_monotonic()
        # Lookup table for the inverse, sorted by length: an initial guess close enough that
        # Newton's method has converged after its second step.
        p_grid = np.linspace(p_min, p_max, 4097)
        l_grid = self.length(p_grid)
        order = np.argsort(l_grid)
        l_sorted, p_sorted = l_grid[order], p_grid[order]
        object.__setattr__(self, "_table", (l_sorted, p_sorted, l_sorted.tolist(), p_sorted.tolist()))

    @property
    def _poly(self) -> np.polynomial.Polynomial:
        return np.polynomial.Polynomial(self.coefficients)

    @property
    def decreasing(self) -> bool:
        """True for muscles that contract when inflated (the paper's)."""
        return self.length(self.pressure_range[1]) < self.length(self.pressure_range[0])

    @property
    def length_range(self) -> tuple[float, float]:
        """(shortest, longest) reachable free length [m] on the pressure range."""
        return self._length_range

    def _check_monotonic(self):
        p_min, p_max = self.pressure_range
        x_min, x_max = p_min / self.pressure_scale, p_max / self.pressure_scale
        d = self._poly.deriv()
        if d.degree() < 0 or np.all(np.asarray(d.coef) == 0):
            raise NotMonotonicError("contraction polynomial is constant: length does not depend on pressure")
        # l is invertible on the range iff l'(x) does not change sign strictly inside it;
        # sample l' densely and just either side of each real root of l'.
        roots = d.roots()
        real = roots[np.abs(roots.imag) <= 1e-9 * np.maximum(1.0, np.abs(roots.real))].real
        inside = real[(real > x_min) & (real < x_max)]
        h = 1e-7 * (x_max - x_min)
        grid = np.concatenate([np.linspace(x_min, x_max, 2001), inside - h, inside + h])
        slopes = d(grid[(grid >= x_min) & (grid <= x_max)])
        signs = np.sign(slopes[slopes != 0])
        if signs.size == 0 or np.any(signs != signs[0]):
            where = ", ".join(f"{r * self.pressure_scale:.6g}" for r in inside) or "?"
            raise NotMonotonicError(
                f"contraction polynomial is not monotonic on pressure_range "
                f"[{p_min:.6g}, {p_max:.6g}] Pa: dl/dp changes sign at p = {where} Pa"
            )

    def length(self, p) -> np.ndarray:
        """Free-contraction length [m] at gauge pressure p [Pa]; any shape, no range check."""
        return _horner(self._length_coefs, real_array(p, "pressures") / self.pressure_scale)

    def length_at(self, p: float) -> float:
        """Free-contraction length [m] at one gauge pressure p [Pa] given as a Python float:
        the fast path for a single value, bit-identical to :meth:`length`."""
        return _horner(self._length_coefs, p / self.pressure_scale)

    def slope(self, p) -> np.ndarray:
        """dl/dp [m/Pa] at gauge pressure p [Pa]."""
        return (
            _horner(self._slope_coefs, real_array(p, "pressures") / self.pressure_scale) / self.pressure_scale
        )

    def pressure(self, length) -> np.ndarray:
        """Inverse q(l): gauge pressure [Pa] whose free length is ``length`` [m].

        Lengths outside ``length_range`` raise ValueError. Solved by Newton's method from a
        table lookup, bracketed by the table cell, to machine precision.
        """
        if self._table is None:  # an unconstrained fit (fit_contraction(monotonic=False))
            raise NotMonotonicError(
                "this contraction model was fitted with monotonic=False and is not checked "
                "to be monotonic: it has no inverse q(l); fit it with monotonic=True"
            )
        length = real_array(length, "lengths")
        if length.size <= _SCALAR_INVERSE_MAX:
            values = [self._pressure_at(x) for x in length.ravel().tolist()]
            out = np.array(values).reshape(length.shape)
            return out[()] if out.ndim == 0 else out
        if not np.all(np.isfinite(length)):
            raise ValueError("lengths must be finite")
        lo, hi = self.length_range
        tol = self._length_tolerance()
        if np.any(length < lo - tol) or np.any(length > hi + tol):
            raise ValueError(f"length outside the reachable range [{lo:.9g}, {hi:.9g}] m")
        length = np.clip(length, lo, hi)
        l_sorted, p_sorted, _, _ = self._table
        idx = np.clip(np.searchsorted(l_sorted, length), 1, len(l_sorted) - 1)
        pa, pb = p_sorted[idx - 1], p_sorted[idx]
        lo_p, hi_p = np.minimum(pa, pb), np.maximum(pa, pb)
        la, lb = l_sorted[idx - 1], l_sorted[idx]
        frac = np.where(lb != la, (length - la) / np.where(lb != la, lb - la, 1.0), 0.0)
        p = pa + frac * (pb - pa)
        # Each value stops at its own first converged step, exactly as in _pressure_at.
        done = np.zeros(p.shape, dtype=bool)
        for _ in range(_NEWTON_ITERATIONS):
            f = self.length(p) - length
            s = self.slope(p)
            step = np.where(s != 0, f / np.where(s != 0, s, 1.0), 0.0)
            p_new = np.clip(p - step, lo_p, hi_p)
            converged = np.abs(p_new - p) <= 1e-13 * self.pressure_scale
            p = np.where(done, p, p_new)
            done |= converged
            if done.all():
                break
        return p

    def _length_tolerance(self) -> float:
        """Rounding slack [m] accepted outside length_range by the inverse."""
        lo, hi = self.length_range
        return 1e-12 * max(abs(lo), abs(hi), 1.0)

    def _pressure_at(self, length: float) -> float:
        """q(l) of one Python float: the vectorised iteration of :meth:`pressure`, value by value."""
        if not math.isfinite(length):
            raise ValueError("lengths must be finite")
        lo, hi = self.length_range
        tol = self._length_tolerance()
        if length < lo - tol or length > hi + tol:
            raise ValueError(f"length outside the reachable range [{lo:.9g}, {hi:.9g}] m")
        length = min(max(length, lo), hi)
        _, _, l_sorted, p_sorted = self._table
        idx = min(max(bisect_left(l_sorted, length), 1), len(l_sorted) - 1)
        pa, pb = p_sorted[idx - 1], p_sorted[idx]
        lo_p, hi_p = min(pa, pb), max(pa, pb)
        la, lb = l_sorted[idx - 1], l_sorted[idx]
        frac = (length - la) / (lb - la) if lb != la else 0.0
        p = pa + frac * (pb - pa)
        scale = self.pressure_scale
        for _ in range(_NEWTON_ITERATIONS):
            f = _horner(self._length_coefs, p / scale) - length
            s = _horner(self._slope_coefs, p / scale) / scale
            step = f / s if s != 0 else 0.0
            p_new = min(max(p - step, lo_p), hi_p)
            converged = abs(p_new - p) <= 1e-13 * scale
            p = p_new
            if converged:
                break
        return p

    def to_dict(self) -> dict:
        """The ``contraction`` mapping of muscle.yaml."""
        return {
            "model": "polynomial",
            "pressure_scale": self.pressure_scale,
            "coefficients": list(self.coefficients),
            "pressure_range": list(self.pressure_range),
            "source": self.source,
        }


def fit_contraction(
    pressures,
    lengths,
    order: int = 5,
    pressure_range: tuple[float, float] | None = None,
    pressure_scale: float | None = None,
    monotonic: bool = True,
    source: str = "",
) -> ContractionModel:
    """Least-squares polynomial fit of free lengths [m] over gauge pressures [Pa].

    With ``monotonic=True`` the fit is constrained so that dl/dp keeps the sign of the data's
    overall trend on ``pressure_range`` (default: the data's range), with a margin of 1 % of the
    mean slope; the unconstrained solution is returned unchanged when it already satisfies it.
    """
    p = np.asarray(pressures, dtype=float).ravel()
    l = np.asarray(lengths, dtype=float).ravel()
    if p.shape != l.shape or p.size < order + 1:
        raise ValueError(f"need at least {order + 1} (pressure, length) pairs for order {order}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(l))):
        raise ValueError("samples must be finite")
    if pressure_range is None:
        pressure_range = (float(p.min()), float(p.max()))
    scale = float(pressure_scale) if pressure_scale else float(max(abs(pressure_range[1]), abs(p.max())))
    x = p / scale
    V = np.vander(x, order + 1, increasing=True)
    coef, *_ = np.linalg.lstsq(V, l, rcond=None)

    def build(c):
        return ContractionModel(tuple(c), pressure_range, scale, source)

    if not monotonic:
        return _unchecked(tuple(coef), pressure_range, scale, source)
    try:
        return build(coef)
    except NotMonotonicError:
        pass
    # Constrained least squares: trend * l'(x_j) >= margin on a grid over the range.
    trend = np.sign(np.polyfit(x, l, 1)[0]) or -1.0
    xg = np.linspace(pressure_range[0] / scale, pressure_range[1] / scale, 401)
    k = np.arange(order + 1)
    dV = np.where(k > 0, k * xg[:, None] ** np.maximum(k - 1, 0), 0.0)  # d/dx of x^k
    mean_slope = abs(np.polyfit(x, l, 1)[0])
    margin = 0.01 * mean_slope
    res = optimize.minimize(
        lambda c: 0.5 * np.sum((V @ c - l) ** 2),
        coef,
        jac=lambda c: V.T @ (V @ c - l),
        constraints=[
            {"type": "ineq", "fun": lambda c: trend * (dV @ c) - margin, "jac": lambda c: trend * dV}
        ],
        method="SLSQP",
        options={"ftol": 1e-15, "maxiter": 1000},
    )
    # SLSQP's mode 8 ("positive directional derivative") means it hit rounding limits at the
    # optimum; the result is usable whenever it satisfies the constraints.
    feasible = np.all(trend * (dV @ res.x) >= 0.999 * margin)
    if not (res.success or (res.status == 8 and feasible)):
        raise RuntimeError(f"monotonic contraction fit did not converge: {res.message}")
    return build(res.x)


def _set_polynomials(model: ContractionModel) -> None:
    """Derived coefficients of l and dl/dx for Horner's rule, and the reachable length range."""
    coeffs = model.coefficients
    slope = np.polynomial.polynomial.polyder(np.array(coeffs))  # the coefficients Polynomial.deriv uses
    object.__setattr__(model, "_length_coefs", coeffs[::-1])
    object.__setattr__(model, "_slope_coefs", tuple(float(c) for c in slope[::-1]))
    ends = model.length(np.array(model.pressure_range))
    object.__setattr__(model, "_length_range", (float(ends.min()), float(ends.max())))


def _unchecked(coefficients, pressure_range, scale, source) -> ContractionModel:
    """A ContractionModel that skips the monotonicity check (for reporting an unconstrained fit)."""
    obj = object.__new__(ContractionModel)
    object.__setattr__(obj, "coefficients", tuple(float(c) for c in coefficients))
    object.__setattr__(obj, "pressure_range", tuple(float(x) for x in pressure_range))
    object.__setattr__(obj, "pressure_scale", float(scale))
    object.__setattr__(obj, "source", source)
    object.__setattr__(obj, "_table", None)
    _set_polynomials(obj)
    return obj
