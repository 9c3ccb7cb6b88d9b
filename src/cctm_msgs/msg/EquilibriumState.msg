# Unloaded equilibrium of a constant-curvature-and-torsion continuum arm (cctm model).
# The twist is NOT a velocity: it is the backbone's body-frame strain per unit of the
# normalised arc parameter s in [0, 1], twist = [vx, vy, vz, wx, wy, wz], so that the
# pose at s is g(s) = g(0) exp(s * twist). linear in [m], angular in [rad].
std_msgs/Header header          # stamp = newest input stamp used; frame_id = arm base frame
geometry_msgs/Twist twist       # linear [m], angular [rad] (see above)
string[] actuator_names
float64[] pressures             # gauge pressure of each actuator [Pa] (absolute - atmospheric)
float64[] free_lengths          # free-contraction length l(p) of each actuator [m]
float64 arc_length              # backbone length |v| [m]
float64 curvature               # length-scaled curvature (total bending angle) [rad]
float64 bending_plane_angle     # direction of bending in the base y-z plane, from +y towards +z [rad]
float64 torsion                 # length-scaled torsion (total twist about the tangent) [rad]
float64 helix_radius            # winding radius of the backbone helix [m]; NaN when undefined (straight)
float64 helix_pitch             # axial advance per full turn of the helix [m]; NaN when undefined
geometry_msgs/Pose tip_pose     # pose at s = 1 in header.frame_id [m]
bool loaded                     # true: the loaded equilibrium (gravity, tip mass): tip_pose is the loaded tip, twist the
                                # constant twist that reaches it (log of tip_pose) and the shape fields are that twist's
# Multi-section arms (sections in series, tip = link_1 exp(xi_1) link_2 exp(xi_2) ...): each
# section's own equilibrium twist, from the base, in its own base frame (per unit of its own
# s in [0, 1]). There, twist, the shape fields and tip_pose are the whole arm's: tip_pose the
# chain's tip and twist the constant twist that reaches it (log of tip_pose), as when loaded.
# A single-section arm has one entry, named after the arm, equal to twist.
string[] section_names
geometry_msgs/Twist[] section_twists   # linear [m], angular [rad] per unit of the section's s
