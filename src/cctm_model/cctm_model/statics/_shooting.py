"""One midpoint step of the loaded rod and the single shot from the base to the tip.

The step (g_{k+1} = g_k exp(h xi_{k+1/2}), W_{k+1} = W_k + h W'_{k+1/2}) is the scheme of
:mod:`cctm_model.statics.loaded`; :func:`integrate` is the same step written with Python
floats, one state at a time, for the warm start's shot (numpy's per-call overhead would
dominate on one 13-number state).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["SMALL_ANGLE2", "rate", "exp_coeffs", "integrate"]

SMALL_ANGLE2 = 1e-8  # lie._SMALL_ANGLE squared: where the exp coefficients switch to Taylor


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


def rate(W, xi, R, g_force):
    """W' = ad_xi^T W - F_ext for (B, 6) wrenches and strains, (B, 3, 3) rotations."""
    dW = (xi[:, :, None] * W[:, None, :]).reshape(-1, 36) @ _AD_T
    if g_force is not None:
        dW[:, :3] -= g_force @ R  # - f, f = R^T M g
    return dW


def exp_coeffs(t2):
    """Scalar a, b, c of the closed-form exponential (lie._exp_coefficients) from theta^2."""
    if t2 < SMALL_ANGLE2:
        return (
            1.0 - t2 / 6.0 + t2 * t2 / 120.0,
            0.5 - t2 / 24.0 + t2 * t2 / 720.0,
            1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0,
        )
    t = math.sqrt(t2)
    st = math.sin(t)
    return st / t, (1.0 - math.cos(t)) / t2, (t - st) / (t2 * t)


def _float_rate(pinv, xi0, g_force):
    """The rate of one state with Python floats: rate(n0, n1, n2, m0, m1, m2, R) -> (xi,
    W'), W' = ad_xi^T W - R^T M g = [-w x n, -v x n - w x m] - [R^T M g, 0] at xi(W), R a
    9-tuple (row-major) or None without gravity."""
    # xi_j = xi0_j + sum_i W_i pinv_ij: one tuple (xi0_j, pinv_0j, ..., pinv_5j) per component
    cols = [(float(xi0[j]),) + tuple(float(x) for x in pinv[:, j]) for j in range(6)]
    grav = g_force is not None
    fx, fy, fz = (float(x) for x in g_force) if grav else (0.0, 0.0, 0.0)

    def rate(n0, n1, n2, m0, m1, m2, R):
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

    return rate


def _rotate(R, w0, w1, w2, a, b):
    """R exp(w) with Rodrigues' coefficients a, b, for a 9-tuple R (row-major)."""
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


def integrate(W0, pinv, xi0, g_force, h, steps):
    """Shoot one (6,) base wrench to the tip: (steps + 1, 4, 4) poses, (steps + 1, 6) wrenches.
    The midpoint step of the module docstring, written with Python floats (one state at a time,
    numpy's per-call overhead would dominate)."""
    rate = _float_rate(pinv, xi0, g_force)
    grav = g_force is not None
    hh = 0.5 * h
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
            a, b, _c = exp_coeffs(w0 * w0 + w1 * w1 + w2 * w2)
            R_mid = _rotate(R, w0, w1, w2, a, b)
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
        a, b, c = exp_coeffs(w0 * w0 + w1 * w1 + w2 * w2)
        # V v = v + b w x v + c w x (w x v)
        c0, c1, c2 = w1 * v2 - w2 * v1, w2 * v0 - w0 * v2, w0 * v1 - w1 * v0
        t0 = v0 + b * c0 + c * (w1 * c2 - w2 * c1)
        t1 = v1 + b * c1 + c * (w2 * c0 - w0 * c2)
        t2 = v2 + b * c2 + c * (w0 * c1 - w1 * c0)
        px += R[0] * t0 + R[1] * t1 + R[2] * t2
        py += R[3] * t0 + R[4] * t1 + R[5] * t2
        pz += R[6] * t0 + R[7] * t1 + R[8] * t2
        R = _rotate(R, w0, w1, w2, a, b)
        out.append(R + (px, py, pz) + W)
    out = np.array(out)  # one conversion: (steps + 1, 18) rows [R, p, W]
    poses = np.zeros((steps + 1, 4, 4))
    poses[:, :3, :3] = out[:, :9].reshape(-1, 3, 3)
    poses[:, :3, 3] = out[:, 9:12]
    poses[:, 3, 3] = 1.0
    return poses, out[:, 12:]
