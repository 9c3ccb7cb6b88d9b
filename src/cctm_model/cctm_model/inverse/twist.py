"""Inverse model: desired twist -> gauge pressures inside the limits.

The forward model is linear in the free lengths, xi = (A^+ D) l, and each length is confined
to the interval the pressure range reaches, so the best pressures solve a bounded linear
least-squares problem in l (:func:`bounded_lstsq`), followed by the contraction inverse
p = q(l).

Under loads (gravity on the arm's mass, a tip wrench) the tip is no longer exp(xi(l)), so
:func:`solve_pressures_loaded` matches the twist through the loaded tip, log g_loaded(1; l),
to the desired one: Gauss-Newton in the lengths, each step the same bounded linear problem
with the loaded tip's Jacobian (central differences, warm-started solves) in place of A^+ D,
started from the unloaded answer.

(Over 400 lines: the unloaded inverse, the bounded least squares it rests on, and the loaded
inverse built on both.)
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from typing import Protocol

import numpy as np
from scipy.optimize import lsq_linear

from ..arrays import real_array
from ..errors import SolverError
from ..kinematics.muscle import ContractionModel
from ..lie.se3 import se3_log_near, se3_right_jacobian
from ..statics.loaded import _vector as _load_vector  # the same checks as solve_loaded
from ..statics.loaded import tip_length_jacobian


class _Arm(Protocol):
    """What the solver uses of an ArmModel (the model calls the solver, not the reverse)."""

    pressure_limits: tuple[float, float]
    contraction: ContractionModel
    twist_map: np.ndarray  # (6, n) A^+ D
    actuator_names: list[str]

    def free_lengths(self, p) -> np.ndarray: ...

    def twist_from_lengths(self, lengths) -> np.ndarray: ...

    def solve_loaded(
        self,
        pressures=None,
        *,
        lengths=None,
        gravity=...,
        tip_wrench=None,
        num: int = 50,
        initial_wrench=None,
    ): ...


__all__ = [
    "PressureSolution",
    "bounded_lstsq",
    "check_weights",
    "normalized_weights",
    "solve_pressures",
    "solve_pressures_loaded",
]

# Up to this many variables the bounded problem is solved by enumerating its 3^n active sets
# (729 candidates and 64 pseudo-inverses at n = 6); beyond, scipy's BVLS is faster.
_MAX_ENUMERATED = 6

_UNIT_WEIGHTS = np.ones(6)
_UNIT_WEIGHTS.setflags(write=False)


@dataclass(frozen=True)
class PressureSolution:
    """pressures: gauge [Pa], always inside the arm's limits; lengths: free lengths [m];
    twist: the equilibrium twist at those pressures; residual: 2-norm of W (twist - desired)
    with the weights W scaled so that the largest is 1, in the twist's units (m and rad per
    unit s), so it does not depend on a common scale of the weights; feasible: residual <=
    tolerance; base_wrench (6,) [N, N m]: with loads, the base wrench of the equilibrium whose
    tip gave the twist (a heavily loaded arm can have several at one set of pressures, e.g.
    buckled either way: a solve warm-started from it is that one), None unloaded."""

    pressures: np.ndarray
    lengths: np.ndarray
    twist: np.ndarray
    residual: float
    feasible: bool
    message: str
    base_wrench: np.ndarray | None = None


def check_weights(weights) -> np.ndarray:
    """The fit weights of [vx vy vz wx wy wz] as a float array (6,) (dimensionless), as given.

    ValueError unless there are exactly 6, each finite and >= 0, and at least one > 0
    (inverse_node checks its default_weights parameter with this too). Only their ratios
    matter: the solver scales them so that the largest is 1 (:func:`normalized_weights`).
    """
    w = real_array(weights, "weights").reshape(-1)
    if w.size != 6:
        raise ValueError(f"weights must have 6 entries [vx vy vz wx wy wz], got {w.size}")
    values = w.tolist()
    if not all(0.0 <= x < math.inf for x in values):  # also refuses NaN
        raise ValueError(f"weights must be finite and >= 0, got {values}")
    if not any(x > 0.0 for x in values):
        raise ValueError("at least one weight must be > 0")
    return w


def normalized_weights(weights) -> np.ndarray:
    """A request's weights, checked (:func:`check_weights`) and divided by the largest, so
    that the solution, its residual and its feasibility are the same for weights w and c w
    (c > 0): 1e-200 or 1e200 times the unit weights are the unit weights. None or empty
    means all ones."""
    if weights is None or (
        not isinstance(weights, Mapping) and hasattr(weights, "__len__") and len(weights) == 0
    ):
        return _UNIT_WEIGHTS
    w = check_weights(weights)
    return w / w.max()


def _limits(arm: _Arm, limits) -> tuple[float, float]:
    full = arm.pressure_limits
    if limits is None:
        return full
    p_min, p_max = (float(x) for x in limits)
    if (
        not (np.isfinite(p_min) and np.isfinite(p_max))
        or p_min >= p_max
        or p_min < full[0]
        or p_max > full[1]
    ):
        raise ValueError(
            f"limits must satisfy {full[0]:.6g} <= p_min < p_max <= {full[1]:.6g} Pa, got {limits}"
        )
    return p_min, p_max


def solve_pressures(
    arm: _Arm, xi_desired, weights=None, tolerance: float = 1e-6, limits: tuple[float, float] | None = None
) -> PressureSolution:
    """Bounded least squares min ||W (A^+ D l - xi_desired)|| over reachable lengths.

    ``limits`` (p_min, p_max) [Pa] narrows the muscle's pressure range (default: all of it).
    Raises ValueError for a non-finite or mis-shaped request (nothing is solved then).
    """
    xi_d = _desired(xi_desired)
    w = normalized_weights(weights)
    p_min, p_max = _limits(arm, limits)
    lo, hi = _length_interval(arm, p_min, p_max)
    lengths = bounded_lstsq(w[:, None] * arm.twist_map, w * xi_d, lo, hi)
    pressures = _pressures(arm, lengths, p_min, p_max)
    lengths = arm.free_lengths(pressures)
    twist = arm.twist_from_lengths(lengths)
    return _solution(arm, xi_d, w, tolerance, (p_min, p_max), pressures, lengths, twist, "")


def solve_pressures_loaded(
    arm: _Arm,
    xi_desired,
    *,
    gravity=(0.0, 0.0, 0.0),
    tip_wrench=None,
    weights=None,
    tolerance: float = 1e-6,
    limits: tuple[float, float] | None = None,
    num: int = 50,
    max_iterations: int = 20,
) -> PressureSolution:
    """Pressures inside the limits whose LOADED tip best matches the tip of xi_desired.

    Minimises ||W (log g_loaded(1) - xi_desired)||, g_loaded the arm's static equilibrium
    (:func:`cctm_model.statics.loaded.solve_loaded` with ``gravity`` (3,) [m/s^2] in the base frame
    on the arm's mass and tip mass, ``tip_wrench`` (6,) [N, N m] in the tip frame, ``num``
    nodes). The solution's ``twist`` is that loaded tip twist (the constant twist through the
    loaded tip, as model_node publishes it; of the logs of the tip, the one nearest to
    xi_desired). With no load this is :func:`solve_pressures`.
    ValueError for a bad request or load (checked as solve_loaded checks it, before anything
    is solved), for loads the arm cannot resist (an unconstrained direction), or when the
    loaded equilibrium cannot be solved at the unloaded answer.
    """
    xi_d = _desired(xi_desired)
    w = normalized_weights(weights)
    p_min, p_max = _limits(arm, limits)
    loaded = _loads_the_arm(gravity, tip_wrench)
    unloaded = solve_pressures(arm, xi_d, weights=w, tolerance=tolerance, limits=(p_min, p_max))
    if not loaded:
        return unloaded
    tip = _LoadedTip(arm, xi_d, w, gravity, tip_wrench, num)
    lo, hi = _length_interval(arm, p_min, p_max)
    lengths, wrench, iterations = _gauss_newton(tip, unloaded.lengths, lo, hi, tolerance, max_iterations)
    pressures = _pressures(arm, lengths, p_min, p_max)
    lengths = arm.free_lengths(pressures)
    sol = tip.solve(lengths, wrench)
    if not sol.converged:  # the clip moved the lengths by rounding only: this should not happen
        raise ValueError(f"the loaded equilibrium at the solved pressures did not converge: {sol.message}")
    found = _solution(
        arm,
        xi_d,
        w,
        tolerance,
        (p_min, p_max),
        pressures,
        lengths,
        se3_log_near(sol.tip_pose, xi_d),
        f" (loaded model, {iterations} Gauss-Newton iterations)",
    )
    return dataclasses.replace(found, base_wrench=sol.wrenches[0].copy())


class _LoadedTip:
    """The loaded tip twist as a function of the free lengths [m] (solve_loaded under the
    request's loads, warm-started from a base wrench), its weighted cost against xi_d and its
    Jacobian in the lengths."""

    def __init__(self, arm: _Arm, xi_d, w, gravity, tip_wrench, num: int):
        self.arm, self.xi_d, self.w = arm, xi_d, w
        self.gravity, self.tip_wrench, self.num = gravity, tip_wrench, num
        self._solved = {}  # base wrench bytes -> the solution it came from (a warm start's Jacobian)

    def solve(self, lengths, wrench):
        # A warm-started trial that fails costs infinity and is shortened (cheaper than load
        # stepping, and the shorter step is nearer the start); a cold solve may step the load.
        # Warm from the solution the wrench came from: its Jacobian too (no exact one to form).
        known = None if wrench is None else self._solved.get(np.asarray(wrench, dtype=float).tobytes())
        sol = self.arm.solve_loaded(
            lengths=lengths,
            gravity=self.gravity,
            tip_wrench=self.tip_wrench,
            num=self.num,
            initial_wrench=None if known is not None else wrench,
            initial=known,
            **({} if wrench is None else {"max_load_steps": 0}),
        )
        if sol.converged:
            if len(self._solved) > 64:
                self._solved.clear()
            self._solved[sol.wrenches[0].tobytes()] = sol
        return sol

    def twist(self, lengths, wrench):
        """(tip twist (6,) nearest xi_d, base wrench (6,)), or (None, None) without convergence."""
        sol = self.solve(lengths, wrench)
        if not sol.converged:
            return None, None
        return se3_log_near(sol.tip_pose, self.xi_d), sol.wrenches[0]

    def cost(self, twist) -> float:
        return math.inf if twist is None else float(np.sum((self.w * (twist - self.xi_d)) ** 2))

    def jacobian(self, lengths, wrench, delta: float) -> np.ndarray:
        """(6, n) the tip twist's Jacobian in the lengths: the loaded solver's exact derivative
        of the tip pose (statics.loaded.tip_length_jacobian: one shot, the base wrench moving
        with the lengths) mapped to the twist by the inverse right Jacobian of exp at the tip's
        twist. (``delta`` [m] is not used: central differences of that step were used before,
        6 solves per iteration.) SolverError when the equilibrium here does not converge."""
        sol = self.solve(lengths, wrench)
        if not sol.converged:
            raise SolverError(
                "the loaded equilibrium does not converge near the current pressures (load too large?)"
            )
        eta = tip_length_jacobian(
            self.arm, sol, lengths, gravity=self.gravity, tip_wrench=self.tip_wrench
        )  # body-frame tip change per length
        xi = se3_log_near(sol.tip_pose, self.xi_d)
        return np.linalg.solve(se3_right_jacobian(xi), eta)


def _gauss_newton(tip: _LoadedTip, lengths, lo, hi, tolerance: float, max_iterations: int):
    """Bounded Gauss-Newton on the linearised loaded tip from the unloaded answer's
    ``lengths``, each step halved (down to 1/16) until it lowers the cost: the final lengths,
    base wrench and the number of iterations. It stops at a zero cost, when a step no longer
    moves the lengths (below 1e-9 of their size) or lowers the cost by 1e-11 of it or less
    (each loaded solve is exact to a 1e-10 relative residual: the cost's last digits are their
    noise, in which the line search would only halve, a solve per halving; 1e-14 before).
    SolverError when the loaded equilibrium does not converge at the start or near an iterate."""
    w, xi_d = tip.w, tip.xi_d
    size = max(abs(hi), abs(lo))  # [m]
    delta = 1e-6 * size  # [m] finite-difference step of one length
    twist, wrench = tip.twist(lengths, None)
    if twist is None:
        raise SolverError(
            "the loaded equilibrium does not converge at the unloaded solution's pressures (load too large?)"
        )
    c = tip.cost(twist)
    iterations = 0
    for iterations in range(1, max_iterations + 1):
        if c <= (0.01 * tolerance) ** 2:
            break
        J = tip.jacobian(lengths, wrench, delta)
        # Gauss-Newton on the linearised tip: the same bounded problem as the unloaded one.
        target = bounded_lstsq(w[:, None] * J, w * (J @ lengths - (twist - xi_d)), lo, hi)
        if np.abs(target - lengths).max() <= 1e-9 * size:
            break
        improved = False
        for t_step in (1.0, 0.5, 0.25, 0.125, 0.0625):
            trial = lengths + t_step * (target - lengths)  # inside the box: it is convex
            trial_twist, trial_wrench = tip.twist(trial, wrench)
            c_trial = tip.cost(trial_twist)
            if c_trial < c:
                improved = True
                break
        if not improved:
            break
        gain = c - c_trial
        lengths, twist, wrench, c = trial, trial_twist, trial_wrench, c_trial
        if gain <= 1e-12 * (c + (0.01 * tolerance) ** 2):
            break
    return lengths, wrench, iterations


def _loads_the_arm(gravity, tip_wrench) -> bool:
    """Whether gravity (3,) [m/s^2] or tip_wrench (6,) [N, N m] (None: none) load the arm;
    ValueError, naming the load, for one solve_loaded would refuse (a mapping, complex or
    non-finite values, the wrong shape), zero or not."""
    g = _load_vector(gravity, 3, "gravity")
    wrench = None if tip_wrench is None else _load_vector(tip_wrench, 6, "tip_wrench")
    return bool(np.any(g)) or (wrench is not None and bool(np.any(wrench)))


def _desired(xi_desired) -> np.ndarray:
    xi_d = real_array(xi_desired, "desired twist")
    if xi_d.shape != (6,):
        raise ValueError(f"desired twist must have shape (6,), got {xi_d.shape}")
    if not all(map(math.isfinite, xi_d.tolist())):
        raise ValueError(f"desired twist must be finite, got {xi_d.tolist()}")
    return xi_d


def _length_interval(arm: _Arm, p_min: float, p_max: float) -> tuple[float, float]:
    """The free lengths [m] the pressures in [p_min, p_max] reach, as (shortest, longest)."""
    ends = (arm.contraction.length_at(p_min), arm.contraction.length_at(p_max))
    return min(ends), max(ends)


def _pressures(arm: _Arm, lengths, p_min: float, p_max: float) -> np.ndarray:
    # A length at an end of the interval is that end's limit exactly (q(l(p_min)) rounds, to
    # 76000.00000000004 Pa for p_min = 76000, and then the message would not name the muscle
    # as at its limit); the clip guards the guarantee against rounding in q(l) elsewhere.
    ends = {arm.contraction.length_at(p_min): p_min, arm.contraction.length_at(p_max): p_max}
    q = arm.contraction.pressure(lengths).tolist()
    return np.array([ends.get(l, min(max(p, p_min), p_max)) for l, p in zip(lengths.tolist(), q)])


def _solution(arm, xi_d, w, tolerance, limits, pressures, lengths, twist, how: str) -> PressureSolution:
    p_min, p_max = limits
    with np.errstate(over="ignore"):  # absurd requests (1e300) overflow the residual only
        residual = math.hypot(*(w * (twist - xi_d)).tolist())
    feasible = bool(residual <= tolerance)
    if feasible:
        message = "desired twist reached" + how
    else:
        message = f"desired twist not reachable: closest reachable twist has residual {residual:.3g}" + how
        at_limit = [n for n, p in zip(arm.actuator_names, pressures.tolist()) if p <= p_min or p >= p_max]
        if at_limit:
            message += f" (at pressure limit: {', '.join(at_limit)})"
    return PressureSolution(pressures, lengths, twist, residual, feasible, message)


def bounded_lstsq(B, r, lo: float, hi: float) -> np.ndarray:
    """x minimising ||B x - r||_2 subject to lo <= x_i <= hi for every i; B (m, n), r (m,).
    The result always lies inside the bounds.

    An unconstrained minimiser inside the box is the answer. Otherwise, for n <= 6: some
    minimiser has linearly independent free columns (moving along a null direction of the
    free columns keeps the cost until a bound is hit), so it is the least-squares solution
    of its free columns with the other variables at their bounds. The cheapest of those
    candidates over all 3^n assignments (free, at lower, at upper), each clipped into the
    box, is therefore optimal to rounding. Larger problems, and requests so large that the
    costs overflow, go to scipy's BVLS.
    """
    B = np.ascontiguousarray(B, dtype=float)
    r = np.asarray(r, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):
        if B.shape[1] <= _MAX_ENUMERATED:
            pinvs = _free_column_pinvs(B.tobytes(), B.shape)
            x = pinvs[-1] @ r  # all columns free: the unconstrained minimiser of least norm
            if all(lo <= xi <= hi for xi in x.tolist()):
                return x
            x, cost = _best_active_set(pinvs, B, r, lo, hi)
            if math.isfinite(cost):
                return x
        return _scipy_bvls(B, r, lo, hi)


def _best_active_set(pinvs, B, r, lo, hi) -> tuple[np.ndarray, float]:
    """The cheapest clipped candidate of all active sets, and its cost ||B x - r||^2."""
    free_set, lower, upper = _active_sets(B.shape[1])
    fixed = lower * lo + upper * hi  # (3^n, n); 0 for free variables
    rest = r - fixed @ B.T  # what the free columns have to fit
    x = np.clip(fixed + np.sum(pinvs[free_set] * rest[:, None, :], axis=-1), lo, hi)
    res = x @ B.T - r
    cost = np.einsum("ij,ij->i", res, res)
    best = int(np.argmin(cost))  # the first NaN, if any: then the cost is not finite
    return x[best], float(cost[best])


@lru_cache(maxsize=64)
def _free_column_pinvs(b_bytes: bytes, shape: tuple[int, int]) -> np.ndarray:
    """(2^n, n, m) pseudo-inverses of B (m, n), given by its bytes, restricted to each subset
    of its columns (bit i of the index set = column i free; the last is B's own); rows of
    the other columns are exactly zero. Memoised: a node asks with the same weights again
    and again, and the singular value decompositions are most of the cost."""
    B = np.frombuffer(b_bytes).reshape(shape)
    masks = _column_subsets(shape[1])
    pinvs = _pinv(B * masks[:, None, :]) * masks[:, :, None]
    pinvs.setflags(write=False)
    return pinvs


def _pinv(B: np.ndarray) -> np.ndarray:
    """Pseudo-inverses (..., n, m) of (..., m, n) matrices, with numpy.linalg.lstsq's rank
    cut-off: singular values below max(m, n) eps sigma_max count as zero."""
    u, sv, vt = np.linalg.svd(B, full_matrices=False)
    kept = sv > sv[..., :1] * (max(B.shape[-2:]) * np.finfo(float).eps)
    inv = np.divide(1.0, sv, out=np.zeros_like(sv), where=kept)
    return (vt.swapaxes(-1, -2) * inv[..., None, :]) @ u.swapaxes(-1, -2)


@lru_cache(maxsize=None)
def _column_subsets(n: int) -> np.ndarray:
    """(2^n, n) 0/1 masks: row k keeps column i iff bit i of k is set."""
    masks = ((np.arange(2**n)[:, None] >> np.arange(n)) & 1).astype(float)
    masks.setflags(write=False)
    return masks


@lru_cache(maxsize=None)
def _active_sets(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All 3^n assignments of n variables to free / lower bound / upper bound, all-free
    first: the index of each one's free columns in :func:`_column_subsets`, and 0/1 masks
    (3^n, n) of the variables at the lower and at the upper bound."""
    choice = np.array(list(itertools.product((0, 1, 2), repeat=n)), dtype=int).reshape(-1, n)
    free_set = ((choice == 0) << np.arange(n)).sum(axis=1)
    lower, upper = (choice == 1).astype(float), (choice == 2).astype(float)
    for arr in (free_set, lower, upper):
        arr.setflags(write=False)
    return free_set, lower, upper


def _scipy_bvls(B, r, lo: float, hi: float) -> np.ndarray:
    """scipy's bounded-variable least squares, NaN (from overflow) replaced by hi, clipped."""
    n = B.shape[1]
    x = lsq_linear(B, r, bounds=(np.full(n, lo), np.full(n, hi)), method="bvls", tol=1e-14).x
    return np.clip(np.nan_to_num(x, nan=hi), lo, hi)
