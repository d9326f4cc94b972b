# step_down_8cm on the emulator's thesis contact model (hw_sim contact_model: thesis, sec. 3.5: only the feet touch
# the ground, eq. 3.23 slip law instead of Coulomb sliding): the model of the thesis' own simulations of
# Fig. 4.12-4.15. Same step (8 cm, vertical face), speed, safety value and gait parameters as step_down_8cm.
description: 8 cm step down at 40 mm/s on the thesis contact model (variants --set reflexes=off)
duration_s: 30.0
terrain: {type: step, height_m: -0.08, distance_m: 0.25, face_angle_deg: 90.0}
hw_sim: {contact_model: thesis}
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
