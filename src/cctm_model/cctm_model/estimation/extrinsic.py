"""The camera -> arm base transform of a rig, estimated over many captures of an arm's tags:
the average of the base tag's per-capture estimates, refined by one joint fit of the
transform and a twist per capture (:func:`estimate_base_transform`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from ..errors import FitError
from ..kinematics.backbone import backbone_poses
from ..lie.se3 import se3_exp, se3_inverse, so3_log
from .tag_fit import (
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

__all__ = ["BaseTransformEstimate", "estimate_base_transform"]


@dataclass(frozen=True)
class BaseTransformEstimate:
    """The camera -> arm base transform of a rig, from many captures (see
    :func:`estimate_base_transform`).

    transform: (4, 4) the estimate, p_base = T p_cam. average: (4, 4) the proper average of
    the per-capture base-tag estimates g_base_tag inv(measured base tag) (chordal mean of the
    rotations, mean of the translations), where the refinement started. twists: (C, 6) each
    capture's twist from the joint fit (NaN for captures that could not give one). rms: [m]
    RMS position residual over every tag of the joint fit (NaN without refinement). refined:
    indices of the captures whose twists entered the joint fit.
    """

    transform: np.ndarray
    average: np.ndarray
    twists: np.ndarray
    rms: float
    refined: tuple[int, ...]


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
    tolerance: float = 1e-12,
    max_evaluations: int = 200,
) -> BaseTransformEstimate:
    """Camera -> arm base transform T (p_base = T p_cam), fixed on a rig, from many captures.

    ``captures``: a sequence of (ids, poses) pairs, one per camera frame: ids (K,) tag ids
    and poses (K, 4, 4) their measured poses in the camera frame [m], as for :func:`fit_tags`
    (unknown ids are ignored with an UnknownTagWarning). The arm may move between captures.

    First the average of the base-tag estimates g_base_tag inv(measured base tag) of every
    capture that holds the base tag (``initial``, a (4, 4) guess, replaces it when given, e.g.
    for a layout without a base tag). With ``refine``, then one least-squares fit of T and
    one twist per capture to all tags together: base-frame poses of tags at s = 0 (the base
    tag: position and orientation, the orientation weighted by ``rotation_weight`` [m/rad]),
    positions of the others and, with ``orientations``, their orientations too. A capture
    gets a twist when it has enough tags with s > 0 for :func:`fit_tags` (2, or 1 with
    orientations); the others count with their s = 0 tags only. The refined T is kept only
    when it lowers the joint cost. Raises FitError without any base tag and ``initial``.
    """
    layout = layout_of(arm, FitError)
    parsed = _parse_captures(layout, captures)
    base_k = None if layout.base is None else layout.index(layout.base)
    average = _average(arm, parsed, base_k, initial)
    twists = np.full((len(parsed), 6), np.nan)
    if not refine:
        return BaseTransformEstimate(average, average, twists, math.nan, ())
    joint = _JointFit(arm, parsed, base_k, average, orientations, rotation_weight)
    x0 = joint.start()
    result = least_squares(
        joint.residual, x0, method="trf", jac="2-point", jac_sparsity=joint.sparsity(), x_scale="jac",
        xtol=tolerance, ftol=tolerance, gtol=tolerance, max_nfev=max_evaluations,
    )  # fmt: skip
    r0 = joint.residual(x0)
    x = result.x if np.all(np.isfinite(result.x)) and result.cost < 0.5 * r0 @ r0 else x0
    T, X = joint.unpack(x)
    twists[joint.refined] = X[joint.refined]
    pos = joint.residual(x)[: 3 * joint.tag.size].reshape(-1, 3)
    rms = float(np.sqrt(np.mean(np.sum(pos**2, axis=1))))
    return BaseTransformEstimate(T, average, twists, rms, tuple(joint.refined))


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


def _average(arm: _Arm, parsed, base_k, initial) -> np.ndarray:
    """(4, 4) the checked ``initial`` transform, else the proper average of the base tag's
    per-capture estimates g_base_tag inv(measured); FitError when there is neither."""
    g_base = None if base_k is None else arm.tag_mounts[base_k]  # its base-frame pose, s = 0
    single = [
        g_base @ se3_inverse(M[k.index(base_k)]) for M, k in parsed if base_k is not None and base_k in k
    ]
    if initial is not None:
        return _check_transform(initial, "initial")
    if single:
        single = np.array(single)
        average = np.eye(4)
        average[:3, :3] = _chordal_mean(single[:, :3, :3])
        average[:3, 3] = single[:, :3, 3].mean(axis=0)
        return average
    if base_k is None:
        raise FitError(
            f"arm {arm.name!r} has no base tag in its layout ('tags.base'); pass an initial transform"
        )
    raise FitError(f"no capture holds the base tag {arm.tags.base}; pass an initial transform")


class _JointFit:
    """One least-squares problem in x = [log(T average^-1) (6,), one twist (6,) per refined
    capture]: the observed (capture ``cap``, layout tag ``tag``, measured pose ``meas``)
    triples are the s = 0 tags of every capture and the others of the captures with a twist
    (``refined``: enough tags with s > 0); positions count, and orientations (``rot``) for
    the base tag always (it carries the alignment), for all tags with ``orientations``."""

    def __init__(self, arm: _Arm, parsed, base_k, average, orientations: bool, rotation_weight: float):
        self.arm, self.parsed, self.average = arm, parsed, average
        self.orientations, self.weight = orientations, rotation_weight
        self.s_all = np.array([m.s for m in arm.tags.markers])
        need = _minimum(orientations)
        self.refined = [c for c, (_, k) in enumerate(parsed) if np.count_nonzero(self.s_all[k] > 0) >= need]
        self.slot = {c: j for j, c in enumerate(self.refined)}
        cap, tag, meas = [], [], []
        for c, (M, k) in enumerate(parsed):
            for row, j in enumerate(k):
                if self.s_all[j] == 0 or c in self.slot:
                    cap.append(c), tag.append(j), meas.append(M[row])
        self.cap, self.tag, self.meas = np.array(cap), np.array(tag), np.array(meas)
        base = -1 if base_k is None else base_k
        self.rot = np.ones(self.tag.size, dtype=bool) if orientations else self.tag == base

    def unpack(self, x):
        """T (4, 4) and the twists (C, 6) of every capture (zero for those not refined)."""
        X = np.zeros((len(self.parsed), 6))
        X[self.refined] = x[6:].reshape(-1, 6)
        return se3_exp(x[:6]) @ self.average, X

    def residual(self, x) -> np.ndarray:
        """Position residuals [m] of every triple, then the weighted orientation residuals."""
        T, X = self.unpack(x)
        Q = T @ self.meas
        g = (backbone_poses(X, self.s_all) @ self.arm.tag_mounts)[self.cap, self.tag]
        rot = self.rot
        r_rot = self.weight * so3_log(np.swapaxes(Q[rot, :3, :3], -1, -2) @ g[rot, :3, :3])
        return np.concatenate([(g[:, :3, 3] - Q[:, :3, 3]).ravel(), r_rot.ravel()])

    def sparsity(self):
        """The Jacobian's sparsity: each residual depends on T and on its own capture's twist."""
        cap, tag, rot, slot = self.cap, self.tag, self.rot, self.slot
        n_rot = int(np.count_nonzero(rot))
        sparsity = lil_matrix((3 * tag.size + 3 * n_rot, 6 + 6 * len(self.refined)), dtype=int)
        sparsity[:, :6] = 1
        moving = [(i, slot[c]) for i, c in enumerate(cap) if c in slot and self.s_all[tag[i]] > 0]
        rot_row = np.cumsum(rot) - 1
        for i, j in moving:
            sparsity[3 * i : 3 * i + 3, 6 + 6 * j : 12 + 6 * j] = 1
            if rot[i]:
                o = 3 * tag.size + 3 * rot_row[i]
                sparsity[o : o + 3, 6 + 6 * j : 12 + 6 * j] = 1
        return sparsity

    def start(self) -> np.ndarray:
        """x0: T at the average, each capture's twist from its own fit in the averaged frame."""
        x0 = np.zeros(6 + 6 * len(self.refined))
        markers = self.arm.tags.markers
        for c in self.refined:
            M, k = self.parsed[c]
            fit = fit_tags(
                self.arm,
                [markers[j].id for j in k],
                M,
                base_transform=self.average,
                orientations=self.orientations,
                robust=False,
                rotation_weight=self.weight,
            )
            x0[6 + 6 * self.slot[c] : 12 + 6 * self.slot[c]] = fit.twist
        return x0
