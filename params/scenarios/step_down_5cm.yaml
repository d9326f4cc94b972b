# 5 cm downward step at 40 mm/s, all reflexes, safety value 1 vs 0 (thesis Fig. 4.20-4.23).
description: 5 cm step down at 40 mm/s, reflexes on (variants --set safety_value=0|1)
duration_s: 30.0
# Slanted face as in the thesis' simulations (sec. 4.4; 30 deg, see step_up_8cm.yaml): upper edge at x = 0.25 m,
# lower plane from distance_m = 0.25 + 0.05 / tan(30 deg) = 0.337 m.
terrain: {type: step, height_m: -0.05, distance_m: 0.337, face_angle_deg: 30.0}
safety_value: 1
reflexes: true
walking:
  coordination: {r_pep_nom_m: 0.030, r_aep_nom_m: 0.030, r_pep_max_m: 0.045, v_swing_m_s: 0.080}
commands:
  - {t_s: 0.0, vx_mps: 0.04, vy_mps: 0.0, wz_dps: 0.0}
expect:
  fell: false
variants:
  safety_0: {set: [safety_value=0], expect: {crossed: true}}
thesis: safe mode (1) less regular gait, possible short stops; risky mode (0) regular gait, stronger pitch (Fig. 4.20-4.22)
