# Replay fixture plan (test/data/make_fixtures.py): fixture_two_legs at half its top speed.
name: fixture_two_legs_short
description: >-
  Two mountings (upright, then inverted about the horizontal 45-degree line),
  each a 1.5 s static hold, a ramp to 5 rad/s and back at 1 rad/s^2 and a
  1 s hold: rank 12 from the two gravity directions, 12.5 s a leg, 2 s to
  remount. For the FAIL fixture (config/truth/out_of_spec.yaml): 1.3 MB at 50 Hz.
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
  - name: inverted
    mounting: {phi_deg: 135.0, psi_deg: 0.0, theta_deg: 144.73561031724535}
    profile:
      - {hold_s: 1.5, omega_rad_s: 0.0}
      - {ramp_to_rad_s: -5.0, alpha_rad_s2: 1.0}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.0}
      - {hold_s: 1.0, omega_rad_s: 0.0}
