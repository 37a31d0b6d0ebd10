# Replay fixture plan (test/data/make_fixtures.py): ONE mounting, so rank 9 of 12.
name: fixture_single_mounting
description: >-
  The upright leg of fixture_two_legs alone. One mounting cannot determine
  all twelve parameters (rank 9): the calibration must say which it cannot.
radius_m: 0.45
remount_s: 2.0
legs:
  - name: upright
    mounting: {phi_deg: 45.0, psi_deg: -35.264389682754654, theta_deg: 0.0}
    profile:
      - {hold_s: 1.5, omega_rad_s: 0.0}
      - {ramp_to_rad_s: 5.0, alpha_rad_s2: 1.0}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.0}
      - {hold_s: 1.0, omega_rad_s: 0.0}
