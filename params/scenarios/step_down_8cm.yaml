# 8 cm downward step at 40 mm/s, safety value 0, Table 4.2 gait parameters (thesis Fig. 4.12-4.15).
description: 8 cm step down at 40 mm/s, safety value 0 (variants --set reflexes=off)
duration_s: 30.0
# Vertical face (face_angle_deg 90), unlike step_up_8cm: the thesis' steps are slanted but it gives no angle, and
# on this emulator a slanted 8 cm descent is walked down without reflexes too (measured, 30 s at 40 mm/s, drive
# stiffness 500 Nm/rad: 30 deg face 1.09 m, 45 deg face 0.74 m, both crossed), whereas at the vertical edge the
# robot without reflexes is caught rocking at the upper edge as in Fig. 4.12(b)-4.14. Upper edge at x = 0.25 m.
terrain: {type: step, height_m: -0.08, distance_m: 0.25, face_angle_deg: 90.0}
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
thesis: crossed with all reflexes; without reflexes caught rocking at the upper edge (Fig. 4.12-4.14)
