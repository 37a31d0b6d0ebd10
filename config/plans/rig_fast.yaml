# The rig plan at 0.42 of its speed (5.9 rad/s): the shortest the plan tool finds that still reaches
# spec/10 on all 12 with the extended estimate, a surveyed site and the shipped rig tolerances:
#   .venv/bin/python -m calib_rig.plan_tool config/plans/rig.yaml --site SITE --shortest speed --rig-terms
# (SITE with u(g) = 0.0005 m/s^2: factor 0.418, 187 s at 200 Hz; worst u_c/target 1.00, misalign_xy, held by
# the block's rotation about its normal). Same five mountings as config/plans/rig.yaml.
name: rig_fast
description: >-
  config/plans/rig.yaml (five mountings: the default plan's two tri-axis legs and
  three flat ones, two of them with the sensor turned 180 deg in the block) at
  5.9 rad/s instead of 14: 187 s. The shortest plan that reaches spec/10 on all 12
  parameters with the rig terms estimated and a surveyed site.
radius_m: 0.45
remount_s: 5.0
legs:
  - name: upright
    mounting: {phi_deg: 45.0, psi_deg: -35.264389682754654, theta_deg: 0.0}
    profile:
      - {hold_s: 3.0, omega_rad_s: 0.0}      # static: noise and gravity-only data
      - {ramp_to_rad_s: 5.9, alpha_rad_s2: 1.0}
      - {hold_s: 2.0, omega_rad_s: 5.9}
      - {ramp_to_rad_s: -5.9, alpha_rad_s2: 1.0}   # through zero into the clockwise direction
      - {hold_s: 2.0, omega_rad_s: -5.9}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.0}
      - {hold_s: 3.0, omega_rad_s: 0.0}
  - name: inverted
    mounting: {phi_deg: 135.0, psi_deg: 0.0, theta_deg: 144.73561031724535}
    profile:
      - {hold_s: 3.0, omega_rad_s: 0.0}
      - {ramp_to_rad_s: 5.9, alpha_rad_s2: 1.0}
      - {hold_s: 2.0, omega_rad_s: 5.9}
      - {ramp_to_rad_s: -5.9, alpha_rad_s2: 1.0}
      - {hold_s: 2.0, omega_rad_s: -5.9}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.0}
      - {hold_s: 3.0, omega_rad_s: 0.0}
  - name: flat, z up, x outward        # sensor x along the outward radius, y tangential, z up
    mounting: {phi_deg: -90.0, psi_deg: 0.0, theta_deg: 0.0}
    profile:
      - {hold_s: 3.0, omega_rad_s: 0.0}      # static: noise and gravity-only data
      - {ramp_to_rad_s: 5.9, alpha_rad_s2: 1.0}
      - {hold_s: 2.0, omega_rad_s: 5.9}
      - {ramp_to_rad_s: -5.9, alpha_rad_s2: 1.0}   # through zero into the clockwise direction
      - {hold_s: 2.0, omega_rad_s: -5.9}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.0}
      - {hold_s: 3.0, omega_rad_s: 0.0}
  - name: flat, z down, y outward, turned        # sensor x tangential, y along the outward radius, z down; the sensor turned 180 deg in the block
    mounting: {phi_deg: 180.0, psi_deg: 0.0, theta_deg: 180.0}
    sensor_turned_180: true
    profile:
      - {hold_s: 3.0, omega_rad_s: 0.0}      # static: noise and gravity-only data
      - {ramp_to_rad_s: 5.9, alpha_rad_s2: 1.0}
      - {hold_s: 2.0, omega_rad_s: 5.9}
      - {ramp_to_rad_s: -5.9, alpha_rad_s2: 1.0}   # through zero into the clockwise direction
      - {hold_s: 2.0, omega_rad_s: -5.9}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.0}
      - {hold_s: 3.0, omega_rad_s: 0.0}
  - name: flat, z down, x inward, turned        # sensor x along the inward radius, y tangential, z down; the sensor turned 180 deg in the block
    mounting: {phi_deg: 90.0, psi_deg: 0.0, theta_deg: 180.0}
    sensor_turned_180: true
    profile:
      - {hold_s: 3.0, omega_rad_s: 0.0}      # static: noise and gravity-only data
      - {ramp_to_rad_s: 5.9, alpha_rad_s2: 1.0}
      - {hold_s: 2.0, omega_rad_s: 5.9}
      - {ramp_to_rad_s: -5.9, alpha_rad_s2: 1.0}   # through zero into the clockwise direction
      - {hold_s: 2.0, omega_rad_s: -5.9}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.0}
      - {hold_s: 3.0, omega_rad_s: 0.0}
