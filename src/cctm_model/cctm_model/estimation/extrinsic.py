"""The camera -> arm base transform of a rig, estimated over many captures of an arm's tags
(:func:`estimate_base_transform`): the average of the base tag's per-capture estimates,
refined by one robust joint fit of the transform and a twist per capture, and the
refinement kept only when the data say it is better.

Why the guards. The joint fit explains every tag by a constant twist per capture. A real arm
is no constant twist (gravity, hysteresis, mounting errors), and the transform is the one
unknown shared by all captures: a joint fit left alone moves it to soak up the model's
systematic error, away from the base tag that measures it directly (on a real rig: 12-15 mm
and 0.5 deg). So the refined transform is kept only when (1) the solver converged, (2) it
lowers the robust joint cost, (3) it stays within the base tag's own uncertainty of the
average (3 standard errors of the mean of the per-capture estimates: a move beyond that is
no noise the other tags averaged out but a bias they carried in), and (4) it lowers the
cross-validated cost: fitted without some captures, it must explain those captures better
than the average does. Otherwise the average is returned, with a note saying which test
failed.

(Over 400 lines: the joint problem's residual and its analytic Jacobian, and the tests that
decide whether its answer is kept, belong together.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import csr_matrix

from ..errors import FitError
from ..kinematics.backbone import backbone_poses
from ..lie.se3 import (
    se3_exp,
    se3_inverse,
    se3_log,
    se3_right_jacobian,
    skew,
    so3_log,
    so3_right_jacobian_inverse,
)
from .levenberg_marquardt import robust_cost
from .tag_fit import (
    DEFAULT_LOSS_SCALE,
    DEFAULT_OUTLIER_THRESHOLD,
    DEFAULT_ROTATION_WEIGHT,
    _Arm,
    _capture_ids,
    _check_poses,
    _check_transform,
    _known,
    _minimum,
    fit_tags,
    layout_of,
)

__all__ = ["BaseTransformEstimate", "estimate_base_transform", "transform_change"]

#: A refined transform farther from the average than this many standard errors of the
#: base tag's per-capture estimates is a bias, not averaged-out noise (module doc).
MAX_STANDARD_ERRORS = 3.0
#: Rounds of the joint fit's outlier rejection.
_OUTLIER_ROUNDS = 5


def transform_change(T: np.ndarray, reference: np.ndarray) -> tuple[float, float]:
    """(translation [m], rotation angle [rad]) of camera -> base T against ``reference``,
    measured where it matters, at the arm: D = T reference^-1 maps the reference's base frame
    to T's; its translation is how far the arm base's origin moves (not the camera's origin,
    which a small rotation moves by the camera distance times the angle)."""
    D = T @ se3_inverse(reference)
    return float(np.linalg.norm(D[:3, 3])), float(np.linalg.norm(so3_log(D[:3, :3])))


@dataclass(frozen=True)
class BaseTransformEstimate:
    """The camera -> arm base transform of a rig, from many captures (see
    :func:`estimate_base_transform`).

    transform: (4, 4) the estimate, p_base = T p_cam: the refined transform when it was
    kept (``kept``), else the average. average: (4, 4) the proper average of the per-capture
    base-tag estimates g_base_tag inv(measured base tag) (chordal mean of the rotations, mean
    of the translations), or the caller's ``initial``, where the refinement started.
    twists: (C, 6) each capture's twist at ``transform`` (NaN for captures that could not
    give one). rms: [m] RMS position residual of the inlier tags at ``transform`` (NaN
    without refinement). refined: indices of the captures whose twists entered the joint
    fit. kept: the refined transform was kept. note: how the estimate was reached, and why
    the refinement was not kept when it was not. candidate: (4, 4) the refined transform,
    kept or not (None without refinement). average_rms, candidate_rms [m]: the inlier RMS at
    the average and at the candidate. cv_costs: (average, candidate) cross-validated robust
    costs [m^2] (NaN when not computed). iterations: residual evaluations of the joint fit;
    status: why it stopped. outliers: (capture, tag id) sightings the robust fit rejected.
    """

    transform: np.ndarray
    average: np.ndarray
    twists: np.ndarray
    rms: float
    refined: tuple[int, ...]
    kept: bool = False
    note: str = ""
    candidate: np.ndarray | None = None
    average_rms: float = math.nan
    candidate_rms: float = math.nan
    cv_costs: tuple[float, float] = (math.nan, math.nan)
    iterations: int = 0
    status: str = ""
    outliers: tuple[tuple[int, int], ...] = field(default=())

    @property
    def change(self) -> tuple[float, float]:
        """(translation [m], rotation [rad]) of the refined candidate from the average
        ((0, 0) without refinement)."""
        return (0.0, 0.0) if self.candidate is None else transform_change(self.candidate, self.average)

    def summary(self) -> str:
        """One line for a report: the refinement's change from the average and both RMS."""
        if self.candidate is None:
            return self.note
        dt, dr = self.change
        return (
            f"{self.note}; refinement moved {1e3 * dt:.1f} mm, {math.degrees(dr):.2f} deg from the base-tag "
            f"average; tag RMS {1e3 * self.average_rms:.1f} mm at the average, "
            f"{1e3 * self.candidate_rms:.1f} mm refined ({self.iterations} evaluations, {self.status})"
        )


