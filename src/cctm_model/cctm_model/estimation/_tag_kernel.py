"""The constant-twist tag residual and its exact Jacobian, compiled: what every iteration of a
tag fit evaluates (:class:`~.twist_problem.TwistProblem`).

For a tag at arc position s with mount g_m (its pose relative to the backbone frame there),
measured at Q = (Q_R, q) in the arm base frame, the residual of one twist xi = [v, w] is

    position:     p_tag - q,                    g_tag = exp(s xi) g_m
    orientation:  weight * log(Q_R^T R_tag)     (when orientations are fitted)

and its Jacobian follows from the product of exponentials: the tag moves by the body twist
Ad_{g_m}^-1 s Jr(s xi) dxi, so its position by R(s) [I, -m^] s Jr(s xi) dxi (m the mount's
translation) and its orientation residual by Jr(log E)^-1 R_m^T [0, I] s Jr(s xi) dxi.
Jr(s xi) = I + sum_k (-1)^k f_k(s t) s^k ad^k (k = 1..4, t = |w|; Barfoot's closed form, as
:func:`~cctm_model.lie.se3.se3_right_jacobians_along` has it), with the f_k's Taylor series
where s t < 0.5. The numpy forms in :mod:`cctm_model.lie` are the reference the tests hold
this to.

Why compiled: a fit runs tens of evaluations of 5-8 tags, each some hundred small 3 x 3 and
6 x 6 products; numpy spends ~200 us of call overhead on one, compiled it is ~5 us. numba
caches the code beside this file (``make build`` compiles it); without numba the same
functions run as plain Python, right but slow. The linear strain's Magnus steps
(:func:`linear_strain_poses`, what :mod:`.linear_strain` integrates) are here for the same
reason.

(Over 400 lines: the residual, the loop and the Magnus steps written out in scalars, which is
what makes them fast compiled; they share the exponential's coefficients.)
"""

from __future__ import annotations

import math

import numpy as np

from ..compiled import COMPILED, njit
from ..lie.se3 import _JR_SERIES

__all__ = ["COMPILED", "levenberg_marquardt", "linear_strain_poses", "tag_residuals", "warm_up"]

_SERIES = np.array(_JR_SERIES)  # (4, 13) Taylor coefficients in T of f_1 .. f_4
_SERIES_BELOW = 0.5  # s t below which the f_k are their series (their closed forms cancel)
_EXP_SERIES_BELOW = 0.5  # s t below which (T - sin T) / t^3 is its series


@njit(cache=True, error_model="numpy")
def _exp_coefficients(s, t):
    """a = sin(s t) / t, b = (1 - cos(s t)) / t^2, c = (s t - sin(s t)) / t^3 (their limits
    s, s^2 / 2, s^3 / 6 at t = 0)."""
    T = s * t
    if T < _EXP_SERIES_BELOW:
        T2 = T * T
        # sin T / T, 2 (1 - cos T) / T^2, 6 (T - sin T) / T^3 by their series to T^14
        sa = 1.0
        sb = 1.0
        sc = 1.0
        term_a = 1.0
        term_b = 1.0
        term_c = 1.0
        for k in range(1, 8):
            term_a *= -T2 / ((2 * k) * (2 * k + 1))
            term_b *= -T2 / ((2 * k + 1) * (2 * k + 2))
            term_c *= -T2 / ((2 * k + 2) * (2 * k + 3))
            sa += term_a
            sb += term_b
            sc += term_c
        return s * sa, 0.5 * s * s * sb, s * s * s / 6.0 * sc
    sT = math.sin(T)
    half = math.sin(0.5 * T)
    return sT / t, 2.0 * half * half / (t * t), (T - sT) / (t * t * t)


