"""`cctm-eval`: offline evaluation of a bag against the model (no ROS graph needed).

    cctm-eval BAG [--arm ARM_YAML] [--muscle MUSCLE_YAML] [-o REPORT_DIR] [--namespace NS]

Reads the measured pressures (``regulators/<actuator>/pressure``, sensor_msgs/FluidPressure,
absolute Pa -> gauge with ``--atmospheric-pressure``) and the tag observations
(``camera/tags``, cctm_msgs/TagObservations) of one arm, re-runs the model on the recorded
pressures (optionally with another arm or muscle characterization) and compares, as the
paper does:

- each tag observation is a capture, taken with the latest pressure of each actuator at its
  stamp (without tags: each pressure sample, for a model-only evaluation);
- captures are grouped into steady steps: runs of captures with the same commanded
  setpoints (``regulators/<actuator>/setpoint``, when the bag has them), else runs whose
  measured pressures stay within ``step_tolerance`` of the run's settled last capture; runs
  with fewer than ``min_captures`` captures or shorter than ``min_step_duration`` are
  transients and dropped;
- per step, the last half of its captures (the arm has settled) gives medians, as the paper
  takes over its captures: the median pressures, at which the model is evaluated, and each
  tag's median position, to which the twist is fitted (``fitting.py``, started at the model
  twist): measured length-scaled curvature and torsion;
- tip error: the model tip against the measured tip (the median tag at s = 1 when there is
  one, else the fitted backbone's tip), normalised by the arm length (the measured arc
  length).

Writes REPORT_DIR/summary.csv (one row per step, SI units), curvature.png, tip_error.png and
backbones.png (plots.py), and prints a per-step table and a summary line. Without
camera/tags the evaluation is of the model only, with a note saying so.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import re
import sys
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import ConfigError, load_muscle
from ..fitting import FitError, fit_twist_to_positions
from ..lie import quaternion_to_matrix
from ..model import ArmModel
from .io import BagError, BagReader, BagWarning, ReadReport

__all__ = [
    "Evaluation",
    "StepComparison",
    "MissingTopicError",
    "ActuatorMismatchError",
    "evaluate_bag",
    "main",
    "STANDARD_ATMOSPHERE",
]

#: [Pa] FluidPressure carries absolute pressure; the model works in gauge pressure.
STANDARD_ATMOSPHERE = 101325.0
#: [m/rad] weight of tag orientation errors against position errors when the tags give no stddevs
DEFAULT_ROTATION_WEIGHT = 0.5
PRESSURE_TYPE = "sensor_msgs/msg/FluidPressure"
TAGS_TYPE = "cctm_msgs/msg/TagObservations"
_PRESSURE_TOPIC = re.compile(r"^(?P<ns>(/[^/]+)*)/regulators/(?P<actuator>[^/]+)/pressure$")


class MissingTopicError(BagError):
    """A topic the evaluation needs is not in the bag."""


class ActuatorMismatchError(BagError):
    """The arm config's actuators are not the ones the bag has pressure topics for."""


