"""The measured twist of a pressure step: one constant twist fitted to its median tags.

As the paper does: over the captures a step uses, each tag's median position (and, when
orientations are used, a chordal mean of its orientation), then one fit of the twist to
them (``cctm_model.estimation.tag_fit``), started at the model twist.

Tags of an arm's layout (identified by id, glued to the muscles, seen by a camera) take the
same route: medians per tag id over the step's captures, in the frame of the capture; one
camera -> base transform for the whole bag (:func:`camera_to_base`, from the steps'
medians); then one ``ArmModel.fit_tags`` per step. Medians first, then one fit, rather than
one fit per capture and the median of the twists: each tag's median over the captures that
saw it handles dropout (a capture missing tags still adds what it saw) and outliers (a
wrong detection moves a median little, and is dropped before the orientation mean), while a
fit of one capture's few noisy tags is poorly conditioned in some twist directions, whose
per-capture scatter a median of twists would only partly remove; and it is one fit per step.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..arm.single_section import ArmModel
from ..estimation import (
    DEFAULT_OUTLIER_THRESHOLD,
    FitError,
    TagFit,
    estimate_base_transform,
    fit_twist_to_positions,
)

__all__ = [
    "DEFAULT_ROTATION_WEIGHT",
    "TagMedians",
    "LayoutMedians",
    "rotation_weight",
    "median_tags",
    "fit_step_twist",
    "median_layout_tags",
    "camera_to_base",
    "fit_layout_step",
]

#: [m/rad] weight of tag orientation errors against position errors when the tags give no stddevs
DEFAULT_ROTATION_WEIGHT = 0.5


@dataclass
class TagMedians:
    """The median tags of a step: arc positions s (K,), positions (K, 3) [m]; with
    orientations, rotations (K, 3, 3) and the rotation weight [m/rad], else None."""

    arc_positions: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray | None = None
    rotation_weight: float | None = None


def rotation_weight(position_stddev: np.ndarray, orientation_stddev: np.ndarray, n_tags: int) -> float:
    """[m/rad] the median of position_stddev [m] / orientation_stddev [rad] over the tags of
    one observation; DEFAULT_ROTATION_WEIGHT when they are missing or not positive."""
    sp, so = position_stddev, orientation_stddev
    ok = sp.size == so.size == n_tags and np.all(sp > 0) and np.all(so > 0)
    return float(np.median(sp / so)) if ok else DEFAULT_ROTATION_WEIGHT


def _chordal_mean(rotations: np.ndarray) -> np.ndarray:
    """(N, ..., 3, 3) -> (..., 3, 3): the mean over the first axis projected onto SO(3)."""
    u, _, vt = np.linalg.svd(np.mean(rotations, axis=0))
    rot = u @ vt
    return np.where((np.linalg.det(rot) < 0)[..., None, None], u @ np.diag([1.0, 1.0, -1.0]) @ vt, rot)


def median_tags(captures: Sequence, use_orientations: bool) -> TagMedians | None:
    """Medians over tag captures (steps.TagCapture) with the same tags (the most common
    arc-position set); rotations as a chordal mean (the mean matrix projected onto SO(3)).
    None when there are no captures."""
    sets = Counter(tuple(c.arc_positions.tolist()) for c in captures)
    if not sets:
        return None
    best = max(sets, key=sets.get)
    same = [c for c in captures if tuple(c.arc_positions.tolist()) == best]
    pos = np.median(np.array([c.positions for c in same]), axis=0)
    if not use_orientations:
        return TagMedians(np.array(best), pos)
    rot = _chordal_mean(np.array([c.rotations for c in same]))
    return TagMedians(np.array(best), pos, rot, float(np.median([c.rotation_weight for c in same])))


def fit_step_twist(medians: TagMedians, initial_twist: np.ndarray) -> np.ndarray:
    """The constant twist (6,) whose backbone passes through the median tags (and matches
    their orientations when they have some); raises fitting.FitError."""
    if medians.rotations is not None:
        return fit_twist_to_positions(
            medians.arc_positions,
            medians.positions,
            initial_twist,
            rotations=medians.rotations,
            rotation_weight=medians.rotation_weight,
        )
    return fit_twist_to_positions(medians.arc_positions, medians.positions, initial_twist)


# ------------------------------------------------------------------------ layout tags


@dataclass
class LayoutMedians:
    """The median tags of a step, by id (layout order): ids (K,); poses (K, 4, 4) [m] in
    ``frame`` ("camera" or "base"; the rotation is the identity when ``rotations`` is
    False: the captures had none); rotation_weight [m/rad]; observations: tag sightings
    used; outlier_observations: sightings farther than the outlier threshold from their
    tag's median (left out); unknown: sightings of ids not in the layout (ignored)."""

    ids: np.ndarray
    poses: np.ndarray
    frame: str
    rotations: bool
    rotation_weight: float
    observations: int
    outlier_observations: int
    unknown: int

    def to_base(self, base_transform: np.ndarray) -> "LayoutMedians":
        """The same medians in the arm base frame, p_base = T p_cam (T: camera -> base)."""
        if self.frame == "base":
            return self
        return dataclasses.replace(self, poses=base_transform @ self.poses, frame="base")


