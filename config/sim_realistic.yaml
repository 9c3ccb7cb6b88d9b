# ROS 2 parameters file for the simulated hardware (bringup --params-file ...; make demo uses it).
# The camera's "truth" arm differs from the nominal model the way a real arm does, so that
# model-vs-measured comparisons show a model error and not only tag noise. Values are
# illustrative, not measured: a stiffer real bending stiffness than the nominal Kbar, and a
# little torsion stiffness where the model assumes none (the paper's named error sources).
camera_sim:
  ros__parameters:
    truth_bending_stiffness: 1.4e-4   # m^2 (nominal muscle: 1.0e-4)
    truth_torsion_stiffness: 2.0e-5   # m^2 (model: 0, muscles free to rotate in their clamps)
    position_noise: 0.01              # m, about the paper's tag localisation error
    orientation_noise: 0.02           # rad
regulator_sim:
  ros__parameters:
    noise_stddev: 300.0               # Pa
    time_constant: 0.15               # s
model_node:
  ros__parameters:
    sync_tolerance: 0.001             # s; regulator_sim stamps all regulators of a tick alike
