# Turning on the spot at 10 deg/s for 8 s.
description: turning on the spot, 10 deg/s for 8 s
duration_s: 8.0
terrain: {type: flat}
safety_value: 1
commands:
  - {t_s: 0.0, vx_mps: 0.0, vy_mps: 0.0, wz_dps: 10.0}
expect:
  yaw_change_deg: [60.0, 100.0]
  fell: false
thesis: pure turning stable up to ~20 deg/s (Fig. 4.6)
