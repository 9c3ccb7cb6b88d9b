"""Conversions between numpy arrays of the core and ROS messages; SI units throughout."""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, Quaternion, Twist, Vector3
from sensor_msgs.msg import FluidPressure
from std_msgs.msg import Header

from ..arm.equilibrium import ArmEquilibrium
from ..lie.se3 import matrix_to_quaternion, quaternion_to_matrix
from ..topics import absolute_from_gauge, ns_to_sec_nanosec


def fluid_pressure(
    gauge: float, atmosphere: float, stamp: Time, frame_id: str, variance: float = 0.0
) -> FluidPressure:
    """Gauge pressure [Pa] -> FluidPressure carrying the absolute pressure (gauge + atmosphere) [Pa];
    ``variance`` [Pa^2] of the absolute reading (0 = unknown, as the message defines)."""
    return FluidPressure(
        header=Header(stamp=stamp, frame_id=frame_id),
        fluid_pressure=absolute_from_gauge(float(gauge), atmosphere),
        variance=float(variance),
    )


def pose_from_matrix(T: np.ndarray) -> Pose:
    """4x4 homogeneous transform [m] -> geometry_msgs/Pose."""
    return poses_from_matrices(np.asarray(T)[None])[0]


def poses_from_matrices(Ts: np.ndarray) -> list[Pose]:
    """(N, 4, 4) homogeneous transforms [m] -> N geometry_msgs/Pose. One batched quaternion
    conversion: a per-pose numpy call costs ~50 us, which made most of model_node's latency."""
    Ts = np.asarray(Ts, dtype=float)
    rows = np.concatenate([Ts[:, :3, 3], matrix_to_quaternion(Ts[:, :3, :3])], axis=1).tolist()
    return [
        Pose(position=Point(x=px, y=py, z=pz), orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))
        for px, py, pz, qx, qy, qz, qw in rows
    ]


def matrix_from_pose(pose: Pose) -> np.ndarray:
    """geometry_msgs/Pose -> 4x4 homogeneous transform (quaternion normalised; zero = identity)."""
    q = np.array(
        [pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w], dtype=float
    )
    T = np.eye(4)
    if np.any(q):
        T[:3, :3] = quaternion_to_matrix(q)
    T[:3, 3] = [pose.position.x, pose.position.y, pose.position.z]
    return T


def twist_to_msg(xi: np.ndarray) -> Twist:
    """[vx, vy, vz, wx, wy, wz] (body-frame strain per unit s) -> geometry_msgs/Twist."""
    xi = [float(x) for x in xi]
    return Twist(linear=Vector3(x=xi[0], y=xi[1], z=xi[2]), angular=Vector3(x=xi[3], y=xi[4], z=xi[5]))


def twist_from_msg(t: Twist) -> np.ndarray:
    return np.array([t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z], dtype=float)


def ns_to_stamp(ns: int) -> Time:
    """[ns] -> builtin_interfaces/Time."""
    sec, nanosec = ns_to_sec_nanosec(ns)
    return Time(sec=sec, nanosec=nanosec)


def fill_equilibrium_state(
    state, eq: ArmEquilibrium, header: Header | None = None, twist: Twist | None = None
):
    """Write an equilibrium (model_node's, or fit_node's measured one) into a
    cctm_msgs/EquilibriumState, in place (the nodes reuse one message): the whole-arm twist,
    pressures and free lengths, shape, tip pose (its rotation exactly the twist's for one
    unloaded section), loaded, and the section twists (one entry, the twist, for one
    section). ``twist``: the Twist message of eq.twist when the caller already has it.
    Returns ``state``."""
    if header is not None:
        state.header = header
    state.twist = twist_to_msg(eq.twist) if twist is None else twist
    state.pressures = eq.pressures.tolist()
    state.free_lengths = eq.lengths.tolist()
    shape = eq.shape
    state.arc_length = shape.arc_length
    state.curvature = shape.curvature
    state.bending_plane_angle = shape.bending_plane_angle
    state.torsion = shape.torsion
    state.helix_radius = shape.helix_radius
    state.helix_pitch = shape.helix_pitch
    pose = state.tip_pose
    pose.position.x, pose.position.y, pose.position.z = eq.tip_pose[:3, 3].tolist()
    q = pose.orientation
    q.x, q.y, q.z, q.w = eq.tip_quaternion.tolist()
    state.loaded = eq.loaded
    twists = eq.section_twists
    state.section_twists = [state.twist] if len(twists) == 1 else [twist_to_msg(x) for x in twists.tolist()]
    return state
