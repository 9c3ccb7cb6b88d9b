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
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..arm.single_section import ArmModel
from ..arm.sweep import one_at_a_time
from ..config.spec import ConfigError, muscle_with_parameters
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
from .typestore import make_typestore
from .writer import BagWriter

__all__ = ["SyntheticBag", "write_sweep_bag", "DEFAULT_ARC_POSITIONS", "DEFAULT_EXTRINSIC", "CAMERA_FRAME"]

DEFAULT_ARC_POSITIONS = (0.25, 0.5, 0.75, 1.0)
# CAMERA_FRAME (contract, re-exported): the synthetic camera's frame in the root namespace.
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


def write_sweep_bag(
    path: str | Path,
    arm: ArmModel,
    truth: ArmModel | None = None,
    *,
    steps: int = 4,
    levels=None,
    hold: float = 1.0,
    ramp: float = 0.0,
    time_constant: float = 0.0,
    setpoints: bool = False,
    pressure_rate: float = 20.0,
    tag_rate: float = 10.0,
    arc_positions=DEFAULT_ARC_POSITIONS,
    position_noise: float = 0.0,
    layout_tags: bool = False,
    extrinsic=None,
    frame_id: str | None = None,
    orientation_noise: float = 0.0,
    dropout: float = 0.0,
    outlier_rate: float = 0.0,
    outlier_distance: float = 0.15,
    namespace: str = "/",
    actuator_names=None,
    include_tags: bool = True,
    omit_pressure_of=(),
    truth_gravity=None,
    start_time: int = seconds_to_ns(1_700_000_000),
    atmospheric_pressure: float = STANDARD_ATMOSPHERE,
    custom_data: dict | None = None,
    seed: int = 0,
    typestore=None,
) -> SyntheticBag:
    """Write a sweep bag at ``path``; see the module doc.

    levels: (S, n) gauge pressures [Pa] of the steps (default: one_at_a_time(arm, steps)).
    hold [s] per step; ramp [s]: the pressure moves linearly from the previous level during
        the first ``ramp`` seconds of a step (a transient, as a regulator would);
        time_constant [s]: or it approaches the new level as a first-order lag.
    setpoints: also write the commanded levels on regulators/<a>/setpoint at each step.
    actuator_names: names used in the topic names (default: the arm's).
    omit_pressure_of: actuators whose pressure topic is left out (bad-input tests).
    position_noise [m]: 1 sigma per axis of every tag position.
    layout_tags: rig-style tags of the arm's layout (module doc; the only tags of a
        multi-section arm, placed by truth.tag_poses at its section twists); then also:
        frame_id: of the poses (default "<ns>/camera"; "<ns>/arm_base": poses in the base
        frame; the bare names in the root namespace, contract.camera_frame / arm_base_frame);
        extrinsic: (4, 4) camera -> base, p_base = T p_cam (default DEFAULT_EXTRINSIC, the
        identity for poses in the base frame); orientation_noise [rad]: 1 sigma per axis of
        a random rotation of each tag; dropout, outlier_rate: probabilities per tag and
        capture; outlier_distance [m]. truth_gravity: (3,) [m/s^2] in the arm base frame: the
        truth's loaded shape (module doc); None: unloaded.
    """
    truth = truth or arm
    if truth.n_sections > 1 and not layout_tags:
        raise ValueError(
            f"{truth.name} has {truth.n_sections} sections: its synthetic tags are those of its layout (layout_tags=True)"
        )
    if truth.n_sections > 1 and truth_gravity is not None:
        raise ValueError(
            f"{truth.name} has {truth.n_sections} sections: the loaded truth (truth_gravity) covers single-section arms only"
        )
    if layout_tags and truth.tags is None:
        raise ValueError(f"layout_tags needs an arm with a tag layout ('tags:'); {truth.name} has none")
    if not layout_tags and (dropout or outlier_rate or orientation_noise or extrinsic is not None):
        raise ValueError("dropout, outlier_rate, orientation_noise and extrinsic apply to layout_tags only")
    for name, x in (("dropout", dropout), ("outlier_rate", outlier_rate)):
        if not 0.0 <= x < 1.0:
            raise ValueError(f"{name} must be a probability in [0, 1), got {x}")
    base_frame = arm_base_frame(namespace)
    frame = frame_id or (camera_frame(namespace) if layout_tags else base_frame)
    if extrinsic is None:
        extrinsic = np.eye(4) if frame == base_frame else DEFAULT_EXTRINSIC
    to_camera = se3_inverse(np.asarray(extrinsic, dtype=float))
    ts = typestore or make_typestore()
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    FluidPressure, Tags = T[FLUID_PRESSURE_TYPE], T[TAG_OBSERVATIONS_TYPE]
    Pose, Point, Quaternion = (
        T["geometry_msgs/msg/Pose"],
        T["geometry_msgs/msg/Point"],
        T["geometry_msgs/msg/Quaternion"],
    )
    names = list(actuator_names or arm.actuator_names)
    levels = one_at_a_time(arm, steps)[1] if levels is None else np.asarray(levels, dtype=float)
    s = np.asarray(arc_positions, dtype=float)
    rng = np.random.default_rng(seed)
    gravity = None if truth_gravity is None else np.asarray(truth_gravity, dtype=float)
    loaded_nodes: dict = {}  # pressures -> the truth's loaded nodes (steady steps repeat them)

    def truth_poses(p: np.ndarray, at) -> np.ndarray:
        """Backbone poses (k, 4, 4) of the truth at gauge pressures p and arc positions ``at``."""
        if gravity is None:
            return truth.backbone_poses(truth.equilibrium_twist(p), s=at)
        key = tuple(np.asarray(p, dtype=float).tolist())
        if key not in loaded_nodes:
            sol = truth.solve_loaded(p, gravity=gravity, num=50)
            if not sol.converged:
                raise ValueError(f"the loaded truth did not converge at {key} Pa: {sol.message}")
            loaded_nodes[key] = sol.poses
        return interpolate_poses(loaded_nodes[key], at)

    if layout_tags:
        layout_index = {i: j for j, i in enumerate(truth.tags.ids)}
        layout_s = np.array([m.s for m in truth.tags.markers])

    def stamp(ns: int):
        sec, nanosec = ns_to_sec_nanosec(ns)
        return Time(sec=sec, nanosec=nanosec)

    def pressure_at(t: float) -> np.ndarray:
        k = min(int(t // hold), len(levels) - 1)
        target, prev = levels[k], levels[k - 1] if k > 0 else levels[0]
        into = t - k * hold
        if ramp > 0 and into < ramp:
            return prev + (target - prev) * (into / ramp)
        if time_constant > 0:
            return target + (prev - target) * np.exp(-into / time_constant)
        return target

    def pose(G: np.ndarray):
        qx, qy, qz, qw = (float(v) for v in matrix_to_quaternion(G[:3, :3]))
        return Pose(
            position=Point(x=float(G[0, 3]), y=float(G[1, 3]), z=float(G[2, 3])),
            orientation=Quaternion(x=qx, y=qy, z=qz, w=qw),
        )

    def rig_tags(p: np.ndarray, t_ns: int):
        """The layout tags the camera sees at gauge pressures p, or None when it sees none."""
        ids = np.array(truth.tags.ids)
        seen = rng.random(ids.size) >= dropout
        if not seen.any():
            return None
        k_seen = [layout_index[i] for i in ids[seen].tolist()]
        if truth.n_sections > 1:
            g = to_camera @ truth.tag_poses(truth.section_twists(p), ids[seen].tolist())
        else:
            g = to_camera @ truth_poses(p, layout_s[k_seen]) @ truth.tag_mounts[k_seen]
        k = len(g)
        if orientation_noise > 0:
            g[:, :3, :3] = g[:, :3, :3] @ so3_exp(rng.normal(0.0, orientation_noise, (k, 3)))
        if position_noise > 0:
            g[:, :3, 3] += rng.normal(0.0, position_noise, (k, 3))
        wrong = rng.random(k) < outlier_rate
        if wrong.any():
            u = rng.normal(size=(int(wrong.sum()), 3))
            g[wrong, :3, 3] += outlier_distance * u / np.linalg.norm(u, axis=1, keepdims=True)
        return Tags(
            header=Header(stamp=stamp(t_ns), frame_id=frame),
            tag_ids=ids[seen].astype(np.int32),
            arc_positions=np.zeros(0),
            poses=[pose(G) for G in g],
            position_stddev=np.full(k, float(position_noise)),
            orientation_stddev=np.full(k, float(orientation_noise)),
        )

    p_topics = {
        a: resolve_name(regulator_topic(a, PRESSURE), namespace) for a in names if a not in omit_pressure_of
    }
    tag_topic = resolve_name(CAMERA_TAGS, namespace)
    sp_topics = {a: resolve_name(regulator_topic(a, SETPOINT), namespace) for a in names} if setpoints else {}
    total = hold * len(levels)
    # event kinds: 0 pressure sample, 1 tag observation, 2 setpoint step
    events = [(seconds_to_ns(k / pressure_rate), 0) for k in range(int(round(total * pressure_rate)))]
    events += [(seconds_to_ns(k * hold), 2) for k in range(len(levels))] if setpoints else []
    if include_tags:
        # Tags a little after a pressure sample, as a camera frame would be.
        events += [
            (seconds_to_ns(k / tag_rate + 0.3 / pressure_rate), 1)
            for k in range(int(round(total * tag_rate)))
        ]
    events.sort()
    path = Path(path)
    with BagWriter(path, typestore=ts, custom_data=custom_data) as w:
        for a, topic in p_topics.items():
            w.add_topic(topic, FLUID_PRESSURE_TYPE)
        for topic in sp_topics.values():
            w.add_topic(topic, FLUID_PRESSURE_TYPE)
        if include_tags:
            w.add_topic(tag_topic, TAG_OBSERVATIONS_TYPE)
        latest = levels[0]
        for offset, kind in events:
            t_ns = start_time + offset
            if kind == 2:
                level = levels[min(int(round(ns_to_seconds(offset) / hold)), len(levels) - 1)]
                for a, x in zip(names, level):
                    msg = FluidPressure(
                        header=Header(stamp=stamp(t_ns), frame_id=""),
                        fluid_pressure=absolute_from_gauge(float(x), atmospheric_pressure),
                        variance=0.0,
                    )
                    w.write_message(sp_topics[a], t_ns, msg)
            elif kind == 0:
                latest = pressure_at(ns_to_seconds(offset))
                for (a, topic), x in zip(((a, p_topics.get(a)) for a in names), latest):
                    if topic is None:
                        continue
                    msg = FluidPressure(
                        header=Header(stamp=stamp(t_ns), frame_id=""),
                        fluid_pressure=absolute_from_gauge(float(x), atmospheric_pressure),
                        variance=0.0,
                    )
                    w.write_message(topic, t_ns, msg)
            elif layout_tags:
                limits = truth.actuator_pressure_limits
                msg = rig_tags(np.clip(latest, limits[:, 0], limits[:, 1]), t_ns)
                if msg is not None:
                    w.write_message(tag_topic, t_ns, msg)
            else:
                lo, hi = truth.pressure_limits
                g = truth_poses(np.clip(latest, lo, hi), s)
                pos = g[:, :3, 3] + (
                    rng.normal(0.0, position_noise, (len(s), 3)) if position_noise > 0 else 0.0
                )
                poses = []
                for G, p in zip(g, pos):
                    qx, qy, qz, qw = (float(v) for v in matrix_to_quaternion(G[:3, :3]))
                    poses.append(
                        Pose(
                            position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                            orientation=Quaternion(x=qx, y=qy, z=qz, w=qw),
                        )
                    )
                msg = Tags(
                    header=Header(stamp=stamp(t_ns), frame_id=base_frame),
                    tag_ids=np.arange(len(s), dtype=np.int32),
                    arc_positions=s.copy(),
                    poses=poses,
                    position_stddev=np.full(len(s), float(position_noise)),
                    orientation_stddev=np.zeros(len(s)),
                )
                w.write_message(tag_topic, t_ns, msg)
        counts = dict(w.counts)
    return SyntheticBag(path, levels, counts, start_time)


def main(argv=None) -> int:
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
    args = ap.parse_args(argv)
    try:
        arm = ArmModel.from_yaml(args.arm)
    except ConfigError as exc:
        print(f"synthetic: error: {exc}", file=sys.stderr)
        return 2
    truth = {"length_scale": args.truth_length_scale} | (
        {} if args.truth_bending is None else {"bending": args.truth_bending}
    )
    truth |= {} if args.truth_axial_stiffness is None else {"axial_stiffness": args.truth_axial_stiffness}
    rig = (
        {
            "orientation_noise": args.orientation_noise,
            "dropout": args.dropout,
            "outlier_rate": args.outlier_rate,
        }
        if args.layout_tags
        else {}
    )
    bag = write_sweep_bag(
        args.output, arm, arm.with_muscle(muscle_with_parameters(arm.spec.muscle, truth)), steps=args.steps, hold=args.hold, position_noise=args.noise, layout_tags=args.layout_tags,
        seed=args.seed, truth_gravity=args.truth_gravity, custom_data={"cctm.arm_config": str(Path(arm.spec.source).resolve())}, **rig,
    )  # fmt: skip
    print(f"wrote {bag.path}: {bag.message_count} messages")
    return 0


if __name__ == "__main__":
    sys.exit(main())
