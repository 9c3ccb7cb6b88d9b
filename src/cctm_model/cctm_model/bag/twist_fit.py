"""The measured twist of a pressure step: one constant twist fitted to its median tags.

As the paper does: over the captures a step uses, each tag's median position (and, when
orientations are used, a chordal mean of its orientation), then one fit of the twist to
them (``cctm_model.fitting``), started at the model twist.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..fitting import fit_twist_to_positions

__all__ = ["DEFAULT_ROTATION_WEIGHT", "TagMedians", "rotation_weight", "median_tags", "fit_step_twist"]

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
    u, _, vt = np.linalg.svd(np.mean(np.array([c.rotations for c in same]), axis=0))
    rot = u @ vt
    rot = np.where((np.linalg.det(rot) < 0)[:, None, None], u @ np.diag([1.0, 1.0, -1.0]) @ vt, rot)
    return TagMedians(np.array(best), pos, rot, float(np.median([c.rotation_weight for c in same])))


def fit_step_twist(medians: TagMedians, initial_twist: np.ndarray) -> np.ndarray:
    """The constant twist (6,) whose backbone passes through the median tags (and matches
    their orientations when they have some); raises fitting.FitError."""
    if medians.rotations is not None:
        return fit_twist_to_positions(
            medians.arc_positions, medians.positions, initial_twist, rotations=medians.rotations, rotation_weight=medians.rotation_weight
        )
    return fit_twist_to_positions(medians.arc_positions, medians.positions, initial_twist)
