# Leg odometry (thesis ch. 6), node `leg_odometry`. ROS 2 parameter-file format; crawler_odometry loads the same
# file ROS-free (crawler_odometry.config, whose SPECS give every key's range and description). `odometry.*` are the
# values of the level-ground parameter set; the estimator switches to the rough set (`odometry.adaptation.rough.*`)
# by itself, from the reflex activity in gait_state and the height differences of its stance feet (sec. 6.3.2).
leg_odometry:
  ros__parameters:
    use_sim_time: true
    publish_tf: true              # only where tf2_msgs can be imported (not on the PyPI wheels)
    diagnostics_period_s: 0.5     # sim time between diagnostics messages
    reject_log_period_s: 2.0      # rate limit of the log line for rejected joint_states
    odom_period_s: 0.0            # sim time between odom / odom/stage1 / tf messages; 0 = every sample (1 kHz:
                                  # consumers of the contract get every estimate); the demo uses 0.01
    odometry:
      contact:
        # Two thresholds on the support force f_z (base_link) of each foot, from f = -(J^T)^-1 tau: a higher
        # one to enter stance (skips the error-prone touch-down and loading phase), a lower one to stay.
        enter_force_n: 4.0
        stay_force_n: 3.0
        min_distal_inclination_deg: 0.0   # a foot in contact whose distal link lies flatter than this to the ground
                                          # (stance-foot plane, else the estimate's horizontal) leaves the fit:
                                          # the link's side carries the load, the foot centre is no fixed point
      stage1:
        min_contacts: 3                   # rigid fit needs >= 3 non-collinear feet
        min_spread_m: 0.02                # second singular value of the centred foot cloud (non-collinear)
        slip_threshold_m: 1.0e-5          # 1st threshold: rms fit residual per step that triggers slip handling
                                          # (3e-5 let the creeping slide of unloading feet through: yaw drift)
        discard_threshold_m: 8.0e-5       # 2nd threshold: residual above it -> the increment is discarded
                                          # (tuning half: 2e-5 lost the increments of loaded feet on the floor,
                                          # flat_fast_0 4.3 -> 1.6 %, leg_loss_0 5.6 -> 3.5 %)
        invalid_window_s: 1.0             # sliding window for counting discarded increments
        invalid_after_discards: 100       # more discards than this in the window -> odometry invalid
        foot_contact_point: true          # pair the material contact points of the rolling spherical feet (foot
                                          # radius of robot.yaml), not the sphere centres, which move as they roll
        contact_normal_from_feet: true    # rolling feet touch the ground along the normal of the stance-foot
                                          # plane, not gravity (slope_up_0, tuning, rolling feet: 10.4 -> 10.0 %)
        fallback_force_n: 1.0             # < min_contacts feet in contact at both steps: feet above this force
                                          # at both steps make the fit (load-weighted): no lost increment
        full_weight_force_n: 15.0         # fit weight of a foot = min(1, f_z / this) (f_z at both steps); 0 = the
                                          # thesis' binary weights. Lightly loaded feet (touch-down, lift-off)
                                          # slide and roll: weighting them by load cut the emulator yaw drift
                                          # by ~25 % (flat_30_low 3.9 -> 3.0 deg)
        rotation_threshold_m: 4.0e-5      # a discarded increment (residual above the 2nd threshold) keeps the
                                          # rotation of its fit up to this residual; only its translation is lost.
                                          # Only the rough set discards below it (2e-5). Tuning half, fused
                                          # endpoint % / yaw deg, 0 -> 4e-5 -> 8e-5 -> always: gravel_0 9.2/-14.8
                                          # -> 8.2/-12.5 -> 7.7/-10.2 -> 7.2/-10.1, slope_up_0 14.3/-5.0 ->
                                          # 13.8/-3.8 -> 12.9/-1.5 -> 12.8/-1.0, fig_6_12_0 4.0/+3.7 -> 4.7/+0.6
                                          # -> 5.2/-0.3 -> 5.3/-0.7, limp_leg_0 9.3/-0.3 -> 8.2/-3.4 -> 9.3/-8.3
                                          # -> 13.8/-20.7 (three-foot fits with a sliding foot turn too far)
        bridge_insufficient: true         # < 3 stance feet at both steps (a lost leg leaves two feet carrying
                                          # the body around its loss): the increment is the mean body velocity
                                          # of the applied ones x dt instead of nothing (leg_loss_0, tuning:
                                          # the lost increments were 3.0 of its 3.3 % shortfall)
        bridge_insufficient_needs_lost_leg: true  # ... only while gait_state reports a leg lost: with six legs a
                                          # moment of < 3 stance feet is a loading transient (the body may sway
                                          # back). Tuning half, off -> on: fig_6_12_0 4.7 -> 4.2 %, step_up_0
                                          # 30.2 -> 29.6, slope_up_0 13.8 -> 13.6, gravel_0 8.2 -> 8.1, step_down_0
                                          # 4.0 -> 3.9, leg loss / limp leg unchanged (not bridging at all:
                                          # limp_leg_0 8.2 -> 18.1 %)
        # While gait_state reports a leg lost, the increments the fit cannot take are measured from the feet that
        # remain instead of bridged. Tuning half (leg_loss_0 / limp_leg_0, fused endpoint % of path, 3-D): none
        # 3.62 / 14.09; two-foot 0.78 / 12.25; + agreeing feet 0.78 / 9.79; + vertical from the bridge for the
        # two-foot ones 0.90 / 8.73, for both 0.90 / 6.48; agreeing feet alone 3.62 / 11.14. Courses without a
        # lost leg are not touched.
        two_foot_increment_lost_leg: true  # exactly two stance feet: their increment (the smallest rotation
                                          # turning the line through them, their centroid's translation): the
                                          # body's yaw and sway over the two feet, which the bridge misses
        discarded_from_agreeing_feet_lost_leg: true  # a discarded fit keeps its rotation (as above) and takes
                                          # the mean translation of its feet without the one farthest from the
                                          # median (each foot's own translation against that rotation)
        lost_leg_vertical_from_bridge: true  # ... both with the vertical part of the bridging velocity (the body
                                          # tips over the remaining feet unseen, mostly up or down)
        rolling_from_residual: true       # a stance foot's rolling shift (foot_contact_point) is left out while
                                          # the fit's residual is lower without it (low-passed over its stance): a
                                          # foot wedged between stones does not roll. Tuning half, fused endpoint
                                          # %: gravel_0 6.5 -> 5.7, slope_up_0 4.4 -> 4.0, sideways_0 1.2 -> 1.0,
                                          # omni_0 1.9 -> 1.5, step_down_0 1.2 -> 1.0
        rolling_evidence_steps: 200       # time constant of that low-pass in fit steps (1 kHz: 0.2 s). Tuning half
                                          # endpoint sum %: 1 (greedy, per step) 37.9, 20: 37.8, 200: 37.6, 1000:
                                          # 38.4 (greedy: slope_down_0 1.5 -> 2.6)
        discarded_agreement_m: 5.0e-6     # no leg lost: a discarded fit is redone from the largest set of its feet
                                          # whose mutual distances changed by at most this in the step (>= 3: rigid
                                          # fit, 2: the two-foot increment); a foot sliding on a step face or a
                                          # stone falls out (0 = off). Tuning half, off -> 5e-6: step_up_0 15.1 ->
                                          # 14.3 %, slope_up_0 5.2 -> 4.4, gravel_0 6.4 -> 6.5 (1e-5: 7.3)
        bridge_discarded: false           # residual above the 2nd threshold: not bridged (feet sliding on a
                                          # slope carry the body back: bridging doubled slope_up_0's error)
        bridge_discarded_with_lost_leg: false  # with a leg lost (gait_state) bridge them too? limp_leg_0
                                          # (tuning) 21.5 -> 18.0 %, leg_loss_0 2.04 -> 1.97 %, but the demo's
                                          # leg-loss 5 s segment 23 -> 47 %: off
        bridge_max_s: 1.0                 # no bridging after this long without an applied increment
        bridge_time_constant_s: 1.0       # low-pass of the applied increments: about one gait cycle
      stage2:
        min_contacts: 3
        min_force_ratio: 0.5              # |sum f| / (m g) accepted range for a gravity measurement
        max_force_ratio: 1.6
        init_tilt_from_torques: true      # start frame = gravity-aligned body frame at the start (sec. 6.2.1)
        init_samples: 50                  # torque samples averaged for the initial tilt
        compensate_leg_gravity: true      # subtract the torques carrying the leg links (robot.yaml masses)
        support_force_n: 1.0              # legs with f_z above this make up the gravity vector (0 = the stance
                                          # legs of the contact thresholds): a loading/unloading leg below the
                                          # contact thresholds still carries weight, partly horizontally, and
                                          # leaving it out biased the measured pitch by ~0.3 deg while walking
        drive_inertia_kgm2: 5.0e-4        # reflected drive inertia per joint (the emulator's joint_armature_kgm2): the
                                          # measured torque also accelerates it; I x (joint acceleration from the
                                          # joint velocities) comes off before f = -(J^T)^-1 tau (0: a link-side
                                          # torque sensor). Emulator, flat 60 mm/s, walking: see force_at_contact_point
        force_at_contact_point: true      # the foot force acts at the contact point of the rolling foot (foot radius
                                          # below the centre along the ground normal), not the centre: there the
                                          # horizontal part has a lever arm about the medial/distal axes. Emulator,
                                          # flat 60 mm/s, PyBullet contact forces: the legs' x-force error standing
                                          # +-0.075 -> 0.000 N; walking pitch bias of the force sum -0.275 deg ->
                                          # -0.166 (this) -> -0.129 (with the drive inertia); true forces: -0.081
      stage3:
        # Per-step (1 kHz) covariances of the 2-state (pitch, roll) error-state Kalman filter, rad^2.
        # Qm >> Qp (sec. 6.2.3); the steady gain ~ sqrt(Qp/Qm) sets how fast stage 2 pulls the tilt.
        qp_rad2: [2.0e-8, 2.0e-8]
        qp_neglected_rad2: [1.0e-6, 1.0e-6]  # added to qp in a step whose stage-1 increment was neglected (the body
                                          # may tilt unseen: a limp leg rocks it by ~6 deg within a gait cycle).
                                          # Without a lost leg (below), tuning half, 1e-6: limp_leg_0 pitch rms
                                          # 4.86 -> 4.26 deg, slope_up_0 1.00 -> 0.77, but gravel_0 endpoint 8.2 ->
                                          # 9.7 %; 1e-5: limp_leg_0 3.49 deg, gravel_0 11.0 %
        qp_neglected_needs_lost_leg: true # ... only while gait_state reports a leg lost (the body tilts about the
                                          # missing support; on gravel a neglected step is a slipping foot and
                                          # stage 2 no better): gravel unchanged. Tuning half, 0 / 1e-6 / 3e-6 /
                                          # 1e-5: limp_leg_0 6.48 / 5.62 / 5.89 / 5.88 %, pitch rms 5.47 / 3.08 /
                                          # 2.62 / 2.52 deg; leg_loss_0 0.90 / 0.99 / 1.13 / 1.28 %
        qm_rad2: [0.05, 0.05]             # ... of a stage-2 tilt, at most (an impact, the body accelerating)
        # The tilt error of stage 2 grows with the deviation of its force from the weight: |sum f| / (m g) within
        # 2 % of 1 has 0.8-2.0 deg rms error, beyond 5 % 3-5 deg (flat_fast_0, tuning). Such a measurement counts
        # more: qm = min(qm_rad2, qm_floor_rad2 (1 + (deviation / qm_force_ratio_width)^2)).
        qm_floor_rad2: [0.02, 0.02]       # ... of a tilt whose force equals the weight
        qm_force_ratio_width: 0.02        # 0 = qm_rad2 always. Tuning half, fused endpoint % (sum of 14):
                                          # constant 42.69 -> 42.67, fused <= stage 1 on 9 -> 11 courses, worst
                                          # pitch/roll rms 2.68 -> 2.58 deg (flat_fast_0 0.34 -> 0.24 %, z +0.26
                                          # -> +0.13 cm; gravel_0 6.38 -> 6.46, limp_leg_0 5.05 -> 5.16)
        p0_rad2: [1.0e-4, 1.0e-4]
      covariance:
        # Pose covariance = accumulated fit residuals + a path-proportional term; tilt from the filter P.
        translation_noise_per_m: 0.02     # 1-sigma odometry drift per metre travelled (thesis: 1-3 %)
        min_translation_std_m: 1.0e-6     # floor per increment (exact synthetic data gives zero residual)
        yaw_noise_rad_per_rad: 0.04       # 1-sigma yaw drift per radian turned (thesis: 2-5 deg / 90 deg)
      twist_time_constant_s: 0.1          # low-pass of the 1 kHz increments for the published twist
      clock_jump_back_s: 0.01             # a stamp this far behind the last one = emulator restart
      adaptation:
        # What the estimator takes from the walking layer (gait_state, the same message in the node and in the
        # batch evaluation) and its own switch of the parameter set; never the course or ground truth.
        exclude_lost_legs: true           # phase 2 (lost, reported or self-detected): out of the fit and gravity
        exclude_reflex_legs: true         # search / elevator reflex: out of the fit; gravity skipped if loaded
        exclude_swing_legs: false         # swing phase: out of the fit
        rough_reflex_rate_per_s: 0.5      # reflex activations per second (all legs) that select the rough set
        rough_height_deviation_m: 0.006   # stance foot this far off the plane of the stance feet -> rough set
        rough_window_s: 4.0               # window of both triggers
        rough_hold_s: 6.0                 # the rough set stays this long after the last trigger
        rough:                            # overrides of the rough set (gravel, steps)
          contact: {stay_force_n: 2.5}
          stage1: {foot_contact_point: true,      # the rolling pairing here too (tuning half, ground-truth
                                                  # foot slip: the material point stays put on the floor, steps
                                                  # and downhill, the sphere centre slides back on gravel and
                                                  # uphill; false made sideways_0 6.2 %, true 2.0 %, step_down_0
                                                  # 4.9 -> 2.4, slope_down_0 9.2 -> 5.6, fig_6_12_0 5.0 -> 2.9,
                                                  # gravel_0 10.3 -> 7.7, slope_up_0 5.2 -> 10.7 %). The rough set
                                                  # was chosen on flat ground by stretch reflexes (sideways, curve)
                   discard_threshold_m: 2.0e-5}   # slope_up_0: 6.6 % with 8e-5, 4.6 % with 2e-5
          stage3: {qp_rad2: [1.0e-8, 1.0e-8]}
