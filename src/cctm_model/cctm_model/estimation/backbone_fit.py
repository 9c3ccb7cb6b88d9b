"""A constant twist fitted to points on the backbone itself at known arc positions s, in the
arm's base frame (g(0) = identity): the paper's camera-based measurement with tags on the
backbone. Tags of an arm's layout, off the backbone, are :mod:`.tag_fit`'s."""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from ..errors import FitError
from ..kinematics.backbone import backbone_poses
from ..lie.se3 import so3_log

__all__ = ["fit_twist_to_positions"]


def fit_twist_to_positions(
    s,
    positions,
    xi0,
    *,
    rotations=None,
    rotation_weight: float = 0.5,
    blind_ratio: float = 1e-7,
    tolerance: float = 1e-12,
    max_evaluations: int = 600,
) -> np.ndarray:
    """Twist xi (6,) [m, rad per unit s] whose backbone exp(s xi) passes closest (least
    squares) to ``positions`` (K, 3) [m] at normalised arc positions ``s`` (K,) in [0, 1].

    ``xi0`` (6,) starts the search (e.g. the model twist). Needs at least two points with
    s > 0 (six unknowns, three residuals per point). ``rotations`` (K, 3, 3), optional: the
    measured orientations of the backbone frame at the points, whose angular errors [rad]
    count ``rotation_weight`` [m/rad] each (e.g. position sigma / orientation sigma).
    Raises FitError when the input is unusable or the solver fails.
    """
    s, p, xi0, rotations = _checked_points(s, positions, xi0, rotations)
    if rotations is not None:
        rt = np.swapaxes(rotations, -1, -2)

    def residual(xi):
        g = backbone_poses(xi, s)
        r = (g[:, :3, 3] - p).ravel()
        if rotations is None:
            return r
        return np.concatenate([r, rotation_weight * so3_log(rt @ g[:, :3, :3]).ravel()])

    # Tags sample the backbone at discrete s: a rotation rate w of 2 pi / (tag spacing) would
    # put every tag back where a straight backbone has it (aliasing), and on a nearly
    # straight, noisy backbone the solver would drift off towards such rates. So |w_i| stays
    # below the Nyquist rate pi / (largest gap in s, from the base at s = 0), widened to
    # contain xi0 if it lies beyond. Bounded trust-region solver, tight tolerances: noiseless
    # points give the twist back to ~1e-10.
    gaps = np.diff(np.concatenate([[0.0], np.unique(s)]))
    w_max = np.maximum(np.pi / gaps.max() * 0.999, 1.5 * np.abs(xi0[3:]))
    lower = np.concatenate([np.full(3, -np.inf), -w_max])
    upper = np.concatenate([np.full(3, np.inf), w_max])
    result = least_squares(
        residual,
        xi0,
        method="trf",
        jac="2-point",
        bounds=(lower, upper),
        x_scale="jac",
        xtol=tolerance,
        ftol=tolerance,
        gtol=tolerance,
        max_nfev=max_evaluations,
    )
    if result.status < 0 or not np.all(np.isfinite(result.x)):
        raise FitError(f"twist fit failed: {result.message}")
    # status 0 (evaluation budget spent): the cost never rises, so x is the best found; only
    # directions the points barely see are still moving, and they matter least.
    xi = result.x
    # Central-difference Jacobian at the solution; reset the blind directions to xi0.
    h = 1e-6
    jac = np.stack([(residual(xi + h * e) - residual(xi - h * e)) / (2 * h) for e in np.eye(6)], axis=1)
    _, sv, vt = np.linalg.svd(jac, full_matrices=True)
    blind = vt[sv < blind_ratio * sv[0]]
    if len(blind):
        xi = xi + blind.T @ (blind @ (xi0 - xi))
    return xi


def _checked_points(s, positions, xi0, rotations):
    """s (K,), positions (K, 3) [m], xi0 (6,) and rotations (K, 3, 3) or None as float
    arrays; FitError when they do not match, are not finite, s leaves [0, 1] or fewer than
    two points have s > 0."""
    s = np.asarray(s, dtype=float).reshape(-1)
    p = np.asarray(positions, dtype=float)
    xi0 = np.asarray(xi0, dtype=float).reshape(-1)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] != s.size:
        raise FitError(f"positions must have shape ({s.size}, 3) to match s, got {p.shape}")
    if xi0.shape != (6,):
        raise FitError(f"xi0 must have 6 components, got {xi0.size}")
    if not (np.all(np.isfinite(s)) and np.all(np.isfinite(p)) and np.all(np.isfinite(xi0))):
        raise FitError("s, positions and xi0 must be finite")
    if np.any((s < 0) | (s > 1)):
        raise FitError(f"arc positions must lie in [0, 1], got {s.tolist()}")
    if np.count_nonzero(s > 0) < 2:
        raise FitError(f"need at least two points with s > 0 to fit a twist, got {np.count_nonzero(s > 0)}")
    if rotations is not None:
        rotations = np.asarray(rotations, dtype=float)
        if rotations.shape != (s.size, 3, 3) or not np.all(np.isfinite(rotations)):
            raise FitError(f"rotations must be finite with shape ({s.size}, 3, 3), got {rotations.shape}")
    return s, p, xi0, rotations
