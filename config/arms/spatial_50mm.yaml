# Spatial arm of the paper: 3 muscles in a radial arrangement, 50.8 mm diameter
# (muscle centres on a 25.4 mm radius, 120 degrees apart, angles from +y towards +z).
name: spatial_50mm
muscle: ../muscle.yaml
actuators:
  - {name: m1, radius: 0.0254, angle: 0.0}
  - {name: m2, radius: 0.0254, angle: 2.0943951023931953}
  - {name: m3, radius: 0.0254, angle: 4.1887902047863905}
