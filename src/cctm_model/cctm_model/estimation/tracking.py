"""Consecutive captures of one camera: :class:`TagTracker`, what fit_node runs per capture.

Each capture is fitted by :func:`~.tag_fit.fit_tags` tracking from the previous capture's
twist (one Levenberg-Marquardt run, a few ms), and by its full multi-start search when the
tracked fit fails a check (an outlier burst, a jump, an RMS too large). A capture that lost
the layout's base tag is mapped to the arm base by the camera -> base transform of the last
capture that saw it (the camera has not moved since, as far as anything can tell) and fitted
by the full search; the fit's ``note`` says so. Without such a capture it is a FitError, as
for fit_tags.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import FitError
from .tag_fit import TagFit, fit_tags, layout_of

__all__ = ["TagTracker"]


class TagTracker:
    """Twists of an arm's tags capture after capture (see the module docstring).

    ``base_transform`` (4, 4): a calibrated camera -> base transform to use for every capture
    in the camera frame (else the base tag aligns each capture). ``track`` False: every
    capture by the full search (the last twist still one of its starts). Other keywords go to
    fit_tags as they are (orientations, robust, rotation_weight, loss_scale,
    outlier_threshold, track_rms, track_outliers, track_jump, ...)."""

    def __init__(self, arm, *, base_transform=None, track: bool = True, **fit_options):
        self.arm = arm
        self.layout = layout_of(arm, FitError)
        self.base_transform = None if base_transform is None else np.array(base_transform, dtype=float)
        self.track = bool(track)
        self.fit_options = fit_options
        self._last: TagFit | None = None
        self._seen_T: np.ndarray | None = None  # camera -> base of the last capture with the base tag

    @property
    def last(self) -> TagFit | None:
        """The last fit (its twist starts the next one), or None."""
        return self._last

    def reset(self) -> None:
        """Forget the last fit and the kept camera -> base transform."""
        self._last = None
        self._seen_T = None

    def fit(self, ids, poses, *, frame: str = "camera") -> TagFit:
        """The fit of one capture (ids (K,), poses (K, 4, 4) [m] in the camera frame, or in
        the arm base frame with frame="base"); FitError as fit_tags (the tracker then keeps
        its last fit)."""
        xi0 = None if self._last is None else self._last.twist
        options = dict(self.fit_options, frame=frame, xi0=xi0)
        lost = (
            frame == "camera"
            and self.base_transform is None
            and self.layout.base is not None
            and self.layout.base not in {int(i) for i in np.atleast_1d(np.asarray(ids)).tolist()}
        )
        if frame == "camera" and self.base_transform is not None:
            fit = fit_tags(
                self.arm, ids, poses, base_transform=self.base_transform, track=self.track, **options
            )
        elif lost and self._seen_T is not None:
            fit = fit_tags(self.arm, ids, poses, base_transform=self._seen_T, track=False, **options)
            fit = dataclasses.replace(
                fit,
                note=f"base tag {self.layout.base} not seen: the camera -> base transform of the last "
                "capture that saw it, full search",
            )
        else:
            fit = fit_tags(self.arm, ids, poses, track=self.track, **options)
            if frame == "camera" and self.base_transform is None:
                self._seen_T = fit.base_transform
        self._last = fit
        return fit
