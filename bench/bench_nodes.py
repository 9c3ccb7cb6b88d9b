"""Benchmark of model_node over DDS on loopback (not a test): figures and ratios, no pass/fail.

    source env.sh && python bench/bench_nodes.py [--rates 1000 100] [--outputs twist state]
        [--seconds 10] [--domain 97] [--arm config/arms/helical_50mm.yaml] [--sync-tolerance 0.001]
        [--executors events single] [--gravity GX GY GZ] [--walk PA]

For each rate, the bench publishes one set of sensor_msgs/FluidPressure per tick on
``regulators/<actuator>/pressure`` (absolute Pa, random gauges inside the muscle's range),
every message of a set carrying the set's one stamp, taken just before its first message is
sent (as regulator_sim stamps its ticks), to one subject at a time, started in its own process
on ROS_DOMAIN_ID ``--domain`` with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST:

- the baseline, a plain hand-written rclpy relay with no model at all: it subscribes the same
  three topics and publishes one TwistStamped per complete stamp (SingleThreadedExecutor);
- then model_node, once per output timed (``--outputs``: equilibrium/twist, equilibrium/state)
  and per executor (``--executors``; default: the node's own).

The subjects run back to back, not together: on 2 cores they would mostly measure each other.
Each meets the same bench and the same sets, and the bench times one stream per run. For each
set sent after the warm-up it records whether an answer came and its latency: receipt in the
bench's callback minus the set's stamp (same clock, same machine).

Also printed: the core compute per set in this process (what model_node computes per set,
without messages). Ctrl-C stops a run early; the child processes are always stopped.

(Over 400 lines: the relay, the subjects' runs and the figures of one bench belong together.)
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
NUM_SAMPLES = 20  # model_node's default num_samples
RELAY_TOPIC = "bench/relay_twist"

# model_node started under another executor than its own default (for --executors).
_MODEL_NODE_WITH = """
import sys
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from cctm_model.ros.model_node import ModelNode
from cctm_model.ros.runtime import run_node
executors = {"single": SingleThreadedExecutor, "events": EventsExecutor}
sys.exit(run_node(ModelNode, executor_class=executors[sys.argv[1]]))
"""


def ros_env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def stop_process(proc: subprocess.Popen, timeout: float = 5.0) -> None:
    """SIGINT (a clean ROS shutdown), then SIGKILL if it has not exited after ``timeout`` s."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


# --- the relay process (the baseline) ------------------------------------------------------


def relay_main(actuators: list[str]) -> int:
    """Child mode: subscribe regulators/<a>/pressure of every actuator, publish one
    TwistStamped (the set's stamp, zero twist) on RELAY_TOPIC per stamp all of them sent."""
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from sensor_msgs.msg import FluidPressure

    signal.signal(signal.SIGINT, signal.default_int_handler)
    rclpy.init()
    node = rclpy.create_node("bench_relay", start_parameter_services=False)
    pub = node.create_publisher(TwistStamped, RELAY_TOPIC, 10)
    seen: dict[tuple[int, int], int] = {}
    n = len(actuators)

    def on_pressure(msg):
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        count = seen.get(key, 0) + 1
        if count < n:
            seen[key] = count
            return
        seen.pop(key, None)
        out = TwistStamped()
        out.header.stamp = msg.header.stamp
        pub.publish(out)

    from cctm_model.topics import PRESSURE, regulator_topics

    for topic in regulator_topics(actuators, PRESSURE):
        node.create_subscription(FluidPressure, topic, on_pressure, 10)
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


# --- the run -------------------------------------------------------------------------------


def time_compute(arm, gauges: np.ndarray) -> list[int]:
    """Per set [ns]: what model_node computes for one set at full rate (lengths, twist, shape,
    tip pose), without building or publishing messages."""
    out = []
    for p in gauges:
        t0 = time.perf_counter_ns()
        lengths = arm.free_lengths(p)
        xi = arm.twist_from_lengths(lengths)
        arm.shape(xi)
        arm.tip_pose(xi)
        out.append(time.perf_counter_ns() - t0)
    return out


def time_loaded(arm, gauges: np.ndarray, gravity) -> tuple[list[int], list[int]]:
    """Per set [ns]: model_node's loaded computation (an EquilibriumTracker, set up once), and
    arm.equilibrium warm-started from the previous set's solution (what model_node ran before)."""
    from cctm_model.arm import EquilibriumTracker

    tracker = EquilibriumTracker(arm, gravity=gravity, num=NUM_SAMPLES)
    tracked, general, previous = [], [], None
    arm.equilibrium(gauges[0], gravity=gravity)  # the compiled solver loaded
    for p in gauges:  # interleaved: a busy moment of the machine hits both
        t0 = time.perf_counter_ns()
        tracker.equilibrium(p)
        t1 = time.perf_counter_ns()
        eq = arm.equilibrium(p, gravity=gravity, num=NUM_SAMPLES, initial=previous)
        general.append(time.perf_counter_ns() - t1)
        tracked.append(t1 - t0)
        previous = eq.solution
    return tracked, general


