# halfcar_ros parameters: the seed scenario (MODEL.md sections 4 and 10).
# ROS 2 params-file format: '/**' applies to every node; a node's own section (road_profile,
# plant_simulator, controller, power_monitor, recorder, bag_player, simulate) overrides it.
# Doubles must be written with a decimal point (ROS 2 does not convert 3 to 3.0).
# Every parameter, its unit and its range: doc/parameters.md.
/**:
  ros__parameters:
    vehicle:
      M: 1100.0
      I: 580.0
      m_f: 80.0
      m_r: 80.0
      k_f: 16000.0
      k_r: 16000.0
      k_nf: 0.0
      k_nr: 0.0
      c_f: 1400.0
      c_r: 1600.0
      damper_asymmetric: false
      c_f_comp: 1400.0
      c_r_comp: 1600.0
      k_tf: 190000.0
      k_tr: 190000.0
      c_tf: 1550.0
      c_tr: 1650.0
      a: 1.6
      b: 1.7
      g: 9.81
      travel_limit: 0.1
      u_max: 3000.0
    initial:
      z_c: 0.02
      z_c_dot: 0.0
      phi: 0.01
      phi_dot: 0.0
      z_f: 0.0
      z_f_dot: 0.0
      z_r: 0.0
      z_r_dot: 0.0
    road:
      type: sine
      speed: 20.0
      rear_delay: true
      sine_amplitude: 0.03
      sine_frequency: 5.0
      bump_height: 0.05
      bump_length: 5.0
      bump_start: 0.5
      iso_class: C
      iso_seed: 1
      iso_n_min: 0.011
      iso_n_max: 2.83
      iso_n_count: 400
      iso_fade_length: 5.0
      csv_path: ''
      csv_abscissa: time
    controller:
      algorithm: composite
      k_1: 10.0
      k_2: 10.0
      k_3: 10.0
      k_4: 10.0
      gamma_1: 1.0e-05
      gamma_2: 1.0e-05
      kappa_1: 500.0
      kappa_2: 500.0
      forgetting: 0.1
      regression: increment
      filter_tau: 0.02
      M_min: 900.0
      M_max: 1500.0
      I_min: 400.0
      I_max: 800.0
      M_hat_0: 1000.0
      I_hat_0: 500.0
      T_r: 1.5
      c_sky: 3000.0
    sim:
      rate_hz: 1000.0
      substeps: 1
      duration: 5.0
      mode: lockstep
      lockstep_timeout: 5.0
      command_timeout: 0.005

