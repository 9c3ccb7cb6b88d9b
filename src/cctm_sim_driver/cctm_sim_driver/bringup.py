"""Bring up the simulated suite for one arm, without `launch` (no wheel exists for it).

    bringup --arm config/arms/helical_50mm.yaml [--scenario config/scenarios/sweep.yaml]
            [--namespace /arm1] [--params-file config/sim_realistic.yaml] [--record out/run/bag]

Starts regulator_sim, camera_sim, model_node and inverse_node as child processes (as on a
real deployment), waits until they are all on the graph, optionally runs a pressure scenario
(once their first measurements have come; printing one line per step), and stops everything cleanly on Ctrl-C, SIGTERM or SIGHUP (the
terminal closed) or when the scenario ends. A bringup killed outright (kill -9) takes its
children with it: each one is started with a parent-death signal (PR_SET_PDEATHSIG).
"""

from __future__ import annotations

import argparse
import ctypes
import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cctm_model import ArmModel, ConfigError
from cctm_model.config.spec import resolve_config
from cctm_model.ros.runtime import STACK_DUMP_SIGNAL
from cctm_model.topics import (
    CAMERA_TAGS,
    DESIRED_POSITION,
    EQUILIBRIUM_STATE,
    MEASURED_STATE,
    SETPOINT,
    STANDARD_ATMOSPHERE,
    regulator_topics,
    resolve_name,
)

from .scenario import Scenario, load_scenario

NODES = (
    ("cctm_sim_driver", "regulator_sim"),
    ("cctm_sim_driver", "camera_sim"),
    ("cctm_model", "model_node"),
    ("cctm_model", "inverse_node"),
)
#: Started too when the arm has a tag layout (it fits the measured twist to the detections).
TAG_NODES = (("cctm_model", "fit_node"),)


def say(text: str, file=None) -> None:
    """print, flushed, that never fails: after a hang-up the terminal is gone (EIO) or a pipe
    reader has left (EPIPE), and bringup must still stop its children."""
    try:
        print(text, file=file or sys.stdout, flush=True)
    except (OSError, ValueError):
        pass


def executable(package: str, name: str) -> str:
    """lib/<package>/<name> under the package's install prefix (where `ros2 run` looks)."""
    from ament_index_python.packages import get_package_prefix

    return str(Path(get_package_prefix(package)) / "lib" / package / name)


def kill_after_stack_dump(proc: subprocess.Popen, wait: float = 1.0) -> None:
    """SIGKILL the process group of a node that did not stop, after asking it
    (STACK_DUMP_SIGNAL) to print its threads' stacks, so that its log shows where it hung."""
    try:
        os.kill(proc.pid, STACK_DUMP_SIGNAL)
        proc.wait(wait)
    except (ProcessLookupError, subprocess.TimeoutExpired):
        pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    proc.wait(5)


#: prctl(2) option: the signal a process gets when the thread that forked it ends.
PR_SET_PDEATHSIG = 1
# Looked up once, here: the hook below runs between fork and exec, where it must do as little
# as possible (no import, no lookup) since other threads' locks may be held in the child.
_prctl = ctypes.CDLL(None, use_errno=True).prctl
_prctl.argtypes = (ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong)


def die_with_parent(sig: int):
    """A ``preexec_fn`` for Popen: the child gets ``sig`` when the calling thread, the parent,
    ends, however it ends (kill -9 included). If the parent is already gone by the time the
    child gets here, the child kills itself: it would never get the signal."""
    parent = os.getpid()

    def hook():
        if _prctl(PR_SET_PDEATHSIG, sig, 0, 0, 0) != 0 or os.getppid() != parent:
            os.kill(os.getpid(), signal.SIGKILL)

    return hook


@dataclass
class Child:
    name: str
    cmd: list[str]
    log: Path | None
    proc: subprocess.Popen | None = None
    #: What the child gets if bringup dies without stopping it (kill -9): a node has nothing
    #: to save and is killed; the recorder is stopped with SIGTERM, on which it closes its bag.
    death_signal: int = signal.SIGKILL

    def start(self, env):
        """Start the process; call it from the thread that stays until the child is stopped
        (the main thread): the parent-death signal fires when the forking thread ends."""
        out = open(self.log, "w") if self.log else None
        # Own session: a terminal Ctrl-C (or hang-up) reaches bringup only, which then stops
        # the children in order; the parent-death signal covers a bringup that cannot.
        self.proc = subprocess.Popen(
            self.cmd,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT if out else None,
            start_new_session=True,
            preexec_fn=die_with_parent(self.death_signal),
        )
        if out:
            out.close()

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def tail(self, lines: int = 15) -> str:
        if not self.log or not self.log.exists():
            return ""
        return "\n".join(self.log.read_text(errors="replace").splitlines()[-lines:])