@dataclass
class Figures:
    label: str
    answered: int
    sent: int
    p50: float  # [ms]
    p99: float  # [ms]

    @classmethod
    def of(cls, label: str, latencies: dict[int, int], stamps: list[int]) -> "Figures":
        lat = np.array([latencies[t] for t in stamps if t in latencies], dtype=float) * 1e-6
        if lat.size == 0:
            return cls(label, 0, len(stamps), float("nan"), float("nan"))
        return cls(label, lat.size, len(stamps), float(np.median(lat)), float(np.quantile(lat, 0.99)))

    @property
    def answered_pct(self) -> float:
        return 100.0 * self.answered / max(self.sent, 1)


def wait_for(executor, cond, timeout: float, what: str, procs=()) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        for name, proc in procs:
            if proc.poll() is not None:
                raise RuntimeError(f"{name} exited with code {proc.returncode} while waiting for {what}")
        if time.monotonic() > deadline:
            raise RuntimeError(f"timed out after {timeout:.0f} s waiting for {what}")
        executor.spin_once(timeout_sec=0.05)


def pressure_sets(arm, count: int, walk: float | None, rng) -> np.ndarray:
    """(count, n) gauge pressures [Pa]: independent uniform draws over the muscle's range, or
    with ``walk`` [Pa] a random walk of that step (one set to the next, clipped to the range),
    what a regulator stream sampled at 1 kHz looks like (a 1 MPa/s slew is 1 kPa per set)."""
    lo, hi = arm.pressure_limits
    if walk is None:
        return rng.uniform(lo, hi, size=(count, arm.n_actuators))
    out = np.empty((count, arm.n_actuators))
    p = rng.uniform(lo, hi, size=arm.n_actuators)
    for k in range(count):
        p = np.clip(p + rng.normal(0.0, walk, size=p.size), lo, hi)
        out[k] = p
    return out


def run_subject(args, arm, rate: float, subject: str, logs: Path, output: str = "twist") -> Figures:
    """One timed run at ``rate``: the bench against ``subject`` alone ("relay", or "model_node"
    with its own executor, or "model_node:single" / "model_node:events"), timing one output
    stream (model_node's ``output``, "twist" or "state"; the relay has one)."""
    import rclpy
    from rclpy.experimental import EventsExecutor

    total = max(1, int(round(rate * args.seconds)))
    warmup = max(1, int(round(rate * args.warmup)))
    gauges = pressure_sets(arm, warmup + total, args.walk, np.random.default_rng(0))

    env = ros_env(args.domain)
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    cmd = subject_command(args, arm, subject)
    tag = f"{subject.replace(':', '_')}{'' if subject == 'relay' else '_' + output}_{rate:g}hz"
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=args.domain)
    proc = node = None
    streams: dict[str, dict[int, int]] = {}  # topic -> {stamp: receipt time} [ns]
    try:
        with open(logs / f"{tag}.log", "w") as log:
            proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
        node = rclpy.create_node("bench_nodes", context=context, start_parameter_services=False)
        # The bench's own receiving is the same for every subject; the events executor keeps it light.
        executor = EventsExecutor(context=context)
        executor.add_node(node)
        outputs = output_streams(subject, output)
        pubs = connect(node, executor, arm, outputs, streams, subject, proc)
        counted, achieved = send_sets(executor, pubs, gauges, warmup, rate, tag)
    finally:
        if proc is not None:
            stop_process(proc)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
    who = (
        "plain rclpy relay"
        if subject == "relay"
        else "model_node" + (f" ({subject.partition(':')[2]} executor)" if ":" in subject else "")
    )
    print(f"  {who}: {achieved:.1f} sets/s achieved; exit code {proc.returncode}", file=sys.stderr)
    topic = outputs[0][0]
    return Figures.of(f"{who}: {topic}", {t: rx - t for t, rx in streams[topic].items()}, counted)


def connect(node, executor, arm, outputs, streams: dict, subject: str, proc) -> list:
    """The pressure publishers, and subscriptions that time ``outputs`` into ``streams``
    ({topic: {stamp: receipt time}} [ns]), once ``subject`` has matched them all; -> the
    publishers."""
    from sensor_msgs.msg import FluidPressure

    from cctm_model.topics import PRESSURE, regulator_topics, stamp_to_ns

    pubs = [
        node.create_publisher(FluidPressure, t, 10) for t in regulator_topics(arm.actuator_names, PRESSURE)
    ]

    def timed(into):
        def cb(msg):
            into[stamp_to_ns(msg.header.stamp)] = time.time_ns()

        return cb

    subs = [
        node.create_subscription(msgtype, topic, timed(streams.setdefault(topic, {})), 100)
        for topic, msgtype in outputs
    ]
    wait_for(
        executor,
        lambda: (
            all(p.get_subscription_count() > 0 for p in pubs)
            and all(s.get_publisher_count() > 0 for s in subs)
        ),
        30,
        f"{subject} to match",
        [(subject, proc)],
    )
    return pubs