@njit(cache=True, error_model="numpy")
def _jr_coefficients(T, out):
    """f_1 .. f_4 of the right Jacobian at T = s t into out (4,)."""
    if T < _SERIES_BELOW:
        for k in range(4):
            acc = 0.0
            for j in range(_SERIES.shape[1] - 1, -1, -1):
                acc = acc * T + _SERIES[k, j]
            out[k] = acc
        return
    sn = math.sin(T)
    cs = math.cos(T)
    T2 = T * T
    out[0] = (4.0 - T * sn - 4.0 * cs) / (2.0 * T2)
    out[1] = (4.0 * T - 5.0 * sn + T * cs) / (2.0 * T2 * T)
    out[2] = (2.0 - T * sn - 2.0 * cs) / (2.0 * T2 * T2)
    out[3] = (2.0 * T - 3.0 * sn + T * cs) / (2.0 * T2 * T2 * T)


@njit(cache=True, error_model="numpy")
def _so3_log(R, out):
    """The rotation vector (angle in [0, pi]) of R (3, 3) into out (3,)."""
    ct = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    ct = min(max(ct, -1.0), 1.0)
    t = math.acos(ct)
    ax = 0.5 * (R[2, 1] - R[1, 2])
    ay = 0.5 * (R[0, 2] - R[2, 0])
    az = 0.5 * (R[1, 0] - R[0, 1])
    if t <= math.pi - 1e-3:
        k = 1.0 + t * t / 6.0 if t < 1e-4 else t / math.sin(t)
        out[0], out[1], out[2] = k * ax, k * ay, k * az
        return
    # near pi sin t ~ 0: the axis from the symmetric part, 2 u u^T - I + O(eps); its sign from
    # the (small) antisymmetric part
    best = 0
    for i in range(1, 3):
        if R[i, i] > R[best, best]:
            best = i
    u0 = 0.5 * (R[0, best] + R[best, 0])
    u1 = 0.5 * (R[1, best] + R[best, 1])
    u2 = 0.5 * (R[2, best] + R[best, 2])
    if best == 0:
        u0 -= ct
    elif best == 1:
        u1 -= ct
    else:
        u2 -= ct
    n = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    sign = 1.0 if u0 * ax + u1 * ay + u2 * az >= 0.0 else -1.0
    f = sign * t / n
    out[0], out[1], out[2] = f * u0, f * u1, f * u2


