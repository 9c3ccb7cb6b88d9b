"""Synthetic sweep bags without ROS: what the simulator would record, computed directly.

A one-muscle-at-a-time sweep (``cctm_model.arm.sweep.one_at_a_time``) held step by step: each
actuator's measured pressure (sensor_msgs/FluidPressure, absolute Pa) at ``pressure_rate``
and tag observations (cctm_msgs/TagObservations) at ``tag_rate``, the tags placed on the
backbone of a ``truth`` arm (default: the model itself) at the recorded pressures, with
optional Gaussian position noise. For tests, and to try ``cctm-eval`` and ``cctm-calibrate``
without a simulator. With ``truth_gravity`` (3,) [m/s^2] in the arm base frame the truth's
backbone is its loaded equilibrium (:mod:`cctm_model.statics.loaded`, on the truth arm's mass, tip
mass and axial stiffness) instead of the unloaded helix.

With ``layout_tags`` the observations are a real rig's instead: the tags of the arm's
layout (``tags:``), at their mounts on the truth arm's muscles, seen by a camera at a fixed
extrinsic (poses in the camera frame, frame_id "camera"), identified by id with empty
arc_positions; each tag is missed in a capture with probability ``dropout``, and a sighting
is an outlier (moved ``outlier_distance`` in a random direction) with probability
``outlier_rate``.

A real rig is harder than that, and the options can make it so (all off by default; each
draws from its own random stream, seeded by ``seed``, so that turning one on changes nothing
the others produce): the truth's rig geometry mis-mounted (the base tag's mount
``base_mount_error``, every tag's ``tag_mount_error`` / ``tag_offset_error``, the actuators'
angles ``actuator_angle_error``: :func:`cctm_model.config.spec_with_geometry`), the sweep
repeated in ``trials`` up and down with ``hysteresis`` on the muscles' free lengths (a play
operator, :class:`cctm_model.kinematics.PlayOperator`), tags hidden for whole steps
(``occlusion``) and bursts of outliers of one tag at one wrong place (``outlier_bursts``).
The :class:`SyntheticBag` returned tells the truth: the arm that placed the tags, the
extrinsic, the trials, the occlusions and the bursts.

    python -m cctm_model.bag.synthetic config/arms/helical_50mm.yaml -o out/synthetic_helical
    python -m cctm_model.bag.synthetic config/arms/helical_50mm.yaml -o out/rig --layout-tags \
        --truth-bending 1.4e-4 --truth-length-scale 1.03 --noise 0.01 --dropout 0.2 --outlier-rate 0.03
    python -m cctm_model.bag.synthetic config/arms/helical_50mm.yaml -o out/hard_rig --layout-tags \
        --noise 0.003 --base-mount-error 0.25 0 0 0.003 -0.002 0.002 --tag-mount-error 0.035 \
        --tag-offset-error 0.001 --actuator-angle-error 0.035 --trials 2 --hysteresis 0.004 \
        --occlusion 0.03 --outlier-bursts 0.05

(Over 400 lines: the sweep's options, the truth's shapes and the rig-style tags of one
synthetic recording.)
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..arm.single_section import ArmModel
from ..arm.sweep import one_at_a_time
from ..config import ConfigError, muscle_with_parameters, spec_with_geometry
from ..kinematics.hysteresis import PlayOperator
from ..lie.se3 import matrix_to_quaternion, se3_exp, se3_inverse, so3_exp
from ..statics.loaded import interpolate_poses
from ..topics import (
    CAMERA_FRAME,
    CAMERA_TAGS,
    FLUID_PRESSURE_TYPE,
    PRESSURE,
    SETPOINT,
    STANDARD_ATMOSPHERE,
    TAG_OBSERVATIONS_TYPE,
    absolute_from_gauge,
    arm_base_frame,
    camera_frame,
    ns_to_sec_nanosec,
    ns_to_seconds,
    regulator_topic,
    resolve_name,
    seconds_to_ns,
)
from .options import options_from_args, resolve_options
from .typestore import make_typestore
from .writer import BagWriter

__all__ = ["SyntheticBag", "SweepBagOptions", "write_sweep_bag", "DEFAULT_ARC_POSITIONS", "DEFAULT_EXTRINSIC"]
__all__ += ["CAMERA_FRAME", "OutlierBurst"]

DEFAULT_ARC_POSITIONS = (0.25, 0.5, 0.75, 1.0)
# CAMERA_FRAME (topics, re-exported): the synthetic camera's frame in the root namespace.
#: (4, 4) camera -> arm base (the camera's pose in the base frame) of the synthetic rig:
#: about 0.9 m beside the arm, looking at it, tilted on every axis so that a frame mix-up
#: cannot pass unnoticed.
DEFAULT_EXTRINSIC = se3_exp(np.array([0.2, 0.05, -0.9, 0.1, -0.2, 0.3]))
DEFAULT_EXTRINSIC.setflags(write=False)


@dataclass(frozen=True)
class OutlierBurst:
    """One burst of outliers (SweepBagOptions.outlier_bursts): tag ``tag_id`` reported at
    its true pose (plus the noise) moved by ``displacement`` (3,) [m] (camera frame, length
    outlier_distance) in each of the captures at ``stamps`` [ns] in which it is seen, all in
    step ``step``."""

    step: int
    tag_id: int
    stamps: tuple[int, ...]
    displacement: np.ndarray


@dataclass
class SyntheticBag:
    """What :func:`write_sweep_bag` wrote, and the truth behind it.

    levels: (S, n) commanded gauge pressures [Pa] of the steps, in the order visited (every
        trial's); trial_of_step: (S,) the trial (0, 1, ...) of each step.
    truth_arm: the ArmModel that placed the tags (the truth, its rig geometry errors applied);
    extrinsic: (4, 4) the true camera -> base, p_base = T p_cam (the identity for poses in
        the base frame).
    occluded: (S, K) bool, tag K (layout order) hidden for the whole step S; None without
        layout tags. bursts: the outlier bursts (OutlierBurst), in time order.
    """

    path: Path
    levels: np.ndarray  # (S, n) commanded gauge pressures of the steps [Pa]
    counts: dict  # topic -> messages written
    start_time: int  # [ns]
    truth_arm: Any = None
    extrinsic: np.ndarray | None = None
    trial_of_step: np.ndarray | None = None
    occluded: np.ndarray | None = None
    bursts: tuple = ()

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())


@dataclass(frozen=True)
class SweepBagOptions:
    """What :func:`write_sweep_bag` writes (see the module doc).

    steps: steps per actuator of the default sweep; levels: (S, n) gauge pressures [Pa] of
        the steps (default: one_at_a_time(arm, steps)).
    hold [s] per step; ramp [s]: the pressure moves linearly from the previous level during
        the first ``ramp`` seconds of a step (a transient, as a regulator would);
        time_constant [s]: or it approaches the new level as a first-order lag.
    setpoints: also write the commanded levels on regulators/<a>/setpoint at each step.
    pressure_rate, tag_rate [Hz]: of the pressure samples and the tag observations.
    arc_positions: the backbone tags' arc positions s in [0, 1] (not with layout_tags).
    position_noise [m]: 1 sigma per axis of every tag position.
    layout_tags: rig-style tags of the arm's layout (module doc; the only tags of a
        multi-section arm, placed by truth.tag_poses at its section twists); then also:
        frame_id: of the poses (default "<ns>/camera"; "<ns>/arm_base": poses in the base
        frame; the bare names in the root namespace, topics.camera_frame / arm_base_frame);
        extrinsic: (4, 4) camera -> base, p_base = T p_cam (default DEFAULT_EXTRINSIC, the
        identity for poses in the base frame); orientation_noise [rad]: 1 sigma per axis of
        a random rotation of each tag; dropout, outlier_rate: probabilities per tag and
        capture; outlier_distance [m].
    namespace: of the arm's topics; actuator_names: names used in the topic names (default:
        the arm's); include_tags: write camera/tags at all; omit_pressure_of: actuators whose
        pressure topic is left out (bad-input tests).
    truth_gravity: (3,) [m/s^2] in the arm base frame: the truth's loaded shape (module doc);
        None: unloaded.
    start_time [ns] of the first message; atmospheric_pressure [Pa]: gauge -> the recorded
    absolute pressures; custom_data: the bag's metadata custom_data; seed: of the noise.

    A rig's errors (all off by default; module doc), the geometry ones for single-section
    arms only:
    base_mount_error: None or (6,) [rx ry rz rad, x y z m]: the truth's base tag mount moved
        by C = (R(r), t), g_base -> C g_base (spec_with_geometry's base_mount; layout_tags).
    tag_mount_error [rad], tag_offset_error [m]: 1 sigma per axis of a random error of every
        tag's mount but the base tag's (its own is base_mount_error), rotation and
        translation (spec_with_geometry's tag_mount_errors; layout_tags).
    actuator_angle_error [rad]: 1 sigma of a random error of each actuator's angle about the
        arm axis (spec_with_geometry's actuator_angles).
    trials: the levels are visited this many times, every other trial in reverse order (up
        and down sweeps); hysteresis [m]: width of a play operator on each muscle's free
        length (a rising pressure stops hysteresis/2 longer than l(p), a falling one
        hysteresis/2 shorter), so one level reached in different trials gives another shape.
    occlusion: probability per step and tag that the tag is hidden for the whole step (on
        top of dropout; layout_tags).
    outlier_bursts: probability per step of a burst: one random tag an outlier in
        ``burst_length`` consecutive captures, moved by the same random vector of length
        outlier_distance in all of them (a detector locked onto a reflection; layout_tags).
    """

    steps: int = 4
    levels: Any = None
    hold: float = 1.0
    ramp: float = 0.0
    time_constant: float = 0.0
    setpoints: bool = False
    pressure_rate: float = 20.0
    tag_rate: float = 10.0
    arc_positions: Any = DEFAULT_ARC_POSITIONS
    position_noise: float = 0.0
    layout_tags: bool = False
    extrinsic: Any = None
    frame_id: str | None = None
    orientation_noise: float = 0.0
    dropout: float = 0.0
    outlier_rate: float = 0.0
    outlier_distance: float = 0.15
    namespace: str = "/"
    actuator_names: Any = None
    include_tags: bool = True
    omit_pressure_of: Any = ()
    truth_gravity: Any = None
    start_time: int = seconds_to_ns(1_700_000_000)
    atmospheric_pressure: float = STANDARD_ATMOSPHERE
    custom_data: dict | None = None
    seed: int = 0
    base_mount_error: Any = None
    tag_mount_error: float = 0.0
    tag_offset_error: float = 0.0
    actuator_angle_error: float = 0.0
    trials: int = 1
    hysteresis: float = 0.0
    occlusion: float = 0.0
    outlier_bursts: float = 0.0
    burst_length: int = 5

    def __post_init__(self):
        rig = self.dropout or self.outlier_rate or self.orientation_noise or self.extrinsic is not None
        if not self.layout_tags and rig:
            raise ValueError(
                "dropout, outlier_rate, orientation_noise and extrinsic apply to layout_tags only"
            )
        for name, x in (
            ("dropout", self.dropout),
            ("outlier_rate", self.outlier_rate),
            ("occlusion", self.occlusion),
            ("outlier_bursts", self.outlier_bursts),
        ):
            if not 0.0 <= x < 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1), got {x}")
        for name, unit in (
            ("tag_mount_error", "rad"),
            ("tag_offset_error", "m"),
            ("actuator_angle_error", "rad"),
            ("hysteresis", "m"),
        ):
            x = getattr(self, name)
            if not (isinstance(x, (int, float)) and np.isfinite(x) and x >= 0):
                raise ValueError(f"{name} must be a finite value >= 0 {unit}, got {x!r}")
        for name in ("trials", "burst_length"):
            x = getattr(self, name)
            if isinstance(x, bool) or not isinstance(x, (int, np.integer)) or x < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {x!r}")
        if self.base_mount_error is not None:
            v = np.asarray(self.base_mount_error, dtype=float).reshape(-1)
            if v.shape != (6,) or not np.all(np.isfinite(v)):
                raise ValueError(
                    "base_mount_error must be None or 6 finite numbers (rx ry rz [rad], x y z [m]), "
                    f"got {np.asarray(self.base_mount_error).tolist()}"
                )
        layout_only = {
            "base_mount_error": self.base_mount_error is not None,
            "tag_mount_error": self.tag_mount_error > 0,
            "tag_offset_error": self.tag_offset_error > 0,
            "occlusion": self.occlusion > 0,
            "outlier_bursts": self.outlier_bursts > 0,
        }
        given = [name for name, on in layout_only.items() if on]
        if given and not self.layout_tags:
            raise ValueError(f"{', '.join(given)} apply to layout_tags only (the tags of a rig)")

    @property
    def geometry_errors(self) -> bool:
        """Whether the truth's rig geometry is off (base_mount_error, tag or actuator errors)."""
        return (
            self.base_mount_error is not None
            or self.tag_mount_error > 0
            or self.tag_offset_error > 0
            or self.actuator_angle_error > 0
        )


def write_sweep_bag(
    path: str | Path,
    arm: ArmModel,
    truth: ArmModel | None = None,
    options: SweepBagOptions | None = None,
    *,
    typestore=None,
    **legacy,
) -> SyntheticBag:
    """Write a sweep bag of ``arm``'s actuators at ``path``, its tags placed by ``truth``
    (default: ``arm``); see the module doc. ``options``: :class:`SweepBagOptions` (the old
    keyword arguments still work, deprecated); ``typestore``: the rosbags typestore to
    serialize with (default: make_typestore())."""
    o = resolve_options(SweepBagOptions, options, legacy, "write_sweep_bag")
    truth = truth or arm
    _check_truth(truth, o)
    return _Sweep(arm, truth, o, typestore or make_typestore()).write(Path(path))


def _check_truth(truth: ArmModel, o: SweepBagOptions) -> None:
    """ValueError unless ``truth`` can place the tags ``o`` asks for."""
    if truth.n_sections > 1 and not o.layout_tags:
        raise ValueError(
            f"{truth.name} has {truth.n_sections} sections: its synthetic tags are those of its layout "
            "(layout_tags=True)"
        )
    if truth.n_sections > 1 and o.truth_gravity is not None:
        raise ValueError(
            f"{truth.name} has {truth.n_sections} sections: the loaded truth (truth_gravity) covers "
            "single-section arms only"
        )
    if o.layout_tags and truth.tags is None:
        raise ValueError(f"layout_tags needs an arm with a tag layout ('tags:'); {truth.name} has none")
    if truth.n_sections > 1 and o.geometry_errors:
        raise ValueError(
            f"{truth.name} has {truth.n_sections} sections: the rig geometry errors (base_mount_error, "
            "tag_mount_error, tag_offset_error, actuator_angle_error) cover single-section arms only"
        )
    if o.base_mount_error is not None and truth.tags.base is None:
        raise ValueError(f"base_mount_error needs a base tag; the layout of {truth.name} has none")


def _truth_with_errors(truth: ArmModel, o: SweepBagOptions, rng: np.random.Generator) -> ArmModel:
    """``truth`` with the rig geometry errors of ``o`` (random ones from ``rng``: the actuator
    angles, then every tag's mount error in layout order; each drawn whatever the sigmas, so
    one sigma changes no other error), or ``truth`` itself without any."""
    if not o.geometry_errors:
        return truth
    angles = rng.normal(size=truth.n_actuators) * o.actuator_angle_error
    errors = None
    if truth.tags is not None:
        sigma = np.array([o.tag_offset_error] * 3 + [o.tag_mount_error] * 3)
        e = rng.normal(size=(len(truth.tags.ids), 6)) * sigma  # twists [v m, w rad]
        if o.tag_mount_error > 0 or o.tag_offset_error > 0:
            # the base tag's own mount error is base_mount_error (drawn for it all the same)
            errors = {i: e[j] for j, i in enumerate(truth.tags.ids) if i != truth.tags.base}
    spec = spec_with_geometry(
        truth.spec,
        actuator_angles=angles if o.actuator_angle_error > 0 else None,
        tag_mount_errors=errors,
        base_mount=o.base_mount_error,
    )
    return ArmModel(spec)


# event kinds of a sweep, in the order of their timestamps
_PRESSURE_SAMPLE, _TAG_OBSERVATION, _SETPOINT_STEP = 0, 1, 2


class _Sweep:
    """One synthetic sweep being written: its frames, message types, noise and the truth."""

    def __init__(self, arm: ArmModel, truth: ArmModel, o: SweepBagOptions, ts):
        self.o, self.ts = o, ts
        # The rig's errors draw from streams of their own: with them off, the noise is the
        # same draw by draw as it always was.
        self.truth = _truth_with_errors(truth, o, np.random.default_rng([o.seed, 1]))
        truth = self.truth
        self.base_frame = arm_base_frame(o.namespace)
        self.frame = o.frame_id or (camera_frame(o.namespace) if o.layout_tags else self.base_frame)
        extrinsic = o.extrinsic
        if extrinsic is None:
            extrinsic = np.eye(4) if self.frame == self.base_frame else DEFAULT_EXTRINSIC
        self.extrinsic = np.array(extrinsic, dtype=float)
        self.to_camera = se3_inverse(self.extrinsic)
        self.T = ts.types
        self.names = list(o.actuator_names or arm.actuator_names)
        levels = one_at_a_time(arm, o.steps)[1] if o.levels is None else np.asarray(o.levels, dtype=float)
        # Trials up and down: every other one in reverse order.
        self.levels = np.concatenate([levels if t % 2 == 0 else levels[::-1] for t in range(o.trials)])
        self.trial_of_step = np.repeat(np.arange(o.trials), len(levels))
        self.s = np.asarray(o.arc_positions, dtype=float)
        self.rng = np.random.default_rng(o.seed)
        self.gravity = None if o.truth_gravity is None else np.asarray(o.truth_gravity, dtype=float)
        self.loaded_nodes: dict = {}  # pressures -> the truth's loaded nodes (steady steps repeat them)
        self.play = PlayOperator(o.hysteresis, truth.n_actuators) if o.hysteresis > 0 else None
        self.lengths = None  # the muscles' free lengths after the play (hysteresis only) [m]
        self.occluded = None
        self.bursts: dict = {}  # capture index -> (layout index of the tag, displacement (3,) [m])
        self.burst_list: list[OutlierBurst] = []
        if o.layout_tags:
            self.layout_index = {i: j for j, i in enumerate(truth.tags.ids)}
            self.layout_s = np.array([m.s for m in truth.tags.markers])
            K = len(truth.tags.ids)
            self.occluded = np.zeros((len(self.levels), K), dtype=bool)
            if o.occlusion > 0:
                self.occluded = np.random.default_rng([o.seed, 2]).random(self.occluded.shape) < o.occlusion

    def step_of(self, offset: int) -> int:
        """The step (index into levels) at ``offset`` [ns] from the start."""
        return min(int(ns_to_seconds(offset) // self.o.hold), len(self.levels) - 1)

    def plan_bursts(self, captures: list[int]) -> None:
        """Draw the outlier bursts over the captures at offsets ``captures`` [ns]: per step,
        with probability outlier_bursts, one tag in burst_length consecutive captures of the
        step (all of them in a shorter step), moved by one random vector."""
        o = self.o
        if not (o.layout_tags and o.outlier_bursts > 0):
            return
        rng = np.random.default_rng([o.seed, 3])
        by_step: dict[int, list[int]] = {}
        for j, offset in enumerate(captures):
            by_step.setdefault(self.step_of(offset), []).append(j)
        K = len(self.truth.tags.ids)
        for step in range(len(self.levels)):
            if rng.random() >= o.outlier_bursts:
                continue
            tag = int(rng.integers(K))
            u = rng.normal(size=3)
            displacement = o.outlier_distance * u / np.linalg.norm(u)
            in_step = by_step.get(step, [])
            first = int(rng.integers(max(len(in_step) - o.burst_length, 0) + 1))
            run = in_step[first : first + o.burst_length]
            for j in run:
                self.bursts[j] = (tag, displacement)
            stamps = tuple(o.start_time + captures[j] for j in run)
            self.burst_list.append(OutlierBurst(step, int(self.truth.tags.ids[tag]), stamps, displacement))

    def update_lengths(self, p: np.ndarray) -> None:
        """The muscles' free lengths after the play at the next pressure sample p (n,) [Pa]
        (clipped into the actuators' ranges); nothing without hysteresis."""
        if self.play is None:
            return
        limits = self.truth.actuator_pressure_limits
        self.lengths = self.play(self.truth.free_lengths(np.clip(p, limits[:, 0], limits[:, 1])))

    def truth_poses(self, p: np.ndarray, at) -> np.ndarray:
        """Backbone poses (k, 4, 4) of the truth at gauge pressures p and arc positions ``at``
        (with hysteresis: at the muscles' free lengths after the play instead)."""
        lengths = self.lengths
        if self.gravity is None:
            if lengths is not None:
                return self.truth.backbone_poses(self.truth.twist_from_lengths(lengths), s=at)
            return self.truth.backbone_poses(self.truth.equilibrium_twist(p), s=at)
        key = tuple(np.asarray(p if lengths is None else lengths, dtype=float).tolist())
        key = ("p" if lengths is None else "l", key)
        if key not in self.loaded_nodes:
            if lengths is None:
                sol = self.truth.solve_loaded(p, gravity=self.gravity, num=50)
            else:
                sol = self.truth.solve_loaded(lengths=lengths, gravity=self.gravity, num=50)
            if not sol.converged:
                unit = "Pa" if lengths is None else "m (free lengths)"
                raise ValueError(f"the loaded truth did not converge at {key[1]} {unit}: {sol.message}")
            self.loaded_nodes[key] = sol.poses
        return interpolate_poses(self.loaded_nodes[key], at)

    def pressure_at(self, t: float) -> np.ndarray:
        """(n,) gauge pressures [Pa] at ``t`` [s] from the start: the step's level, after its
        ramp or first-order lag from the previous one."""
        o, levels = self.o, self.levels
        k = min(int(t // o.hold), len(levels) - 1)
        target, prev = levels[k], levels[k - 1] if k > 0 else levels[0]
        into = t - k * o.hold
        if o.ramp > 0 and into < o.ramp:
            return prev + (target - prev) * (into / o.ramp)
        if o.time_constant > 0:
            return target + (prev - target) * np.exp(-into / o.time_constant)
        return target

    def header(self, t_ns: int, frame_id: str):
        sec, nanosec = ns_to_sec_nanosec(t_ns)
        T = self.T
        return T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame_id
        )

    def pose(self, G: np.ndarray):
        """geometry_msgs/Pose of a (4, 4) transform."""
        T = self.T
        qx, qy, qz, qw = (float(v) for v in matrix_to_quaternion(G[:3, :3]))
        return T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=float(G[0, 3]), y=float(G[1, 3]), z=float(G[2, 3])),
            orientation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
        )

    def fluid_pressure(self, gauge: float, t_ns: int):
        """sensor_msgs/FluidPressure (absolute [Pa]) of a gauge pressure [Pa]."""
        return self.T[FLUID_PRESSURE_TYPE](
            header=self.header(t_ns, ""),
            fluid_pressure=absolute_from_gauge(float(gauge), self.o.atmospheric_pressure),
            variance=0.0,
        )

    def rig_tags(self, p: np.ndarray, t_ns: int, step: int = 0, capture: int = 0):
        """The layout tags the camera sees at gauge pressures p, or None when it sees none
        (``step``: the step of the capture, for the occlusions; ``capture``: its index, for the
        bursts)."""
        o, truth, rng = self.o, self.truth, self.rng
        ids = np.array(truth.tags.ids)
        seen = (rng.random(ids.size) >= o.dropout) & ~self.occluded[step]
        if not seen.any():
            return None
        k_seen = [self.layout_index[i] for i in ids[seen].tolist()]
        if truth.n_sections > 1:
            if self.lengths is None:
                X = truth.section_twists(p)
            else:
                X = truth.section_twists_from_lengths(self.lengths)
            g = self.to_camera @ truth.tag_poses(X, ids[seen].tolist())
        else:
            g = self.to_camera @ self.truth_poses(p, self.layout_s[k_seen]) @ truth.tag_mounts[k_seen]
        k = len(g)
        if o.orientation_noise > 0:
            g[:, :3, :3] = g[:, :3, :3] @ so3_exp(rng.normal(0.0, o.orientation_noise, (k, 3)))
        if o.position_noise > 0:
            g[:, :3, 3] += rng.normal(0.0, o.position_noise, (k, 3))
        wrong = rng.random(k) < o.outlier_rate
        if wrong.any():
            u = rng.normal(size=(int(wrong.sum()), 3))
            g[wrong, :3, 3] += o.outlier_distance * u / np.linalg.norm(u, axis=1, keepdims=True)
        if capture in self.bursts:
            tag, displacement = self.bursts[capture]
            if seen[tag]:
                g[int(np.count_nonzero(seen[:tag])), :3, 3] += displacement
        return self.T[TAG_OBSERVATIONS_TYPE](
            header=self.header(t_ns, self.frame),
            tag_ids=ids[seen].astype(np.int32),
            arc_positions=np.zeros(0),
            poses=[self.pose(G) for G in g],
            position_stddev=np.full(k, float(o.position_noise)),
            orientation_stddev=np.full(k, float(o.orientation_noise)),
        )

    def backbone_tags(self, p: np.ndarray, t_ns: int):
        """Tags at the arc positions on the truth's backbone at gauge pressures p, in the base
        frame, their positions with noise."""
        s, noise = self.s, self.o.position_noise
        g = self.truth_poses(p, s).copy()  # its own: the loaded truth's poses may be cached
        g[:, :3, 3] += self.rng.normal(0.0, noise, (len(s), 3)) if noise > 0 else 0.0
        return self.T[TAG_OBSERVATIONS_TYPE](
            header=self.header(t_ns, self.base_frame),
            tag_ids=np.arange(len(s), dtype=np.int32),
            arc_positions=s.copy(),
            poses=[self.pose(G) for G in g],
            position_stddev=np.full(len(s), float(noise)),
            orientation_stddev=np.zeros(len(s)),
        )

    def events(self) -> list[tuple[int, int]]:
        """(offset [ns] from the start, kind) of every message group, in time order."""
        o, n_levels = self.o, len(self.levels)
        total = o.hold * n_levels
        events = [
            (seconds_to_ns(k / o.pressure_rate), _PRESSURE_SAMPLE)
            for k in range(int(round(total * o.pressure_rate)))
        ]
        events += (
            [(seconds_to_ns(k * o.hold), _SETPOINT_STEP) for k in range(n_levels)] if o.setpoints else []
        )
        if o.include_tags:
            # Tags a little after a pressure sample, as a camera frame would be.
            events += [
                (seconds_to_ns(k / o.tag_rate + 0.3 / o.pressure_rate), _TAG_OBSERVATION)
                for k in range(int(round(total * o.tag_rate)))
            ]
        events.sort()
        return events

    def write(self, path: Path) -> SyntheticBag:
        o, ns, names, truth = self.o, self.o.namespace, self.names, self.truth
        p_topics = {
            a: resolve_name(regulator_topic(a, PRESSURE), ns) for a in names if a not in o.omit_pressure_of
        }
        tag_topic = resolve_name(CAMERA_TAGS, ns)
        sp_topics = {a: resolve_name(regulator_topic(a, SETPOINT), ns) for a in names} if o.setpoints else {}
        with BagWriter(path, typestore=self.ts, custom_data=o.custom_data) as w:
            for topic in [*p_topics.values(), *sp_topics.values()]:
                w.add_topic(topic, FLUID_PRESSURE_TYPE)
            if o.include_tags:
                w.add_topic(tag_topic, TAG_OBSERVATIONS_TYPE)
            latest = self.levels[0]
            events = self.events()
            self.plan_bursts([offset for offset, kind in events if kind == _TAG_OBSERVATION])
            capture = 0
            for offset, kind in events:
                t_ns = o.start_time + offset
                if kind == _SETPOINT_STEP:
                    level = self.levels[min(int(round(ns_to_seconds(offset) / o.hold)), len(self.levels) - 1)]
                    for a, x in zip(names, level):
                        w.write_message(sp_topics[a], t_ns, self.fluid_pressure(x, t_ns))
                elif kind == _PRESSURE_SAMPLE:
                    latest = self.pressure_at(ns_to_seconds(offset))
                    self.update_lengths(latest)
                    for a, x in zip(names, latest):
                        if a in p_topics:
                            w.write_message(p_topics[a], t_ns, self.fluid_pressure(x, t_ns))
                elif o.layout_tags:
                    limits = truth.actuator_pressure_limits
                    p = np.clip(latest, limits[:, 0], limits[:, 1])
                    msg = self.rig_tags(p, t_ns, self.step_of(offset), capture)
                    capture += 1
                    if msg is not None:
                        w.write_message(tag_topic, t_ns, msg)
                else:
                    lo, hi = truth.pressure_limits
                    w.write_message(tag_topic, t_ns, self.backbone_tags(np.clip(latest, lo, hi), t_ns))
            counts = dict(w.counts)
        return SyntheticBag(
            path,
            self.levels,
            counts,
            o.start_time,
            truth_arm=truth,
            extrinsic=self.extrinsic,
            trial_of_step=self.trial_of_step,
            occluded=self.occluded,
            bursts=tuple(self.burst_list),
        )


def build_parser() -> argparse.ArgumentParser:
    """The arguments of ``python -m cctm_model.bag.synthetic``."""
    ap = argparse.ArgumentParser(
        prog="python -m cctm_model.bag.synthetic", description="Write a synthetic sweep bag (no ROS)."
    )
    ap.add_argument("arm", help="arm YAML: a path, package://<pkg>/<path> or an installed arm's name")
    ap.add_argument("-o", "--output", required=True, help="bag directory to create")
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--hold", type=float, default=1.0, help="seconds per step")
    ap.add_argument(
        "--truth-bending", type=float, help="bending stiffness [m^2] of the truth arm (default: the model's)"
    )
    ap.add_argument(
        "--truth-length-scale",
        type=float,
        default=1.0,
        help="free lengths of the truth arm's muscles times this (default 1)",
    )
    ap.add_argument(
        "--truth-axial-stiffness",
        type=float,
        help="axial stiffness k_a [N/m] of the truth arm's muscles (default: the model's; loaded truth only)",
    )
    ap.add_argument(
        "--truth-gravity",
        type=float,
        nargs=3,
        metavar=("GX", "GY", "GZ"),
        help="gravity [m/s^2] in the arm base frame: the truth is the loaded equilibrium (default: unloaded)",
    )
    ap.add_argument("--noise", type=float, default=0.0, help="tag position noise, 1 sigma [m]")
    ap.add_argument(
        "--layout-tags", action="store_true", help="rig-style tags of the arm's layout, in a camera frame"
    )
    ap.add_argument(
        "--orientation-noise", type=float, default=0.0, help="layout tags: orientation noise, 1 sigma [rad]"
    )
    ap.add_argument(
        "--dropout",
        type=float,
        default=0.0,
        help="layout tags: probability that a tag is missed in a capture",
    )
    ap.add_argument(
        "--outlier-rate",
        type=float,
        default=0.0,
        help="layout tags: probability that a sighting is an outlier",
    )
    ap.add_argument(
        "--base-mount-error",
        type=float,
        nargs=6,
        metavar=("RX", "RY", "RZ", "X", "Y", "Z"),
        help="layout tags: the truth's base tag mount moved by rotation vector [rad] and translation [m] "
        "in the arm base frame (default: none)",
    )
    ap.add_argument(
        "--tag-mount-error",
        type=float,
        default=0.0,
        help="layout tags: 1 sigma per axis of each tag's random mount rotation error [rad]",
    )
    ap.add_argument(
        "--tag-offset-error",
        type=float,
        default=0.0,
        help="layout tags: 1 sigma per axis of each tag's random mount translation error [m]",
    )
    ap.add_argument(
        "--actuator-angle-error",
        type=float,
        default=0.0,
        help="1 sigma of each actuator's random angular placement error about the arm axis [rad]",
    )
    ap.add_argument(
        "--trials", type=int, default=1, help="visit the levels this many times, alternately up and down"
    )
    ap.add_argument(
        "--hysteresis", type=float, default=0.0, help="play width on each muscle's free length [m]"
    )
    ap.add_argument(
        "--occlusion",
        type=float,
        default=0.0,
        help="layout tags: probability per step and tag that the tag is hidden for the whole step",
    )
    ap.add_argument(
        "--outlier-bursts",
        type=float,
        default=0.0,
        help="layout tags: probability per step of a burst of one tag's outliers at one wrong place",
    )
    ap.add_argument("--burst-length", type=int, default=5, help="captures of an outlier burst")
    ap.add_argument("--seed", type=int, default=0)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        arm = ArmModel.from_yaml(args.arm)
    except ConfigError as exc:
        print(f"synthetic: error: {exc}", file=sys.stderr)
        return 2
    truth = {"length_scale": args.truth_length_scale} | (
        {} if args.truth_bending is None else {"bending": args.truth_bending}
    )
    truth |= {} if args.truth_axial_stiffness is None else {"axial_stiffness": args.truth_axial_stiffness}
    # The rig's noise flags are ignored without --layout-tags (SweepBagOptions would refuse them).
    rig = {}
    if not args.layout_tags:
        rig = {"orientation_noise": 0.0, "dropout": 0.0, "outlier_rate": 0.0, "base_mount_error": None}
        rig |= {"tag_mount_error": 0.0, "tag_offset_error": 0.0, "occlusion": 0.0, "outlier_bursts": 0.0}
    options = options_from_args(
        SweepBagOptions,
        args,
        position_noise=args.noise,
        custom_data={"cctm.arm_config": str(Path(arm.spec.source).resolve())},
        **rig,
    )
    bag = write_sweep_bag(
        args.output, arm, arm.with_muscle(muscle_with_parameters(arm.spec.muscle, truth)), options
    )
    print(f"wrote {bag.path}: {bag.message_count} messages")
    return 0


if __name__ == "__main__":
    sys.exit(main())
