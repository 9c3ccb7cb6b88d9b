"""Soak of the live suite (a benchmark, not a test): figures, no pass/fail.

    make soak [MINUTES=10]
    source env.sh && python bench/soak.py [--minutes 10] [--arm config/arms/helical_50mm.yaml] [--no-record]

Brings the suite up with `bringup` (config/sim_realistic.yaml, with regulator_sim at 1 kHz: the
three regulators publish 3 x 1000 pressures/s into model_node) on this shell's ROS_DOMAIN_ID
(discovery on loopback) and keeps it busy for ``--minutes``: setpoints move slowly through the
muscles' range (10 Hz, each muscle its own period), so model_node computes a new shape for
every set and inverse_node, camera_sim and fit_node run as they would. Meanwhile it

- samples the resident memory (VmRSS, /proc/<pid>/status) of bringup and of every node
  process every 10 s;
- times equilibrium/twist: receipt in this process minus the stamp (the newest pressure
  stamp model_node used; regulator_sim stamps its ticks with the same clock), in the first
  and in the last minute, and counts the twists received there and regulator_sim's ticks
  (the pressures of the first muscle): on a busy machine regulator_sim does not reach
  1 kHz, and twists / ticks is the share of sets model_node answered.

At the end it stops bringup as Ctrl-C would, prints a table and appends the figures to
bench/RESULTS.md (``--no-record``: print only). What it shows is whether memory grows and
latency drifts over a long run; the figures depend on what else the machine is doing.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_nodes import ros_env  # noqa: E402  (bench/ has no package)

RATE = 1000.0  # [Hz] regulator_sim, hence pressure sets into model_node
RSS_PERIOD = 10.0  # [s]
WINDOW = 60.0  # [s] the first and the last minute
SETPOINT_RATE = 10.0  # [Hz]


def soak_params(tmp: Path, arm: Path) -> Path:
    """config/sim_realistic.yaml with regulator_sim at RATE, and its overlay for the arm."""
    params = yaml.safe_load((ROOT / "config" / "sim_realistic.yaml").read_text())
    params.setdefault("/**/regulator_sim", {}).setdefault("ros__parameters", {})["rate"] = RATE
    out = tmp / "soak.yaml"
    out.write_text(yaml.safe_dump(params, sort_keys=False))
    overlay = ROOT / "config" / "sim_realistic" / f"{arm.stem}.yaml"
    if overlay.is_file():  # bringup looks for it next to the file: <dir>/<stem>/<arm>.yaml
        (tmp / "soak").mkdir()
        shutil.copy(overlay, tmp / "soak" / overlay.name)
    return out


def rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return None


def node_processes(bringup_pid: int) -> dict[str, int]:
    """{name: pid} of bringup and its children (named by their executable)."""
    found = {"bringup": bringup_pid}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            if int(Path(f"/proc/{entry}/stat").read_text().rpartition(")")[2].split()[1]) != bringup_pid:
                continue
            argv = Path(f"/proc/{entry}/cmdline").read_bytes().split(b"\0")
        except (OSError, ValueError, IndexError):
            continue
        exe = argv[1] if "python" in Path(argv[0].decode()).name and len(argv) > 1 else argv[0]
        found[Path(exe.decode()).name] = int(entry)
    return found


class Twists:
    """Latencies [ns] of the twists received in the first and the last window, and counts."""

    def __init__(self, t0_ns: int, end_ns: int):
        self.t0, self.first_end, self.last_start = (
            t0_ns,
            t0_ns + int(WINDOW * 1e9),
            end_ns - int(WINDOW * 1e9),
        )
        self.first: list[int] = []
        self.last: list[int] = []
        self.total = 0
        # regulator ticks (pressures of the first actuator) in the first, the last window
        self.ticks = [0, 0]
        self.lock = threading.Lock()

    def on_pressure(self, _msg) -> None:
        now = time.time_ns()
        with self.lock:
            if self.t0 <= now < self.first_end:
                self.ticks[0] += 1
            elif now >= self.last_start:
                self.ticks[1] += 1

    def on_twist(self, msg) -> None:
        now = time.time_ns()
        latency = now - (msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
        with self.lock:
            self.total += 1
            if self.t0 <= now < self.first_end:
                self.first.append(latency)
            elif now >= self.last_start:
                self.last.append(latency)


def figures(latencies: list[int]) -> tuple[float, float, float]:
    """(twists per second over the window, p50 [ms], p99 [ms])"""
    if not latencies:
        return 0.0, float("nan"), float("nan")
    lat = np.array(latencies, dtype=float) * 1e-6
    return len(lat) / WINDOW, float(np.median(lat)), float(np.quantile(lat, 0.99))


def run(args) -> int:
    import rclpy
    from rclpy.experimental import EventsExecutor

    from cctm_model import ArmModel

    arm_path = Path(args.arm).resolve()
    arm = ArmModel.from_yaml(arm_path)
    seconds = args.minutes * 60.0
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    tmp = Path(tempfile.mkdtemp(prefix="soak_"))
    params = soak_params(tmp, arm_path)
    bringup = ROOT / "install" / "cctm_sim_driver" / "lib" / "cctm_sim_driver" / "bringup"
    cmd = [str(bringup), "--arm", str(arm_path), "--params-file", str(params), "--log-dir", str(tmp / "logs")]
    print(
        f"soak: {arm.name}, regulator_sim at {RATE:g} Hz ({arm.n_actuators} x {RATE / 1e3:g} kHz into "
        f"model_node), {args.minutes:g} min, ROS_DOMAIN_ID {domain}; logs in {tmp / 'logs'}",
        flush=True,
    )
    proc = subprocess.Popen(
        cmd,
        env=ros_env(domain),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True).start()
    context = rclpy.Context()
    node = None
    rss: dict[str, list[tuple[float, int]]] = {}
    try:
        if not wait_until_up(proc, lines):
            return 1
        rclpy.init(context=context, domain_id=domain)
        node = rclpy.create_node("soak", context=context, start_parameter_services=False)
        executor = EventsExecutor(context=context)
        executor.add_node(node)
        t0_mono = time.monotonic()
        t0 = time.time_ns()
        twists = Twists(t0, t0 + int(seconds * 1e9))
        drive(node, arm, twists, t0_mono)
        if not sample(executor, proc, lines, twists, rss, t0_mono, args.minutes):
            return 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        stop_bringup(proc)
    stopped = next(
        (line.strip() for line in lines if "stopped (" in line), f"bringup exit code {proc.returncode}"
    )
    report = format_report(arm.name, args.minutes, rss, twists, stopped)
    print(report)
    if args.record:
        record(report)
        print(f"soak: appended to {ROOT / 'bench' / 'RESULTS.md'}")
    return 0


def wait_until_up(proc: subprocess.Popen, lines: list[str], timeout: float = 120) -> bool:
    """Whether bringup said "all nodes up" within ``timeout`` s (else it says what it printed)."""
    deadline = time.monotonic() + timeout
    while not any("all nodes up" in line for line in lines):
        if proc.poll() is not None or time.monotonic() > deadline:
            print("soak: the suite did not come up:\n" + "".join(lines), file=sys.stderr)
            return False
        time.sleep(0.1)
    return True


def drive(node, arm, twists: Twists, t0_mono: float) -> None:
    """Subscribe ``twists`` to equilibrium/twist and the first regulator's pressures, and
    command setpoints at SETPOINT_RATE moving slowly through the muscles' range."""
    from geometry_msgs.msg import TwistStamped
    from sensor_msgs.msg import FluidPressure

    from cctm_model.ros.convert import fluid_pressure
    from cctm_model.topics import EQUILIBRIUM_TWIST, PRESSURE, SETPOINT, STANDARD_ATMOSPHERE, regulator_topics

    node.create_subscription(TwistStamped, EQUILIBRIUM_TWIST, twists.on_twist, 100)
    node.create_subscription(
        FluidPressure, regulator_topics(arm.actuator_names[:1], PRESSURE)[0], twists.on_pressure, 100
    )
    pubs = [
        node.create_publisher(FluidPressure, t, 10) for t in regulator_topics(arm.actuator_names, SETPOINT)
    ]
    lo, hi = arm.pressure_limits
    periods = 20.0 + 7.0 * np.arange(arm.n_actuators)  # [s] each muscle its own

    def command():
        t = time.monotonic() - t0_mono
        gauges = lo + (hi - lo) * 0.4 * (1.0 - np.cos(2.0 * np.pi * t / periods))
        stamp = node.get_clock().now().to_msg()
        for name, pub, p in zip(arm.actuator_names, pubs, gauges):
            pub.publish(fluid_pressure(float(p), STANDARD_ATMOSPHERE, stamp, name))

    node.create_timer(1.0 / SETPOINT_RATE, command)


