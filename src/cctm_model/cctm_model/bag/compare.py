"""The model against the measurement, per pressure step: StepComparison and Evaluation.

Per step the model is evaluated at the step's median pressures and compared with the twist
fitted to its median tags (twist_fit.py): length-scaled curvature and torsion, and the tip
error, the model tip against the measured tip (the median tag at s = 1 when there is one,
else the fitted backbone's tip), normalised by the arm length (the measured arc length).
Layout tags sit on the muscles, so their measured tip is always the fitted backbone's.

A multi-section arm: all its section twists are fitted jointly to the step's layout tags
(sections.fit_section_twists, started at the model's section twists); the tip error is the
model's tip (tip_pose_for_pressures) against the fitted chain's tip, normalised by the whole
arm's length (the sum of the fitted sections' arc lengths); per section, the curvature and
torsion of both and the twist error (fitted - model) as the norms of its v [m] and w [rad]
parts. The whole-arm curvature and torsion fields are NaN then (there is no one twist).

With ``strain="linear"`` (single-section arms, layout tags) each step's tags are also fitted
with a strain linear in s, xi_0 + s xi_1 (fit_tags(strain="linear")), next to the constant
twist: the linear_* fields give that fit's tip (its backbone at s = 1, TagFit.tip_pose), the
model's tip error against it and its RMS residual. A real arm under its own weight is no
constant twist, so the constant fit's tip is biased; the linear one is the closer
measurement of where the tip was. The constant-twist fields are the same either way.

(Over 400 lines: one step's comparison for the three fits, single twist, sections and linear
strain, shares its fields and normalisation, so they stay together.)
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..arm.single_section import ArmModel
from ..estimation.tag_fit import STRAIN_MODELS, FitError, TagFit
from .errors import ReadReport
from .steps import PressureStep
from .twist_fit import LayoutMedians, TagMedians, fit_layout_step, fit_step_twist

__all__ = ["StepComparison", "Evaluation", "check_strain", "compare_step"]


@dataclass
class StepComparison:
    """One steady pressure step, from the medians over the captures used (its last half).

    pressures [Pa] gauge (n,); curvature/torsion [rad] length-scaled; tips [m] (3,);
    measured values are NaN when the bag has no tag observations. Tags are in the arm base
    frame; for layout tags, model_tags and measured_tags are those the fit used (outliers
    out), in the order of tag_ids.
    """

    index: int
    inflated: str  # actuator(s) above p_min, '+'-joined; 'none' at rest
    pressures: np.ndarray
    captures: int
    used: int
    t_start: float  # [s] from the bag start
    t_end: float
    model_twist: np.ndarray
    model_curvature: float
    model_torsion: float
    model_tip: np.ndarray
    measured_twist: np.ndarray
    measured_curvature: float
    measured_torsion: float
    measured_tip: np.ndarray
    tip_error: float  # [m]
    arm_length: float  # [m]
    tag_rms_error: float  # [m] model vs median measured tag positions, RMS over the tags
    model_tags: np.ndarray | None = None  # (K, 3) [m] the model's tag positions
    measured_tags: np.ndarray | None = None  # (K, 3) [m] the median measured tag positions
    tag_ids: tuple[int, ...] = ()  # layout tags: the ids of model_tags / measured_tags
    fit_rms: float = float("nan")  # [m] RMS residual of the fitted twist at the median tags it used
    outliers: tuple[int, ...] = ()  # layout tags: ids the robust fit rejected
    outlier_observations: int = 0  # layout tags: single sightings far from their tag's median (left out)
    # Multi-section arms (empty / None for one section); model_twist, measured_twist are (S, 6) then.
    section_names: tuple[str, ...] = ()
    model_section_curvature: np.ndarray | None = None  # (S,) [rad] length-scaled, each section's own
    measured_section_curvature: np.ndarray | None = None
    model_section_torsion: np.ndarray | None = None
    measured_section_torsion: np.ndarray | None = None
    section_twist_error_v: np.ndarray | None = None  # (S,) [m] |v_fit - v_model| of each section's twist
    section_twist_error_w: np.ndarray | None = None  # (S,) [rad] |w_fit - w_model|
    # The pressure level of the step (steps.assign_levels): its index, which visit (trial) of it
    # the step is (1, 2, ...; 0: all its visits pooled), how many steps visited it, and the spread
    # [m] between those visits (evaluate.visit_spread; NaN: visited once, or no tags).
    level: int = 0
    visit: int = 1
    visits: int = 1
    visit_spread: float = float("nan")
    # compare_step(strain="linear"): the fit of a strain linear in s (NaN / None otherwise)
    linear_strain: np.ndarray | None = None  # (12,) [xi_0, xi_1] of the fitted strain [m, rad per unit s]
    linear_tip: np.ndarray | None = None  # (3,) [m] the linear fit's tip (its backbone at s = 1)
    linear_tip_error: float = float("nan")  # [m] model tip against linear_tip
    linear_fit_rms: float = float("nan")  # [m] RMS tag residual of the linear fit

    @property
    def normalized_tip_error(self) -> float:
        return self.tip_error / self.arm_length if self.arm_length > 0 else float("nan")

    @property
    def normalized_linear_tip_error(self) -> float:
        """linear_tip_error / arm length (the constant fit's arc length, as the tip error's)."""
        return self.linear_tip_error / self.arm_length if self.arm_length > 0 else float("nan")


class _Column:
    """A field of every StepComparison of an Evaluation, as one (S,) float array."""

    def __init__(self, doc: str):
        self.__doc__ = doc

    def __set_name__(self, owner, name: str) -> None:
        self.name = name

    def __get__(self, ev, owner=None):
        if ev is None:
            return self
        return np.array([getattr(s, self.name) for s in ev.steps], dtype=float)

    def __set__(self, ev, value) -> None:  # read-only, as the properties it replaced
        raise AttributeError(f"{self.name} is computed from the steps")


@dataclass
class Evaluation:
    """The result of ``evaluate_bag``: the per-step comparisons and what was used or skipped."""

    bag: Path
    arm: ArmModel
    namespace: str
    steps: list[StepComparison]
    has_tags: bool
    messages_used: int
    report: ReadReport
    captures_total: int = 0
    captures_skipped: Counter = field(default_factory=Counter)  # reason -> count
    notes: list[str] = field(default_factory=list)
    files: list[Path] = field(default_factory=list)  # the report's files, once written
    base_transform: np.ndarray | None = None  # (4, 4) camera -> base used for layout tags in a camera frame
    strain: str = "constant"  # "linear": the steps also have the linear-strain fit (linear_* fields)

    @property
    def messages_skipped(self) -> int:
        return self.report.messages_skipped

    @property
    def bytes_skipped(self) -> int:
        return self.report.bytes_skipped

    @property
    def pressures(self) -> np.ndarray:
        """(S, n) gauge [Pa]."""
        return np.array([s.pressures for s in self.steps]).reshape(len(self.steps), self.arm.n_actuators)

    model_curvature = _Column("(S,) [rad] the model's length-scaled curvature (NaN: several sections)")
    measured_curvature = _Column("(S,) [rad] the fitted twist's length-scaled curvature")
    model_torsion = _Column("(S,) [rad] the model's length-scaled torsion (NaN: several sections)")
    measured_torsion = _Column("(S,) [rad] the fitted twist's length-scaled torsion")
    tip_error = _Column("(S,) [m] model tip against the measured tip")
    normalized_tip_error = _Column("(S,) tip error / arm length")
    fit_rms = _Column("(S,) [m] RMS tag residual of each step's fitted twist")
    tag_rms_error = _Column("(S,) [m] RMS of the model's tags against the measured ones")
    visit_spread = _Column("(S,) [m] spread between the visits of each step's pressure level")
    linear_tip_error = _Column("(S,) [m] model tip against the linear-strain fit's tip (NaN: not fitted)")
    normalized_linear_tip_error = _Column("(S,) linear tip error / arm length")
    linear_fit_rms = _Column("(S,) [m] RMS tag residual of each step's linear-strain fit")

    @property
    def repeated_levels(self) -> bool:
        """Some pressure level was visited in more than one step (trial)."""
        return any(s.visits > 1 for s in self.steps)


def _rms(a: np.ndarray, b: np.ndarray) -> float:
    """RMS distance [m] between matching rows of two (K, 3) point sets."""
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def _inflated(arm: ArmModel, p: np.ndarray, tolerance: float) -> str:
    """The actuators more than ``tolerance`` [Pa] above the minimum pressure, '+'-joined."""
    lo = arm.actuator_pressure_limits[:, 0]
    names = [a for a, x, low in zip(arm.actuator_names, p, lo) if x > low + tolerance]
    return "+".join(names) if names else "none"


def check_strain(arm: ArmModel, strain: str, layout_tags: bool) -> None:
    """ValueError unless ``strain`` is a strain model (estimation.tag_fit.STRAIN_MODELS) that
    can be fitted to this arm's tags: a linear strain to the layout tags of a single-section
    arm only (fit_tags; the backbone tags' and the section chain's fits have one twist)."""
    if strain not in STRAIN_MODELS:
        raise ValueError(f"strain must be one of {', '.join(STRAIN_MODELS)}, got {strain!r}")
    if strain == "constant":
        return
    if arm.n_sections > 1:
        raise ValueError(
            f"a {strain} strain is fitted to the tags of a single-section arm only "
            f"(arm {arm.name!r} has {arm.n_sections} sections)"
        )
    if not layout_tags:
        raise ValueError(
            f"a {strain} strain is fitted to layout tags (ids) only, not to tags with arc positions"
        )


def compare_step(
    arm: ArmModel,
    step: PressureStep,
    index: int,
    medians: TagMedians | LayoutMedians | None,
    *,
    use_orientations: bool,
    step_tolerance: float,
    strain: str = "constant",
) -> StepComparison:
    """The model at the step's median pressures against the twist fitted to ``medians``,
    the median tags of the captures the step uses (twist_fit.median_tags, or
    median_layout_tags in the base frame; None for a model-only comparison, whose measured
    values are NaN). ``step_tolerance`` [Pa] decides which actuators count as inflated.
    ``strain="linear"``: also the linear-strain fit (module doc; layout tags of a
    single-section arm, else ValueError). Raises estimation.tag_fit.FitError when the
    constant twist fit fails; a failed linear fit leaves the linear fields NaN."""
    if strain != "constant" and medians is not None:
        check_strain(arm, strain, isinstance(medians, LayoutMedians))
    if arm.n_sections > 1:
        return _compare_sections(
            arm, step, index, medians, use_orientations=use_orientations, step_tolerance=step_tolerance
        )
    xi_m = arm.equilibrium_twist(step.pressures)
    shape_m = arm.shape(xi_m)
    model_tip = arm.tip_pose(xi_m)[:3, 3]
    if isinstance(medians, LayoutMedians):
        f = _fit_layout(arm, medians, xi_m, use_orientations, strain)
    elif medians is not None:
        f = _fit_backbone(arm, medians, xi_m)
    else:
        f = _Fit(
            np.full(6, np.nan), float("nan"), float("nan"), np.full(3, np.nan), float(shape_m.arc_length)
        )
    return StepComparison(
        **_step_fields(arm, step, index, step_tolerance),
        model_twist=xi_m,
        model_curvature=float(shape_m.curvature),
        model_torsion=float(shape_m.torsion),
        model_tip=model_tip,
        measured_curvature=float(f.curvature),
        measured_torsion=float(f.torsion),
        tip_error=float(np.linalg.norm(model_tip - f.tip)) if medians is not None else float("nan"),
        **f.fields(),
        **_linear_fields(f.linear, model_tip),
    )


class _Fit(NamedTuple):
    """What a step's fit measured: its twist, curvature and torsion [rad] (length-scaled),
    tip [m] (3,), arc length [m], and the tags compared (NaN / None without tags)."""

    twist: np.ndarray
    curvature: float
    torsion: float
    tip: np.ndarray
    length: float
    model_tags: np.ndarray | None = None  # (K, 3) [m]
    measured_tags: np.ndarray | None = None  # (K, 3) [m]
    ids: tuple = ()
    tag_rms: float = float("nan")  # [m] model tags against the measured ones
    fit_rms: float = float("nan")  # [m] fitted tags against the measured ones
    outliers: tuple = ()
    outlier_observations: int = 0  # layout tags: single sightings far from their tag's median
    linear: TagFit | None = None  # the linear-strain fit of the same tags (strain="linear")

    def fields(self) -> dict:
        """The StepComparison fields of the measurement (all but curvature and torsion)."""
        return dict(
            measured_twist=self.twist,
            measured_tip=self.tip,
            arm_length=float(self.length),
            tag_rms_error=self.tag_rms,
            model_tags=self.model_tags,
            measured_tags=self.measured_tags,
            tag_ids=tuple(int(i) for i in self.ids),
            fit_rms=self.fit_rms,
            outliers=tuple(int(i) for i in self.outliers),
            outlier_observations=self.outlier_observations,
        )


def _step_fields(arm: ArmModel, step: PressureStep, index: int, step_tolerance: float) -> dict:
    """The StepComparison fields that describe the step itself."""
    return dict(
        index=index,
        inflated=_inflated(arm, step.pressures, step_tolerance),
        pressures=step.pressures,
        captures=len(step.captures),
        used=len(step.used),
        t_start=step.t_start,
        t_end=step.t_end,
        level=step.level,
        visit=step.visit,
        visits=step.visits,
    )


def _layout_tags(arm: ArmModel, medians: LayoutMedians, model_twist, ids) -> tuple[np.ndarray, np.ndarray]:
    """((K, 3) model, (K, 3) median measured) positions [m] of the layout tags ``ids``."""
    rows = [medians.ids.tolist().index(i) for i in ids]
    return arm.tag_poses(model_twist, list(ids))[:, :3, 3], medians.poses[rows, :3, 3]


def _fit_layout(
    arm: ArmModel, medians: LayoutMedians, xi_m: np.ndarray, use_orientations: bool, strain: str = "constant"
) -> _Fit:
    """One section's twist fitted (robustly) to the step's median layout tags; with
    ``strain="linear"`` also a linear strain (:func:`_fit_linear`)."""
    fit = fit_layout_step(arm, medians, xi_m, use_orientations)
    shape_f = arm.shape(fit.twist)
    model_tags, measured_tags = _layout_tags(arm, medians, xi_m, fit.used)
    linear = _fit_linear(arm, medians, fit.twist, use_orientations) if strain == "linear" else None
    return _Fit(
        fit.twist, shape_f.curvature, shape_f.torsion, arm.tip_pose(fit.twist)[:3, 3], shape_f.arc_length,
        model_tags, measured_tags, fit.used, _rms(model_tags, measured_tags), fit.rms, fit.outliers,
        medians.outlier_observations, linear,
    )  # fmt: skip


def _fit_linear(
    arm: ArmModel, medians: LayoutMedians, xi_f: np.ndarray, use_orientations: bool
) -> TagFit | None:
    """The linear strain fitted to the same medians, started at the constant fit ``xi_f``
    (fit_tags adds its other starts), or None when it fails: the constant fit's figures
    stand without it, and the step stays in the report."""
    try:
        return fit_layout_step(arm, medians, xi_f, use_orientations, strain="linear")
    except FitError:
        return None


def _linear_fields(fit: TagFit | None, model_tip: np.ndarray) -> dict:
    """The StepComparison linear_* fields of a linear-strain fit (none without one)."""
    if fit is None:
        return {}
    tip = fit.tip_pose[:3, 3]  # the Magnus-integrated backbone at s = 1, not exp(twist)
    return dict(
        linear_strain=np.asarray(fit.strain_coefficients, dtype=float),
        linear_tip=tip,
        linear_tip_error=float(np.linalg.norm(model_tip - tip)),
        linear_fit_rms=float(fit.rms),
    )


def _fit_backbone(arm: ArmModel, medians: TagMedians, xi_m: np.ndarray) -> _Fit:
    """One section's twist fitted to the step's median backbone tags; the measured tip is the
    tag at s = 1 when there is one, else the fitted backbone's."""
    xi_f = fit_step_twist(medians, xi_m)
    shape_f = arm.shape(xi_f)
    s, measured_tags = medians.arc_positions, medians.positions
    at_tip = np.flatnonzero(np.abs(s - 1.0) < 1e-9)
    tip = measured_tags[at_tip[0]] if at_tip.size else arm.tip_pose(xi_f)[:3, 3]
    model_tags = arm.backbone_poses(xi_m, s=s)[:, :3, 3]
    fitted = arm.backbone_poses(xi_f, s=s)[:, :3, 3]
    return _Fit(
        xi_f, shape_f.curvature, shape_f.torsion, tip, shape_f.arc_length,
        model_tags, measured_tags, (), _rms(model_tags, measured_tags), _rms(fitted, measured_tags),
    )  # fmt: skip