def _chordal_mean(R: np.ndarray) -> np.ndarray:
    """The rotation nearest (Frobenius) to the mean of rotations R (N, 3, 3)."""
    u, _, vt = np.linalg.svd(np.mean(R, axis=0))
    return u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt


def estimate_base_transform(
    arm: _Arm,
    captures: Sequence,
    *,
    orientations: bool = False,
    refine: bool = True,
    initial=None,
    rotation_weight: float = DEFAULT_ROTATION_WEIGHT,
    loss_scale: float = DEFAULT_LOSS_SCALE,
    outlier_threshold: float = DEFAULT_OUTLIER_THRESHOLD,
    folds: int = 5,
    tolerance: float = 1e-12,
    max_evaluations: int | None = None,
) -> BaseTransformEstimate:
    """Camera -> arm base transform T (p_base = T p_cam), fixed on a rig, from many captures.

    ``captures``: a sequence of (ids, poses) pairs, one per camera frame: ids (K,) tag ids
    and poses (K, 4, 4) their measured poses in the camera frame [m], as for :func:`fit_tags`
    (unknown ids are ignored with an UnknownTagWarning). The arm may move between captures.

    First the average of the base-tag estimates g_base_tag inv(measured base tag) of every
    capture that holds the base tag (``initial``, a (4, 4) guess, replaces it when given, e.g.
    for a layout without a base tag). With ``refine``, then one joint fit of T and one twist
    per capture to all tags together: base-frame poses of tags at s = 0 (the base tag:
    position and orientation, the orientation weighted by ``rotation_weight`` [m/rad]),
    positions of the others and, with ``orientations``, their orientations too. As
    :func:`fit_tags`: each capture's twist starts from its own robust fit (several starts)
    in the averaged frame, the joint fit uses the soft_l1 loss at ``loss_scale`` [m], drops
    sightings whose position residual exceeds ``outlier_threshold`` [m] and ends with the
    plain least squares over the rest. A capture gets a twist when it has enough tags with
    s > 0 (2, or 1 with orientations); the others count with their s = 0 tags only. The
    refined T is kept only when it passes the module doc's tests (``folds``: captures left
    out in turn for the cross-validation; fewer than 3 captures: none). Raises FitError
    without any base tag and ``initial``.
    """
    layout = layout_of(arm, FitError)
    parsed = _parse_captures(layout, captures)
    base_k = None if layout.base is None else layout.index(layout.base)
    average, spread, dropped = _average(arm, parsed, base_k, initial, outlier_threshold, rotation_weight)
    twists = np.full((len(parsed), 6), np.nan)
    left_out = (
        f" ({dropped} base-tag estimate(s) more than {1e3 * outlier_threshold:.0f} mm off left out of "
        "the average)"
        if dropped
        else ""
    )
    if not refine:
        return BaseTransformEstimate(
            average, average, twists, math.nan, (), note="the base-tag average" + left_out
        )
    joint = _JointFit(arm, parsed, base_k, orientations, rotation_weight, loss_scale)
    start = joint.start(average, outlier_threshold)
    run = joint.solve(average, start, tolerance, max_evaluations, outlier_threshold)
    at_average = joint.fixed(average, start, tolerance, loss="linear")

    def average_without(left_out) -> np.ndarray:
        kept = [p for c, p in enumerate(parsed) if c not in left_out]
        try:
            return _average(arm, kept, base_k, initial, outlier_threshold, rotation_weight)[0]
        except FitError:  # no base tag among the others: the average of all
            return average

    verdict = _Verdict(joint, average, spread, at_average, run, folds, tolerance, average_without)
    kept, note = verdict.decide()
    note += left_out
    chosen = run if kept else at_average
    twists[joint.refined] = chosen.X[joint.refined]
    return BaseTransformEstimate(
        transform=chosen.T,
        average=average,
        twists=twists,
        rms=joint.rms(chosen),
        refined=tuple(joint.refined),
        kept=kept,
        note=note,
        candidate=run.T,
        average_rms=joint.rms(at_average),
        candidate_rms=joint.rms(run),
        cv_costs=verdict.cv_costs,
        iterations=run.evaluations,
        status=run.status,
        outliers=tuple((int(joint.cap[i]), int(arm.tags.markers[joint.tag[i]].id)) for i in joint.rejected()),
    )


