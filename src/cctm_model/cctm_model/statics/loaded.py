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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..arrays import real_array
from ..lie.se3 import (
    _exp_coefficients,
    adjoint,
    adjoint_inverse,
    se3_exp,
    se3_inverse,
    se3_log,
    skew,
    so3_exp,
)

__all__ = ["LoadedSolution", "solve_loaded", "interpolate_poses"]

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
        return (
            1.0 - t2 / 6.0 + t2 * t2 / 120.0,
            0.5 - t2 / 24.0 + t2 * t2 / 720.0,
            1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0,
        )
    t = math.sqrt(t2)
    st = math.sin(t)
    return st / t, (1.0 - math.cos(t)) / t2, (t - st) / (t2 * t)


def _integrate(W0, pinv, xi0, g_force, h, steps):
    """Shoot one (6,) base wrench to the tip: (steps + 1, 4, 4) poses, (steps + 1, 6) wrenches.
    The same midpoint step as :func:`_step`, written with Python floats (one state at a time,
    numpy's per-call overhead would dominate)."""
    # xi_j = xi0_j + sum_i W_i pinv_ij: one tuple (xi0_j, pinv_0j, ..., pinv_5j) per component
    cols = [(float(xi0[j]),) + tuple(float(x) for x in pinv[:, j]) for j in range(6)]
    grav = g_force is not None
    fx, fy, fz = (float(x) for x in g_force) if grav else (0.0, 0.0, 0.0)
    hh = 0.5 * h

    def rate(n0, n1, n2, m0, m1, m2, R):
        """W' = ad_xi^T W - R^T M g = [-w x n, -v x n - w x m] - [R^T M g, 0] at xi(W)."""
        v0, v1, v2, u0, u1, u2 = [
            x + n0 * a + n1 * b + n2 * c + m0 * d + m1 * e + m2 * f for x, a, b, c, d, e, f in cols
        ]
        r0, r1, r2 = u2 * n1 - u1 * n2, u0 * n2 - u2 * n0, u1 * n0 - u0 * n1
        if grav:
            r0 -= fx * R[0] + fy * R[3] + fz * R[6]
            r1 -= fx * R[1] + fy * R[4] + fz * R[7]
            r2 -= fx * R[2] + fy * R[5] + fz * R[8]
        return (v0, v1, v2, u0, u1, u2), (
            r0,
            r1,
            r2,
            v2 * n1 - v1 * n2 + u2 * m1 - u1 * m2,
            v0 * n2 - v2 * n0 + u0 * m2 - u2 * m0,
            v1 * n0 - v0 * n1 + u1 * m0 - u0 * m1,
        )

    def rot(R, w0, w1, w2, a, b):
        """R exp(w) with Rodrigues' coefficients a, b."""
        e0, e4, e8 = (
            1.0 - b * (w1 * w1 + w2 * w2),
            1.0 - b * (w0 * w0 + w2 * w2),
            1.0 - b * (w0 * w0 + w1 * w1),
        )
        s01, s02, s12 = b * w0 * w1, b * w0 * w2, b * w1 * w2
        e1, e3, e2, e6, e5, e7 = (
            s01 - a * w2,
            s01 + a * w2,
            s02 + a * w1,
            s02 - a * w1,
            s12 - a * w0,
            s12 + a * w0,
        )
        R0, R1, R2, R3, R4, R5, R6, R7, R8 = R
        return (
            R0 * e0 + R1 * e3 + R2 * e6,
            R0 * e1 + R1 * e4 + R2 * e7,
            R0 * e2 + R1 * e5 + R2 * e8,
            R3 * e0 + R4 * e3 + R5 * e6,
            R3 * e1 + R4 * e4 + R5 * e7,
            R3 * e2 + R4 * e5 + R5 * e8,
            R6 * e0 + R7 * e3 + R8 * e6,
            R6 * e1 + R7 * e4 + R8 * e7,
            R6 * e2 + R7 * e5 + R8 * e8,
        )

    R = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    px = py = pz = 0.0
    W = tuple(float(x) for x in W0)
    out = [R + (px, py, pz) + W]
    for _ in range(steps):
        n0, n1, n2, m0, m1, m2 = W
        xi, k1 = rate(n0, n1, n2, m0, m1, m2, R)
        R_mid = None
        if grav:
            w0, w1, w2 = hh * xi[3], hh * xi[4], hh * xi[5]
            a, b, _c = _exp_coeffs(w0 * w0 + w1 * w1 + w2 * w2)
            R_mid = rot(R, w0, w1, w2, a, b)
        xm, k2 = rate(
            n0 + hh * k1[0],
            n1 + hh * k1[1],
            n2 + hh * k1[2],
            m0 + hh * k1[3],
            m1 + hh * k1[4],
            m2 + hh * k1[5],
            R_mid,
        )
        W = (n0 + h * k2[0], n1 + h * k2[1], n2 + h * k2[2], m0 + h * k2[3], m1 + h * k2[4], m2 + h * k2[5])
        v0, v1, v2, w0, w1, w2 = [h * x for x in xm]
        a, b, c = _exp_coeffs(w0 * w0 + w1 * w1 + w2 * w2)
        # V v = v + b w x v + c w x (w x v)
        c0, c1, c2 = w1 * v2 - w2 * v1, w2 * v0 - w0 * v2, w0 * v1 - w1 * v0
        t0 = v0 + b * c0 + c * (w1 * c2 - w2 * c1)
        t1 = v1 + b * c1 + c * (w2 * c0 - w0 * c2)
        t2 = v2 + b * c2 + c * (w0 * c1 - w1 * c0)
        px += R[0] * t0 + R[1] * t1 + R[2] * t2
        py += R[3] * t0 + R[4] * t1 + R[5] * t2
        pz += R[6] * t0 + R[7] * t1 + R[8] * t2
        R = rot(R, w0, w1, w2, a, b)
        out.append(R + (px, py, pz) + W)
    out = np.array(out)  # one conversion: (steps + 1, 18) rows [R, p, W]
    poses = np.zeros((steps + 1, 4, 4))
    poses[:, :3, :3] = out[:, :9].reshape(-1, 3, 3)
    poses[:, :3, 3] = out[:, 9:12]
    poses[:, 3, 3] = 1.0
    return poses, out[:, 12:]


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
    num = int(num)
    if num < 2:
        raise ValueError(f"num must be >= 2, got {num}")
    gravity = _vector(gravity, 3, "gravity")
    tip = np.zeros(6) if tip_wrench is None else _vector(tip_wrench, 6, "tip_wrench")
    if (pressures is None) == (lengths is None):
        raise ValueError("give either pressures or lengths")
    given = real_array(
        pressures if lengths is None else lengths, "pressures" if lengths is None else "lengths"
    )
    if given.shape != (arm.n_actuators,):
        raise ValueError(
            f"{'pressures' if lengths is None else 'lengths'} must have shape ({arm.n_actuators},), got {given.shape}"
        )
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

    null = _null_directions(arm)
    if initial_wrench is None or null.shape[1]:
        # First guess: the wrenches that balance the loads on the unloaded arm (also what the
        # check for loads in an unconstrained direction looks at).
        rigid = arm.backbone_poses(xi0, num)
        distributed = np.zeros((num, 6))
        distributed[:, :3] = g_force @ rigid[:, :3, :3]
        tip_rigid = tip.copy()
        tip_rigid[:3] += tip_gravity @ rigid[-1, :3, :3]
        guess = static_wrenches(rigid, tip_rigid, distributed)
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

    it = 0
    best = None
    lin = None  # the linearisation the last step came from; chord steps reuse it
    ratio = 1.0  # error reduction of the last accepted step
    with np.errstate(all="ignore"):
        err, nominal = residual.evaluate(G, Wn)
        if not np.isfinite(err):
            return _failed(s, best, "the shooting diverged (non-finite state) from the first guess", it)
        while True:
            best = (err, G, Wn, xi_of)
            if err <= _TOLERANCE:
                return _solution(s, G, Wn, xi_of, True, f"converged in {it} iterations", it)
            if it == _MAX_ITERATIONS:
                break
            # A chord step (the previous linearisation, only the residual new) when at the last
            # step's rate of contraction two more would reach the tolerance: it costs half
            # a Newton step and is still exact at convergence, since the residual is. Otherwise
            # relinearise here (Newton's quadratic convergence beats a slowing chord).
            chord = lin is not None and err * ratio * ratio <= _TOLERANCE
            try:
                if chord:
                    step = residual.chord_step(lin, nominal)
                else:
                    lin, step = residual.newton_step(nominal)
            except np.linalg.LinAlgError:  # non-finite entries in the linearisation: a huge load
                return _failed(
                    s, best, f"the linearised system could not be solved after {it} iterations", it
                )
            if not np.all(np.isfinite(step)):
                return _failed(s, best, f"singular Jacobian after {it} iterations", it)
            full = np.abs(step).max()
            while True:  # try the step; halve it while it does not reduce the largest residual
                it += 1
                G1, W1 = _advance(G, Wn, step)
                err1, nominal1 = residual.evaluate(G1, W1)
                if err1 < err:
                    break
                if it == _MAX_ITERATIONS:
                    return _failed(
                        s,
                        best,
                        f"no convergence in {it} Newton iterations (residual {best[0]:.3g}, relative)",
                        it,
                    )
                if chord:
                    # The reused linearisation was too stale: a Newton step from here instead.
                    chord = False
                    try:
                        lin, step = residual.newton_step(nominal)
                    except np.linalg.LinAlgError:
                        return _failed(
                            s, best, f"the linearised system could not be solved after {it} iterations", it
                        )
                    if not np.all(np.isfinite(step)):
                        return _failed(s, best, f"singular Jacobian after {it} iterations", it)
                    full = np.abs(step).max()
                    continue
                # The full step overshot (or blew up): halve it, down to 1/1024.
                if np.abs(step).max() < 1e-3 * full:
                    return _failed(
                        s,
                        best,
                        f"no convergence in {it} Newton iterations (residual {best[0]:.3g}, relative)",
                        it,
                    )
                step = 0.5 * step
            ratio = err1 / err
            G, Wn, err, nominal = G1, W1, err1, nominal1
    return _failed(
        s, best, f"no convergence in {it} Newton iterations (residual {best[0]:.3g}, relative)", it
    )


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


