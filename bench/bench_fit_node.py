"""Benchmark of fit_node over DDS on loopback at camera rate (not a test): captures answered
and their latency, against a plain relay of TagObservations in the same run; no pass/fail.

    source env.sh && python bench/bench_fit_node.py [--rate 60] [--seconds 10] [--noise 0.01]
        [--tracking true false] [--arm config/arms/helical_50mm.yaml] [--domain 94]

The bench publishes one cctm_msgs/TagObservations per tick on ``camera/tags`` (the arm's
whole layout in a camera frame, a slow pressure walk, positions with ``--noise`` [m] per
axis, stamped just before sending), to one subject at a time in its own process
(ROS_DOMAIN_ID ``--domain``, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST):

- the baseline, a plain rclpy relay with no fit: it subscribes camera/tags and publishes one
  TwistStamped with the capture's stamp per capture;
- fit_node (``tracking`` true: tracked from the last twist; false: the full search per
  capture, as before), timed on measured/twist.

Latency: receipt in the bench minus the capture's stamp (same clock). Targets (issue 21):
>= 99 % answered at 60 captures/s, p50 <= 5 ms.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_fit import CAMERA, captures  # noqa: E402
from bench_nodes import Figures, ros_env, stop_process, wait_for  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RELAY_TOPIC = "bench/relay_twist"


def relay_main() -> int:
    """Child mode: camera/tags -> one TwistStamped (the capture's stamp) on RELAY_TOPIC."""
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from cctm_model.topics import CAMERA_TAGS
    from cctm_msgs.msg import TagObservations

    signal.signal(signal.SIGINT, signal.default_int_handler)
    rclpy.init()
    node = rclpy.create_node("bench_tag_relay", start_parameter_services=False)
    pub = node.create_publisher(TwistStamped, RELAY_TOPIC, 10)

    def on_tags(msg):
        out = TwistStamped()
        out.header.stamp = msg.header.stamp
        pub.publish(out)

    node.create_subscription(TagObservations, CAMERA_TAGS, on_tags, 10)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def run_subject(args, arm, caps, subject: str) -> Figures:
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from rclpy.executors import SingleThreadedExecutor

    from cctm_model.ros.convert import ns_to_stamp, poses_from_matrices
    from cctm_model.topics import CAMERA_TAGS, MEASURED_TWIST, stamp_to_ns
    from cctm_msgs.msg import TagObservations

    env = ros_env(args.domain)
    if subject == "relay":
        cmd, topic, label = [sys.executable, __file__, "--relay"], RELAY_TOPIC, "plain rclpy relay"
    else:
        tracking = subject.partition(":")[2]
        exe = ROOT / "install" / "cctm_model" / "lib" / "cctm_model" / "fit_node"
        cmd = [
            str(exe),
            "--ros-args",
            "-p",
            f"arm_config:={Path(args.arm).resolve()}",
            "-p",
            f"tracking:={tracking}",
        ]
        topic, label = MEASURED_TWIST, f"fit_node (tracking {tracking})"
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=args.domain)
    node = rclpy.create_node("bench_fit_node", context=context, start_parameter_services=False)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    received: dict[int, int] = {}
    stamps: list[int] = []
    try:
        pub = node.create_publisher(TagObservations, CAMERA_TAGS, 10)
        sub = node.create_subscription(
            TwistStamped,
            topic,
            lambda m: received.setdefault(stamp_to_ns(m.header.stamp), time.time_ns()),
            100,
        )
        wait_for(
            executor,
            lambda: pub.get_subscription_count() > 0 and sub.get_publisher_count() > 0,
            60,
            f"{label} to match",
            [(label, proc)],
        )
        msgs = []
        for ids, Q in caps:
            m = TagObservations(tag_ids=ids, poses=poses_from_matrices(Q))
            m.header.frame_id = "camera"
            msgs.append(m)
        warmup = int(args.rate)  # the first second: not counted
        period = 1.0 / args.rate
        next_t = time.monotonic()
        for k in range(warmup + int(args.rate * args.seconds)):
            while (now := time.monotonic()) < next_t:
                executor.spin_once(timeout_sec=next_t - now)
            t = time.time_ns()
            msg = msgs[k % len(msgs)]
            msg.header.stamp = ns_to_stamp(t)
            pub.publish(msg)
            if k >= warmup:
                stamps.append(t)
            next_t = max(next_t + period, time.monotonic() - period)
        drain = time.monotonic() + 1.0
        while time.monotonic() < drain:
            executor.spin_once(timeout_sec=0.05)
    finally:
        stop_process(proc)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return Figures.of(label, {t: rx - t for t, rx in received.items()}, stamps)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=60.0, help="captures per second [Hz]")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--noise", type=float, default=0.01, help="[m] per axis")
    ap.add_argument("--tracking", nargs="+", default=["true", "false"], choices=("true", "false"))
    ap.add_argument("--arm", default=str(ROOT / "config" / "arms" / "helical_50mm.yaml"))
    ap.add_argument("--domain", type=int, default=94)
    ap.add_argument("--relay", action="store_true", help=argparse.SUPPRESS)  # child mode
    args = ap.parse_args()
    if args.relay:
        return relay_main()
    from cctm_model import ArmModel

    os.environ.update({k: v for k, v in ros_env(args.domain).items() if k.startswith("ROS_")})
    arm = ArmModel.from_yaml(args.arm)
    # a walk of 600 captures, replayed in a loop (10 s at 60/s)
    caps = captures(arm, 600, args.noise, np.random.default_rng(0))
    print(
        f"fit_node over DDS, loopback, arm {arm.name}: {len(arm.tags.ids)} tags per capture in a camera "
        f"frame ({CAMERA[:3, 3].tolist()} m away), {args.noise * 1e3:g} mm noise, {args.rate:g} captures/s"
    )
    rows = [run_subject(args, arm, caps, "relay")]
    rows += [run_subject(args, arm, caps, f"fit_node:{t}") for t in args.tracking]
    print(f"{'':34s} {'answered':>9s} {'p50 [ms]':>9s} {'p99 [ms]':>9s}")
    for r in rows:
        print(f"{r.label:34s} {r.answered_pct:8.1f}% {r.p50:9.3f} {r.p99:9.3f}")
    for r in rows[1:]:
        met = r.answered_pct >= 99 and r.p50 <= 5.0
        print(
            f"  {r.label}: p50 - relay p50 = {r.p50 - rows[0].p50:.2f} ms "
            f"(target >= 99 % answered, p50 <= 5 ms: {'met' if met else 'NOT met'})"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