def _compare_sections(
    arm: ArmModel,
    step: PressureStep,
    index: int,
    medians: LayoutMedians | None,
    *,
    use_orientations: bool,
    step_tolerance: float,
) -> StepComparison:
    """compare_step of a multi-section arm (see the module doc)."""
    if medians is not None and not isinstance(medians, LayoutMedians):
        raise ValueError(
            f"arm {arm.name!r} has {arm.n_sections} sections: it is compared with the tags of its layout only"
        )
    S = arm.n_sections
    X_m = arm.section_twists(step.pressures)
    shape_m = arm.shape(X_m)
    model_tip = arm.tip_pose_for_pressures(step.pressures)[:3, 3]
    nan = np.full(S, np.nan)
    meas_curv = meas_tors = dv = dw = nan
    f = _Fit(np.full((S, 6), np.nan), nan, nan, np.full(3, np.nan), float(np.sum(shape_m.arc_length)))
    tip_err = float("nan")
    if medians is not None:
        fit = fit_layout_step(arm, medians, X_m, use_orientations)
        X_f = fit.twists
        shape_f = arm.shape(X_f)
        meas_curv = np.asarray(shape_f.curvature, dtype=float)
        meas_tors = np.asarray(shape_f.torsion, dtype=float)
        model_tags, measured_tags = _layout_tags(arm, medians, X_m, fit.used)
        f = _Fit(
            X_f, nan, nan, arm.tip_pose(X_f)[:3, 3], float(np.sum(shape_f.arc_length)),
            model_tags, measured_tags, fit.used, _rms(model_tags, measured_tags), fit.rms, fit.outliers,
            medians.outlier_observations,
        )  # fmt: skip
        tip_err = float(np.linalg.norm(model_tip - f.tip))
        dv = np.linalg.norm(X_f[:, :3] - X_m[:, :3], axis=1)
        dw = np.linalg.norm(X_f[:, 3:] - X_m[:, 3:], axis=1)
    return StepComparison(
        **_step_fields(arm, step, index, step_tolerance),
        model_twist=X_m,
        model_curvature=float("nan"),
        model_torsion=float("nan"),
        model_tip=model_tip,
        measured_curvature=float("nan"),
        measured_torsion=float("nan"),
        tip_error=tip_err,
        **f.fields(),
        section_names=tuple(sec.name for sec in arm.sections),
        model_section_curvature=np.asarray(shape_m.curvature, dtype=float),
        measured_section_curvature=meas_curv,
        model_section_torsion=np.asarray(shape_m.torsion, dtype=float),
        measured_section_torsion=meas_tors,
        section_twist_error_v=dv,
        section_twist_error_w=dw,
    )
