"""SE(3) Lie-group math in closed form: exp, log, inverse, adjoints and right Jacobians
(SO(3) and the rotation conversions are :mod:`.so3`'s, SE(2) :mod:`.se2`'s; all importable
from here).

Twists are ordered ``[vx, vy, vz, wx, wy, wz]`` (linear first), as in ``docs/model.md``.
Every function accepts a single element or a batch (leading axes) and never loops in Python
over the batch (se3_right_jacobians_along loops over the few arc positions of one twist).

(Over 400 lines: exp, log and the right Jacobians of SE(3), each with its single-twist float
path for the solvers' inner loops, are one group's closed forms.)
"""

from __future__ import annotations

import math

import numpy as np

from .se2 import se2_adjoint, se2_exp, se2_to_se3
from .so3 import (
    _SMALL_ANGLE,
    _exp_coefficients,
    axis_angle_to_matrix,
    matrix_to_quaternion,
    matrix_to_rpy,
    pose_from_xyz_rpy,
    quaternion_to_matrix,
    rpy_to_matrix,
    skew,
    so3_exp,
    so3_exp_quaternion,
    so3_log,
    unskew,
)

# SO(3) (with the rotation conversions) and SE(2) are in .so3 and .se2; their names are also
# this module's, the one import path of the Lie math before the split.
__all__ = [
    "skew",
    "unskew",
    "hat",
    "vee",
    "so3_exp",
    "so3_log",
    "se3_exp",
    "se3_log",
    "se3_log_near",
    "se3_inverse",
    "so3_right_jacobian",
    "so3_right_jacobian_inverse",
    "se3_right_jacobian",
    "se3_right_jacobians_along",
    "adjoint",
    "adjoint_inverse",
    "matrix_to_rpy",
    "rpy_to_matrix",
    "axis_angle_to_matrix",
    "matrix_to_quaternion",
    "quaternion_to_matrix",
    "so3_exp_quaternion",
    "pose_from_xyz_rpy",
    "se2_exp",
    "se2_adjoint",
    "se2_to_se3",
]


def hat(xi: np.ndarray) -> np.ndarray:
    """(..., 6) twists -> (..., 4, 4) matrices of se(3)."""
    xi = np.asarray(xi, dtype=float)
    out = np.zeros(xi.shape[:-1] + (4, 4))
    out[..., :3, :3] = skew(xi[..., 3:])
    out[..., :3, 3] = xi[..., :3]
    return out


def vee(m: np.ndarray) -> np.ndarray:
    """(..., 4, 4) se(3) matrices -> (..., 6) twists."""
    m = np.asarray(m, dtype=float)
    return np.concatenate([m[..., :3, 3], unskew(m[..., :3, :3])], axis=-1)


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """Closed-form exponential: (..., 6) twists -> (..., 4, 4) homogeneous transforms."""
    xi = np.asarray(xi, dtype=float)
    v, w = xi[..., :3], xi[..., 3:]
    theta = np.linalg.norm(w, axis=-1)
    a, b, c = _exp_coefficients(theta)
    W = skew(w)
    W2 = W @ W
    eye = np.eye(3)
    R = eye + a[..., None, None] * W + b[..., None, None] * W2
    V = eye + b[..., None, None] * W + c[..., None, None] * W2
    out = np.zeros(xi.shape[:-1] + (4, 4))
    out[..., :3, :3] = R
    out[..., :3, 3] = np.einsum("...ij,...j->...i", V, v)
    out[..., 3, 3] = 1.0
    return out


def se3_log(g: np.ndarray) -> np.ndarray:
    """Closed-form logarithm: (..., 4, 4) transforms -> (..., 6) twists (rotation angle <= pi)."""
    g = np.asarray(g, dtype=float)
    w = so3_log(g[..., :3, :3])
    theta = np.linalg.norm(w, axis=-1)
    small = theta < _SMALL_ANGLE
    t = np.where(small, 1.0, theta)
    # V^-1 = I - W/2 + e W^2, e = (1 - t sin t / (2 (1 - cos t))) / t^2 = (1 - h cot h) / t^2
    # with h = t / 2: the half-angle form keeps 1 - cos t (which loses 1e-16 / t^2 of itself)
    # out of the ratio, so e W^2 v stays accurate to rounding at any angle.
    h = 0.5 * t
    e = np.where(
        small,
        1.0 / 12.0 + theta**2 / 720.0,
        (1.0 - h / np.tan(h)) / (t * t),
    )
    W = skew(w)
    V_inv = np.eye(3) - 0.5 * W + e[..., None, None] * (W @ W)
    v = np.einsum("...ij,...j->...i", V_inv, g[..., :3, 3])
    return np.concatenate([v, w], axis=-1)


