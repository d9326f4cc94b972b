# 4 cm step climb at 30 mm/s (the real robot's experiment, Fig. 4.24).
description: 4 cm step up at 30 mm/s, reflexes on
duration_s: 35.0
terrain: {type: step, height_m: 0.04, distance_m: 0.25}
safety_value: 1
reflexes: true
commands:
  - {t_s: 0.0, vx_mps: 0.03, vy_mps: 0.0, wz_dps: 0.0}
expect:
  crossed: true
  fell: false
thesis: the robot climbs a 4 cm step (front legs elevator, middle legs stretch; Fig. 4.24)
