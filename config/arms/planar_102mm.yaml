# Planar arm of the paper: 2 muscles, 101.6 mm wide (muscle centres at y = +-50.8 mm).
# Bends in the base x-y plane (about z); wz is its bending angle.
name: planar_102mm
muscle: ../muscle.yaml
actuators:
  - {name: m1, radius: 0.0508, angle: 0.0}                  # at y = +d
  - {name: m2, radius: 0.0508, angle: 3.141592653589793}   # at y = -d
