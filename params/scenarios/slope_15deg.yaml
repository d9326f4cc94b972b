# 15 deg slope uphill at 30 mm/s (test track of Fig. 4.28 starts with a 15 deg slope).
description: 15 deg slope uphill at 30 mm/s
duration_s: 35.0
terrain: {type: slope, angle_deg: 15.0, distance_m: 0.25}
safety_value: 1
reflexes: true
commands:
  - {t_s: 0.0, vx_mps: 0.03, vy_mps: 0.0, wz_dps: 0.0}
expect:
  crossed: true
  fell: false
thesis: 15 deg slopes on the test track, up to ~35 deg of mixed substrate outdoors (Fig. 4.27, 4.28)