def se3_log_near(g: np.ndarray, reference) -> np.ndarray:
    """The logarithm of one (4, 4) transform that lies nearest to the twist ``reference`` (6,).

    exp is periodic in the rotation angle, so a transform has the logs w = u (theta + 2 pi k)
    (with their own v); se3_log returns the one with angle <= pi. An arm that twists more
    than half a turn (the helical one) needs the branch of its own twist: the k whose
    rotation vector is nearest to the reference's. A rotation angle at a multiple of 2 pi
    other than 0 leaves v undetermined across the axis; the least-squares v is returned.
    """
    g = np.asarray(g, dtype=float)
    ref_w = np.asarray(reference, dtype=float)[3:]
    fast = _log_near_scalar(g, ref_w)
    if fast is not None:
        return fast
    w = so3_log(g[:3, :3])
    theta = float(np.linalg.norm(w))
    if theta >= _SMALL_ANGLE:
        u = w / theta
    else:  # identity rotation: any axis; the reference's is nearest
        ref_norm = float(np.linalg.norm(ref_w))
        if ref_norm < np.pi:
            return se3_log(g)
        u, theta = ref_w / ref_norm, 0.0
    k = round((float(u @ ref_w) - theta) / (2.0 * np.pi))
    if k == 0:
        return se3_log(g)
    t = theta + 2.0 * np.pi * k
    w = u * t
    W = skew(w)
    a, b, c = (float(x) for x in _exp_coefficients(np.array(abs(t))))
    V = np.eye(3) + b * W + c * (W @ W)
    if abs(math.sin(0.5 * t)) > 1e-6:  # V is invertible away from t = 2 pi k
        v = np.linalg.solve(V, g[:3, 3])
    else:
        v = np.linalg.lstsq(V, g[:3, 3], rcond=None)[0]
    return np.concatenate([v, w])


def _log_near_scalar(g, ref_w):
    """se3_log_near for a rotation angle in [1e-3, pi - 1e-3] (where the plain formulas are
    well conditioned), with Python floats: model_node calls it at 1 kHz, where numpy's
    per-call overhead would dominate. None outside that range (the general code then)."""
    (r00, r01, r02, px), (r10, r11, r12, py), (r20, r21, r22, pz) = g[:3].tolist()
    sx, sy, sz = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)  # sin(theta) axis
    sn = math.sqrt(sx * sx + sy * sy + sz * sz)
    theta = math.atan2(sn, 0.5 * (r00 + r11 + r22 - 1.0))
    if not 1e-3 <= theta <= math.pi - 1e-3:
        return None
    ux, uy, uz = sx / sn, sy / sn, sz / sn
    rx, ry, rz = (float(x) for x in ref_w)
    k = round((ux * rx + uy * ry + uz * rz - theta) / (2.0 * math.pi))
    t = theta + 2.0 * math.pi * k
    wx, wy, wz = ux * t, uy * t, uz * t
    # V^-1 = I - W / 2 + e W^2, e = (1 - h cot h) / t^2 with h = t / 2 (any branch: tan h = tan(theta / 2))
    h = 0.5 * t
    e = (1.0 - h / math.tan(h)) / (t * t)
    cx, cy, cz = wy * pz - wz * py, wz * px - wx * pz, wx * py - wy * px  # w x p
    dx, dy, dz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx  # w x (w x p)
    return np.array([px - 0.5 * cx + e * dx, py - 0.5 * cy + e * dy, pz - 0.5 * cz + e * dz, wx, wy, wz])


# Below this rotation angle [rad] the higher coefficients of the SE(3) Jacobian (t^4 and t^5
# in their denominators) switch to their series: at 0.1 rad the closed forms lose ~1e-10 of
# their (already small) terms, and the series' first omitted term is ~1e-16.
_SMALL_ANGLE_JACOBIAN = 0.1


