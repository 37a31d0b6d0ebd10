# Single-axis test of §2.1.1 for the y axis: y points at the spin axis, x tangential, z up (Fig. 2.3).
# Fit with calib_rig.core.single_axis (eq. 2.6-2.10 least squares on the holds).
name: single_axis_y
description: >-
  Thesis single-axis mode for the y axis (eq. 2.6-2.10): the mounting puts
  the sensor's y axis along the inward radial direction (x tangential, z up (Fig. 2.3)), so a
  least-squares line through the holds gives scale_y and the thesis's bias
  (the intercept; it contains misalignment times gravity), and the slopes of
  the other two axes against a_y give their misalignments with respect to y.
  The other parameters are not determined by this plan; the three
  single-axis plans together give all twelve (nine positions in the thesis's
  words, three here). Holds at five speed levels in both directions.
radius_m: 0.45
remount_s: 5.0
single_axis: y                  # the radial axis: calib_rig.core.single_axis fits the lines too
legs:
  - name: y_radial
    mounting: {phi_deg: 0.0, psi_deg: 0.0, theta_deg: 0.0}
    profile:
      - {hold_s: 4.0, omega_rad_s: 0.0}
      - {ramp_to_rad_s: 8.0, alpha_rad_s2: 1.0}
      - {hold_s: 4.0, omega_rad_s: 8.0}
      - {ramp_to_rad_s: 12.0, alpha_rad_s2: 1.0}
      - {hold_s: 4.0, omega_rad_s: 12.0}
      - {ramp_to_rad_s: 16.0, alpha_rad_s2: 1.0}
      - {hold_s: 4.0, omega_rad_s: 16.0}
      - {ramp_to_rad_s: -16.0, alpha_rad_s2: 1.0}
      - {hold_s: 4.0, omega_rad_s: -16.0}
      - {ramp_to_rad_s: -10.0, alpha_rad_s2: 1.0}
      - {hold_s: 4.0, omega_rad_s: -10.0}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.0}
      - {hold_s: 4.0, omega_rad_s: 0.0}
