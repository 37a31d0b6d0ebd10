# Single-axis test of §2.1.1 for the z axis: z points at the spin axis, y tangential, x up (Fig. 2.4).
# Fit with calib_rig.core.single_axis (eq. 2.6-2.10 least squares on the holds).
name: single_axis_z
description: >-
  Thesis single-axis mode for the z axis (eq. 2.6-2.10): the mounting puts
  the sensor's z axis along the inward radial direction (y tangential, x up (Fig. 2.4)), so a
  least-squares line through the holds gives scale_z and the thesis's bias
  (the intercept; it contains misalignment times gravity), and the slopes of
  the other two axes against a_z give their misalignments with respect to z.
  The other parameters are not determined by this plan; the three
  single-axis plans together give all twelve (nine positions in the thesis's
  words, three here). Holds at five speed levels in both directions.
radius_m: 0.45
remount_s: 5.0
single_axis: z                  # the radial axis: calib_rig.core.single_axis fits the lines too
legs:
  - name: z_radial
    mounting: {phi_deg: 0.0, psi_deg: -90.0, theta_deg: -90.0}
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
