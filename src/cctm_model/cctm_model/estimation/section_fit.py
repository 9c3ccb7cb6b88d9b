"""All section twists of a multi-section arm fitted jointly to one capture of layout tags
(:func:`fit_section_twists`); the one-twist fit of a single section is :mod:`.tag_fit`.

The arm is any object with the multi-section arm's methods (``n_sections``, ``sections``,
``section_twists``, ``actuator_pressure_limits``, ``tag_sections``, ``tag_poses``,
``tags``): :class:`cctm_model.arm.multi_section.MultiSectionArmModel`, a layer above.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from ..lie.se3 import so3_log
from .levenberg_marquardt import robust_cost
from .tag_fit import (
    DEFAULT_LOSS_SCALE,
    DEFAULT_OUTLIER_THRESHOLD,
    DEFAULT_ROTATION_WEIGHT,
    FitError,
    _capture_ids,
    _check_poses,
    _known,
    _minimum,
    layout_of,
)

__all__ = ["SectionTagFit", "fit_section_twists"]


@dataclass(frozen=True)
class SectionTagFit:
    """The section twists fitted to one capture of tags (see :func:`fit_section_twists`).

    twists: (S, 6) [m, rad per unit s]. ids: the capture's known ids as given. residuals:
    (K,) position residual |predicted - measured| per tag [m] in the order of ids. rms: [m]
    over the tags used. outliers: ids the robust fit rejected; used: ids in the final fit.
    blind_directions: (b, 6 S) unit directions of the stacked twists the tags did not see,
    left at the start's values.
    """

    twists: np.ndarray
    ids: tuple[int, ...]
    residuals: np.ndarray
    rms: float
    outliers: tuple[int, ...]
    used: tuple[int, ...]
    blind_directions: np.ndarray

    @property
    def twist(self) -> np.ndarray:
        """The (S, 6) twists (the name TagFit uses for its one twist)."""
        return self.twists


def fit_section_twists(
    arm,
    ids,
    poses,
    *,
    initial=None,
    orientations: bool = False,
    robust: bool = True,
    rotation_weight: float | None = None,
    loss_scale: float | None = None,
    outlier_threshold: float | None = None,
    blind_ratio: float = 1e-7,
    tolerance: float = 1e-12,
    max_evaluations: int = 600,
) -> SectionTagFit:
    """All section twists (S, 6) whose predicted tags (``arm.tag_poses``) best match one
    capture of layout tags, least squares over the 6 S stacked twist components.

    ids: (K,) tag ids; poses: (K, 4, 4) their measured poses [m] in the ARM BASE frame. Ids
    not in the layout are ignored with an UnknownTagWarning. ``initial`` (S, 6) starts the
    search (e.g. ``arm.section_twists(p)``, the model); the other starts are the model at
    rest and every section straight; the best is refined. Positions count [m]; with
    ``orientations`` also each tag's rotation error [rad] times ``rotation_weight`` [m/rad].
    Each section needs at least 2 fitted tags with its own s > 0 (1 with orientations),
    else FitError. ``robust`` as :func:`cctm_model.estimation.tag_fit.fit_tags`: soft_l1 loss of scale
    ``loss_scale`` [m], then the worst tag is dropped while its position residual exceeds
    ``outlier_threshold`` [m] (as long as every section keeps its minimum) and the final
    twists are the plain least-squares optimum over the rest. Directions of the stacked
    twists the tags do not see are put back to the first start's values; the result is
    never worse (RMS over the tags used) than a start.
    """

    settings = _Settings(
        DEFAULT_ROTATION_WEIGHT if rotation_weight is None else float(rotation_weight),
        DEFAULT_LOSS_SCALE if loss_scale is None else float(loss_scale),
        tolerance,
        max_evaluations,
    )
    outlier_threshold = DEFAULT_OUTLIER_THRESHOLD if outlier_threshold is None else float(outlier_threshold)
    S = arm.n_sections
    layout = layout_of(arm, FitError)
    ids = _capture_ids(ids)
    poses = _check_poses(poses, len(ids), "poses")
    rest = arm.section_twists(arm.actuator_pressure_limits[:, 0])
    if initial is not None:
        initial = np.asarray(initial, dtype=float)
        if initial.shape != (S, 6) or not np.all(np.isfinite(initial)):
            raise FitError(f"initial must be {S} finite twists, shape ({S}, 6), got {initial.shape}")
    rows, _ = _known(layout, ids)
    problem = _SectionProblem(arm, [ids[r] for r in rows], poses[rows], orientations, settings)
    need = _minimum(orientations)
    mask = np.ones(len(rows), dtype=bool)
    short = [arm.sections[k].name for k, c in enumerate(problem.counts(mask)) if c < need]
    if short:
        what = "positions and orientations" if orientations else "positions"
        raise FitError(
            f"section twists from tag {what} need at least {need} known tag(s) with s > 0 on every "
            f"section; too few on {', '.join(short)} (ids {ids})"
        )
    straight = np.zeros((S, 6))
    straight[:, 0] = np.linalg.norm(rest[:, :3], axis=1)
    starts = ([] if initial is None else [initial.reshape(-1)]) + [rest.reshape(-1), straight.reshape(-1)]
    if robust:
        x, mask = _robust_search(problem, starts, mask, need, outlier_threshold)
    else:
        x = min(
            (problem.solve(x0, mask, "linear", starts) for x0 in starts), key=lambda x: problem.rms(x, mask)
        )
    x, blind = _reset_blind_directions(problem, x, mask, starts, blind_ratio)
    residuals = np.full(len(ids), np.nan)
    residuals[rows] = problem.position_residuals(x)
    known = problem.known
    return SectionTagFit(
        twists=x.reshape(S, 6),
        ids=tuple(ids),
        residuals=residuals,
        rms=problem.rms(x, mask),
        outliers=tuple(known[j] for j in np.flatnonzero(~mask)),
        used=tuple(known[j] for j in np.flatnonzero(mask)),
        blind_directions=blind,
    )


@dataclass(frozen=True)
class _Settings:
    rotation_weight: float  # [m/rad]
    loss_scale: float  # [m]
    tolerance: float
    max_evaluations: int


class _SectionProblem:
    """The least-squares problem of one capture: known tags' ids, their sections and own s,
    the measured positions q [m] and transposed rotations; x is the (6 S,) stacked twists."""

    def __init__(self, arm, known: list, measured: np.ndarray, orientations: bool, settings: _Settings):
        self.arm, self.known, self.orientations, self.settings = arm, known, orientations, settings
        self.S = arm.n_sections
        where = arm.tag_sections(known) if known else []
        self.sec = np.array([k for k, _ in where], dtype=int)
        self.local = np.array([t for _, t in where], dtype=float)
        self.q, self.rt = measured[:, :3, 3], np.swapaxes(measured[:, :3, :3], -1, -2)

    def counts(self, m) -> np.ndarray:
        """Tags used with their own s > 0, per section."""
        return np.array([np.count_nonzero(m & (self.sec == k) & (self.local > 0)) for k in range(self.S)])

    def predicted(self, x):
        return self.arm.tag_poses(x.reshape(x.shape[:-1] + (self.S, 6)), self.known)

    def residual(self, x, m):
        g = self.predicted(x)
        r = g[..., :3, 3] - self.q
        if self.orientations:
            r = np.concatenate(
                [r, self.settings.rotation_weight * so3_log(self.rt @ g[..., :3, :3])], axis=-1
            )
        r = r[..., m, :]
        return r.reshape(r.shape[:-2] + (-1,))

    def jacobian(self, x, m, h: float = 1e-6):
        n = 6 * self.S
        steps = h * np.eye(n)
        r = self.residual(np.concatenate([x + steps, x - steps]), m)
        return ((r[:n] - r[n:]) / (2 * h)).T

    def position_residuals(self, x):
        return np.linalg.norm(self.predicted(x)[:, :3, 3] - self.q, axis=1)

    def rms(self, x, m) -> float:
        return float(np.sqrt(np.mean(self.position_residuals(x)[m] ** 2)))

    def bounds(self, m, starts):
        # As fit_tags: each section's |w_i| below the Nyquist rate of its tags' spacing in its
        # own s (tags sample the section at discrete s), widened to contain the starts.
        S = self.S
        lo, hi = np.full((S, 6), -np.inf), np.full((S, 6), np.inf)
        for k in range(S):
            gaps = np.diff(np.concatenate([[0.0], np.unique(self.local[m & (self.sec == k)])]))
            w = np.maximum(
                np.pi / gaps.max() * 0.999,
                1.5 * np.max(np.abs(np.array(starts).reshape(-1, S, 6)[:, k, 3:]), axis=0),
            )
            lo[k, 3:], hi[k, 3:] = -w, w
        return lo.reshape(-1), hi.reshape(-1)

    def solve(self, x0, m, loss, starts):
        b = self.bounds(m, starts)
        s = self.settings
        result = least_squares(
            self.residual, np.clip(x0, b[0], b[1]), args=(m,), method="trf", jac=self.jacobian,
            bounds=b, x_scale="jac", loss=loss, f_scale=s.loss_scale, xtol=s.tolerance,
            ftol=s.tolerance, gtol=s.tolerance, max_nfev=s.max_evaluations,
        )  # fmt: skip
        if result.status < 0 or not np.all(np.isfinite(result.x)):
            raise FitError(f"section twist fit failed: {result.message}")
        return result.x


def _robust_search(problem: _SectionProblem, starts, mask, need: int, outlier_threshold: float):
    """soft_l1 from every start, the best kept; then the worst tag dropped while its position
    residual exceeds the threshold and every section keeps its minimum; the plain optimum
    over the rest. Returns (x, mask of the tags used)."""
    scale = problem.settings.loss_scale
    x = min(
        (problem.solve(x0, mask, "soft_l1", starts) for x0 in starts),
        key=lambda x: robust_cost(problem.residual(x, mask), scale),
    )
    while True:
        res = np.where(mask, problem.position_residuals(x), -np.inf)
        worst = int(np.argmax(res))
        if res[worst] <= outlier_threshold:
            break
        trial = mask.copy()
        trial[worst] = False
        if np.any(problem.counts(trial) < need):
            break
        mask = trial
        x = problem.solve(x, mask, "soft_l1", starts)
    return problem.solve(x, mask, "linear", starts), mask


def _reset_blind_directions(problem: _SectionProblem, x, mask, starts, blind_ratio: float):
    """Directions the tags do not see put back to the first start's values; a start that is
    better (RMS over the tags used) wins. Returns (x, the blind directions (b, 6 S))."""
    n = 6 * problem.S
    _, sv, vt = np.linalg.svd(problem.jacobian(x, mask), full_matrices=True)
    blind = vt[np.concatenate([sv, np.zeros(n - sv.size)]) < blind_ratio * sv[0]]
    if len(blind):
        x = x + blind.T @ (blind @ (starts[0] - x))
    best_start = min(starts, key=lambda x0: problem.rms(x0, mask))
    if problem.rms(best_start, mask) < problem.rms(x, mask):
        x = best_start
    return x, blind
