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

    python -m cctm_model.bag.synthetic config/arms/helical_50mm.yaml -o out/synthetic_helical
    python -m cctm_model.bag.synthetic config/arms/helical_50mm.yaml -o out/rig --layout-tags \
        --truth-bending 1.4e-4 --truth-length-scale 1.03 --noise 0.01 --dropout 0.2 --outlier-rate 0.03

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
from ..config import ConfigError, muscle_with_parameters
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
__all__ += ["CAMERA_FRAME"]

DEFAULT_ARC_POSITIONS = (0.25, 0.5, 0.75, 1.0)
# CAMERA_FRAME (topics, re-exported): the synthetic camera's frame in the root namespace.
#: (4, 4) camera -> arm base (the camera's pose in the base frame) of the synthetic rig:
#: about 0.9 m beside the arm, looking at it, tilted on every axis so that a frame mix-up
#: cannot pass unnoticed.
DEFAULT_EXTRINSIC = se3_exp(np.array([0.2, 0.05, -0.9, 0.1, -0.2, 0.3]))
DEFAULT_EXTRINSIC.setflags(write=False)


@dataclass
class SyntheticBag:
    path: Path
    levels: np.ndarray  # (S, n) commanded gauge pressures of the steps [Pa]
    counts: dict  # topic -> messages written
    start_time: int  # [ns]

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

    def __post_init__(self):
        rig = self.dropout or self.outlier_rate or self.orientation_noise or self.extrinsic is not None
        if not self.layout_tags and rig:
            raise ValueError(
                "dropout, outlier_rate, orientation_noise and extrinsic apply to layout_tags only"
            )
        for name, x in (("dropout", self.dropout), ("outlier_rate", self.outlier_rate)):
            if not 0.0 <= x < 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1), got {x}")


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


# event kinds of a sweep, in the order of their timestamps
_PRESSURE_SAMPLE, _TAG_OBSERVATION, _SETPOINT_STEP = 0, 1, 2


class _Sweep:
    """One synthetic sweep being written: its frames, message types, noise and the truth."""

    def __init__(self, arm: ArmModel, truth: ArmModel, o: SweepBagOptions, ts):
        self.truth, self.o, self.ts = truth, o, ts
        self.base_frame = arm_base_frame(o.namespace)
        self.frame = o.frame_id or (camera_frame(o.namespace) if o.layout_tags else self.base_frame)
        extrinsic = o.extrinsic
        if extrinsic is None:
            extrinsic = np.eye(4) if self.frame == self.base_frame else DEFAULT_EXTRINSIC
        self.to_camera = se3_inverse(np.asarray(extrinsic, dtype=float))
        self.T = ts.types
        self.names = list(o.actuator_names or arm.actuator_names)
        self.levels = (
            one_at_a_time(arm, o.steps)[1] if o.levels is None else np.asarray(o.levels, dtype=float)
        )
        self.s = np.asarray(o.arc_positions, dtype=float)
        self.rng = np.random.default_rng(o.seed)
        self.gravity = None if o.truth_gravity is None else np.asarray(o.truth_gravity, dtype=float)
        self.loaded_nodes: dict = {}  # pressures -> the truth's loaded nodes (steady steps repeat them)
        if o.layout_tags:
            self.layout_index = {i: j for j, i in enumerate(truth.tags.ids)}
            self.layout_s = np.array([m.s for m in truth.tags.markers])

    def truth_poses(self, p: np.ndarray, at) -> np.ndarray:
        """Backbone poses (k, 4, 4) of the truth at gauge pressures p and arc positions ``at``."""
        if self.gravity is None:
            return self.truth.backbone_poses(self.truth.equilibrium_twist(p), s=at)
        key = tuple(np.asarray(p, dtype=float).tolist())
        if key not in self.loaded_nodes:
            sol = self.truth.solve_loaded(p, gravity=self.gravity, num=50)
            if not sol.converged:
                raise ValueError(f"the loaded truth did not converge at {key} Pa: {sol.message}")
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

    def rig_tags(self, p: np.ndarray, t_ns: int):
        """The layout tags the camera sees at gauge pressures p, or None when it sees none."""
        o, truth, rng = self.o, self.truth, self.rng
        ids = np.array(truth.tags.ids)
        seen = rng.random(ids.size) >= o.dropout
        if not seen.any():
            return None
        k_seen = [self.layout_index[i] for i in ids[seen].tolist()]
        if truth.n_sections > 1:
            g = self.to_camera @ truth.tag_poses(truth.section_twists(p), ids[seen].tolist())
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
            for offset, kind in self.events():
                t_ns = o.start_time + offset
                if kind == _SETPOINT_STEP:
                    level = self.levels[min(int(round(ns_to_seconds(offset) / o.hold)), len(self.levels) - 1)]
                    for a, x in zip(names, level):
                        w.write_message(sp_topics[a], t_ns, self.fluid_pressure(x, t_ns))
                elif kind == _PRESSURE_SAMPLE:
                    latest = self.pressure_at(ns_to_seconds(offset))
                    for a, x in zip(names, latest):
                        if a in p_topics:
                            w.write_message(p_topics[a], t_ns, self.fluid_pressure(x, t_ns))
                elif o.layout_tags:
                    limits = truth.actuator_pressure_limits
                    msg = self.rig_tags(np.clip(latest, limits[:, 0], limits[:, 1]), t_ns)
                    if msg is not None:
                        w.write_message(tag_topic, t_ns, msg)
                else:
                    lo, hi = truth.pressure_limits
                    w.write_message(tag_topic, t_ns, self.backbone_tags(np.clip(latest, lo, hi), t_ns))
            counts = dict(w.counts)
        return SyntheticBag(path, self.levels, counts, o.start_time)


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
    rig = {} if args.layout_tags else {"orientation_noise": 0.0, "dropout": 0.0, "outlier_rate": 0.0}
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