@dataclass
class StepComparison:
    """One steady pressure step, from the medians over the captures used (its last half).

    pressures [Pa] gauge (n,); curvature/torsion [rad] length-scaled; tips [m] (3,);
    measured values are NaN when the bag has no tag observations.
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
    tag_rms_error: float  # [m] model vs measured tag positions, RMS over tags and captures
    model_tags: np.ndarray | None = None  # (K, 3) of the last capture used
    measured_tags: np.ndarray | None = None

    @property
    def normalized_tip_error(self) -> float:
        return self.tip_error / self.arm_length if self.arm_length > 0 else float("nan")


@dataclass
class Evaluation:
    """The result of :func:`evaluate_bag`: the per-step table and what was used or skipped."""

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
    files: list[Path] = field(default_factory=list)

    @property
    def messages_skipped(self) -> int:
        return self.report.messages_skipped

    @property
    def bytes_skipped(self) -> int:
        return self.report.bytes_skipped

    def _col(self, name) -> np.ndarray:
        return np.array([getattr(s, name) for s in self.steps], dtype=float)

    @property
    def pressures(self) -> np.ndarray:
        """(S, n) gauge [Pa]."""
        return np.array([s.pressures for s in self.steps]).reshape(len(self.steps), self.arm.n_actuators)

    @property
    def model_curvature(self) -> np.ndarray:
        return self._col("model_curvature")

    @property
    def measured_curvature(self) -> np.ndarray:
        return self._col("measured_curvature")

    @property
    def model_torsion(self) -> np.ndarray:
        return self._col("model_torsion")

    @property
    def measured_torsion(self) -> np.ndarray:
        return self._col("measured_torsion")

    @property
    def tip_error(self) -> np.ndarray:
        return self._col("tip_error")

    @property
    def normalized_tip_error(self) -> np.ndarray:
        return self._col("normalized_tip_error")

    SUMMARY_HEADER = f"{'arm':<16} {'steps':>5} {'mean tip err/L':>15} {'max tip err/L':>14}"

    def summary_line(self) -> str:
        """arm, steps, mean and max normalised tip error (the printed summary table's row)."""
        e = self.normalized_tip_error
        if self.has_tags and e.size and np.any(np.isfinite(e)):
            mean, worst = f"{100 * np.nanmean(e):.2f} %", f"{100 * np.nanmax(e):.2f} %"
        else:
            mean = worst = "n/a (model only)" if not self.has_tags else "n/a"
        return f"{self.arm.name:<16} {len(self.steps):>5} {mean:>15} {worst:>14}"

    def table(self) -> str:
        """Per-step table, then what was skipped, then the summary line."""
        names = self.arm.actuator_names
        head = f"{'step':>4} {'inflated':>9} " + " ".join(f"{'p_' + a + ' kPa':>10}" for a in names)
        head += f" {'kappa mod':>9} {'kappa meas':>10} {'tau mod':>8} {'tau meas':>8} {'tip err mm':>10} {'err/L %':>8}"
        lines = [f"arm {self.arm.name} ({self.arm.spec.source or 'inline'}), namespace {self.namespace or '/'}, bag {self.bag}", head]
        for s in self.steps:
            lines.append(
                f"{s.index:>4} {s.inflated:>9} "
                + " ".join(f"{p / 1e3:10.1f}" for p in s.pressures)
                + f" {s.model_curvature:9.4f} {s.measured_curvature:10.4f} {s.model_torsion:8.4f} {s.measured_torsion:8.4f}"
                + f" {1e3 * s.tip_error:10.2f} {100 * s.normalized_tip_error:8.2f}"
            )
        lines.append(
            f"messages used {self.messages_used}, skipped {self.messages_skipped}"
            + (f", {self.bytes_skipped} damaged bytes skipped" if self.bytes_skipped else "")
            + f"; captures {self.captures_total}"
            + (", skipped: " + ", ".join(f"{n} {why}" for why, n in sorted(self.captures_skipped.items())) if self.captures_skipped else "")
        )
        lines += [f"note: {n}" for n in self.notes]
        lines += ["", self.SUMMARY_HEADER, self.summary_line()]
        return "\n".join(lines)


# ------------------------------------------------------------------------------ helpers


def _stamp(header, log_time: int) -> int:
    ns = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
    return ns if ns > 0 else int(log_time)


def _arm_with_muscle(arm: ArmModel, muscle) -> ArmModel:
    if muscle is None:
        return arm
    spec = muscle if not isinstance(muscle, (str, Path)) else load_muscle(muscle)
    return ArmModel(dataclasses.replace(arm.spec, muscle=spec))


def _namespaces(topics) -> dict[str, dict[str, str]]:
    """{namespace: {actuator: pressure topic}} from the bag's topic names."""
    out: dict[str, dict[str, str]] = {}
    for t in topics:
        m = _PRESSURE_TOPIC.match(t)
        if m:
            out.setdefault(m["ns"], {})[m["actuator"]] = t
    return out


def _choose_namespace(reader: BagReader, namespace: str | None) -> tuple[str, dict[str, str]]:
    groups = _namespaces(reader.topics)
    if namespace is not None:
        ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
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
        raise BagError(f"{reader.path}: the bag holds several arms (namespaces {', '.join(k or '/' for k in sorted(groups))}): choose one with --namespace")
    return next(iter(groups.items()))


def _check_actuators(reader: BagReader, arm: ArmModel, ns: str, topics: dict[str, str]) -> None:
    arm_names, bag_names = arm.actuator_names, sorted(topics)
    if set(arm_names) == set(bag_names):
        return
    missing = [a for a in arm_names if a not in topics]
    extra = [a for a in bag_names if a not in arm_names]
    lists = f"arm {arm.name} has actuators [{', '.join(arm_names)}], the bag has pressure topics for [{', '.join(bag_names)}]"
    if missing and not extra:
        raise MissingTopicError(
            f"{reader.path}: missing topic(s) {', '.join(f'{ns}/regulators/{a}/pressure' for a in missing)}: {lists}"
        )
    raise ActuatorMismatchError(
        f"{reader.path}: the arm config does not match the bag: {lists}"
        + (f"; no pressure topic for {', '.join(missing)}" if missing else "")
        + (f"; no actuator in the arm for {', '.join(extra)}" if extra else "")
    )


def _latest(series: tuple[np.ndarray, np.ndarray], t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Latest value at or before each t: (values, available mask)."""
    stamps, values = series
    idx = np.searchsorted(stamps, t, side="right") - 1
    ok = idx >= 0
    return np.where(ok, values[np.clip(idx, 0, None)] if values.size else 0.0, np.nan), ok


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


def _median_tags(captures: list):
    """Medians over captures [(s, positions, rotations, weight)] with the same tags (the most
    common arc-position set): (s (K,), positions (K, 3), rotations (K, 3, 3), weight), the
    rotations a chordal mean (mean matrix projected onto SO(3)); None when empty."""
    sets = Counter(tuple(c[0].tolist()) for c in captures)
    if not sets:
        return None
    best = max(sets, key=sets.get)
    same = [c for c in captures if tuple(c[0].tolist()) == best]
    pos = np.median(np.array([c[1] for c in same]), axis=0)
    u, _, vt = np.linalg.svd(np.mean(np.array([c[2] for c in same]), axis=0))
    rot = u @ np.diag([1.0, 1.0, 1.0]) @ vt
    rot = np.where((np.linalg.det(rot) < 0)[:, None, None], u @ np.diag([1.0, 1.0, -1.0]) @ vt, rot)
    return np.array(best), pos, rot, float(np.median([c[3] for c in same]))


def _inflated(arm: ArmModel, p: np.ndarray, tolerance: float) -> str:
    lo = arm.pressure_limits[0]
    names = [a for a, x in zip(arm.actuator_names, p) if x > lo + tolerance]
    return "+".join(names) if names else "none"


def _progress(total: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, file=sys.stderr, unit="msg", desc="reading bag", disable=not enabled or total < 2000, leave=False)


# ----------------------------------------------------------------------------- evaluate


def evaluate_bag(
    bag: str | Path,
    arm_config: str | Path | ArmModel | None = None,
    muscle: str | Path | None = None,
    report_dir: str | Path | None = None,
    *,
    namespace: str | None = None,
    atmospheric_pressure: float = STANDARD_ATMOSPHERE,
    step_tolerance: float = 3000.0,
    min_captures: int = 3,
    min_step_duration: float = 0.25,
    pressure_tolerance: float = 5000.0,
    use_orientations: bool = False,
    plots: bool = True,
    progress: bool = True,
) -> Evaluation:
    """Evaluate ``bag`` against the model of ``arm_config`` (YAML path or ArmModel; None =
    the arm named in the bag's metadata, ``cctm.arm_config``), its muscle replaced by the
    ``muscle`` YAML when given. Writes the report into ``report_dir`` when given.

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
    Raises BagError (MissingTopicError, ActuatorMismatchError, BagReadError) or ConfigError.
    """
    bag = Path(bag)
    if min_captures < 1:
        raise ValueError(f"min_captures must be >= 1, got {min_captures}")
    with BagReader(bag) as reader:
        if arm_config is None:
            named = reader.custom_data.get("cctm.arm_config")
            if not named:
                raise BagError(f"{bag}: no arm config given (--arm) and the bag does not name one (metadata custom_data cctm.arm_config)")
            # as recorded: absolute, or relative to the working directory, the bag or its folder
            home = bag if bag.is_dir() else bag.parent
            candidates = [Path(named), home / named, home.parent / named]
            arm_config = next((c for c in candidates if c.is_file()), None)
            if arm_config is None:
                raise BagError(f"{bag}: the arm config the bag names ({named}) is not found; pass --arm")
        arm = arm_config if isinstance(arm_config, ArmModel) else ArmModel.from_yaml(arm_config)
        arm = _arm_with_muscle(arm, muscle)
        ns, pressure_topics = _choose_namespace(reader, namespace)
        _check_actuators(reader, arm, ns, pressure_topics)
        notes: list[str] = []
        for topic in pressure_topics.values():
            if reader.topics[topic].msgtype != PRESSURE_TYPE:
                raise BagError(f"{bag}: topic {topic} has type {reader.topics[topic].msgtype}, expected {PRESSURE_TYPE}")
        tags_topic = f"{ns}/camera/tags"
        has_tags = tags_topic in reader.topics
        if has_tags and reader.topics[tags_topic].msgtype != TAGS_TYPE:
            raise BagError(f"{bag}: topic {tags_topic} has type {reader.topics[tags_topic].msgtype}, expected {TAGS_TYPE}")
        if not has_tags:
            notes.append(f"no {tags_topic} in the bag: evaluation of the model only, no measured values")

        # --- one pass over the bag --------------------------------------------------
        setpoint_topics = {a: f"{ns}/regulators/{a}/setpoint" for a in arm.actuator_names}
        use_setpoints = all(reader.topics.get(t) and reader.topics[t].msgtype == PRESSURE_TYPE for t in setpoint_topics.values())
        wanted = list(pressure_topics.values()) + ([tags_topic] if has_tags else []) + (list(setpoint_topics.values()) if use_setpoints else [])
        total = sum(reader.topics[t].count for t in wanted)
        actuator_of = {t: ("pressure", a) for a, t in pressure_topics.items()}
        actuator_of.update({t: ("setpoint", a) for a, t in setpoint_topics.items()} if use_setpoints else {})
        raw = {kind: {a: [] for a in arm.actuator_names} for kind in ("pressure", "setpoint")}
        tags: list[tuple[int, np.ndarray, np.ndarray]] = []
        used = 0
        skipped = Counter()
        with _progress(total, progress) as bar:
            for m, msg in reader.decoded(wanted):
                bar.update(1)
                if m.topic in actuator_of:
                    kind, a = actuator_of[m.topic]
                    raw[kind][a].append((_stamp(msg.header, m.timestamp), float(msg.fluid_pressure) - atmospheric_pressure))
                    used += 1
                else:
                    s = np.asarray(msg.arc_positions, dtype=float)
                    pos = np.array([[q.position.x, q.position.y, q.position.z] for q in msg.poses], dtype=float).reshape(-1, 3)
                    if s.size != len(pos) or s.size == 0 or not (np.all(np.isfinite(s)) and np.all(np.isfinite(pos))):
                        skipped["malformed tag observations"] += 1
                        continue
                    rot = weight = None
                    if use_orientations:
                        q = np.array([[a.orientation.x, a.orientation.y, a.orientation.z, a.orientation.w] for a in msg.poses], dtype=float).reshape(-1, 4)
                        rot = quaternion_to_matrix(q)
                        sp, so = np.asarray(msg.position_stddev, dtype=float), np.asarray(msg.orientation_stddev, dtype=float)
                        ok = sp.size == so.size == s.size and np.all(sp > 0) and np.all(so > 0)
                        weight = float(np.median(sp / so)) if ok else DEFAULT_ROTATION_WEIGHT
                        if not np.all(np.isfinite(rot)):
                            skipped["tag observations without orientations"] += 1
                            continue
                    tags.append((_stamp(msg.header, m.timestamp), s, pos, rot, weight))
                    used += 1
        report = reader.report
        start_time = reader.start_time or 0

    def as_series(samples):
        arr = np.array(sorted(samples))
        return arr[:, 0].astype(np.int64), arr[:, 1]

    series = {}
    for a, samples in raw["pressure"].items():
        if not samples:
            raise MissingTopicError(f"{bag}: no readable message on {pressure_topics[a]}")
        series[a] = as_series(samples)
    use_setpoints = use_setpoints and all(raw["setpoint"].values())
    if has_tags and not tags:
        notes.append(f"no usable message on {tags_topic}: evaluation of the model only")
        has_tags = False

    # --- captures: the pressures at each tag observation (or at each pressure sample) ------
    if has_tags:
        tags.sort(key=lambda x: x[0])
        stamps = np.array([t[0] for t in tags], dtype=np.int64)
    else:
        stamps = np.unique(np.concatenate([s for s, _ in series.values()]))
    cols, ok = zip(*(_latest(series[a], stamps) for a in arm.actuator_names))
    p_all = np.stack(cols, axis=1)
    available = np.all(np.stack(ok, axis=1), axis=1)
    if np.any(~available):
        skipped["before the first pressure of every actuator"] += int(np.count_nonzero(~available))
    lo, hi = arm.pressure_limits
    in_range = available & np.all((p_all >= lo - pressure_tolerance) & (p_all <= hi + pressure_tolerance), axis=1)
    if np.any(available & ~in_range):
        skipped[f"pressure outside [{lo / 1e3:.0f}, {hi / 1e3:.0f}] kPa"] += int(np.count_nonzero(available & ~in_range))
    keep = np.flatnonzero(in_range)
    captures_total = len(stamps)
    p_cap = np.clip(p_all[keep], lo, hi)
    t_cap = stamps[keep] * 1e-9

    # --- steps: from the commanded setpoints when recorded, else the measured pressures ----
    if use_setpoints:
        # NaN (before the first command) compares as a level of its own
        sp = np.stack([_latest(as_series(raw["setpoint"][a]), stamps[keep])[0] for a in arm.actuator_names], axis=1)
        groups = _runs(np.nan_to_num(sp, nan=-1e12), step_tolerance)
        notes.append("steps from the commanded setpoints (regulators/<actuator>/setpoint)")
    else:
        groups = _settled_runs(p_cap, step_tolerance)
        notes.append("steps from the measured pressures (no setpoint topics)")
    if has_tags:
        notes.append("twist fitted to the median tag " + ("positions and orientations" if use_orientations else "positions (as the paper)"))

    def steady(g) -> bool:
        return len(g) >= min_captures and t_cap[g[-1]] - t_cap[g[0]] >= min_step_duration

    short = [g for g in groups if not steady(g)]
    if short:
        skipped["in transients (steps shorter than min_captures / min_step_duration)"] += int(sum(len(g) for g in short))
    steps: list[StepComparison] = []
    for g in (g for g in groups if steady(g)):
        use = g[len(g) // 2 :]  # the last half: the arm has settled
        p_step = np.median(p_cap[use], axis=0)
        xi_m = arm.equilibrium_twist(p_step)
        shape_m = arm.shape(xi_m)
        model_tip = arm.tip_pose(xi_m)[:3, 3]
        xi_f = np.full(6, np.nan)
        meas_tip = np.full(3, np.nan)
        tip_err = meas_curv = meas_tors = rms = float("nan")
        length = float(shape_m.arc_length)
        model_tags = measured_tags = None
        median = None
        if has_tags:
            captures = [tags[keep[k]][1:] for k in use]
            if not use_orientations:
                captures = [(c[0], c[1], np.broadcast_to(np.eye(3), (len(c[0]), 3, 3)), 0.0) for c in captures]
            median = _median_tags(captures)
        if median is not None:
            # Medians over the captures (as the paper does): of each tag's position, then one
            # fit of the twist to them, started at the model twist.
            s, measured_tags, rotations, weight = median
            try:
                if use_orientations:
                    xi_f = fit_twist_to_positions(s, measured_tags, xi_m, rotations=rotations, rotation_weight=weight)
                else:
                    xi_f = fit_twist_to_positions(s, measured_tags, xi_m)
            except FitError as exc:
                skipped["in steps whose twist fit failed"] += len(use)
                notes.append(f"step at {', '.join(f'{x / 1e3:.0f}' for x in p_step)} kPa: {exc}")
                continue
            shape_f = arm.shape(xi_f)
            meas_curv, meas_tors, length = shape_f.curvature, shape_f.torsion, shape_f.arc_length
            at_tip = np.flatnonzero(np.abs(s - 1.0) < 1e-9)
            meas_tip = measured_tags[at_tip[0]] if at_tip.size else arm.tip_pose(xi_f)[:3, 3]
            tip_err = float(np.linalg.norm(model_tip - meas_tip))
            model_tags = arm.backbone_poses(xi_m, s=s)[:, :3, 3]
            rms = float(np.sqrt(np.mean(np.sum((model_tags - measured_tags) ** 2, axis=1))))
        steps.append(
            StepComparison(
                index=len(steps),
                inflated=_inflated(arm, p_step, step_tolerance),
                pressures=p_step,
                captures=len(g),
                used=len(use),
                t_start=(stamps[keep[g[0]]] - start_time) * 1e-9,
                t_end=(stamps[keep[g[-1]]] - start_time) * 1e-9,
                model_twist=xi_m,
                model_curvature=float(shape_m.curvature),
                model_torsion=float(shape_m.torsion),
                model_tip=model_tip,
                measured_twist=xi_f,
                measured_curvature=float(meas_curv),
                measured_torsion=float(meas_tors),
                measured_tip=meas_tip,
                tip_error=tip_err,
                arm_length=float(length),
                tag_rms_error=rms,
                model_tags=model_tags,
                measured_tags=measured_tags,
            )
        )
    if not steps:
        notes.append("no steady pressure step found (every capture was skipped or in a transient)")
    if report.messages_skipped or report.bytes_skipped:
        notes.append(f"bag damage: {report.summary()}")
    ev = Evaluation(bag, arm, ns, steps, has_tags, used, report, captures_total, skipped, notes)
    if report_dir is not None:
        write_report(ev, report_dir, plots=plots)
    return ev


# ------------------------------------------------------------------------------- report


def write_csv(ev: Evaluation, path: str | Path) -> Path:
    """summary.csv: one row per step, SI units (Pa, rad, m, s)."""
    path = Path(path)
    names = ev.arm.actuator_names
    header = (
        ["arm", "step", "inflated", "captures", "used", "t_start_s", "t_end_s"]
        + [f"p_{a}_pa" for a in names]
        + ["model_curvature_rad", "model_torsion_rad", "model_tip_x_m", "model_tip_y_m", "model_tip_z_m"]
        + ["measured_curvature_rad", "measured_torsion_rad", "measured_tip_x_m", "measured_tip_y_m", "measured_tip_z_m"]
        + ["tip_error_m", "arm_length_m", "normalized_tip_error", "tag_rms_error_m"]
    )
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for s in ev.steps:
            w.writerow(
                [ev.arm.name, s.index, s.inflated, s.captures, s.used, f"{s.t_start:.6f}", f"{s.t_end:.6f}"]
                + [repr(float(p)) for p in s.pressures]
                + [repr(float(x)) for x in (s.model_curvature, s.model_torsion, *s.model_tip)]
                + [repr(float(x)) for x in (s.measured_curvature, s.measured_torsion, *s.measured_tip)]
                + [repr(float(x)) for x in (s.tip_error, s.arm_length, s.normalized_tip_error, s.tag_rms_error)]
            )
    return path


def write_report(ev: Evaluation, report_dir: str | Path, plots: bool = True) -> list[Path]:
    """summary.csv and (with ``plots``) curvature.png, tip_error.png, backbones.png."""
    out = Path(report_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = [write_csv(ev, out / "summary.csv")]
    (out / "summary.txt").write_text(ev.table() + "\n")
    files.append(out / "summary.txt")
    if plots:
        from .plots import plot_backbones, plot_curvature, plot_tip_error

        files += [plot_curvature(ev, out / "curvature.png"), plot_tip_error(ev, out / "tip_error.png"), plot_backbones(ev, out / "backbones.png")]
    ev.files = files
    return files


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="cctm-eval", description="Evaluate a bag against the model (offline, no ROS graph).")
    ap.add_argument("bag", help="rosbag2 bag directory (or .mcap file)")
    ap.add_argument("--arm", metavar="ARM_YAML", help="arm config (default: the one named in the bag's metadata)")
    ap.add_argument("--muscle", metavar="MUSCLE_YAML", help="replace the arm's muscle characterization")
    ap.add_argument("-o", "--output", metavar="REPORT_DIR", help="report folder (default: BAG_report beside the bag)")
    ap.add_argument("--namespace", metavar="NS", help="the arm's namespace in the bag (default: the only one)")
    ap.add_argument("--atmospheric-pressure", type=float, default=STANDARD_ATMOSPHERE, metavar="PA", help="absolute -> gauge (default 101325 Pa)")
    ap.add_argument("--step-tolerance", type=float, default=3000.0, metavar="PA", help="pressure change that starts a new step (default 3000 Pa)")
    ap.add_argument("--min-captures", type=int, default=3, metavar="N", help="steps with fewer captures are transients (default 3)")
    ap.add_argument("--min-step-duration", type=float, default=0.25, metavar="S", help="shorter steps are transients (default 0.25 s)")
    ap.add_argument("--orientations", action="store_true", help="fit the twist to the tag orientations too (default: positions only, as the paper)")
    ap.add_argument("--no-plots", action="store_true", help="CSV and table only")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    bag = Path(args.bag)
    out = Path(args.output) if args.output else bag.with_name(bag.name.removesuffix(".mcap") + "_report")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", BagWarning)
        try:
            ev = evaluate_bag(
                bag,
                args.arm,
                args.muscle,
                out,
                namespace=args.namespace,
                atmospheric_pressure=args.atmospheric_pressure,
                step_tolerance=args.step_tolerance,
                min_captures=args.min_captures,
                min_step_duration=args.min_step_duration,
                use_orientations=args.orientations,
                plots=not args.no_plots,
                progress=not args.no_progress,
            )
        except (BagError, ConfigError, ValueError) as exc:
            print(f"cctm-eval: error: {exc}", file=sys.stderr)
            return 2
    for w in caught:
        if issubclass(w.category, BagWarning):
            print(f"cctm-eval: warning: {w.message}", file=sys.stderr)
    print(ev.table())
    print(f"\nreport: {out} ({', '.join(f.name for f in ev.files)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