def _jacobian_coefficients(theta: np.ndarray):
    """b = (1 - cos t) / t^2, c = (t - sin t) / t^3 (as :func:`_exp_coefficients`, here
    with the longer series below 0.1 rad: the Jacobian's terms c W V are not damped by W^2),
    d = (t^2 + 2 cos t - 2) / (2 t^4), e = (2 t - 3 sin t + t cos t) / (2 t^5)."""
    small = theta < _SMALL_ANGLE_JACOBIAN
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    b = np.where(small, _series(t2, _B_SERIES), (1.0 - np.cos(t)) / (t * t))
    c = np.where(small, _series(t2, _C_SERIES), (t - np.sin(t)) / (t * t * t))
    d = np.where(small, _series(t2, _D_SERIES), (t * t + 2.0 * np.cos(t) - 2.0) / (2.0 * t**4))
    e = np.where(small, _series(t2, _E_SERIES), (2.0 * t - 3.0 * np.sin(t) + t * np.cos(t)) / (2.0 * t**5))
    return b, c, d, e


# Taylor coefficients in t^2 (lowest first) of b, c, d, e; the first omitted term is below
# 1e-19 at t = 0.1.
_B_SERIES = (1 / 2, -1 / 24, 1 / 720, -1 / 40320, 1 / 3628800)
_C_SERIES = (1 / 6, -1 / 120, 1 / 5040, -1 / 362880, 1 / 39916800)
_D_SERIES = (1 / 24, -1 / 720, 1 / 40320, -1 / 3628800, 1 / 479001600)
_E_SERIES = (1 / 120, -1 / 2520, 1 / 120960, -1 / 9979200, 5 / 6227020800)


def _series(t2, coefficients):
    """sum_k coefficients[k] t2^k by Horner's rule (float or array)."""
    out = t2 * 0.0 + coefficients[-1]
    for k in coefficients[-2::-1]:
        out = out * t2 + k
    return out


def so3_right_jacobian(w: np.ndarray) -> np.ndarray:
    """Right Jacobian of the SO(3) exponential, (..., 3) [rad] -> (..., 3, 3):
    exp(w + dw) = exp(w) exp(Jr(w) dw) to first order; Jr = I - b W + c W^2."""
    w = np.asarray(w, dtype=float)
    _, b, c = _exp_coefficients(np.linalg.norm(w, axis=-1))
    W = skew(w)
    return np.eye(3) - b[..., None, None] * W + c[..., None, None] * (W @ W)


def so3_right_jacobian_inverse(w: np.ndarray) -> np.ndarray:
    """Jr(w)^-1 = I + W / 2 + f W^2, f = 1/t^2 - (1 + cos t) / (2 t sin t), (..., 3) ->
    (..., 3, 3): log(R exp(dw)) = log(R) + Jr(log R)^-1 dw. Singular at |w| = 2 pi (not
    reached by a principal log, |w| <= pi)."""
    w = np.asarray(w, dtype=float)
    if w.shape == (3,):
        wx, wy, wz = w.tolist()
        t = math.sqrt(wx * wx + wy * wy + wz * wz)
        f = (
            1.0 / 12.0 + t * t / 720.0
            if t < _SMALL_ANGLE
            else 1.0 / (t * t) - (1.0 + math.cos(t)) / (2.0 * t * math.sin(t))
        )
        W = np.array([[0.0, -wz, wy], [wz, 0.0, -wx], [-wy, wx, 0.0]])
        return np.eye(3) + 0.5 * W + f * (W @ W)
    theta = np.linalg.norm(w, axis=-1)
    small = theta < _SMALL_ANGLE
    t = np.where(small, 1.0, theta)
    f = np.where(
        small, 1.0 / 12.0 + theta**2 / 720.0, 1.0 / (t * t) - (1.0 + np.cos(t)) / (2.0 * t * np.sin(t))
    )
    W = skew(w)
    return np.eye(3) + 0.5 * W + f[..., None, None] * (W @ W)


