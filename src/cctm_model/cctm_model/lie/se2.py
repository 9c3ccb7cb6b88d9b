"""SE(2): the planar case of the paper's worked example, in closed form."""

from __future__ import annotations

import numpy as np

from .so3 import _SMALL_ANGLE

__all__ = ["se2_exp", "se2_adjoint", "se2_to_se3"]


def se2_exp(xi: np.ndarray) -> np.ndarray:
    """(..., 3) planar twists [vx, vy, w] -> (..., 3, 3) homogeneous transforms."""
    xi = np.asarray(xi, dtype=float)
    vx, vy, w = xi[..., 0], xi[..., 1], xi[..., 2]
    small = np.abs(w) < _SMALL_ANGLE
    ws = np.where(small, 1.0, w)
    a = np.where(small, 1.0 - w**2 / 6.0, np.sin(ws) / ws)  # sin w / w
    b = np.where(small, w / 2.0 - w**3 / 24.0, (1.0 - np.cos(ws)) / ws)  # (1 - cos w) / w
    out = np.zeros(xi.shape[:-1] + (3, 3))
    c, s = np.cos(w), np.sin(w)
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = c, -s, s, c
    out[..., 0, 2] = a * vx - b * vy
    out[..., 1, 2] = b * vx + a * vy
    out[..., 2, 2] = 1.0
    return out


def se2_adjoint(g: np.ndarray) -> np.ndarray:
    """Ad_g of SE(2) for twists [vx, vy, w]: [[R, (y, -x)^T], [0, 1]]."""
    g = np.asarray(g, dtype=float)
    out = np.zeros(g.shape[:-2] + (3, 3))
    out[..., :2, :2] = g[..., :2, :2]
    out[..., 0, 2] = g[..., 1, 2]
    out[..., 1, 2] = -g[..., 0, 2]
    out[..., 2, 2] = 1.0
    return out


def se2_to_se3(g: np.ndarray) -> np.ndarray:
    """Embed (..., 3, 3) planar transforms (x-y plane) into (..., 4, 4) SE(3)."""
    g = np.asarray(g, dtype=float)
    out = np.zeros(g.shape[:-2] + (4, 4))
    out[..., :2, :2] = g[..., :2, :2]
    out[..., :2, 3] = g[..., :2, 2]
    out[..., 2, 2] = 1.0
    out[..., 3, 3] = 1.0
    return out
