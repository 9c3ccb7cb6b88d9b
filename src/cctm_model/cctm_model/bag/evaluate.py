"""`cctm-eval`: offline evaluation of a bag against the model (no ROS graph needed).

    cctm-eval BAG [--arm ARM_YAML] [--muscle MUSCLE_YAML] [-o REPORT_DIR] [--namespace NS]
              [--extrinsic X Y Z ROLL PITCH YAW] [--base-frame FRAME] [--group-levels]
              [--strain {constant,linear}]

Re-runs the model on the recorded pressures of one arm (optionally with another arm or
muscle characterization) and compares it with the tag observations, as the paper does:

- steps.py reads the pressures, setpoints and tags and groups the captures into steady
  pressure steps; steps at the same pressure level (within the step tolerance) are visits
  of one level in separate trials: kept apart (each visit its own step, with its visit
  index), or with ``group_levels`` pooled into one step per level (the captures of all its
  visits together); either way the notes say which, and each step carries the spread
  between the visits of its level (:func:`visit_spread`: the hysteresis a constant model
  cannot follow);
- twist_fit.py fits one constant twist per step to its median tags (tags with arc
  positions on the backbone; or tags of the arm's layout by id, in a camera frame aligned
  to the arm base once per bag); for a multi-section arm, all its section twists jointly
  to the step's layout tags (sections.fit_section_twists);
- compare.py sets the model at the step's median pressures against that fit (with
  ``strain="linear"``, cctm-eval --strain linear, also against a fit of a strain linear in
  s to the same layout tags: the report gives both tips);
- report.py writes REPORT_DIR (summary.csv, summary.txt, and the plots of plots.py).

Without camera/tags the evaluation is of the model only, with a note saying so.

(Over 400 lines: the options, their checks and the one pass over a bag that uses them.)
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..arm.base import Arm
from ..arm.single_section import ArmModel
from ..config import ConfigError, package_share, resolve_config
from ..estimation.tag_fit import STRAIN_MODELS, FitError
from ..topics import STANDARD_ATMOSPHERE
from .compare import Evaluation, StepComparison, check_strain, compare_step
from .errors import BagError, ReadReport
from .options import resolve_options
from .reader import BagReader
from .report import write_report
from .steps import (
    ArmRecording,
    PressureStep,
    assign_levels,
    group_steps,
    levels_note,
    pool_levels,
    read_arm_recording,
    take_captures,
)
from .twist_fit import LayoutMedians, TagMedians, camera_to_base, median_layout_tags, median_tags

__all__ = ["BagSteps", "StepOptions", "EvaluateOptions", "read_bag_steps", "evaluate_bag", "visit_spread"]


def _arm_config_named_in(reader: BagReader, bag: Path) -> Path:
    """The arm config the bag's metadata names (custom_data cctm.arm_config) as recorded:
    absolute, or relative to the working directory, the bag, the bag's folder or the
    installed share directory of cctm_model (a bag recorded at the repository root names
    config/arms/<arm>.yaml), else package://<pkg>/<path> or an installed arm's name
    (:func:`cctm_model.config.resolve_config`)."""
    named = reader.custom_data.get("cctm.arm_config")
    if not named:
        raise BagError(
            f"{bag}: no arm config given (--arm) and the bag does not name one "
            "(metadata custom_data cctm.arm_config)"
        )
    home = bag if bag.is_dir() else bag.parent
    candidates = [Path(named), home / named, home.parent / named]
    try:
        candidates.append(package_share("cctm_model") / named)
    except LookupError:
        pass
    found = next((c for c in candidates if c.is_file()), None)
    if found is None:
        try:
            found = resolve_config(named, "arm")
        except ConfigError as e:
            raise BagError(
                f"{bag}: the arm config the bag names ({named}) is not found ({e.problem}); pass --arm"
            ) from None
        if not found.is_file():
            raise BagError(f"{bag}: the arm config the bag names ({named}) is not found; pass --arm")
    return found


@dataclass
class BagSteps:
    """What a bag measured of one arm, before any model is compared with it.

    steps: the steady pressure steps (with their level, visit and visits; with
    group_levels one pooled step per level); medians: per step its median tags (TagMedians,
    or LayoutMedians in the arm base frame; None without tags); base_transform: (4, 4) the
    camera -> base transform used for layout tags in a camera frame (else None); spreads:
    per step [m] the spread between the visits of its level (:func:`visit_spread`; NaN for a
    level visited once or without tags).
    """

    bag: Path
    arm: ArmModel
    recording: ArmRecording
    steps: list[PressureStep]
    medians: list[TagMedians | LayoutMedians | None]
    base_transform: np.ndarray | None
    captures_total: int
    report: ReadReport
    skipped: Counter = field(default_factory=Counter)
    notes: list[str] = field(default_factory=list)
    spreads: list[float] = field(default_factory=list)


@dataclass(frozen=True)
class StepOptions:
    """How :func:`read_bag_steps` reads a bag into steady steps (``cctm-eval``'s flags).

    namespace: the arm's namespace in the bag (None: the only one).
    atmospheric_pressure [Pa]: recorded absolute pressures -> gauge.
    step_tolerance [Pa]: a step's captures stay this close to its setpoint (when the bag
        has regulators/<a>/setpoint) or to its settled last capture (measured pressures).
    min_captures, min_step_duration [s]: shorter steps are transients and dropped (a camera
        frame burst can give two captures at one pressure sample mid-transient).
    pressure_tolerance [Pa]: measured pressures this far outside the muscle's range are
        clipped into it (sensor noise); farther out the capture is skipped.
    use_orientations: fit the twist to the tags' orientations as well as their positions
        (weighted by position_stddev / orientation_stddev): torsion becomes observable on a
        straight backbone and the curvature's noise floor drops. Off by default: the paper
        fits positions only.
    base_transform: (4, 4) camera -> arm base (p_base = T p_cam), a known extrinsic for
        layout tags in a camera frame; None: estimated over the bag's steps from the
        layout's base tag (estimation.extrinsic.estimate_base_transform).
    base_frame: header.frame_id of layout tags already in the arm base frame (None: the
        arm's namespace's, '<ns>/arm_base', 'arm_base' at the root); any other frame is a
        camera's.
    progress: a progress bar on stderr while reading a large bag.
    group_levels: pool the steps at one pressure level (all pressures within
        step_tolerance of each other: one level visited in separate trials, e.g. up and down
        sweeps) into one step, whose medians are over the captures of all its visits; off:
        each visit is its own step (with its visit index). The notes say which.
    """

    namespace: str | None = None
    atmospheric_pressure: float = STANDARD_ATMOSPHERE
    step_tolerance: float = 3000.0
    min_captures: int = 3
    min_step_duration: float = 0.25
    pressure_tolerance: float = 5000.0
    use_orientations: bool = False
    base_transform: Any = None
    base_frame: str | None = None
    progress: bool = True
    group_levels: bool = False

    def __post_init__(self):
        if self.min_captures < 1:
            raise ValueError(f"min_captures must be >= 1, got {self.min_captures}")


@dataclass(frozen=True)
class EvaluateOptions(StepOptions):
    """:class:`StepOptions` and what :func:`evaluate_bag` adds: ``plots``, the report's PNGs
    (else its CSV and table only); ``strain``: "constant" (the paper's one twist per step) or
    "linear": each step's layout tags also fitted with a strain linear in s (fit_tags'
    strain="linear"; single-section arms), whose tip and the model's tip error against it
    the report gives next to the constant twist's (compare.py)."""

    plots: bool = True
    strain: str = "constant"

    def __post_init__(self):
        super().__post_init__()
        if self.strain not in STRAIN_MODELS:
            raise ValueError(f"strain must be one of {', '.join(STRAIN_MODELS)}, got {self.strain!r}")


