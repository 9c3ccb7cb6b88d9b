"""The loaded equilibrium: the paper's linear law as the constitutive law of a Cosserat rod.

Units and the constitutive law
------------------------------
s in [0, 1] is the normalised arc parameter and xi(s) = g(s)^-1 dg/ds the strain per unit s:
v [m] (the backbone's physical length is the integral of |v| ds) and w [rad]. The internal
wrench W(s) = [n, m] [N, N m], in the body frame at s, is what the part (s, 1] exerts on
[0, s]:

    W(s) = k_a (A xi(s) - D l)

with A, D the paper's (K normalised by the axial stiffness) and k_a [N/m] the tension of one
muscle per metre it is stretched beyond its free length. Row by row: for a muscle on the
axis, n_x = k_a (v_x - l), its tension; a bending entry gives m = k_a Kbar w, with Kbar [m^2]
and w [rad] the bending angle per unit s. With no load W = 0 gives A xi = D l, the paper's
model; in general xi = A^+ (W / k_a + D l).

Bending stiffness. For a straight arm bending about body axis b, eliminating the other strain
components, m_b = k_a S w_b with S = b^T (A_ww - A_wv A_vv^+ A_vw) b [m^2]. For straight
muscles at offsets r_i with sum r_i = 0 (symmetric layouts) there is no coupling and
S = n Kbar + sum_i (r_i . c)^2, c the in-plane direction perpendicular to b (the muscle's
axial strain is -(r_i . c) w_b). Per metre, the curvature is kappa = w_b / L with L = |v|,
so m = k_a S L kappa: EI = k_a S L [N m^2], and a cantilever with a tip force F deflects
F L^3 / (3 EI) = F L^2 / (3 k_a S).

Balance (sign convention)
-------------------------
In the base frame, with spatial force n_s = R n and moment m_s = R m about the point p(s),
the part (s, 1] carries the loads applied to it: n_s' = -f_s and m_s' = -p' x n_s - l_s per
unit s. With R' = R hat(w), p' = R v this is, in the body frame,

    n' = -w x n - f,    m' = -w x m - v x n - l,    i.e.  W' = ad_xi^T W - F_ext,

with ad_xi = [[hat(w), hat(v)], [0, hat(w)]] and F_ext = [f, l] the external load per unit s
in the body frame. Gravity on the arm's mass M (uniform in s) gives f = R^T M g, l = 0. The
free tip carries the tip wrench: W(1) = W_tip + [R(1)^T m_tip g, 0], W_tip in the tip frame.

Solver
------
Newton multiple shooting over every step of a Lie-group midpoint scheme on ``num`` nodes
(g_{k+1} = g_k exp(h xi_{k+1/2}), W_{k+1} = W_k + h W'_{k+1/2}; second order, exact for a
constant strain, so the unloaded arm is reproduced to rounding). The unknowns are the pose
and wrench at every node (g(0) = identity); the equations are the steps (the defect between
node k + 1 and the step from node k) and the tip load. All steps are linearised at once,
analytically, in one numpy batch (a pose change is carried by the step's adjoint exactly,
its rotation also through gravity; the pose's dependence on the strain goes through the
SE(3) right Jacobian, a series summed until its terms are below 1e-12 for the largest step,
whose truncation would only slow Newton's convergence, never change the solution), and a
forward sweep reduces the linear system to the 6 base-wrench unknowns. A step that does not
reduce the largest residual is halved. At convergence the nodes are the single-shooting
trajectory of the same scheme to the tolerance.

The residual is evaluated on its own and the linearisation formed only where a step is
taken, so the converged iterate costs no Jacobian. When at the last step's rate of
contraction two more steps would reach the tolerance, the next is a chord step: the previous
linearisation (its sweep and the pseudo-inverted 6 x 6 base system kept) with the new
residual, only the defects swept forward, about half the cost of a Newton step and
exact at convergence because the residual is; a chord step that does not reduce the
residual is replaced by a Newton step from the same iterate. On (num - 1) small matrices
numpy's per-call overhead, not arithmetic, is the cost, so matrices linear in a vector are
built by one product with a constant map and the exp/log coefficients are Taylor
polynomials for small angles (exact to rounding there, the closed forms otherwise).

The first guess is the unloaded arm with the wrenches its loads need on it; a given
``initial_wrench`` (warm start) is shot once from the base to make the first trajectory
(with Python floats, about the cost of one Newton iteration), which takes no iteration
when the wrench is already the solution. A warm start from a load 5 % away then needs one
Newton and one chord step.

A rank-deficient A has twist directions N with no stiffness; since N^T D = 0 too, every
equilibrium has N^T W(s) = 0. Loads that would need a wrench there (checked on the unloaded
arm) are a ValueError.

(Over 400 lines: the solver's inputs, phases and its result type; the residual and the shot are
in _newton and _shooting.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..arrays import real_array
from ..lie.se3 import adjoint, adjoint_inverse, se3_exp, se3_inverse, se3_log
from ._newton import Residual, advance
from ._shooting import integrate

__all__ = ["LoadedSolution", "solve_loaded", "interpolate_poses"]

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
    """

    s: np.ndarray
    poses: np.ndarray
    strains: np.ndarray
    wrenches: np.ndarray
    converged: bool
    message: str
    iterations: int

    @property
    def tip_pose(self) -> np.ndarray:
        """(4, 4) g(1) [m]."""
        return self.poses[-1]

    def poses_at(self, s) -> np.ndarray:
        """Backbone poses (k, 4, 4) [m] at normalised arc positions s (k,) in [0, 1], between
        the nodes by :func:`interpolate_poses`."""
        return interpolate_poses(self.poses, s)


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


