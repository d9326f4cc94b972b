# TEMPORARY (merged into walking.yaml once it exists): walking-layer sections owned by the reflex/node work.
walking_layer:
  ros__parameters:
    # Torque-based contact/collision detection (sec. 4.4); thresholds depend on the leg state.
    contact:
      support_enter_n: 1.5          # vertical foot force from f = -(J^T)^-1 tau to detect support
      support_stay_n: 0.7           # lower threshold to keep support (hysteresis)
      high_load_n: 14.0             # stance load above which the stretch extension is reduced
      collision_threshold_nm: [0.35, 0.35, 0.25]   # per joint (j1, j2, j3) in swing
      collision_force_n: 3.0        # horizontal foot force in swing counted as collision
      filter_time_s: 0.004          # first-order low-pass on the measured torques
    # Leg reflexes (sec. 4.4, Fig. 4.11)
    reflexes:
      stretch_enabled: true
      search_enabled: true
      elevator_enabled: true
      stretch_speed_mps: 0.06
      stretch_max_m: 0.05
      stretch_release_speed_mps: 0.25
      stretch_reduce_speed_mps: 0.02
      stretch_delay_s: 0.02
      search_step_m: 0.02
      search_lift_m: 0.015
      search_speed_mps: 0.08
      elevator_window: 0.6
      elevator_raise_m: 0.015
      elevator_retract_m: 0.01
      elevator_time_s: 0.12
      elevator_max_height_m: 0.045
      elevator_refractory_s: 0.05
      body_raise_step_m: 0.01
      body_raise_max_m: 0.02
    # Velocity commands
    commands:
      envelope_mode: scale          # scale | reject | pass for a command outside the feasible envelope
      timeout_s: 0.5                # no cmd_vel for this long (sim time) -> stop in place
      max_vx_mps: 0.1
      max_vy_mps: 0.1
      max_wz_dps: 25.0
      # Joint damping sent with the impedance set-points = this x Appendix A damping. 0.1 because the
      # emulator's explicit damping term is numerically unstable for an unloaded swing leg at 1 ms with the
      # full Appendix A damping (measured: j3 of a swinging leg falls into a +-31 rad/s step-to-step limit
      # cycle at 1.0 and 0.5, rarely at 0.25, never at 0.1 on flat walking); 1.0 = thesis value.
      joint_damping_scale: 0.1
    # Failed-leg detection from joint states (beyond the thesis)
    failure_detection:
      enabled: true
      stale_time_s: 0.05            # readings bit-identical this long ...
      stale_min_command_rad: 0.002  # ... while the leg's commands moved this much -> sensor dropout
      torque_residual_nm: 0.6
      tracking_error_rad: 0.45
      persist_time_s: 0.6
      recovery_rate: 0.5
      check_every_n: 5              # persistence test every n samples
    # Safety value (sec. 4.4); the leg-loss responses are in section leg_loss
    safety:
      safety_value: true            # start value; 1 = careful mode (a leg needs support to enter stance)
      body_raise_hold_s: 3.0        # higher-level body raise (elevator reflex exhausted) held this long
