"""The suite's shared contract: topic names, namespaces, frames, diagnostics names, pressure
units and stamps (no rclpy).

Every node, the bag tools, the simulator and the benchmarks take these from here, so a topic
name, a frame name or the atmosphere is written once. Topic names are relative (one namespace per arm)
except the global ones; a pressure topic carries ABSOLUTE Pa (sensor_msgs/FluidPressure is
defined so) while the muscle model works in gauge Pa.
"""

from __future__ import annotations

import re
from typing import Iterable

__all__ = [
    "STANDARD_ATMOSPHERE",
    "PRESSURE",
    "SETPOINT",
    "EQUILIBRIUM_TWIST",
    "EQUILIBRIUM_BACKBONE",
    "EQUILIBRIUM_STATE",
    "EQUILIBRIUM_MARKERS",
    "EQUILIBRIUM_TIP",
    "CAMERA_TAGS",
    "MEASURED_TWIST",
    "MEASURED_STATE",
    "MEASURED_BACKBONE",
    "DESIRED_TWIST",
    "SOLVE_PRESSURES",
    "DESIRED_POSE",
    "DESIRED_POSITION",
    "SOLVE_POSE",
    "DIAGNOSTICS",
    "GLOBAL_TOPICS",
    "SUITE_TOPICS",
    "FLUID_PRESSURE_TYPE",
    "TAG_OBSERVATIONS_TYPE",
    "EQUILIBRIUM_STATE_TYPE",
    "CCTM_TYPES",
    "regulator_topic",
    "regulator_topics",
    "parse_regulator_topic",
    "normalize_namespace",
    "resolve_name",
    "ARM_BASE_FRAME",
    "CAMERA_FRAME",
    "frame_in_namespace",
    "arm_base_frame",
    "camera_frame",
    "frame_id_problem",
    "diagnostic_name",
    "diagnostic_hardware_id",
    "gauge_from_absolute",
    "absolute_from_gauge",
    "stamp_to_ns",
    "ns_to_sec_nanosec",
    "ns_to_seconds",
    "seconds_to_ns",
]

#: Standard atmosphere [Pa], the default of every node's ``atmospheric_pressure``.
STANDARD_ATMOSPHERE = 101325.0

# --- topic names ------------------------------------------------------------------------

#: The two kinds of per-actuator regulator topic: ``regulators/<actuator>/<kind>``.
PRESSURE = "pressure"  # measured, published by the regulators
SETPOINT = "setpoint"  # commanded, subscribed by the regulators

EQUILIBRIUM_TWIST = "equilibrium/twist"
EQUILIBRIUM_BACKBONE = "equilibrium/backbone"
EQUILIBRIUM_STATE = "equilibrium/state"
EQUILIBRIUM_MARKERS = "equilibrium/markers"
EQUILIBRIUM_TIP = "equilibrium/tip"
CAMERA_TAGS = "camera/tags"
MEASURED_TWIST = "measured/twist"
MEASURED_STATE = "measured/state"
MEASURED_BACKBONE = "measured/backbone"
DESIRED_TWIST = "desired_twist"
SOLVE_PRESSURES = "solve_pressures"
#: Tip targets of inverse_node (issue 11): PoseStamped, PointStamped, cctm_msgs/srv/SolvePose.
DESIRED_POSE = "desired_pose"
DESIRED_POSITION = "desired_position"
SOLVE_POSE = "solve_pose"
#: Aggregated by convention: every node publishes here, whatever its namespace.
DIAGNOSTICS = "/diagnostics"

#: Topics that stay where they are when a bag is played into a namespace.
GLOBAL_TOPICS = (DIAGNOSTICS, "/clock", "/rosout", "/tf", "/tf_static", "/parameter_events")

#: The suite's topics as record patterns ('*' matches one name component).
SUITE_TOPICS = (
    f"regulators/*/{PRESSURE}",
    f"regulators/*/{SETPOINT}",
    "equilibrium/*",
    "measured/*",
    CAMERA_TAGS,
    DESIRED_TWIST,
    DIAGNOSTICS,
)

FLUID_PRESSURE_TYPE = "sensor_msgs/msg/FluidPressure"
TAG_OBSERVATIONS_TYPE = "cctm_msgs/msg/TagObservations"
EQUILIBRIUM_STATE_TYPE = "cctm_msgs/msg/EquilibriumState"
#: The suite's own message types (their definitions are embedded in every bag it writes).
CCTM_TYPES = (EQUILIBRIUM_STATE_TYPE, TAG_OBSERVATIONS_TYPE)

_KINDS = (PRESSURE, SETPOINT)
_REGULATOR_TOPIC = re.compile(
    r"^(?:(?P<ns>(?:/[^/]+)*)/)?regulators/(?P<actuator>[^/]+)/(?P<kind>pressure|setpoint)$"
)


def regulator_topic(actuator: str, kind: str) -> str:
    """``regulators/<actuator>/<kind>`` (relative), kind PRESSURE or SETPOINT."""
    if kind not in _KINDS:
        raise ValueError(f"regulator topic kind must be one of {_KINDS}, got {kind!r}")
    return f"regulators/{actuator}/{kind}"


def regulator_topics(actuators: Iterable[str], kind: str) -> list[str]:
    """One :func:`regulator_topic` per actuator, in the given order."""
    return [regulator_topic(a, kind) for a in actuators]


def parse_regulator_topic(topic: str) -> tuple[str, str, str] | None:
    """``/<ns>/regulators/<a>/<kind>`` -> (namespace '' or '/ns', actuator, kind); None otherwise."""
    m = _REGULATOR_TOPIC.match(topic)
    if m is None:
        return None
    return m["ns"] or "", m["actuator"], m["kind"]