@njit(cache=True, error_model="numpy")
def tag_residuals(xi, s, mounts, q, rt, mask, weight, orientations, jacobian, r, J):
    """Residuals r (m,) and (``jacobian``) their Jacobian J (m, 6) of the tags of ``mask``
    at twist xi (6,) [m, rad per unit s]: per tag 3 position residuals [m], then, with
    ``orientations``, 3 weighted rotation residuals [m]. s (n,) arc positions, mounts (n, 4, 4),
    q (n, 3) measured positions, rt (n, 3, 3) measured rotations transposed, mask (n,) bool.
    Returns m, the rows written."""
    vx, vy, vz, wx, wy, wz = xi[0], xi[1], xi[2], xi[3], xi[4], xi[5]
    t = math.sqrt(wx * wx + wy * wy + wz * wz)
    W = np.array([[0.0, -wz, wy], [wz, 0.0, -wx], [-wy, wx, 0.0]])
    W2 = W @ W
    v = np.array([vx, vy, vz])
    Wv = W @ v
    W2v = W @ Wv
    if jacobian:
        A = np.zeros((6, 6))  # ad_xi
        A[:3, :3] = W
        A[3:, 3:] = W
        A[0, 4], A[0, 5], A[1, 3], A[1, 5], A[2, 3], A[2, 4] = -vz, vy, vz, -vx, -vy, vx
        A2 = A @ A
        A3 = A2 @ A
        A4 = A2 @ A2
    f = np.empty(4)
    R = np.empty((3, 3))
    p = np.empty(3)
    Rg = np.empty((3, 3))
    E = np.empty((3, 3))
    e = np.empty(3)
    Jr = np.empty((6, 6))
    P = np.empty((3, 6))
    stride = 6 if orientations else 3
    row = 0
    for i in range(s.size):
        if not mask[i]:
            continue
        si = s[i]
        a, b, c = _exp_coefficients(si, t)
        for u in range(3):
            for w in range(3):
                R[u, w] = a * W[u, w] + b * W2[u, w]
            R[u, u] += 1.0
            p[u] = si * v[u] + b * Wv[u] + c * W2v[u]
        M = mounts[i]
        for u in range(3):
            acc = p[u]
            for w in range(3):
                acc += R[u, w] * M[w, 3]
            r[row + u] = acc - q[i, u]
        if orientations:
            for u in range(3):
                for w in range(3):
                    Rg[u, w] = R[u, 0] * M[0, w] + R[u, 1] * M[1, w] + R[u, 2] * M[2, w]
            for u in range(3):
                for w in range(3):
                    E[u, w] = rt[i, u, 0] * Rg[0, w] + rt[i, u, 1] * Rg[1, w] + rt[i, u, 2] * Rg[2, w]
            _so3_log(E, e)
            for u in range(3):
                r[row + 3 + u] = weight * e[u]
        if jacobian:
            _jr_coefficients(si * t, f)
            c1, c2, c3, c4 = -f[0] * si, f[1] * si * si, -f[2] * si**3, f[3] * si**4
            for u in range(6):
                for w in range(6):
                    Jr[u, w] = si * (c1 * A[u, w] + c2 * A2[u, w] + c3 * A3[u, w] + c4 * A4[u, w])
                Jr[u, u] += si
            # P = [I, -m^] Jr: the mount point's body velocity
            mx, my, mz = M[0, 3], M[1, 3], M[2, 3]
            for w in range(6):
                P[0, w] = Jr[0, w] + mz * Jr[4, w] - my * Jr[5, w]
                P[1, w] = Jr[1, w] - mz * Jr[3, w] + mx * Jr[5, w]
                P[2, w] = Jr[2, w] + my * Jr[3, w] - mx * Jr[4, w]
            for u in range(3):
                for w in range(6):
                    J[row + u, w] = R[u, 0] * P[0, w] + R[u, 1] * P[1, w] + R[u, 2] * P[2, w]
            if orientations:
                # Jr(e)^-1 = I + E^/2 + g E^2, g = 1/t^2 - (1 + cos t) / (2 t sin t)
                te = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
                if te < 1e-4:
                    g = 1.0 / 12.0 + te * te / 720.0
                else:
                    g = 1.0 / (te * te) - (1.0 + math.cos(te)) / (2.0 * te * math.sin(te))
                H = np.array([[0.0, -e[2], e[1]], [e[2], 0.0, -e[0]], [-e[1], e[0], 0.0]])
                Ji = np.eye(3) + 0.5 * H + g * (H @ H)
                for u in range(3):  # Ji R_m^T [0, I] Jr, weighted
                    for w in range(6):
                        acc = 0.0
                        for k in range(3):
                            mk = Ji[u, 0] * M[k, 0] + Ji[u, 1] * M[k, 1] + Ji[u, 2] * M[k, 2]
                            acc += mk * Jr[3 + k, w]
                        J[row + 3 + u, w] = weight * acc
        row += stride
    return row


@njit(cache=True, error_model="numpy")
def _solve_in_place(A, b):
    """x with A x = b for a small dense A (Gaussian elimination, partial pivoting; A and b are
    overwritten); None when a pivot is exactly zero, where LAPACK's solve raises."""
    n = b.size
    for c in range(n):
        p = c
        for i in range(c + 1, n):
            if abs(A[i, c]) > abs(A[p, c]):
                p = i
        if A[p, c] == 0.0:
            return None
        if p != c:
            for j in range(n):
                A[c, j], A[p, j] = A[p, j], A[c, j]
            b[c], b[p] = b[p], b[c]
        for i in range(c + 1, n):
            f = A[i, c] / A[c, c]
            for j in range(c, n):
                A[i, j] -= f * A[c, j]
            b[i] -= f * b[c]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        acc = b[i]
        for j in range(i + 1, n):
            acc -= A[i, j] * x[j]
        x[i] = acc / A[i, i]
    return x


