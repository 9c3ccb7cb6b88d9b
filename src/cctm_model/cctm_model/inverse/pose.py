"""Tip targets: gauge pressures inside the limits whose tip best reaches a pose or a position.

The problem is bounded nonlinear least squares in the pressures p (one variable per actuator,
each in [p_min, p_max]) with the residual

    r(p) = W [ t(p) - t_target ,  L log(R_target^T R(p)) ]        (6,)

t the tip position in the arm base frame [m], log(R_target^T R) the rotation from the target
to the reached tip orientation (a rotation vector [rad], in the target frame), L the arm's
length at rest [m] (so that a radian of tip rotation weighs as much as an arm length of tip
travel) and W the diagonal of ``weights`` (default all 1). With ``position_only`` only the
first three rows are used.

Solver: Levenberg-Marquardt in the scaled pressures x = (p - p_min) / (p_max - p_min), with
the analytic tip Jacobian (:meth:`ArmModel.tip_jacobian`; the rotation rows through the
inverse right Jacobian of SO(3)); each step is the damped linearised problem with the box
constraints, solved exactly (the unconstrained step when it stays inside, else
:func:`cctm_model.inverse.bounded_lstsq`), so every iterate is inside the limits. The tip
pose is not convex in the pressures, so it runs from several starts: first the caller's
``initial`` pressures and the unloaded twist inverse of the target (the pressures whose
equilibrium twist best matches the log of the target pose, or for a position the circular
arc from the base through it), the one nearer the target first (for a reachable pose of a
single-section arm the twist inverse is exact); then the centre of the pressure range and
the corners of the box
(all 2^n up to n = 4 actuators; beyond, all-min, all-max and each actuator alone at the
maximum). The first start that reaches the target within the tolerances is the answer;
otherwise the best of all starts (smallest weighted residual) is reported as not feasible.
The pressures are clipped into the limits once more at the end (against rounding only).

(Over 400 lines: one damped Gauss-Newton in pressures, its starts, limits and the target
checks.)
"""

from __future__ import annotations

import itertools
import math
import weakref
from dataclasses import dataclass

import numpy as np

from ..lie.se3 import se3_log_near, so3_log, so3_right_jacobian_inverse
from .twist import _limits, bounded_lstsq, check_weights

__all__ = ["PoseSolution", "solve_pressures_for_pose", "check_target"]

# A target's rotation block counts as a rotation when R^T R = I and det R = 1 within this.
_RIGID_TOLERANCE = 1e-6
_MAX_ITERATIONS = 50
_MAX_DAMPING_TRIES = 12
_ALL_CORNERS_MAX = 4


@dataclass(frozen=True)
class PoseSolution:
    """pressures: (n,) gauge [Pa], always inside the limits. tip_pose: (4, 4) the tip reached
    at those pressures, arm base frame [m]. position_error: |t - t_target| [m].
    orientation_error: angle of R_target^T R [rad] (nan when position_only). feasible: the
    errors (of the components with a weight > 0) within position_tolerance and
    orientation_tolerance. iterations: Levenberg-Marquardt iterations over all starts run;
    starts: how many starts were run."""

    pressures: np.ndarray
    tip_pose: np.ndarray
    position_error: float
    orientation_error: float
    feasible: bool
    message: str
    iterations: int = 0
    starts: int = 0


