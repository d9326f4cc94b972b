# Leg odometry (thesis ch. 6), node `leg_odometry`. ROS 2 parameter-file format; crawler_odometry loads the same
# file ROS-free (crawler_odometry.config). `odometry.*` are the base values, `profiles.<name>.*` override them per
# dominating gait / terrain / joint stiffness (sec. 6.3.2). Select one with `profile` at start or at run time
# (`ros2 param set /leg_odometry profile flat_fast_high`).
leg_odometry:
  ros__parameters:
    use_sim_time: true
    profile: flat_slow_low
    publish_tf: true              # only where tf2_msgs can be imported (not on the PyPI wheels)
    diagnostics_period_s: 0.5     # sim time between diagnostics messages
    reject_log_period_s: 2.0      # rate limit of the log line for rejected joint_states
    odometry:
      contact:
        # Two thresholds on the support force f_z (base_link) of each foot, from f = -(J^T)^-1 tau: a higher
        # one to enter stance (skips the error-prone touch-down and loading phase), a lower one to stay.
        enter_force_n: 3.0
        stay_force_n: 1.5
      stage1:
        min_contacts: 3                   # rigid fit needs >= 3 non-collinear feet
        min_spread_m: 0.02                # second singular value of the centred foot cloud (non-collinear)
        slip_threshold_m: 1.0e-5          # 1st threshold: rms fit residual per step that triggers slip handling
                                          # (3e-5 let the creeping slide of unloading feet through: yaw drift)
        discard_threshold_m: 8.0e-5       # 2nd threshold: residual above it -> the increment is discarded
        invalid_window_s: 1.0             # sliding window for counting discarded increments
        invalid_after_discards: 100       # more discards than this in the window -> odometry invalid
        foot_contact_point: true          # pair the material contact points of the rolling spherical feet (foot
                                          # radius of robot.yaml), not the sphere centres, which move as they roll
        full_weight_force_n: 15.0         # fit weight of a foot = min(1, f_z / this) (f_z at both steps); 0 = the
                                          # thesis' binary weights. Lightly loaded feet (touch-down, lift-off)
                                          # slide and roll: weighting them by load cut the emulator yaw drift
                                          # by ~25 % (flat_30_low 3.9 -> 3.0 deg)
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
      stage3:
        # Per-step (1 kHz) covariances of the 2-state (pitch, roll) error-state Kalman filter, rad^2.
        # Qm >> Qp (sec. 6.2.3); the steady gain ~ sqrt(Qp/Qm) sets how fast stage 2 pulls the tilt.
        qp_rad2: [2.0e-8, 2.0e-8]
        qm_rad2: [0.05, 0.05]
        p0_rad2: [1.0e-4, 1.0e-4]
      covariance:
        # Pose covariance = accumulated fit residuals + a path-proportional term; tilt from the filter P.
        translation_noise_per_m: 0.02     # 1-sigma odometry drift per metre travelled (thesis: 1-3 %)
        min_translation_std_m: 1.0e-6     # floor per increment (exact synthetic data gives zero residual)
        yaw_noise_rad_per_rad: 0.04       # 1-sigma yaw drift per radian turned (thesis: 2-5 deg / 90 deg)
      twist_time_constant_s: 0.1          # low-pass of the 1 kHz increments for the published twist
      clock_jump_back_s: 0.01             # a stamp this far behind the last one = emulator restart
    profiles:
      # vdes 3 cm/s (pentapod/tetrapod) and 6 cm/s (tripod), low (medium) and high joint stiffness, lab
      # floor and gravel. Thesis: the entry threshold depends on speed only; the stay threshold on terrain
      # and gait; Qp is smaller on gravel, larger for the tripod and for high stiffness on the floor.
      # Tuned on the emulator + walking layer runs of bench/odometry_emulator.py (elastic drives, one run per
      # case, evaluated at 1.5 m): with the leg-gravity compensation a stay threshold close to the entry one gave
      # the smallest yaw drift on the floor; on the gravel heightfield the feet slide rather than roll, so the
      # rolling-foot pairing is off. The second slip threshold (discard) is lower at 3 cm/s: the slower gait has
      # enough overlapping stance legs to drop the increments of sliding tripods, and stage 2 then removes the
      # tilt the gaps leave (flat_30_low 2.1 -> 1.2 %); at 6 cm/s (tripod) it discarded too much. Qp is lowered
      # where stage 1 tilts less than stage 2's dynamic force noise.
      flat_slow_low:
        contact: {enter_force_n: 4.0, stay_force_n: 3.0}
        stage1: {discard_threshold_m: 2.0e-5}
        stage3: {qp_rad2: [2.0e-8, 2.0e-8]}
      flat_slow_high:
        contact: {enter_force_n: 4.0, stay_force_n: 3.0}
        stage1: {discard_threshold_m: 3.0e-5}
        stage3: {qp_rad2: [1.0e-8, 1.0e-8]}
      flat_fast_low:
        contact: {enter_force_n: 4.0, stay_force_n: 3.0}
        stage3: {qp_rad2: [1.0e-8, 1.0e-8]}
      flat_fast_high:
        contact: {enter_force_n: 4.0, stay_force_n: 3.0}
        stage3: {qp_rad2: [5.0e-9, 5.0e-9]}
      gravel_slow:
        contact: {enter_force_n: 4.0, stay_force_n: 2.5}
        stage1: {foot_contact_point: false}
        stage3: {qp_rad2: [1.0e-8, 1.0e-8]}
      gravel_fast:
        contact: {enter_force_n: 4.0, stay_force_n: 2.5}
        stage1: {foot_contact_point: false}
        stage3: {qp_rad2: [2.0e-8, 2.0e-8]}
      flat_turning:
        contact: {enter_force_n: 3.0, stay_force_n: 1.5}
        stage3: {qp_rad2: [2.0e-8, 2.0e-8]}
      gravel_turning:
        contact: {enter_force_n: 3.0, stay_force_n: 2.0}
        stage1: {foot_contact_point: false}
        stage3: {qp_rad2: [1.0e-8, 1.0e-8]}