@njit(cache=True, error_model="numpy")
def _cost(r, scale):
    """0.5 r.r (scale <= 0) or scipy's soft_l1 cost sum scale^2 (sqrt(1 + (r / scale)^2) - 1)."""
    acc = 0.0
    if scale <= 0.0:
        for i in range(r.size):
            acc += r[i] * r[i]
        return 0.5 * acc
    for i in range(r.size):
        z = r[i] / scale
        acc += scale * scale * (math.sqrt(1.0 + z * z) - 1.0)
    return acc


@njit(cache=True, error_model="numpy")
def levenberg_marquardt(
    x, s, mounts, q, rt, mask, weight, orientations, scale, lo, hi, ftol, iterations, evaluations, r, J
):
    """Levenberg-Marquardt from the twist x (6,) on the tags of ``mask``: the algorithm of
    :func:`~.levenberg_marquardt.levenberg_marquardt` (which documents it), compiled for one constant
    twist. scale > 0: the soft_l1 cost of that scale [m] by reweighting; scale <= 0: plain
    least squares with the Dennis-Gay-Welsch secant term. r (m,), J (m, 6): the residuals and
    Jacobian at x on entry (the caller evaluates them); at most ``evaluations`` more (a
    budget spent is not converged). -> (converged, x, r, J, evaluations used) at the end."""
    n = 6
    m = r.size
    cost = _cost(r, scale)
    S = np.zeros((n, n))
    lam = 1e-6
    r1 = np.empty(m)
    J1 = np.empty((m, n))
    Jw = np.empty((m, n))
    rw = np.empty(m)
    used = 0
    for _ in range(iterations):
        if scale <= 0.0:
            Jw[:, :] = J
            rw[:] = r
        else:
            for i in range(m):
                z = r[i] / scale
                w = 1.0 / math.sqrt(math.sqrt(1.0 + z * z))
                rw[i] = w * r[i]
                for j in range(n):
                    Jw[i, j] = w * J[i, j]
        A = Jw.T @ Jw
        g = Jw.T @ rw
        top = 0.0
        for j in range(n):
            top = max(top, A[j, j])
        floor = 1e-12 * max(top, 1e-300)
        while True:
            M = A + S
            for j in range(n):
                M[j, j] += lam * max(A[j, j], floor)
            dx = _solve_in_place(M, -g)
            if dx is None:
                return False, x, r, J, used
            x1 = x + dx
            outside = False
            for j in range(n):
                if x1[j] < lo[j] or x1[j] > hi[j]:
                    outside = True
            if outside:
                S[:, :] = 0.0
                lam *= 10.0
                if lam > 1e8:
                    return False, x, r, J, used
                continue
            if used >= evaluations:
                return False, x, r, J, used
            used += 1
            tag_residuals(x1, s, mounts, q, rt, mask, weight, orientations, True, r1, J1)
            cost1 = _cost(r1, scale)
            if cost1 <= cost:
                break
            S[:, :] = 0.0
            lam *= 10.0
            if lam > 1e8:  # no decrease along any damped step: x is the minimum
                return np.abs(g).max() <= 1e-8 * (1.0 + cost), x, r, J, used
        # converged when the step moves no tag by more than 0.1 nm (J dx: the residuals' change)
        small = np.abs(dx).max() <= 1e-12 * (1.0 + np.abs(x).max()) or np.abs(J @ dx).max() <= 1e-10
        if scale <= 0.0:
            y = J1.T @ r1 - g
            y_sharp = (J1 - J).T @ r1
            ys = y @ dx
            if ys > 0.0:  # levenberg_marquardt.secant_update
                sSs = dx @ (S @ dx)
                if sSs != 0.0:
                    S = min(1.0, abs(dx @ y_sharp) / abs(sSs)) * S
                z = y_sharp - S @ dx
                S = S + (np.outer(z, y) + np.outer(y, z)) / ys - (z @ dx) * np.outer(y, y) / (ys * ys)
        gain = cost - cost1
        x = x1
        r, r1 = r1, r
        J, J1 = J1, J
        cost = cost1
        lam = max(lam / 10.0, 1e-12)
        if small or gain <= ftol * cost or cost == 0.0:
            return True, x, r, J, used
    return False, x, r, J, used