def static_wrenches(poses, tip_load, distributed):
    """Body-frame wrenches (num, 6) [N, N m] that balance the loads on a rigid shape: a tip
    load (6,) in the tip frame and a load per unit s (num, 6) in each node's frame (trapezoid
    rule between nodes). W(s_j) = Ad_{g_j}^T sum over the loads beyond s_j, in the base frame."""
    num = poses.shape[0]
    h = 1.0 / (num - 1)
    ad_inv_t = np.swapaxes(adjoint_inverse(poses), -1, -2)  # Ad^-T: body -> base wrench
    spatial = np.einsum("nij,nj->ni", ad_inv_t, distributed)
    cumulative = np.zeros((num, 6))
    cumulative[:-1] = np.cumsum((0.5 * h * (spatial[1:] + spatial[:-1]))[::-1], axis=0)[::-1]
    total = cumulative + ad_inv_t[-1] @ tip_load
    return np.einsum("nji,nj->ni", adjoint(poses), total)


def solve_loaded(
    arm,
    pressures=None,
    *,
    lengths=None,
    gravity=(0.0, 0.0, 0.0),
    tip_wrench=None,
    num: int = 50,
    initial_wrench=None,
) -> LoadedSolution:
    """Static equilibrium of ``arm`` (an ArmModel) at gauge ``pressures`` (n,) [Pa] (or at
    free ``lengths`` (n,) [m] directly, e.g. a simulated arm's with scatter and hysteresis) under
    ``gravity`` (3,) [m/s^2] in the base frame (on the arm's mass and tip mass) and a
    ``tip_wrench`` (6,) [N, N m] (force then moment) in the tip frame; ``num`` >= 2 nodes.
    ``initial_wrench``: (6,) base wrench to start from (a previous solution's wrenches[0]).
    ValueError for invalid inputs or loads in an unconstrained direction; a Newton
    iteration that does not converge returns converged=False with the reason."""
    num, gravity, tip, xi0 = _inputs(arm, pressures, lengths, gravity, tip_wrench, num)
    problem = _Problem.of(arm, xi0, gravity, tip, num)
    G, W = _first_guess(arm, problem, initial_wrench)
    residual = Residual(
        problem.pinv, xi0, problem.gf, problem.h, tip, problem.tip_gravity, problem.scale, problem.L
    )
    state = _Iteration()
    with np.errstate(all="ignore"):
        try:
            G, W = _iterate(residual, G, W, state)
        except _Failure as stop:
            return _failed(problem, state, str(stop))
        message = f"converged in {state.it} iterations"
        return LoadedSolution(problem.s, G, problem.xi_of(W), W, True, message, state.it)


def _inputs(arm, pressures, lengths, gravity, tip_wrench, num):
    """The checked inputs of :func:`solve_loaded`: num, gravity (3,), tip wrench (6,) and the
    unloaded twist xi0 (6,) at the pressures or free lengths; ValueError when invalid."""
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
    # ValueError for NaN, or for pressures out of range
    xi0 = arm.equilibrium_twist(given) if lengths is None else arm.twist_from_lengths(given)
    return num, gravity, tip, xi0


