"""What every loaded solve shares, whatever the arm or scheme: the result type
(:class:`LoadedSolution`), the tolerances, load stepping (:func:`continuation`), the check of
unresisted directions and the input checks. :mod:`.loaded` (one section) and :mod:`.sections`
(several) build on it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..arrays import real_array
from ..lie.se3 import se3_exp, se3_inverse, se3_log

__all__ = ["MAX_LOAD_STEPS", "LoadedSolution", "continuation", "interpolate_poses"]

_MAX_ITERATIONS = 30
# Largest residual (tip load and step defects), relative to k_a L [N] and k_a L^2 [N m] for
# wrenches, L [m] for translations and 1 rad for rotations.
_TOLERANCE = 1e-10
_NULL_TOLERANCE = 1e-9  # wrench in an unconstrained direction, relative to the load scale


@dataclass(frozen=True)
class LoadedSolution:
    """A static equilibrium under loads, at ``num`` nodes s = linspace(0, 1, num).

    poses: (num, 4, 4) g(s) in the base frame [m]. strains: (num, 6) xi(s) per unit s [m, rad].
    wrenches: (num, 6) internal wrench W(s) [N, N m] in the body frame (wrenches[0] is what
    the base holds, wrenches[-1] the tip load). converged: the tip residual is below
    tolerance; message says why not, or how many iterations it took.

    A multi-section arm (``sections`` = S >= 2) has ``num`` nodes per section, section by
    section (S * num in all), s in [0, S] the whole-arm arc parameter (section k's nodes at
    k + linspace(0, 1, num): its base, after the link, and its tip both at an integer s).
    """

    s: np.ndarray
    poses: np.ndarray
    strains: np.ndarray
    wrenches: np.ndarray
    converged: bool
    message: str
    iterations: int
    sections: int = 1
    #: (6, 6) the tip residual's Jacobian in the base wrench at the solution (the rkmk4
    #: scheme's, in its scaled units; None otherwise): what a warm start from it reuses
    jacobian: np.ndarray | None = dataclasses.field(default=None, repr=False, compare=False)

    @property
    def tip_pose(self) -> np.ndarray:
        """(4, 4) g(1) [m] (the last section's tip)."""
        return self.poses[-1]

    @property
    def section_bases(self) -> np.ndarray:
        """(S, 4, 4) each section's base pose [m] (after its link), in the arm base frame."""
        return self.poses.reshape(self.sections, -1, 4, 4)[:, 0]

    def poses_at(self, s) -> np.ndarray:
        """Backbone poses (k, 4, 4) [m] at arc positions s (k,) in [0, 1] ([0, S] for S
        sections: an integer s is that section's base, S the tip), between the nodes by
        :func:`interpolate_poses`."""
        if self.sections == 1:
            return interpolate_poses(self.poses, s)
        s = np.asarray(s, dtype=float).reshape(-1)
        if not np.all(np.isfinite(s)) or np.any((s < 0) | (s > self.sections)):
            raise ValueError(f"arc positions must be in [0, {self.sections}], got {s.tolist()}")
        nodes = self.poses.reshape(self.sections, -1, 4, 4)
        k = np.minimum(np.floor(s).astype(int), self.sections - 1)
        out = np.empty((s.size, 4, 4))
        for j in np.unique(k):
            out[k == j] = interpolate_poses(nodes[j], s[k == j] - j)
        return out


def interpolate_poses(nodes, s) -> np.ndarray:
    """Poses (k, 4, 4) at normalised arc positions s (k,) in [0, 1] from poses ``nodes``
    (num, 4, 4) at s = linspace(0, 1, num): g_j exp(t log(g_j^-1 g_j+1)) between nodes j and
    j+1, t in [0, 1) the fraction of the interval. This is the solver's own step (g_j+1 =
    g_j exp(h xi_j+1/2), a constant strain over the step) taken part way, so it is as exact
    as the nodes; it needs less than pi of rotation between nodes (log's range)."""
    nodes = np.asarray(nodes, dtype=float)
    s = np.asarray(s, dtype=float).reshape(-1)
    if nodes.ndim != 3 or nodes.shape[1:] != (4, 4) or nodes.shape[0] < 2:
        raise ValueError(f"nodes must have shape (num >= 2, 4, 4), got {nodes.shape}")
    if not np.all(np.isfinite(s)) or np.any((s < 0) | (s > 1)):
        raise ValueError(f"arc positions must be in [0, 1], got {s.tolist()}")
    intervals = nodes.shape[0] - 1
    j = np.minimum(np.floor(s * intervals).astype(int), intervals - 1)
    t = s * intervals - j
    step = se3_log(se3_inverse(nodes[j]) @ nodes[j + 1])  # (k, 6)
    return nodes[j] @ se3_exp(t[:, None] * step)


#: Solves the load stepping may spend after a failed first solve (solve_loaded's default).
MAX_LOAD_STEPS = 24


def continuation(solve_at, budget: int, first: LoadedSolution) -> LoadedSolution:
    """The load stepped from 0 (the unloaded arm, exact) to 1 within ``budget`` solves (see
    :func:`solve_loaded`), after the failed direct solve ``first``; ``solve_at(fraction,
    start)`` solves at that fraction of the loads from ``start`` ((poses, wrenches) or None)."""
    done, step, last, solves, iterations = 0.0, 0.5, None, 0, first.iterations
    previous = None  # (fraction, solution) before last: the secant predictor's other point
    while solves < budget:
        fraction = min(1.0, done + step)
        start = (
            None
            if last is None
            else (last.poses, _predicted(previous, (done, last), fraction), last.jacobian)
        )
        sol = solve_at(fraction, start)
        solves += 1
        iterations += sol.iterations
        if sol.converged:
            previous = None if last is None else (done, last)
            done, last = fraction, sol
            if done >= 1.0:
                message = (
                    f"converged by load stepping in {solves} solves, {iterations} iterations "
                    f"(directly: {first.message})"
                )
                return dataclasses.replace(sol, message=message, iterations=iterations)
            step = min(2.0 * step, 1.0 - done)
        else:
            step *= 0.5
    message = (
        f"did not converge: load stepping reached {100.0 * done:.3g} % of the load in {solves} solves "
        f"(directly: {first.message}); the poses are those at {100.0 * done:.3g} %"
    )
    if last is None:
        return dataclasses.replace(first, message=message, iterations=iterations)
    return dataclasses.replace(last, converged=False, message=message, iterations=iterations)


def _predicted(previous, last, fraction):
    """The start for the load ``fraction``: the last converged wrenches, extrapolated along
    the secant through the one before (the loads scale linearly, so the solution path is
    smooth in the fraction); the last alone when there is no earlier one."""
    done, sol = last
    if previous is None:
        return sol.wrenches
    before, old = previous
    t = (fraction - done) / (done - before)
    return sol.wrenches + t * (sol.wrenches - old.wrenches)


def _null_directions(arm) -> np.ndarray:
    """(6, k) orthonormal twist directions with no stiffness (k = 0 for a full-rank A)."""
    key = arm.A.tobytes()
    null = _NULL_CACHE.get(key)
    if null is None:
        eigval, eigvec = np.linalg.eigh(arm.A)
        null = eigvec[:, eigval <= 1e-10 * max(eigval.max(), 0.0)]
        null.setflags(write=False)
        if len(_NULL_CACHE) > 256:  # arms are few; calibrations make many variants
            _NULL_CACHE.clear()
        _NULL_CACHE[key] = null
    return null


_NULL_CACHE: dict[bytes, np.ndarray] = {}


def _vector(x, n: int, what: str) -> np.ndarray:
    x = real_array(x, what)
    if x.shape != (n,):
        raise ValueError(f"{what} must have shape ({n},), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{what} must be finite, got {x}")
    return x


def checked_inputs(arm, pressures, lengths, gravity, tip_wrench, num):
    """The checks every loaded solve makes: num (>= 2), gravity (3,), tip wrench (6,) and the
    given pressures or free lengths (n,) -> (num, gravity, tip, given, by_lengths);
    ValueError when invalid (the arm's own twist call checks NaN and the pressure range)."""
    num = int(num)
    if num < 2:
        raise ValueError(f"num must be >= 2, got {num}")
    gravity = _vector(gravity, 3, "gravity")
    tip = np.zeros(6) if tip_wrench is None else _vector(tip_wrench, 6, "tip_wrench")
    if (pressures is None) == (lengths is None):
        raise ValueError("give either pressures or lengths")
    what = "pressures" if lengths is None else "lengths"
    given = real_array(pressures if lengths is None else lengths, what)
    if given.shape != (arm.n_actuators,):
        raise ValueError(f"{what} must have shape ({arm.n_actuators},), got {given.shape}")
    return num, gravity, tip, given, lengths is not None