def se3_right_jacobian(xi: np.ndarray) -> np.ndarray:
    """Right Jacobian of the SE(3) exponential in closed form, (..., 6) -> (..., 6, 6):
    exp((xi + dxi)^) = exp(xi^) exp((Jr(xi) dxi)^) to first order, twists [v, w].

    Jr(xi) = sum_k (-ad_xi)^k / (k + 1)! = [[Jr(w), Q], [0, Jr(w)]] (Barfoot, "State
    estimation for robotics", eq. 7.86, with Jr(xi) = Jl(-xi)), V = hat(v), W = hat(w):
    Q = -V/2 + c (WV + VW - WVW) - d (WWV + VWW - 3 WVW) + e (WVWW + WWVW), with c, d, e of
    :func:`_jacobian_coefficients` (series below 0.1 rad).
    """
    xi = np.asarray(xi, dtype=float)
    if xi.shape == (6,):
        return _se3_right_jacobian_one(*xi.tolist())
    v, w = xi[..., :3], xi[..., 3:]
    b, c, d, e = _jacobian_coefficients(np.linalg.norm(w, axis=-1))
    W, V = skew(w), skew(v)
    WV, VW = W @ V, V @ W
    WVW = WV @ W
    WW = W @ W
    Q = (
        -0.5 * V
        + c[..., None, None] * (WV + VW - WVW)
        - d[..., None, None] * (W @ WV + VW @ W - 3.0 * WVW)
        + e[..., None, None] * (WVW @ W + W @ WVW)
    )
    out = np.zeros(xi.shape[:-1] + (6, 6))
    J = np.eye(3) - b[..., None, None] * W + c[..., None, None] * WW
    out[..., :3, :3] = J
    out[..., 3:, 3:] = J
    out[..., :3, 3:] = Q
    return out


