# Tip positions for the helical arm (config/arms/helical_50mm.yaml), in its base frame [m]:
# bringup sends each to inverse_node's desired_position, which commands the regulators.
# Tips of the unloaded model at 60 % of one muscle's range, and a point between two of them.
# For another arm they may be out of reach: the arm then goes to the closest reachable tip.
name: tip_targets
targets:
  - {hold: 3.0, position: [0.3735, 0.0308, -0.1188]}
  - {hold: 3.0, position: [0.3735, 0.0874, 0.0860]}
  - {hold: 3.0, position: [0.3800, -0.0400, 0.0600]}
  - {hold: 3.0, position: [0.3937, 0.0, 0.0]}
