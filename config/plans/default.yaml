# The default calibration: two mountings, both table directions, ramps, a static hold per leg.
# Duration: 2 legs x 66 s + one 5 s remount = 137 s. Check it with:
#   .venv/bin/python -m calib_rig.plan_tool config/plans/default.yaml
name: default
description: >-
  Two mountings of the 45-degree block. Leg 1 (upright) is the thesis's
  tri-axis mounting: phi 45 deg and psi -35.26 deg put the centripetal
  direction on the sensor's (1,1,1) diagonal, so every axis sees the same
  share of omega^2 r. One mounting alone leaves three combinations of the
  twelve parameters unobservable (rank 9), whatever the speeds. Leg 2 turns
  the block upside down about the horizontal line midway between the
  tangential and the radial direction: gravity reverses on all three sensor
  axes and the centripetal input moves to the (1,-1,0) direction. Together the
  two legs determine all twelve parameters even without tangential input
  (rank 12, condition number about 26); the ramps (alpha r = 0.45 m/s^2) add
  to it and exercise both table directions. Top speed 14 rad/s (88 m/s^2,
  about half the +-18 g range) stays below the safe limit (18.8 rad/s at
  0.45 m with a 0.9 range margin).
radius_m: 0.45
remount_s: 5.0
legs:
  - name: upright
    mounting: {phi_deg: 45.0, psi_deg: -35.264389682754654, theta_deg: 0.0}
    profile:
      - {hold_s: 3.0, omega_rad_s: 0.0}      # static: noise and gravity-only data
      - {ramp_to_rad_s: 14.0, alpha_rad_s2: 1.0}
      - {hold_s: 2.0, omega_rad_s: 14.0}
      - {ramp_to_rad_s: -14.0, alpha_rad_s2: 1.0}   # through zero into the clockwise direction
      - {hold_s: 2.0, omega_rad_s: -14.0}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.0}
      - {hold_s: 3.0, omega_rad_s: 0.0}
  - name: inverted
    mounting: {phi_deg: 135.0, psi_deg: 0.0, theta_deg: 144.73561031724535}
    profile:
      - {hold_s: 3.0, omega_rad_s: 0.0}
      - {ramp_to_rad_s: 14.0, alpha_rad_s2: 1.0}
      - {hold_s: 2.0, omega_rad_s: 14.0}
      - {ramp_to_rad_s: -14.0, alpha_rad_s2: 1.0}
      - {hold_s: 2.0, omega_rad_s: -14.0}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.0}
      - {hold_s: 3.0, omega_rad_s: 0.0}
