# A short plan for graph tests: 2 legs x 17 s + one 5 s remount = 39 s, still rank 12.
name: short
description: >-
  The default plan's two mountings (upright, and the block inverted about the
  horizontal 45-degree line) at a lower top speed (7 rad/s, 22 m/s^2) and
  without holds at speed, one table direction per leg. Rank 12 from the two
  gravity directions alone; the sigmas are a few times larger than the
  default plan's. For tests of the node graph, not for a calibration.
radius_m: 0.45
remount_s: 5.0
legs:
  - name: upright
    mounting: {phi_deg: 45.0, psi_deg: -35.264389682754654, theta_deg: 0.0}
    profile:
      - {hold_s: 2.0, omega_rad_s: 0.0}
      - {ramp_to_rad_s: 7.0, alpha_rad_s2: 1.0}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.0}
      - {hold_s: 1.0, omega_rad_s: 0.0}
  - name: inverted
    mounting: {phi_deg: 135.0, psi_deg: 0.0, theta_deg: 144.73561031724535}
    profile:
      - {hold_s: 2.0, omega_rad_s: 0.0}
      - {ramp_to_rad_s: -7.0, alpha_rad_s2: 1.0}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.0}
      - {hold_s: 1.0, omega_rad_s: 0.0}
