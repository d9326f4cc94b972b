# 8 cm upward step at 40 mm/s, safety value 0, Table 4.2 gait parameters (thesis Fig. 4.16-4.19).
description: 8 cm step up at 40 mm/s, safety value 0 (variants --set reflexes=off)
duration_s: 40.0
# The thesis simulates SLANTED steps (sec. 4.4: "climbs and descends slanted steps", feet "find a foothold along
# the slope", "the upper edge of the slope") but gives no angle. 30 deg: with the thesis' ground friction mu = 0.8
# (Appendix A) a foot holds on a face only up to atan(0.8) = 38.7 deg, so a face the feet find footholds on is
# flatter than that; 30 deg is also the steepest slope the real robot climbs (Fig. 4.27). The face spans
# x = 0.25..0.389 m (its foot where the vertical step used to be); distance_m is where the upper plane begins.
terrain: {type: step, height_m: 0.08, distance_m: 0.389, face_angle_deg: 30.0}
safety_value: 0
reflexes: true
walking:
  coordination: {r_pep_nom_m: 0.030, r_aep_nom_m: 0.030, r_pep_max_m: 0.045, v_swing_m_s: 0.080}
commands:
  - {t_s: 0.0, vx_mps: 0.04, vy_mps: 0.0, wz_dps: 0.0}
expect:
  crossed: true
  fell: false
variants:
  reflexes_off: {set: [reflexes=off], expect: {crossed: false}}
thesis: crossed with all reflexes (elevator at the edge, stretch on top); not without (Fig. 4.16-4.19)