def read_bag_steps(
    bag: str | Path,
    arm_config: str | Path | ArmModel | None = None,
    muscle: str | Path | None = None,
    options: StepOptions | None = None,
    **legacy,
) -> BagSteps:
    """Read ``bag``, group it into steady steps and take each step's median tags (the arm
    as for :func:`evaluate_bag`; ``options``: :class:`StepOptions`, an EvaluateOptions too;
    the old keyword arguments still work, deprecated). Raises BagError or ConfigError."""
    o = resolve_options(StepOptions, options, legacy, "read_bag_steps")
    bag = Path(bag)
    with BagReader(bag) as reader:
        arm = _arm_of(reader, bag, arm_config, muscle)
        recording = read_arm_recording(
            reader,
            arm,
            o.namespace,
            atmospheric_pressure=o.atmospheric_pressure,
            use_orientations=o.use_orientations,
            progress=o.progress,
            base_frame=o.base_frame,
        )
    if arm.n_sections > 1 and recording.has_tags and not recording.layout_tags:
        raise BagError(
            f"{bag}: arm {arm.name!r} has {arm.n_sections} sections: its tags must be those of "
            "its layout (by id), not tags with arc positions on one backbone"
        )
    notes = list(recording.notes)
    skipped = Counter(recording.skipped)
    captures = take_captures(recording, arm, o.pressure_tolerance)
    skipped.update(captures.skipped)
    steps, transients, steps_note = group_steps(
        recording,
        captures,
        step_tolerance=o.step_tolerance,
        min_captures=o.min_captures,
        min_step_duration=o.min_step_duration,
    )
    skipped.update(transients)
    notes.append(steps_note)
    steps = assign_levels(steps, o.step_tolerance)
    # the medians of each visit (a step as found): they align a camera frame and give the spread
    medians, T = _medians(bag, arm, recording, _step_tags(captures, steps), o, notes)
    spread_of = _level_spreads(steps, medians)
    if o.group_levels:
        steps = pool_levels(steps, captures)
        medians = _pooled_medians(arm, recording, _step_tags(captures, steps), o, T)
    if steps:
        notes.append(levels_note(steps, o.group_levels) + _spread_summary(spread_of))
    spreads = [spread_of[s.level] for s in steps]
    report = reader.report
    return BagSteps(bag, arm, recording, steps, medians, T, captures.total, report, skipped, notes, spreads)