# The batch code below runs a few times per solve on (num - 1) small matrices, where numpy's
# per-call overhead, not arithmetic, is the cost: so small matrices linear in a vector are
# built by one product with a constant map, and exp/log use polynomials for small angles.


def _linear_map(fn, n: int) -> np.ndarray:
    """(n, size) T with fn(x).ravel() == x @ T, for fn linear in an n-vector."""
    return np.stack([np.asarray(fn(e), dtype=float).ravel() for e in np.eye(n)])


_EYE3, _EYE6 = np.eye(3), np.eye(6)
_HAT = _linear_map(skew, 3)  # w -> hat(w)
_AD = _linear_map(lambda x: _ad_t(x[None])[0].T, 6)  # xi -> ad_xi = [[hat(w), hat(v)], [0, hat(w)]]
_ADT = _linear_map(lambda x: _ad_t(x[None])[0], 6)  # xi -> ad_xi^T
_B = _linear_map(lambda W: _b_op(W[None])[0], 6)  # W -> B(W)


def _log_entries(g):
    """sin(theta) axis (the antisymmetric part of R) and trace(R) of a (16,) flattened transform."""
    g = g.reshape(4, 4)
    return [
        0.5 * (g[2, 1] - g[1, 2]),
        0.5 * (g[0, 2] - g[2, 0]),
        0.5 * (g[1, 0] - g[0, 1]),
        g[0, 0] + g[1, 1] + g[2, 2],
    ]


