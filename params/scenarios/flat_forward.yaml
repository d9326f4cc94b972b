# Flat ground, straight forward at 40 mm/s for 30 s (thesis sec. 4.2: stable gait, forward waves).
description: flat ground, forward 40 mm/s for 30 s
duration_s: 30.0
terrain: {type: flat}
safety_value: 1
reflexes: true
commands:
  - {t_s: 0.0, vx_mps: 0.04, vy_mps: 0.0, wz_dps: 0.0}
expect:
  distance_m: [0.9, 1.3]
  neighbour_overlap_steps: [0, 0]
  fell: false
thesis: 40 mm/s -> 1.2 m in 30 s; no neighbours in swing together (stable gait, Fig. 4.6)