@dataclass(frozen=True)
class _Problem:
    """What one solve works with. s (num,), h = 1 / (num - 1); xi0 (6,) the unloaded strain;
    pinv (6, 6) A^+ / k_a [1/N] (symmetric: xi^T = W^T pinv + xi0^T); g_force (3,) M g [N]
    per unit s, gf the same or None without gravity; tip (6,) [N, N m] the tip wrench;
    tip_gravity (3,) m_tip g [N]; L [m] the unloaded arc length (at least 1e-6) and scale
    (6,) the wrench scales k_a L [N], k_a L^2 [N m]."""

    s: np.ndarray
    h: float
    xi0: np.ndarray
    pinv: np.ndarray
    g_force: np.ndarray
    gf: np.ndarray | None
    tip: np.ndarray
    tip_gravity: np.ndarray
    L: float
    scale: np.ndarray

    @classmethod
    def of(cls, arm, xi0, gravity, tip, num) -> _Problem:
        spec = arm.spec
        k_a = spec.muscle.axial_stiffness
        g_force = spec.mass * gravity  # [N], per unit s
        # Wrench scales: forces by k_a L, moments by k_a L^2 (L the unloaded arc length).
        L = max(float(np.linalg.norm(xi0[:3])), 1e-6)
        return cls(
            s=np.linspace(0.0, 1.0, num),
            h=1.0 / (num - 1),
            xi0=xi0,
            pinv=arm._A_pinv / k_a,
            g_force=g_force,
            gf=g_force if np.any(g_force) else None,
            tip=tip,
            tip_gravity=spec.tip_mass * gravity,
            L=L,
            scale=k_a * L * np.array([1.0, 1.0, 1.0, L, L, L]),
        )

    @property
    def num(self) -> int:
        return self.s.size

    def xi_of(self, W):
        """Strains (num, 6) of wrenches (num, 6): the constitutive law."""
        return W @ self.pinv + self.xi0


def _first_guess(arm, problem: _Problem, initial_wrench):
    """The first iterate (G (num, 4, 4), W (num, 6)): the unloaded arm with the wrenches its
    loads need on it, or the shot of ``initial_wrench``. ValueError for loads that need a
    wrench in a direction the arm does not resist (checked on the unloaded arm)."""
    num = problem.num
    null = _null_directions(arm)
    if initial_wrench is None or null.shape[1]:
        # The wrenches that balance the loads on the unloaded arm (also what the check for
        # loads in an unconstrained direction looks at).
        rigid = arm.backbone_poses(problem.xi0, num)
        distributed = np.zeros((num, 6))
        distributed[:, :3] = problem.g_force @ rigid[:, :3, :3]
        tip_rigid = problem.tip.copy()
        tip_rigid[:3] += problem.tip_gravity @ rigid[-1, :3, :3]
        guess = static_wrenches(rigid, tip_rigid, distributed)
    if null.shape[1]:
        _check_constrained(arm, guess, null, problem.L)
    if initial_wrench is None:
        return rigid, guess
    # A warm start gives only the base wrench: one shot makes the whole trajectory, which
    # is already the solution when the wrench is (then no Newton step is taken).
    W0 = _vector(initial_wrench, 6, "initial_wrench")
    return integrate(W0, problem.pinv, problem.xi0, problem.gf, problem.h, num - 1)


def _check_constrained(arm, guess, null, L) -> None:
    """ValueError when the wrenches ``guess`` (num, 6) have a part in the ``null`` (6, k)
    directions beyond _NULL_TOLERANCE of the load scale (forces, moments over L [m])."""
    load_scale = np.abs(guess).max() / L + np.abs(guess[:, :3]).max() + 1e-300
    leak = np.abs(guess @ null).max() / load_scale
    if leak > _NULL_TOLERANCE:
        raise ValueError(
            f"arm {arm.name!r}: the loads need a wrench in the unconstrained direction(s) "
            f"{', '.join(arm.unconstrained_directions)}, which the arm cannot resist "
            f"(relative size {leak:.3g})"
        )


class _Failure(Exception):
    """The iteration stopped without converging; the message says why."""