def _step_tags(captures, steps: list[PressureStep]) -> list[list | None]:
    """Per step the tag captures it uses (None without tags)."""
    return [[captures.tags[k] for k in step.used] if captures.tags is not None else None for step in steps]


def _medians(
    bag: Path, arm: ArmModel, recording: ArmRecording, step_tags: list, o: StepOptions, notes: list[str]
) -> tuple[list[TagMedians | LayoutMedians | None], np.ndarray | None]:
    """Per step its median tags (layout tags in the arm base frame) and the camera -> base
    transform used (None when there is none)."""
    if recording.layout_tags:
        return _layout_medians(bag, arm, recording, step_tags, o, notes)
    return [median_tags(tags, o.use_orientations) if tags is not None else None for tags in step_tags], None


def _pooled_medians(
    arm: ArmModel, recording: ArmRecording, step_tags: list, o: StepOptions, T: np.ndarray | None
) -> list[TagMedians | LayoutMedians | None]:
    """The median tags of pooled steps, layout tags moved into the base frame by ``T``, the
    transform found from the visits' medians (so that pooling does not change it)."""
    if not recording.layout_tags:
        return [median_tags(tags, o.use_orientations) if tags is not None else None for tags in step_tags]
    medians = [median_layout_tags(tags, arm.tags) for tags in step_tags]
    return [None if m is None else m.to_base(np.eye(4) if T is None else T) for m in medians]


def _positions_by_tag(medians: TagMedians | LayoutMedians) -> dict:
    """{tag key (arc position or layout id): median position (3,) [m]}."""
    if isinstance(medians, LayoutMedians):
        return {int(i): medians.poses[k, :3, 3] for k, i in enumerate(medians.ids)}
    return {float(s): medians.positions[k] for k, s in enumerate(medians.arc_positions)}


def visit_spread(medians) -> float:
    """[m] the spread between the visits of one pressure level: the RMS, over the tags all
    visits saw and over the pairs of visits, of the distance between two visits' median
    positions of a tag (for two visits: the RMS distance between their median tags). The
    shapes of a level differ between visits by the muscles' hysteresis, which a model with
    one shape per pressure cannot follow. ``medians``: the visits' median tags (TagMedians,
    or LayoutMedians in one frame; None entries are left out). NaN with fewer than two
    visits with tags, or no tag common to them."""
    by_tag = [_positions_by_tag(m) for m in medians if m is not None]
    if len(by_tag) < 2:
        return float("nan")
    common = set(by_tag[0]).intersection(*by_tag[1:])
    if not common:
        return float("nan")
    keys = sorted(common)
    P = np.array([[d[key] for key in keys] for d in by_tag])  # (V, K, 3)
    i, j = np.triu_indices(len(P), k=1)
    return float(np.sqrt(np.mean(np.sum((P[i] - P[j]) ** 2, axis=-1))))


def _level_spreads(steps: list[PressureStep], medians: list) -> dict[int, float]:
    """{level: visit_spread of its visits' medians} of steps with their levels assigned."""
    by_level: dict[int, list] = {}
    for step, m in zip(steps, medians):
        by_level.setdefault(step.level, []).append(m)
    return {lvl: visit_spread(ms) for lvl, ms in by_level.items()}


def _spread_summary(spread_of: dict[int, float]) -> str:
    """'; spread between visits ...' of the levels visited more than once with tags, or ''."""
    x = np.array([v for v in spread_of.values() if np.isfinite(v)])
    if not x.size:
        return ""
    return (
        f"; spread between the visits of a level (RMS distance of their median tags) over "
        f"{x.size} level{'s' if x.size > 1 else ''}: median {1e3 * np.median(x):.2f} mm, "
        f"max {1e3 * np.max(x):.2f} mm"
    )


def _arm_of(reader: BagReader, bag: Path, arm_config, muscle) -> ArmModel:
    """The arm to evaluate: ``arm_config`` (an ArmModel, or a config to load; None: the one
    the bag names), its muscle replaced by the ``muscle`` config when given."""
    if arm_config is None:
        arm_config = _arm_config_named_in(reader, bag)
    arm = arm_config if isinstance(arm_config, Arm) else ArmModel.from_yaml(arm_config)
    return arm if muscle is None else arm.with_muscle(muscle)


