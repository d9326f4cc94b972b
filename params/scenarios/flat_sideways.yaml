# Flat ground, sideways to the left at 30 mm/s for 20 s.
description: flat ground, sideways (left) 30 mm/s for 20 s
duration_s: 20.0
terrain: {type: flat}
safety_value: 1
commands:
  - {t_s: 0.0, vx_mps: 0.0, vy_mps: 0.03, wz_dps: 0.0}
expect:
  lateral_m: [0.4, 0.7]
  neighbour_overlap_steps: [0, 0]
  fell: false
thesis: circular feasible (vx, vy) region up to ~90 mm/s (Fig. 4.6)
