# Fiducial tags located on the arm by a camera (or its simulator), in header.frame_id.
std_msgs/Header header
int32[] tag_ids
float64[] arc_positions         # normalised arc position s in [0, 1] of each tag on the backbone
geometry_msgs/Pose[] poses      # tag poses [m]
float64[] position_stddev       # 1-sigma localisation error per tag, each axis [m]
float64[] orientation_stddev    # 1-sigma orientation error per tag [rad]
