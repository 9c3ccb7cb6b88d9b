"""The multiple-shooting residual of the loaded rod, its analytic linearisation and the
Newton and chord corrections (the solver of :mod:`cctm_model.statics.loaded`), with the
batched SE(3) exp/log it needs on (num - 1) small matrices.
"""

from __future__ import annotations

import math

import numpy as np

from ..lie.se3 import _exp_coefficients, se3_inverse, se3_log, skew
from ._shooting import rate

__all__ = ["Residual", "advance"]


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


class Residual:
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
        k1 = rate(W0, xi, R, gf)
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
        k2 = rate(Wm, hxm / h, R_mid, gf)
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


def advance(G, W, step):
    """The nodes moved by (num, 12) corrections: g exp(d eta), W + dW."""
    return G @ _se3_exp(step[:, :6]), W + step[:, 6:]
