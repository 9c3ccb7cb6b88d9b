"""Shape quantities of a constant-twist backbone g(s) = exp(s xi), s in [0, 1].

A constant twist traces a circular helix (a circle or a line in the limits). With
xi = [v, w]: the backbone's arc length is |v|, and the screw motion has axis direction
w/|w|, winding radius |w x v| / |w|^2 and axial advance (w . v) / |w| per unit s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..lie.se3 import _SMALL_ANGLE

__all__ = ["BackboneShape", "backbone_shape", "backbone_poses"]

# Rotation per unit s [rad] below which the backbone is treated as straight (no helix axis).
STRAIGHT_TOLERANCE = 1e-12

_BOTTOM_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_BOTTOM_ROW.setflags(write=False)


@dataclass(frozen=True)
class BackboneShape:
    """Derived quantities of a twist; each field is a float or an (N,) array.

    arc_length: backbone length |v| [m].
    curvature: length-scaled curvature kappa * L, the total bending angle [rad].
    bending_plane_angle: direction the backbone bends towards, in the base y-z plane,
        measured from +y towards +z [rad]; 0 for a straight backbone.
    torsion: length-scaled (Frenet) torsion tau * L [rad]; equals wx when v is along x.
    helix_radius: winding radius of the helix [m], NaN for a straight backbone.
    helix_pitch: axial advance per full turn [m], NaN for a straight backbone.
    """

    arc_length: np.ndarray
    curvature: np.ndarray
    bending_plane_angle: np.ndarray
    torsion: np.ndarray
    helix_radius: np.ndarray
    helix_pitch: np.ndarray


def backbone_shape(xi) -> BackboneShape:
    """Shape of the backbone for (6,) or (N, 6) twists."""
    xi = np.asarray(xi, dtype=float)
    if xi.shape == (6,):
        return _shape_of_one(*xi.tolist())
    v, w = xi[..., :3], xi[..., 3:]
    speed = np.linalg.norm(v, axis=-1)
    rate = np.linalg.norm(w, axis=-1)
    wxv = np.cross(w, v)
    wdv = np.sum(w * v, axis=-1)
    moving = speed > 0
    safe_speed = np.where(moving, speed, 1.0)
    # curvature * L = |w x v| / |v|, torsion * L = (w . v) / |v| (per unit s, i.e. per arm length)
    curvature = np.where(moving, np.linalg.norm(wxv, axis=-1) / safe_speed, 0.0)
    torsion = np.where(moving, wdv / safe_speed, 0.0)
    # The tangent turns towards w x t: bending direction in the base cross-section.
    bend_dir = np.cross(w, np.where(moving[..., None], v / safe_speed[..., None], 0.0))
    angle = np.where(curvature > STRAIGHT_TOLERANCE, np.arctan2(bend_dir[..., 2], bend_dir[..., 1]), 0.0)
    helical = rate > STRAIGHT_TOLERANCE
    safe_rate = np.where(helical, rate, 1.0)
    radius = np.where(helical, np.linalg.norm(wxv, axis=-1) / safe_rate**2, np.nan)
    pitch = np.where(helical, 2.0 * np.pi * wdv / safe_rate**2, np.nan)
    return BackboneShape(speed, curvature, angle, torsion, radius, pitch)


def _shape_of_one(vx, vy, vz, wx, wy, wz) -> BackboneShape:
    """backbone_shape of one twist in Python floats: the same operations as the batched path."""
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    rate = math.sqrt(wx * wx + wy * wy + wz * wz)
    cx, cy, cz = wy * vz - wz * vy, wz * vx - wx * vz, wx * vy - wy * vx  # w x v
    wdv = wx * vx + wy * vy + wz * vz
    curvature = torsion = angle = 0.0
    if speed > 0:
        curvature = math.sqrt(cx * cx + cy * cy + cz * cz) / speed
        torsion = wdv / speed
        tx, ty, tz = vx / speed, vy / speed, vz / speed
        if curvature > STRAIGHT_TOLERANCE:
            angle = math.atan2(wx * ty - wy * tx, wz * tx - wx * tz)  # (w x t) . z, (w x t) . y
    radius = pitch = math.nan
    if rate > STRAIGHT_TOLERANCE:
        radius = math.sqrt(cx * cx + cy * cy + cz * cz) / rate**2
        pitch = 2.0 * math.pi * wdv / rate**2
    return BackboneShape(speed, curvature, angle, torsion, radius, pitch)


def backbone_poses(xi, s) -> np.ndarray:
    """Poses g(s) = exp(s xi) [m] in the base frame: (6,) x (num,) -> (num, 4, 4);
    (N, 6) x (num,) -> (N, num, 4, 4).

    exp(s xi) = [[I + a W + b W^2, s v + b W v + c W^2 v], [0, 1]] with W = hat(w), t = |w|,
    a = sin(s t) / t, b = (1 - cos(s t)) / t^2, c = (s t - sin(s t)) / t^3: the top rows of
    all poses are one product of the coefficients [1, s, a, b, c] with five constant rows.
    """
    xi = np.asarray(xi, dtype=float)
    s = np.asarray(s, dtype=float)
    if xi.shape == (6,):
        # Python floats for the twist's own terms: far cheaper than numpy on 3-vectors.
        entries = _pose_rows(*xi.tolist())
        t = math.sqrt(entries[-1])
        rows = np.array(entries[:-1]).reshape(5, 12)
    else:
        entries = _pose_rows(*np.moveaxis(xi, -1, 0))
        t = np.sqrt(entries[-1])
        rows = np.stack(entries[:-1], axis=-1).reshape(xi.shape[:-1] + (5, 12))
    top = np.swapaxes(_arc_coefficients(t, s), -1, -2) @ rows  # (..., num, 12)
    out = np.empty(top.shape[:-1] + (4, 4))
    out[..., :3, :] = top.reshape(top.shape[:-1] + (3, 4))
    out[..., 3, :] = _BOTTOM_ROW
    return out


def _pose_rows(vx, vy, vz, wx, wy, wz) -> list:
    """The top 3 x 4 block of exp(s xi) is sum_k coefficient_k(s) row_k for the coefficients
    [1, s, a, b, c]: the 5 x 12 entries of those rows (I; v; W; W^2 and W v; W^2 v), then |w|^2.

    Only + - * on the arguments, so floats and arrays give bit-identical values; W^2 v is
    w x (w x v) rather than w (w . v) - |w|^2 v, which cancels.
    """
    o = wx - wx  # 0, as a float or an array
    i = o + 1.0
    cx, cy, cz = wy * vz - wz * vy, wz * vx - wx * vz, wx * vy - wy * vx
    dx, dy, dz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
    xx, yy, zz = wx * wx, wy * wy, wz * wz
    xy, xz, yz = wx * wy, wx * wz, wy * wz
    return [
        i, o, o, o, o, i, o, o, o, o, i, o,
        o, o, o, vx, o, o, o, vy, o, o, o, vz,
        o, -wz, wy, o, wz, o, -wx, o, -wy, wx, o, o,
        -(yy + zz), xy, xz, cx, xy, -(xx + zz), yz, cy, xz, yz, -(xx + yy), cz,
        o, o, o, dx, o, o, o, dy, o, o, o, dz,
        xx + yy + zz,
    ]  # fmt: skip


def _arc_coefficients(t, s) -> np.ndarray:
    """Coefficients [1, s, a, b, c] of :func:`backbone_poses` for rotation rates t [rad] (a
    float or an (...,) array) at arc parameters s (num,): shape (5, num) or (..., 5, num).

    The closed forms divide by t only, never by s t, so their rounding stays at eps |v| in
    the poses for every s; the series serves twists whose rotation s t stays below 1e-4
    over all of s, where t^3 would lose everything to underflow.
    """
    if isinstance(t, float):
        coef = np.empty((5, s.size))
        coef[0] = 1.0
        coef[1] = s
        series = t < _SMALL_ANGLE and t * _reach(s) < _SMALL_ANGLE
        (_series_coefficients if series else _closed_coefficients)(t, s, coef[2:])
        return coef
    coef = np.empty(t.shape + (5, s.size))
    coef[..., 0, :] = 1.0
    coef[..., 1, :] = s
    series = t < _SMALL_ANGLE
    if series.any():
        series &= t * _reach(s) < _SMALL_ANGLE
    _closed_coefficients(np.where(series, 1.0, t)[..., None], s, coef[..., 2:, :])  # 1: placeholder
    if series.any():
        tail = np.empty((int(series.sum()), 3, s.size))
        _series_coefficients(t[series][:, None], s, tail)
        coef[series, 2:, :] = tail
    return coef


def _reach(s: np.ndarray) -> float:
    """max |s| (0 for no samples)."""
    return float(np.max(np.abs(s))) if s.size else 0.0


def _closed_coefficients(t, s, out: np.ndarray) -> None:
    """a, b, c into out (..., 3, num); b as 2 sin^2(s t / 2) / t^2, which does not cancel."""
    theta = s * t
    sin_theta = np.sin(theta)
    np.divide(sin_theta, t, out=out[..., 0, :])
    half = np.sin(0.5 * theta)
    np.multiply(half, half * (2.0 / (t * t)), out=out[..., 1, :])
    np.divide(theta - sin_theta, t * t * t, out=out[..., 2, :])


def _series_coefficients(t, s, out: np.ndarray) -> None:
    """a, b, c into out (..., 3, num) by their Taylor series in s t (exact to double
    precision for s t < 1e-4)."""
    q = (s * t) * (s * t)
    out[..., 0, :] = s * (1.0 - q / 6.0 + q * q / 120.0)
    out[..., 1, :] = s * s * (0.5 - q / 24.0 + q * q / 720.0)
    out[..., 2, :] = s * s * s * (1.0 / 6.0 - q / 120.0 + q * q / 5040.0)
