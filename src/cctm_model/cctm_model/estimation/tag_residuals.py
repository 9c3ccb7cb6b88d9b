"""What every tag fit's problem shares (:class:`TagResiduals`): measured tag poses against the
tags of a backbone model, as residuals, positions and RMS. The models differ only in the
backbone's poses (``_tags``): one constant twist (:mod:`.tag_fit`), or a strain linear in s
(:mod:`.linear_strain`)."""

from __future__ import annotations

import numpy as np

from ..lie.se3 import so3_log

__all__ = ["TagResiduals"]


class TagResiduals:
    """Residuals of measured tag poses Q (K, 4, 4) in the arm base frame against the tags of
    layout positions ``k``: positions [m], then (orientations) rotation_weight * angle [m].
    A subclass gives ``_tags(x)``, every tag's pose (..., K, 4, 4) at parameters x (..., n)."""

    n_params = 0

    def __init__(self, arm, k: list[int], Q: np.ndarray, orientations: bool, rotation_weight: float):
        self.s = np.array([arm.tags.markers[j].s for j in k])
        self.mounts = arm.tag_mounts[k]
        self.q = Q[:, :3, 3]
        self.rt = np.swapaxes(Q[:, :3, :3], -1, -2)
        self.orientations = orientations
        self.weight = rotation_weight

    def _tags(self, x) -> np.ndarray:
        raise NotImplementedError

    def residual(self, x, mask=None) -> np.ndarray:
        """(m,) residuals at x (n,), or (B, m) for x (B, n); ``mask`` picks tags."""
        g = self._tags(x)
        r = g[..., :3, 3] - self.q
        if self.orientations:
            r = np.concatenate([r, self.weight * so3_log(self.rt @ g[..., :3, :3])], axis=-1)
        if mask is not None:
            r = r[..., mask, :]
        return r.reshape(r.shape[:-2] + (-1,))

    def tag_positions(self, x, mask) -> np.ndarray:
        """(..., n, 3) the tags of ``mask`` at x (n,) or (B, n) [m]."""
        return self._tags(x)[..., :3, 3][..., mask, :]

    def position_residuals(self, x) -> np.ndarray:
        """(K,) |predicted - measured| tag position [m] at x."""
        return np.linalg.norm(self._tags(x)[:, :3, 3] - self.q, axis=1)

    def rms(self, x, mask) -> float:
        """[m] RMS position residual of the tags of ``mask``."""
        return float(np.sqrt(np.mean(self.position_residuals(x)[mask] ** 2)))
