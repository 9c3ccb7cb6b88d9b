"""The simulated suite of one arm as bringup runs it: its child processes (regulator_sim,
camera_sim, model_node, inverse_node, with a tag layout fit_node, and a recorder), the
in-process rclpy node that commands them and hears their states, and a scenario's steps
commanded and measured through it.

(Over 400 lines: the processes, the monitor node and the scenario's steps are one run's
parts, started and stopped together.)"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cctm_model import ArmModel
from cctm_model.config import resolve_config
from cctm_model.topics import (
    CAMERA_TAGS,
    DESIRED_POSITION,
    EQUILIBRIUM_STATE,
    MEASURED_STATE,
    SETPOINT,
    STANDARD_ATMOSPHERE,
    arm_base_frame,
    regulator_topics,
    resolve_name,
)

from .params_files import arm_params_files, check_params_file
from .processes import Child, executable, kill_after_stack_dump, kill_group, say
from .scenario import Scenario

NODES = (
    ("cctm_sim_driver", "regulator_sim"),
    ("cctm_sim_driver", "camera_sim"),
    ("cctm_model", "model_node"),
    ("cctm_model", "inverse_node"),
)
#: Started too when the arm has a tag layout (it fits the measured twist to the detections).
TAG_NODES = (("cctm_model", "fit_node"),)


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
        # A path, package://<pkg>/<path> or a bare arm name; the children get the file's
        # absolute path.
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
            Child(name, [executable(pkg, name), *ros_args], self._log(name)) for pkg, name in self.nodes
        ]
        for name, cmd in extra_nodes or []:
            death = signal.SIGTERM if name == "recorder" else signal.SIGKILL
            self.children.append(Child(name, cmd, self._log(name), death_signal=death))
        #: The recorder's --topics (None: its default, the suite's topics); see graph_ready.
        self.record_topics = record_topics
        self.env = dict(os.environ)
        self.env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        self.env["PYTHONUNBUFFERED"] = "1"
        self.node = None
        self._up: set[str] = set()  # children seen up (graph_ready)
        self._state = _Newest()  # model_node's
        self._tags = _Newest()  # camera_sim's
        self._measured = _Newest()  # fit_node's twist fitted to the tags

    # --- processes ---------------------------------------------------------------------

    def _log(self, name: str) -> Path | None:
        return self.log_dir / f"{name}.log" if self.log_dir else None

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
                    f"bringup: {child.name} still running {timeout:g} s after being told to stop: "
                    "its stacks (SIGUSR1) are in its log; killing it",
                    file=sys.stderr,
                )
                kill_after_stack_dump(child.proc)
            kill_group(child.proc.pid)  # anything the child left in its process group
            codes[child.name] = child.proc.returncode
        return codes

    # --- the driver node ---------------------------------------------------------------

    def _topic(self, name: str) -> str:
        return resolve_name(name, self.namespace)

    def create_node(self, context):
        import rclpy
        from sensor_msgs.msg import FluidPressure

        from cctm_msgs.msg import EquilibriumState, TagObservations

        self.node = node = rclpy.create_node("bringup", context=context)
        from geometry_msgs.msg import PointStamped

        self.setpoint_pubs = [
            node.create_publisher(FluidPressure, self._topic(t), 10)
            for t in regulator_topics(self.arm.actuator_names, SETPOINT)
        ]
        self.target_pub = node.create_publisher(PointStamped, self._topic(DESIRED_POSITION), 10)
        # The monitor looks at what it hears only now and then (latest(): a step's end, the wait
        # for the first measurements, a target's frame), but model_node publishes its state
        # with every pressure set (~1000 messages/s at 3 x 1 kHz of regulators), and no
        # lower-rate topic carries what a step is measured from. So each stream's newest
        # message is kept as heard (raw, serialised bytes, over the last one) and deserialised
        # only when looked at; keep last 1, reliable as the writers are. (What is left, most of
        # the monitor's CPU, is bringup's single-threaded executor waking for each message:
        # ~0.35 ms each in Python, against ~0.07 ms on the events executor.)
        for slot, kind, topic in (
            (self._state, EquilibriumState, EQUILIBRIUM_STATE),
            (self._tags, TagObservations, CAMERA_TAGS),
            (self._measured, EquilibriumState, MEASURED_STATE),
        ):
            slot.subscribe(node, kind, self._topic(topic))
        return node

    def _on_state(self, msg):
        """model_node's state heard (as a message)."""
        self._state.set(msg)

    def _on_tags(self, msg):
        self._tags.set(msg)

    def _on_measured(self, msg):
        self._measured.set(msg)

    def latest(self):
        """The newest (model_node state, camera tags, fit_node state) heard, None for a stream
        not heard yet."""
        return self._state.get(), self._tags.get(), self._measured.get()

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
            missing = self._not_recorded_yet(recorder)
        if not missing:
            self._up.update(c.name for c in self.children)
        return missing

    def _not_recorded_yet(self, recorder: Child) -> list[str]:
        """The suite's topics the recorder is to record (setpoints, camera tags, states) that
        its node has not subscribed to yet, as "recorder on <topic>"."""
        from cctm_model.ros.bag.record import make_selector

        recorded = make_selector(self.record_topics, self.namespace or "/")
        suite = [*regulator_topics(self.arm.actuator_names, SETPOINT), CAMERA_TAGS, EQUILIBRIUM_STATE]
        suite += [MEASURED_STATE] if self.arm.tags is not None else []
        wanted = [t for t in map(self._topic, suite) if recorded(t)]
        node_name = f"cctm_bag_recorder_{recorder.proc.pid}"  # cctm-bag record's node (ros_session)
        return [
            f"recorder on {t}"
            for t in wanted
            if not any(i.node_name == node_name for i in self.node.get_subscriptions_info_by_topic(t))
        ]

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
        the frame model_node names in its state (before it is heard, the default
        <ns>/arm_base, as inverse_node's)."""
        from geometry_msgs.msg import Point, PointStamped

        state, _, _ = self.latest()
        msg = PointStamped(point=Point(x=float(position[0]), y=float(position[1]), z=float(position[2])))
        msg.header.frame_id = (
            state.header.frame_id
            if state is not None and state.header.frame_id
            else arm_base_frame(self.namespace or "/")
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
        if state is None:
            return result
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
            result.model_tip, result.tag_tip, result.extra["tag_s"] = self._farthest_tag_tips(xi, tags)
        else:
            result.model_tip = matrix_from_pose(state.tip_pose)[:3, 3]
        return result

    def _farthest_tag_tips(self, xi: np.ndarray, tags) -> tuple[np.ndarray, np.ndarray, float]:
        """Camera frame (a tag layout): the detections aligned by the base tag, compared at
        the farthest tag seen; -> (model's position of it, tags' position of it, its s)."""
        from cctm_model.ros.convert import matrix_from_pose

        layout, ids = self.arm.tags, list(tags.tag_ids)
        far = max(ids, key=lambda i: layout.marker(i).s)
        g = self.arm.tag_poses(xi, [layout.base, far])
        base_from_camera = g[0] @ np.linalg.inv(matrix_from_pose(tags.poses[ids.index(layout.base)]))
        tag_tip = (base_from_camera @ matrix_from_pose(tags.poses[ids.index(far)]))[:3, 3]
        return g[1, :3, 3], tag_tip, layout.marker(far).s


class _Newest:
    """The newest message of one stream: the executor's callback keeps it serialised, as
    heard (no conversion per message); get() deserialises it once, when someone looks.
    Thread-safe (the executor's thread hears, the scenario's looks)."""

    def __init__(self):
        self._lock = threading.Lock()
        self._kind = None  # the message type, once subscribed
        self._raw = None  # bytes heard and not looked at yet
        self._msg = None

    def subscribe(self, node, kind, topic: str):
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        self._kind = kind
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)
        return node.create_subscription(kind, topic, self._heard, qos, raw=True)

    def _heard(self, raw: bytes) -> None:
        with self._lock:
            self._raw = raw

    def set(self, msg) -> None:
        """A message heard as a message (no deserialisation needed)."""
        with self._lock:
            self._raw, self._msg = None, msg

    def get(self):
        """The newest message, None before any."""
        with self._lock:
            if self._raw is not None:
                from rclpy.serialization import deserialize_message

                self._msg = deserialize_message(self._raw, self._kind)
                self._raw = None
            return self._msg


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
        f"{r.label:<14} p [kPa] {measured} | bend {r.curvature:6.3f} rad "
        f"torsion {r.torsion:+7.3f} rad | tip model {fmt(r.model_tip)} tags {fmt(r.tag_tip)}{err}"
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