_LOG_MAP = _linear_map(_log_entries, 16)
# Taylor coefficients in theta^2 of a = sin t / t, b = (1 - cos t) / t^2, c = (t - sin t) / t^3
_EXP_SERIES = np.array([[1.0 / math.factorial(2 * k + j) * (-1.0) ** k for j in (1, 2, 3)] for k in range(6)])
# theta / sin(theta) in sin(theta)^2 (the series of arcsin(s) / s)
_ASIN_SERIES = np.array([math.comb(2 * k, k) / (4.0**k * (2 * k + 1)) for k in range(5)])


def _coefficients(t2):
    """a, b, c (B,) as lie._exp_coefficients, from theta^2. Below 0.1 rad (every step's
    twist on a fine grid) a polynomial, exact to rounding (the first omitted term is below
    1e-21): one matrix product instead of a dozen numpy calls."""
    if t2.max() < 1e-2:  # False for NaN: the closed form then propagates it
        abc = np.power.outer(t2, np.arange(6)) @ _EXP_SERIES
        return abc[:, 0], abc[:, 1], abc[:, 2]
    return _exp_coefficients(np.sqrt(t2))


def _se3_exp(x):
    """lie.se3_exp for a (B, 6) batch of twists."""
    m = x.shape[0]
    w = x[:, 3:]
    Wh = (w @ _HAT).reshape(m, 3, 3)
    W2 = Wh @ Wh
    a, b, c = _coefficients(np.einsum("ij,ij->i", w, w))
    out = np.zeros((m, 4, 4))
    out[:, :3, :3] = _EYE3 + a[:, None, None] * Wh + b[:, None, None] * W2
    V = _EYE3 + b[:, None, None] * Wh + c[:, None, None] * W2
    out[:, :3, 3] = np.einsum("nij,nj->ni", V, x[:, :3])
    out[:, 3, 3] = 1.0
    return out


