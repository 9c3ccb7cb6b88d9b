# Two spatial sections in series, each like spatial_50mm (3 muscles at 120 degrees on a
# 25.4 mm radius), the second mounted on the first's tip through a 20 mm spacer and turned
# 60 degrees about the backbone, so its muscles sit between the first section's.
# NOMINAL: an example of the multi-section format, not a measured arm.
#
# Each section: its own muscle (path relative to this file, or inline), its actuators (g_oi
# relative to the section's own base curve; names unique across the arm) and its link, the
# transform [m, rad] from the previous section's tip frame (the arm base for the first) to
# this section's base frame; identity when omitted. The tip is link_1 exp(xi_1) link_2 exp(xi_2).
name: two_section_spatial
sections:
  - name: lower
    muscle: ../muscle.yaml
    actuators:
      - {name: m1, radius: 0.0254, angle: 0.0}
      - {name: m2, radius: 0.0254, angle: 2.0943951023931953}
      - {name: m3, radius: 0.0254, angle: 4.1887902047863905}
  - name: upper
    muscle: ../muscle.yaml
    link: {xyz: [0.02, 0.0, 0.0], rpy: [1.0471975511965976, 0.0, 0.0]}  # 20 mm along the tip's x, 60 deg about it
    actuators:
      - {name: m4, radius: 0.0254, angle: 0.0}
      - {name: m5, radius: 0.0254, angle: 2.0943951023931953}
      - {name: m6, radius: 0.0254, angle: 4.1887902047863905}

# Tags: NOMINAL layout. s is the whole-arm arc parameter in [0, 2]: the lower section spans
# [0, 1], the upper [1, 2] (s = 1 is the upper section's base, after the link).
tags:
  offset: {xyz: [0.0, -0.0117, 0.0425], rpy: [0.0, 0.0, 0.0]}  # default mount: actuator frame -> tag frame [m, rad]
  base: 6
  markers:
    - {id: 6, actuator: m3, s: 0.0}
    - {id: 7, actuator: m3, s: 0.5}
    - {id: 8, actuator: m3, s: 1.0}
    - {id: 30, actuator: m2, s: 0.25}
    - {id: 31, actuator: m2, s: 0.75}
    - {id: 40, actuator: m6, s: 1.0}
    - {id: 41, actuator: m6, s: 1.5}
    - {id: 42, actuator: m6, s: 2.0}
    - {id: 50, actuator: m5, s: 1.25}
    - {id: 51, actuator: m5, s: 1.75}
    - {id: 60, s: 2.0}
