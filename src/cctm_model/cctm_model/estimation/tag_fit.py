"""Fitting a constant twist to measured tags (the paper's camera-based measurement), or a
strain linear in s (``strain="linear"``), by a multi-start search or, capture after capture,
by tracking from the previous twist (``track=True``).

The paper locates tags on the arm with a camera and fits the base-curve twist to their
positions (MATLAB ``fminsearch``). Here scipy least squares does it, in two forms:

- :func:`fit_twist_to_positions` (in :mod:`.backbone_fit`, importable from here): points
  on the backbone itself at arc positions s, in the arm's base frame (g(0) = identity);
- :func:`fit_tags`: tags of an arm's layout (``tags:`` of the arm file), each glued to a
  muscle with a mount offset, measured by a detector in the camera frame; the camera ->
  base transform comes from a known extrinsic or from the layout's base tag at s = 0.
  :func:`~.extrinsic.estimate_base_transform` (in :mod:`.extrinsic`) estimates
  that transform over many captures.

A tag's pose in the arm base frame is g_tag(xi) = exp(s xi) g_oi g_offset.

What positions can and cannot tell: the tangent at s = 0 fixes v, the curve's bending
fixes the part of w across v, and for a curved backbone the helix's torsion fixes the rest.
For a straight backbone the rotation about the tangent leaves no trace in the positions of
backbone points (tags off the backbone do see it), and on a nearly straight, noisy one a
tight helix of a few millimetres' radius fits the noise: the fitted torsion is then
meaningless and the curvature has a noise floor. Two defences: directions to which the
data are blind (singular values of the Jacobian below ``blind_ratio`` times the largest)
are put back to the initial twist's values after the fit; and the measured orientations,
when used, make every direction observable.

The constant twist's problem is :class:`~.twist_problem.TwistProblem` (compiled residuals
and Jacobian), the loop of the tracking fit :mod:`.levenberg_marquardt`.

(Over 450 lines: the capture checks and layout helpers that the extrinsic and section fits
share stay beside the fit they were written for, and the tracking fit shares its rules.)
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.optimize import least_squares

from ..config import TagLayout
from ..errors import FitError, UnknownTagWarning
from ..kinematics.backbone import backbone_poses
from ..lie.se3 import (
    se3_inverse,
    se3_log_near,
)
from .backbone_fit import fit_twist_to_positions
from .levenberg_marquardt import levenberg_marquardt, robust_cost
from .linear_strain import LinearStrainProblem, constant_start, linear_strain_poses, mean_twist
from .twist_problem import TwistProblem

__all__ = [
    "DEFAULT_ROTATION_WEIGHT",
    "DEFAULT_LOSS_SCALE",
    "DEFAULT_OUTLIER_THRESHOLD",
    "DEFAULT_TRACK_JUMP",
    "DEFAULT_TRACK_OUTLIERS",
    "DEFAULT_TRACK_RMS",
    "STRAIN_MODELS",
    "FitError",
    "UnknownTagWarning",
    "TagFit",
    "fit_twist_to_positions",
    "layout_indices",
    "layout_of",
    "tag_mounts",
    "tag_poses",
    "fit_tags",
]

#: [m/rad] weight of an orientation error against a position error: position sigma over
#: orientation sigma of a tag (1 cm / 0.02 rad, camera_sim's defaults).
DEFAULT_ROTATION_WEIGHT = 0.5
#: [m] scale of the robust (soft_l1) loss: the tag localisation noise, ~1 cm in the paper.
DEFAULT_LOSS_SCALE = 0.01
#: [m] a tag whose position residual exceeds this after the robust fit is an outlier
#: (5 sigma of a 1 cm per-axis noise; a norm of 3 such axes exceeds it with p ~ 1e-5).
DEFAULT_OUTLIER_THRESHOLD = 0.05
#: [m] a tracking fit with a larger RMS hands the capture to the full search (three times the
#: loss scale: the tag noise of a good capture stays well below it).
DEFAULT_TRACK_RMS = 0.03
#: tags a tracking fit may reject as outliers and still answer (more: an outlier burst,
#: which the full search, with its several starts, handles).
DEFAULT_TRACK_OUTLIERS = 1
#: [m] the farthest a tracking fit may move a fitted tag from where the previous twist puts
#: it (further: the arm jumped, or captures were lost; the twist itself is a poor measure,
#: with 1 cm tag noise it scatters by tenths of a radian per unit s from capture to capture).
DEFAULT_TRACK_JUMP = 0.1
#: fit_tags' strain models: one constant twist (the paper's), or a strain linear in s.
STRAIN_MODELS = ("constant", "linear")


class _Arm(Protocol):
    """What the fits use of an ArmModel (the model calls the fits, not the reverse)."""

    name: str
    tags: TagLayout | None
    tag_mounts: np.ndarray  # (K, 4, 4) g_oi g_offset per marker, layout order
    pressure_limits: tuple[float, float]
    n_actuators: int

    def equilibrium_twist(self, p) -> np.ndarray: ...


# --- tags of a layout ------------------------------------------------------------------


def tag_mounts(layout: TagLayout, actuator_transforms: np.ndarray) -> np.ndarray:
    """(K, 4, 4) g_oi g_offset of every marker in layout order: the tag's pose relative to
    the backbone frame at its s (g_oi = identity for a tag on the backbone)."""
    out = np.stack(
        [
            m.offset if m.actuator is None else actuator_transforms[m.actuator] @ m.offset
            for m in layout.markers
        ]
    )
    out.setflags(write=False)
    return out


def layout_of(arm: _Arm, error=ValueError) -> TagLayout:
    """The arm's tag layout; ``error`` (ValueError by default) for an arm without one."""
    if arm.tags is None:
        raise error(f"arm {arm.name!r} has no tag layout (no 'tags:' section in its arm file)")
    return arm.tags