def subject_command(args, arm, subject: str) -> list[str]:
    """The command line of ``subject`` (see run_subject)."""
    if subject == "relay":
        return [sys.executable, __file__, "--relay", *arm.actuator_names]
    node_params = ["--ros-args", "-p", f"arm_config:={Path(args.arm).resolve()}"]
    if args.sync_tolerance is not None:
        node_params += ["-p", f"sync_tolerance:={args.sync_tolerance!r}"]
    if args.gravity is not None:
        node_params += ["-p", f"gravity:={list(args.gravity)!r}"]
    executor_name = subject.partition(":")[2]
    if executor_name:
        return [sys.executable, "-c", _MODEL_NODE_WITH, executor_name, *node_params]
    return [str(ROOT / "install" / "cctm_model" / "lib" / "cctm_model" / "model_node"), *node_params]


def output_streams(subject: str, output: str) -> list[tuple[str, type]]:
    """[(topic, message type)] timed in a run: one stream per run, as from the relay (a
    second one would load the bench's receiving)."""
    from geometry_msgs.msg import TwistStamped

    from cctm_model.topics import EQUILIBRIUM_STATE, EQUILIBRIUM_TWIST
    from cctm_msgs.msg import EquilibriumState

    if subject == "relay":
        return [(RELAY_TOPIC, TwistStamped)]
    return [
        {"twist": (EQUILIBRIUM_TWIST, TwistStamped), "state": (EQUILIBRIUM_STATE, EquilibriumState)}[output]
    ]


def send_sets(
    executor, pubs, gauges: np.ndarray, warmup: int, rate: float, tag: str
) -> tuple[list[int], float]:
    """Publish one set of pressures (gauges[k], one stamp) per tick at ``rate``, spinning
    between ticks, then drain for 1 s; -> (the stamps [ns] of the sets after the first
    ``warmup``, the rate of those sets achieved [1/s])."""
    from sensor_msgs.msg import FluidPressure
    from tqdm import tqdm

    from cctm_model.topics import absolute_from_gauge, ns_to_sec_nanosec

    total = len(gauges) - warmup
    counted: list[int] = []
    msgs = [FluidPressure(variance=0.0) for _ in pubs]
    period = 1.0 / rate
    bar = tqdm(total=total, desc=f"{tag}: sets", unit="set", file=sys.stderr, leave=False)
    next_t = time.monotonic()
    t_first = t_last = None
    for k in range(warmup + total):
        while (now := time.monotonic()) < next_t:
            executor.spin_once(timeout_sec=next_t - now)
        t_set = time.time_ns()
        sec, nanosec = ns_to_sec_nanosec(t_set)
        for pub, msg, p in zip(pubs, msgs, gauges[k]):
            msg.fluid_pressure = absolute_from_gauge(float(p))
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
            pub.publish(msg)
        if k >= warmup:
            counted.append(t_set)
            bar.update(1)
            t_first = t_first or now
            t_last = now
        # a fixed schedule; after a stall, resume from now instead of bursting to catch up
        next_t = max(next_t + period, time.monotonic() - period)
    bar.close()
    drain = time.monotonic() + 1.0
    while time.monotonic() < drain:
        executor.spin_once(timeout_sec=0.05)
    achieved = (total - 1) / (t_last - t_first) if total > 1 and t_last > t_first else float("nan")
    return counted, achieved


def print_figures(rate: float, relay: Figures, rows: list[Figures], target: float = 1.2) -> None:
    """The table, and each subject against ``target`` x the relay's p50 (1.2 unloaded; 2 with
    gravity, issue 20) with >= 99 % of the sets answered."""
    print(f"\n{rate:g} sets/s, {relay.sent} sets counted after the warm-up")
    print(f"{'':56s} {'answered':>9s} {'p50 [ms]':>9s} {'p99 [ms]':>9s}")
    for r in [relay, *rows]:
        print(f"{r.label:56s} {r.answered_pct:8.1f}% {r.p50:9.3f} {r.p99:9.3f}")
    for r in rows:
        met = r.p50 <= target * relay.p50 and r.answered_pct >= 99
        print(
            f"  {r.label}: p50 / relay p50 = {r.p50 / relay.p50:5.2f}x "
            f"(target <= {target:g}x with >= 99 % answered: {'met' if met else 'NOT met'})"
        )


