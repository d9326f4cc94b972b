# The thesis' mixed course (sec. 6.3.5, Fig. 6.12-6.14): uphill along a short 15 deg slope, sideways and a 90 deg
# left turn on top of a plateau, across a 5 cm edge (a drop) and up a second 15 deg slope onto a second plateau.
# Dimensions (the thesis gives none): crawler_hw_sim.terrain.COURSE_FIG6_12 (each slope rises 8 cm; the edge 0.6 m
# along +y from the start line, the second slope 0.45 m beyond it). The thesis walks it at 60 mm/s with high joint
# stiffness; here 40 mm/s (30 mm/s sideways) with the Appendix A low stiffness of the other scenarios.
description: Fig. 6.12 course, slope 15 deg up, sideways, 90 deg left turn, 5 cm edge down, slope 15 deg up
duration_s: 86.0
terrain: {type: fig6_12_course, distance_m: 0.25, angle_deg: 15.0, height_m: -0.05}
safety_value: 1
reflexes: true
commands:
  - {t_s: 0.0, vx_mps: 0.04, vy_mps: 0.0, wz_dps: 0.0}     # up slope 1 until the hind feet are on plateau 1
  - {t_s: 24.0, vx_mps: 0.0, vy_mps: 0.03, wz_dps: 0.0}    # sideways (left) on plateau 1
  # the thesis' 90 deg left turn on the spot, commanded as 90 deg (10 deg/s for 9 s). Commanded as 105 deg, the
  # turn ended at 94 deg with the thesis' swing and at 103 deg with the default lift-first one (its feet slip
  # less): the robot then walked off the side of plateau 2 (x < 0.55 m) before the end (docs/fidelity.md sec. 1)
  - {t_s: 32.0, vx_mps: 0.0, vy_mps: 0.0, wz_dps: 10.0}
  - {t_s: 41.0, vx_mps: 0.04, vy_mps: 0.0, wz_dps: 0.0}    # across the edge, up slope 2 onto plateau 2
expect:
  crossed: true
  fell: false
  yaw_change_deg: [75.0, 105.0]
thesis: completed by the real robot at 60 mm/s, high joint stiffness (Fig. 6.12-6.14)
