"""Integration-test harness: nodes in separate processes, a probe node in the test process,
each test on its own ROS_DOMAIN_ID with discovery on loopback, and nothing left behind."""

from __future__ import annotations

import atexit
import fcntl
import itertools
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Callable

import pytest

LOG_DIR = Path(__file__).resolve().parents[1] / "log" / "tests"

# Valid Fast DDS domain ids on one host are 0..101 (and 215..232). Two test runs on one machine
# (CI beside a developer's run) that share a domain see each other's nodes: each run claims a
# block of ids under an flock held for the run's life, and cycles through it, skipping the
# runner's own ROS_DOMAIN_ID. With every block claimed (more than five runs) a run shares one
# and says so.
_BLOCKS = [range(1, 21), range(21, 41), range(41, 61), range(61, 81), range(81, 102)]


def _claim_domains() -> list[int]:
    own = os.environ.get("ROS_DOMAIN_ID", "")
    order = random.sample(range(len(_BLOCKS)), len(_BLOCKS))
    for k in order:
        handle = open(Path(tempfile.gettempdir()) / f"cctm-test-domains-{k}.lock", "w")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        _claimed.append(handle)  # kept open: the lock lives as long as this process
        return [d for d in _BLOCKS[k] if str(d) != own]
    print(
        f"ros_harness: all {len(_BLOCKS)} domain blocks are in use by other test runs; sharing one",
        file=sys.stderr,
    )
    return [d for d in _BLOCKS[order[0]] if str(d) != own]


_claimed: list = []
_domains = itertools.cycle(_claim_domains())
atexit.register(lambda: [h.close() for h in _claimed])  # releases the block


def next_domain_id() -> int:
    return next(_domains)


def ros_env(domain_id: int) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    env["CCTM_TEST_RUN"] = str(
        os.getpid()
    )  # tells this run's processes from other runs' (test_bringup's /proc scans)
    env.pop("ROS_STATIC_PEERS", None)
    return env


def executable(package: str, name: str) -> str:
    """Installed node executable, where `ros2 run <package> <name>` looks (lib/<package>/<name>)."""
    from ament_index_python.packages import get_package_prefix

    path = Path(get_package_prefix(package)) / "lib" / package / name
    if not path.exists():
        raise FileNotFoundError(f"{path} is not installed: run colcon build (make build)")
    return str(path)


def param_args(params: dict[str, Any]) -> list[str]:
    """--ros-args -p name:=value ... (lists and strings in YAML flow style)."""
    import yaml

    out = []
    for k, v in params.items():
        text = yaml.safe_dump(v, default_flow_style=True, width=10_000).strip()
        if text.endswith("\n..."):
            text = text[: -len("\n...")]
        text = text.removesuffix("...").strip()
        out += ["-p", f"{k}:={text}"]
    return out


def die_with_test(also: Callable[[], None] | None = None) -> Callable[[], None]:
    """A ``preexec_fn`` for the processes a test starts: the child gets SIGKILL when the test
    process ends, however it ends (pytest killed with kill -9, CI's time-out), as bringup's
    children do when bringup ends (bringup.die_with_parent, PR_SET_PDEATHSIG). A bringup or a
    player killed so takes its own children with it. Call it in the thread that stays for the
    child's life (the test's): the signal fires when the forking thread ends. ``also`` runs
    after it in the child (e.g. taking a terminal)."""
    from cctm_sim_driver.bringup import die_with_parent

    hook = die_with_parent(signal.SIGKILL)
    if also is None:
        return hook

    def both():
        hook()
        also()

    return both


