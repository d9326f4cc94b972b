# DLR Crawler robot model (thesis Table 3.1, Table 3.2, Appendix A). ROS 2 parameter-file format:
# every node reads the `robot.*` parameters from here; crawler_description loads the same file ROS-free.
/**:
  ros__parameters:
    robot:
      # Body (Appendix A, Table A.1)
      body_mass_kg: 3.02            # sim body mass; with 6 x 0.08 kg legs the total is 3.5 kg (sec. 3.1)
      body_inertia_kgm2: [0.0153, 0.0221, 0.0313]   # Jxx, Jyy, Jzz about the body COM
      body_size_m: [0.29, 0.15, 0.04]               # collision box (x, y, z), centred on the hip plane
      lb_m: 0.25                    # front-to-hind leg base distance
      bb1_m: 0.22                   # width between the middle leg bases
      bb2_m: 0.176                  # width between the front/hind leg bases
      alpha_leg_deg: 15.0           # downward tilt of each leg base (in the DH row B->0)
      beta_leg_deg: 50.0            # front/hind legs w.r.t. the body xz-plane
      # Leg (Table 3.1)
      l1_m: 0.075
      l2_m: 0.04
      l3_m: 0.04
      leg_link_masses_kg: [0.04, 0.02, 0.02]        # proximal, medial, distal (sim; thesis model: massless legs)
      link_radius_m: 0.008          # collision cylinder radius of the leg links (see crawler_description/urdf.py)
      foot_radius_m: 0.008          # collision sphere at the foot tip (the FK point is its centre)
      joint_min_deg: [-37.0, -55.0, -20.0]
      joint_max_deg: [37.0, 75.0, 105.0]
      max_joint_velocity_dps: 360.0
      max_joint_torque_nm: [2.5, 2.5, 1.5]
      # Joint compliance (Appendix A)
      stiffness_low_nm_per_rad: [8.0, 6.0, 6.0]
      stiffness_high_nm_per_rad: [16.0, 12.0, 12.0]
      damping_nms_per_rad: [0.2, 0.2, 0.1]
      # Base-joint torque sensor offset (sec. 3.2)
      base_sensor_offset_m: 0.028
      # Ground (Appendix A)
      friction: 0.8
      # Nominal stance: foot below the hip plane at this height, this far out along -y of B (workspace centre,
      # chosen so a 55 mm circle around it is inside the joint ranges, see crawler_description.workspace)
      nominal_body_height_m: 0.085
      nominal_foot_reach_m: 0.072
