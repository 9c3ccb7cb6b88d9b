"""Benchmark of model_node over DDS on loopback (not a test): figures, no pass/fail.

    source env.sh && python bench/bench_nodes.py [--rate 100] [--seconds 10] [--domain 97]
                                                 [--arm config/arms/helical_50mm.yaml] [--sync-tolerance 0.001]

Starts the installed ``model_node`` (``-p arm_config:=<arm>``) in its own process on its own
ROS_DOMAIN_ID with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, then publishes, at ``--rate`` Hz
for ``--seconds`` s, one set of sensor_msgs/FluidPressure per tick on
``regulators/<actuator>/pressure`` (absolute Pa = gauge + 101325, random gauges inside the
muscle's range, each header stamped with its send time). For every ``equilibrium/state``
received, latency = receive time (in the bench's callback) - header.stamp, which model_node
copies from the newest input it used: normally the set's last message, so the figure runs
from the last pressure of a set being sent to the state being delivered (after a message is
overtaken by the next set's message on another topic, model_node completes its sets one
message early; the bench counts those states and times them from that newer message).
With ``--sync-tolerance S`` every message of a set carries the set's one stamp and
model_node runs with ``sync_tolerance`` S, so it publishes only unmixed sets; the run then
shows how many sets that costs. Same clock (CLOCK_REALTIME), same machine. Ctrl-C (or SIGTERM) stops the run early;
model_node and the relay are always stopped (SIGINT, then SIGKILL after 5 s).

Baselines measured in the same run, to split the node's latency into transport, compute and
rclpy overhead:

- core compute per set, in this process: what model_node calls for each set
  (``free_lengths``, ``twist_from_lengths``, ``backbone_poses(num=20)``, ``shape``,
  ``actuator_centerlines``), without building or publishing messages;
- one DDS hop of FluidPressure, bench -> bench (a second subscriber in this process on its own
  topic; Fast DDS may hand same-process samples over without the network stack);
- one DDS hop of FluidPressure, bench -> a relay process (a plain rclpy node started by this
  script that measures the latency in its callback), i.e. the hop into model_node;
- relay round trip: that relay republishes the message unchanged and the bench times its
  return, i.e. two hops plus a Python node's take/callback/publish with no work in between,
  the node's latency minus compute and message building.

The pings ride along with the pressure sets (one per tick) so all figures share the load.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ATM = 101325.0  # [Pa] standard atmosphere: absolute = gauge + ATM (model_node's default)
NUM_SAMPLES = 20  # model_node's default num_samples


def ros_env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def stats_ms(lat_ns) -> tuple[int, float, float, float]:
    """(count, median, p95, max) in ms of latencies in ns."""
    a = np.asarray(lat_ns, dtype=float) * 1e-6
    if a.size == 0:
        return 0, float("nan"), float("nan"), float("nan")
    return a.size, float(np.median(a)), float(np.quantile(a, 0.95)), float(a.max())


def stop_process(proc: subprocess.Popen, timeout: float = 5.0) -> None:
    """SIGINT (a clean ROS shutdown), then SIGKILL if it has not exited after ``timeout`` s."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


# --- the relay process ---------------------------------------------------------------------


