# Fiducial tags located on the arm by a camera (a detector such as apriltag_ros, or camera_sim).
# header.frame_id is the frame the poses are in: the camera's for a detector ("camera"), or the
# arm's base frame ("arm_base") when they have been transformed already.
std_msgs/Header header
int32[] tag_ids
float64[] arc_positions         # optional: normalised arc position s in [0, 1] of each tag; empty = from the arm's tag layout
geometry_msgs/Pose[] poses      # tag poses [m], in header.frame_id
float64[] position_stddev       # optional: 1-sigma localisation error per tag, each axis [m]
float64[] orientation_stddev    # optional: 1-sigma orientation error per tag [rad]