def _layout_medians(
    bag: Path, arm: ArmModel, recording: ArmRecording, step_tags: list, o: StepOptions, notes: list[str]
) -> tuple[list[LayoutMedians | None], np.ndarray | None]:
    """Each step's median layout tags, moved into the arm base frame, and the (4, 4) camera ->
    base transform used (None when the tags were in the base frame). Appends to ``notes``
    how the camera was aligned and how many sightings of unknown ids were ignored."""
    medians = [median_layout_tags(tags, arm.tags) for tags in step_tags]
    try:
        T, how = camera_to_base(
            arm, [m for m in medians if m is not None], o.base_transform, o.use_orientations
        )
    except FitError as exc:
        raise BagError(
            f"{bag}: cannot align the camera frame to the arm base: {exc} (give the extrinsic: --extrinsic)"
        ) from None
    medians = [None if m is None else m.to_base(T) for m in medians]
    notes.append(how)
    unknown = sum(m.unknown for m in medians if m is not None)
    if unknown:
        notes.append(f"{unknown} sightings of tag ids not in the layout of {arm.name} ignored")
    return medians, (None if recording.tags[0].frame == "base" else T)


def evaluate_bag(
    bag: str | Path,
    arm_config: str | Path | ArmModel | None = None,
    muscle: str | Path | None = None,
    report_dir: str | Path | None = None,
    options: EvaluateOptions | None = None,
    **legacy,
) -> Evaluation:
    """Evaluate ``bag`` against the model of ``arm_config`` (YAML path or ArmModel; None =
    the arm named in the bag's metadata, ``cctm.arm_config``), its muscle replaced by the
    ``muscle`` YAML when given. Writes the report into ``report_dir`` when given.

    options: :class:`EvaluateOptions` (namespace, tolerances, orientations, extrinsic, ...;
    the old keyword arguments still work, deprecated).
    Raises BagError (MissingTopicError, ActuatorMismatchError, BagReadError) or ConfigError.
    """
    o = resolve_options(EvaluateOptions, options, legacy, "evaluate_bag")
    m = read_bag_steps(bag, arm_config, muscle, o)
    notes, skipped = list(m.notes), Counter(m.skipped)
    if m.recording.has_tags:
        check_strain(m.arm, o.strain, m.recording.layout_tags)  # before any step is fitted
        notes.append(
            "twist fitted to the median tag "
            + ("positions and orientations" if o.use_orientations else "positions (as the paper)")
        )
    comparisons = _compare_steps(m, o, skipped, notes)
    if o.strain == "linear" and m.recording.has_tags:
        notes.append(_linear_note(comparisons))
    if not comparisons:
        notes.append("no steady pressure step found (every capture was skipped or in a transient)")
    if m.report.messages_skipped or m.report.bytes_skipped:
        notes.append(f"bag damage: {m.report.summary()}")
    r = m.recording
    ev = Evaluation(
        m.bag, m.arm, r.namespace, comparisons, r.has_tags, r.messages_used, m.report,
        m.captures_total, skipped, notes, base_transform=m.base_transform, strain=o.strain,
    )  # fmt: skip
    if report_dir is not None:
        write_report(ev, report_dir, plots=o.plots)
    return ev


def _compare_steps(
    m: BagSteps, o: EvaluateOptions, skipped: Counter, notes: list[str]
) -> list[StepComparison]:
    """The model against each step's fit; a step whose fit fails is counted in ``skipped``
    and said in ``notes``."""
    comparisons: list[StepComparison] = []
    spreads = m.spreads or [float("nan")] * len(m.steps)
    for step, medians, spread in zip(m.steps, m.medians, spreads):
        try:
            c = compare_step(
                m.arm,
                step,
                len(comparisons),
                medians,
                use_orientations=o.use_orientations,
                step_tolerance=o.step_tolerance,
                strain=o.strain,
            )
            c.visit_spread = float(spread)
            comparisons.append(c)
        except FitError as exc:
            skipped["in steps whose twist fit failed"] += len(step.used)
            notes.append(f"step at {', '.join(f'{x / 1e3:.0f}' for x in step.pressures)} kPa: {exc}")
    return comparisons


def _linear_note(comparisons: list[StepComparison]) -> str:
    """What --strain linear added, and in how many steps its fit failed."""
    failed = sum(1 for c in comparisons if c.linear_tip is None)
    return (
        "strain linear: each step's tags also fitted with a strain xi_0 + s xi_1 (the same tags, "
        "started at the constant twist); lin tip err: the model tip against that fit's tip"
        + (f"; the linear fit failed in {failed} step{'s' if failed != 1 else ''} (NaN)" if failed else "")
    )
