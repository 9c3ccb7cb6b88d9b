"""The fourth-order shot of the loaded rod: a Runge-Kutta-Munthe-Kaas step (classical RK4
tableau) on SE(3) x R^6, with its exact derivative in the base wrench, compiled.

The state is the pose g and the body wrench W; per unit s, g' = g xi(W) and W' = ad_xi^T W
- [R^T f, 0] (see :mod:`cctm_model.statics.loaded`). One step of length h from (g, W):

    u_1 = 0,  u_2 = kt_1 / 2,  u_3 = kt_2 / 2,  u_4 = kt_3
    g_i = g exp(u_i),  W_i = W + h sum_j a_ij W'_j,  k_i = h xi(W_i)
    kt_i = dexpinv(u_i, k_i) = k_i + [u_i, k_i] / 2 + [u_i, [u_i, k_i]] / 12
    g <- g exp((kt_1 + 2 kt_2 + 2 kt_3 + kt_4) / 6),  W <- W + h (W'_1 + 2 W'_2 + 2 W'_3 + W'_4) / 6

(g' = g xi is the body form, whence the + sign of the first commutator; truncating dexpinv
after the second term keeps order 4, Munthe-Kaas 1999.) A constant strain makes every
commutator vanish and the step exp(h xi): the unloaded arm is exact to rounding.

Only the rotation of g enters the wrench's rate (through gravity), so the derivative
carried along is that of (R, W): per direction, the rotation's right-trivialised change
dth (R -> R exp(dth)) and dW; the translation is integrated for the poses only. The
derivative is the chain rule of the discrete step (not the continuous variational
equations), so Newton's Jacobian is exact for the scheme.

Sections in series (multi-section arms): at a section boundary the pose moves by the link
L and the wrench with it, W_next(0) = Ad_L^T W(1) - [R_b^T m_link g, 0] (the link's mass a
point load at the next section's base, whose rotation is R_b).

Why compiled: one solve is some 50 steps x 4 stages of 6 x 6 algebra, sequential along the
arm; in numpy each of its hundreds of small operations would cost a call's overhead (the
old batched midpoint scheme took 1 to 2 ms a solve), compiled it is tens of microseconds.
numba caches the compiled code beside this file (``make build`` compiles it once); without
numba the same functions run as plain Python, right but some 100x slower.

(Over 400 lines: the step, its derivative and the Newton loop written out in scalars, which
is what makes them fast compiled; split, numba would inline them back together.)
"""

from __future__ import annotations

import math

import numpy as np

from ..compiled import COMPILED, njit

__all__ = ["COMPILED", "newton", "shoot", "tip_residual", "warm_up"]

_SMALL = 1e-8  # theta^2 below which the exp coefficients are their Taylor polynomials


@njit(cache=True, inline="always", error_model="numpy")
def _coeffs(t2):
    """a = sin t / t, b = (1 - cos t) / t^2, c = (t - sin t) / t^3 from t^2."""
    if t2 < _SMALL:
        return (
            1.0 - t2 / 6.0 + t2 * t2 / 120.0,
            0.5 - t2 / 24.0 + t2 * t2 / 720.0,
            1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0,
        )
    t = math.sqrt(t2)
    st = math.sin(t)
    return st / t, (1.0 - math.cos(t)) / t2, (t - st) / (t2 * t)


@njit(cache=True, inline="always", error_model="numpy")
def _rotation(w, E):
    """E = exp(hat(w)) (3, 3); returns the coefficients (a, b, c)."""
    w0, w1, w2 = w[0], w[1], w[2]
    a, b, c = _coeffs(w0 * w0 + w1 * w1 + w2 * w2)
    E[0, 0] = 1.0 - b * (w1 * w1 + w2 * w2)
    E[1, 1] = 1.0 - b * (w0 * w0 + w2 * w2)
    E[2, 2] = 1.0 - b * (w0 * w0 + w1 * w1)
    s01, s02, s12 = b * w0 * w1, b * w0 * w2, b * w1 * w2
    E[0, 1], E[1, 0] = s01 - a * w2, s01 + a * w2
    E[0, 2], E[2, 0] = s02 + a * w1, s02 - a * w1
    E[1, 2], E[2, 1] = s12 - a * w0, s12 + a * w0
    return a, b, c


