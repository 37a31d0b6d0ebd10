# Replay fixture plan (test/data/make_fixtures.py): the short plan's two mountings, shorter.
name: fixture_two_legs
description: >-
  Two mountings (upright, then inverted about the horizontal 45-degree line),
  each a 1.5 s static hold, a ramp to 10 rad/s and back at 1 rad/s^2 and a
  1 s hold: rank 12 from the two gravity directions, 22.5 s a leg, 2 s to
  remount. Its predicted 1-sigma at 50 Hz (plan_tool --rate-hz 50) is below a
  tenth of every tolerance but the misalignments (a third): a PASS at 2 MB.
radius_m: 0.45
remount_s: 2.0
legs:
  - name: upright
    mounting: {phi_deg: 45.0, psi_deg: -35.264389682754654, theta_deg: 0.0}
    profile:
      - {hold_s: 1.5, omega_rad_s: 0.0}
      - {ramp_to_rad_s: 10.0, alpha_rad_s2: 1.0}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.0}
      - {hold_s: 1.0, omega_rad_s: 0.0}
  - name: inverted
    mounting: {phi_deg: 135.0, psi_deg: 0.0, theta_deg: 144.73561031724535}
    profile:
      - {hold_s: 1.5, omega_rad_s: 0.0}
      - {ramp_to_rad_s: -10.0, alpha_rad_s2: 1.0}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.0}
      - {hold_s: 1.0, omega_rad_s: 0.0}