def run(args) -> int:
    from cctm_model import ArmModel

    arm = ArmModel.from_yaml(args.arm)
    if not (ROOT / "install" / "cctm_model" / "lib" / "cctm_model" / "model_node").exists():
        print("model_node is not installed: run make build", file=sys.stderr)
        return 2
    gauges = pressure_sets(arm, 3000, args.walk, np.random.default_rng(1))
    time_compute(arm, gauges[:200])  # warm numpy up
    compute = np.array(time_compute(arm, gauges)) * 1e-3
    rmw = os.environ.get("RMW_IMPLEMENTATION") or "rmw_fastrtps_cpp (default)"
    print(
        f"model_node over DDS, loopback ({rmw}), arm {arm.name} ({arm.n_actuators} actuators), "
        f"{os.cpu_count()} CPUs; latency = set stamp -> receipt in the bench"
    )
    print(
        f"core compute per set, in-process (lengths, twist, shape, tip pose): "
        f"p50 {np.median(compute):.1f} us, p99 {np.quantile(compute, 0.99):.1f} us (target <= 50 us)"
    )
    if args.gravity is not None:
        tracked, general = (np.array(t) * 1e-3 for t in time_loaded(arm, gauges[:1000], args.gravity))
        print(
            f"loaded core compute per set, in-process (gravity {list(args.gravity)}, each set warm-started "
            f"from the previous one; pressure sets: "
            f"{'independent draws' if args.walk is None else f'a walk of {args.walk:g} Pa'}):\n"
            f"  EquilibriumTracker (model_node): p50 {np.median(tracked):.1f} us, "
            f"p99 {np.quantile(tracked, 0.99):.1f} us\n"
            f"  arm.equilibrium(initial=previous) (before): p50 {np.median(general):.1f} us, "
            f"p99 {np.quantile(general, 0.99):.1f} us (ratio {np.median(tracked) / np.median(general):.2f})"
        )
    logs = Path(tempfile.mkdtemp(prefix="bench_nodes_"))
    print(f"logs of model_node and the relay: {logs}", file=sys.stderr)
    subjects = [f"model_node:{e}" for e in args.executors] if args.executors else ["model_node"]
    for rate in args.rates:
        # One subject at a time on this 2-core machine: run together, they would mostly measure
        # each other; back to back, each meets the same bench and the same sets.
        relay = run_subject(args, arm, rate, "relay", logs)
        rows = [
            run_subject(args, arm, rate, subject, logs, output)
            for subject in subjects
            for output in args.outputs
        ]
        print_figures(rate, relay, rows, 1.2 if args.gravity is None else 2.0)
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--rates", type=float, nargs="+", default=[1000.0, 100.0], help="pressure sets per second [Hz]"
    )
    ap.add_argument("--seconds", type=float, default=10.0, help="measured duration of each run [s]")
    ap.add_argument("--warmup", type=float, default=1.0, help="sets sent first and not counted [s]")
    ap.add_argument("--domain", type=int, default=97, help="ROS_DOMAIN_ID of the runs")
    ap.add_argument(
        "--outputs",
        nargs="+",
        choices=("twist", "state"),
        default=["twist", "state"],
        help="model_node outputs to time, one run each (default: both)",
    )
    ap.add_argument(
        "--gravity",
        type=float,
        nargs=3,
        metavar=("GX", "GY", "GZ"),
        help="run model_node with this gravity [m/s^2, base frame]: the loaded equilibrium per set",
    )
    ap.add_argument(
        "--walk",
        type=float,
        metavar="PA",
        help="pressure sets as a random walk of this step [Pa] (a regulator stream; e.g. 1000 at 1 kHz "
        "is a 1 MPa/s slew) instead of independent draws over the range: what a warm start meets",
    )
    ap.add_argument(
        "--sync-tolerance", type=float, metavar="S", help="run model_node with sync_tolerance S [s]"
    )
    ap.add_argument(
        "--executors",
        nargs="+",
        choices=("single", "events"),
        help="run model_node under these executors instead of its own default",
    )
    ap.add_argument("--arm", default=str(ROOT / "config" / "arms" / "helical_50mm.yaml"), help="arm YAML")
    ap.add_argument("--relay", nargs="+", metavar="ACTUATOR", help=argparse.SUPPRESS)  # child mode
    args = ap.parse_args()
    if args.relay:
        return relay_main(args.relay)
    if not all(r > 0 for r in args.rates) or not args.seconds > 0:
        ap.error("--rates and --seconds must be > 0")

    def on_sigterm(_signum, _frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_sigterm)  # the subprocesses are stopped on the way out
    try:
        return run(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except RuntimeError as exc:
        print(f"bench failed: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