def _jr_series_coefficients(degree: int = 12) -> tuple[tuple[float, ...], ...]:
    """Taylor coefficients (in T, up to ``degree``) of the four functions of
    :func:`se3_right_jacobians_along`, in exact rational arithmetic: where T is small the
    closed forms cancel, their series does not."""
    from fractions import Fraction

    n = degree + 6
    sin = [Fraction(0)] * n
    cos = [Fraction(0)] * n
    for k in range(n):
        term = Fraction((-1) ** (k // 2), math.factorial(k))
        (cos if k % 2 == 0 else sin)[k] = term

    def poly(*terms):  # sum of coefficient * T^shift * f, f in (1, sin, cos)
        out = [Fraction(0)] * n
        for coef, shift, f in terms:
            for k in range(n - shift):
                out[k + shift] += coef * (f[k] if f is not None else (1 if k == 0 else 0))
        return out

    numerators = (
        (poly((4, 0, None), (-1, 1, sin), (-4, 0, cos)), 2),
        (poly((4, 1, None), (-5, 0, sin), (1, 1, cos)), 3),
        (poly((2, 0, None), (-1, 1, sin), (-2, 0, cos)), 4),
        (poly((2, 1, None), (-3, 0, sin), (1, 1, cos)), 5),
    )
    out = []
    for num, p in numerators:
        assert all(c == 0 for c in num[:p]), "the closed form's limit"
        out.append(tuple(float(c / 2) for c in num[p : p + degree + 1]))
    return tuple(out)


_JR_SERIES = _jr_series_coefficients()
_JR_SIGNS = (-1.0, 1.0, -1.0, 1.0)


def se3_right_jacobians_along(xi, s) -> np.ndarray:
    """Jr(s_j xi) (n, 6, 6) for one twist xi (6,) at arc positions s (n,): what
    se3_right_jacobian(s[:, None] * xi) gives, at a fraction of its cost (a tag fit's Jacobian
    needs one per tag, every iteration). ad = ad_xi obeys ad^5 = -2 t^2 ad^3 - t^4 ad (t = |w|),
    so Jr(s xi) = sum_k (-s ad)^k / (k + 1)! = I + sum_{k=1..4} (-1)^k f_k(s t) s^k ad^k, with
    (Barfoot, "State estimation for robotics", eq. 7.95, for Jr(x) = Jl(-x))
    f_1 = (4 - T sin T - 4 cos T) / (2 T^2), f_2 = (4 T - 5 sin T + T cos T) / (2 T^3),
    f_3 = (2 - T sin T - 2 cos T) / (2 T^4), f_4 = (2 T - 3 sin T + T cos T) / (2 T^5); below
    T = 0.5, where they cancel, their Taylor series (to T^12: the remainder below 1e-17)."""
    xi = np.asarray(xi, dtype=float).reshape(6)
    A = np.zeros((6, 6))
    A[:3, :3] = A[3:, 3:] = skew(xi[3:])
    A[:3, 3:] = skew(xi[:3])
    A2 = A @ A
    powers = np.stack([A, A2, A2 @ A, A2 @ A2])
    wx, wy, wz = (float(c) for c in xi[3:])
    t = math.sqrt(wx * wx + wy * wy + wz * wz)
    rows = []
    for sj in np.asarray(s, dtype=float).reshape(-1).tolist():
        T = sj * t
        if T >= 0.5:
            sn, cs = math.sin(T), math.cos(T)
            f = (
                (4.0 - T * sn - 4.0 * cs) / (2.0 * T * T),
                (4.0 * T - 5.0 * sn + T * cs) / (2.0 * T**3),
                (2.0 - T * sn - 2.0 * cs) / (2.0 * T**4),
                (2.0 * T - 3.0 * sn + T * cs) / (2.0 * T**5),
            )
        else:
            f = tuple(sum(c * T**k for k, c in enumerate(series)) for series in _JR_SERIES)
        rows.append([sign * fk * sj ** (k + 1) for k, (sign, fk) in enumerate(zip(_JR_SIGNS, f))])
    return np.eye(6) + np.einsum("nk,kij->nij", np.array(rows).reshape(-1, 4), powers)


def _se3_right_jacobian_one(vx, vy, vz, wx, wy, wz) -> np.ndarray:
    """:func:`se3_right_jacobian` of one twist given as floats (the same formula, with the
    coefficients in Python floats: a solver's inner loop calls it once per iteration)."""
    t = math.sqrt(wx * wx + wy * wy + wz * wz)
    t2 = t * t
    if t < _SMALL_ANGLE_JACOBIAN:
        b, c, d, e = (_series(t2, k) for k in (_B_SERIES, _C_SERIES, _D_SERIES, _E_SERIES))
    else:
        b = (1.0 - math.cos(t)) / t2
        c = (t - math.sin(t)) / (t2 * t)
        d = (t2 + 2.0 * math.cos(t) - 2.0) / (2.0 * t2 * t2)
        e = (2.0 * t - 3.0 * math.sin(t) + t * math.cos(t)) / (2.0 * t2 * t2 * t)
    W = np.array([[0.0, -wz, wy], [wz, 0.0, -wx], [-wy, wx, 0.0]])
    V = np.array([[0.0, -vz, vy], [vz, 0.0, -vx], [-vy, vx, 0.0]])
    WV, VW, WW = W @ V, V @ W, W @ W
    WVW = WV @ W
    Q = -0.5 * V + c * (WV + VW - WVW) - d * (W @ WV + VW @ W - 3.0 * WVW) + e * (WVW @ W + W @ WVW)
    J = np.eye(3) - b * W + c * WW
    out = np.zeros((6, 6))
    out[:3, :3] = J
    out[3:, 3:] = J
    out[:3, 3:] = Q
    return out


def se3_inverse(g: np.ndarray) -> np.ndarray:
    """Inverse of (..., 4, 4) rigid transforms."""
    g = np.asarray(g, dtype=float)
    Rt = np.swapaxes(g[..., :3, :3], -1, -2)
    out = np.zeros_like(g)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, g[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def adjoint(g: np.ndarray) -> np.ndarray:
    """Ad_g (..., 6, 6) for twists [v, w]: Ad_g = [[R, p^ R], [0, R]]."""
    g = np.asarray(g, dtype=float)
    R, p = g[..., :3, :3], g[..., :3, 3]
    out = np.zeros(g.shape[:-2] + (6, 6))
    out[..., :3, :3] = R
    out[..., :3, 3:] = skew(p) @ R
    out[..., 3:, 3:] = R
    return out


def adjoint_inverse(g: np.ndarray) -> np.ndarray:
    """Ad_g^-1 = Ad_{g^-1} = [[R^T, -R^T p^], [0, R^T]], without a matrix inverse."""
    g = np.asarray(g, dtype=float)
    Rt = np.swapaxes(g[..., :3, :3], -1, -2)
    p = g[..., :3, 3]
    out = np.zeros(g.shape[:-2] + (6, 6))
    out[..., :3, :3] = Rt
    out[..., :3, 3:] = -Rt @ skew(p)
    out[..., 3:, 3:] = Rt
    return out
