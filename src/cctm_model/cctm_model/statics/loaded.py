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
The default scheme ("rkmk4") is single shooting on the base wrench with a fourth-order
Runge-Kutta-Munthe-Kaas step on SE(3) x R^6 (:mod:`._rkmk4`: the classical RK4 tableau, the
stages composed on the group, dexp^-1 to its second commutator), its Newton Jacobian the
exact derivative of the discrete step, then kept by Broyden updates (:mod:`._shooting4`),
all compiled with numba. Chosen by measurement against an independent DOP853 solution:
its error falls 16x per halving of the step, 0.6 um at the default 50 nodes on the shipped
arms where the midpoint scheme below was 0.7 mm off; one rod of 6 unknowns needs no more
than single shooting, and compiled, a solve costs a few shots of ~0.1 ms (Gauss-Legendre
or spectral collocation would solve a 6 x num system per iteration for the same order). A
constant strain makes every commutator vanish, so the unloaded arm is exact to rounding.

The older scheme ("midpoint", kept to compare against) is Newton multiple shooting over
every step of a Lie-group midpoint scheme on ``num`` nodes (g_{k+1} = g_k exp(h xi_{k+1/2}),
W_{k+1} = W_k + h W'_{k+1/2}; second order, exact for a constant strain). The unknowns are
the pose and wrench at every node (g(0) = identity); the equations are the steps and the tip
load, linearised analytically in one numpy batch and reduced to the 6 base-wrench unknowns
by a forward sweep (:mod:`._newton`, :mod:`._shooting`); a step that does not reduce the
largest residual is halved, and chord steps reuse a linearisation near convergence.

Warm starts and load stepping: ``initial`` (an earlier solution: its base wrench and
Jacobian) or ``initial_wrench`` start Newton near the answer; when Newton fails from its
start the load fraction is stepped up from 0 (the unloaded arm, exact), doubled after each
converged solve and halved after each failed one, each solve started from the last converged
one extrapolated along the secant through the one before.

A rank-deficient A has twist directions N with no stiffness; since N^T D = 0 too, every
equilibrium has N^T W(s) = 0. Loads that would need a wrench there (checked on the unloaded
arm) are a ValueError.

(Over 400 lines: the solver's inputs, both schemes' drivers, load stepping and the result
type; the compiled step is in _rkmk4, the midpoint residual and shot in _newton and _shooting.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..lie.se3 import adjoint, adjoint_inverse
from . import _shooting4
from ._newton import Residual, advance
from ._shooting import integrate
from .sections import solve_sections
from .solution import (  # re-exported: the result type and its constants were here first
    _MAX_ITERATIONS,
    _NULL_TOLERANCE,
    _TOLERANCE,
    MAX_LOAD_STEPS,
    LoadedSolution,
    _null_directions,
    _vector,
    checked_inputs,
    continuation,
    interpolate_poses,
)

__all__ = ["LoadedSolution", "solve_loaded", "interpolate_poses"]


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


#: The integration schemes: "rkmk4" (fourth order, the default) and "midpoint" (the second-order
#: scheme of earlier versions, kept to compare against).
SCHEMES = ("rkmk4", "midpoint")


def solve_loaded(
    arm,
    pressures=None,
    *,
    lengths=None,
    gravity=(0.0, 0.0, 0.0),
    tip_wrench=None,
    num: int = 50,
    initial_wrench=None,
    initial: LoadedSolution | None = None,
    max_load_steps: int = MAX_LOAD_STEPS,
    scheme: str = "rkmk4",
) -> LoadedSolution:
    """Static equilibrium of ``arm`` (an ArmModel) at gauge ``pressures`` (n,) [Pa] (or at
    free ``lengths`` (n,) [m] directly, e.g. a simulated arm's with scatter and hysteresis) under
    ``gravity`` (3,) [m/s^2] in the base frame (on the arm's mass and tip mass) and a
    ``tip_wrench`` (6,) [N, N m] (force then moment) in the tip frame; ``num`` >= 2 nodes.

    Warm starts: ``initial``, any earlier solution (its poses and wrenches when it has
    ``num`` nodes, else its base wrench), or ``initial_wrench``, a (6,) base wrench (a previous
    solution's wrenches[0]). Continuation: when Newton fails from its start, the load is
    stepped up from the unloaded arm (the load fraction doubled after each converged solve,
    halved after each failed one, each solve started from the last converged one), within
    ``max_load_steps`` solves (0: none); converged=False only then, its message naming the
    load fraction reached, its poses that fraction's solution. ValueError for invalid inputs
    or loads in an unconstrained direction; it never raises for a load it cannot carry."""
    if arm.n_sections > 1:
        if scheme != "rkmk4":
            raise ValueError(f"scheme {scheme!r} covers single-section arms; use 'rkmk4'")
        return solve_sections(
            arm,
            pressures,
            lengths=lengths,
            gravity=gravity,
            tip_wrench=tip_wrench,
            num=num,
            initial_wrench=initial_wrench,
            initial=initial,
            max_load_steps=max_load_steps,
        )
    num, gravity, tip, xi0 = _inputs(arm, pressures, lengths, gravity, tip_wrench, num)
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {', '.join(SCHEMES)}, got {scheme!r}")
    start = None
    if initial is not None:
        if not isinstance(initial, LoadedSolution):
            raise ValueError(f"initial must be a LoadedSolution, got {type(initial).__name__}")
        if initial.poses.shape[0] == num and np.all(np.isfinite(initial.wrenches)):
            start = (initial.poses, initial.wrenches, initial.jacobian)
        elif initial_wrench is None and np.all(np.isfinite(initial.wrenches[0])):
            if scheme == "rkmk4":  # single shooting needs only the base wrench
                start = (None, initial.wrenches[:1], initial.jacobian)
            else:
                initial_wrench = initial.wrenches[0]
    first = _solve_at(arm, xi0, gravity, tip, num, initial_wrench, start, scheme)
    if first.converged or int(max_load_steps) <= 0:
        return first

    def solve_at(fraction, start):
        return _solve_at(arm, xi0, fraction * gravity, fraction * tip, num, None, start, scheme)

    return continuation(solve_at, int(max_load_steps), first)


def _solve_at(arm, xi0, gravity, tip, num, initial_wrench, start, scheme="rkmk4") -> LoadedSolution:
    """One Newton solve at these loads from ``start`` ((G, W, J) or None: the first guess;
    J the base-wrench Jacobian of an earlier rkmk4 solve, or None)."""
    problem = _Problem.of(arm, xi0, gravity, tip, num)
    if scheme == "rkmk4":
        return _solve_rkmk4(arm, problem, initial_wrench, start)
    if start is None:
        G, W = _first_guess(arm, problem, initial_wrench)
    else:
        if _null_directions(arm).shape[1]:
            _first_guess(arm, problem, None)  # the check of loads in an unconstrained direction
        G, W = (np.array(a, dtype=float) for a in start[:2])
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


def _solve_rkmk4(arm, problem: _Problem, initial_wrench, start) -> LoadedSolution:
    """Single shooting of the fourth-order scheme from the base wrench of ``start``, of
    ``initial_wrench`` or of the first guess."""
    J0 = None
    if start is not None:
        initial_wrench, J0 = start[1][0], start[2]
    rank_deficient = bool(_null_directions(arm).shape[1])
    if initial_wrench is None or rank_deficient:
        rigid, guess = _first_guess(arm, problem, None)  # also checks unresisted loads
        if initial_wrench is None:
            initial_wrench = guess[0]
    W0 = _vector(initial_wrench, 6, "initial_wrench")
    chain = _chain_of(problem, rank_deficient)
    try:
        shot, it, J = _shooting4.newton(chain, W0, _TOLERANCE, _MAX_ITERATIONS, J0)
    except _shooting4.Failure as stop:
        if stop.best is None:
            return _failed(problem, _Iteration(), str(stop))
        W = stop.best.W
        return LoadedSolution(problem.s, stop.best.G, problem.xi_of(W), W, False, str(stop), stop.iterations)
    message = f"converged in {it} iterations"
    return LoadedSolution(problem.s, shot.G, problem.xi_of(shot.W), shot.W, True, message, it, jacobian=J)


def tip_length_jacobian(arm, solution: LoadedSolution, lengths, *, gravity=(0.0, 0.0, 0.0), tip_wrench=None):
    """(6, n) the change of the loaded tip pose per free length [m/m, rad/m], as body-frame
    twists (g(1) -> g(1) exp(J dl)), at ``solution`` (converged, solve_loaded at ``lengths``
    (n,) [m] and these loads, single-section arm): the fourth-order scheme's exact derivative,
    the base wrench moving with the lengths (implicit function), one compiled shot in all."""
    if not solution.converged:
        raise ValueError(f"the solution is not converged: {solution.message}")
    num, gravity, tip, xi0 = _inputs(arm, None, lengths, gravity, tip_wrench, solution.s.size)
    problem = _Problem.of(arm, xi0, gravity, tip, num)
    chain = _chain_of(problem, bool(_null_directions(arm).shape[1]))
    return _shooting4.tip_sensitivity(chain, solution.wrenches[0], np.ascontiguousarray(arm._twist_map)[None])


def _chain_of(problem: _Problem, rank_deficient: bool) -> _shooting4.Chain:
    """The single section of ``problem`` as a chain to shoot."""
    base, h, steps, links, link_weight = _one_section(problem.num)
    return _shooting4.Chain(
        base=base,
        P=problem.pinv[None],
        xi0=problem.xi0[None],
        fg=problem.g_force[None],
        h=h,
        steps=steps,
        links=links,
        link_weight=link_weight,
        tip=problem.tip,
        tip_gravity=problem.tip_gravity,
        scale=problem.scale,
        rank_deficient=rank_deficient,
    )


def _inputs(arm, pressures, lengths, gravity, tip_wrench, num):
    """The checked inputs of :func:`solve_loaded`: num, gravity (3,), tip wrench (6,) and the
    unloaded twist xi0 (6,) at the pressures or free lengths; ValueError when invalid."""
    num, gravity, tip, given, by_lengths = checked_inputs(arm, pressures, lengths, gravity, tip_wrench, num)
    # ValueError for NaN, or for pressures out of range
    xi0 = arm.twist_from_lengths(given) if by_lengths else arm.equilibrium_twist(given)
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
        # Written for a warm solve at 1 kHz: every numpy call here is a sizeable part of it.
        spec = arm.spec
        k_a = spec.muscle.axial_stiffness
        g_force = spec.mass * gravity  # [N], per unit s
        # Wrench scales: forces by k_a L, moments by k_a L^2 (L the unloaded arc length).
        L = unloaded_length(xi0)
        return cls(
            s=_nodes(num),
            h=1.0 / (num - 1),
            xi0=np.array(xi0, dtype=float),
            pinv=_pinv_of(arm),
            g_force=g_force,
            gf=g_force if spec.mass > 0 and (gravity[0] or gravity[1] or gravity[2]) else None,
            tip=np.array(tip, dtype=float),
            tip_gravity=spec.tip_mass * gravity,
            L=L,
            scale=np.array([k_a * L] * 3 + [k_a * L * L] * 3),
        )

    @property
    def num(self) -> int:
        return self.s.size

    def xi_of(self, W):
        """Strains (num, 6) of wrenches (num, 6): the constitutive law."""
        return W @ self.pinv + self.xi0


def unloaded_length(xi0) -> float:
    """[m] the unloaded arc length |v| of the strain xi0 (6,), at least 1e-6: the scale of the
    wrenches (k_a L [N], k_a L^2 [N m]) every solve of it uses."""
    v0, v1, v2 = float(xi0[0]), float(xi0[1]), float(xi0[2])
    return max(math.sqrt(v0 * v0 + v1 * v1 + v2 * v2), 1e-6)


def _nodes(num: int) -> np.ndarray:
    """linspace(0, 1, num), read-only, made once per num."""
    s = _NODES.get(num)
    if s is None:
        s = _NODES[num] = np.linspace(0.0, 1.0, num)
        s.setflags(write=False)
    return s


def _pinv_of(arm) -> np.ndarray:
    """A^+ / k_a (6, 6) [1/N] of a single-section arm, made once per arm (kept with it)."""
    key = id(arm)
    hit = _PINV.get(key)
    if hit is None or hit[0] is not arm:
        if len(_PINV) > 256:
            _PINV.clear()
        hit = _PINV[key] = (arm, arm._A_pinv / arm.spec.muscle.axial_stiffness)
    return hit[1]


def _one_section(num: int):
    """The constant parts of a single section's chain (base, h, steps, links, link weight),
    made once per num (the compiled code never writes them)."""
    parts = _CHAIN_PARTS.get(num)
    if parts is None:
        parts = _CHAIN_PARTS[num] = (
            np.eye(4),
            np.array([1.0 / (num - 1)]),
            np.array([num - 1], dtype=np.int64),
            np.eye(4)[None].copy(),
            np.zeros((1, 3)),
        )
    return parts


_CHAIN_PARTS: dict[int, tuple] = {}
_NODES: dict[int, np.ndarray] = {}
_PINV: dict[int, tuple] = {}  # id(arm) -> (arm, its A^+ / k_a): the arm kept, so ids are not reused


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
