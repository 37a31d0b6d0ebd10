# The rig plan: the default's two tri-axis legs and three flat ones, so that the data determine the
# rig's own geometry (the radius error and each axis's lever arm) and, with two legs of the sensor
# turned 180 deg in the block, the block's angle errors about its x and y axes (core.rig_model,
# docs/rig_estimate.md). Duration: 5 legs x 66 s + 4 remounts of 5 s = 350 s. Check it with:
#   .venv/bin/python -m calib_rig.plan_tool config/plans/rig.yaml --site SITE
name: rig
description: >-
  Five mountings. Legs 1 and 2 are the default plan's (gravity reversed on all three
  axes, centripetal on the (1,1,1) and (1,-1,0) directions). Legs 3 to 5 lay the sensor
  flat, z up or down, with the centripetal input along x or y in turn: gravity then
  visits the sensor's z axis alone and the radius and the per-axis lever arms separate
  from the scale factors. Legs 4 and 5 have the sensor turned 180 deg in the block, which
  separates the block's rotation about its x and y axes from the misalignment (the
  rotation about the normal stays a type-B term). Chosen by a greedy search over the
  24 right-angle orientations for the smallest largest combined uncertainty with a
  surveyed site (u(g) = 0.0005 m/s^2).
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
  - name: flat, z up, x outward        # sensor x along the outward radius, y tangential, z up
    mounting: {phi_deg: -90.0, psi_deg: 0.0, theta_deg: 0.0}
    profile:
      - {hold_s: 3.0, omega_rad_s: 0.0}      # static: noise and gravity-only data
      - {ramp_to_rad_s: 14.0, alpha_rad_s2: 1.0}
      - {hold_s: 2.0, omega_rad_s: 14.0}
      - {ramp_to_rad_s: -14.0, alpha_rad_s2: 1.0}   # through zero into the clockwise direction
      - {hold_s: 2.0, omega_rad_s: -14.0}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.0}
      - {hold_s: 3.0, omega_rad_s: 0.0}
  - name: flat, z down, y outward, turned        # sensor x tangential, y along the outward radius, z down; the sensor turned 180 deg in the block
    mounting: {phi_deg: 180.0, psi_deg: 0.0, theta_deg: 180.0}
    sensor_turned_180: true
    profile:
      - {hold_s: 3.0, omega_rad_s: 0.0}      # static: noise and gravity-only data
      - {ramp_to_rad_s: 14.0, alpha_rad_s2: 1.0}
      - {hold_s: 2.0, omega_rad_s: 14.0}
      - {ramp_to_rad_s: -14.0, alpha_rad_s2: 1.0}   # through zero into the clockwise direction
      - {hold_s: 2.0, omega_rad_s: -14.0}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.0}
      - {hold_s: 3.0, omega_rad_s: 0.0}
  - name: flat, z down, x inward, turned        # sensor x along the inward radius, y tangential, z down; the sensor turned 180 deg in the block
    mounting: {phi_deg: 90.0, psi_deg: 0.0, theta_deg: 180.0}
    sensor_turned_180: true
    profile:
      - {hold_s: 3.0, omega_rad_s: 0.0}      # static: noise and gravity-only data
      - {ramp_to_rad_s: 14.0, alpha_rad_s2: 1.0}
      - {hold_s: 2.0, omega_rad_s: 14.0}
      - {ramp_to_rad_s: -14.0, alpha_rad_s2: 1.0}   # through zero into the clockwise direction
      - {hold_s: 2.0, omega_rad_s: -14.0}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.0}
      - {hold_s: 3.0, omega_rad_s: 0.0}