def _se3_log(g):
    """lie.se3_log for a (B, 4, 4) batch; a polynomial when every rotation is below 0.01 rad
    (the defects once Newton is near), exact to rounding there, else lie.se3_log."""
    m = g.shape[0]
    st = g.reshape(m, 16) @ _LOG_MAP
    s = st[:, :3]  # sin(theta) axis
    s2 = np.einsum("ij,ij->i", s, s)
    if not (s2.max() < 1e-4 and st[:, 3].min() > 1.0):  # trace > 1: theta < pi / 2
        return se3_log(g)
    f = np.power.outer(s2, np.arange(5)) @ _ASIN_SERIES  # theta / sin(theta)
    w = s * f[:, None]
    t2 = s2 * f * f
    e = 1.0 / 12.0 + t2 * (1.0 / 720.0 + t2 / 30240.0)  # V^-1 = I - W / 2 + e W^2, as lie.se3_log
    Wh = (w @ _HAT).reshape(m, 3, 3)
    V_inv = _EYE3 - 0.5 * Wh + e[:, None, None] * (Wh @ Wh)
    out = np.empty((m, 6))
    out[:, :3] = np.einsum("nij,nj->ni", V_inv, g[:, :3, 3])
    out[:, 3:] = w
    return out


def _se3_right_jacobian_times(x, X, length):
    """Jr(x) @ X for (B, 6) twists x and (B, 6, n) X, with Jr the right Jacobian of exp on
    SE(3), sum_k (-ad_x)^k / (k + 1)! (Horner form): g exp(x + dx) = g exp(x) exp(Jr(x) dx).
    A step's twist is small (~1/(num - 1) of the arm's), so few terms reach 1e-12 (counted
    from the largest twist, translations relative to ``length``); truncation only makes the
    Newton step inexact, never the residual."""
    size = float(np.abs(x[:, 3:]).max() + np.abs(x[:, :3]).max() / length) * 2.0  # >= |ad_x|
    terms = 1
    while terms < 20 and size ** (terms + 1) / math.factorial(terms + 2) > 1e-12:
        terms += 1
    ad = (x @ _AD).reshape(-1, 6, 6)
    Y = X
    for k in range(terms, 0, -1):
        Y = X - (ad @ Y) / (k + 1)
    return Y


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
        self.tip, self.tip_gravity, self.scale, self.length = tip, tip_gravity, scale, L
        # Residual normalisation: pose defects by L (translation) and 1 rad, wrenches by scale.
        self.norm = np.concatenate([[L, L, L, 1.0, 1.0, 1.0], scale])
        # The rate's wrench derivative N(W) = B(W) P + ad_xi^T (see linearise) is affine in W,
        # since xi = W P + xi0: N(W).ravel() = W @ TW + Tc.
        self.TW = (_B.reshape(6, 6, 6) @ pinv).reshape(6, 36) + pinv @ _ADT
        self.Tc = xi0 @ _ADT

    def evaluate(self, G, W):
        """Largest relative residual, and the nominal steps: (defect, r, phi, what
        :meth:`linearise` needs)."""
        pinv, xi0, gf, h = self.step_args
        m = G.shape[0] - 1
        hh = 0.5 * h
        G0, W0 = G[:-1], W[:-1]
        # The nominal step (as _step), keeping what its analytic linearisation needs.
        xi = W0 @ pinv + xi0
        R = G0[:, :3, :3]
        k1 = _rate(W0, xi, R, gf)
        rot = R_mid = None
        if gf is not None:  # the midpoint rotation R exp(u), u = h/2 w
            u = hh * xi[:, 3:]
            U = (u @ _HAT).reshape(m, 3, 3)
            U2 = U @ U
            a, b, c = _coefficients(np.einsum("ij,ij->i", u, u))
            E_u = _EYE3 + a[:, None, None] * U + b[:, None, None] * U2
            R_mid = R @ E_u
            rot = (R, E_u, R_mid, U, U2, b, c)
        Wm = W0 + hh * k1
        hxm = h * (Wm @ pinv + xi0)
        k2 = _rate(Wm, hxm / h, R_mid, gf)
        E = _se3_exp(hxm)
        defect = np.empty((m, 12))
        defect[:, :6] = _se3_log(se3_inverse(G[1:]) @ (G0 @ E))
        defect[:, 6:] = W0 + h * k2 - W[1:]
        phi = self.tip_gravity @ G[-1, :3, :3]  # R(1)^T m_tip g
        r = W[-1] - self.tip
        r[:3] -= phi
        err = max(float(np.abs(defect / self.norm).max()), float(np.abs(r / self.scale).max()))
        return err, (defect, r, phi, (W0, Wm, hxm, E, rot))

    def linearise(self, W0, Wm, hxm, E, rot):
        """(m, 12, 13) [Phi_k, 0]: d(defect_k) = Phi_k dx_k - dx_{k+1}, dx = [pose twist,
        wrench]; the last column is left for the defect (the forward sweep's affine part)."""
        m = W0.shape[0]
        pinv, _xi0, gf, h = self.step_args
        hh = 0.5 * h
        # Derivatives (column convention, dxi = P dW with P = pinv symmetric) of the rates:
        # d(ad_x^T W) = B(W) dx + ad_x^T dW, B(W) = [[0, hat(n)], [hat(n), hat(m)]], so
        # dk = N(W) dW with N(W) = B(W) P + ad_xi^T. Columns: the wrench W_k, then (with
        # gravity) the rotation dth of node k.
        Dk1 = (W0 @ self.TW + self.Tc).reshape(m, 6, 6)
        N2 = (Wm @ self.TW + self.Tc).reshape(m, 6, 6)
        Dwm = np.zeros((m, 6, 6 if gf is None else 9))  # d W_mid
        Dwm[:, :, :6] = _EYE6 + hh * Dk1
        if gf is not None:
            # Gravity: -R^T f and -R_mid^T f turn with the node's rotation dth and, through
            # R_mid = R exp(u), with u = h/2 w: d(R_mid^T f) = hat(R_mid^T f) (Jr(u) du + E_u^T dth).
            R, E_u, R_mid, U, U2, b, c = rot
            Dwm[:, :3, 6:] = -hh * ((gf @ R) @ _HAT).reshape(m, 3, 3)
            hat_fm = ((gf @ R_mid) @ _HAT).reshape(m, 3, 3)
        Dk2 = N2 @ Dwm
        if gf is not None:
            Dk2[:, :3, 6:] -= hat_fm @ np.swapaxes(E_u, 1, 2)
            Jr_u = _EYE3 - b[:, None, None] * U + c[:, None, None] * U2  # so(3) right Jacobian of u
            Dk2[:, :3, :6] -= (hat_fm @ Jr_u) @ (hh * pinv[3:])
        JD = h * _se3_right_jacobian_times(hxm, pinv @ Dwm, self.length)  # the step's pose
        A = np.zeros((m, 12, 13))  # (m, out, in)
        Rt = np.swapaxes(E[:, :3, :3], 1, 2)  # Ad of the inverse step: a pose change at node k
        A[:, :3, :3] = A[:, 3:6, 3:6] = Rt
        A[:, :3, 3:6] = -Rt @ (E[:, :3, 3] @ _HAT).reshape(m, 3, 3)
        A[:, :6, 6:12] = JD[:, :, :6]
        A[:, 6:, 6:12] = _EYE6 + h * Dk2[:, :, :6]
        if gf is not None:
            A[:, :6, 3:6] += JD[:, :, 6:]
            A[:, 6:, 3:6] = h * Dk2[:, :, 6:]
        return A

    def newton_step(self, nominal):
        """Linearise at ``nominal`` (from :meth:`evaluate`): the linearisation (for chord
        steps) and the (num, 12) corrections [pose twist, wrench] of the linearised equations."""
        defect, r, phi, args = nominal
        A = self.linearise(*args)
        A[:, :, 12] = defect
        m = A.shape[0]
        # dx_k = Z_k [dW_0; 1]: dx_0 = [0, dW_0], dx_{k+1} = Phi_k dx_k + defect_k; row 12
        # carries the 1, so each step is one (12, 13) @ (13, 7) product in place.
        Z = np.zeros((m + 1, 13, 7))
        Z[0, 6:12, :6] = _EYE6
        Z[:, 12, 6] = 1.0
        for a, z, z_next in zip(A, Z[:-1], Z[1:, :12]):
            np.matmul(a, z, out=z_next)
        # Tip: r + J dx_N = 0; the tip mass's body-frame weight turns with the tip frame.
        J = np.zeros((6, 12))
        J[:3, 3:6] = -skew(phi)
        J[:, 6:] = _EYE6
        JZ = J @ Z[-1, :12]
        # The base-wrench system in scaled units, pseudo-inverted once (min-norm for a
        # rank-deficient arm, as lstsq) so that chord steps reuse it.
        K = np.linalg.pinv(JZ[:, :6] * self.scale / self.scale[:, None], rcond=1e-12)
        Z = Z[:, :12]
        lin = (A, Z[:, :, :6], J, K)
        dW0 = (K @ (-(r + JZ[:, 6]) / self.scale)) * self.scale
        return lin, Z[:, :, :6] @ dW0 + Z[:, :, 6]

    def chord_step(self, lin, nominal):
        """The corrections with the linearisation of an earlier iterate and the residual of
        this one: only the defects' sweep is new."""
        A, Z, J, K = lin
        defect, r, _phi, _args = nominal
        A[:, :, 12] = defect
        z = np.zeros((A.shape[0] + 1, 13))
        z[:, 12] = 1.0
        for a, zk, z_next in zip(A, z[:-1], z[1:, :12]):
            np.matmul(a, zk, out=z_next)
        z = z[:, :12]
        dW0 = (K @ (-(r + J @ z[-1]) / self.scale)) * self.scale
        return Z @ dW0 + z


def _advance(G, W, step):
    """The nodes moved by (num, 12) corrections: g exp(d eta), W + dW."""
    return G @ _se3_exp(step[:, :6]), W + step[:, 6:]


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
