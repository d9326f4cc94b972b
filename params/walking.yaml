# Walking layer (node `walking_layer`), ROS 2 parameter-file format. Thesis sec. 4.2-4.4, 5.2-5.3.
# Sections coordination, weights, leg_loss, trajectory, body: gait coordination core (crawler_walking.coordination).
# Further sections (contact, reflexes, commands, failure_detection, ...) are appended below by the walking node.
walking_layer:
  ros__parameters:
    # Gait coordination (sec. 4.2, Table 4.1): AEP/PEP circles in the common plane, centred in each leg workspace.
    coordination:
      r_pep_nom_m: 0.040            # nominal PEP radius
      r_pep_max_m: 0.050            # kinematic limit: a leg held by mechanism 0 stops here -> central stop
      r_aep_nom_m: 0.040            # AEP radius (return-stroke targets lie on this circle)
      v_swing_m_s: 0.100            # return-stroke speed in the common plane, equal for all legs
      t_m1_s: 0.1                   # mechanism 1 stays active this long after the sender's touch-down
      min_swing_time_s: 0.2         # floor for very short return strokes (command reversals)
      mechanisms_enabled: [true, true, true, true]   # mechanisms 0..3 (lesion studies)
      waves: forward                # forward: Table 4.1; rearward: the four k2 changes of Fig. 4.8
    # Mechanism weights in mm, key = sender + receiver (eq. 4.2: r_pep_j = r_pep_nom + sum k_n,ij m_n,i).
    weights:
      k1_mm: {L3L2: 10.0, L2L1: 10.0, R3R2: 10.0, R2R1: 10.0}
      k2_mm: {L3L2: 5.0, L2L1: 5.0, L3R3: 5.0, L2R2: 5.0, L1R1: 10.0,
              R3R2: 5.0, R2R1: 5.0, R3L3: 5.0, R2L2: 5.0, R1L1: 10.0}
      k3_mm: {L2L3: 5.0, L1L2: 5.0, L3R3: 5.0, L2R2: 5.0, L1R1: 5.0,
              R2R3: 5.0, R1R2: 5.0, R3L3: 5.0, R2L2: 5.0, R1L1: 5.0}
      rearward_k2_mm: {R1L1: 5.0, L1R1: 5.0, R3L3: 10.0, L3R3: 10.0}   # used when coordination.waves = rearward
    # Leg loss (sec. 5.2, Table 5.1; sec. 5.3). A coupling (bridge) is activated when both legs were neighbours of
    # a lost leg; the lost leg leaves the network and rests lifted.
    leg_loss:
      k1_mm: {L3L1: 5.0, R3R1: 5.0}
      k2_mm: {L3L1: 5.0, R3R1: 5.0, L2R1: 10.0, R1L2: 5.0, L1R2: 5.0, R2L1: 10.0,
              L3R2: 10.0, R2L3: 10.0, L2R3: 10.0, R3L2: 10.0}
      # Bridges that also get mechanism 0 (swing inhibition), per single lost leg (two lost: every bridge).
      # A lost middle leg: the ipsilateral bridge only; mechanism 0 on its diagonals too makes the other middle
      # leg a neighbour of four that swings alone (50 mm/s instead of the thesis' ~60 mm/s, docs/fidelity.md).
      mechanism0_bridges: {L1: [L2R1], L2: [L1L3], L3: [L2R3], R1: [R2L1], R2: [R1R3], R3: [R2L3]}
      apply_cog_shift: true         # shift the body away from the lost leg (Fig. 5.7)
      cog_shift_lateral_m: 0.020
      cog_shift_longitudinal_m: 0.020   # front/hind leg lost only
      stiffness_factor: 2.0         # joint stiffness multiplier while a leg is lost (applied by the node)
      disable_reflexes: false       # disable the reflexes of the remaining legs on loss (applied by the node)
      rest_lift_m: 0.060            # resting pose: foot this far above the stance height, at the workspace centre;
                                    # at 35 mm a lost hind leg's foot dragged on the ground while the body tilted
                                    # towards the missing corner (yaw drift, docs/fidelity.md)
      rest_transition_s: 0.5
    # Leg reference trajectories (sec. 4.3): swing height from two second-order polynomials.
    trajectory:
      step_height_m: 0.030
      # Beyond the thesis: the foot lifts before it moves forward and lowers vertically (same swing duration),
      # so a loaded foot is not dragged at lift-off nor skids in at touch-down (docs/fidelity.md sec. 2): part of
      # the step-climbing profile (section posture). 0 / 0 = the thesis' profile.
      lift_fraction: 0.12           # share of the swing spent lifting before the horizontal stroke starts
      lower_fraction: 0.12          # share of the swing spent lowering after the horizontal stroke ended
      # Beyond the thesis: while the foot lifts and while it lowers, its horizontal target keeps the stance motion
      # (stays over its ground point) instead of moving with the body, so a foot still on the ground at lift-off,
      # or already on it before the swing ends, is not dragged at the walking speed (docs/fidelity.md sec. 2). Part
      # of the step-climbing profile; false = the lift-first swing moves with the body.
      ground_fixed_lift_lower: true
      # Beyond the thesis, off: while the foot lifts, the start of its return stroke follows the measured foot
      # (forward kinematics of the measured joint angles) at this rate (1/s), so the loaded leg's horizontal
      # pre-stress is drained instead of springing free as it unloads. At 50 it halves the lift-off slip, but the
      # horizontal load then goes to the other stance feet: on the 15 deg slope and gravel they slide more and the
      # robot walks 2-6 % less far (docs/fidelity.md sec. 2). 0 = off.
      liftoff_release_rate_per_s: 0.0
    # Body posture relative to the feet.
    body:
      height_m: 0.085               # hip plane above the feet (robot.yaml nominal_body_height_m)
      reach_m: 0.072                # AEP/PEP circle centres: this far out along -y of each leg base frame B
      adjust_rate_m_s: 0.02         # rate limit for height and COG-shift (body offset) changes
    # Torque-based contact/collision detection (sec. 4.4); thresholds depend on the leg state.
    contact:
      support_enter_n: 1.5          # vertical foot force from f = -(J^T)^-1 tau to detect support
      support_stay_n: 0.7           # lower threshold to keep support (hysteresis)
      high_load_n: 14.0             # stance load above which the stretch extension is reduced
      collision_threshold_nm: [0.35, 0.35, 0.25]   # per joint (j1, j2, j3) in swing
      collision_force_n: 3.0        # horizontal foot force in swing counted as collision
      filter_time_s: 0.004          # first-order low-pass on the measured torques
      # swing: a leg still loaded this long after lift-off did not lift its foot, and its load counts as a
      # collision, so the elevator raises it. This is the middle legs at an 8 cm step down with the body
      # pitched 15-20 deg: without it they stall there at damping 1.0. 0 = off.
      loaded_swing_arm_s: 0.15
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
      # Joint damping sent with the impedance set-points = this x Appendix A damping (1.0 = thesis value).
      # At 1.0 the emulated legs are near critically damped: a lifted leg's step response overshoots 0-7 %,
      # against 40-55 % at 0.1. The short scenarios keep their outcomes (docs/fidelity.md section 5).
      joint_damping_scale: 1.0
      # Beyond the thesis, opt-in (crawler_walking.posture.STANCE_LOAD_PROFILE): share of the static body weight
      # fed forward as joint torque -J^T F on the stance legs (0..1; 0 = the thesis' pure impedance), so the
      # compliant legs do not carry it by deflecting; the deflection changes over the stance sweep and turned the
      # robot with a leg lost. Measured gains and costs: docs/leg_loss_study.md.
      stance_load_feedforward: 0.0
      stance_load_ramp_s: 0.1       # a touched-down leg takes up its share over this time (0..2 s)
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
      max_sample_gap_s: 0.0025      # a larger stamp gap (missed samples) is no evidence ...
      settle_time_s: 0.1            # ... nor is anything this long after it
      max_sample_lag_s: 0.003       # a sample handled later than this after its stamp is late (no evidence)
    # Body posture from the torque-based gravity vector (beyond the thesis, crawler_walking.posture): rotate the
    # foot targets about the body y axis so that the body pitch returns into the dead band. With the landing hold
    # and the lift-first swing (trajectory) this is the step-climbing profile: the 8 cm step up is crossed and the
    # Fig. 6.12 course completed (docs/fidelity.md sec. 1, 4); all false = the thesis' walking layer.
    posture:
      enabled: true
      dead_band_deg: 4.0
      gain_per_s: 1.0               # rad/s of target rotation per rad of pitch error
      max_rate_dps: 4.0
      max_angle_deg: 10.0
      filter_time_s: 0.5            # low-pass of the gravity direction
      min_support_force_n: 10.0
      # Landing hold (beyond the thesis, independent of enabled): a foot finding support above the stance plane
      # is held landing_press_m below its landing point instead of being pressed down to the stance plane
      landing_hold_enabled: true
      landing_press_m: 0.01
      landing_release_mps: 0.1
      step_mode_rise_m: 0.025       # step mode: after a landing this far above the stance plane, swings ...
      step_mode_time_s: 3.0         # ... this long ...
      step_height_gain: 1.5         # ... with their elevation above the stance plane x this
    # Safety value (sec. 4.4); the leg-loss responses are in section leg_loss
    safety:
      safety_value: true            # start value; 1 = careful mode (a leg needs support to enter stance)
      body_raise_hold_s: 3.0        # higher-level body raise (elevator reflex exhausted) held this long