def sample(
    executor, proc: subprocess.Popen, lines: list[str], twists: Twists, rss, t0_mono: float, minutes: float
):
    """Spin until ``minutes`` have passed since t0_mono, sampling the processes' RSS into
    ``rss`` every RSS_PERIOD; -> False if bringup ended early (it says what it printed)."""
    procs = node_processes(proc.pid)
    next_rss = time.monotonic()
    end = t0_mono + minutes * 60.0
    while (now := time.monotonic()) < end:
        if proc.poll() is not None:
            print("soak: bringup ended early:\n" + "".join(lines), file=sys.stderr)
            return False
        if now >= next_rss:
            for name, pid in procs.items():
                kib = rss_kib(pid)
                if kib is not None:
                    rss.setdefault(name, []).append((now - t0_mono, kib))
            next_rss += RSS_PERIOD
            print(
                f"\rsoak: {(now - t0_mono) / 60:4.1f} / {minutes:g} min, {twists.total} twists",
                end="",
                file=sys.stderr,
                flush=True,
            )
        executor.spin_once(timeout_sec=0.1)
    print(file=sys.stderr)
    return True


def stop_bringup(proc: subprocess.Popen) -> None:
    """Stop bringup as Ctrl-C would (its process group), SIGKILL after 60 s."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)


def rss_at(samples: list[tuple[float, int]], t: float) -> int:
    """The first sample at or after t [s] (the last one if none)."""
    return next((kib for ts, kib in samples if ts >= t), samples[-1][1])


def format_report(arm_name: str, minutes: float, rss, twists: Twists, stopped: str) -> str:
    when = datetime.datetime.now().strftime("%Y-%m-%d %H:%M")
    load = os.getloadavg()
    out = [
        f"### {when}: {arm_name}, {minutes:g} min, regulator_sim at {RATE:g} Hz",
        "",
        f"{platform.node()}, {os.cpu_count()} CPUs, load average at the end "
        f"{load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} (1 / 5 / 15 min); {stopped}.",
        "",
        "| process | RSS at start [MiB] | after 1 min | at the end | end - 1 min |",
        "|---|---|---|---|---|",
    ]
    for name, samples in rss.items():
        start, one, end = samples[0][1], rss_at(samples, WINDOW), samples[-1][1]
        mib = [f"{x / 1024:.1f}" for x in (start, one, end)]
        out.append(f"| {name} | {' | '.join(mib)} | {(end - one) / 1024:+.2f} |")
    out += ["", "| | regulator ticks [1/s] | twists [1/s] | p50 [ms] | p99 [ms] |", "|---|---|---|---|---|"]
    for label, lat, ticks in (
        ("first minute", twists.first, twists.ticks[0]),
        ("last minute", twists.last, twists.ticks[1]),
    ):
        rate, p50, p99 = figures(lat)
        out.append(f"| {label} | {ticks / WINDOW:.0f} | {rate:.0f} | {p50:.3f} | {p99:.3f} |")
    return "\n".join(out) + "\n"


def record(report: str) -> None:
    path = ROOT / "bench" / "RESULTS.md"
    text = path.read_text()
    header = "## Soak (`make soak`, `bench/soak.py`)"
    if header not in text:
        intro = textwrap.fill(
            "The suite with regulator_sim at 1 kHz (3 x 1000 pressures/s into model_node), one run per "
            "subsection, appended by `bench/soak.py`. RSS is VmRSS; the latency is the twist's receipt in "
            "the soak process minus its stamp; the ticks are regulator_sim's (one muscle's pressures).",
            92,
        )
        text = text.rstrip("\n") + f"\n\n{header}\n\n{intro}\n"
    path.write_text(text.rstrip("\n") + "\n\n" + report)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="length of the soak (default: %(default)s)")
    ap.add_argument("--arm", default=str(ROOT / "config" / "arms" / "helical_50mm.yaml"), help="arm YAML")
    ap.add_argument(
        "--no-record",
        dest="record",
        action="store_false",
        help="print only; do not append to bench/RESULTS.md",
    )
    args = ap.parse_args()
    if not args.minutes * 60.0 >= 2 * WINDOW:
        ap.error(f"--minutes must be at least {2 * WINDOW / 60:g} (a first and a last minute)")
    if not (ROOT / "install" / "cctm_sim_driver" / "lib" / "cctm_sim_driver" / "bringup").exists():
        print("bringup is not installed: run make build", file=sys.stderr)
        return 2

    def on_sigterm(_signum, _frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_sigterm)  # bringup is stopped on the way out
    try:
        return run(args)
    except KeyboardInterrupt:
        print("\nsoak: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