@njit(cache=True, error_model="numpy")
def _bracket_into(x, y, out):
    """out = [x, y] = ad_x y of twists [v, w] (6,): [w_x cross v_y + v_x cross w_y, w_x cross w_y]."""
    out[0] = x[4] * y[2] - x[5] * y[1] + x[1] * y[5] - x[2] * y[4]
    out[1] = x[5] * y[0] - x[3] * y[2] + x[2] * y[3] - x[0] * y[5]
    out[2] = x[3] * y[1] - x[4] * y[0] + x[0] * y[4] - x[1] * y[3]
    out[3] = x[4] * y[5] - x[5] * y[4]
    out[4] = x[5] * y[3] - x[3] * y[5]
    out[5] = x[3] * y[4] - x[4] * y[3]


@njit(cache=True, error_model="numpy")
def _exp_into(o, E):
    """E (4, 4) = exp(hat(o)) of the twist o (6,): R = I + a W + b W^2, p = v + b W v + c W^2 v."""
    vx, vy, vz, wx, wy, wz = o[0], o[1], o[2], o[3], o[4], o[5]
    a, b, c = _exp_coefficients(1.0, math.sqrt(wx * wx + wy * wy + wz * wz))
    xx, yy, zz, xy, xz, yz = wx * wx, wy * wy, wz * wz, wx * wy, wx * wz, wy * wz
    E[0, 0] = 1.0 - b * (yy + zz)
    E[0, 1] = -a * wz + b * xy
    E[0, 2] = a * wy + b * xz
    E[1, 0] = a * wz + b * xy
    E[1, 1] = 1.0 - b * (xx + zz)
    E[1, 2] = -a * wx + b * yz
    E[2, 0] = -a * wy + b * xz
    E[2, 1] = a * wx + b * yz
    E[2, 2] = 1.0 - b * (xx + yy)
    cx, cy, cz = wy * vz - wz * vy, wz * vx - wx * vz, wx * vy - wy * vx  # W v
    dx, dy, dz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx  # W^2 v
    E[0, 3] = vx + b * cx + c * dx
    E[1, 3] = vy + b * cy + c * dy
    E[2, 3] = vz + b * cz + c * dz
    E[3, 0], E[3, 1], E[3, 2], E[3, 3] = 0.0, 0.0, 0.0, 1.0


@njit(cache=True, error_model="numpy")
def _compose_into(A, B, out):
    """out = A B of two rigid transforms (4, 4) (the bottom rows [0, 0, 0, 1])."""
    for u in range(3):
        a0, a1, a2 = A[u, 0], A[u, 1], A[u, 2]
        for w in range(4):
            out[u, w] = a0 * B[0, w] + a1 * B[1, w] + a2 * B[2, w]
        out[u, 3] += A[u, 3]
    out[3, 0], out[3, 1], out[3, 2], out[3, 3] = 0.0, 0.0, 0.0, 1.0