@dataclass
class StepMeasurement:
    label: str
    commanded: np.ndarray  # gauge Pa
    measured: np.ndarray | None  # gauge Pa, as the model node used them
    curvature: float = float("nan")
    torsion: float = float("nan")
    model_tip: np.ndarray | None = None
    tag_tip: np.ndarray | None = None
    extra: dict = field(default_factory=dict)

    @property
    def target_error(self) -> float:
        """|tag-measured tip - target| [m] of a target step (NaN otherwise)."""
        target = self.extra.get("target")
        if target is None or self.tag_tip is None:
            return float("nan")
        return float(np.linalg.norm(self.tag_tip - target))

    @property
    def tip_error(self) -> float:
        if self.model_tip is None or self.tag_tip is None:
            return float("nan")
        return float(np.linalg.norm(self.model_tip - self.tag_tip))


class Suite:
    """The child processes of one arm, plus an in-process rclpy node that drives scenarios."""

    def __init__(
        self,
        arm_config: str | Path,
        namespace: str = "",
        params_file: Path | None = None,
        log_dir: Path | None = None,
        extra_nodes: list[tuple[str, list[str]]] | None = None,
        record_topics: list[str] | None = None,
    ):
        # A path, package://<pkg>/<path> or a bare arm name; the children get the file's absolute path.
        self.arm_config = resolve_config(arm_config, "arm").resolve()
        self.arm = ArmModel.from_yaml(self.arm_config)
        self.namespace = namespace
        ros_args = ["--ros-args", "-p", f"arm_config:={self.arm_config}"]
        if namespace:
            ros_args += ["-r", f"__ns:={namespace}"]
        self.nodes = NODES + (TAG_NODES if self.arm.tags is not None else ())
        for path in arm_params_files(params_file, self.arm_config):
            check_params_file(path, namespace, [name for _, name in self.nodes])
            ros_args += ["--params-file", str(path.resolve())]
        self.log_dir = log_dir
        if log_dir:
            log_dir.mkdir(parents=True, exist_ok=True)
        self.children = [
            Child(name, [executable(pkg, name), *ros_args], log_dir / f"{name}.log" if log_dir else None)
            for pkg, name in self.nodes
        ]
        for name, cmd in extra_nodes or []:
            death = signal.SIGTERM if name == "recorder" else signal.SIGKILL
            self.children.append(
                Child(name, cmd, log_dir / f"{name}.log" if log_dir else None, death_signal=death)
            )
        #: The recorder's --topics (None: its default, the suite's topics); see graph_ready.
        self.record_topics = record_topics
        self.env = dict(os.environ)
        self.env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        self.env["PYTHONUNBUFFERED"] = "1"
        self.node = None
        self._up: set[str] = set()  # children seen up (graph_ready)
        self._latest_state = None
        self._latest_tags = None
        self._latest_measured = None  # fit_node's twist fitted to the tags
        self._lock = threading.Lock()

    # --- processes ---------------------------------------------------------------------

    def start(self):
        for child in self.children:
            child.start(self.env)

    def dead_children(self) -> list[Child]:
        """The children started that have exited (one not started yet is not dead)."""
        return [c for c in self.children if c.proc is not None and c.proc.poll() is not None]

    def stop(self, timeout: float = 10.0) -> dict[str, int]:
        """Stop every child, wait, then SIGKILL what is left; returns exit codes by name.

        A child seen up (on the graph) gets SIGINT, a clean stop (exit code 0). One not seen up
        yet gets SIGTERM: it may still be importing, where a SIGINT would end it with a
        KeyboardInterrupt traceback in its log, and SIGTERM ends it quietly whatever it is
        doing (a node in run_node stops cleanly on it too)."""
        for child in reversed(self.children):
            if child.running():
                try:
                    os.killpg(child.proc.pid, signal.SIGINT if child.name in self._up else signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + timeout
        codes = {}
        for child in self.children:
            if child.proc is None:
                continue
            try:
                child.proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                say(
                    f"bringup: {child.name} still running {timeout:g} s after being told to stop: its stacks (SIGUSR1) are in its log; "
                    "killing it",
                    file=sys.stderr,
                )
                kill_after_stack_dump(child.proc)
            try:  # anything the child left in its process group
                os.killpg(child.proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            codes[child.name] = child.proc.returncode
        return codes

    # --- the driver node ---------------------------------------------------------------

    def _topic(self, name: str) -> str:
        return resolve_name(name, self.namespace)

    def create_node(self, context):
        import rclpy
        from sensor_msgs.msg import FluidPressure

        from cctm_msgs.msg import EquilibriumState, TagObservations

        self.node = rclpy.create_node("bringup", context=context)
        from geometry_msgs.msg import PointStamped

        self.setpoint_pubs = [
            self.node.create_publisher(FluidPressure, self._topic(t), 10)
            for t in regulator_topics(self.arm.actuator_names, SETPOINT)
        ]
        self.target_pub = self.node.create_publisher(PointStamped, self._topic(DESIRED_POSITION), 10)
        self.node.create_subscription(EquilibriumState, self._topic(EQUILIBRIUM_STATE), self._on_state, 10)
        self.node.create_subscription(TagObservations, self._topic(CAMERA_TAGS), self._on_tags, 10)
        self.node.create_subscription(EquilibriumState, self._topic(MEASURED_STATE), self._on_measured, 10)
        return self.node

    def _on_state(self, msg):
        with self._lock:
            self._latest_state = msg

    def _on_tags(self, msg):
        with self._lock:
            self._latest_tags = msg

    def _on_measured(self, msg):
        with self._lock:
            self._latest_measured = msg

    def latest(self):
        with self._lock:
            return self._latest_state, self._latest_tags, self._latest_measured

    def graph_ready(self) -> list[str]:
        """What is not up yet (empty when all is): suite nodes not on the graph, and with a
        recorder, those of the suite's topics it is to record (setpoints, camera tags, states)
        that its node has not subscribed to yet."""
        ns = self.namespace.rstrip("/") or "/"
        present = {(n, s) for n, s in self.node.get_node_names_and_namespaces()}
        missing = [name for _, name in self.nodes if (name, ns) not in present]
        self._up.update(name for _, name in self.nodes if (name, ns) in present)
        recorder = next((c for c in self.children if c.name == "recorder"), None)
        if not missing and recorder is not None:
            from cctm_model.ros.bag.record import make_selector

            recorded = make_selector(self.record_topics, self.namespace or "/")
            suite = [*regulator_topics(self.arm.actuator_names, SETPOINT), CAMERA_TAGS, EQUILIBRIUM_STATE]
            suite += [MEASURED_STATE] if self.arm.tags is not None else []
            wanted = [t for t in map(self._topic, suite) if recorded(t)]
            node_name = f"cctm_bag_recorder_{recorder.proc.pid}"  # cctm-bag record's node (ros_session)
            missing = [
                f"recorder on {t}"
                for t in wanted
                if not any(i.node_name == node_name for i in self.node.get_subscriptions_info_by_topic(t))
            ]
        if not missing:
            self._up.update(c.name for c in self.children)
        return missing

    def measurements_missing(self) -> list[str]:
        """What a step's measurement is made of and has not been heard yet (empty when all
        has): model_node's state, camera_sim's tags and, for an arm with a tag layout,
        fit_node's fitted state. A node on the graph may not have sent anything yet."""
        state, tags, measured = self.latest()
        missing = [f"{self._topic(EQUILIBRIUM_STATE)} (model_node)"] if state is None else []
        if tags is None:
            missing.append(f"{self._topic(CAMERA_TAGS)} (camera_sim)")
        if self.arm.tags is not None and measured is None:
            missing.append(f"{self._topic(MEASURED_STATE)} (fit_node)")
        return missing

    def command(self, gauge: np.ndarray, atmospheric: float = STANDARD_ATMOSPHERE):
        """Publish gauge setpoints [Pa] (as absolute FluidPressure) to every regulator."""
        from cctm_model.ros.convert import fluid_pressure

        stamp = self.node.get_clock().now().to_msg()
        for name, pub, p in zip(self.arm.actuator_names, self.setpoint_pubs, gauge):
            pub.publish(fluid_pressure(p, atmospheric, stamp, name))

    def command_target(self, position: np.ndarray):
        """Send a tip position [m] to inverse_node (desired_position), in the arm base frame:
        the frame model_node names in its state (the default arm_base before it is heard)."""
        from geometry_msgs.msg import Point, PointStamped

        state, _, _ = self.latest()
        msg = PointStamped(point=Point(x=float(position[0]), y=float(position[1]), z=float(position[2])))
        msg.header.frame_id = (
            state.header.frame_id if state is not None and state.header.frame_id else "arm_base"
        )
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.target_pub.publish(msg)

    def measure(self, label: str, commanded: np.ndarray) -> StepMeasurement:
        """The step as measured now: pressures and predicted shape from model_node; the tip
        the tags say, from fit_node's fitted twist (a rig layout); without one, the farthest
        tag seen (a backbone tag, or a rig's tag aligned by the base tag), compared with the
        model at the same point."""
        from cctm_model.ros.convert import matrix_from_pose, twist_from_msg

        state, tags, measured = self.latest()
        result = StepMeasurement(label, commanded, None)
        if state is not None:
            result.measured = np.array(state.pressures)
            result.curvature, result.torsion = state.curvature, state.torsion
            xi = twist_from_msg(state.twist)
            if measured is not None:
                result.model_tip = matrix_from_pose(state.tip_pose)[:3, 3]
                result.tag_tip = matrix_from_pose(measured.tip_pose)[:3, 3]
                result.extra["tag_s"] = 1.0
            elif tags is not None and len(tags.arc_positions):
                k = int(np.argmax(tags.arc_positions))
                s = float(tags.arc_positions[k])
                result.model_tip = self.arm.backbone_poses(xi, s=np.array([s]))[0, :3, 3]
                result.tag_tip = matrix_from_pose(tags.poses[k])[:3, 3]
                result.extra["tag_s"] = s
            elif tags is not None and self.arm.tags is not None and self.arm.tags.base in tags.tag_ids:
                # Camera frame (a tag layout): aligned by the base tag, compared at the farthest tag seen.
                layout, ids = self.arm.tags, list(tags.tag_ids)
                far = max(ids, key=lambda i: layout.marker(i).s)
                g = self.arm.tag_poses(xi, [layout.base, far])
                base_from_camera = g[0] @ np.linalg.inv(matrix_from_pose(tags.poses[ids.index(layout.base)]))
                result.model_tip = g[1, :3, 3]
                result.tag_tip = (base_from_camera @ matrix_from_pose(tags.poses[ids.index(far)]))[:3, 3]
                result.extra["tag_s"] = layout.marker(far).s
            else:
                result.model_tip = matrix_from_pose(state.tip_pose)[:3, 3]
        return result


def format_step(r: StepMeasurement) -> str:
    measured = "  ---  " if r.measured is None else " ".join(f"{p / 1e3:6.1f}" for p in r.measured)
    fmt = lambda v: "   ---   " if v is None else "(" + ",".join(f"{x:+.3f}" for x in v) + ")"  # noqa: E731
    err = "" if np.isnan(r.tip_error) else f" err {r.tip_error * 1e3:5.1f} mm"
    if "target" in r.extra:
        err += (
            "  target: not measured"
            if np.isnan(r.target_error)
            else f"  target err {r.target_error * 1e3:5.1f} mm"
        )
    return (
        f"{r.label:<14} p [kPa] {measured} | bend {r.curvature:6.3f} rad torsion {r.torsion:+7.3f} rad | "
        f"tip model {fmt(r.model_tip)} tags {fmt(r.tag_tip)}{err}"
    )


def run_scenario(
    suite: Suite, scenario: Scenario, stop: threading.Event, rate_hz: float = 10.0, on_step=say
) -> list[StepMeasurement]:
    """Command each step for its hold time (re-publishing at rate_hz), then measure it. A
    target step sends its tip position to inverse_node instead of setpoints to the regulators."""
    results = []
    for step in scenario.steps:
        end = time.monotonic() + step.hold
        while time.monotonic() < end and not stop.is_set():
            if step.target is not None:
                suite.command_target(step.target)
            else:
                suite.command(step.pressures)
            if suite.dead_children():
                return results
            stop.wait(min(1.0 / rate_hz, max(0.0, end - time.monotonic())))
        if stop.is_set():
            break
        r = suite.measure(step.label, step.pressures)
        if step.target is not None:
            r.extra["target"] = np.asarray(step.target, dtype=float)
        results.append(r)
        on_step(r)
    return results


def wait_for_measurements(suite: Suite, stop: threading.Event, timeout: float) -> list[str]:
    """Wait until every stream a step is measured from has been heard (see
    Suite.measurements_missing), a child dies, ``stop`` is set or ``timeout`` s pass; -> what
    is still missing (empty: the scenario's clock may start)."""
    deadline = time.monotonic() + timeout
    while (missing := suite.measurements_missing()) and not stop.is_set() and not suite.dead_children():
        if time.monotonic() > deadline:
            break
        stop.wait(0.1)
    return missing


def arm_params_files(params_file: Path | None, arm_config: Path) -> list[Path]:
    """``params_file`` and, when it exists, its overlay for this arm, <dir>/<stem>/<arm>.yaml
    (e.g. config/sim_realistic/helical_50mm.yaml): settings that only fit one arm, such as one
    length scatter per muscle. The overlay comes second, so its values win."""
    if not params_file:
        return []
    overlay = params_file.parent / params_file.stem / f"{arm_config.stem}.yaml"
    return [params_file] + ([overlay] if overlay.is_file() else [])


def node_key_matches(key: str, fqn: str) -> bool:
    """Whether a parameters file's node key applies to the node ``fqn`` (e.g. /arm1/camera_sim),
    by rcl's rules: a key without a leading / is under the root namespace ("camera_sim" is
    "/camera_sim" only), ``*`` is one name and ``/**`` any number of them ("/**/camera_sim"
    is camera_sim in every namespace)."""
    key = key if key.startswith("/") else "/" + key
    pattern = "".join(
        "(/[^/]+)*" if part == "/**" else "/[^/]+" if part == "/*" else re.escape(part)
        for part in re.split(r"(/\*\*|/\*(?![^/]))", key)
        if part
    )
    return re.fullmatch(pattern, fqn) is not None


def check_params_file(path: Path, namespace: str, node_names: list[str]) -> None:
    """ConfigError for a parameters file that would be silently ignored in part: a key meant
    for one of the suite's nodes (it ends in that node's name) that does not match the node
    where it runs, as a bare ``camera_sim:`` under ``--namespace /arm1``. Keys for other nodes
    may be for other programs and are left alone."""
    import yaml

    try:
        data = yaml.safe_load(path.read_text())
    except OSError as e:
        raise ConfigError(str(path), "file", f"cannot be read ({e.strerror or e})") from None
    except yaml.YAMLError as e:
        raise ConfigError(str(path), "file", f"is not valid YAML ({e})") from None
    if not isinstance(data, dict):
        raise ConfigError(
            str(path), "file", "is not a ROS 2 parameters file (a mapping of node names to ros__parameters)"
        )
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    for key in data:
        name = str(key).rstrip("/").rpartition("/")[2]
        if name in node_names and not node_key_matches(str(key), f"{ns}/{name}"):
            raise ConfigError(
                str(path),
                str(key),
                f"does not match the node {ns}/{name} (namespace {ns or '/'}), so its "
                f"parameters would be ignored: write '/**/{name}' to match {name} in any namespace",
            )


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="bringup", description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--arm",
        default="config/arms/helical_50mm.yaml",
        help="arm YAML: a path, package://cctm_model/config/arms/<arm>.yaml or an installed arm's name (default: %(default)s)",
    )
    ap.add_argument("--scenario", help="scenario YAML to run, then stop (default: run until Ctrl-C)")
    ap.add_argument("--namespace", default="", help="ROS namespace of the arm, e.g. /arm1")
    ap.add_argument(
        "--params-file",
        help="ROS 2 parameters YAML passed to every node, then its overlay for the arm "
        "(<dir>/<stem>/<arm>.yaml) when there is one",
    )
    ap.add_argument("--log-dir", default="log/bringup", help="child process logs (default: %(default)s)")
    ap.add_argument(
        "--startup-timeout",
        type=float,
        default=30.0,
        help="s to wait for the nodes, and with a scenario as long again for their first messages (default: %(default)s)",
    )
    ap.add_argument("--duration", type=float, help="without a scenario: stop after this many s")
    ap.add_argument(
        "--record",
        metavar="BAG",
        help="record the suite's topics into this rosbag2 mcap bag (cctm-bag record)",
    )
    ap.add_argument(
        "--record-topics",
        nargs="+",
        metavar="T",
        help="with --record: only these topics or patterns (default: the suite's)",
    )
    return ap


def main(argv=None) -> int:
    return run(parser().parse_args(argv))[0]


def run(args: argparse.Namespace) -> tuple[int, list[StepMeasurement]]:
    """Bring the suite up, run the scenario (if any), stop; -> (exit status, step results)."""

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    try:
        extra = []
        if args.record:
            extra.append(
                (
                    "recorder",
                    [
                        executable("cctm_model", "cctm-bag"),
                        "record",
                        "-o",
                        str(args.record),
                        "--arm-config",
                        str(args.arm),
                        "--namespace",
                        args.namespace or "/",
                        *(["--topics", *args.record_topics] if args.record_topics else []),
                    ],
                )
            )
        suite = Suite(
            args.arm,
            args.namespace,
            Path(args.params_file) if args.params_file else None,
            Path(args.log_dir),
            extra,
            record_topics=args.record_topics,
        )
        scenario = load_scenario(args.scenario, suite.arm) if args.scenario else None
    except ConfigError as e:
        say(f"bringup: {e}", file=sys.stderr)
        return 2, []

    stop = threading.Event()
    # SIGHUP: the terminal closed or the ssh session dropped; stop as on Ctrl-C. What bringup
    # prints from then on may find no terminal: say() drops it rather than stop half-way.
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, lambda *_: stop.set())

    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = suite.create_node(context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spinning = threading.Event()
    spinning.set()
    spinner = threading.Thread(target=lambda: _spin(executor, context, spinning), daemon=True)
    spinner.start()
    status = 0
    results: list[StepMeasurement] = []
    suite.start()
    say(
        f"bringup: {suite.arm.name}: started {', '.join(c.name for c in suite.children)} (logs in {args.log_dir})"
    )
    try:
        deadline = time.monotonic() + args.startup_timeout
        while (missing := suite.graph_ready()) and not stop.is_set():
            if suite.dead_children() or time.monotonic() > deadline:
                break
            time.sleep(0.1)
        dead = suite.dead_children()
        if dead or (missing and not stop.is_set()):
            for c in dead:
                say(f"bringup: {c.name} exited with code {c.proc.returncode}:\n{c.tail()}", file=sys.stderr)
            if missing and not dead:
                say(
                    f"bringup: nodes not on the graph after {args.startup_timeout:.0f} s: {', '.join(missing)}",
                    file=sys.stderr,
                )
            status = 1
        elif not stop.is_set():
            say("bringup: all nodes up")
            if scenario is not None:
                # On the graph is not yet sending: the first step's clock starts once every
                # stream a step is measured from has been heard, or its first steps would be
                # measured from nothing on a slow (loaded) machine.
                missing = wait_for_measurements(suite, stop, args.startup_timeout)
                if missing and not stop.is_set() and not suite.dead_children():
                    say(
                        f"bringup: nothing heard after {args.startup_timeout:.0f} s on {', '.join(missing)}",
                        file=sys.stderr,
                    )
                    status = 1
                elif not missing:
                    say(
                        f"bringup: scenario {scenario.name}: {len(scenario.steps)} steps, {scenario.duration:.0f} s"
                    )
                    results = run_scenario(suite, scenario, stop, on_step=lambda r: say(format_step(r)))
                    if len(results) < len(scenario.steps) and not stop.is_set():
                        status = 1
                    suite.command(
                        np.full(suite.arm.n_actuators, suite.arm.pressure_limits[0])
                    )  # vent before stopping
                    time.sleep(0.2)
            else:
                end = time.monotonic() + args.duration if args.duration else float("inf")
                while not stop.is_set() and time.monotonic() < end and not suite.dead_children():
                    stop.wait(0.2)
            for c in suite.dead_children():
                say(f"bringup: {c.name} died with code {c.proc.returncode}:\n{c.tail()}", file=sys.stderr)
                status = 1
    finally:
        codes = suite.stop()
        bad = {n: c for n, c in codes.items() if c not in (0, -signal.SIGINT, -signal.SIGTERM)}
        if bad and status == 0:
            say(f"bringup: unclean exit of {bad}", file=sys.stderr)
            status = 1
        say(f"bringup: stopped ({', '.join(f'{n}={c}' for n, c in codes.items())})")
        # Join the spinner before tearing rclpy down: a thread left inside a wait set when the
        # interpreter exits aborts the process (std::terminate).
        spinning.clear()
        spinner.join(timeout=5.0)
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return status, results


def _spin(executor, context, spinning: threading.Event):
    while spinning.is_set() and context.ok():
        try:
            executor.spin_once(timeout_sec=0.05)
        except Exception:
            if context.ok():
                raise


if __name__ == "__main__":
    sys.exit(main())
