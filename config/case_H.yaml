# Case H (Li, Zhu & Du 2021, Table 3): deployment 0.2 m/s, thrust 0.010 N, multiple elements.
# ROS 2 parameter-file layout. '/**' holds the model, shared by every node;
# each node's own section follows ('/**/NODE': the node in any namespace). Units are SI (angles: rad unless _deg).
/**:
  ros__parameters:
    case: "H"
    hub_mass_kg: 400.0  # m_s,init
    hub_radius_m: 2.0  # r_s (I_X = I_Y = m(3r²+h²)/12, I_Z = m r²/2)
    hub_height_m: 2.0
    tether_count: 4
    anchor_radius_m: 2.0  # anchors equally spaced in the spin plane at this radius
    tether_density_kg_m3: 1440.0
    tether_diameter_m: 7.38e-05  # d; A = π d²/4
    youngs_modulus_pa: 70000000000.0
    initial_length_m: 10.0
    remote_unit_mass_kg: 1.5  # Decision: 1.5 kg (not stated in the paper)
    sun_gravity: true
    sun_mu_m3_s2: 1.3271244e+20
    initial_distance_m: 149597870700.0  # R0 = 1 AU on +X_g; V0 circular about +Z_g
    initial_euler_rad: [0.0, 0.0, 0.0]
    initial_omega_deg_s: [1.141e-05, 0.0, 0.48]
    desired_omega_deg_s: [1.141e-05, 0.0, 0.48]
    control: "continuous"  # continuous (paper) | sampled (zero-order hold) | off
    continuous_kp: 1000000.0
    continuous_kd: 1000000.0
    control_period_s: 0.01
    sampled_natural_frequency_rad_s: 2.0  # sampled PD: K_P = I ω_n², K_D = 2ζ I ω_n
    sampled_damping_ratio: 1.0
    deploy_speed_m_s: 0.2  # |ṗ_pre|; the reel pays out at this rate
    thrust_n: 0.01  # tangential thrust per remote unit along +Y'
    multiple_elements: true
    standard_element_length_m: 20.0  # L_s; tether j uses [1 + element_length_step (j−1)] L_s
    division_factor: 1.65  # L_max = division_factor · L_s
    element_length_step: 0.01
    jam_tether: 0  # 1-based; 0 = no jam
    jam_time_s: 100.0
    step_control: "adaptive"  # adaptive (error-controlled, docs/model.md §18) | fixed (steps of dt_s)
    rtol: 1.0e-6  # adaptive: local position error per step, relative to the deployed length
    dt_s: 0.0005  # the fixed step (step_control: fixed; esail run --dt)
    end_time_s: 750.0
    stages: 2
    newton_tolerance: 1.0e-10
    newton_max_iterations: 100
    max_step_halvings: 4
    jacobian_reuse_steps: 20
    wrap_angle_deg: 90.0
    output_interval_s: 0.1
    snapshot_interval_s: 10.0
/**/esail_simulator:
  ros__parameters:
    publish_rate_hz: 20.0  # state topics, sim time; odometry and /clock go every tick
    lockstep: true  # wait for torque and thrust stamped t_k before integrating
    real_time_factor: 0.0  # free-run pacing; 0 = as fast as possible
    command_timeout_s: 2.0  # wall time without commands before reporting
    on_command_timeout: "pause"  # pause | hold
    keep_alive_after_stop: false
    duration_s: 0.0  # 0 = end_time_s
    wait_for_subscribers: false
    executor: "events"  # events | single
    predict_commands: false  # lockstep: integrate ahead on the predicted commands (same result; pays where a period costs more than a fork and a core is free)
    clock_rate_hz: 0.0  # /clock rate in sim time; 0 = at every control tick
/**/esail_controller:
  ros__parameters:
    executor: "events"
/**/esail_recorder:
  ros__parameters:
    rescan_period_s: 1.0
    flush_period_s: 1.0
    chunk_size_bytes: 262144
    compression: "zstd"  # zstd | lz4 | none
    executor: "events"
