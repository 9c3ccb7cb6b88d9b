# Helical arm of the paper: 3 muscles in a radial arrangement, 50.8 mm diameter
# (muscle centres on a 25.4 mm radius, 120 degrees apart, angles from +y towards +z).
# Mounts tilted 15 degrees about the radial direction: contraction twists the arm
# as well as bending it (the authors' helical arm: 1 in radius, 15 degree tilt).
name: helical_50mm
muscle: ../muscle.yaml
actuators:
  - {name: m1, radius: 0.0254, angle: 0.0, helix_angle: 0.2617993877991494}
  - {name: m2, radius: 0.0254, angle: 2.0943951023931953, helix_angle: 0.2617993877991494}
  - {name: m3, radius: 0.0254, angle: 4.1887902047863905, helix_angle: 0.2617993877991494}
