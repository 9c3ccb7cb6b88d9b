"""camera_sim's parameters: their declarations (names, defaults, descriptors, in the order
the node declares them) and the checks of their values that need no node."""

from __future__ import annotations

import math
from functools import partial

from cctm_model.lie.se3 import pose_from_xyz_rpy
from cctm_model.ros import params
from cctm_model.topics import arm_base_frame

from .truth import DEFAULT_TAG_ARC_POSITIONS

MAX_GRAVITY = 1000.0  # [m/s^2]: 100 g, far beyond any rig; larger is a typo
MAX_HYSTERESIS = 0.1  # [m]: a quarter of a muscle's length; larger is a typo
# Beside the arm at mid-length, 0.6 m away on the base +z side, where every shipped layout
# mounts its tags, looking along -z (optical frame: z forward, x along the arm).
DEFAULT_CAMERA_POSE = (0.2, 0.0, 0.6, math.pi, 0.0, 0.0)  # x y z [m], roll pitch yaw [rad]
# Options that only a tag layout uses, and their defaults (warned about when set without one).
# (camera_frame_id's default, <ns>/camera, depends on the namespace: added per node.)
LAYOUT_DEFAULTS = {
    "camera_pose": list(DEFAULT_CAMERA_POSE),
    "dropout_probability": 0.0,
    "outlier_probability": 0.0,
    "outlier_distance": 0.1,
}


# One rule for a camera pose: the core's conversion refuses what it cannot use.
check_camera_pose = partial(params.reason, pose_from_xyz_rpy)


def declare_tag_parameters(node, layout) -> tuple[list[float], list[int]]:
    """The tags (a tag ``layout``'s own, fixed, when the arm has one) and their noise;
    -> (tag_arc_positions, tag_ids)."""
    # With a layout, the defaults are the layout's own, so reading them tells the truth.
    layout_s = None if layout is None else [m.s for m in layout.markers]
    arc = params.declare(
        node,
        "tag_arc_positions",
        layout_s or list(DEFAULT_TAG_ARC_POSITIONS),
        "Normalised arc position s in [0, 1] of each tag on the backbone (arms without a tag "
        "layout; with one: the layout's, fixed)",
        array_of=float,
        read_only=True,
    )
    ids = params.declare(
        node,
        "tag_ids",
        [] if layout is None else layout.ids,
        "Tag id of each tag (int32, unique), one per tag_arc_positions entry; empty = 0 .. k-1 "
        "(with a tag layout: the layout's, fixed)",
        array_of=int,
    )
    params.declare(
        node,
        "position_noise",
        0.01,
        "Tag localisation error, 1 sigma per axis [m], in the frame of the poses",
        range_=(0.0, 1.0),
    )
    params.declare(
        node,
        "orientation_noise",
        0.02,
        "Tag orientation error, 1 sigma angle about a random axis [rad]",
        range_=(0.0, math.pi),
    )
    return arc, ids


def declare_frame_parameters(node, camera_frame_default: str) -> None:
    """The frames of camera/tags, the camera's pose and a tag layout's detection faults."""
    params.declare(
        node,
        "frame_id",
        arm_base_frame(node.get_namespace()),
        "frame_id of camera/tags for an arm without a tag layout (poses in the arm base frame); "
        "default <ns>/arm_base, as fit_node's base_frame_id",
        constraints="a tf2 frame id: non-empty, no leading '/'",
    )
    params.declare(
        node,
        "camera_frame_id",
        camera_frame_default,
        "frame_id of camera/tags for an arm with a tag layout (poses in the camera frame); "
        "default <ns>/camera",
        constraints="a tf2 frame id: non-empty, no leading '/'",
    )
    params.declare(
        node,
        "camera_pose",
        LAYOUT_DEFAULTS["camera_pose"],
        "Camera pose in the arm base frame: x y z [m], roll pitch yaw [rad] (URDF rpy; camera "
        "optical frame, z forward)",
        array_of=float,
        constraints="6 finite numbers",
    )
    params.declare(
        node,
        "dropout_probability",
        LAYOUT_DEFAULTS["dropout_probability"],
        "Chance that a tag (the base tag included) is missing from a capture",
        range_=(0.0, 1.0),
    )
    params.declare(
        node,
        "outlier_probability",
        LAYOUT_DEFAULTS["outlier_probability"],
        "Chance that a seen tag is an outlier, displaced by outlier_distance",
        range_=(0.0, 1.0),
    )
    params.declare(
        node,
        "outlier_distance",
        LAYOUT_DEFAULTS["outlier_distance"],
        "Displacement of an outlier tag in a random direction [m]",
        range_=(0.0, 10.0),
    )


def declare_truth_parameters(node) -> None:
    """The truth_* parameters: how the simulated arm differs from the nominal model."""
    params.declare(
        node,
        "truth_bending_stiffness",
        -1.0,
        "Kbar_kappa of the truth arm [m^2]; -1 = the nominal muscle's",
        range_=(-1.0, 1.0),
        constraints="-1 or >= 0",
    )
    params.declare(
        node,
        "truth_torsion_stiffness",
        0.0,
        "Torsion stiffness of the truth arm [m^2] (paper: 0)",
        range_=(0.0, 1.0),
    )
    params.declare(
        node,
        "truth_length_scatter",
        [],
        "Relative scatter of each muscle's free length, l_true = l(p) (1 + s_i); empty or one per actuator",
        array_of=float,
    )
    params.declare(
        node,
        "truth_gravity",
        [0.0, 0.0, 0.0],
        "Gravity on the truth arm's mass and tip_mass (arm file), in the arm base frame [m/s^2]; "
        "[0, 0, 0] = unloaded (the model's assumption)",
        array_of=float,
        constraints=f"3 finite numbers, |g| <= {MAX_GRAVITY:g} m/s^2",
    )
    params.declare(
        node,
        "truth_hysteresis",
        0.0,
        "Width of the play (backlash) on each muscle's free length [m]: lengths at one pressure "
        "reached rising and falling differ by this; 0 = none",
        range_=(0.0, MAX_HYSTERESIS),
    )


TRUTH_PARAMETERS = (
    "truth_bending_stiffness",
    "truth_torsion_stiffness",
    "truth_length_scatter",
    "truth_gravity",
    "truth_hysteresis",
)


def check_arc_positions(s) -> str | None:
    if len(s) == 0:
        return "needs at least one tag"
    if not all(math.isfinite(x) and 0.0 <= x <= 1.0 for x in s):
        return f"each arc position must be in [0, 1], got {list(s)}"
    return None


def plain(value):
    return value if isinstance(value, (str, int, float)) else list(value)


def check_bending(x) -> str | None:
    if x != -1.0 and not (math.isfinite(x) and x >= 0.0):
        return f"must be -1 (nominal) or >= 0 m^2, got {x!r}"
    return None


def check_gravity(g) -> str | None:
    if len(g) != 3 or not all(math.isfinite(x) for x in g):
        return f"must be 3 finite numbers [m/s^2] in the arm base frame, got {list(g)}"
    if math.hypot(*g) > MAX_GRAVITY:
        return f"|g| = {math.hypot(*g):g} m/s^2 exceeds {MAX_GRAVITY:g} m/s^2"
    return None
