# Walk straight ahead at 50 mm/s for 20 s (sim time), then stand.
description: straight walk
end_s: 22.0
commands:
  - {t: 0.0, safety_value: true, cmd_vel: [0.0, 0.0, 0.0]}
  - {t: 1.0, cmd_vel: [0.05, 0.0, 0.0]}
  - {t: 21.0, cmd_vel: [0.0, 0.0, 0.0]}
