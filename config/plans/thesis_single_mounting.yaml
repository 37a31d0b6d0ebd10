# The thesis's tri-axis test (chapter 2.1.2, chapter 4): ONE mounting. Kept as the
# example of what not to rely on: it is rank 9 of 12 and the calibration it
# produces reports 3 unobservable directions and no values for the parameters
# they involve.
name: thesis_single_mounting
description: >-
  NOT A CALIBRATION: the thesis's single 45-degree mounting (phi 45 deg, psi
  -35.26 deg so that the centripetal direction is the sensor's (1,1,1)
  diagonal and the three axes share the input). With the sensor fixed, its
  input is a_n(t) u + a_t(t) v + g w for three fixed vectors, so per axis the
  four regressors (a_i, a_j, a_k, -1) span only three functions of time: the
  information matrix has rank 9 of 12 even with ramps in both directions, and
  for each axis one combination of its two misalignments, scale factor and
  bias is not determined by the data (observability.py names them). The
  thesis's speeds (304 RPM = 31.8 rad/s for +-18 g, 844 RPM for +-50 g)
  contradict a = omega^2 r at r = 0.45 m (46 g and 358 g); the speeds here
  are capped at 18.5 rad/s, below the physical limit of 18.8 rad/s.
radius_m: 0.45
remount_s: 5.0
legs:
  - name: single_45_degree_block
    mounting: {phi_deg: 45.0, psi_deg: -35.264389682754654, theta_deg: 0.0}
    profile:
      - {hold_s: 3.0, omega_rad_s: 0.0}
      - {ramp_to_rad_s: 18.5, alpha_rad_s2: 1.0}
      - {hold_s: 2.0, omega_rad_s: 18.5}
      - {ramp_to_rad_s: -18.5, alpha_rad_s2: 1.0}
      - {hold_s: 2.0, omega_rad_s: -18.5}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.0}
      - {hold_s: 3.0, omega_rad_s: 0.0}
