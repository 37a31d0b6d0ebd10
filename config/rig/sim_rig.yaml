# The simulated rig (calib_rig.sim). Every key is optional; absent keys keep the
# built-in default, unknown keys are refused. These values ARE the defaults
# (a test checks that), with where each comes from. SI units throughout.
#
# The rig's imperfections (geometry.radius_error_m, lever_arms_m, block_angle_error_rad,
# tilt_rad, tilt_azimuth_rad; imu.time_offset_s, clock_error_ppm; site.gravity_mps2)
# are TRUE values the simulated physics uses, not tolerances: any sign is allowed.
# All default to the perfect rig. Exact semantics and frames: docs/rig_imperfections.md.

motor:                         # Table 3.1: 12 V, 1750 RPM, 1/2 HP, 18 in.lbf, 39 A
  rated_torque_n_m: 2.0337     # 18 in.lbf; the speed controller's current limit
  no_load_speed_rad_s: 183.26  # 1750 RPM, taken as the motor's top speed
  full_load_current_a: 39.0    # current = 39 A * torque / rated torque
  gear_ratio: 5.0              # ASSUMPTION: 5:1 belt. Table rating = 183.26 / 5 = 36.65 rad/s (350 RPM)

table:                         # Section 3.1: aluminium disc, 90 cm across, 4 cm thick
  disc_radius_m: 0.45
  disc_thickness_m: 0.04
  disc_density_kg_m3: 2700.0   # m = 68.7 kg, I = 1/2 m R^2 = 6.96 kg.m^2
  extra_inertia_kg_m2: 0.10125 # ASSUMPTION: block + sensor, 0.5 kg at 0.45 m
  viscous_friction_n_m_s_per_rad: 0.01   # ASSUMPTION: small bearing/belt drag
  coulomb_friction_n_m: 0.05             # ASSUMPTION
  block_size_m: 0.1            # ASSUMPTION: a block 10 cm across; two blocks' centres closer than this collide
  # => I = 7.06 kg.m^2, alpha_max = (5 * 2.0337 - 0.05) / 7.06 = 1.43 rad/s^2,
  #    0 -> 15 rad/s in about 10.5 s at the torque limit

controller:
  speed_loop_time_constant_s: 0.2
  default_ramp_rad_s2: 1.0     # until SET_RAMP; below alpha_max
  max_ramp_rad_s2: 5.0         # SET_RAMP above this is NAKed (RAMP_OUT_OF_RANGE)
  estop_decel_rad_s2: 5.0      # brake on ESTOP and on any fault
  overcurrent_time_s: 5.0      # loop demanding more than the current limit this long -> OVERCURRENT
  watchdog_timeout_s: 1.0      # no valid command this long while turning -> WATCHDOG (protocol value)
  integration_step_s: 0.001    # 1 kHz loop and physics step

encoder:                       # Table 4.1: 19-bit absolute encoder
  sample_period_s: 0.002       # T_s of the M-method: Q_v = 2 pi / (P T_s) = 0.006 rad/s
  counts_per_rev: 524288

imu:                           # ADIS16400; accelerometer errors and noise come from the --truth file
  sample_rate_hz: 819.2        # the ADIS16400 at SMPL_PRD 1 (its fastest); 1 .. 819.2 Hz
  gyro_noise_rad_s: 0.02       # per sample: 0.05 deg/s/sqrt(Hz) * sqrt(1.6 * 330 Hz)
  temperature_c: 25.0
  temperature_noise_c: 0.05
  # IMU timing against the true time (the encoder's time base): sample k is taken at
  #   t_k = k / (sample_rate_hz * (1 + clock_error_ppm * 1e-6)) + time_offset_s
  # while its counter says k (a host stamping it k / sample_rate_hz is off by t_k - k / f_s).
  time_offset_s: 0.0           # true time of a sample minus the time its stamp claims (at k = 0)
  clock_error_ppm: 0.0         # > 0: the IMU crystal runs fast; live, frames are also sent at that rate

geometry:                      # where the sensor really is
  radius_m: 0.45               # the thesis's R
  radius_error_m: 0.0          # true radius = radius_m + radius_error_m
  azimuth_rad: 0.0             # where the block stands: its table angle = the encoder's + azimuth_rad
  tilt_rad: 0.0                # spin-axis tilt (Section 3.5.2 found up to 0.0015 rad): table-frame
                               # gravity g (sin t cos(a - az), -sin t sin(a - az), cos t), a = table angle
  tilt_azimuth_rad: 0.0        # the table angle az at which axis 1 (tangential) points up by tilt_rad
  lever_arms_m:                # per sensor axis, where its proof mass sits relative to the nominal
    x: [0.0, 0.0, 0.0]         # point, as [x, y, z] in the SENSOR frame (the size effect); axis i
    y: [0.0, 0.0, 0.0]         # measures the specific force at the nominal point + T^T l_i
    z: [0.0, 0.0, 0.0]         # (table coordinates, T the true orientation)
  block_angle_error_rad: [0.0, 0.0, 0.0]   # the block turned about its own x, then y, then z axis:
                               # T_true = R3(dz) R2(dy) R1(dx) T(phi, psi, theta), on every mounting
  mount:                       # the first leg; remount with MOUNT on the control pty
    phi_rad: 0.7853981633974483  # 45 deg
    psi_rad: 0.7853981633974483  # 45 deg
    theta_rad: 0.0

site:                          # where the rig stands
  gravity_mps2: 9.80665        # the true local g of the simulated physics (standard gravity)

# Several sensors (at most 4): a list of blocks, each entry's geometry and imu keys laid over the
# sections above (absent keys keep them); the tilt and the IMU rate are the table's, set above only.
# Without a list, `--sensors N` places N copies of the one sensor evenly round the table at its
# radius (azimuth + 2 pi k / N). For example:
# sensors:
#   - id: sensor_1                 # a ROS name: the sensor's namespace and its result's folder
#   - id: sensor_2
#     geometry: {azimuth_rad: 3.14159, radius_m: 0.40, lever_arms_m: {x: [0.001, 0.0, 0.0]}}
#     imu: {time_offset_s: 0.002}  # each IMU keeps its own time