def layout_indices(layout: TagLayout, ids=None) -> list[int]:
    """Layout positions of tag ids (a number or a sequence; None: every tag, in layout
    order); ValueError naming the unknown ones."""
    if ids is None:
        return list(range(len(layout.markers)))
    ids = np.atleast_1d(ids).tolist()
    index = {m.id: k for k, m in enumerate(layout.markers)}
    unknown = [int(i) for i in ids if int(i) not in index]
    if unknown:
        raise ValueError(f"unknown tag id(s) {unknown} (layout ids: {layout.ids})")
    return [index[int(i)] for i in ids]


def tag_poses(arm: _Arm, xi, ids=None) -> np.ndarray:
    """Predicted tag poses exp(s xi) g_oi g_offset [m] in the arm base frame for twist xi:
    (6,) -> (K, 4, 4), (N, 6) -> (N, K, 4, 4); ``ids`` in the order given (default: layout
    order). Raises ValueError for an arm without tags or an unknown id."""
    layout = layout_of(arm)
    k = layout_indices(layout, ids)
    s = np.array([layout.markers[j].s for j in k])
    return backbone_poses(xi, s) @ arm.tag_mounts[k]


@dataclass(frozen=True)
class TagFit:
    """A twist fitted to one capture of tags (see :func:`fit_tags`).

    twist: (6,) [m, rad per unit s]. base_transform: (4, 4) camera frame -> arm base frame
    used (p_base = T p_cam; identity for frame="base"). ids: (K,) the capture's ids as given.
    residuals: (K,) position residual |predicted - measured| per tag [m], in the order given
    (NaN for ignored unknown ids; about 0 for the base tag that aligned the frame). rms: [m]
    root mean square of the residuals of the tags used (inliers, alignment tag excluded).
    covariance: (6, 6) of the twist, Gauss-Newton (J^T J)^+ times the residual variance
    (NaN without redundant residuals; zero in blind directions; base_transform taken as
    exact). outliers: ids rejected by
    the robust fit. used: ids of the tags that entered the final fit. blind_directions:
    (b, 6) unit twist directions the tags did not see, left at the start's values.
    tracked: the tracking fit from the previous twist answered (``fit_tags(track=True)``);
    note: why the full search ran instead ("" when it was not asked to track). strain:
    "constant" or "linear"; strain_coefficients: (12,) [xi_0, xi_1] of a linear strain (the
    twist is then their mean strain; covariance is the twist's), else None.
    ``poses(s)`` and ``tip_pose``: the fitted backbone, for either model.
    """

    twist: np.ndarray
    base_transform: np.ndarray
    ids: tuple[int, ...]
    residuals: np.ndarray
    rms: float
    covariance: np.ndarray
    outliers: tuple[int, ...]
    used: tuple[int, ...]
    blind_directions: np.ndarray
    tracked: bool = False
    note: str = ""
    strain: str = "constant"
    strain_coefficients: np.ndarray | None = None

    def poses(self, s) -> np.ndarray:
        """(k, 4, 4) the fitted backbone's poses [m] in the arm base frame at arc positions s
        (k,) (s = 1 the tip): exp(s xi) for a constant strain, the Magnus integration of
        xi_0 + s xi_1 for a linear one. Never extrapolate the twist by hand: for a linear
        strain exp(twist) is not the tip."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        if self.strain_coefficients is not None:
            return linear_strain_poses(self.strain_coefficients, s)
        return backbone_poses(self.twist, s)

    @property
    def tip_pose(self) -> np.ndarray:
        """(4, 4) the fitted backbone's pose at s = 1 [m], in the arm base frame."""
        return self.poses([1.0])[0]