@njit(cache=True, error_model="numpy")
def _magnus_step(xi0, xi1, c, xi1c, mid, length, sixth, out, tmp1, tmp2, tmp3):
    """Omega (6,) of one Magnus step of ``length`` centred at s = ``mid`` for the strain
    xi0 + s xi1: length m + length^3 / 12 c (c = [xi0, xi1]), and with ``sixth`` the h^5 terms
    - length^5 ([xi1, c] / 240 + [m, [m, c]] / 720) (see linear_strain.linear_strain_poses)."""
    for j in range(6):
        tmp1[j] = xi0[j] + mid * xi1[j]  # m
    l3 = length * length * length / 12.0
    for j in range(6):
        out[j] = length * tmp1[j] + l3 * c[j]
    if sixth:
        _bracket_into(tmp1, c, tmp2)
        _bracket_into(tmp1, tmp2, tmp3)  # [m, [m, c]]
        l5 = length**5
        for j in range(6):
            out[j] -= l5 * (xi1c[j] / 240.0 + tmp3[j] / 720.0)


@njit(cache=True, error_model="numpy")
def linear_strain_poses(X, s, n, sixth, out):
    """out (B, num, 4, 4): the backbone poses at s (num,) of the strains X (B, 12) =
    [xi_0, xi_1], by Magnus steps of 1 / n on the grid and one partial step from the grid
    point below each s (:func:`~.linear_strain.linear_strain_poses` documents the scheme)."""
    h = 1.0 / n
    num = s.size
    k = np.empty(num, dtype=np.int64)
    full = 0
    for i in range(num):
        k[i] = int(math.floor(s[i] * n))
        full = max(full, k[i])
    grid = np.empty((full + 1, 4, 4))
    E = np.empty((4, 4))
    omega = np.empty(6)
    c = np.empty(6)
    xi1c = np.empty(6)
    tmp1 = np.empty(6)
    tmp2 = np.empty(6)
    tmp3 = np.empty(6)
    for b in range(X.shape[0]):
        xi0 = X[b, :6]
        xi1 = X[b, 6:]
        _bracket_into(xi0, xi1, c)
        _bracket_into(xi1, c, xi1c)
        grid[0, :, :] = 0.0
        for j in range(4):
            grid[0, j, j] = 1.0
        for j in range(full):
            _magnus_step(xi0, xi1, c, xi1c, (j + 0.5) * h, h, sixth, omega, tmp1, tmp2, tmp3)
            _exp_into(omega, E)
            _compose_into(grid[j], E, grid[j + 1])
        for i in range(num):
            rest = s[i] - k[i] * h
            _magnus_step(xi0, xi1, c, xi1c, k[i] * h + 0.5 * rest, rest, sixth, omega, tmp1, tmp2, tmp3)
            _exp_into(omega, E)
            _compose_into(grid[k[i]], E, out[b, i])


def warm_up() -> None:
    """Compile (or load from numba's cache) every function here: ``make build`` calls it so
    that no fit waits for the compiler."""
    for sixth in (False, True):
        linear_strain_poses(np.zeros((1, 12)), np.array([0.5, 1.0]), 8, sixth, np.empty((1, 2, 4, 4)))
    n = 2
    mounts = np.tile(np.eye(4), (n, 1, 1))
    for orientations in (False, True):
        for jacobian in (False, True):
            tag_residuals(
                np.array([0.0, 0.0, 0.1, 0.0, 1.0, 0.0]), np.array([0.5, 1.0]), mounts,
                np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1)), np.ones(n, dtype=np.bool_), 0.5,
                orientations, jacobian, np.empty(6 * n), np.empty((6 * n, 6)),
            )  # fmt: skip
        m = (6 if orientations else 3) * n
        for scale in (-1.0, 0.01):
            levenberg_marquardt(
                np.array([0.0, 0.0, 0.1, 0.0, 1.0, 0.0]), np.array([0.5, 1.0]), mounts, np.zeros((n, 3)),
                np.tile(np.eye(3), (n, 1, 1)), np.ones(n, dtype=np.bool_), 0.5, orientations, scale,
                np.full(6, -np.inf), np.full(6, np.inf), 1e-10, 5, 10, np.ones(m), np.eye(m, 6),
            )  # fmt: skip
