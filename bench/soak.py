"""Soak of the live suite (a benchmark, not a test): figures, no pass/fail.

    make soak [MINUTES=10]
    source env.sh && python bench/soak.py [--minutes 10] [--arm config/arms/helical_50mm.yaml]
        [--no-record] [--record-busy]

Before it starts anything it checks whether the machine is quiet: it reads the load average
(os.getloadavg()) and, over a QUIET_PROBE s probe, the busy share of all CPUs from /proc/stat
(user, nice, system, irq, softirq and steal time of every process but this one, which sleeps
meanwhile, over all time). The rule (machine_was_quiet): quiet if the 1-minute load average is
below LOAD_PER_CPU = 0.25 per CPU and the probe's busy share below BUSY_SHARE = 10 % of all
CPUs; on this 2-core machine load1 < 0.5 and at most a fifth of one core busy. Why these: the
suite at 1 kHz wants more than a core by itself (the CPU table below), so anything else that
runs takes its time from the suite; an idle machine sits at a load of 0.0-0.2 and a few % busy,
while one other single-threaded job (a pytest, a colcon build) alone brings load1 to about 1
and the busy share to half a core (25 % of 2 CPUs). The thresholds lie between the two, so any
other job makes the run "busy". The load average reacts slowly (a 1-minute exponential average)
and the probe sees only 3 s, so the rule needs both.

Then it brings the suite up with `bringup` (config/sim_realistic.yaml, with regulator_sim at
1 kHz: the three regulators publish 3 x 1000 pressures/s into model_node) on this shell's
ROS_DOMAIN_ID (discovery on loopback) and keeps it busy for ``--minutes``: setpoints move
slowly through the muscles' range (10 Hz, each muscle its own period), so model_node computes a
new shape for every set and inverse_node, camera_sim and fit_node run as they would. Meanwhile
it

- samples the resident memory (VmRSS, /proc/<pid>/status) of bringup and of every node
  process every 10 s;
- times equilibrium/twist: receipt in this process minus the stamp (the newest pressure
  stamp model_node used; regulator_sim stamps its ticks with the same clock), in the first
  and in the last minute, and counts the twists received there and regulator_sim's ticks
  (the pressures of the first muscle): on a busy machine regulator_sim does not reach
  1 kHz, and twists / ticks is the share of sets model_node answered;
- reads the CPU time (utime + stime, /proc/<pid>/stat, all threads) of bringup and of every
  node process at the start and at the end of the last minute: the CPU table gives each
  one's share of one core over that window (0.43 = 43 % of a core), the suite's total in
  cores, this process's (it receives every twist and pressure of the first muscle) and the
  rest of the machine's (from /proc/stat: how much other work competed with the suite).

At the end it stops bringup as Ctrl-C would, prints the tables and appends them to
bench/RESULTS.md, but only if the machine was quiet before the start: a busy machine's run is
appended only with ``--record-busy``, its heading saying "(busy machine: load average X before
the start)". ``--no-record``: print only. It always says on stdout whether and why it appended.
What it shows is whether memory grows and latency drifts over a long run, and what the suite
costs in CPU; the figures depend on what else the machine is doing.

(Over 400 lines: the probe, the suite's start and stop, the samplers and the report of one
soak run belong together.)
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
QUIET_PROBE = 3.0  # [s] the busy share of the CPUs is measured over this before the start
LOAD_PER_CPU = 0.25  # quiet: the 1-minute load average below this per CPU ...
BUSY_SHARE = 0.10  # ... and the probe's busy share below this of all CPUs (see the docstring)


def machine_was_quiet(load1: float, busy_share: float, cpus: int) -> tuple[bool, str]:
    """(quiet, why): the rule of the docstring. ``load1``: the 1-minute load average before the
    start; ``busy_share``: the busy share of all ``cpus`` over the probe (0.25 = a quarter of
    their time). ``why`` names the figures and, when busy, each threshold that was not met."""
    max_load = LOAD_PER_CPU * cpus
    figures = (
        f"load average {load1:.2f} (quiet below {max_load:.2f}: {LOAD_PER_CPU:g} per CPU x {cpus}), "
        f"CPUs {100 * busy_share:.0f} % busy over the probe (quiet below {100 * BUSY_SHARE:.0f} %)"
    )
    failed = []
    if not load1 < max_load:
        failed.append("the load average")
    if not busy_share < BUSY_SHARE:
        failed.append("the busy share")
    if failed:
        return False, f"busy: {' and '.join(failed)} too high; {figures}"
    return True, f"quiet: {figures}"


def parse_cpu_stat(text: str) -> tuple[int, int]:
    """(busy, total) clock ticks of all CPUs from the text of /proc/stat (its "cpu" line). Busy:
    user, nice, system, irq, softirq and steal (time the hypervisor gave to someone else is lost
    to the suite too); total adds idle and iowait. guest and guest_nice are already in user."""
    for line in text.splitlines():
        fields = line.split()
        if fields and fields[0] == "cpu":
            user, nice, system, idle, iowait, irq, softirq, steal = (int(x) for x in fields[1:9])
            busy = user + nice + system + irq + softirq + steal
            return busy, busy + idle + iowait
    raise ValueError('no "cpu" line in /proc/stat')


def busy_share(before: tuple[int, int], after: tuple[int, int], own_ticks: int = 0) -> float:
    """The busy share of all CPUs between two parse_cpu_stat snapshots, less ``own_ticks`` (this
    process's CPU time over the same interval), in [0, 1]."""
    total = after[1] - before[1]
    if total <= 0:
        return 0.0
    return min(1.0, max(0.0, (after[0] - before[0] - own_ticks) / total))


def parse_pid_ticks(text: str) -> int:
    """utime + stime [clock ticks] from the text of /proc/<pid>/stat (all the process's threads;
    the command name in parentheses may hold spaces, hence the split after the last ")")."""
    rest = text.rpartition(")")[2].split()  # rest[0] is field 3, the state
    return int(rest[11]) + int(rest[12])  # fields 14 and 15


def cpu_ticks(pid: int | str) -> int | None:
    try:
        return parse_pid_ticks(Path(f"/proc/{pid}/stat").read_text())
    except (OSError, ValueError, IndexError):
        return None


def cpu_snapshot(procs: dict[str, int]) -> tuple[float, dict[str, int | None], int | None, tuple[int, int]]:
    """(monotonic time, {name: ticks} of ``procs``, this process's ticks, /proc/stat's (busy, total))."""
    return (
        time.monotonic(),
        {name: cpu_ticks(pid) for name, pid in procs.items()},
        cpu_ticks("self"),
        parse_cpu_stat(Path("/proc/stat").read_text()),
    )


def cpu_shares(
    start: dict[str, int | None], end: dict[str, int | None], seconds: float, clk_tck: int
) -> dict[str, float | None]:
    """{name: share of one core} over ``seconds`` between two {name: ticks} snapshots (None for a
    process missing from either: it had ended)."""
    out: dict[str, float | None] = {}
    for name, t0 in start.items():
        t1 = end.get(name)
        out[name] = None if t0 is None or t1 is None or seconds <= 0 else (t1 - t0) / clk_tck / seconds
    return out


def cpu_table(shares: dict[str, float | None], own: float | None, rest: float | None) -> list[str]:
    """Markdown rows: each process's share of one core, the suite's total in cores, this process's
    and the rest of the machine's (None: not measured)."""
    fmt = lambda x: "ended" if x is None else f"{x:.2f}"
    rows = ["| process | CPU over the last minute [cores] |", "|---|---|"]
    rows += [f"| {name} | {fmt(share)} |" for name, share in shares.items()]
    rows.append(f"| **suite total** | **{sum(x for x in shares.values() if x is not None):.2f}** |")
    rows.append(f"| soak (this process) | {fmt(own)} |")
    rows.append(f"| rest of the machine | {fmt(rest)} |")
    return rows


def record_decision(record: bool, record_busy: bool, quiet: bool, why: str) -> tuple[bool, str]:
    """(append to RESULTS.md, the sentence that says so and why)."""
    if not record:
        return False, f"not appended to bench/RESULTS.md: --no-record (the machine was {why})"
    if quiet:
        return True, f"appended to bench/RESULTS.md: the machine was {why}"
    if record_busy:
        return True, f"appended to bench/RESULTS.md as a busy machine's run (--record-busy): {why}"
    return False, f"not appended to bench/RESULTS.md: the machine was {why}; --record-busy appends it anyway"


def heading(when: str, arm_name: str, minutes: float, quiet: bool, load1: float) -> str:
    busy = "" if quiet else f" (busy machine: load average {load1:.2f} before the start)"
    return f"### {when}: {arm_name}, {minutes:g} min, regulator_sim at {RATE:g} Hz{busy}"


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


class Quiet:
    """The quiet check before the start: load average, the probe's busy share, the verdict."""

    def __init__(self, load: tuple[float, float, float], busy: float, cpus: int):
        self.load, self.busy, self.cpus = load, busy, cpus
        self.quiet, self.why = machine_was_quiet(load[0], busy, cpus)

    def line(self) -> str:
        l1, l5, l15 = self.load
        return (
            f"Before the start: load average {l1:.2f} / {l5:.2f} / {l15:.2f} (1 / 5 / 15 min), "
            f"the CPUs {100 * self.busy:.0f} % busy over a {QUIET_PROBE:g} s probe (other processes): "
            f"{'quiet' if self.quiet else 'busy'} by the rule of bench/soak.py (load average below "
            f"{LOAD_PER_CPU:g} per CPU, busy share below {100 * BUSY_SHARE:.0f} %)."
        )


def probe_quiet(seconds: float = QUIET_PROBE) -> Quiet:
    """Measure, with nothing started yet, the load average and the busy share of all CPUs over
    ``seconds`` (this process sleeps meanwhile; its own ticks are subtracted anyway)."""
    load = os.getloadavg()
    before, own0 = parse_cpu_stat(Path("/proc/stat").read_text()), cpu_ticks("self") or 0
    time.sleep(seconds)
    after, own1 = parse_cpu_stat(Path("/proc/stat").read_text()), cpu_ticks("self") or 0
    return Quiet(load, busy_share(before, after, own1 - own0), os.cpu_count() or 1)


def run(args) -> int:
    quiet = probe_quiet()
    print(f"soak: {quiet.why}", flush=True)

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
    cpu: list = []  # the cpu_snapshot at the start and at the end of the last minute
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
        if not sample(executor, proc, lines, twists, rss, cpu, t0_mono, args.minutes):
            return 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        stop_bringup(proc)
    stopped = next(
        (line.strip() for line in lines if "stopped (" in line), f"bringup exit code {proc.returncode}"
    )
    report = format_report(arm.name, args.minutes, rss, twists, cpu, quiet, stopped)
    print(report)
    append, why = record_decision(args.record, args.record_busy, quiet.quiet, quiet.why)
    if append:
        record(report)
    print(f"soak: {why}", flush=True)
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
    executor,
    proc: subprocess.Popen,
    lines: list[str],
    twists: Twists,
    rss,
    cpu: list,
    t0_mono: float,
    minutes: float,
):
    """Spin until ``minutes`` have passed since t0_mono, sampling the processes' RSS into
    ``rss`` every RSS_PERIOD and their CPU time into ``cpu`` at the start and the end of the
    last minute; -> False if bringup ended early (it says what it printed)."""
    procs = node_processes(proc.pid)
    next_rss = time.monotonic()
    end = t0_mono + minutes * 60.0
    while (now := time.monotonic()) < end:
        if not cpu and now >= end - WINDOW:
            cpu.append(cpu_snapshot(procs))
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
    cpu.append(cpu_snapshot(procs))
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


def format_report(
    arm_name: str, minutes: float, rss, twists: Twists, cpu: list, quiet: Quiet, stopped: str
) -> str:
    when = datetime.datetime.now().strftime("%Y-%m-%d %H:%M")
    load = os.getloadavg()
    out = [
        heading(when, arm_name, minutes, quiet.quiet, quiet.load[0]),
        "",
        quiet.line(),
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
    if len(cpu) == 2:
        (t0, procs0, own0, stat0), (t1, procs1, own1, stat1) = cpu
        seconds, clk = t1 - t0, os.sysconf("SC_CLK_TCK")
        shares = cpu_shares(procs0, procs1, seconds, clk)
        own = cpu_shares({"": own0}, {"": own1}, seconds, clk)[""]
        machine = (stat1[0] - stat0[0]) / clk / seconds  # [cores] busy, every process
        rest = machine - sum(x for x in shares.values() if x is not None) - (own or 0.0)
        out += ["", f"CPU time over the last {seconds:.0f} s (utime + stime; 1.00 = one core):", ""]
        out += cpu_table(shares, own, max(0.0, rest))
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
    ap.add_argument(
        "--record-busy",
        action="store_true",
        help="append to bench/RESULTS.md even if the machine was busy before the start (the heading says so)",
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