def _check_poses(poses, k: int, what: str) -> np.ndarray:
    poses = np.asarray(poses, dtype=float)
    if poses.shape != (k, 4, 4):
        raise FitError(f"{what} must have shape ({k}, 4, 4) to match the ids, got {poses.shape}")
    if not np.all(np.isfinite(poses)):
        raise FitError(f"{what} must be finite")
    return poses


def _check_transform(T, what: str) -> np.ndarray:
    T = np.array(T, dtype=float)  # a copy: the result must not alias the caller's array
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise FitError(f"{what} must be a finite (4, 4) transform, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise FitError(f"{what} must be a rigid transform (its rotation is not orthonormal)")
    return T


def _capture_ids(ids) -> list[int]:
    ids = np.atleast_1d(np.asarray(ids))
    # integers, or floats that are whole (6.0 from a CSV); strings and the rest are refused
    whole = ids.dtype.kind in "iu" or (ids.dtype.kind == "f" and bool(np.all(np.mod(ids, 1) == 0)))
    if ids.ndim != 1 or not whole:
        raise FitError(f"tag ids must be a 1-d sequence of integers, got {ids!r}")
    out = [int(i) for i in ids]
    dup = sorted({i for i in out if out.count(i) > 1})
    if dup:
        raise FitError(f"tag id(s) {dup} appear more than once in the capture")
    return out


def _known(layout: TagLayout, ids: list[int]) -> tuple[list[int], list[int]]:
    """(positions in the capture, positions in the layout) of the known ids; warns about
    the others (UnknownTagWarning)."""
    index = {m.id: k for k, m in enumerate(layout.markers)}
    unknown = [i for i in ids if i not in index]
    if unknown:
        warnings.warn(
            f"tag id(s) {unknown} are not in the arm's layout; ignored", UnknownTagWarning, stacklevel=3
        )
    rows = [r for r, i in enumerate(ids) if i in index]
    return rows, [index[ids[r]] for r in rows]


def _minimum(orientations: bool) -> int:
    """Tags with s > 0 a twist needs: 6 unknowns, 3 residuals per tag from positions (2
    tags), 6 with orientations (1 tag). Tags at s = 0 carry no twist information."""
    return 1 if orientations else 2


def _solve(
    problem: TwistProblem, x0, mask, bounds, loss: str, scale: float, tolerance: float, max_evaluations: int
) -> np.ndarray:
    x0 = np.clip(x0, bounds[0], bounds[1])
    if getattr(problem, "levenberg_marquardt", None) is not None:
        # The compiled Levenberg-Marquardt loop first (tens of us a run): scipy's trust region
        # then starts at (or next to) the minimum and only confirms it to ``tolerance``, in a
        # few of its own iterations (each some hundred us of Python) instead of tens.
        x0, _, used = levenberg_marquardt(
            problem, x0, mask, None if loss == "linear" else scale, bounds, tolerance, max_evaluations - 1
        )
        max_evaluations = max(1, max_evaluations - used)  # the caller's budget covers both
    result = least_squares(
        problem.residual,
        x0,
        args=(mask,),
        method="trf",
        jac=problem.jacobian,
        bounds=bounds,
        x_scale="jac",
        loss=loss,
        f_scale=scale,
        xtol=tolerance,
        ftol=tolerance,
        gtol=tolerance,
        max_nfev=max_evaluations,
    )
    # status 0 (budget spent) still leaves the best point found: the cost never rises.
    if result.status < 0 or not np.all(np.isfinite(result.x)):
        raise FitError(f"twist fit failed: {result.message}")
    return result.x


def _starts(arm: _Arm, xi0, problem: TwistProblem, mask) -> list[np.ndarray]:
    """Initial twists: the caller's, the model at rest (lowest pressure), the straight,
    untwisted arm of the same length, and the twist of the measured pose of the farthest
    tag, log(Q g_mount^-1) / s on the branch nearest the rest twist's (exact for noiseless
    data; the helical arm turns more than half a turn, beyond se3_log's principal branch)."""
    rest = np.asarray(arm.equilibrium_twist(np.full(arm.n_actuators, arm.pressure_limits[0])), dtype=float)
    straight = np.zeros(6)
    straight[0] = np.linalg.norm(rest[:3])
    starts = [] if xi0 is None else [np.asarray(xi0, dtype=float)]
    starts += [rest, straight]
    far = int(np.argmax(np.where(mask, problem.s, -1.0)))
    if problem.s[far] > 0:
        Q = np.eye(4)
        Q[:3, :3], Q[:3, 3] = problem.rt[far].T, problem.q[far]
        starts.append(
            se3_log_near(
                Q @ se3_inverse(problem.mounts[far]), (xi0 if xi0 is not None else rest) * problem.s[far]
            )
            / problem.s[far]
        )
    return starts


def fit_tags(
    arm: _Arm,
    ids,
    poses,
    *,
    frame: str = "camera",
    base_transform=None,
    xi0=None,
    orientations: bool = False,
    robust: bool = True,
    rotation_weight: float = DEFAULT_ROTATION_WEIGHT,
    loss_scale: float = DEFAULT_LOSS_SCALE,
    outlier_threshold: float = DEFAULT_OUTLIER_THRESHOLD,
    blind_ratio: float = 1e-7,
    tolerance: float = 1e-12,
    max_evaluations: int = 600,
    track: bool = False,
    strain: str = "constant",
    track_rms: float = DEFAULT_TRACK_RMS,
    track_outliers: int = DEFAULT_TRACK_OUTLIERS,
    track_jump: float = DEFAULT_TRACK_JUMP,
) -> TagFit:
    """The twist whose predicted tags exp(s xi) g_oi g_offset best match one capture.

    ids: (K,) tag ids; poses: (K, 4, 4) their measured poses [m]. Ids not in the layout are
    ignored with an UnknownTagWarning. frame="base": poses already in the arm base frame.
    frame="camera": in the camera frame, mapped by ``base_transform`` T (camera -> base,
    p_base = T p_cam) when given, else by the layout's base tag: T = g_base_tag @ inv(its
    measured pose) (that tag then aligns the frame and is not fitted).

    Positions always count [m]; with ``orientations`` also each tag's rotation error
    [rad] times ``rotation_weight`` [m/rad] (position sigma / orientation sigma).
    Needs at least 2 fitted tags with s > 0 (1 with orientations), else FitError.

    ``robust``: the fit uses scipy's soft_l1 loss with scale ``loss_scale`` [m] on every
    residual component, then drops the worst tag while its position residual exceeds
    ``outlier_threshold`` [m] (as long as the minimum stays) and refits; the final twist is
    the plain least-squares optimum over the remaining tags. Starts: ``xi0``, the model at
    rest, the straight arm and the farthest tag's own pose; the best one is refined. The
    result is never worse (RMS position residual over the tags used) than any start.

    ``track`` (with ``xi0``, the previous capture's twist): first one Levenberg-Marquardt run
    from xi0 alone (exact Jacobians, the robust weights updated in the same loop, the same
    outlier rule), kept when it converges, its RMS is at most ``track_rms`` [m], it rejected
    at most ``track_outliers`` tags and it moved no fitted tag by more than ``track_jump`` [m]
    from where xi0 puts it; else the multi-start search above runs, and the result's
    ``note`` says why. ``tracked`` tells which answered.

    ``strain``: "constant" (the paper's model: one twist xi) or "linear" (xi(s) = xi_0 + s xi_1,
    12 parameters, the poses by a Magnus integration, :mod:`.linear_strain`): the strain of a
    loaded arm varies along s, and a constant twist fitted to tags at s < 1 extrapolates a
    biased tip. The same starts (as constant strains), robust rules and outlier handling; the
    result's ``twist`` is then the mean strain xi_0 + xi_1 / 2, ``strain_coefficients`` the 12.
    ``xi0`` may be 6 numbers (a constant strain) or, for "linear", 12.
    """
    layout = layout_of(arm, FitError)
    if strain not in STRAIN_MODELS:
        raise FitError(f"strain must be one of {', '.join(STRAIN_MODELS)}, got {strain!r}")
    ids = _capture_ids(ids)
    poses = _check_poses(poses, len(ids), "poses")
    xi0 = _check_start(xi0, 12 if strain == "linear" else 6)
    rows, k = _known(layout, ids)
    T, align = _base_frame(arm, layout, ids, poses, frame, base_transform)
    fitted = [j for j, r in enumerate(rows) if r != align]
    rows, k = [rows[j] for j in fitted], [k[j] for j in fitted]
    problem = (LinearStrainProblem if strain == "linear" else TwistProblem)(
        arm, k, T @ poses[rows], orientations, rotation_weight
    )
    if strain == "linear" and xi0 is not None and xi0.size == 6:
        xi0 = constant_start(xi0)
    need = _enough_tags(problem, orientations, ids)
    mask = np.ones(len(k), dtype=bool)
    tracked, note = False, ""
    if track and xi0 is not None:
        limits = _TrackLimits(float(track_rms), int(track_outliers), float(track_jump))
        xi, note = _track(problem, xi0, mask, need, robust, loss_scale, outlier_threshold, limits)
        tracked = xi is not None
        if not tracked:
            mask[:] = True
            note = f"tracking failed ({note}): full search"
    elif track:
        note = "no previous twist to track from: full search"
    if tracked:
        starts = [xi0]
    else:
        if strain == "linear":  # the constant-twist starts as constant strains, xi0 itself first
            starts = [
                constant_start(x)
                for x in _starts(arm, None if xi0 is None else mean_twist(xi0), problem, mask)
            ]
            if xi0 is not None:
                starts[0] = xi0
        else:
            starts = _starts(arm, xi0, problem, mask)

        def solve(x, loss, bounds):
            return _solve(problem, x, mask, bounds, loss, loss_scale, tolerance, max_evaluations)

        if robust:
            xi = _robust_fit(problem, starts, mask, solve, loss_scale, outlier_threshold, need)
        else:
            bounds = problem.bounds(mask, starts)
            xi = min((solve(x, "linear", bounds) for x in starts), key=lambda x: problem.rms(x, mask))
    last = getattr(problem, "last_jacobian", None) if tracked else None
    jac = (
        last[2]
        if last is not None and np.array_equal(last[0], xi) and np.array_equal(last[3], mask)
        else None
    )
    xi, jac, blind = _settle(problem, xi, starts, mask, blind_ratio, jac)
    residuals = np.full(len(ids), np.nan)
    residuals[rows] = problem.position_residuals(xi)
    if align is not None:
        residuals[align] = np.linalg.norm(
            (T @ poses[align])[:3, 3] - tag_poses(arm, xi[:6], [layout.base])[0, :3, 3]  # s = 0: any strain
        )
    x = xi
    if strain == "linear":
        xi = mean_twist(x)
    return TagFit(
        twist=xi,
        base_transform=T,
        ids=tuple(ids),
        residuals=residuals,
        rms=problem.rms(x, mask),
        covariance=_covariance(problem, x, mask, jac, strain),
        outliers=tuple(ids[rows[j]] for j in np.flatnonzero(~mask)),
        used=tuple(ids[rows[j]] for j in np.flatnonzero(mask)),
        blind_directions=blind,
        tracked=tracked,
        note=note,
        strain=strain,
        strain_coefficients=x if strain == "linear" else None,
    )


def _check_start(xi0, n: int = 6) -> np.ndarray | None:
    """The caller's start twist (6,) (or, n = 12, linear-strain coefficients (12,)) as floats,
    or None; FitError when it is not 6 (or n) finite numbers."""
    if xi0 is None:
        return None
    xi0 = np.asarray(xi0, dtype=float).reshape(-1)
    if xi0.shape not in {(6,), (n,)} or not np.all(np.isfinite(xi0)):
        raise FitError(f"xi0 must be {'6 or 12' if n == 12 else 6} finite numbers, got {xi0.tolist()}")
    return xi0


def _enough_tags(problem: TwistProblem, orientations: bool, ids) -> int:
    """The tags with s > 0 a twist needs (:func:`_minimum`); FitError when the capture has
    fewer."""
    need = _minimum(orientations)
    n_moving = int(np.count_nonzero(problem.s > 0))
    if n_moving < need:
        what = "positions and orientations" if orientations else "positions"
        raise FitError(
            f"a twist from tag {what} needs at least {need} known tag(s) with s > 0 besides the base "
            f"tag, got {n_moving} (ids {ids})"
        )
    return need


def _covariance(problem: TwistProblem, xi, mask, jac, strain: str = "constant") -> np.ndarray:
    """(6, 6) Gauss-Newton covariance (J^T J)^+ times the residual variance at ``xi``; NaN
    without redundant residuals. For a linear strain, that of the mean strain xi_0 + xi_1 / 2."""
    r = problem.residual(xi, mask)
    dof = r.size - np.linalg.matrix_rank(jac)
    if dof <= 0:
        return np.full((6, 6), np.nan)
    C = (r @ r / dof) * np.linalg.pinv(jac.T @ jac)
    if strain == "linear":
        M = np.hstack([np.eye(6), 0.5 * np.eye(6)])
        C = M @ C @ M.T
    return C


def _base_frame(arm: _Arm, layout: TagLayout, ids: list[int], poses, frame: str, base_transform):
    """The camera -> base transform T (4, 4) of a capture and the capture row of the tag that
    aligned the camera frame (None when T was given, or for frame="base"); FitError when the
    frame cannot be aligned."""
    if frame == "base":
        return np.eye(4), None
    if frame != "camera":
        raise FitError(f"frame must be 'camera' or 'base', got {frame!r}")
    if base_transform is not None:
        return _check_transform(base_transform, "base_transform"), None
    if layout.base is None:
        raise FitError(
            f"arm {arm.name!r}: poses in the camera frame need a base_transform, or a base tag in the "
            "layout ('tags.base')"
        )
    if layout.base not in ids:
        raise FitError(
            f"the base tag {layout.base} is not in the capture (ids: {ids}), so the camera frame cannot "
            "be aligned; pass base_transform"
        )
    align = ids.index(layout.base)
    return tag_poses(arm, np.zeros(6), [layout.base])[0] @ se3_inverse(poses[align]), align


def _robust_fit(
    problem: TwistProblem, starts, mask, solve, loss_scale: float, outlier_threshold: float, need
):
    """Each start to the robust (soft_l1) optimum, the lowest robust cost kept; then the worst
    tag dropped from ``mask`` (in place) while its position residual exceeds
    ``outlier_threshold`` [m] and the minimum ``need`` of tags with s > 0 stays, refitting
    each time; the plain least-squares optimum over the remaining tags."""
    bounds = problem.bounds(mask, starts)
    xi = min(
        (solve(x, "soft_l1", bounds) for x in starts),
        key=lambda x: robust_cost(problem.residual(x, mask), loss_scale),
    )
    while (worst := _outlier(problem, xi, mask, outlier_threshold, need)) is not None:
        mask[worst] = False
        bounds = problem.bounds(mask, starts)
        xi = solve(xi, "soft_l1", bounds)
    return solve(xi, "linear", bounds)


def _outlier(problem: TwistProblem, x, mask, outlier_threshold: float, need: int) -> int | None:
    """The tag to drop at x: the worst of ``mask`` when its position residual exceeds
    ``outlier_threshold`` [m] and dropping it leaves the ``need`` tags with s > 0; else None."""
    res = np.where(mask, problem.position_residuals(x), -np.inf)
    worst = int(np.argmax(res))
    if res[worst] <= outlier_threshold or (
        problem.s[worst] > 0 and np.count_nonzero(mask & (problem.s > 0)) <= need
    ):
        return None
    return worst


def _settle(problem: TwistProblem, xi, starts, mask, blind_ratio: float, jac=None):
    """The fitted twist with its blind directions (singular values below ``blind_ratio``
    times the largest) put back to the first start's values, or the best start when it fits
    the tags used better; with its Jacobian (m, 6) and the blind directions (b, 6). ``jac``:
    the Jacobian at xi when the caller has it."""
    if jac is None:
        jac = problem.jacobian(xi, mask)
    _, sv, vt = np.linalg.svd(jac, full_matrices=True)
    blind = vt[np.concatenate([sv, np.zeros(problem.n_params - sv.size)]) < blind_ratio * sv[0]]
    if len(blind):
        reference = starts[0]
        xi = xi + blind.T @ (blind @ (reference - xi))
    # Never worse than a start on the tags used (the solver is local; a start may win).
    best_start = min(starts, key=lambda x: problem.rms(x, mask))
    if problem.rms(best_start, mask) < problem.rms(xi, mask):
        xi = best_start
        jac = problem.jacobian(xi, mask)
    return xi, jac, blind


@dataclass(frozen=True)
class _TrackLimits:
    rms: float  # [m]
    outliers: int
    jump: float  # [m]


def _track(problem: TwistProblem, xi0, mask, need: int, robust: bool, loss_scale, outlier_threshold, limits):
    """The tracking fit from xi0: plain Levenberg-Marquardt, and where a tag is far off,
    robust Levenberg-Marquardt, the outlier rule of :func:`_robust_fit` (``mask`` updated in
    place) and plain least squares on the tags kept. -> (twist, "") when it passes the checks
    of ``limits``, else (None, why)."""
    bounds = problem.bounds(mask, [xi0])
    # A rough plain fit first (1e-4: a few steps), enough to see whether a tag is far off.
    x, ok, _ = levenberg_marquardt(problem, xi0, mask, None, bounds, 1e-4)
    # A capture whose plain fit leaves every tag within half the outlier threshold has no tag
    # the robust pass could reject (it moves residuals by far less): the plain fit, finished,
    # is what the robust pass, the outlier rule and the final plain fit would give. Only the
    # others pay for the robust pass, from the rough fit (from xi0 when that did not converge).
    if robust and (not ok or problem.position_residuals(x)[mask].max() > 0.5 * outlier_threshold):
        # the robust passes only pick the inliers and the start of the last, plain one: 1e-6 will do
        x, ok, _ = levenberg_marquardt(problem, x if ok else xi0, mask, loss_scale, bounds, 1e-6)
        while ok and (worst := _outlier(problem, x, mask, outlier_threshold, need)) is not None:
            mask[worst] = False
            if np.count_nonzero(~mask) > limits.outliers:
                return None, f"more than {limits.outliers} outlier(s)"
            x, ok, _ = levenberg_marquardt(problem, x, mask, loss_scale, bounds, 1e-6)
    if ok:
        x, ok, _ = levenberg_marquardt(problem, x, mask, None, bounds, 1e-10)
    if not ok:
        return None, "no convergence from the previous twist"
    moved = problem.tag_positions(np.stack([x, xi0]), mask)
    jump = float(np.linalg.norm(moved[0] - moved[1], axis=-1).max())
    if jump > limits.jump:
        return None, f"a jump from the previous twist (a tag moved {jump * 1e3:.0f} mm)"
    rms = problem.rms(x, mask)
    if rms > limits.rms:
        return None, f"RMS {rms * 1e3:.1f} mm above {limits.rms * 1e3:.1f} mm"
    return x, ""