def check_target(target, position_only: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """(position (3,) [m], rotation (3, 3) or None when position_only) of a target.

    A pose is a (4, 4) rigid transform: finite, rotation block orthonormal with det +1
    (within 1e-6), last row [0, 0, 0, 1]. With position_only a (3,) position is accepted too
    (a pose's rotation is then ignored). ValueError otherwise, saying what is wrong.
    """
    t = np.asarray(target, dtype=float)
    if t.shape == (3,):
        if not position_only:
            raise ValueError("a (3,) position target needs position_only=True (a pose target is (4, 4))")
        if not np.all(np.isfinite(t)):
            raise ValueError(f"target position must be finite, got {t.tolist()}")
        return t.copy(), None
    if t.shape != (4, 4):
        want = "(3,) position or a (4, 4) pose" if position_only else "(4, 4) pose"
        raise ValueError(f"target must be a {want}, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("target pose must be finite (it has NaN or inf entries)")
    R = t[:3, :3]
    if np.abs(t[3] - (0.0, 0.0, 0.0, 1.0)).max() > _RIGID_TOLERANCE:
        raise ValueError(f"target pose is not rigid: its last row is {t[3].tolist()}, not [0, 0, 0, 1]")
    if np.abs(R.T @ R - np.eye(3)).max() > _RIGID_TOLERANCE or np.linalg.det(R) < 0:
        raise ValueError(
            "target pose is not rigid: its rotation block is not a rotation (R^T R != I or det R != 1)"
        )
    return t[:3, 3].copy(), (None if position_only else R.copy())


def _tolerance(value, name: str) -> float:
    v = float(value)
    if not (math.isfinite(v) and v >= 0):
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    return v


def _target_weights(weights, position_only: bool) -> np.ndarray:
    """(6,) weights of [x y z rx ry rz]; with position_only 3 entries are accepted too."""
    if weights is None or len(weights) == 0:
        return np.ones(6)
    w = np.asarray(weights, dtype=float).reshape(-1)
    if position_only and w.size == 3:
        w = np.concatenate([w, np.ones(3)])
        check_weights(w)  # finite, >= 0
        if not np.any(w[:3] > 0):
            raise ValueError("at least one position weight must be > 0")
        return w
    w = check_weights(w).copy()
    if position_only and not np.any(w[:3] > 0):
        raise ValueError("at least one position weight must be > 0 (position_only)")
    return w


_LENGTHS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _length_scale(arm) -> float:
    """The arm's backbone length at rest (every actuator at the bottom of its range) [m],
    computed once per arm (an ArmModel does not change)."""
    try:
        return _LENGTHS[arm]
    except (KeyError, TypeError):
        pass
    rest = np.full(arm.n_actuators, arm.pressure_limits[0])
    if hasattr(arm, "section_twists"):  # an arm of several sections: their lengths add up
        twists = np.asarray(arm.section_twists(rest), dtype=float).reshape(-1, 6)
    else:
        twists = np.asarray(arm.equilibrium_twist(rest), dtype=float).reshape(-1, 6)
    length = float(np.linalg.norm(twists[:, :3], axis=-1).sum())
    length = length if length > 0 else 1.0
    try:
        _LENGTHS[arm] = length
    except TypeError:  # not weakly referenceable: no cache
        pass
    return length


class _Problem:
    """The residual and its Jacobian in the scaled pressures x in [0, 1]^n."""

    def __init__(self, arm, position, rotation, weights, length, limits):
        self.arm = arm
        self.t = position
        self.Rt = rotation
        self.rows = 3 if rotation is None else 6
        self.w = weights[: self.rows]
        self.L = length
        self.p_min, self.p_max = limits
        self.scale = self.p_max - self.p_min
        # components that count for feasibility
        self._memo = {}
        self.pos_mask = (weights[:3] > 0).tolist()
        self.rot_mask = (weights[3:] > 0).tolist()

    def pressures(self, x) -> np.ndarray:
        return np.clip(self.p_min + self.scale * x, self.p_min, self.p_max)

    def evaluate(self, x):
        """(state, weighted residual, cost): state = (p, T, rotation error vector); memoised
        (a start is evaluated to rank it, then again to run from it)."""
        key = tuple(x.tolist())
        hit = self._memo.get(key)
        if hit is None:
            hit = self._memo[key] = self._evaluate(x)
        return hit

    def _evaluate(self, x):
        p = self.pressures(x)
        T = self.arm.tip_pose_for_pressures(p)
        e_p = T[:3, 3] - self.t
        if self.Rt is None:
            phi = None
            r = self.w * e_p
        else:
            phi = so3_log(self.Rt.T @ T[:3, :3])
            r = self.w * np.concatenate([e_p, self.L * phi])
        return (p, T, phi), r, float(r @ r)

    def jacobian(self, state) -> np.ndarray:
        p, T, phi = state
        J = self.arm.tip_jacobian(p)  # body frame, per Pa
        rows = [T[:3, :3] @ J[:3]]  # the position moves by R v dp
        if phi is not None:
            rows.append(self.L * (so3_right_jacobian_inverse(phi) @ J[3:]))
        return self.w[:, None] * np.concatenate(rows) * self.scale

    def errors(self, state) -> tuple[float, float, float, float]:
        """(position error, orientation error, the same over the weighted components)."""
        p, T, phi = state
        e_p = (T[:3, 3] - self.t).tolist()
        pos = math.hypot(*e_p)
        pos_w = math.hypot(*(e for e, m in zip(e_p, self.pos_mask) if m))
        if phi is None:
            return pos, math.nan, pos_w, 0.0
        phi = phi.tolist()
        return pos, math.hypot(*phi), pos_w, math.hypot(*(e for e, m in zip(phi, self.rot_mask) if m))


def _step(J, r, x, lam):
    """argmin ||J (y - x) + r||^2 + lam ||y - x||^2 over y in [0, 1]^n."""
    n = x.size
    # The unconstrained step from the normal equations (n <= a few: a direct solve is far
    # cheaper than an SVD); lstsq when they are singular.
    G = J.T @ J
    if lam > 0:
        G = G + lam * np.eye(n)
    try:
        dx = np.linalg.solve(G, -(J.T @ r))
    except np.linalg.LinAlgError:
        dx = np.full(n, math.nan)
    if not np.all(np.isfinite(dx)):
        dx = np.linalg.lstsq(
            np.concatenate([J, math.sqrt(lam) * np.eye(n)]), np.concatenate([-r, np.zeros(n)]), rcond=None
        )[0]
    y = x + dx
    if all(0.0 <= v <= 1.0 for v in y.tolist()):
        return y
    if lam > 0:
        B = np.concatenate([J, math.sqrt(lam) * np.eye(n)])
        rhs = np.concatenate([-r, np.zeros(n)])
    else:
        B, rhs = J, -r
    return bounded_lstsq(B, rhs + B @ x, 0.0, 1.0)


def _run(problem: _Problem, x0, done, max_iterations: int):
    """Levenberg-Marquardt from x0 inside the box; (x, state, cost, iterations).

    Gauss-Newton steps (no damping) while they reduce the cost; on the first that does not,
    damping lam = 1e-3 max diag(J^T J), then Nielsen's update from the ratio of the actual
    to the predicted reduction. Stops when ``done``, when no damping gives a decrease, or
    when the cost or the step stalls (relative 1e-10: a minimum with a residual)."""
    x = np.clip(np.asarray(x0, dtype=float), 0.0, 1.0)
    state, r, cost = problem.evaluate(x)
    lam, nu = 0.0, 2.0
    iterations = 0
    while iterations < max_iterations and not done(problem.errors(state)):
        iterations += 1
        J = problem.jacobian(state)
        accepted = False
        for _ in range(_MAX_DAMPING_TRIES):
            y = _step(J, r, x, lam)
            s_y, r_y, c_y = problem.evaluate(y)
            lin = r + J @ (y - x)
            predicted = cost - float(lin @ lin)
            if c_y < cost:
                accepted = True
                if lam > 0:
                    rho = (cost - c_y) / predicted if predicted > 0 else 1.0
                    lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                    nu = 2.0
                break
            if lam == 0.0:
                lam = 1e-3 * max(float(np.max(np.sum(J * J, axis=0))), 1e-300)
            else:
                lam *= nu
                nu *= 2.0
        if not accepted:
            break  # no decrease in any direction the damping allows: a (local) minimum
        gain, moved = cost - c_y, float(np.max(np.abs(y - x)))
        x, state, r, cost = y, s_y, r_y, c_y
        if gain <= 1e-10 * cost or moved <= 1e-12:
            break
    return x, state, cost, iterations


def _starts(problem: _Problem, arm, initial, limits, position, rotation):
    """Scaled starting points in the order they are tried (duplicates skipped), made lazily:
    a solve that the first start finishes computes no other."""
    n = arm.n_actuators
    seen = set()

    def fresh(x):
        x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
        key = tuple(x.tolist())
        if key in seen:
            return None
        seen.add(key)
        return x

    def candidates():
        twist_start = _twist_start(arm, limits, position, rotation)
        first = [] if twist_start is None else [(twist_start - problem.p_min) / problem.scale]
        if initial is not None:
            first.append((initial - problem.p_min) / problem.scale)
        if len(first) == 2:  # the better of the two first: the twist inverse is often exact
            first.sort(key=lambda x: problem.evaluate(np.clip(x, 0.0, 1.0))[2])
        yield from first
        yield np.full(n, 0.5)
        if n <= _ALL_CORNERS_MAX:
            for c in itertools.product((0.0, 1.0), repeat=n):
                yield np.array(c)
        else:
            yield np.zeros(n)
            yield np.ones(n)
            yield from np.eye(n)

    for x in candidates():
        x = fresh(x)
        if x is not None:
            yield x


def _twist_start(arm, limits, position, rotation):
    """Pressures of the unloaded twist inverse of the target, or None when the arm has no
    single-twist inverse for it (an arm of several sections)."""
    rest = np.full(arm.n_actuators, limits[0])
    try:
        if rotation is not None:
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = rotation, position
            xi = se3_log_near(T, np.asarray(arm.equilibrium_twist(rest), dtype=float).reshape(-1)[:6])
            weights = None
        else:
            xi = _arc_twist(position)
            weights = (1.0, 1.0, 1.0, 0.0, 1.0, 1.0)  # the arc says nothing about torsion
        return arm.solve_pressures(xi, weights=weights, limits=limits).pressures
    except (ValueError, NotImplementedError):
        return None


def _arc_twist(position) -> np.ndarray:
    """The twist of the circular arc that leaves the base along +x and passes through
    ``position`` (a straight backbone when the point is on the x axis)."""
    a = float(position[0])
    perp = np.array([0.0, position[1], position[2]])
    b = float(np.linalg.norm(perp))
    xi = np.zeros(6)
    if b < 1e-12 * max(abs(a), 1.0):
        xi[0] = a
        return xi
    u = perp / b
    theta = 2.0 * math.atan2(b, a)  # tip angle of the arc
    radius = (a * a + b * b) / (2.0 * b)
    xi[0] = radius * theta
    xi[4], xi[5] = -theta * u[2], theta * u[1]  # theta (e1 x u), u in the y-z plane
    return xi


def solve_pressures_for_pose(
    arm,
    target,
    *,
    position_only: bool = False,
    weights=None,
    limits=None,
    initial=None,
    position_tolerance: float = 1e-6,
    orientation_tolerance: float = 1e-6,
    max_iterations: int = _MAX_ITERATIONS,
) -> PoseSolution:
    """Gauge pressures inside the limits whose tip best reaches ``target`` (see the module
    docstring for the residual and the solver).

    target: (4, 4) pose in the arm base frame [m], or with ``position_only`` a (3,) position
    (or a pose whose rotation is ignored). weights: 6 entries >= 0 on [x y z rx ry rz] of the
    residual (3 entries [x y z] allowed with position_only); default all 1. limits: (p_min,
    p_max) [Pa] inside the muscle's range (default all of it). initial: (n,) pressures [Pa]
    to start from first (a warm start: the previous solution), clipped into the limits.
    position_tolerance [m], orientation_tolerance [rad]: the errors up to which the target
    counts as reached (``feasible``); only the components with a weight > 0 count.
    ValueError for a non-finite, mis-shaped or non-rigid target, bad weights, limits,
    tolerances or initial pressures (nothing is solved then).
    """
    position, rotation = check_target(target, position_only)
    w = _target_weights(weights, position_only)
    tol_p = _tolerance(position_tolerance, "position_tolerance")
    tol_r = _tolerance(orientation_tolerance, "orientation_tolerance")
    p_min, p_max = _limits(arm, limits)
    initial = _initial(initial, arm.n_actuators, p_min, p_max)
    length = _length_scale(arm)
    problem = _Problem(arm, position, rotation, w, length, (p_min, p_max))

    def reached(errors) -> bool:
        return errors[2] <= tol_p and errors[3] <= tol_r

    # Polish below the tolerances (the solver converges quadratically there), then stop.
    def done(errors) -> bool:
        return errors[2] <= 1e-3 * tol_p and errors[3] <= 1e-3 * tol_r

    best = None
    iterations = 0
    starts = _starts(problem, arm, initial, (p_min, p_max), position, rotation)
    runs = 0
    for x0 in starts:
        runs += 1
        x, state, cost, its = _run(problem, x0, done, max_iterations)
        iterations += its
        if reached(problem.errors(state)):
            best = (x, state, cost)  # the answer, whatever the weighted cost of the others
            break
        if best is None or cost < best[2]:
            best = (x, state, cost)
    x = best[0]
    pressures = problem.pressures(x)  # clipped: always inside the limits
    state, _, _ = problem.evaluate(x)  # of the clipped pressures (memoised)
    pos, ori, pos_w, ori_w = problem.errors(state)
    feasible = bool(pos_w <= tol_p and ori_w <= tol_r)
    message = _message(arm, feasible, pos, None if rotation is None else ori, runs, pressures, p_min, p_max)
    return PoseSolution(pressures, state[1], pos, ori, feasible, message, iterations, runs)


def _initial(initial, n: int, p_min, p_max):
    """The warm start's pressures (n,) [Pa] clipped into the limits, or None; ValueError
    unless they are n finite numbers."""
    if initial is None:
        return None
    initial = np.asarray(initial, dtype=float)
    if initial.shape != (n,) or not np.all(np.isfinite(initial)):
        raise ValueError(f"initial must be {n} finite pressures [Pa], got {initial.tolist()}")
    return np.clip(initial, p_min, p_max)


def _message(arm, feasible: bool, pos: float, ori, runs: int, pressures, p_min, p_max) -> str:
    """The solution's message: the errors (position [m], orientation [rad] unless None), and
    for an unreachable target the starts tried and the actuators at a pressure limit."""
    what = f"position error {pos:.3g} m" + ("" if ori is None else f", orientation error {ori:.3g} rad")
    if feasible:
        return f"target reached ({what})"
    message = f"target not reachable: the closest reachable tip has {what} (best of {runs} starts)"
    at_limit = [name for name, p in zip(arm.actuator_names, pressures.tolist()) if p <= p_min or p >= p_max]
    if at_limit:
        message += f"; at pressure limit: {', '.join(at_limit)}"
    return message
