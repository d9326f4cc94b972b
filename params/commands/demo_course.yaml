# The demo course (crawler-demo, `make demo`), on sim time from the first /clock, on the demo terrain
# (hw_sim terrain: a 3 cm step up, its edge 0.55 m ahead of the start; the thesis robot climbs 4 cm, sec. 4.5):
# flat walk, a turn on the spot and back, straight on over the step, a leg loss (L1, front left) with the
# walking layer re-organising the gait, then the leg's recovery.
# Speeds inside the thesis' feasible region: max ~90 mm/s straight, ~20 deg/s turning (sec. 4.4); with a front
# leg lost the max straight speed roughly halves (sec. 5.4), hence 30 mm/s in that segment.
description: flat walk, turn, step, leg loss and recovery
end_s: 31.0
segments:
  - {name: flat walk, t0: 1.0, t1: 7.0}
  - {name: turn, t0: 7.0, t1: 13.0}
  - {name: step, t0: 13.0, t1: 20.0}
  - {name: leg loss, t0: 20.0, t1: 26.0}
  - {name: recovery, t0: 26.0, t1: 31.0}
commands:
  - {t: 0.0, safety_value: true, leg_loss: [], cmd_vel: [0.0, 0.0, 0.0]}
  - {t: 1.0, cmd_vel: [0.06, 0.0, 0.0]}       # flat walk forward, 60 mm/s (0.36 m)
  - {t: 7.0, cmd_vel: [0.0, 0.0, 0.2]}        # turn left on the spot, 11.5 deg/s for 3 s
  - {t: 10.0, cmd_vel: [0.0, 0.0, -0.2]}      # and back to the start heading
  - {t: 13.0, cmd_vel: [0.06, 0.0, 0.0]}      # straight on over the step edge at x = 0.55 m
  - {t: 20.0, leg_loss: [L1], cmd_vel: [0.03, 0.0, 0.0]}   # front left leg declared lost
  - {t: 26.0, leg_loss: [], cmd_vel: [0.05, 0.0, 0.0]}     # recovered: back to six legs
  - {t: 30.0, cmd_vel: [0.0, 0.0, 0.0]}       # stand