@njit(cache=True, inline="always", error_model="numpy")
def _matmul3(A, B, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@njit(cache=True, inline="always", error_model="numpy")
def _turn_tangent(E, b, c, w, dth, dw, nd, out):
    """out = E^T dth + Jr(w) dw for each of nd columns: the change of R exp(w) from the
    changes dth of R and dw of w (rows 3:6 of the twist changes dw (6, nd)); Jr(w) = I -
    b hat(w) + c hat(w)^2."""
    w0, w1, w2 = w[0], w[1], w[2]
    for k in range(nd):
        x0, x1, x2 = dw[3, k], dw[4, k], dw[5, k]
        c0, c1, c2 = w1 * x2 - w2 * x1, w2 * x0 - w0 * x2, w0 * x1 - w1 * x0  # w x dw
        cc0, cc1, cc2 = w1 * c2 - w2 * c1, w2 * c0 - w0 * c2, w0 * c1 - w1 * c0
        t0, t1, t2 = dth[0, k], dth[1, k], dth[2, k]
        out[0, k] = E[0, 0] * t0 + E[1, 0] * t1 + E[2, 0] * t2 + x0 - b * c0 + c * cc0
        out[1, k] = E[0, 1] * t0 + E[1, 1] * t1 + E[2, 1] * t2 + x1 - b * c1 + c * cc1
        out[2, k] = E[0, 2] * t0 + E[1, 2] * t1 + E[2, 2] * t2 + x2 - b * c2 + c * cc2


@njit(cache=True, inline="always", error_model="numpy")
def _rate(P, xi0, fg, R, W, dth, dW, dx0, nd, xi, Wp, dxi, dWp):
    """xi = P W + xi0 and W' = [-w x n - R^T f, -v x n - w x m], with their changes (dx0
    (6, nd): the changes of xi0)."""
    for i in range(6):
        acc = xi0[i]
        for j in range(6):
            acc += P[i, j] * W[j]
        xi[i] = acc
    v0, v1, v2, w0, w1, w2 = xi[0], xi[1], xi[2], xi[3], xi[4], xi[5]
    n0, n1, n2, m0, m1, m2 = W[0], W[1], W[2], W[3], W[4], W[5]
    b0 = R[0, 0] * fg[0] + R[1, 0] * fg[1] + R[2, 0] * fg[2]  # R^T f
    b1 = R[0, 1] * fg[0] + R[1, 1] * fg[1] + R[2, 1] * fg[2]
    b2 = R[0, 2] * fg[0] + R[1, 2] * fg[1] + R[2, 2] * fg[2]
    Wp[0] = -(w1 * n2 - w2 * n1) - b0
    Wp[1] = -(w2 * n0 - w0 * n2) - b1
    Wp[2] = -(w0 * n1 - w1 * n0) - b2
    Wp[3] = -(v1 * n2 - v2 * n1) - (w1 * m2 - w2 * m1)
    Wp[4] = -(v2 * n0 - v0 * n2) - (w2 * m0 - w0 * m2)
    Wp[5] = -(v0 * n1 - v1 * n0) - (w0 * m1 - w1 * m0)
    for k in range(nd):
        for i in range(6):
            acc = dx0[i, k]
            for j in range(6):
                acc += P[i, j] * dW[j, k]
            dxi[i, k] = acc
        dv0, dv1, dv2 = dxi[0, k], dxi[1, k], dxi[2, k]
        dw0, dw1, dw2 = dxi[3, k], dxi[4, k], dxi[5, k]
        dn0, dn1, dn2, dm0, dm1, dm2 = dW[0, k], dW[1, k], dW[2, k], dW[3, k], dW[4, k], dW[5, k]
        t0, t1, t2 = dth[0, k], dth[1, k], dth[2, k]
        # R -> R exp(dth) turns R^T f by -dth x (R^T f): -R^T f changes by dth x b
        dWp[0, k] = -(dw1 * n2 - dw2 * n1) - (w1 * dn2 - w2 * dn1) + (t1 * b2 - t2 * b1)
        dWp[1, k] = -(dw2 * n0 - dw0 * n2) - (w2 * dn0 - w0 * dn2) + (t2 * b0 - t0 * b2)
        dWp[2, k] = -(dw0 * n1 - dw1 * n0) - (w0 * dn1 - w1 * dn0) + (t0 * b1 - t1 * b0)
        dWp[3, k] = (
            -(dv1 * n2 - dv2 * n1) - (v1 * dn2 - v2 * dn1) - (dw1 * m2 - dw2 * m1) - (w1 * dm2 - w2 * dm1)
        )
        dWp[4, k] = (
            -(dv2 * n0 - dv0 * n2) - (v2 * dn0 - v0 * dn2) - (dw2 * m0 - dw0 * m2) - (w2 * dm0 - w0 * dm2)
        )
        dWp[5, k] = (
            -(dv0 * n1 - dv1 * n0) - (v0 * dn1 - v1 * dn0) - (dw0 * m1 - dw1 * m0) - (w0 * dm1 - w1 * dm0)
        )


@njit(cache=True, inline="always", error_model="numpy")
def _ad(x, y, out):
    """out = [x, y] = ad_x y for twists [v, w]: [w_x x v_y + v_x x w_y, w_x x w_y]."""
    xv0, xv1, xv2, xw0, xw1, xw2 = x[0], x[1], x[2], x[3], x[4], x[5]
    yv0, yv1, yv2, yw0, yw1, yw2 = y[0], y[1], y[2], y[3], y[4], y[5]
    out[0] = xw1 * yv2 - xw2 * yv1 + xv1 * yw2 - xv2 * yw1
    out[1] = xw2 * yv0 - xw0 * yv2 + xv2 * yw0 - xv0 * yw2
    out[2] = xw0 * yv1 - xw1 * yv0 + xv0 * yw1 - xv1 * yw0
    out[3] = xw1 * yw2 - xw2 * yw1
    out[4] = xw2 * yw0 - xw0 * yw2
    out[5] = xw0 * yw1 - xw1 * yw0


@njit(cache=True, inline="always", error_model="numpy")
def _dexpinv(u, du, k, dk, nd, tmp1, tmp2, s1, s2, s3, s4, out, dout):
    """out = k + [u, k] / 2 + [u, [u, k]] / 12 (6,), and its changes dout (6, nd) from those
    of u and k, du and dk (6, nd); s1..s4 (6,) scratch (_ad reads before it writes)."""
    _ad(u, k, tmp1)
    _ad(u, tmp1, tmp2)
    for i in range(6):
        out[i] = k[i] + 0.5 * tmp1[i] + tmp2[i] / 12.0
    for j in range(nd):
        for i in range(6):
            s1[i] = du[i, j]
            s2[i] = dk[i, j]
        # d[u, k] = [du, k] + [u, dk]; d[u, [u, k]] = [du, [u, k]] + [u, d[u, k]]
        _ad(s1, k, s3)
        _ad(u, s2, s4)
        for i in range(6):
            s3[i] += s4[i]
        _ad(s1, tmp1, s1)
        _ad(u, s3, s4)
        for i in range(6):
            dout[i, j] = s2[i] + 0.5 * s3[i] + (s1[i] + s4[i]) / 12.0


@njit(cache=True)
def _boundary(link, weight, R, p, W, dth, dW, dp, nd, tmp33):
    """Across a link L (4, 4) into the next section: g <- g L, W <- Ad_L^T W - [R_b^T
    weight, 0] with the link's weight [N] (base frame) at the next base, and the changes."""
    _matmul3(R, link[:3, :3], tmp33)
    l0, l1, l2 = link[0, 3], link[1, 3], link[2, 3]
    for j in range(nd):  # p + R exp(dth) l: dp += R (dth x l)
        h0, h1, h2 = dth[0, j], dth[1, j], dth[2, j]
        q0, q1, q2 = h1 * l2 - h2 * l1, h2 * l0 - h0 * l2, h0 * l1 - h1 * l0
        for i in range(3):
            dp[i, j] += R[i, 0] * q0 + R[i, 1] * q1 + R[i, 2] * q2
    for i in range(3):
        p[i] += R[i, 0] * link[0, 3] + R[i, 1] * link[1, 3] + R[i, 2] * link[2, 3]
    for i in range(3):
        for j in range(3):
            R[i, j] = tmp33[i, j]
    L = link
    l0, l1, l2 = L[0, 3], L[1, 3], L[2, 3]
    b0 = R[0, 0] * weight[0] + R[1, 0] * weight[1] + R[2, 0] * weight[2]  # R_b^T weight
    b1 = R[0, 1] * weight[0] + R[1, 1] * weight[1] + R[2, 1] * weight[2]
    b2 = R[0, 2] * weight[0] + R[1, 2] * weight[1] + R[2, 2] * weight[2]
    for col in range(-1, nd):  # -1: the value; then the changes
        if col < 0:
            n0, n1, n2, m0, m1, m2 = W[0], W[1], W[2], W[3], W[4], W[5]
        else:
            n0, n1, n2 = dW[0, col], dW[1, col], dW[2, col]
            m0, m1, m2 = dW[3, col], dW[4, col], dW[5, col]
        # m - l x n, then rotate both by L_R^T
        q0 = m0 - (l1 * n2 - l2 * n1)
        q1 = m1 - (l2 * n0 - l0 * n2)
        q2 = m2 - (l0 * n1 - l1 * n0)
        out = np.empty(6)
        for i in range(3):
            out[i] = L[0, i] * n0 + L[1, i] * n1 + L[2, i] * n2
            out[3 + i] = L[0, i] * q0 + L[1, i] * q1 + L[2, i] * q2
        if col < 0:
            out[0] -= b0
            out[1] -= b1
            out[2] -= b2
            for i in range(6):
                W[i] = out[i]
        else:
            t0 = L[0, 0] * dth[0, col] + L[1, 0] * dth[1, col] + L[2, 0] * dth[2, col]
            t1 = L[0, 1] * dth[0, col] + L[1, 1] * dth[1, col] + L[2, 1] * dth[2, col]
            t2 = L[0, 2] * dth[0, col] + L[1, 2] * dth[1, col] + L[2, 2] * dth[2, col]
            dth[0, col], dth[1, col], dth[2, col] = t0, t1, t2
            # -(R_b^T weight) changes by dth x b
            out[0] += t1 * b2 - t2 * b1
            out[1] += t2 * b0 - t0 * b2
            out[2] += t0 * b1 - t1 * b0
            for i in range(6):
                dW[i, col] = out[i]


@njit(cache=True)
def tip_residual(G, Wn, dth, dW, tip, tip_gravity, scale, r, J):
    """The scaled tip residual r = (W(1) - tip - [R(1)^T m_tip g, 0]) / scale (6,) and its
    Jacobian J (6, nd) from the tip changes dth, dW; returns max |r| (inf if not finite)."""
    N = G.shape[0] - 1
    b = np.empty(3)
    for i in range(3):
        b[i] = G[N, 0, i] * tip_gravity[0] + G[N, 1, i] * tip_gravity[1] + G[N, 2, i] * tip_gravity[2]
    err = 0.0
    finite = True
    for i in range(6):
        r[i] = Wn[N, i] - tip[i]
        if i < 3:
            r[i] -= b[i]
        r[i] /= scale[i]
        finite = finite and math.isfinite(r[i])  # (max() would drop a NaN)
        err = max(err, abs(r[i]))
    for j in range(dW.shape[1]):
        t0, t1, t2 = dth[0, j], dth[1, j], dth[2, j]
        # d(R^T f) = b x dth: the weight turns with the tip
        J[0, j] = (dW[0, j] - (b[1] * t2 - b[2] * t1)) / scale[0]
        J[1, j] = (dW[1, j] - (b[2] * t0 - b[0] * t2)) / scale[1]
        J[2, j] = (dW[2, j] - (b[0] * t1 - b[1] * t0)) / scale[2]
        for i in range(3, 6):
            J[i, j] = dW[i, j] / scale[i]
        for i in range(6):
            finite = finite and math.isfinite(J[i, j])
    return err if finite else np.inf


@njit(cache=True, inline="always", error_model="numpy")
def _translation_tangent(v, b, c, R, dth, dv, nd, dp):
    """dp += R (dth x t + dt) per column: the change of p + R t, t = V(w) v = v + b w x v
    + c w x (w x v) (the step's translation), from dth (3, nd) and the twist's changes dv
    (6, nd); b, c from theta^2 = |w|^2, their derivatives in theta^2 closed or (below 0.1
    rad) Taylor."""
    x0, x1, x2, w0, w1, w2 = v[0], v[1], v[2], v[3], v[4], v[5]
    s = w0 * w0 + w1 * w1 + w2 * w2
    if s < 1e-2:
        db = -1.0 / 24.0 + s / 360.0 - s * s / 13440.0
        dc = -1.0 / 120.0 + s / 2520.0 - s * s / 120960.0
    else:
        a = math.sin(math.sqrt(s)) / math.sqrt(s)
        db = (a - 2.0 * b) / (2.0 * s)
        dc = (b - 3.0 * c) / (2.0 * s)
    c0, c1, c2 = w1 * x2 - w2 * x1, w2 * x0 - w0 * x2, w0 * x1 - w1 * x0  # w x v
    e0, e1, e2 = w1 * c2 - w2 * c1, w2 * c0 - w0 * c2, w0 * c1 - w1 * c0  # w x (w x v)
    t0, t1, t2 = x0 + b * c0 + c * e0, x1 + b * c1 + c * e1, x2 + b * c2 + c * e2
    for j in range(nd):
        y0, y1, y2, z0, z1, z2 = dv[0, j], dv[1, j], dv[2, j], dv[3, j], dv[4, j], dv[5, j]
        ds = 2.0 * (w0 * z0 + w1 * z1 + w2 * z2)
        # d(w x v) = dw x v + w x dv; d(w x (w x v)) = dw x (w x v) + w x d(w x v)
        f0 = z1 * x2 - z2 * x1 + w1 * y2 - w2 * y1
        f1 = z2 * x0 - z0 * x2 + w2 * y0 - w0 * y2
        f2 = z0 * x1 - z1 * x0 + w0 * y1 - w1 * y0
        g0 = z1 * c2 - z2 * c1 + w1 * f2 - w2 * f1
        g1 = z2 * c0 - z0 * c2 + w2 * f0 - w0 * f2
        g2 = z0 * c1 - z1 * c0 + w0 * f1 - w1 * f0
        q0 = y0 + b * f0 + c * g0 + ds * (db * c0 + dc * e0)
        q1 = y1 + b * f1 + c * g1 + ds * (db * c1 + dc * e1)
        q2 = y2 + b * f2 + c * g2 + ds * (db * c2 + dc * e2)
        h0, h1, h2 = dth[0, j], dth[1, j], dth[2, j]
        q0 += h1 * t2 - h2 * t1  # dth x t
        q1 += h2 * t0 - h0 * t2
        q2 += h0 * t1 - h1 * t0
        for i in range(3):
            dp[i, j] += R[i, 0] * q0 + R[i, 1] * q1 + R[i, 2] * q2
    return t0, t1, t2


@njit(cache=True, error_model="numpy")
def shoot(W0, base, P, xi0, fg, h, steps, links, link_weight, nd, G, Wn, dth, dW, dxi0, dp):
    """Shoot the base wrench W0 (6,) from the pose ``base`` (4, 4) through the sections
    (P (S, 6, 6) A^+ / k_a, xi0 (S, 6), fg (S, 3) weight per unit s [N] in the base frame,
    h (S,), steps (S,), links (S, 4, 4) and link_weight (S, 3) [N] entering each section,
    entry 0 unused): the nodes' poses G (N, 4, 4) and wrenches Wn (N, 6), N = sum(steps + 1),
    a section's first node after its link. Per direction (nd of them): dth (3, nd), dW (6, nd)
    and dp (3, nd) in: the changes of the base rotation (right-trivialised), wrench and
    position (base frame), out: those at the tip; dxi0 (S, 6, nd): the changes of xi0."""
    R = base[:3, :3].copy()
    p = base[:3, 3].copy()
    W = W0.copy()
    S = P.shape[0]
    Rs = np.empty((3, 3))
    E = np.empty((3, 3))
    tmp33 = np.empty((3, 3))
    Ws = np.empty(6)
    dWs = np.empty((6, nd))
    dths = np.empty((3, nd))
    xi = np.empty((4, 6))
    Wp = np.empty((4, 6))
    dxi = np.empty((4, 6, nd))
    dWp = np.empty((4, 6, nd))
    kt = np.empty((4, 6))
    dkt = np.empty((4, 6, nd))
    k = np.empty(6)
    dk = np.empty((6, nd))
    u = np.empty(6)
    du = np.empty((6, nd))
    tmp1 = np.empty(6)
    tmp2 = np.empty(6)
    s1, s2, s3, s4 = np.empty(6), np.empty(6), np.empty(6), np.empty(6)
    v = np.empty(6)
    dv = np.empty((6, nd))
    node = 0
    for sec in range(S):
        if sec > 0:
            _boundary(links[sec], link_weight[sec], R, p, W, dth, dW, dp, nd, tmp33)
        Ps, x0, f, hs, dx0 = P[sec], xi0[sec], fg[sec], h[sec], dxi0[sec]
        for step in range(steps[sec] + 1):
            G[node, :3, :3] = R
            G[node, :3, 3] = p
            G[node, 3, :3] = 0.0
            G[node, 3, 3] = 1.0
            Wn[node] = W
            node += 1
            if step == steps[sec]:
                break
            for st in range(4):
                # the stage's point: u = a kt_prev (0, 1/2, 1/2, 1), W + h a W'_prev
                if st == 0:
                    alpha = 0.0
                elif st < 3:
                    alpha = 0.5
                else:
                    alpha = 1.0
                if st == 0:
                    for i in range(3):
                        for j in range(3):
                            Rs[i, j] = R[i, j]
                        for j in range(nd):
                            dths[i, j] = dth[i, j]
                    for i in range(6):
                        Ws[i] = W[i]
                        u[i] = 0.0
                        for j in range(nd):
                            dWs[i, j] = dW[i, j]
                            du[i, j] = 0.0
                else:
                    for i in range(6):
                        u[i] = alpha * kt[st - 1, i]
                        Ws[i] = W[i] + alpha * hs * Wp[st - 1, i]
                        for j in range(nd):
                            dWs[i, j] = dW[i, j] + alpha * hs * dWp[st - 1, i, j]
                            du[i, j] = alpha * dkt[st - 1, i, j]
                    a, b, c = _rotation(u[3:], E)
                    _matmul3(R, E, Rs)
                    _turn_tangent(E, b, c, u[3:], dth, du, nd, dths)
                _rate(Ps, x0, f, Rs, Ws, dths, dWs, dx0, nd, xi[st], Wp[st], dxi[st], dWp[st])
                for i in range(6):
                    k[i] = hs * xi[st, i]
                    for j in range(nd):
                        dk[i, j] = hs * dxi[st, i, j]
                _dexpinv(u, du, k, dk, nd, tmp1, tmp2, s1, s2, s3, s4, kt[st], dkt[st])
            # the step: g exp(v), W + h sum b_i W'_i
            for i in range(6):
                v[i] = (kt[0, i] + 2.0 * kt[1, i] + 2.0 * kt[2, i] + kt[3, i]) / 6.0
                W[i] += hs * (Wp[0, i] + 2.0 * Wp[1, i] + 2.0 * Wp[2, i] + Wp[3, i]) / 6.0
                for j in range(nd):
                    dWp_sum = dWp[0, i, j] + 2.0 * dWp[1, i, j] + 2.0 * dWp[2, i, j] + dWp[3, i, j]
                    dW[i, j] += hs * dWp_sum / 6.0
                    dv[i, j] = (dkt[0, i, j] + 2.0 * dkt[1, i, j] + 2.0 * dkt[2, i, j] + dkt[3, i, j]) / 6.0
            a, b, c = _rotation(v[3:], E)
            # translation: p += R V(w) v (its change first: it needs dth and R before the step)
            t0, t1, t2 = _translation_tangent(v, b, c, R, dth, dv, nd, dp)
            _turn_tangent(E, b, c, v[3:], dth, dv, nd, dths)
            for i in range(3):
                for j in range(nd):
                    dth[i, j] = dths[i, j]
            for i in range(3):
                p[i] += R[i, 0] * t0 + R[i, 1] * t1 + R[i, 2] * t2
            _matmul3(R, E, tmp33)
            for i in range(3):
                for j in range(3):
                    R[i, j] = tmp33[i, j]


# Outcomes of :func:`newton`.
CONVERGED, DIVERGED, NO_CONVERGENCE, SINGULAR = 0, 1, 2, 3


@njit(cache=True, inline="always")
def _solve6(J, r, rank_deficient, out):
    """out = -J^+ r for (6, 6) J: Gaussian elimination with partial pivoting, or the
    pseudo-inverse (min-norm: a rank-deficient arm's unresisted directions) when the arm is
    rank deficient or a pivot vanishes. False when no finite solution."""
    if not rank_deficient:
        M = J.copy()
        b = -r
        ok = True
        scale = 0.0
        for i in range(6):
            for j in range(6):
                scale = max(scale, abs(M[i, j]))
        for c in range(6):
            p = c
            for i in range(c + 1, 6):
                if abs(M[i, c]) > abs(M[p, c]):
                    p = i
            if not abs(M[p, c]) > 1e-13 * scale:
                ok = False
                break
            if p != c:
                for j in range(6):
                    M[c, j], M[p, j] = M[p, j], M[c, j]
                b[c], b[p] = b[p], b[c]
            for i in range(c + 1, 6):
                f = M[i, c] / M[c, c]
                for j in range(c, 6):
                    M[i, j] -= f * M[c, j]
                b[i] -= f * b[c]
        if ok:
            for i in range(5, -1, -1):
                acc = b[i]
                for j in range(i + 1, 6):
                    acc -= M[i, j] * out[j]
                out[i] = acc / M[i, i]
            return True
    for i in range(6):
        for j in range(6):
            if not math.isfinite(J[i, j]):
                return False
    x = -(np.linalg.pinv(J, rcond=1e-12) @ r)
    for i in range(6):
        out[i] = x[i]
    return True


@njit(cache=True, error_model="numpy")
def newton(
    W0,
    J,
    have_J,
    base,
    P,
    xi0,
    fg,
    h,
    steps,
    links,
    link_weight,
    tip,
    tip_gravity,
    scale,
    rank_deficient,
    tolerance,
    max_iterations,
    G,
    Wn,
):
    """Newton single shooting from the base wrench W0 (6,) [N, N m] (arrays as :func:`shoot`;
    tip (6,), tip_gravity (3,), scale (6,) as :func:`tip_residual`): until the largest scaled
    tip residual is below ``tolerance``, or ``max_iterations`` trial shots. J (6, 6): in, the
    Jacobian to start from when ``have_J`` (an earlier solve's), out, the last one (scaled
    units). Between exact Jacobians (a shot with its derivative, at the start and whenever a
    step fails) Broyden's rank-one update; a step that does not reduce the residual's 2-norm
    is retried with the exact Jacobian, then halved (to 1e-4). G, Wn: out, the best shot's
    nodes. Returns (outcome, iterations, err, W0 of the best shot)."""
    N = G.shape[0]
    Gt = np.empty_like(G)
    Wt = np.empty_like(Wn)
    r = np.empty(6)
    rt = np.empty(6)
    Jx = np.empty((6, 6))
    dz = np.empty(6)
    none3 = np.zeros((3, 0))
    none6 = np.zeros((6, 0))
    Jnone = np.empty((6, 0))
    S = P.shape[0]
    x0none = np.zeros((S, 6, 0))
    x0six = np.zeros((S, 6, 6))
    W = W0.copy()
    shoot(W, base, P, xi0, fg, h, steps, links, link_weight, 0, G, Wn, none3, none6, x0none, none3)
    err = tip_residual(G, Wn, none3, none6, tip, tip_gravity, scale, r, Jnone)
    if not math.isfinite(err):
        return DIVERGED, 0, err, W
    fresh = False
    it = 0
    while err > tolerance:
        if it >= max_iterations:
            return NO_CONVERGENCE, it, err, W
        if not have_J:
            dth = np.zeros((3, 6))
            dW = np.zeros((6, 6))
            for i in range(6):
                dW[i, i] = scale[i]
            shoot(
                W, base, P, xi0, fg, h, steps, links, link_weight, 6, Gt, Wt, dth, dW, x0six, np.zeros((3, 6))
            )
            tip_residual(Gt, Wt, dth, dW, tip, tip_gravity, scale, rt, J)
            have_J, fresh = True, True
        step = np.empty(6)
        if not _solve6(J, r, rank_deficient, step):
            return SINGULAR, it, err, W
        alpha = 1.0
        rr = 0.0
        for i in range(6):
            rr += r[i] * r[i]
        while True:
            it += 1
            Wtrial = np.empty(6)
            for i in range(6):
                dz[i] = alpha * step[i]
                Wtrial[i] = W[i] + dz[i] * scale[i]
            shoot(
                Wtrial, base, P, xi0, fg, h, steps, links, link_weight, 0, Gt, Wt, none3, none6, x0none, none3
            )
            et = tip_residual(Gt, Wt, none3, none6, tip, tip_gravity, scale, rt, Jnone)
            rrt = 0.0
            for i in range(6):
                rrt += rt[i] * rt[i]
            # accepted when the residual's 2-norm drops (Newton's step is a descent direction
            # of it, not of the largest entry the convergence test uses)
            if math.isfinite(et) and rrt < rr:
                # Broyden: J += (dr - J dz) dz^T / dz^T dz
                dd = 0.0
                for i in range(6):
                    dd += dz[i] * dz[i]
                for i in range(6):
                    acc = rt[i] - r[i]
                    for j in range(6):
                        acc -= J[i, j] * dz[j]
                    for j in range(6):
                        Jx[i, j] = acc * dz[j] / dd
                for i in range(6):
                    for j in range(6):
                        J[i, j] += Jx[i, j]
                    r[i] = rt[i]
                    W[i] = Wtrial[i]
                err = et
                for k in range(N):
                    for i in range(4):
                        for j in range(4):
                            G[k, i, j] = Gt[k, i, j]
                    for i in range(6):
                        Wn[k, i] = Wt[k, i]
                fresh = False
                break
            if it >= max_iterations:
                return NO_CONVERGENCE, it, err, W
            if not fresh:  # an updated or inherited Jacobian misled: the exact one here
                have_J = False
                break
            if alpha < 1e-4:
                return NO_CONVERGENCE, it, err, W
            alpha *= 0.5
    return CONVERGED, it, err, W


def warm_up() -> None:
    """Compile (or load from numba's cache) :func:`shoot` on a tiny problem: ``make build``
    calls it so that no node waits for the compiler."""
    P = np.eye(6)[None] * 1e-3
    xi0 = np.array([[0.1, 0.0, 0.0, 0.0, 0.5, 0.2]])
    fg = np.array([[0.0, 0.0, -1.0]])
    links = np.eye(4)[None]
    G = np.empty((3, 4, 4))
    Wn = np.empty((3, 6))
    for nd in (0, 6, 12):
        dth, dW = np.zeros((3, nd)), np.eye(6, max(nd, 1))[:, :nd].copy()
        shoot(
            np.zeros(6), np.eye(4), P, xi0, fg, np.array([0.5]), np.array([2], dtype=np.int64),
            links, np.zeros((1, 3)), nd, G, Wn, dth, dW, np.zeros((1, 6, nd)), np.zeros((3, nd)),
        )  # fmt: skip
        tip_residual(G, Wn, dth, dW, np.zeros(6), np.zeros(3), np.ones(6), np.empty(6), np.empty((6, nd)))
    for rank_deficient in (False, True):
        newton(
            np.zeros(6), np.eye(6), False, np.eye(4), P, xi0, fg, np.array([0.5]),
            np.array([2], dtype=np.int64), links, np.zeros((1, 3)), np.zeros(6), np.zeros(3),
            np.ones(6), rank_deficient, 1e-10, 5, G, Wn,
        )  # fmt: skip
