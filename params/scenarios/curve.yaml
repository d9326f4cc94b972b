# Curve walking: 30 mm/s forward while turning 2 deg/s (radius ~0.86 m) for 30 s.
description: curve, vx 30 mm/s + 2 deg/s (radius 0.86 m) for 30 s
duration_s: 30.0
terrain: {type: flat}
safety_value: 1
commands:
  - {t_s: 0.0, vx_mps: 0.03, vy_mps: 0.0, wz_dps: 2.0}
expect:
  yaw_change_deg: [35.0, 70.0]
  neighbour_overlap_steps: [0, 0]
  fell: false
thesis: radius 0.5 m feasible only up to 20 mm/s, radii > 2 m nearly the full speed range (Fig. 4.6)
