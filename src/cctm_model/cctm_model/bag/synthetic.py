"""Synthetic sweep bags without ROS: what the simulator would record, computed directly.

A one-muscle-at-a-time sweep (``cctm_model.sweep.one_at_a_time``) held step by step: each
actuator's measured pressure (sensor_msgs/FluidPressure, absolute Pa) at ``pressure_rate``
and tag observations (cctm_msgs/TagObservations) at ``tag_rate``, the tags placed on the
backbone of a ``truth`` arm (default: the model itself) at the recorded pressures, with
optional Gaussian position noise. For tests, and to try ``cctm-eval`` without a simulator.

    python -m cctm_model.bag.synthetic config/arms/helical_50mm.yaml -o out/synthetic_helical
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..contract import (
    CAMERA_TAGS,
    FLUID_PRESSURE_TYPE,
    PRESSURE,
    SETPOINT,
    STANDARD_ATMOSPHERE,
    TAG_OBSERVATIONS_TYPE,
    absolute_from_gauge,
    ns_to_sec_nanosec,
    ns_to_seconds,
    regulator_topic,
    resolve_name,
    seconds_to_ns,
)
from ..lie import matrix_to_quaternion
from ..model import ArmModel
from ..sweep import one_at_a_time
from .typestore import make_typestore
from .writer import BagWriter

__all__ = ["SyntheticBag", "write_sweep_bag", "DEFAULT_ARC_POSITIONS"]

DEFAULT_ARC_POSITIONS = (0.25, 0.5, 0.75, 1.0)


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
    namespace: str = "/",
    actuator_names=None,
    include_tags: bool = True,
    omit_pressure_of=(),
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
    """
    truth = truth or arm
    ts = typestore or make_typestore()
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    FluidPressure, Tags = T[FLUID_PRESSURE_TYPE], T[TAG_OBSERVATIONS_TYPE]
    Pose, Point, Quaternion = T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
    names = list(actuator_names or arm.actuator_names)
    levels = one_at_a_time(arm, steps)[1] if levels is None else np.asarray(levels, dtype=float)
    s = np.asarray(arc_positions, dtype=float)
    rng = np.random.default_rng(seed)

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

    p_topics = {a: resolve_name(regulator_topic(a, PRESSURE), namespace) for a in names if a not in omit_pressure_of}
    tag_topic = resolve_name(CAMERA_TAGS, namespace)
    sp_topics = {a: resolve_name(regulator_topic(a, SETPOINT), namespace) for a in names} if setpoints else {}
    total = hold * len(levels)
    # event kinds: 0 pressure sample, 1 tag observation, 2 setpoint step
    events = [(seconds_to_ns(k / pressure_rate), 0) for k in range(int(round(total * pressure_rate)))]
    events += [(seconds_to_ns(k * hold), 2) for k in range(len(levels))] if setpoints else []
    if include_tags:
        # Tags a little after a pressure sample, as a camera frame would be.
        events += [(seconds_to_ns(k / tag_rate + 0.3 / pressure_rate), 1) for k in range(int(round(total * tag_rate)))]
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
                    msg = FluidPressure(header=Header(stamp=stamp(t_ns), frame_id=""), fluid_pressure=absolute_from_gauge(float(x), atmospheric_pressure), variance=0.0)
                    w.write_message(sp_topics[a], t_ns, msg)
            elif kind == 0:
                latest = pressure_at(ns_to_seconds(offset))
                for (a, topic), x in zip(((a, p_topics.get(a)) for a in names), latest):
                    if topic is None:
                        continue
                    msg = FluidPressure(header=Header(stamp=stamp(t_ns), frame_id=""), fluid_pressure=absolute_from_gauge(float(x), atmospheric_pressure), variance=0.0)
                    w.write_message(topic, t_ns, msg)
            else:
                lo, hi = truth.pressure_limits
                g = truth.backbone_poses(truth.equilibrium_twist(np.clip(latest, lo, hi)), s=s)
                pos = g[:, :3, 3] + (rng.normal(0.0, position_noise, (len(s), 3)) if position_noise > 0 else 0.0)
                poses = []
                for G, p in zip(g, pos):
                    qx, qy, qz, qw = (float(v) for v in matrix_to_quaternion(G[:3, :3]))
                    poses.append(Pose(position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])), orientation=Quaternion(x=qx, y=qy, z=qz, w=qw)))
                msg = Tags(
                    header=Header(stamp=stamp(t_ns), frame_id="arm_base"),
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
    ap = argparse.ArgumentParser(prog="python -m cctm_model.bag.synthetic", description="Write a synthetic sweep bag (no ROS).")
    ap.add_argument("arm", help="arm YAML")
    ap.add_argument("-o", "--output", required=True, help="bag directory to create")
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--hold", type=float, default=1.0, help="seconds per step")
    ap.add_argument("--truth-bending", type=float, help="bending stiffness [m^2] of the truth arm (default: the model's)")
    ap.add_argument("--noise", type=float, default=0.0, help="tag position noise, 1 sigma [m]")
    args = ap.parse_args(argv)
    arm = ArmModel.from_yaml(args.arm)
    truth = arm.with_stiffness(bending=args.truth_bending) if args.truth_bending is not None else arm
    bag = write_sweep_bag(
        args.output, arm, truth, steps=args.steps, hold=args.hold, position_noise=args.noise, custom_data={"cctm.arm_config": str(Path(args.arm).resolve())}
    )
    print(f"wrote {bag.path}: {bag.message_count} messages")
    return 0


if __name__ == "__main__":
    sys.exit(main())
