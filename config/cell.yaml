# ROS 2 parameters of the calibration cell's nodes (rclpy params-file format).
# The operator script passes this file to every node and adds, per run, what only
# the run knows (ports, plan file, run folder) as -p overrides.
# Node names are matched in any namespace (/**/), so one file serves /cell_01, /cell_07, ...

/**/imu_driver:
  ros__parameters:
    sample_rate_hz: 200.0                 # ADIS16400 burst rate through the bridge (1..819.2)
    frame_id: imu_link
    accel_noise_density_mps2_per_sqrt_hz: 0.0049033   # 0.5 mg/sqrt(Hz), ADIS16400 datasheet
    gyro_noise_density_rad_s_per_sqrt_hz: 0.00087266  # 0.05 deg/s/sqrt(Hz)
    bandwidth_hz: 330.0

/**/encoder:
  ros__parameters:
    sample_period_s: 0.002                # decoder card sampling period T_s
    frame_id: table

/**/reference_model:
  ros__parameters:
    half_window_s: 0.02                   # encoder fit window: +/-20 ms (also its latency)
    encoder_sample_period_s: 0.002

/**/motor_command:
  ros__parameters:
    sensor_range_g: 18.0                  # ADIS16400 range
    range_margin: 0.9                     # use at most 90 % of it
    table_rating_rad_s: 36.6              # motor 1750 RPM through the 5:1 belt
    max_alpha_rad_s2: 1.2                 # the table's torque-limited 1.4 rad/s^2 with margin
    stale_timeout_s: 0.5
    overspeed_margin: 0.05
    remount_settle_s: 0.5
    start_delay_s: 2.0
    startup_timeout_s: 15.0              # then encoder and IMU must both be heard, or the run fails

/**/estimator:
  ros__parameters:
    noise_model: static                   # static: sigma measured from the run's rest holds; appendix_c: from the spec
    error_state_every_n: 10               # publish ErrorState every n-th update
    pair_timeout_s: 1.0
    finish_grace_s: 1.0

/**/recorder:
  ros__parameters:
    storage: mcap
    bag_version: 9
    extra_topics: [/diagnostics]          # REP-107 diagnostics are global: keep the cell's health in its bag
