"""One arm's recorded series, and their grouping into steady pressure steps.

Reads, in one pass over a bag, the measured pressures (``regulators/<a>/pressure``,
sensor_msgs/FluidPressure: absolute Pa, turned into gauge Pa), the commanded setpoints
(``regulators/<a>/setpoint``, when every actuator has them) and the tag observations
(``camera/tags``, cctm_msgs/TagObservations) of one arm namespace. Each tag observation is a
capture, taken with the latest pressure of each actuator at its stamp (without tags: each
pressure sample is one). A tag observation either gives each tag's arc position s (tags on
the backbone, poses in the arm base frame: the simulator's original form) or leaves
arc_positions empty: then its tag ids are looked up in the arm's tag layout, and its poses
are in header.frame_id, the arm base frame when that is ``base_frame`` (default: the arm's,
``<ns>/arm_base``), else a camera's (a
detector on a real rig). Captures are grouped into steps: runs with the same commanded
setpoints, else runs whose measured pressures stay within a tolerance of the run's settled
last capture; runs too short to be steady are transients and dropped. Steps whose pressures
are all within the tolerance of each other are visits of one level in separate trials (up and
down sweeps): ``assign_levels`` numbers the levels and visits, ``pool_levels`` joins the visits
of each level into one step.

(Over 450 lines: the recording's types, its reading, its grouping and the steps' levels share
those types and stay one module, importable as one since the first bag tools.)
"""

from __future__ import annotations

import dataclasses
import sys
from collections import Counter
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..arm.single_section import ArmModel
from ..lie.se3 import quaternion_to_matrix
from ..topics import (
    ARM_BASE_FRAME,
    CAMERA_TAGS,
    FLUID_PRESSURE_TYPE,
    PRESSURE,
    SETPOINT,
    TAG_OBSERVATIONS_TYPE,
    arm_base_frame,
    gauge_from_absolute,
    normalize_namespace,
    ns_to_seconds,
    parse_regulator_topic,
    regulator_topic,
    resolve_name,
    stamp_to_ns,
)
from .errors import ActuatorMismatchError, BagError, MissingTopicError
from .reader import BagReader
from .twist_fit import rotation_weight

# ARM_BASE_FRAME (contract): the base frame's name; in namespace /arm1 the frame is
# arm1/arm_base (contract.arm_base_frame), model_node's and camera_sim's default frame_id.

__all__ = [
    "ARM_BASE_FRAME",
    "Series",
    "TagCapture",
    "ArmRecording",
    "Captures",
    "PressureStep",
    "pressure_topics_by_namespace",
    "read_arm_recording",
    "take_captures",
    "group_steps",
    "assign_levels",
    "pool_levels",
    "levels_note",
]