# --- namespaces -------------------------------------------------------------------------


def normalize_namespace(namespace: str | None) -> str:
    """'' or None or '/' -> '' ; 'arm1', '/arm1/' -> '/arm1'."""
    ns = (namespace or "").strip("/")
    return f"/{ns}" if ns else ""


def resolve_name(name: str, namespace: str | None = "/") -> str:
    """A topic name resolved in ``namespace``: absolute names unchanged, relative ones prefixed."""
    if not name:
        raise ValueError("empty topic name")
    if name.startswith("/"):
        return name
    return f"{normalize_namespace(namespace)}/{name}"


# --- frames -----------------------------------------------------------------------------
#
# One arm, one namespace, one set of frames: the frames of the arm in namespace /arm1 are
# ``arm1/arm_base`` and ``arm1/camera``, so two arms never share a frame. Frame ids follow
# tf2: no leading '/' (tf2 refuses "/arm1/arm_base" in a lookup). In the root namespace
# they are the bare names.

#: The arm's base frame (s = 0 of the backbone): every pose the nodes publish is in it.
ARM_BASE_FRAME = "arm_base"
#: The frame of a camera's tag detections (camera_sim's, a detector's).
CAMERA_FRAME = "camera"


def frame_in_namespace(frame: str, namespace: str | None) -> str:
    """``frame`` of the arm in ``namespace``: '/lab/arm1' -> 'lab/arm1/<frame>', root -> '<frame>'."""
    problem = frame_id_problem(frame)
    if problem:
        raise ValueError(f"frame {frame!r}: {problem}")
    return _in_namespace(frame, namespace)


def _in_namespace(name: str, namespace: str | None) -> str:
    ns = normalize_namespace(namespace)
    return f"{ns[1:]}/{name}" if ns else name


def arm_base_frame(namespace: str | None) -> str:
    """The default base frame of the arm in ``namespace`` ('/arm1' -> 'arm1/arm_base')."""
    return frame_in_namespace(ARM_BASE_FRAME, namespace)


def camera_frame(namespace: str | None) -> str:
    """The default camera frame of the arm in ``namespace`` ('/arm1' -> 'arm1/camera')."""
    return frame_in_namespace(CAMERA_FRAME, namespace)


def frame_id_problem(frame_id: str) -> str | None:
    """Why ``frame_id`` is not a usable tf2 frame id, or None when it is."""
    if not isinstance(frame_id, str) or not frame_id.strip():
        return "must be a non-empty frame name"
    if frame_id != frame_id.strip() or any(c.isspace() for c in frame_id):
        return f"must not contain white space, got {frame_id!r}"
    if frame_id.startswith("/"):
        return f"must not start with '/' (tf2 frame ids have none): use {frame_id.lstrip('/')!r}"
    if frame_id.endswith("/") or "//" in frame_id:
        return f"must not have an empty path component, got {frame_id!r}"
    return None


# --- diagnostics names ------------------------------------------------------------------
#
# Every node publishes on the global /diagnostics, so the names carry the namespace: two
# arms' statuses never collide in an aggregator. A status is called
# '<ns>/<node>: <item>' ('arm1/model_node: equilibrium'; 'model_node: equilibrium' at the
# root) and its hardware_id is the arm: '<ns>/<arm name>' ('arm1/helical_50mm').


def diagnostic_name(namespace: str | None, node_name: str, item: str) -> str:
    """The name of a node's status: '<ns>/<node>: <item>' (no leading '/'), '<node>: <item>' at the root."""
    if not node_name or "/" in node_name:
        raise ValueError(f"node name must be a plain name, got {node_name!r}")
    return f"{_in_namespace(node_name, namespace)}: {item}"


def diagnostic_hardware_id(namespace: str | None, arm_name: str) -> str:
    """The hardware_id of every status about the arm ``arm_name`` in ``namespace``: '<ns>/<arm>'."""
    if not arm_name:
        raise ValueError("empty arm name")
    return _in_namespace(arm_name, namespace)


# --- pressure ---------------------------------------------------------------------------


def gauge_from_absolute(absolute, atmosphere: float = STANDARD_ATMOSPHERE):
    """Absolute pressure [Pa] (FluidPressure.fluid_pressure) -> gauge [Pa] (the model's);
    scalars or arrays."""
    return absolute - atmosphere


def absolute_from_gauge(gauge, atmosphere: float = STANDARD_ATMOSPHERE):
    """Gauge pressure [Pa] -> absolute [Pa] (what a FluidPressure carries); scalars or arrays."""
    return gauge + atmosphere


# --- stamps -----------------------------------------------------------------------------

_NS = 1_000_000_000


def stamp_to_ns(stamp) -> int:
    """builtin_interfaces/Time (rclpy's or a decoded rosbags one: anything with sec, nanosec) -> ns."""
    return int(stamp.sec) * _NS + int(stamp.nanosec)


def ns_to_sec_nanosec(ns: int) -> tuple[int, int]:
    """ns -> (sec, nanosec) of a builtin_interfaces/Time (nanosec in [0, 1e9) also for ns < 0)."""
    sec, nanosec = divmod(int(ns), _NS)
    return sec, nanosec


def ns_to_seconds(ns) -> float:
    """Nanoseconds (int or array) -> seconds."""
    return ns * 1e-9


def seconds_to_ns(seconds: float) -> int:
    """Seconds -> nanoseconds, rounded to the nearest."""
    return int(round(seconds * 1e9))
