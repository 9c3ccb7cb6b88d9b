"""Shape quantities of a constant-twist backbone g(s) = exp(s xi), s in [0, 1].

A constant twist traces a circular helix (a circle or a line in the limits). With
xi = [v, w]: the backbone's arc length is |v|, and the screw motion has axis direction
w/|w|, winding radius |w x v| / |w|^2 and axial advance (w . v) / |w| per unit s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .lie import se3_exp

__all__ = ["BackboneShape", "backbone_shape", "backbone_poses"]

# Rotation per unit s [rad] below which the backbone is treated as straight (no helix axis).
STRAIGHT_TOLERANCE = 1e-12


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
    scalar = xi.ndim == 1
    f = (lambda a: float(a)) if scalar else (lambda a: a)
    return BackboneShape(f(speed), f(curvature), f(angle), f(torsion), f(radius), f(pitch))


def backbone_poses(xi, s) -> np.ndarray:
    """Poses g(s) = exp(s xi) [m] in the base frame: (6,) x (num,) -> (num, 4, 4);
    (N, 6) x (num,) -> (N, num, 4, 4)."""
    xi = np.asarray(xi, dtype=float)
    s = np.asarray(s, dtype=float)
    return se3_exp(s[:, None] * xi[..., None, :])