def median_layout_tags(
    captures: Sequence, layout, outlier_threshold: float = DEFAULT_OUTLIER_THRESHOLD
) -> LayoutMedians | None:
    """Per tag id of ``layout`` seen in the layout captures (steps.TagCapture with ids): the
    median position; sightings farther than ``outlier_threshold`` [m] from it are outliers,
    and the median is taken again without them; the chordal mean of the remaining
    orientations. None when no known tag was seen."""
    if not captures:
        return None
    known = set(layout.ids)
    seen: dict[int, list[tuple[np.ndarray, np.ndarray | None]]] = {}
    unknown = 0
    for c in captures:
        for k, tag_id in enumerate(c.ids.tolist()):
            if tag_id not in known:
                unknown += 1
                continue
            seen.setdefault(tag_id, []).append(
                (c.positions[k], None if c.rotations is None else c.rotations[k])
            )
    ids = [i for i in layout.ids if i in seen]
    if not ids:
        return None
    has_rot = all(r is not None for i in ids for _, r in seen[i])
    poses = np.tile(np.eye(4), (len(ids), 1, 1))
    used = outliers = 0
    for j, tag_id in enumerate(ids):
        pos = np.array([p for p, _ in seen[tag_id]])
        near = np.linalg.norm(pos - np.median(pos, axis=0), axis=1) <= outlier_threshold
        if not near.any():  # no two sightings agree: keep them all, the median still stands
            near[:] = True
        poses[j, :3, 3] = np.median(pos[near], axis=0)
        if has_rot:
            poses[j, :3, :3] = _chordal_mean(np.array([r for (_, r), ok in zip(seen[tag_id], near) if ok]))
        used += int(near.sum())
        outliers += int((~near).sum())
    weight = float(np.median([c.rotation_weight for c in captures]))
    return LayoutMedians(np.array(ids), poses, captures[0].frame, has_rot, weight, used, outliers, unknown)


def camera_to_base(
    arm: ArmModel, medians: Sequence[LayoutMedians], base_transform=None, use_orientations: bool = False
) -> tuple[np.ndarray, str]:
    """The camera -> arm base transform T (p_base = T p_cam) of a bag and a note saying how
    it was found: the identity when the tags are in the base frame already; the known
    ``base_transform`` when given; else ``estimate_base_transform`` over the steps' medians
    (one capture per step: the medians have the outliers out, which the joint least squares
    does not reject itself). Raises FitError when it cannot be found."""
    camera = [m for m in medians if m.frame == "camera"]
    if not camera:
        return np.eye(4), "layout tags in the arm base frame"
    if base_transform is not None:
        return np.asarray(base_transform, dtype=float), "camera -> base: the given extrinsic"
    if arm.tags.base is None:
        raise FitError(
            f"arm {arm.name!r}: the tags are in a camera frame and the layout has no base tag "
            "('tags.base'): give the camera -> base extrinsic"
        )
    if arm.n_sections > 1:
        return _camera_to_base_by_base_tag(arm, camera)
    est = estimate_base_transform(arm, [(m.ids, m.poses) for m in camera], orientations=use_orientations)
    return (
        est.transform,
        f"camera -> base estimated over {len(camera)} steps (base tag {arm.tags.base}): {est.summary()}",
    )


def _camera_to_base_by_base_tag(arm: ArmModel, camera: Sequence[LayoutMedians]) -> tuple[np.ndarray, str]:
    """Multi-section arms: T = g_base @ inv(median pose of the base tag) per step (the base
    tag sits at s = 0 of the first section, where no twist moves it), averaged over the steps
    (chordal mean of the rotations, mean of the translations)."""
    base = arm.tags.base
    section, s = arm.tag_sections([base])[0]
    if section != 0 or s != 0.0:
        raise FitError(
            f"arm {arm.name!r}: its base tag {base} is not at s = 0 of the first section, "
            "so it cannot align the camera frame: give the extrinsic"
        )
    g_base = arm.tag_poses(np.zeros((arm.n_sections, 6)), [base])[0]
    seen = [m for m in camera if base in m.ids.tolist()]
    if not seen or not all(m.rotations for m in seen):
        raise FitError(f"arm {arm.name!r}: the base tag {base} (with its orientation) is seen in no step")
    Ts = np.array([g_base @ np.linalg.inv(m.poses[m.ids.tolist().index(base)]) for m in seen])
    T = np.eye(4)
    T[:3, :3] = _chordal_mean(Ts[:, :3, :3])
    T[:3, 3] = np.mean(Ts[:, :3, 3], axis=0)
    spread = float(np.sqrt(np.mean(np.sum((Ts[:, :3, 3] - T[:3, 3]) ** 2, axis=1))))
    return (
        T,
        f"camera -> base from the base tag {base} alone over {len(seen)} steps "
        f"({arm.n_sections} sections; translation spread RMS {1e3 * spread:.1f} mm)",
    )


def fit_layout_step(
    arm: ArmModel,
    medians: LayoutMedians,
    initial_twist: np.ndarray,
    use_orientations: bool,
    strain: str = "constant",
) -> TagFit:
    """``arm.fit_tags`` to a step's medians in the base frame (robust: outlier tags left
    out); for a multi-section arm ``arm.fit_section_twists`` (all section twists jointly,
    ``initial_twist`` (S, 6)); raises FitError. ``strain``: fit_tags' strain model,
    "constant" (one twist) or "linear" (xi_0 + s xi_1; single-section arms only; read its
    tip from the result's ``tip_pose``, not from exp(twist))."""
    if medians.frame != "base":
        raise FitError("fit_layout_step needs the medians in the base frame (LayoutMedians.to_base)")
    if use_orientations and not medians.rotations:
        raise FitError("the tags have no orientations to fit")
    if arm.n_sections > 1 and strain != "constant":
        raise FitError(f"a {strain} strain is fitted for single-section arms only")
    if arm.n_sections > 1:
        return arm.fit_section_twists(
            medians.ids,
            medians.poses,
            initial=initial_twist,
            orientations=use_orientations,
            rotation_weight=medians.rotation_weight,
        )
    return arm.fit_tags(
        medians.ids,
        medians.poses,
        frame="base",
        xi0=initial_twist,
        orientations=use_orientations,
        rotation_weight=medians.rotation_weight,
        strain=strain,
    )