class Series(NamedTuple):
    """A pressure time series: stamps (N,) [ns] ascending, gauge values (N,) [Pa]."""

    stamps: np.ndarray
    values: np.ndarray

    @classmethod
    def from_samples(cls, samples: list[tuple[int, float]]) -> "Series":
        arr = np.array(sorted(samples))
        return cls(arr[:, 0].astype(np.int64), arr[:, 1])

    def latest(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The latest value at or before each stamp of ``t`` [ns]: (values, available mask)."""
        idx = np.searchsorted(self.stamps, t, side="right") - 1
        ok = idx >= 0
        return np.where(ok, self.values[np.clip(idx, 0, None)] if self.values.size else 0.0, np.nan), ok


class TagCapture(NamedTuple):
    """One tag observation: stamp [ns], arc positions s (K,), positions (K, 3) [m]; with
    orientations, rotations (K, 3, 3) and the rotation weight [m/rad], else None.

    Layout tags (arc_positions empty in the message): arc_positions is empty, ids (K,) the
    tag ids, frame "camera" or "base" (the poses' frame), rotations always decoded when the
    message has them (a camera frame is aligned by the base tag's orientation)."""

    stamp: int
    arc_positions: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray | None
    rotation_weight: float | None
    ids: np.ndarray | None = None
    frame: str = "base"

    @property
    def layout(self) -> bool:
        return self.ids is not None


@dataclass
class ArmRecording:
    """What a bag recorded of one arm (see the module doc).

    pressures, setpoints: actuator -> Series (setpoints None unless every actuator has some);
    tags: sorted by stamp, [] without usable tag observations, all of one kind (backbone
    tags, or layout tags in one frame); start_time [ns] of the bag; skipped: messages left
    out, reason -> count; notes: what the evaluation should say.
    """

    namespace: str
    tags_topic: str
    pressures: dict[str, Series]
    setpoints: dict[str, Series] | None
    tags: list[TagCapture]
    messages_used: int
    start_time: int
    skipped: Counter = field(default_factory=Counter)
    notes: list[str] = field(default_factory=list)

    @property
    def has_tags(self) -> bool:
        return bool(self.tags)

    @property
    def layout_tags(self) -> bool:
        """The tags are identified by id through the arm's layout (not by arc position)."""
        return bool(self.tags) and self.tags[0].layout


@dataclass
class Captures:
    """The captures kept for evaluation: stamps (M,) [ns], pressures (M, n) gauge [Pa]
    clipped into the muscle's range, tags (M,) when the bag has them (else None); total
    counts the captures before any was skipped, skipped says why (reason -> count)."""

    stamps: np.ndarray
    pressures: np.ndarray
    tags: list[TagCapture] | None
    total: int
    skipped: Counter = field(default_factory=Counter)


@dataclass
class PressureStep:
    """A steady step: the indices (into Captures) of its captures, the last half of them
    (used: the arm has settled), their median gauge pressures (n,) [Pa], and its first and
    last capture [s] from the bag start.

    A pressure level can be visited in several separate steps (trials: up and down sweeps,
    :func:`assign_levels`): level, its index (in the order of first visits); visit, which
    visit of the level the step is (1, 2, ... in time order; 0: all visits pooled into one
    step, :func:`pool_levels`); visits, how many steps visited the level."""

    captures: np.ndarray
    used: np.ndarray
    pressures: np.ndarray
    t_start: float
    t_end: float
    level: int = 0
    visit: int = 1
    visits: int = 1


# ----------------------------------------------------------------------------- topics


def pressure_topics_by_namespace(topics) -> dict[str, dict[str, str]]:
    """{namespace ('' or '/ns'): {actuator: pressure topic}} from a bag's topic names."""
    out: dict[str, dict[str, str]] = {}
    for t in topics:
        parsed = parse_regulator_topic(t)
        if parsed is not None and parsed[2] == PRESSURE:
            ns, actuator, _ = parsed
            out.setdefault(ns, {})[actuator] = t
    return out


def _choose_namespace(reader: BagReader, namespace: str | None) -> tuple[str, dict[str, str]]:
    groups = pressure_topics_by_namespace(reader.topics)
    if namespace is not None:
        ns = normalize_namespace(namespace)
        if ns not in groups:
            raise MissingTopicError(
                f"{reader.path}: no pressure topic {ns}/regulators/<actuator>/pressure in the bag "
                f"(namespaces with pressure topics: {', '.join(k or '/' for k in sorted(groups)) or 'none'})"
            )
        return ns, groups[ns]
    if not groups:
        raise MissingTopicError(
            f"{reader.path}: no pressure topics (regulators/<actuator>/pressure) in the bag; "
            f"its topics: {', '.join(sorted(reader.topics)) or 'none'}"
        )
    if len(groups) > 1:
        raise BagError(
            f"{reader.path}: the bag holds several arms "
            f"(namespaces {', '.join(k or '/' for k in sorted(groups))}): choose one with --namespace"
        )
    return next(iter(groups.items()))


def _check_actuators(reader: BagReader, arm: ArmModel, ns: str, topics: dict[str, str]) -> None:
    arm_names, bag_names = arm.actuator_names, sorted(topics)
    if set(arm_names) == set(bag_names):
        return
    missing = [a for a in arm_names if a not in topics]
    extra = [a for a in bag_names if a not in arm_names]
    lists = (
        f"arm {arm.name} has actuators [{', '.join(arm_names)}], "
        f"the bag has pressure topics for [{', '.join(bag_names)}]"
    )
    if missing and not extra:
        raise MissingTopicError(
            f"{reader.path}: missing topic(s) "
            f"{', '.join(resolve_name(regulator_topic(a, PRESSURE), ns) for a in missing)}: {lists}"
        )
    raise ActuatorMismatchError(
        f"{reader.path}: the arm config does not match the bag: {lists}"
        + (f"; no pressure topic for {', '.join(missing)}" if missing else "")
        + (f"; no actuator in the arm for {', '.join(extra)}" if extra else "")
    )


def _check_type(reader: BagReader, topic: str, msgtype: str) -> None:
    if reader.topics[topic].msgtype != msgtype:
        raise BagError(
            f"{reader.path}: topic {topic} has type {reader.topics[topic].msgtype}, expected {msgtype}"
        )


# ---------------------------------------------------------------------------- reading


def _stamp(header, log_time: int) -> int:
    """The header stamp [ns]; the log time when the stamp is unset (0)."""
    ns = stamp_to_ns(header.stamp)
    return ns if ns > 0 else int(log_time)


def _rotations(msg) -> np.ndarray:
    q = np.array(
        [[a.orientation.x, a.orientation.y, a.orientation.z, a.orientation.w] for a in msg.poses], dtype=float
    ).reshape(-1, 4)
    return quaternion_to_matrix(q)


def _layout_capture(
    msg, stamp: int, pos: np.ndarray, arm: ArmModel, use_orientations: bool, base_frame: str
) -> TagCapture | str:
    ids = np.asarray(msg.tag_ids, dtype=np.int64)
    if ids.size != len(pos) or not np.all(np.isfinite(pos)):
        return "malformed tag observations"
    if arm.tags is None:
        return (
            "tag observations without arc_positions, which need a tag layout "
            f"(arm {arm.name} has no 'tags:' section)"
        )
    frame = "base" if msg.header.frame_id == base_frame else "camera"
    rot = _rotations(msg)
    if not np.all(np.isfinite(rot)):
        if frame == "camera" or use_orientations:
            return "tag observations without orientations" + (
                " (a camera frame is aligned by the base tag's orientation)" if frame == "camera" else ""
            )
        rot = None
    weight = rotation_weight(
        np.asarray(msg.position_stddev, dtype=float),
        np.asarray(msg.orientation_stddev, dtype=float),
        ids.size,
    )
    return TagCapture(stamp, np.zeros(0), pos, rot, weight, ids, frame)


def _tag_capture(msg, stamp: int, arm: ArmModel, use_orientations: bool, base_frame: str) -> TagCapture | str:
    """A TagObservations message as a capture, or the reason it cannot be used."""
    s = np.asarray(msg.arc_positions, dtype=float)
    pos = np.array([[q.position.x, q.position.y, q.position.z] for q in msg.poses], dtype=float).reshape(
        -1, 3
    )
    if s.size == 0 and len(pos):
        return _layout_capture(msg, stamp, pos, arm, use_orientations, base_frame)
    if s.size != len(pos) or s.size == 0 or not (np.all(np.isfinite(s)) and np.all(np.isfinite(pos))):
        return "malformed tag observations"
    if not use_orientations:
        return TagCapture(stamp, s, pos, None, None)
    rot = _rotations(msg)
    weight = rotation_weight(
        np.asarray(msg.position_stddev, dtype=float), np.asarray(msg.orientation_stddev, dtype=float), s.size
    )
    if not np.all(np.isfinite(rot)):
        return "tag observations without orientations"
    return TagCapture(stamp, s, pos, rot, weight)


def _progress(total: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(
        total=total,
        file=sys.stderr,
        unit="msg",
        desc="reading bag",
        disable=not enabled or total < 2000,
        leave=False,
    )


def read_arm_recording(
    reader: BagReader,
    arm: ArmModel,
    namespace: str | None,
    *,
    atmospheric_pressure: float,
    use_orientations: bool,
    progress: bool,
    base_frame: str | None = None,
) -> ArmRecording:
    """The series of ``arm`` in ``namespace`` (None: the bag's only arm), in one pass.

    atmospheric_pressure [Pa] turns the recorded absolute pressures into gauge ones; layout
    tags whose header.frame_id is ``base_frame`` (None: the namespace's, topics.arm_base_frame)
    are in the arm base frame, others in a camera frame. Raises MissingTopicError /
    ActuatorMismatchError when the bag's pressure topics do not fit the arm, BagError on a
    topic of the wrong type or tags of mixed kinds."""
    ns, pressure_topics = _choose_namespace(reader, namespace)
    if base_frame is None:
        base_frame = arm_base_frame(ns)
    _check_actuators(reader, arm, ns, pressure_topics)
    notes: list[str] = []
    tags_topic, series_of = _recorded_topics(reader, arm, ns, pressure_topics, notes)
    samples = {kind: {a: [] for a in arm.actuator_names} for kind in (PRESSURE, SETPOINT)}
    tags: list[TagCapture] = []
    used = 0
    skipped: Counter = Counter()
    # as before the split: the pressures, the tags, the setpoints
    wanted = [t for t, (kind, _) in series_of.items() if kind == PRESSURE]
    wanted += ([tags_topic] if tags_topic in reader.topics else []) + [
        t for t in series_of if t not in wanted
    ]
    with _progress(sum(reader.topics[t].count for t in wanted), progress) as bar:
        for m, msg in reader.decoded(wanted):
            bar.update(1)
            stamp = _stamp(msg.header, m.timestamp)
            if m.topic in series_of:
                kind, a = series_of[m.topic]
                samples[kind][a].append(
                    (stamp, gauge_from_absolute(float(msg.fluid_pressure), atmospheric_pressure))
                )
                used += 1
                continue
            capture = _tag_capture(msg, stamp, arm, use_orientations, base_frame)
            if isinstance(capture, str):
                skipped[capture] += 1
                continue
            tags.append(capture)
            used += 1
    pressures, setpoints = _series(reader, samples, pressure_topics, series_of)
    if tags_topic in reader.topics and not tags:
        notes.append(f"no usable message on {tags_topic}: evaluation of the model only")
    tags.sort(key=lambda c: c.stamp)
    _check_one_kind(reader, tags_topic, tags)
    return ArmRecording(
        ns, tags_topic, pressures, setpoints, tags, used, reader.start_time or 0, skipped, notes
    )


def _recorded_topics(
    reader: BagReader, arm: ArmModel, ns: str, pressure_topics: dict[str, str], notes: list[str]
) -> tuple[str, dict[str, tuple[str, str]]]:
    """(the tags topic, {pressure or setpoint topic: (PRESSURE or SETPOINT, actuator)}) to
    read, their types checked; the setpoints only when every actuator has them. A bag
    without tags is noted in ``notes``."""
    for topic in pressure_topics.values():
        _check_type(reader, topic, FLUID_PRESSURE_TYPE)
    tags_topic = resolve_name(CAMERA_TAGS, ns)
    if tags_topic in reader.topics:
        _check_type(reader, tags_topic, TAG_OBSERVATIONS_TYPE)
    else:
        notes.append(f"no {tags_topic} in the bag: evaluation of the model only, no measured values")
    setpoint_topics = {a: resolve_name(regulator_topic(a, SETPOINT), ns) for a in arm.actuator_names}
    use_setpoints = all(
        reader.topics.get(t) and reader.topics[t].msgtype == FLUID_PRESSURE_TYPE
        for t in setpoint_topics.values()
    )
    series_of = {t: (PRESSURE, a) for a, t in pressure_topics.items()}
    series_of.update({t: (SETPOINT, a) for a, t in setpoint_topics.items()} if use_setpoints else {})
    return tags_topic, series_of


def _series(reader: BagReader, samples: dict, pressure_topics: dict[str, str], series_of: dict):
    """({actuator: measured Series}, {actuator: setpoint Series} or None) of the samples read;
    MissingTopicError when an actuator has no readable pressure."""
    pressures = {}
    for a, series in samples[PRESSURE].items():
        if not series:
            raise MissingTopicError(f"{reader.path}: no readable message on {pressure_topics[a]}")
        pressures[a] = Series.from_samples(series)
    use_setpoints = any(kind == SETPOINT for kind, _ in series_of.values())
    setpoints = None
    if use_setpoints and all(samples[SETPOINT].values()):
        setpoints = {a: Series.from_samples(series) for a, series in samples[SETPOINT].items()}
    return pressures, setpoints


def _check_one_kind(reader: BagReader, tags_topic: str, tags: list[TagCapture]) -> None:
    """BagError when the tag observations mix backbone tags and layout tags (or frames)."""
    kinds = Counter(
        "backbone tags (arc_positions)" if not c.layout else f"layout tags in the {c.frame} frame"
        for c in tags
    )
    if len(kinds) > 1:
        raise BagError(
            f"{reader.path}: {tags_topic} mixes kinds of tag observations: "
            + ", ".join(f"{n} {k}" for k, n in sorted(kinds.items()))
        )


# --------------------------------------------------------------------------- captures


def take_captures(recording: ArmRecording, arm: ArmModel, pressure_tolerance: float) -> Captures:
    """The pressures of every actuator at each tag observation (without tags: at each
    pressure sample). Captures before the first pressure of some actuator are skipped;
    pressures up to ``pressure_tolerance`` [Pa] outside the muscle's range are clipped into
    it (sensor noise), farther out the capture is skipped."""
    skipped: Counter = Counter()
    if recording.has_tags:
        stamps = np.array([c.stamp for c in recording.tags], dtype=np.int64)
    else:
        stamps = np.unique(np.concatenate([s.stamps for s in recording.pressures.values()]))
    cols, ok = zip(*(recording.pressures[a].latest(stamps) for a in arm.actuator_names))
    p_all = np.stack(cols, axis=1)
    available = np.all(np.stack(ok, axis=1), axis=1)
    if np.any(~available):
        skipped["before the first pressure of every actuator"] += int(np.count_nonzero(~available))
    lo, hi = arm.actuator_pressure_limits.T  # (n,) each: a multi-section arm's sections may differ
    in_range = available & np.all(
        (p_all >= lo - pressure_tolerance) & (p_all <= hi + pressure_tolerance), axis=1
    )
    if np.any(available & ~in_range):
        skipped[
            f"pressure outside [{lo.min() / 1e3:.0f}, {hi.max() / 1e3:.0f}] kPa"
            if np.ptp(lo) == np.ptp(hi) == 0
            else "pressure outside its muscle's range"
        ] += int(np.count_nonzero(available & ~in_range))
    keep = np.flatnonzero(in_range)
    tags = [recording.tags[k] for k in keep] if recording.has_tags else None
    return Captures(stamps[keep], np.clip(p_all[keep], lo, hi), tags, len(stamps), skipped)


# ------------------------------------------------------------------------------ steps


def _runs(values: np.ndarray, tolerance: float) -> list[np.ndarray]:
    """Runs of consecutive rows of ``values`` (N, n) equal within ``tolerance`` (for
    setpoints, which are exact step functions)."""
    if len(values) == 0:
        return []
    jumps = np.flatnonzero(np.max(np.abs(np.diff(values, axis=0)), axis=1) > tolerance) + 1
    return np.split(np.arange(len(values)), jumps)


def _settled_runs(p: np.ndarray, tolerance: float) -> list[np.ndarray]:
    """Runs of measured pressures p (N, n) [Pa] that hold a level: scanned backwards in time,
    a run holds the captures within ``tolerance`` of its last (settled) capture, so that the
    settling transient before it falls out however slowly it converges."""
    groups, current = [], []
    for k in range(len(p) - 1, -1, -1):
        if current and np.max(np.abs(p[k] - p[current[0]])) > tolerance:
            groups.append(np.array(current[::-1]))
            current = []
        current.append(k)
    if current:
        groups.append(np.array(current[::-1]))
    return groups[::-1]


def group_steps(
    recording: ArmRecording,
    captures: Captures,
    *,
    step_tolerance: float,
    min_captures: int,
    min_step_duration: float,
) -> tuple[list[PressureStep], Counter, str]:
    """The steady steps among the captures, the captures skipped in transients, and a note
    saying what the steps were found from.

    step_tolerance [Pa]: a step's captures stay this close to its setpoint (when recorded)
    or to its settled last capture; steps with fewer than ``min_captures`` captures or
    shorter than ``min_step_duration`` [s] are transients."""
    if recording.setpoints is not None:
        # NaN (before the first command) compares as a level of its own
        sp = np.stack([series.latest(captures.stamps)[0] for series in recording.setpoints.values()], axis=1)
        groups = _runs(np.nan_to_num(sp, nan=-1e12), step_tolerance)
        note = "steps from the commanded setpoints (regulators/<actuator>/setpoint)"
    else:
        groups = _settled_runs(captures.pressures, step_tolerance)
        note = "steps from the measured pressures (no setpoint topics)"
    t = ns_to_seconds(captures.stamps)

    def steady(g) -> bool:
        return len(g) >= min_captures and t[g[-1]] - t[g[0]] >= min_step_duration

    skipped: Counter = Counter()
    short = [g for g in groups if not steady(g)]
    if short:
        skipped["in transients (steps shorter than min_captures / min_step_duration)"] += int(
            sum(len(g) for g in short)
        )
    steps = []
    for g in (g for g in groups if steady(g)):
        used = g[len(g) // 2 :]  # the last half: the arm has settled
        steps.append(
            PressureStep(
                captures=g,
                used=used,
                pressures=np.median(captures.pressures[used], axis=0),
                t_start=ns_to_seconds(captures.stamps[g[0]] - recording.start_time),
                t_end=ns_to_seconds(captures.stamps[g[-1]] - recording.start_time),
            )
        )
    return steps, skipped, note


# ----------------------------------------------------------------------------- levels


def assign_levels(steps: list[PressureStep], tolerance: float) -> list[PressureStep]:
    """The steps with their pressure level, visit and visits set: steps whose median
    pressures are all within ``tolerance`` [Pa] of each other (per actuator) are visits of
    one level. In time order, a step joins the first level all of whose visits so far are
    within ``tolerance`` of it, else starts a new one."""
    members: list[list[int]] = []
    level_of: list[int] = []
    for k, step in enumerate(steps):
        for lvl, ks in enumerate(members):
            if all(np.max(np.abs(step.pressures - steps[j].pressures)) <= tolerance for j in ks):
                ks.append(k)
                level_of.append(lvl)
                break
        else:
            members.append([k])
            level_of.append(len(members) - 1)
    return [
        dataclasses.replace(step, level=lvl, visit=members[lvl].index(k) + 1, visits=len(members[lvl]))
        for k, (step, lvl) in enumerate(zip(steps, level_of))
    ]


def pool_levels(steps: list[PressureStep], captures: Captures) -> list[PressureStep]:
    """One step per level of ``steps`` (from :func:`assign_levels`), in level order: the
    captures and used captures of all its visits together, the median pressures over all
    those used, from the first visit's start to the last visit's end; visit 0 (pooled)."""
    by_level: dict[int, list[PressureStep]] = {}
    for step in steps:
        by_level.setdefault(step.level, []).append(step)
    pooled = []
    for lvl in sorted(by_level):
        visits = by_level[lvl]
        used = np.concatenate([v.used for v in visits])
        pooled.append(
            PressureStep(
                captures=np.concatenate([v.captures for v in visits]),
                used=used,
                pressures=np.median(captures.pressures[used], axis=0),
                t_start=min(v.t_start for v in visits),
                t_end=max(v.t_end for v in visits),
                level=lvl,
                visit=0,
                visits=len(visits),
            )
        )
    return pooled


def levels_note(steps: list[PressureStep], pooled: bool) -> str:
    """What the report says of the levels visited in several steps (trials), for steps with
    their levels assigned (:func:`assign_levels`; pooled: after :func:`pool_levels`):
    "12 levels visited in 36 steps (3 trials each); kept apart (--group-levels to pool
    them)", "12 levels pooled from 36 steps (3 trials each)", or "no level visited twice
    (N steps)"."""
    visits = {s.level: s.visits for s in steps}
    n_levels, n_steps = len(visits), sum(visits.values())
    if all(v == 1 for v in visits.values()):
        return f"no level visited twice ({n_steps} steps)"
    counts = Counter(visits.values())
    if len(counts) == 1:
        trials = f"{next(iter(counts))} trials each"
    else:
        trials = ", ".join(
            f"{n} level{'s' if n > 1 else ''} in {v} trial{'s' if v > 1 else ''}"
            for v, n in sorted(counts.items(), reverse=True)
        )
    if pooled:
        return f"{n_levels} levels pooled from {n_steps} steps ({trials})"
    return (
        f"{n_levels} levels visited in {n_steps} steps ({trials}); kept apart (--group-levels to pool them)"
    )
