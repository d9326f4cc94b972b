# Rough gravel-like heightfield (+-15 mm, 3 cm stones) for 60 s at 30 mm/s.
description: rough gravel (+-15 mm heightfield) at 30 mm/s for 60 s
duration_s: 60.0
terrain: {type: gravel, amplitude_m: 0.015, cell_size_m: 0.03, seed: 3}
safety_value: 1
reflexes: true
commands:
  - {t_s: 0.0, vx_mps: 0.03, vy_mps: 0.0, wz_dps: 0.0}
expect:
  fell: false
  distance_m: [0.8, 2.0]
thesis: walks effectively on gravel and stones (Fig. 4.25, 4.26)
