# ROS 2 parameters file for the simulated hardware (bringup --params-file ...; make demo uses it).
# The camera's "truth" arm differs from the nominal model the way a real arm does, so that
# model-vs-measured comparisons show a model error and not only tag noise. Values are
# NOMINAL, physically plausible, not measured: the paper's named error sources (gravity,
# static friction, the zero-torsion assumption) and what any real set of muscles has (a
# stiffer bending than the nominal Kbar, muscles of slightly different lengths).
# Keys are /**/<node>: they match the node in any namespace (bringup --namespace /arm1); a bare
# <node>: key would match /<node> only, and bringup refuses one that misses its node.
/**/camera_sim:
  ros__parameters:
    truth_bending_stiffness: 1.4e-4   # m^2 (nominal muscle: 1.0e-4)
    truth_torsion_stiffness: 2.0e-5   # m^2 (model: 0, muscles free to rotate in their clamps)
    # The arm hangs from its base, pointing down, as the paper's arms are mounted: the base
    # x axis (along the unbent arm) points down, so gravity is +9.81 along base x. It acts on
    # the arm file's mass (helical_50mm: 0.3 kg, nominal) and stretches the arm a little and
    # pulls a bent arm back towards the vertical (the loaded equilibrium, cctm_model.loaded).
    truth_gravity: [9.81, 0.0, 0.0]   # m/s^2, arm base frame
    # Static friction in the muscles' braid: a play of 4 mm on each free length (a rising
    # pressure stops 2 mm longer than l(p), a falling one 2 mm shorter). A few mm of a
    # 460 mm muscle, the size of the scatter of repeated calibration points.
    truth_hysteresis: 0.004           # m
    # Per-muscle settings (truth_length_scatter) are in the arm's overlay, sim_realistic/<arm>.yaml.
    position_noise: 0.01              # m, about the paper's tag localisation error (camera frame)
    orientation_noise: 0.02           # rad
    # The paper's rig sees 5 to 8 of its 8 tags per capture. Each tag (the base tag too)
    # missing independently with probability 0.1: 7.2 seen on average, fewer than 5 in
    # 0.5 % of captures. A capture without the base tag cannot be aligned by it.
    dropout_probability: 0.1
    outlier_probability: 0.02         # a few detections 10 cm off (10 sigma)
    outlier_distance: 0.1             # m
    camera_pose: [0.2, 0.0, 0.6, 3.141592653589793, 0.0, 0.0]  # x y z [m], roll pitch yaw [rad] in the arm base frame
    # A rig is never built as its drawing says. NOMINAL, plausible values, not measured:
    # the base tag's mount rotated 0.25 rad (14 deg) about the arm axis (base x) and a few mm
    # off, every other tag glued about 2 deg / 1 mm off its mount, the muscles clamped about 2 deg
    # off their nominal angles. The random errors are drawn once from `seed` (none here: a
    # new rig per run). The model keeps the nominal geometry: a calibration has to find it.
    truth_base_mount_error: [0.25, 0.0, 0.0, 0.003, -0.002, 0.002]  # rx ry rz [rad], x y z [m], arm base frame
    truth_tag_mount_error: 0.035      # rad, 1 sigma per axis (2 deg)
    truth_tag_offset_error: 0.001     # m, 1 sigma per axis
    truth_actuator_angle_error: 0.035 # rad, 1 sigma per actuator (2 deg)
    # Faults that last (NOMINAL): a tag occluded (a cable, a hand, the arm itself) 3 % of the
    # time, for about a step's hold (sweep.yaml: 2 s) at a time, on top of the dropout; and
    # rarely, a detector locked onto a reflection: one tag 10 cm off (outlier_distance) for
    # half a second, about once a minute at 30 Hz.
    occlusion_probability: 0.03
    occlusion_duration: 2.0           # s, mean
    outlier_burst_probability: 0.0005 # per capture
    outlier_burst_duration: 0.5       # s
/**/regulator_sim:
  ros__parameters:
    noise_stddev: 300.0               # Pa
    time_constant: 0.15               # s
/**/model_node:
  ros__parameters:
    sync_tolerance: 0.001             # s; regulator_sim stamps all regulators of a tick alike
/**/fit_node:
  ros__parameters:
    use_orientations: true            # camera_sim reports tag orientations: with them every twist direction is observable
