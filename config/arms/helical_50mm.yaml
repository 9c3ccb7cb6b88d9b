# Helical arm of the paper: 3 muscles in a radial arrangement, 50.8 mm diameter
# (muscle centres on a 25.4 mm radius, 120 degrees apart, angles from +y towards +z).
# Mounts tilted 15 degrees about the radial direction: contraction twists the arm
# as well as bending it (the authors' helical arm: 1 in radius, 15 degree tilt).
name: helical_50mm
muscle: ../muscle.yaml
# Masses for the loaded model (ArmModel.solve_loaded): NOMINAL, not weighed. A 460 mm
# pneumatic muscle arm of 3 muscles with spacers weighs a few hundred grams; weigh yours.
mass: 0.3                     # [kg] of the whole arm, uniform along s (muscles, spacers)
tip_mass: 0.0                 # [kg] at s = 1 (end cap, payload)
actuators:
  - {name: m1, radius: 0.0254, angle: 0.0, helix_angle: 0.2617993877991494}
  - {name: m2, radius: 0.0254, angle: 2.0943951023931953, helix_angle: 0.2617993877991494}
  - {name: m3, radius: 0.0254, angle: 4.1887902047863905, helix_angle: 0.2617993877991494}

# Tags of the paper authors' rig for their helical arm, as their experiment records it: 8
# AprilTags, 4 on each of two muscles at the same arc positions, every one on the same
# mount. The tag at s = 0 on m3 is the base tag that aligns the camera to the arm base.
tags:
  offset: {xyz: [0.0, -0.0117, 0.0425], rpy: [0.0, 0.0, 0.0]}  # default mount: actuator frame -> tag frame [m, rad]
  base: 6                          # aligns the camera frame to the arm base (s = 0)
  markers:
    - {id: 6, actuator: m3, s: 0.0}
    - {id: 7, actuator: m3, s: 0.2693}
    - {id: 8, actuator: m3, s: 0.5738}
    - {id: 9, actuator: m3, s: 0.855}
    - {id: 30, actuator: m2, s: 0.0}
    - {id: 31, actuator: m2, s: 0.2693}
    - {id: 32, actuator: m2, s: 0.5738}
    - {id: 33, actuator: m2, s: 0.855}
