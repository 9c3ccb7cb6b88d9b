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
SE(3) right Jacobian, a truncated series that is exact to rounding for small steps and only
slows Newton's convergence, never changes the solution, for large ones), and a forward sweep
reduces the linear system to the 6 base-wrench unknowns. A step that does not reduce the
largest residual is halved. At convergence the nodes are the single-shooting trajectory of
the same scheme to the tolerance. The first guess is the unloaded arm with the wrenches its
loads need on it; a given ``initial_wrench`` (warm start) is shot once from the base to make
the first trajectory (with Python floats, about half a Newton iteration's cost), which
takes no iteration when the wrench is already the solution.

A rank-deficient A has twist directions N with no stiffness; since N^T D = 0 too, every
equilibrium has N^T W(s) = 0. Loads that would need a wrench there (checked on the unloaded
arm) are a ValueError.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .arrays import real_array
from .lie import _exp_coefficients, adjoint, adjoint_inverse, se3_exp, se3_inverse, se3_log, skew, so3_exp

__all__ = ["LoadedSolution", "solve_loaded"]

_MAX_ITERATIONS = 30
# Largest residual (tip load and step defects), relative to k_a L [N] and k_a L^2 [N m] for
# wrenches, L [m] for translations and 1 rad for rotations.
_TOLERANCE = 1e-10
_SMALL_ANGLE2 = 1e-8  # lie._SMALL_ANGLE squared: where the exp coefficients switch to Taylor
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


def _ad_tensor() -> np.ndarray:
    """C (36, 6) with (xi outer W).reshape(36) @ C = ad_xi^T W for twists xi = [v, w] and
    wrenches W: the bilinear rate term as one matrix product."""
    T = np.zeros((6, 6, 6))  # T[j] = ad of the j-th unit twist
    eps = np.zeros((3, 3, 3))  # Levi-Civita: hat(a)[j, k] = -eps[i, j, k] a_i
    eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1.0
    eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1.0
    hat = -eps
    T[3:, :3, :3] = hat  # w -> top-left
    T[3:, 3:, 3:] = hat  # w -> bottom-right
    T[:3, :3, 3:] = hat  # v -> top-right
    return T.reshape(36, 6)  # (ad^T W)_c = sum_{j, r} xi_j W_r T[j, r, c]


_AD_T = _ad_tensor()


def _rate(W, xi, R, g_force):
    """W' = ad_xi^T W - F_ext for (B, 6) wrenches and strains, (B, 3, 3) rotations."""
    dW = (xi[:, :, None] * W[:, None, :]).reshape(-1, 36) @ _AD_T
    if g_force is not None:
        dW[:, :3] -= g_force @ R  # - f, f = R^T M g
    return dW


def _step(g, W, pinv, xi0, g_force, h):
    """One midpoint step of (B, 4, 4) poses and (B, 6) wrenches: g_{k+1} = g_k exp(h
    xi_{k+1/2}), W_{k+1} = W_k + h W'(W_{k+1/2}, R_{k+1/2}). ``g_force`` (3,) M g [N] in the
    base frame, or None without gravity (then the midpoint rotation is not needed)."""
    xi = W @ pinv + xi0
    R = g[:, :3, :3]
    k1 = _rate(W, xi, R, g_force)
    R_mid = None if g_force is None else R @ so3_exp(0.5 * h * xi[:, 3:])
    W_mid = W + 0.5 * h * k1
    xi_mid = W_mid @ pinv + xi0
    k2 = _rate(W_mid, xi_mid, R_mid, g_force)
    return g @ se3_exp(h * xi_mid), W + h * k2


def _exp_coeffs(t2):
    """Scalar a, b, c of the closed-form exponential (lie._exp_coefficients) from theta^2."""
    if t2 < _SMALL_ANGLE2:
        return (1.0 - t2 / 6.0 + t2 * t2 / 120.0, 0.5 - t2 / 24.0 + t2 * t2 / 720.0,
                1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0)
    t = math.sqrt(t2)
    st = math.sin(t)
    return st / t, (1.0 - math.cos(t)) / t2, (t - st) / (t2 * t)


def _integrate(W0, pinv, xi0, g_force, h, steps):
    """Shoot one (6,) base wrench to the tip: (steps + 1, 4, 4) poses, (steps + 1, 6) wrenches.
    The same midpoint step as :func:`_step`, written with Python floats (one state at a time,
    numpy's per-call overhead would dominate)."""
    P = [tuple(float(x) for x in row) for row in pinv]
    x0 = tuple(float(x) for x in xi0)
    fx, fy, fz = (0.0, 0.0, 0.0) if g_force is None else (float(g_force[0]), float(g_force[1]), float(g_force[2]))
    grav = g_force is not None
    hh = 0.5 * h
    R = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    px = py = pz = 0.0
    W = [float(x) for x in W0]
    out_R = [R]
    out_p = [(0.0, 0.0, 0.0)]
    out_W = [tuple(W)]

    def xi_of(W):
        w0, w1, w2, w3, w4, w5 = W
        return [w0 * P[0][j] + w1 * P[1][j] + w2 * P[2][j] + w3 * P[3][j] + w4 * P[4][j] + w5 * P[5][j] + x0[j]
                for j in range(6)]

    def rate(W, xi, R):
        n0, n1, n2, m0, m1, m2 = W
        v0, v1, v2, u0, u1, u2 = xi
        # ad_xi^T W = [-w x n, -v x n - w x m]
        r0 = -(u1 * n2 - u2 * n1)
        r1 = -(u2 * n0 - u0 * n2)
        r2 = -(u0 * n1 - u1 * n0)
        r3 = -(v1 * n2 - v2 * n1) - (u1 * m2 - u2 * m1)
        r4 = -(v2 * n0 - v0 * n2) - (u2 * m0 - u0 * m2)
        r5 = -(v0 * n1 - v1 * n0) - (u0 * m1 - u1 * m0)
        if grav:  # - R^T M g
            r0 -= fx * R[0] + fy * R[3] + fz * R[6]
            r1 -= fx * R[1] + fy * R[4] + fz * R[7]
            r2 -= fx * R[2] + fy * R[5] + fz * R[8]
        return (r0, r1, r2, r3, r4, r5)

    def rot(R, w0, w1, w2, a, b):
        """R exp(w) with Rodrigues' coefficients a, b."""
        E = (1.0 - b * (w1 * w1 + w2 * w2), b * w0 * w1 - a * w2, b * w0 * w2 + a * w1,
             b * w0 * w1 + a * w2, 1.0 - b * (w0 * w0 + w2 * w2), b * w1 * w2 - a * w0,
             b * w0 * w2 - a * w1, b * w1 * w2 + a * w0, 1.0 - b * (w0 * w0 + w1 * w1))
        return [R[0] * E[0] + R[1] * E[3] + R[2] * E[6], R[0] * E[1] + R[1] * E[4] + R[2] * E[7], R[0] * E[2] + R[1] * E[5] + R[2] * E[8],
                R[3] * E[0] + R[4] * E[3] + R[5] * E[6], R[3] * E[1] + R[4] * E[4] + R[5] * E[7], R[3] * E[2] + R[4] * E[5] + R[5] * E[8],
                R[6] * E[0] + R[7] * E[3] + R[8] * E[6], R[6] * E[1] + R[7] * E[4] + R[8] * E[7], R[6] * E[2] + R[7] * E[5] + R[8] * E[8]]

    for _ in range(steps):
        xi = xi_of(W)
        k1 = rate(W, xi, R)
        if grav:
            w0, w1, w2 = hh * xi[3], hh * xi[4], hh * xi[5]
            a, b, _c = _exp_coeffs(w0 * w0 + w1 * w1 + w2 * w2)
            R_mid = rot(R, w0, w1, w2, a, b)
        else:
            R_mid = None
        Wm = [W[i] + hh * k1[i] for i in range(6)]
        xm = xi_of(Wm)
        k2 = rate(Wm, xm, R_mid)
        W = [W[i] + h * k2[i] for i in range(6)]
        v0, v1, v2, w0, w1, w2 = (h * x for x in xm)
        a, b, c = _exp_coeffs(w0 * w0 + w1 * w1 + w2 * w2)
        # V v = v + b w x v + c w x (w x v)
        c0, c1, c2 = w1 * v2 - w2 * v1, w2 * v0 - w0 * v2, w0 * v1 - w1 * v0
        d0, d1, d2 = w1 * c2 - w2 * c1, w2 * c0 - w0 * c2, w0 * c1 - w1 * c0
        t0, t1, t2 = v0 + b * c0 + c * d0, v1 + b * c1 + c * d1, v2 + b * c2 + c * d2
        px, py, pz = (px + R[0] * t0 + R[1] * t1 + R[2] * t2, py + R[3] * t0 + R[4] * t1 + R[5] * t2,
                      pz + R[6] * t0 + R[7] * t1 + R[8] * t2)
        R = rot(R, w0, w1, w2, a, b)
        out_R.append(R)
        out_p.append((px, py, pz))
        out_W.append(tuple(W))
    poses = np.zeros((steps + 1, 4, 4))
    poses[:, :3, :3] = np.array(out_R).reshape(-1, 3, 3)
    poses[:, :3, 3] = out_p
    poses[:, 3, 3] = 1.0
    return poses, np.array(out_W)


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


def solve_loaded(arm, pressures=None, *, lengths=None, gravity=(0.0, 0.0, 0.0), tip_wrench=None, num: int = 50,
                 initial_wrench=None) -> LoadedSolution:
    """Static equilibrium of ``arm`` (an ArmModel) at gauge ``pressures`` (n,) [Pa] (or at
    free ``lengths`` (n,) [m] directly, e.g. a simulated arm's with scatter and hysteresis) under
    ``gravity`` (3,) [m/s^2] in the base frame (on the arm's mass and tip mass) and a
    ``tip_wrench`` (6,) [N, N m] (force then moment) in the tip frame; ``num`` >= 2 nodes.
    ``initial_wrench``: (6,) base wrench to start from (a previous solution's wrenches[0]).
    ValueError for invalid inputs or loads in an unconstrained direction; a Newton
    iteration that does not converge returns converged=False with the reason."""
    num = int(num)
    if num < 2:
        raise ValueError(f"num must be >= 2, got {num}")
    gravity = _vector(gravity, 3, "gravity")
    tip = np.zeros(6) if tip_wrench is None else _vector(tip_wrench, 6, "tip_wrench")
    if (pressures is None) == (lengths is None):
        raise ValueError("give either pressures or lengths")
    given = real_array(pressures if lengths is None else lengths, "pressures" if lengths is None else "lengths")
    if given.shape != (arm.n_actuators,):
        raise ValueError(f"{'pressures' if lengths is None else 'lengths'} must have shape ({arm.n_actuators},), got {given.shape}")
    # ValueError for NaN, or for pressures out of range
    xi0 = arm.equilibrium_twist(given) if lengths is None else arm.twist_from_lengths(given)
    spec = arm.spec
    k_a = spec.muscle.axial_stiffness
    g_force = spec.mass * gravity  # [N], per unit s
    tip_gravity = spec.tip_mass * gravity
    s = np.linspace(0.0, 1.0, num)
    h = 1.0 / (num - 1)

    # Wrench scales: forces by k_a L, moments by k_a L^2 (L the unloaded arc length).
    L = max(float(np.linalg.norm(xi0[:3])), 1e-6)
    scale = k_a * L * np.array([1.0, 1.0, 1.0, L, L, L])
    pinv = arm._A_pinv / k_a  # A^+ symmetric: xi^T = W^T A^+ / k_a + xi0^T
    gf = g_force if np.any(g_force) else None

    def xi_of(W):
        return W @ pinv + xi0

    # First guess: the wrenches that balance the loads on the unloaded arm.
    rigid = arm.backbone_poses(xi0, num)
    distributed = np.zeros((num, 6))
    distributed[:, :3] = g_force @ rigid[:, :3, :3]
    tip_rigid = tip.copy()
    tip_rigid[:3] += tip_gravity @ rigid[-1, :3, :3]
    guess = static_wrenches(rigid, tip_rigid, distributed)
    null = _null_directions(arm)
    if null.shape[1]:
        load_scale = np.abs(guess).max() / L + np.abs(guess[:, :3]).max() + 1e-300
        leak = np.abs(guess @ null).max() / load_scale
        if leak > _NULL_TOLERANCE:
            raise ValueError(
                f"arm {arm.name!r}: the loads need a wrench in the unconstrained direction(s) "
                f"{', '.join(arm.unconstrained_directions)}, which the arm cannot resist "
                f"(relative size {leak:.3g})"
            )
    if initial_wrench is None:
        G, Wn = rigid, guess
    else:
        # A warm start gives only the base wrench: one shot makes the whole trajectory, which
        # is already the solution when the wrench is (then no Newton step is taken).
        G, Wn = _integrate(_vector(initial_wrench, 6, "initial_wrench"), pinv, xi0, gf, h, num - 1)
    residual = _Residual(pinv, xi0, gf, h, tip, tip_gravity, scale, L)

    best, last = None, None  # last: (G, W, step, err, full step size) of the last accepted iterate
    with np.errstate(all="ignore"):
        for it in range(_MAX_ITERATIONS + 1):
            err, lin = residual(G, Wn)
            if last is not None and not err < last[3]:
                # The full step overshot (or blew up): halve it, down to 1/1024.
                G_prev, W_prev, step, err_prev, full = last
                if np.abs(step).max() < 1e-3 * full or it == _MAX_ITERATIONS:
                    break
                step = 0.5 * step
                last = (G_prev, W_prev, step, err_prev, full)
                G, Wn = _advance(G_prev, W_prev, step)
                continue
            if not np.isfinite(err):
                return _failed(s, best, "the shooting diverged (non-finite state) from the first guess", it)
            best = (err, G, Wn, xi_of)
            if err <= _TOLERANCE:
                return _solution(s, G, Wn, xi_of, True, f"converged in {it} iterations", it)
            try:
                step = residual.newton_step(*lin)
            except np.linalg.LinAlgError:  # non-finite entries in the linearisation: a huge load
                return _failed(s, best, f"the linearised system could not be solved after {it} iterations", it)
            if not np.all(np.isfinite(step)):
                return _failed(s, best, f"singular Jacobian after {it} iterations", it)
            last = (G, Wn, step, err, np.abs(step).max())
            G, Wn = _advance(G, Wn, step)
    return _failed(s, best, f"no convergence in {it} Newton iterations (residual {best[0]:.3g}, relative)", it)


def _b_op(W):
    """(B, 6, 6) B(W) with ad_x^T W = B(W) x: [[0, hat(n)], [hat(n), hat(m)]]."""
    out = np.zeros((W.shape[0], 6, 6))
    hn = skew(W[:, :3])
    out[:, :3, 3:] = hn
    out[:, 3:, :3] = hn
    out[:, 3:, 3:] = skew(W[:, 3:])
    return out


def _ad_t(xi):
    """(B, 6, 6) ad_xi^T = [[-hat(w), 0], [-hat(v), -hat(w)]]."""
    out = np.zeros((xi.shape[0], 6, 6))
    hw = skew(xi[:, 3:])
    out[:, :3, :3] = -hw
    out[:, 3:, 3:] = -hw
    out[:, 3:, :3] = -skew(xi[:, :3])
    return out


def _so3_right_jacobian(u):
    """(B, 3, 3) Jr(u) = I - b hat(u) + c hat(u)^2: R exp(u + du) = R exp(u) exp(Jr(u) du)."""
    _a, b, c = _exp_coefficients(np.linalg.norm(u, axis=-1))
    U = skew(u)
    return np.eye(3) - b[:, None, None] * U + c[:, None, None] * (U @ U)


_JR_TERMS = 8


def _se3_right_jacobian(xi):
    """(B, 6, 6) right Jacobian of exp on SE(3), sum_k (-ad_xi)^k / (k + 1)! (Horner form):
    g exp(xi + dxi) = g exp(xi) exp(Jr(xi) dxi). A step's twist is small, so the series
    converges fast (a step's twist is ~1/(num - 1) of the arm's); truncation only makes the
    Newton step inexact, never the residual."""
    ad = np.swapaxes(_ad_t(xi), 1, 2)  # ad_xi = [[hat(w), hat(v)], [0, hat(w)]]
    eye = np.eye(6)
    J = eye + ad * (-1.0 / (_JR_TERMS + 1))
    for k in range(_JR_TERMS - 1, 0, -1):
        J = eye - (ad @ J) / (k + 1)
    return J


class _Residual:
    """Multiple shooting over every step: the unknowns are the poses and wrenches at all
    nodes (g_0 = identity fixed), the equations are the ``num`` - 1 midpoint steps (defect
    between node k + 1 and the step from node k) and the tip load. Each step is linearised
    analytically, all steps in one batch, so an iteration costs a few numpy calls on
    (num - 1) x 13 states instead of a Python loop over the steps; the linear system is then
    reduced to the 6 base-wrench unknowns by a forward sweep. At convergence the nodes are
    the single-shooting trajectory of the same scheme (the defects are below tolerance)."""

    def __init__(self, pinv, xi0, g_force, h, tip, tip_gravity, scale, L):
        self.step_args = (pinv, xi0, g_force, h)
        self.tip, self.tip_gravity, self.scale = tip, tip_gravity, scale
        # Residual normalisation: pose defects by L (translation) and 1 rad, wrenches by scale.
        self.norm = np.concatenate([[L, L, L, 1.0, 1.0, 1.0], scale])

    def __call__(self, G, W):
        """Largest relative residual and what newton_step needs."""
        m = G.shape[0] - 1
        pinv, xi0, gf, h = self.step_args
        hh = 0.5 * h
        G0, W0 = G[:-1], W[:-1]
        # The nominal step (as _step), keeping what its analytic linearisation needs.
        xi = W0 @ pinv + xi0
        R = G0[:, :3, :3]
        k1 = _rate(W0, xi, R, gf)
        if gf is not None:
            u = hh * xi[:, 3:]
            E_u = so3_exp(u)
            R_mid = R @ E_u
        Wm = W0 + hh * k1
        xm = Wm @ pinv + xi0
        k2 = _rate(Wm, xm, None if gf is None else R_mid, gf)
        W1 = W0 + h * k2
        g1 = G0 @ se3_exp(h * xm)
        inv = se3_inverse(g1)
        # Derivatives (column convention, dxi = P dW with P = pinv symmetric) of the rates:
        # d(ad_x^T W) = B(W) dx + ad_x^T dW, B(W) = [[0, hat(n)], [hat(n), hat(m)]].
        eye6 = np.eye(6)
        Dk1 = _b_op(W0) @ pinv + _ad_t(xi)
        Dwm = eye6 + hh * Dk1
        Dxm = pinv @ Dwm
        Dk2 = _b_op(Wm) @ Dxm + _ad_t(xm) @ Dwm
        Phi = np.zeros((m, 12, 12))  # (m, out, in)
        Phi[:, :6, :6] = adjoint(inv @ G0)  # Ad of the inverse step: a pose change at node k
        if gf is not None:
            # Gravity: -R^T f and -R_mid^T f turn with the node's rotation dth and, through
            # R_mid = R exp(u), with u = h/2 w: d(R_mid^T f) = hat(R_mid^T f) (Jr(u) du + E_u^T dth).
            f1 = gf @ R
            fm = gf @ R_mid
            hat_fm = skew(fm)
            Dk1_th = np.zeros((m, 6, 3))
            Dk1_th[:, :3] = -skew(f1)
            Dwm_th = hh * Dk1_th
            Dxm_th = pinv @ Dwm_th
            Dk2_th = _b_op(Wm) @ Dxm_th + _ad_t(xm) @ Dwm_th
            Dk2_th[:, :3] -= hat_fm @ np.swapaxes(E_u, 1, 2)
            Dk2[:, :3] -= (hat_fm @ _so3_right_jacobian(u)) @ (hh * pinv[3:])
            Jr = _se3_right_jacobian(h * xm)
            Phi[:, :6, 3:6] += h * (Jr @ Dxm_th)
            Phi[:, 6:, 3:6] = h * Dk2_th
        else:
            Jr = _se3_right_jacobian(h * xm)
        Phi[:, :6, 6:] = h * (Jr @ Dxm)
        Phi[:, 6:, 6:] = eye6 + h * Dk2
        g1 = g1[:, None]
        W1 = W1[:, None]
        defect = np.concatenate([se3_log(se3_inverse(G[1:]) @ g1[:, 0]), W1[:, 0] - W[1:]], axis=-1)
        phi = self.tip_gravity @ G[-1, :3, :3]  # R(1)^T m_tip g
        tip_load = self.tip.copy()
        tip_load[:3] += phi
        r = W[-1] - tip_load
        err = max(float(np.abs(defect / self.norm).max()), float(np.abs(r / self.scale).max()))
        return err, (Phi, defect, r, phi)

    def newton_step(self, Phi, defect, r, phi):
        """(num, 12) corrections [pose twist, wrench] of the linearised equations."""
        m = Phi.shape[0]
        # dx_k = Z_k [dW_0; 1]: dx_0 = [0, dW_0], dx_{k+1} = Phi_k dx_k + defect_k.
        Z = np.zeros((m + 1, 12, 7))
        Z[0, 6:, :6] = np.eye(6)
        for k in range(m):
            Z[k + 1] = Phi[k] @ Z[k]
            Z[k + 1, :, 6] += defect[k]
        # Tip: r + J dx_N = 0; the tip mass's body-frame weight turns with the tip frame.
        J = np.zeros((6, 12))
        J[:3, 3:6] = -skew(phi)
        J[:, 6:] = np.eye(6)
        JZ = J @ Z[-1]
        dW0 = np.linalg.lstsq(JZ[:, :6] * self.scale / self.scale[:, None], -(r + JZ[:, 6]) / self.scale, rcond=1e-12)[0] * self.scale
        return Z @ np.append(dW0, 1.0)


def _advance(G, W, step):
    """The nodes moved by (num, 12) corrections: g exp(d eta), W + dW."""
    return G @ se3_exp(step[:, :6]), W + step[:, 6:]


def _solution(s, G, W, xi_of, converged, message, iterations) -> LoadedSolution:
    return LoadedSolution(s, G, xi_of(W), W, converged, message, iterations)


def _failed(s, best, message, iterations) -> LoadedSolution:
    """converged=False with the best iterate seen (NaN arrays if none was finite)."""
    if best is None:
        num = s.size
        nan = np.full((num, 6), np.nan)
        return LoadedSolution(s, np.full((num, 4, 4), np.nan), nan, nan.copy(), False, message, iterations)
    _, G, W, xi_of = best
    return _solution(s, G, W, xi_of, False, message, iterations)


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
