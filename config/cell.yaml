# ROS 2 parameters of the calibration cell's nodes (rclpy params-file format), each node's own
# settings only. Every key is checked before anything starts against calib_rig/core/node_params.py,
# which holds each parameter's type, range and meaning: an unknown key, a wrong type, NaN or a value
# out of range is refused naming this file and the key.
# Not here, because they have a source of their own (calib_rig/core/cell_config.py):
#   the sensor's range and noise: the sensor spec (--sensor-spec);
#   the IMU rate and the encoder period: the devices (the simulator announces them; on hardware
#   the ports file states them and the drivers verify them against what arrives);
#   the plan, the ports and the run folder: the runner.
# Node names are matched in any namespace (/**/), so one file serves /cell_01, /cell_07, ...

/**/imu_driver:
  ros__parameters:
    frame_id: imu_link

/**/encoder:
  ros__parameters:
    frame_id: table

/**/reference_model:
  ros__parameters:
    half_window_s: 0.02                   # encoder fit window: +/-20 ms (also its latency)
    pending_timeout_s: 5.0                # an IMU sample waits this long for encoder data (a loaded machine lags)

/**/motor_command:
  ros__parameters:
    range_margin: 0.9                     # the plan may use at most 90 % of the sensor's range
    table_rating_rad_s: 36.6              # motor 1750 RPM through the 5:1 belt
    max_alpha_rad_s2: 1.2                 # the table's torque-limited 1.4 rad/s^2 with margin
    stale_timeout_s: 0.5
    overspeed_margin: 0.05                # either speed channel above the limit by this: ESTOP
    speed_disagreement_rad_s: 0.5         # encoder and controller speeds further apart: ESTOP
    remount_settle_s: 0.5
    start_delay_s: 2.0
    startup_timeout_s: 15.0               # then encoder and IMU must both be heard, or the run fails

/**/estimator:
  ros__parameters:
    noise_model: static                   # static: sigma measured from the run's rest holds; appendix_c: from the spec
    error_state_every_n: 10               # publish ErrorState every n-th update
    pair_memory_s: 60.0                   # a memory bound, not a timeout: a late sample is waited for, whatever the load
    leg_end_guard_s: 0.25                 # pairs this close before their leg's end are left out (the mounting may change there)
    finish_grace_s: 2.0                   # after the plan: finish once the references have been quiet this long
    finish_timeout_s: 60.0                # ... or at the latest this long after the plan completed
    estimate_rig_terms: true              # the result estimates the rig terms with the 12 and states the GUM budget;
                                          # false: the 12-state sigma, right only on a perfect rig (docs/rig_estimate.md)

/**/recorder:
  ros__parameters:
    storage: mcap
    bag_version: 9
    extra_topics: [/diagnostics]          # REP-107 diagnostics are global: keep the cell's health in its bag