def _parse_captures(layout, captures) -> list[tuple[np.ndarray, list[int]]]:
    """Per capture: the measured poses (k, 4, 4) of its known tags and their layout indices
    (k,); FitError for a malformed capture or none at all."""
    parsed = []
    for c, capture in enumerate(captures):
        try:
            ids, poses = capture
        except (TypeError, ValueError):
            raise FitError(f"captures[{c}] must be an (ids, poses) pair") from None
        ids = _capture_ids(ids)
        poses = _check_poses(poses, len(ids), f"captures[{c}] poses")
        rows, k = _known(layout, ids)
        parsed.append((poses[rows], k))
    if not parsed:
        raise FitError("estimate_base_transform needs at least one capture")
    return parsed


def _average(
    arm: _Arm,
    parsed,
    base_k,
    initial,
    threshold: float = DEFAULT_OUTLIER_THRESHOLD,
    rotation_weight: float = DEFAULT_ROTATION_WEIGHT,
) -> tuple[np.ndarray, tuple[float, float] | None, int]:
    """(4, 4) the checked ``initial`` transform, else the proper average of the base tag's
    per-capture estimates g_base_tag inv(measured), those off the average by more than
    ``threshold`` [m] at the arm (or by threshold / rotation_weight [rad]) left out, as
    fit_tags leaves out a tag; with the standard errors of that mean (translation [m],
    rotation [rad]; None from fewer than 3 estimates or for ``initial``) and the number of
    estimates left out. FitError when there is neither."""
    g_base = None if base_k is None else arm.tag_mounts[base_k]  # its base-frame pose, s = 0
    single = [
        g_base @ se3_inverse(M[k.index(base_k)]) for M, k in parsed if base_k is not None and base_k in k
    ]  # fmt: skip
    if initial is not None:
        return _check_transform(initial, "initial"), None, 0
    if not single:
        if base_k is None:
            raise FitError(
                f"arm {arm.name!r} has no base tag in its layout ('tags.base'); pass an initial transform"
            )
        raise FitError(f"no capture holds the base tag {arm.tags.base}; pass an initial transform")
    single = np.array(single)
    keep = np.ones(len(single), dtype=bool)
    for _ in range(len(single)):
        average = np.eye(4)
        average[:3, :3] = _chordal_mean(single[keep, :3, :3])
        average[:3, 3] = single[keep, :3, 3].mean(axis=0)
        D = single @ se3_inverse(average)  # each estimate against the mean, at the arm
        dt = np.linalg.norm(D[:, :3, 3], axis=1)
        dr = np.linalg.norm(so3_log(D[:, :3, :3]), axis=1)
        off = (dt > threshold) | (rotation_weight * dr > threshold)
        worst = int(np.argmax(np.where(keep, np.maximum(dt, rotation_weight * dr), -1.0)))
        if not off[worst] or not keep[worst] or keep.sum() <= max(1, len(single) // 2):
            break
        keep[worst] = False  # the worst first, as fit_tags drops tags: one outlier moves the mean
    n = int(keep.sum())
    if n < 3:
        return average, None, len(single) - n
    se = (math.sqrt(np.sum(dt[keep] ** 2) / (n - 1) / n), math.sqrt(np.sum(dr[keep] ** 2) / (n - 1) / n))
    return average, se, len(single) - n


@dataclass
class _Run:
    """A point of the joint problem: T (4, 4), the twists X (C, 6) (zero where not
    refined), and how the solver got there."""

    T: np.ndarray
    X: np.ndarray
    evaluations: int = 0
    status: str = ""
    converged: bool = True


class _JointFit:
    """The joint least-squares problem over the observed (capture ``cap``, layout tag
    ``tag``, measured pose ``meas``) sightings: the s = 0 tags of every capture and the
    others of the captures with a twist (``refined``: enough tags with s > 0); positions
    count, and orientations (``rot``) for the base tag always (it carries the alignment),
    for all tags with ``orientations``. ``active`` marks the sightings not rejected as
    outliers. Unknowns: x = [log(T T0^-1) (6,), one twist (6,) per refined capture]."""

    def __init__(self, arm: _Arm, parsed, base_k, orientations: bool, rotation_weight: float, scale: float):
        self.arm, self.parsed = arm, parsed
        self.orientations, self.weight, self.scale = orientations, rotation_weight, scale
        self.s_all = np.array([m.s for m in arm.tags.markers])
        self.need = _minimum(orientations)
        cap, tag, meas = [], [], []
        for c, (M, k) in enumerate(parsed):
            for row, j in enumerate(k):
                cap.append(c), tag.append(j), meas.append(M[row])
        self.cap, self.tag, self.meas = np.array(cap, dtype=int), np.array(tag, dtype=int), np.array(meas)
        self.moving = self.s_all[self.tag] > 0
        base = -1 if base_k is None else base_k
        self.rot = np.ones(self.tag.size, dtype=bool) if orientations else self.tag == base
        self.active = np.ones(self.tag.size, dtype=bool)
        self.refined: list[int] = []
        self._update_refined()

    def _update_refined(self) -> None:
        """The captures with enough active tags with s > 0; the others' moving tags out."""
        counts = np.bincount(self.cap[self.active & self.moving], minlength=len(self.parsed))
        self.refined = [c for c in range(len(self.parsed)) if counts[c] >= self.need]
        self.active &= ~self.moving | np.isin(self.cap, self.refined)

    def rejected(self) -> np.ndarray:
        """Indices of the sightings rejected as outliers (not the moving tags of captures
        without a twist)."""
        out = ~self.active & (~self.moving | np.isin(self.cap, self.refined))
        return np.flatnonzero(out)

    # --- residuals -------------------------------------------------------------------------

    def poses(self, T, X, use) -> tuple[np.ndarray, np.ndarray]:
        """Measured (in the base frame by T) and predicted poses of the sightings ``use``."""
        Q = T @ self.meas[use]
        g = (backbone_poses(X, self.s_all) @ self.arm.tag_mounts)[self.cap[use], self.tag[use]]
        return Q, g

    def residual_at(self, T, X, use) -> np.ndarray:
        """Position residuals [m] of the sightings ``use``, then their weighted orientation
        residuals (where ``rot``)."""
        Q, g = self.poses(T, X, use)
        rot = self.rot[use]
        r_rot = self.weight * so3_log(np.swapaxes(Q[rot, :3, :3], -1, -2) @ g[rot, :3, :3])
        return np.concatenate([(g[:, :3, 3] - Q[:, :3, 3]).ravel(), r_rot.ravel()])

    def position_errors(self, run: _Run) -> np.ndarray:
        """(N,) position residual norms [m] of every sighting at ``run``."""
        Q, g = self.poses(run.T, run.X, np.ones(self.tag.size, dtype=bool))
        return np.linalg.norm(g[:, :3, 3] - Q[:, :3, 3], axis=1)

    def rms(self, run: _Run) -> float:
        e = self.position_errors(run)[self.active]
        return float(np.sqrt(np.mean(e**2))) if e.size else math.nan

    def robust_cost(self, run: _Run, captures=None) -> float:
        """The soft_l1 cost [m^2] of the active sightings (of ``captures``, default all)."""
        use = self.active if captures is None else self.active & np.isin(self.cap, captures)
        return robust_cost(self.residual_at(run.T, run.X, use), self.scale)

    # --- solving ---------------------------------------------------------------------------

    def start(self, average, outlier_threshold: float) -> _Run:
        """Each refined capture's twist from its own robust fit in the averaged frame
        (fit_tags' starts and outlier rule); the sightings it rejected become inactive."""
        X = np.zeros((len(self.parsed), 6))
        markers = self.arm.tags.markers
        for c in list(self.refined):
            M, k = self.parsed[c]
            ids = [markers[j].id for j in k]
            try:
                fit = fit_tags(
                    self.arm, ids, M, base_transform=average, orientations=self.orientations,
                    rotation_weight=self.weight, loss_scale=self.scale, outlier_threshold=outlier_threshold,
                )  # fmt: skip
            except FitError:
                continue
            X[c] = fit.twist
            out = {markers[j].id for j in k} & set(fit.outliers)
            for i in np.flatnonzero(self.cap == c):
                if markers[self.tag[i]].id in out:
                    self.active[i] = False
        self._update_refined()
        return _Run(average, X)

    def solve(self, T0, start: _Run, tolerance, max_evaluations, outlier_threshold: float) -> _Run:
        """The joint fit from ``start``: robust, outlier rounds, then plain least squares."""
        run = self._least_squares(T0, start, "soft_l1", tolerance, max_evaluations, free_T=True)
        for _ in range(_OUTLIER_ROUNDS):
            bad = self.active & (self.position_errors(run) > outlier_threshold)
            if not bad.any():
                break
            self.active &= ~bad
            self._update_refined()
            run = self._least_squares(T0, run, "soft_l1", tolerance, max_evaluations, free_T=True)
        final = self._least_squares(T0, run, "linear", tolerance, max_evaluations, free_T=True)
        final.evaluations += run.evaluations
        return final

    def fixed(self, T, start: _Run, tolerance, captures=None, loss: str = "soft_l1") -> _Run:
        """The twists (of ``captures``, default all refined) refitted with T fixed."""
        return self._least_squares(T, start, loss, tolerance, None, free_T=False, captures=captures)

    def cost(self, run: _Run) -> float:
        """The plain least-squares cost [m^2] of the active sightings."""
        r = self.residual_at(run.T, run.X, self.active)
        return 0.5 * float(r @ r)

    def _least_squares(self, T0, start: _Run, loss, tolerance, max_evaluations, *, free_T, captures=None):
        refined = [c for c in self.refined if captures is None or c in captures]
        use = self.active & (np.isin(self.cap, refined) if captures is not None else True)
        slot = {c: j for j, c in enumerate(refined)}
        off = 6 if free_T else 0

        def unpack(x):
            X = start.X.copy()
            if refined:
                X[refined] = x[off:].reshape(-1, 6)
            T = se3_exp(x[:6]) @ T0 if free_T else T0
            return T, X

        def residual(x):
            T, X = unpack(x)
            return self.residual_at(T, X, use)

        x0 = np.concatenate([np.zeros(off), start.X[refined].ravel()])
        if start.T is not T0 and free_T:
            x0[:6] = se3_log(start.T @ se3_inverse(T0))
        if x0.size == 0 or not use.any():
            return _Run(T0, start.X.copy(), 0, "nothing to fit", True)

        def jacobian(x):
            T, X = unpack(x)
            return self._jacobian(T, X, use, slot, x[:6] if free_T else None)

        result = least_squares(
            residual, x0, method="trf", jac=jacobian, x_scale="jac", loss=loss, f_scale=self.scale,
            xtol=tolerance, ftol=tolerance, gtol=tolerance, max_nfev=max_evaluations,
        )  # fmt: skip
        x = result.x if np.all(np.isfinite(result.x)) else x0
        T, X = unpack(x)
        return _Run(T, X, int(result.nfev), result.message, bool(result.status > 0))

    def _jacobian(self, T, X, use, slot, x_T):
        """The residual's Jacobian (sparse): with T = exp(x_T) T0 (x_T None: T fixed) and the
        tags exp(s xi) g_m, a position residual g - T M moves by -[I, -q^] Jl(x_T) dx_T and
        R_b [I, -m^] s Jr(s xi) dxi (m: the mount's translation); an orientation residual
        log(E), E = Q_R^T g_R, by -Jr(log E)^-1 g_R^T dw_T and Jr(log E)^-1 R_m^T dw_xi."""
        idx = np.flatnonzero(use)
        n = idx.size
        rot = self.rot[idx]
        n_rot = int(np.count_nonzero(rot))
        off = 0 if x_T is None else 6
        Q, g = self.poses(T, X, use)
        mounts = self.arm.tag_mounts[self.tag[idx]]
        s = self.s_all[self.tag[idx]]
        caps = self.cap[idx]
        blocks_pos_T = blocks_rot_T = None
        if x_T is not None:
            Jl = se3_right_jacobian(-np.asarray(x_T, dtype=float))
            A = np.zeros((n, 3, 6))
            A[:, :, :3] = -np.eye(3)
            A[:, :, 3:] = skew(Q[:, :3, 3])
            blocks_pos_T = A @ Jl
        E = np.swapaxes(Q[rot, :3, :3], -1, -2) @ g[rot, :3, :3]
        Jinv = so3_right_jacobian_inverse(so3_log(E)) if n_rot else np.zeros((0, 3, 3))
        if x_T is not None:
            B = np.zeros((n_rot, 3, 6))
            B[:, :, 3:] = -self.weight * Jinv @ np.swapaxes(g[rot, :3, :3], -1, -2)
            blocks_rot_T = B @ Jl
        moving = np.array([self.moving[i] and caps[k] in slot for k, i in enumerate(idx)], dtype=bool)
        xi = X[caps]
        Jr = se3_right_jacobian(s[:, None] * xi) * s[:, None, None]  # (n, 6, 6)
        base = backbone_poses(X, self.s_all)[caps, self.tag[idx]]  # exp(s xi) per sighting
        P = np.zeros((n, 3, 6))
        P[:, :, :3] = np.eye(3)
        P[:, :, 3:] = -skew(mounts[:, :3, 3])
        blocks_pos_X = base[:, :3, :3] @ P @ Jr
        R_rot = np.zeros((n_rot, 3, 6))
        R_rot[:, :, 3:] = self.weight * Jinv @ np.swapaxes(mounts[rot, :3, :3], -1, -2)
        blocks_rot_X = R_rot @ Jr[rot]
        rows, cols, vals = [], [], []

        def put(row0, col0, block):
            r, c = np.meshgrid(np.arange(block.shape[-2]), np.arange(block.shape[-1]), indexing="ij")
            rows.append((row0[:, None, None] + r).ravel())
            cols.append((col0[:, None, None] + c).ravel())
            vals.append(block.ravel())

        pos_rows = 3 * np.arange(n)
        rot_rows = 3 * n + 3 * np.arange(n_rot)
        if x_T is not None:
            put(pos_rows, np.zeros(n, dtype=int), blocks_pos_T)
            put(rot_rows, np.zeros(n_rot, dtype=int), blocks_rot_T)
        col_of = np.array([off + 6 * slot.get(int(c), 0) for c in caps], dtype=int)
        put(pos_rows[moving], col_of[moving], blocks_pos_X[moving])
        moving_rot = moving[rot]
        put(rot_rows[moving_rot], col_of[rot][moving_rot], blocks_rot_X[moving_rot])
        return csr_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(3 * n + 3 * n_rot, off + 6 * len(slot)),
        )


