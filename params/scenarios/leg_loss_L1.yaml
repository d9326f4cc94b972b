# Loss of leg L1 at 20 s, recovered at 60 s, 80 s at 30 mm/s (thesis sec. 5.3, Fig. 5.9-5.13).
# Variants: --set cog_shift=off, --set stiffness_factor=1 (the four settings of Fig. 5.11-5.13).
description: leg L1 lost at 20 s, recovered at 60 s, 30 mm/s for 80 s
duration_s: 80.0
terrain: {type: flat}
safety_value: 1
reflexes: true
walking:
  leg_loss: {disable_reflexes: true}     # sec. 5.3/5.4: the walking layer disables the reflexes on leg loss
commands:
  - {t_s: 0.0, vx_mps: 0.03, vy_mps: 0.0, wz_dps: 0.0}
leg_loss:
  - {t_s: 20.0, lost: [L1]}
  - {t_s: 60.0, lost: []}
expect:
  fell: false
  distance_m: [1.2, 3.0]
  distance_during_loss_m: [0.5, 2.0]   # keeps walking forward on five legs (40 s at 30 mm/s)
variants:
  no_cog_shift: {set: [cog_shift=off]}
  stiffness_1: {set: [stiffness_factor=1]}
  neither: {set: [cog_shift=off, stiffness_factor=1]}
thesis: keeps walking on five legs; COG shift + doubled stiffness reduce pitch/roll oscillation and yaw drift (Fig. 5.11-5.13)
