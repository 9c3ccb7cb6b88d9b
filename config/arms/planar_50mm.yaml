# Planar arm of the paper: 2 muscles, 50.8 mm wide (muscle centres at y = +-25.4 mm).
# Bends in the base x-y plane (about z); wz is its bending angle.
name: planar_50mm
muscle: ../muscle.yaml
# Masses for the loaded model (ArmModel.solve_loaded): NOMINAL, not weighed. A 460 mm
# pneumatic muscle arm of 2 muscles with spacers weighs a few hundred grams; weigh yours.
mass: 0.2                     # [kg] of the whole arm, uniform along s (muscles, spacers)
tip_mass: 0.0                 # [kg] at s = 1 (end cap, payload)
actuators:
  - {name: m1, radius: 0.0254, angle: 0.0}                  # at y = +d
  - {name: m2, radius: 0.0254, angle: 3.141592653589793}   # at y = -d

# Tags: NOMINAL layout, not measured on a rig. It copies the kind of the paper's helical
# rig (config/arms/helical_50mm.yaml): ids 6-9 on m1 and 30-33 on m2 at the same arc
# positions, the same mount;
# base tag 6 at s = 0. Replace it with the real rig's layout.
tags:
  offset: {xyz: [0.0, -0.0117, 0.0425], rpy: [0.0, 0.0, 0.0]}  # default mount: actuator frame -> tag frame [m, rad]
  base: 6                          # aligns the camera frame to the arm base (s = 0)
  markers:
    - {id: 6, actuator: m1, s: 0.0}
    - {id: 7, actuator: m1, s: 0.2693}
    - {id: 8, actuator: m1, s: 0.5738}
    - {id: 9, actuator: m1, s: 0.855}
    - {id: 30, actuator: m2, s: 0.0}
    - {id: 31, actuator: m2, s: 0.2693}
    - {id: 32, actuator: m2, s: 0.5738}
    - {id: 33, actuator: m2, s: 0.855}
