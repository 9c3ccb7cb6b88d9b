"""Benchmark of inverse_node's loaded model over DDS on loopback (not a test): requests per
second answered and their latency, loaded against unloaded in the same run; no pass/fail.

    source env.sh && python bench/bench_inverse_node.py [--rate 100] [--seconds 10]
        [--gravity GX GY GZ] [--arm config/arms/spatial_50mm.yaml] [--domain 96]

inverse_node is started in its own process (ROS_DOMAIN_ID ``--domain``,
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), once with ``use_loaded_model`` and ``gravity`` (each
request a Gauss-Newton over loaded solves, cctm_model.inverse.solve_pressures_loaded) and once
with the unloaded model, and asked ``solve_pressures`` (cctm_msgs/SolvePressures) at a fixed
rate for ``--seconds``: the unloaded twists of random pressures, so under gravity every target
is out of reach (the least-squares case, the expensive one). Latency: the response's receipt
minus the request's sending, in this process. A request not answered within 1 s of the last
one sent counts as unanswered.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from bench_nodes import ros_env, stop_process, wait_for

ROOT = Path(__file__).resolve().parents[1]


def run_subject(args, arm, targets: np.ndarray, loaded: bool) -> tuple[float, float, float, float]:
    """One run: (answered %, answered per second, p50 [ms], p99 [ms])."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from cctm_model.ros.convert import twist_to_msg
    from cctm_model.topics import SOLVE_PRESSURES
    from cctm_msgs.srv import SolvePressures

    env = ros_env(args.domain)
    node_params = ["--ros-args", "-p", f"arm_config:={Path(args.arm).resolve()}"]
    if loaded:
        node_params += ["-p", "use_loaded_model:=true", "-p", f"gravity:={list(args.gravity)!r}"]
    exe = ROOT / "install" / "cctm_model" / "lib" / "cctm_model" / "inverse_node"
    proc = subprocess.Popen(
        [str(exe), *node_params], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=args.domain)
    node = rclpy.create_node("bench_inverse", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    sent: dict[int, int] = {}
    done: dict[int, int] = {}
    try:
        client = node.create_client(SolvePressures, SOLVE_PRESSURES)
        wait_for(executor, client.service_is_ready, 30, "inverse_node's service", [("inverse_node", proc)])
        # one request first: the compiled solver loaded, the DDS path warm
        future = client.call_async(SolvePressures.Request(desired_twist=twist_to_msg(targets[0])))
        wait_for(executor, future.done, 30, "the first answer", [("inverse_node", proc)])
        period = 1.0 / args.rate
        count = int(args.seconds * args.rate)
        next_t = time.monotonic()
        futures = []
        for k in range(count):
            while time.monotonic() < next_t:
                executor.spin_once(timeout_sec=max(0.0, min(next_t - time.monotonic(), 0.002)))
            request = SolvePressures.Request(desired_twist=twist_to_msg(targets[1 + k % (len(targets) - 1)]))
            sent[k] = time.perf_counter_ns()
            f = client.call_async(request)
            f.add_done_callback(lambda _f, k=k: done.setdefault(k, time.perf_counter_ns()))
            futures.append(f)
            next_t += period
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline and len(done) < count:
            executor.spin_once(timeout_sec=0.01)
    finally:
        stop_process(proc)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    lat = np.array([done[k] - sent[k] for k in done], dtype=float) * 1e-6
    answered = 100.0 * len(done) / max(len(sent), 1)
    span = (max(done.values()) - min(sent.values())) * 1e-9 if done else float("nan")
    if lat.size == 0:
        return answered, 0.0, float("nan"), float("nan")
    return answered, len(done) / span, float(np.median(lat)), float(np.quantile(lat, 0.99))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=100.0, help="requests per second [Hz]")
    ap.add_argument("--seconds", type=float, default=10.0, help="duration of each run [s]")
    ap.add_argument("--gravity", type=float, nargs=3, default=[0.0, 0.0, -9.81], metavar=("GX", "GY", "GZ"))
    ap.add_argument("--arm", default=str(ROOT / "config" / "arms" / "spatial_50mm.yaml"), help="arm YAML")
    ap.add_argument("--domain", type=int, default=96, help="ROS_DOMAIN_ID of the runs")
    args = ap.parse_args()
    if not (args.rate > 0 and args.seconds > 0):
        ap.error("--rate and --seconds must be > 0")
    from cctm_model import ArmModel

    arm = ArmModel.from_yaml(args.arm)
    lo, hi = arm.pressure_limits
    rng = np.random.default_rng(0)
    targets = arm.equilibrium_twist(
        rng.uniform(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo), (50, arm.n_actuators))
    )
    print(
        f"inverse_node over DDS, loopback, arm {arm.name}: solve_pressures at {args.rate:g} requests/s for "
        f"{args.seconds:g} s, targets out of reach under gravity {list(args.gravity)} m/s^2"
    )
    print(f"{'':34s} {'answered':>9s} {'answers/s':>10s} {'p50 [ms]':>9s} {'p99 [ms]':>9s}")
    rows = {}
    for loaded in (False, True):
        label = "use_loaded_model (gravity)" if loaded else "unloaded model (baseline)"
        rows[loaded] = run_subject(args, arm, targets, loaded)
        pct, per_s, p50, p99 = rows[loaded]
        print(f"{label:34s} {pct:8.1f}% {per_s:10.1f} {p50:9.2f} {p99:9.2f}")
    pct, per_s, p50, _ = rows[True]
    met = pct >= 99 and p50 < 1e3 / args.rate
    print(
        f"  loaded p50 / unloaded p50 = {p50 / rows[False][2]:.1f}x; at {args.rate:g} requests/s: "
        f"{'met' if met else 'NOT met'} (>= 99 % answered, p50 under the request period)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