def kill_if_running(proc: subprocess.Popen) -> None:
    """SIGKILL ``proc``'s process group unless it has ended (the clean-up after a test that
    stops its process itself), and reap it."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(5)


def popen(cmd: list[str], **kwargs) -> subprocess.Popen:
    """subprocess.Popen in a session of its own (the test signals its process group), dying
    with the test process (die_with_test)."""
    kwargs.setdefault("start_new_session", True)
    return subprocess.Popen(cmd, preexec_fn=die_with_test(kwargs.pop("preexec_fn", None)), **kwargs)


class Processes:
    """Starts node processes in their own process groups and stops them all at teardown (or,
    should the test process be killed, with it: see die_with_test)."""

    def __init__(self, domain_id: int, test_name: str):
        self.domain_id = domain_id
        self.env = ros_env(domain_id)
        self.procs: list[tuple[str, subprocess.Popen, Path]] = []
        self.test_name = test_name.replace("/", "_").replace("[", "_").replace("]", "")
        LOG_DIR.mkdir(parents=True, exist_ok=True)

    def start(
        self,
        package: str,
        name: str,
        params: dict | None = None,
        ros_args: list[str] | None = None,
        args: list[str] | None = None,
    ) -> subprocess.Popen:
        cmd = [executable(package, name), *(args or [])]
        if params or ros_args:
            cmd += ["--ros-args", *param_args(params or {}), *(ros_args or [])]
        return self.run(cmd, name)

    def run(self, cmd: list[str], label: str) -> subprocess.Popen:
        log = LOG_DIR / f"{self.test_name}.{label}.{len(self.procs)}.log"
        fh = open(log, "w")
        proc = popen(cmd, env=self.env, stdout=fh, stderr=subprocess.STDOUT)
        fh.close()
        self.procs.append((label, proc, log))
        return proc

    def log_of(self, proc: subprocess.Popen) -> str:
        for _, p, log in self.procs:
            if p is proc:
                return log.read_text()
        return ""

    def stop(self, proc: subprocess.Popen, timeout: float = 10.0) -> int:
        if proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                from cctm_sim_driver.bringup import kill_after_stack_dump

                kill_after_stack_dump(proc)  # the log then shows where it hung
        return proc.returncode

    def print_log_tails(self, lines: int = 40) -> None:
        for label, proc, log in self.procs:
            tail = log.read_text(errors="replace").splitlines()[-lines:] if log.exists() else []
            print(
                f"----- {label} (pid {proc.pid}, exit {proc.returncode}), last {len(tail)} lines of "
                f"{log.name}"
            )
            print("\n".join(tail))

    def stop_all(self):
        for _, proc, _ in reversed(self.procs):
            self.stop(proc)
        for _, proc, _ in self.procs:  # whole process groups, children included
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass


class Probe:
    """An rclpy node in the test process, on the test's domain, spun in a background thread."""

    def __init__(self, domain_id: int, name: str = "test_probe"):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self._clients: dict[tuple, Any] = {}
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while self.context.ok() and not self._closing.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # context shut down while spinning
                if self.context.ok():
                    raise

    def collect(self, msg_type, topic: str, qos: int = 50) -> list:
        """Subscribe and return the (growing) list of received messages."""
        received: list = []

        def cb(msg):
            with self.lock:
                received.append(msg)

        self.node.create_subscription(msg_type, topic, cb, qos)
        return received

    def publisher(self, msg_type, topic: str, qos: int = 10):
        return self.node.create_publisher(msg_type, topic, qos)

    def client(self, srv_type, name: str):
        """The probe's one client of ``name``: each new client is one more discovery for the
        server to finish before it can answer."""
        key = (srv_type, name)
        if key not in self._clients:
            self._clients[key] = self.node.create_client(srv_type, name)
        return self._clients[key]

    def call(self, srv_type, name: str, request, timeout: float = 10.0):
        client = self.client(srv_type, name)
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f"service {name} not available")
        future = client.call_async(request)
        wait_until(future.done, timeout, f"response from {name}")
        return future.result()

    def set_parameters(
        self,
        node_name: str,
        params: dict[str, Any],
        timeout: float = 10.0,
        types: dict[str, str] | None = None,
    ):
        """Set parameters on a remote node; returns the list of SetParametersResult.

        Each value goes with the type rclpy infers from it, or with ``types[name]`` (a
        Parameter.Type name such as "STRING_ARRAY") when given. An empty list needs its type
        given: inferred, [] would go as a BYTE_ARRAY, which an array parameter refuses.
        """
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        types = types or {}
        unknown = set(types) - set(params)
        if unknown:
            raise ValueError(f"types given for parameters not being set: {sorted(unknown)}")
        msgs = []
        for k, v in params.items():
            if k in types:
                ptype = Parameter.Type[types[k]]
            elif isinstance(v, (list, tuple)) and len(v) == 0:
                raise ValueError(
                    f"{k}: an empty list needs its array type, e.g. types={{{k!r}: 'STRING_ARRAY'}}"
                )
            else:
                ptype = None  # inferred from the value
            msgs.append(Parameter(k, ptype, v).to_parameter_msg())
        req = SetParameters.Request()
        req.parameters = msgs
        return self.call(SetParameters, f"{node_name}/set_parameters", req, timeout).results

    def close(self):
        import rclpy

        # Stop spinning before destroying: a callback still running would find its node gone.
        self._closing.set()
        self._thread.join(timeout=5.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def wait_until(predicate: Callable[[], Any], timeout: float, what: str = "condition", interval: float = 0.02):
    """Poll ``predicate`` until truthy; fail the test with ``what`` after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout:.1f} s waiting for {what}")
        time.sleep(interval)


def settled(probe, topics, received: Callable[[], list]):
    """Barrier for a check that something did NOT arrive, in place of a sleep: the probe
    publishes a std_msgs/String marker ("marker <topic>") on each of ``topics`` and waits
    until ``received()`` (what its subscriptions got, as strings) holds them all. A sender
    that has exited after its messages were acknowledged (cctm-bag play waits for that) has
    had them handed to the probe by then."""
    from std_msgs.msg import String

    pubs = [probe.publisher(String, t) for t in topics]
    wait_until(
        lambda: all(p.get_subscription_count() > 0 for p in pubs),
        20,
        f"the probe's own subscriptions of {topics}",
    )
    for t, p in zip(topics, pubs):
        p.publish(String(data=f"marker {t}"))
    wait_until(lambda: all(f"marker {t}" in received() for t in topics), 20, f"the markers on {topics}")
    for p in pubs:
        probe.node.destroy_publisher(p)


def read_lines(stream, lines: list):
    """Collect ``stream``'s lines into ``lines`` from a daemon thread."""
    thread = threading.Thread(target=lambda: lines.extend(iter(stream.readline, "")), daemon=True)
    thread.start()
    return thread


def wait_for_line(lines: list, text: str, proc, timeout: float = 60.0):
    """Wait until one of ``lines`` (read_lines) contains ``text`` or ``proc`` ends."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not any(text in line for line in lines) and proc.poll() is None:
        time.sleep(0.05)
    assert any(text in line for line in lines), "".join(lines)


def bringup(tmp_path, *args, domain=None):
    """(process, domain): cctm_sim_driver's bringup started with ``args`` on ``domain`` (a fresh
    one by default), its logs under tmp_path/logs, stdout and stderr in one text pipe."""
    domain = domain or next_domain_id()
    cmd = [executable("cctm_sim_driver", "bringup"), "--log-dir", str(tmp_path / "logs"), *args]
    proc = popen(cmd, env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    return proc, domain


__all__ = [
    "bringup",
    "read_lines",
    "wait_for_line",
    "Processes",
    "Probe",
    "settled",
    "wait_until",
    "next_domain_id",
    "executable",
    "ros_env",
    "die_with_test",
    "popen",
    "sys",
]
