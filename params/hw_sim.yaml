# Hardware emulator node `hw_sim` (crawler_hw_sim). ROS 2 parameter-file format; the node also runs
# without this file (the same defaults are built in, see crawler_hw_sim/config.py; a test keeps them equal).
# The robot itself (geometry, gains, friction) comes from robot.yaml. Never set use_sim_time on hw_sim: it IS
# the clock. Terrain keys are nested (terrain.type etc. as ROS parameters).
hw_sim:
  ros__parameters:
    # paced: lockstep capped at the wall clock (never ahead of real time, never steps without the answer; an
    # overloaded machine slows the simulation down, diagnostics report the real-time factor); realtime: strict
    # 1 kHz wall clock (latency work); lockstep: wait for the command answering each joint_states sample
    # (deterministic); fast: as fast as possible (crawler_hw_sim.loop) (paced | realtime | lockstep | fast)
    # (read-only)
    mode: paced
    # open the PyBullet GUI instead of DIRECT mode (read-only)
    gui: false
    # sim time after which the node exits (0 = run forever) [0.0, 10000000.0]
    duration_s: 0.0
    # lockstep and paced: wall time to wait for the answering command before stepping anyway (counted as a late command)
    # [0.001, 60.0] (read-only)
    lockstep_timeout_s: 0.2
    # publish ground_truth/odom every N physics steps [1, 1000]
    ground_truth_every_n: 1
    # diagnostics period in sim time [0.05, 60.0]
    diagnostics_period_s: 1.0
    # realtime: at most this long busy-waiting before each deadline instead of sleeping; the loop spins only as
    # long as its sleeps overshoot (99th percentile + 20 us) [0.0, 0.001] (read-only)
    realtime_busy_wait_s: 0.0003
    # realtime mode: raise the scheduling priority so other processes on the cores preempt the loop less: none |
    # nice (all threads nice -10) | fifo (nice -10 and SCHED_FIFO 10 for the loop thread, which sleeps most of
    # each period); needs CAP_SYS_NICE, else a warning (none | nice | fifo) (read-only)
    realtime_priority: fifo
    # comma-separated node names (e.g. bag_record, the name of a recorder) that must be subscribed to
    # joint_states before the first sample is published, so a recorder started before hw_sim holds the run from
    # its first sample; waits at most 120 s of wall time, then starts with a warning; empty: start at once
    # (read-only)
    start_after_subscribers: ''
    # spin the executor (fault topic, parameter services) every N steps; joint_commands are taken every step
    # directly [1, 100] (read-only)
    executor_every_n: 10
    # no valid joint_commands for longer than this (sim time) -> hold the current posture with the high stiffness
    # of Appendix A [0.002, 10.0]
    command_timeout_s: 0.05
    # damping of the hold posture = this x Appendix A damping [0.1, 2.0] (read-only)
    hold_damping_scale: 1.0
    # gains of the nominal stance held before the first command: Appendix A low or high stiffness (low | high)
    # (read-only)
    startup_stiffness: high
    # sim time the robot settles on its legs in reset(); time restarts at 0 after [0.0, 10.0] (read-only)
    settle_time_s: 0.5
    # initial base position x in world [-100.0, 100.0] (read-only)
    start_x_m: 0.0
    # initial base position y in world [-100.0, 100.0] (read-only)
    start_y_m: 0.0
    # initial base yaw in world [-180.0, 180.0] (read-only)
    start_yaw_deg: 0.0
    # Gaussian noise on the measured joint angles [0.0, 0.1]
    joint_angle_noise_std_rad: 0.0
    # Gaussian noise on the measured joint velocities [0.0, 10.0]
    joint_velocity_noise_std_rad_s: 0.0
    # Gaussian noise on the measured joint torques [0.0, 1.0]
    torque_noise_std_nm: 0.0
    # constant bias added to every measured joint torque [-1.0, 1.0]
    torque_bias_nm: 0.0
    # model the base-joint torque sensor 2.8 cm distal of the axes (sec. 3.2), force assumed at the foot: j1/j2
    # read tau (r - s) / r (r = lever arm), and the torque loop regulating that reading makes the base joints
    # stiffer than commanded (read-only)
    base_sensor_offset_effect: false
    # seed of the sensor noise [0, 2147483647] (read-only)
    noise_seed: 0
    # PyBullet constraint solver iterations per step [5, 500] (read-only)
    physics_solver_iterations: 50
    # drive speed limit: torque that accelerates a joint fades out between 80 % and 100 % of this speed (thesis:
    # max joint velocity > 360 deg/s); 0 = no limit [0.0, 5000.0] (read-only)
    drive_no_load_speed_dps: 450.0
    # reflected drive inertia added about each actuated joint axis (the thesis model has massless legs; 100:1
    # harmonic drives reflect ~1e-4..1e-3); keeps the medial/distal gear coupling from slipping under contact
    # loads [0.0, 0.01] (read-only)
    joint_armature_kgm2: 0.0005
    # elasticity between the measured (motor-side, Hall sensor) angle and the link (harmonic drive +
    # torque-sensor flexure): position = q_link + tau / k and the compliance law acts on it, so k is in series
    # with the commanded stiffness; 0 = rigid (exact link angles) [0.0, 1000000.0] (read-only)
    # Default 500 Nm/rad (an estimate, no datasheet figure for the Crawler). The legs are DLR Hand II fingers:
    # brushless motor (Hall sensors) -> tooth belt 1.2:1 / 2:1 -> 100:1 harmonic drive (1.8 Nm, 6000 rpm input;
    # the proximal motor's 6000 rpm / 1.2 fits it, so the belt sits on the motor side, where its compliance is
    # reflected with ratio^2 = 1e4 and vanishes) -> strain-gauge torque sensor -> link. A size-8 harmonic drive (~1e3 Nm/rad) in series with the sensor flexure (~1e3 Nm/rad)
    # gives ~5e2: 0.2-0.4 Nm of stance torque deflect 0.02-0.05 deg. Lower values (e.g. 40) exaggerate it, for
    # studies of unmeasured compliance (bench/odometry_emulator.py --hw-set drive_stiffness_nm_per_rad=40).
    drive_stiffness_nm_per_rad: 500.0
    # full: PyBullet contacts of every link with Coulomb friction; thesis: the simplified model of sec. 3.5, only
    # the feet touch the terrain and a stance foot outside the friction cone slides with the first-order velocity
    # of eq. 3.23 (crawler_hw_sim.thesis_contact); feet_only: only the feet touch the terrain, Coulomb friction
    # kept (full | thesis | feet_only) (read-only)
    contact_model: full
    # contact_model thesis: v_slip,nom of eq. 3.23 (Appendix A: 1 m/s) [0.01, 100.0] (read-only)
    slip_velocity_nominal_mps: 1.0
    terrain:
      # flat | step (height_m, distance_m, face_angle_deg; height < 0 = step down) | slope (angle_deg, distance_m)
      # | gravel (amplitude_m, seed, cell_size_m) | fig6_12_course (the thesis' mixed course of Fig. 6.12:
      # distance_m, angle_deg, height_m = the edge; see crawler_hw_sim.terrain) (read-only)
      type: flat
      # step height (negative: step down) [-0.2, 0.2] (read-only)
      height_m: 0.04
      # distance of the step edge / slope foot ahead (+x) of the start position; a slanted step face ends here
      # (the new level begins here) and starts |height_m| / tan(face_angle_deg) before it [-10.0, 10.0]
      # (read-only)
      distance_m: 0.3
      # step: inclination of the step face from the horizontal (90 = vertical face; the thesis simulations use
      # slanted steps, sec. 4.4) [10.0, 90.0] (read-only)
      face_angle_deg: 90.0
      # slope angle (positive: uphill along +x) [-45.0, 45.0] (read-only)
      angle_deg: 15.0
      # gravel: peak height deviation of the heightfield [0.0, 0.05] (read-only)
      amplitude_m: 0.01
      # gravel: random seed of the heightfield [0, 2147483647] (read-only)
      seed: 1
      # gravel: heightfield cell size (stone size) [0.005, 0.2] (read-only)
      cell_size_m: 0.02
      # extent of the step / slope / gravel patch (square, centred on the start) [0.5, 50.0] (read-only)
      size_m: 6.0
