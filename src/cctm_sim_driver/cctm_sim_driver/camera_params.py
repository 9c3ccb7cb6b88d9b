"""camera_sim's parameters: their declarations (names, defaults, descriptors, in the order
the node declares them) and the checks of their values that need no node."""

from __future__ import annotations

import math
from functools import partial

from cctm_model.lie.se3 import pose_from_xyz_rpy
from cctm_model.ros import params
from cctm_model.statics.loaded import MAX_LOAD_STEPS
from cctm_model.topics import arm_base_frame

from .truth import DEFAULT_TAG_ARC_POSITIONS

MAX_GRAVITY = 1000.0  # [m/s^2]: 100 g, far beyond any rig; larger is a typo
MAX_HYSTERESIS = 0.1  # [m]: a quarter of a muscle's length; larger is a typo
MAX_MOUNT_ANGLE_ERROR = 0.5  # [rad] 1 sigma: 30 degrees, far beyond any rig's mounting error
MAX_MOUNT_OFFSET_ERROR = 0.05  # [m] 1 sigma: 5 cm, the size of a tag's mount itself
MAX_FAULT_DURATION = 3600.0  # [s]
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
    "occlusion_probability": 0.0,
    "occlusion_duration": 1.0,
    "outlier_burst_probability": 0.0,
    "outlier_burst_duration": 0.5,
    "truth_base_mount_error": [0.0] * 6,
    "truth_tag_mount_error": 0.0,
    "truth_tag_offset_error": 0.0,
}
# The faults that last (truth.TagFaults): parameter -> TagFaults.update's keyword.
FAULT_PARAMETERS = {
    "occlusion_probability": "occlusion_probability",
    "occlusion_duration": "occlusion_duration",
    "outlier_burst_probability": "burst_probability",
    "outlier_burst_duration": "burst_duration",
    "outlier_distance": "distance",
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
        "Displacement of an outlier tag in a random direction [m] (of a burst's too)",
        range_=(0.0, 10.0),
    )
    params.declare(
        node,
        "occlusion_probability",
        LAYOUT_DEFAULTS["occlusion_probability"],
        "Fraction of the time a tag (the base tag included) is occluded, for stretches of "
        "occlusion_duration on average (on top of dropout_probability); 0 = never",
        range_=(0.0, 0.99),
    )
    params.declare(
        node,
        "occlusion_duration",
        LAYOUT_DEFAULTS["occlusion_duration"],
        "Mean duration of an occlusion [s] (exponentially distributed): a tag once occluded stays "
        "hidden that long, across captures",
        range_=(0.0, MAX_FAULT_DURATION),
    )
    params.declare(
        node,
        "outlier_burst_probability",
        LAYOUT_DEFAULTS["outlier_burst_probability"],
        "Chance per capture that a burst of outliers starts: one random tag displaced by the same "
        "random vector of length outlier_distance for outlier_burst_duration (a detector locked "
        "onto a reflection); 0 = none",
        range_=(0.0, 1.0),
    )
    params.declare(
        node,
        "outlier_burst_duration",
        LAYOUT_DEFAULTS["outlier_burst_duration"],
        "Duration of a burst of outliers [s]",
        range_=(0.0, MAX_FAULT_DURATION),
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
    params.declare(
        node,
        "truth_load_steps",
        MAX_LOAD_STEPS,
        "Load steps the truth arm's loaded solve may take when Newton fails from its start "
        "(solve_loaded's max_load_steps; each costs about one solve); 0 = none: a hard load then "
        "fails at once",
        range_=(0, 256),
    )
    params.declare(
        node,
        "truth_base_mount_error",
        LAYOUT_DEFAULTS["truth_base_mount_error"],
        "The truth's base tag mount moved in the arm base frame: rotation vector rx ry rz [rad], "
        "translation x y z [m] (a real rig's base tag is never where its drawing says); zeros = none",
        array_of=float,
        constraints="6 finite numbers",
    )
    params.declare(
        node,
        "truth_tag_mount_error",
        LAYOUT_DEFAULTS["truth_tag_mount_error"],
        "1 sigma per axis of a random rotation of every tag's mount but the base tag's (its own is "
        "truth_base_mount_error) on the truth arm [rad] (tags glued a little off); drawn once from the seed",
        range_=(0.0, MAX_MOUNT_ANGLE_ERROR),
    )
    params.declare(
        node,
        "truth_tag_offset_error",
        LAYOUT_DEFAULTS["truth_tag_offset_error"],
        "1 sigma per axis of a random translation of every tag's mount but the base tag's on the "
        "truth arm [m]; drawn once from the seed",
        range_=(0.0, MAX_MOUNT_OFFSET_ERROR),
    )
    params.declare(
        node,
        "truth_actuator_angle_error",
        0.0,
        "1 sigma of a random error of each actuator's angle about the arm axis on the truth arm "
        "[rad] (muscles clamped a little off); drawn once from the seed",
        range_=(0.0, MAX_MOUNT_ANGLE_ERROR),
    )


TRUTH_PARAMETERS = (
    "truth_bending_stiffness",
    "truth_torsion_stiffness",
    "truth_length_scatter",
    "truth_gravity",
    "truth_hysteresis",
    "truth_load_steps",
    "truth_base_mount_error",
    "truth_tag_mount_error",
    "truth_tag_offset_error",
    "truth_actuator_angle_error",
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


def check_base_mount(v) -> str | None:
    if len(v) != 6 or not all(math.isfinite(x) for x in v):
        return f"must be 6 finite numbers (rx ry rz [rad], x y z [m]), got {list(v)}"
    return None


def check_gravity(g) -> str | None:
    if len(g) != 3 or not all(math.isfinite(x) for x in g):
        return f"must be 3 finite numbers [m/s^2] in the arm base frame, got {list(g)}"
    if math.hypot(*g) > MAX_GRAVITY:
        return f"|g| = {math.hypot(*g):g} m/s^2 exceeds {MAX_GRAVITY:g} m/s^2"
    return None