def relay_main(out_path: str) -> int:
    """Child mode: bench/ping -> latency noted -> bench/pong (the same message, unchanged).
    On SIGINT writes [[stamp, latency], ...] [ns] as JSON to ``out_path`` and exits 0."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from sensor_msgs.msg import FluidPressure

    # Default Ctrl-C even when started with SIGINT ignored (from a background job, say).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    rclpy.init()
    node = rclpy.create_node("bench_relay", start_parameter_services=False)
    lat = []
    pong = node.create_publisher(FluidPressure, "bench/pong", 10)

    def on_ping(msg):
        now = time.time_ns()
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        lat.append((stamp, now - stamp))
        pong.publish(msg)

    node.create_subscription(FluidPressure, "bench/ping", on_ping, 10)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        Path(out_path).write_text(json.dumps(lat))
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# --- baselines -----------------------------------------------------------------------------


def time_compute(arm, gauges: np.ndarray) -> list[int]:
    """Per set [ns]: the core calls model_node makes for one set of gauge pressures."""
    out = []
    for p in gauges:
        t0 = time.perf_counter_ns()
        lengths = arm.free_lengths(p)
        xi = arm.twist_from_lengths(lengths)
        arm.backbone_poses(xi, NUM_SAMPLES)
        arm.shape(xi)
        arm.actuator_centerlines(xi, NUM_SAMPLES)
        out.append(time.perf_counter_ns() - t0)
    return out


# --- the run -------------------------------------------------------------------------------


def stamp_now(header) -> int:
    t = time.time_ns()
    header.stamp.sec, header.stamp.nanosec = divmod(t, 1_000_000_000)
    return t


def stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def wait_for(executor, cond, timeout: float, what: str, procs=()) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        for name, proc in procs:
            if proc.poll() is not None:
                raise RuntimeError(f"{name} exited with code {proc.returncode} while waiting for {what}")
        if time.monotonic() > deadline:
            raise RuntimeError(f"timed out after {timeout:.0f} s waiting for {what}")
        executor.spin_once(timeout_sec=0.05)


def run(args) -> int:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import FluidPressure
    from tqdm import tqdm

    from cctm_model import ArmModel
    from cctm_msgs.msg import EquilibriumState

    arm_path = Path(args.arm).resolve()
    arm = ArmModel.from_yaml(arm_path)
    node_exe = ROOT / "install" / "cctm_model" / "lib" / "cctm_model" / "model_node"
    if not node_exe.exists():
        print(f"{node_exe} is not installed: run make build", file=sys.stderr)
        return 2
    total = max(1, int(round(args.rate * args.seconds)))
    warmup = max(1, int(round(args.rate * args.warmup)))
    rng = np.random.default_rng(0)
    lo, hi = arm.pressure_limits
    gauges = rng.uniform(lo, hi, size=(warmup + total, arm.n_actuators))

    # (a) core compute, in this process, on the same pressures (a first pass warms numpy up)
    time_compute(arm, gauges[:50])
    compute_ns = time_compute(arm, gauges[warmup:])

    env = ros_env(args.domain)
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    os.environ.pop("ROS_STATIC_PEERS", None)
    tmp = Path(tempfile.mkdtemp(prefix="bench_nodes_"))
    print(f"logs of model_node and the relay: {tmp}", file=sys.stderr)
    relay_out = tmp / "relay.json"
    node_log = open(tmp / "model_node.log", "w")
    relay_log = open(tmp / "relay.log", "w")
    procs = []
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=args.domain)
    node = executor = None
    try:
        node_params = ["-p", f"arm_config:={arm_path}"]
        if args.sync_tolerance is not None:
            node_params += ["-p", f"sync_tolerance:={args.sync_tolerance!r}"]
        model = subprocess.Popen([str(node_exe), "--ros-args", *node_params],
                                 env=env, stdout=node_log, stderr=subprocess.STDOUT)
        procs.append(("model_node", model))
        relay = subprocess.Popen([sys.executable, __file__, "--relay", str(relay_out)],
                                 env=env, stdout=relay_log, stderr=subprocess.STDOUT)
        procs.append(("relay", relay))

        node = rclpy.create_node("bench_nodes", context=context, start_parameter_services=False)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        pubs = [node.create_publisher(FluidPressure, f"regulators/{a}/pressure", 10) for a in arm.actuator_names]
        ping = node.create_publisher(FluidPressure, "bench/ping", 10)
        count_from = [None]  # stamp [ns] of the first counted set: warm-up replies are not counted
        sent: dict[int, int] = {}  # stamp [ns] of every counted pressure message -> its place in its set
        in_phase = [0]  # states stamped by the last message of a set
        node_lat, pong_lat, local_lat = [], [], []

        def on_state(msg):
            now = time.time_ns()
            t = stamp_ns(msg.header)
            if t in sent:
                node_lat.append(now - t)
                in_phase[0] += sent[t] == len(pubs) - 1

        def timed(into):
            def cb(msg):
                now = time.time_ns()
                t = stamp_ns(msg.header)
                if count_from[0] is not None and t >= count_from[0]:
                    into.append(now - t)
            return cb

        state_sub = node.create_subscription(EquilibriumState, "equilibrium/state", on_state, 10)
        pong_sub = node.create_subscription(FluidPressure, "bench/pong", timed(pong_lat), 10)
        local_sub = node.create_subscription(FluidPressure, "bench/ping", timed(local_lat), 10)

        wait_for(executor, lambda: all(p.get_subscription_count() > 0 for p in pubs) and state_sub.get_publisher_count() > 0,
                 30, "model_node to match", procs)
        # 2 subscribers on ping: the relay and our own local one
        wait_for(executor, lambda: ping.get_subscription_count() >= 2 and pong_sub.get_publisher_count() > 0,
                 30, "the relay to match", procs)
        wait_for(executor, lambda: local_sub.get_publisher_count() > 0, 10, "the local subscriber to match")

        msgs = [FluidPressure(variance=0.0) for _ in arm.actuator_names]
        ping_msg = FluidPressure(fluid_pressure=ATM, variance=0.0)
        period = 1.0 / args.rate
        bar = tqdm(total=total, desc=f"sets at {args.rate:g} Hz", unit="set", file=sys.stderr, leave=False)
        k = 0
        t_first = t_last = None
        next_t = time.monotonic()
        while k < warmup + total:
            now = time.monotonic()
            if now < next_t:
                executor.spin_once(timeout_sec=next_t - now)
                continue
            if k == warmup:
                count_from[0] = time.time_ns()
                t_first = now
            t_set = time.time_ns()  # --sync-tolerance: one stamp for the whole set, as regulator_sim does
            for j, (pub, msg, p) in enumerate(zip(pubs, msgs, gauges[k])):
                msg.fluid_pressure = float(p) + ATM
                if args.sync_tolerance is None:
                    t = stamp_now(msg.header)
                else:
                    t = t_set
                    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 1_000_000_000)
                if count_from[0] is not None:
                    sent[t] = j
                pub.publish(msg)
            if count_from[0] is not None:
                bar.update(1)
            stamp_now(ping_msg.header)
            ping.publish(ping_msg)
            t_last = time.monotonic()
            k += 1
            # a fixed schedule; after a stall, resume from now instead of bursting to catch up
            next_t = max(next_t + period, t_last - period)
        bar.close()
        drain = time.monotonic() + 1.0
        while time.monotonic() < drain:
            executor.spin_once(timeout_sec=0.05)
        stop_process(relay)
        try:
            relay_lat = [lat for t, lat in json.loads(relay_out.read_text()) if t >= count_from[0]]
        except (OSError, ValueError) as exc:
            print(f"warning: no latencies from the relay ({exc}); see {relay_log.name}", file=sys.stderr)
            relay_lat = []
    finally:
        for _name, proc in reversed(procs):
            stop_process(proc)
        node_log.close()
        relay_log.close()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
    rc = model.returncode

    sent_rate = (total - 1) / (t_last - t_first) if total > 1 and t_last > t_first else float("nan")
    rmw = os.environ.get("RMW_IMPLEMENTATION") or "rmw_fastrtps_cpp (default)"
    print(f"model_node end-to-end latency over DDS, loopback ({rmw}), {arm.name}, {arm.n_actuators} actuators")
    print(f"sets sent: {total} after {warmup} warm-up, {args.rate:g} Hz requested, {sent_rate:.1f} Hz achieved; "
          f"equilibrium/state received: {len(node_lat)} ({total - len(node_lat)} missing); model_node exit code {rc}")
    if args.sync_tolerance is not None:
        print(f"  sync_tolerance {args.sync_tolerance:g} s, one stamp per set: a missing state is a set that model_node "
              "refused as mixed (one of its messages overtaken by the next set's), or a lost one; latency runs from "
              "the set's stamp, taken just before its first message is sent")
    if len(node_lat) > in_phase[0]:
        # A message of one actuator overtaken by the next set's message of another: from then on
        # model_node completes its sets one message early (a mix of two sets) until the next slip.
        print(f"  {len(node_lat) - in_phase[0]} states were stamped by a set's first messages, not its last "
              "(inputs reordered across topics): their latency runs from that newer message")
    rows = [
        ("model_node: " + ("last pressure sent" if args.sync_tolerance is None else "set stamped") + " -> state received", node_lat),
        ("core compute per set (in-process, no messages)", compute_ns),
        ("one hop bench -> bench (same process)", local_lat),
        ("one hop bench -> relay process", relay_lat),
        ("relay round trip (2 hops + plain rclpy node)", pong_lat),
    ]
    print(f"{'':52s} {'count':>6s} {'median':>8s} {'p95':>8s} {'max':>8s}  [ms]")
    figures = {}
    for label, lat in rows:
        n, med, p95, mx = stats_ms(lat)
        figures[label] = med
        print(f"{label:52s} {n:6d} {med:8.3f} {p95:8.3f} {mx:8.3f}")
    node_med = figures[rows[0][0]]
    compute_med = figures[rows[1][0]]
    hop_med = figures[rows[3][0]]
    relay_med = figures[rows[4][0]]
    print("medians:")
    print(f"  model_node / one hop (to a process)   = {node_med / hop_med:6.1f}x")
    print(f"  model_node / relay round trip         = {node_med / relay_med:6.1f}x")
    print(f"  transport, 2 hops                     ~ {2 * hop_med:7.3f} ms ({100 * 2 * hop_med / node_med:4.0f} %)")
    print(f"  core compute                          ~ {compute_med:7.3f} ms ({100 * compute_med / node_med:4.0f} %)")
    rest = node_med - 2 * hop_med - compute_med
    print(f"  rest: rclpy take/publish, checks, message building (4 outputs)"
          f" ~ {rest:7.3f} ms ({100 * rest / node_med:4.0f} %)")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=100.0, help="pressure sets per second [Hz]")
    ap.add_argument("--seconds", type=float, default=10.0, help="measured duration [s]")
    ap.add_argument("--warmup", type=float, default=1.0, help="sets sent first and not counted [s]")
    ap.add_argument("--domain", type=int, default=97, help="ROS_DOMAIN_ID of the run")
    ap.add_argument("--sync-tolerance", type=float, metavar="S",
                    help="stamp each set once and run model_node with sync_tolerance S [s] (default: per-message stamps, sync off)")
    ap.add_argument("--arm", default=str(ROOT / "config" / "arms" / "helical_50mm.yaml"), help="arm YAML")
    ap.add_argument("--relay", metavar="OUT", help=argparse.SUPPRESS)  # child mode
    args = ap.parse_args()
    if args.relay:
        return relay_main(args.relay)
    if not args.rate > 0 or not args.seconds > 0:
        ap.error("--rate and --seconds must be > 0")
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
