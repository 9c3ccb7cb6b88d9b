"""cctm_msgs: the generated interfaces have the specified fields and survive CDR round trips.

Every field is filled with a non-default value (NaN in the helix fields, arrays of
length 3), serialized with rclpy, deserialized, and compared field by field (NaN-aware).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, Quaternion, Twist, Vector3
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Header

from cctm_msgs.msg import EquilibriumState, TagObservations
from cctm_msgs.srv import SolvePose, SolvePressures

# ----------------------------------------------------------------------------- helpers


def _is_message(value) -> bool:
    return hasattr(type(value), "get_fields_and_field_types")


def assert_msg_equal(expected, actual, path: str = "msg") -> None:
    """Recursive, field-by-field equality of ROS messages; NaN equals NaN."""
    assert type(actual) is type(expected), f"{path}: {type(actual)} != {type(expected)}"
    if _is_message(expected):
        for field in type(expected).get_fields_and_field_types():
            assert_msg_equal(getattr(expected, field), getattr(actual, field), f"{path}.{field}")
    elif isinstance(expected, float):
        if math.isnan(expected):
            assert math.isnan(actual), f"{path}: expected NaN, got {actual!r}"
        else:
            assert actual == expected, f"{path}: {actual!r} != {expected!r}"
    elif isinstance(expected, (str, bytes, bool, int)):
        assert actual == expected, f"{path}: {actual!r} != {expected!r}"
    elif isinstance(expected, Sequence) or hasattr(expected, "tolist"):  # list, array.array
        assert len(actual) == len(expected), f"{path}: length {len(actual)} != {len(expected)}"
        for i, (e, a) in enumerate(zip(expected, actual)):
            assert_msg_equal(e, a, f"{path}[{i}]")
    else:  # pragma: no cover - a new field type the helper does not know
        raise AssertionError(f"{path}: unhandled field type {type(expected)}")


def assert_every_field_set(msg) -> None:
    """Each top-level field differs from its default, so the round trip covers it."""
    default = type(msg)()
    for field in type(msg).get_fields_and_field_types():
        value, dflt = getattr(msg, field), getattr(default, field)
        if isinstance(value, float) and math.isnan(value):
            continue  # NaN is non-default for a float64 (default 0.0)
        assert value != dflt, f"{type(msg).__name__}.{field} left at its default {dflt!r}"


def round_trip(msg):
    data = serialize_message(msg)
    assert isinstance(data, bytes) and len(data) > 0
    back = deserialize_message(data, type(msg))
    # Serializing the decoded message again gives the same values in as many bytes. Not the
    # same bytes: the rmw serializer leaves CDR alignment padding uninitialised (seen once in
    # CI-like runs: 4 padding bytes before a float64[] differed).
    again = serialize_message(back)
    assert len(again) == len(data)
    assert_msg_equal(deserialize_message(again, type(msg)), back)
    return back


def header(sec: int = 1_700_000_123, nanosec: int = 456_789_012, frame: str = "arm_base") -> Header:
    return Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame)


def twist(vx, vy, vz, wx, wy, wz) -> Twist:
    return Twist(linear=Vector3(x=vx, y=vy, z=vz), angular=Vector3(x=wx, y=wy, z=wz))


def pose(x, y, z, qx, qy, qz, qw) -> Pose:
    return Pose(position=Point(x=x, y=y, z=z), orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))


# ------------------------------------------------------------------------------ fixtures


@pytest.fixture
def equilibrium_state() -> EquilibriumState:
    return EquilibriumState(
        header=header(),
        twist=twist(0.181, -0.0042, 0.0031, 0.07, -0.93, 0.41),
        actuator_names=["muscle_a", "muscle_b", "muscle_c"],
        pressures=[152_000.25, 0.0625, 47_500.5],
        free_lengths=[0.1875, 0.2001, 0.19375],
        arc_length=0.1912,
        curvature=1.0165,
        bending_plane_angle=-2.356,
        torsion=0.41,
        helix_radius=float("nan"),
        helix_pitch=float("nan"),
        tip_pose=pose(0.172, -0.031, 0.069, 0.011, -0.42, 0.19, 0.887),
        loaded=True,
        section_names=["lower", "upper"],
        section_twists=[twist(0.2, 0.0, 0.0, 0.01, -0.5, 0.2), twist(0.19, 0.001, 0.0, -0.02, 0.3, -0.6)],
    )


@pytest.fixture
def tag_observations() -> TagObservations:
    return TagObservations(
        header=header(sec=42, nanosec=999_999_999, frame="camera_optical"),
        tag_ids=[3, 17, -1],
        arc_positions=[0.0, 0.5, 1.0],
        poses=[
            pose(0.01, 0.02, 0.5, 0.0, 0.0, 0.0, 1.0),
            pose(0.11, -0.02, 0.48, 0.1, 0.2, 0.3, 0.927),
            pose(0.19, -0.05, 0.45, -0.3, 0.1, 0.0, 0.949),
        ],
        position_stddev=[0.001, 0.0015, 0.0025],
        orientation_stddev=[0.01, 0.02, 0.035],
    )


# --------------------------------------------------------------------------------- schema

EXPECTED_FIELDS = {
    EquilibriumState: {
        "header": "std_msgs/Header",
        "twist": "geometry_msgs/Twist",
        "actuator_names": "sequence<string>",
        "pressures": "sequence<double>",
        "free_lengths": "sequence<double>",
        "arc_length": "double",
        "curvature": "double",
        "bending_plane_angle": "double",
        "torsion": "double",
        "helix_radius": "double",
        "helix_pitch": "double",
        "tip_pose": "geometry_msgs/Pose",
        "loaded": "boolean",
        "section_names": "sequence<string>",
        "section_twists": "sequence<geometry_msgs/Twist>",
    },
    TagObservations: {
        "header": "std_msgs/Header",
        "tag_ids": "sequence<int32>",
        "arc_positions": "sequence<double>",
        "poses": "sequence<geometry_msgs/Pose>",
        "position_stddev": "sequence<double>",
        "orientation_stddev": "sequence<double>",
    },
    SolvePressures.Request: {
        "desired_twist": "geometry_msgs/Twist",
        "weights": "sequence<double>",
    },
    SolvePressures.Response: {
        "actuator_names": "sequence<string>",
        "pressures": "sequence<double>",
        "achieved_twist": "geometry_msgs/Twist",
        "residual": "double",
        "feasible": "boolean",
        "message": "string",
    },
    SolvePose.Request: {
        "target": "geometry_msgs/PoseStamped",
        "position_only": "boolean",
        "weights": "sequence<double>",
    },
    SolvePose.Response: {
        "actuator_names": "sequence<string>",
        "pressures": "sequence<double>",
        "reached_pose": "geometry_msgs/Pose",
        "position_error": "double",
        "orientation_error": "double",
        "feasible": "boolean",
        "message": "string",
    },
}


@pytest.mark.parametrize("msg_type", list(EXPECTED_FIELDS), ids=lambda t: t.__qualname__)
def test_fields_match_spec(msg_type):
    # dict order is the declaration order, which is also the wire order
    assert list(msg_type.get_fields_and_field_types().items()) == list(EXPECTED_FIELDS[msg_type].items())


def test_solve_pressures_request_and_response_round_trip():
    """Both halves of the service carry every field through CDR (what a client and the
    node exchange), the variable-length arrays included."""
    twist = Twist(linear=Vector3(x=0.4, y=-0.01, z=0.02), angular=Vector3(x=-4.2, y=0.3, z=math.nan))
    req = SolvePressures.Request(desired_twist=twist, weights=[1.0, 2.0, 0.0, 0.5, 1e-3, 7.0])
    res = SolvePressures.Response(
        actuator_names=["m1", "m2", "m3"],
        pressures=[1e5, 0.0, 3.8e5],
        achieved_twist=twist,
        residual=0.25,
        feasible=True,
        message="desired twist reached",
    )
    for msg in (req, res):
        assert_every_field_set(msg)
        assert_msg_equal(msg, round_trip(msg))


def test_solve_pose_request_and_response_round_trip():
    from geometry_msgs.msg import PoseStamped

    target = PoseStamped(header=header(), pose=pose(0.4, -0.01, 0.02, 0.0, 0.0, 0.3826834, 0.9238795))
    req = SolvePose.Request(target=target, position_only=True, weights=[1.0, 2.0, 0.5])
    res = SolvePose.Response(
        actuator_names=["m1", "m2", "m3"],
        pressures=[1e5, 0.0, 3.8e5],
        reached_pose=target.pose,
        position_error=1.5e-3,
        orientation_error=math.nan,
        feasible=True,
        message="target reached",
    )
    for msg in (req, res):
        assert_every_field_set(msg)
        assert_msg_equal(msg, round_trip(msg))


# ----------------------------------------------------------------------------- round trips


def test_equilibrium_state_round_trip(equilibrium_state):
    assert_every_field_set(equilibrium_state)
    back = round_trip(equilibrium_state)
    assert_msg_equal(equilibrium_state, back)
    assert math.isnan(back.helix_radius) and math.isnan(back.helix_pitch)
    assert list(back.actuator_names) == ["muscle_a", "muscle_b", "muscle_c"]
    assert back.header.frame_id == "arm_base"
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == (1_700_000_123, 456_789_012)


def test_equilibrium_state_finite_helix_round_trip(equilibrium_state):
    equilibrium_state.helix_radius = 0.0734
    equilibrium_state.helix_pitch = -0.0191
    back = round_trip(equilibrium_state)
    assert_msg_equal(equilibrium_state, back)
    assert back.helix_radius == 0.0734 and back.helix_pitch == -0.0191


def test_tag_observations_round_trip(tag_observations):
    assert_every_field_set(tag_observations)
    back = round_trip(tag_observations)
    assert_msg_equal(tag_observations, back)
    assert list(back.tag_ids) == [3, 17, -1]
    assert len(back.poses) == 3 and back.poses[1].orientation.w == 0.927


def test_tag_observations_empty_round_trip():
    msg = TagObservations(header=header())
    assert_msg_equal(msg, round_trip(msg))


def test_solve_pressures_request_round_trip():
    req = SolvePressures.Request(
        desired_twist=twist(0.19, 0.001, -0.002, 0.3, -1.1, 0.25),
        weights=[1.0, 0.5, 0.5, 2.0, 2.0, 0.25],
    )
    assert_every_field_set(req)
    assert_msg_equal(req, round_trip(req))


def test_solve_pressures_response_round_trip():
    res = SolvePressures.Response(
        actuator_names=["muscle_a", "muscle_b", "muscle_c"],
        pressures=[250_000.0, 12_345.678, 0.5],
        achieved_twist=twist(0.188, 0.0012, -0.0019, 0.29, -1.05, 0.26),
        residual=0.0731,
        feasible=True,
        message="converged in 12 iterations; µ-check: ünïcödé ok",
    )
    assert_every_field_set(res)
    back = round_trip(res)
    assert_msg_equal(res, back)
    assert back.feasible is True
    assert back.message == res.message


def test_nan_inside_arrays_round_trips(equilibrium_state):
    equilibrium_state.pressures = [float("nan"), -0.0, float("inf")]
    back = round_trip(equilibrium_state)
    assert_msg_equal(equilibrium_state, back)
    assert math.copysign(1.0, back.pressures[1]) == -1.0