class _Iteration:
    """The Newton iteration's bookkeeping: it, the iterations taken; best, (err, G, W) of the
    last accepted iterate (None before the first); lin, the linearisation the last step came
    from (chord steps reuse it); ratio, the error reduction of the last accepted step."""

    def __init__(self):
        self.it = 0
        self.best = None
        self.lin = None
        self.ratio = 1.0

    def no_convergence(self) -> _Failure:
        return _Failure(
            f"no convergence in {self.it} Newton iterations (residual {self.best[0]:.3g}, relative)"
        )


def _iterate(residual: Residual, G, W, state: _Iteration):
    """Newton (and chord) steps from (G, W) until the largest relative residual is below
    _TOLERANCE: the converged (G, W), or _Failure."""
    err, nominal = residual.evaluate(G, W)
    if not np.isfinite(err):
        raise _Failure("the shooting diverged (non-finite state) from the first guess")
    while True:
        state.best = (err, G, W)
        if err <= _TOLERANCE:
            return G, W
        if state.it == _MAX_ITERATIONS:
            raise state.no_convergence()
        # A chord step (the previous linearisation, only the residual new) when at the last
        # step's rate of contraction two more would reach the tolerance: it costs half
        # a Newton step and is still exact at convergence, since the residual is. Otherwise
        # relinearise here (Newton's quadratic convergence beats a slowing chord).
        chord = state.lin is not None and err * state.ratio * state.ratio <= _TOLERANCE
        step = _correction(residual, nominal, state, chord)
        G1, W1, err1, nominal1 = _line_search(residual, G, W, err, nominal, step, chord, state)
        state.ratio = err1 / err
        G, W, err, nominal = G1, W1, err1, nominal1


def _correction(residual: Residual, nominal, state: _Iteration, chord: bool):
    """The (num, 12) corrections at ``nominal``: a chord step with ``state.lin``, or a Newton
    step (which replaces ``state.lin``); _Failure when the linear system cannot be solved."""
    try:
        if chord:
            step = residual.chord_step(state.lin, nominal)
        else:
            state.lin, step = residual.newton_step(nominal)
    except np.linalg.LinAlgError:  # non-finite entries in the linearisation: a huge load
        raise _Failure(f"the linearised system could not be solved after {state.it} iterations") from None
    if not np.all(np.isfinite(step)):
        raise _Failure(f"singular Jacobian after {state.it} iterations")
    return step


def _line_search(residual: Residual, G, W, err, nominal, step, chord: bool, state: _Iteration):
    """Try ``step``; while it does not reduce the largest residual ``err``, replace a chord
    step by a Newton step from the same iterate, or halve it (down to 1/1024). The accepted
    (G, W, err, nominal), or _Failure; each trial counts as an iteration."""
    full = np.abs(step).max()
    while True:
        state.it += 1
        G1, W1 = advance(G, W, step)
        err1, nominal1 = residual.evaluate(G1, W1)
        if err1 < err:
            return G1, W1, err1, nominal1
        if state.it == _MAX_ITERATIONS:
            raise state.no_convergence()
        if chord:
            # The reused linearisation was too stale: a Newton step from here instead.
            chord = False
            step = _correction(residual, nominal, state, chord=False)
            full = np.abs(step).max()
            continue
        # The full step overshot (or blew up): halve it.
        if np.abs(step).max() < 1e-3 * full:
            raise state.no_convergence()
        step = 0.5 * step


def _failed(problem: _Problem, state: _Iteration, message: str) -> LoadedSolution:
    """converged=False with the best iterate seen (NaN arrays if none was finite)."""
    s, it = problem.s, state.it
    if state.best is None:
        num = s.size
        nan = np.full((num, 6), np.nan)
        return LoadedSolution(s, np.full((num, 4, 4), np.nan), nan, nan.copy(), False, message, it)
    _, G, W = state.best
    return LoadedSolution(s, G, problem.xi_of(W), W, False, message, it)


def _null_directions(arm) -> np.ndarray:
    """(6, k) orthonormal twist directions with no stiffness (k = 0 for a full-rank A)."""
    eigval, eigvec = np.linalg.eigh(arm.A)
    return eigvec[:, eigval <= 1e-10 * max(eigval.max(), 0.0)]


def _vector(x, n: int, what: str) -> np.ndarray:
    x = real_array(x, what)
    if x.shape != (n,):
        raise ValueError(f"{what} must have shape ({n},), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{what} must be finite, got {x}")
    return x
