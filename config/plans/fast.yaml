# The shortest plan of the default plan's shape family that reaches, at the cell's 200 Hz IMU rate,
# a 1-sigma of a tenth of every ADIS16400 tolerance, with ~20 % margin for the noise estimate.
# Duration: 2 legs x 14.83 s of data + one 5 s remount = 34.7 s. Check it with:
#   .venv/bin/python -m calib_rig.plan_tool config/plans/fast.yaml --max-alpha-rad-s2 1.2
# bench/estimator_accuracy.py verifies it in the simulated pipeline (bench/RESULTS.md).
name: fast
description: >-
  The default plan's two mountings (the 45-degree block upright, then inverted
  about the horizontal 45-degree line, which reverses gravity in the sensor
  frame), each leg: 1 s static hold (noise and gravity), a ramp at 1.2 rad/s^2
  (the motor command node's limit, below the table's torque-limited 1.43) to
  8 rad/s (29 m/s^2 centripetal; the first leg counter-clockwise, the second
  clockwise) and straight back to rest, then 0.5 s at rest. Holds at speed
  add nothing here: the information that limits the result (the misalignments
  seen through the centripetal input) grows with the ramps' omega^4 r^2, and
  the ramps are what costs time. Predicted worst 1-sigma / target 0.82 at
  200 Hz (misalign_xy and misalign_zy); 0.41 at 819.2 Hz.
radius_m: 0.45
remount_s: 5.0
legs:
  - name: upright
    mounting: {phi_deg: 45.0, psi_deg: -35.264389682754654, theta_deg: 0.0}
    profile:
      - {hold_s: 1.0, omega_rad_s: 0.0}
      - {ramp_to_rad_s: 8.0, alpha_rad_s2: 1.2}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.2}
      - {hold_s: 0.5, omega_rad_s: 0.0}
  - name: inverted
    mounting: {phi_deg: 135.0, psi_deg: 0.0, theta_deg: 144.73561031724535}
    profile:
      - {hold_s: 1.0, omega_rad_s: 0.0}
      - {ramp_to_rad_s: -8.0, alpha_rad_s2: 1.2}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.2}
      - {hold_s: 0.5, omega_rad_s: 0.0}