class _Verdict:
    """Whether the refined transform is kept (the module doc's four tests), and the
    cross-validated costs it computed."""

    def __init__(
        self,
        joint: _JointFit,
        average,
        spread,
        at_average: _Run,
        run: _Run,
        folds,
        tolerance,
        average_without,
    ):
        self.joint, self.average, self.spread, self.average_without = joint, average, spread, average_without
        self.at_average, self.run, self.folds, self.tolerance = at_average, run, folds, tolerance
        self.cv_costs = (math.nan, math.nan)

    def decide(self) -> tuple[bool, str]:
        joint, run = self.joint, self.run
        if not joint.refined:
            return False, "the base-tag average (no capture has tags enough for a twist)"
        if not run.converged:
            return False, f"the base-tag average (the joint fit did not converge: {run.status})"
        if not joint.cost(run) < joint.cost(self.at_average):
            return False, "the base-tag average (refining did not lower the joint cost)"
        if self.spread is not None:
            dt, dr = transform_change(run.T, self.average)
            se_t, se_r = self.spread
            if dt > MAX_STANDARD_ERRORS * se_t or dr > MAX_STANDARD_ERRORS * se_r:
                return False, (
                    f"the base-tag average (refining moved it beyond {MAX_STANDARD_ERRORS:g} standard errors "
                    f"of the base tag's own estimate, {1e3 * se_t:.1f} mm, {math.degrees(se_r):.2f} deg: the "
                    "other tags pulled it, a model error rather than noise)"
                )
        n = len(joint.parsed)
        if n >= 3 and self.folds >= 2:
            self.cv_costs = self._cross_validate(min(self.folds, n))
            if not self.cv_costs[1] < self.cv_costs[0]:
                return False, (
                    "the base-tag average (the refined transform did not lower the cross-validated cost: "
                    f"{self.cv_costs[1]:.3g} vs {self.cv_costs[0]:.3g} m^2 on captures left out)"
                )
            return True, (
                f"refined (cross-validated cost {self.cv_costs[1]:.3g} vs {self.cv_costs[0]:.3g} m^2 at the "
                "average)"
            )
        return True, "refined (too few captures to cross-validate)"

    def _cross_validate(self, k: int) -> tuple[float, float]:
        """Sum over k folds of captures: the robust cost of the left-out captures (their
        twists refitted with T fixed) at the base-tag average of the other captures and at
        T refined on the other captures (neither sees the left-out ones)."""
        joint, run = self.joint, self.run
        order = np.arange(len(joint.parsed))
        cost_avg = cost_fold = 0.0
        saved = joint.active.copy(), list(joint.refined)
        for f in range(k):
            out = order[f::k].tolist()
            joint.active = saved[0] & ~np.isin(joint.cap, out)
            joint._update_refined()
            trained = joint._least_squares(
                self.average_without(out), run, "soft_l1", self.tolerance, None, free_T=True
            )
            joint.active, joint.refined = saved[0].copy(), list(saved[1])
            fold = joint.fixed(trained.T, run, self.tolerance, captures=out)
            at_avg = joint.fixed(self.average_without(out), self.at_average, self.tolerance, captures=out)
            cost_fold += joint.robust_cost(fold, out)
            cost_avg += joint.robust_cost(at_avg, out)
        joint.active, joint.refined = saved
        return cost_avg, cost_fold
