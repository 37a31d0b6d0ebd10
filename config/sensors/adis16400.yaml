# ADIS16400 accelerometer (thesis Table 3.2, Table 4.2 "Sensor Specs", Appendix C). SI units.
name: ADIS16400
description: >-
  Analog Devices ADIS16400 triaxial inertial sensor, accelerometer part.
  Range +-18 g; tolerances as the thesis's Table 4.2 lists them: bias
  +-0.05 g, scale factor 1 +- 0.01 (sensitivity +-1 %), axis-to-axis
  misalignment +-0.0034 rad. Noise density 0.5 mg/sqrt(Hz) and bandwidth
  330 Hz give sigma = density * sqrt(1.6 * BW) = 0.113 m/s^2 per sample
  (Appendix C).
range_mps2: 176.5197            # 18 g
resolution_mps2: 0.032656       # 3.33 mg/LSB (14-bit output)
noise:
  density_mps2_per_sqrt_hz: 0.004903325   # 0.5 mg/sqrt(Hz)
  bandwidth_hz: 330.0
  gyro_density_rad_s_per_sqrt_hz: 0.00087266   # 0.05 deg/s/sqrt(Hz), for the published gyro covariance
tolerances:                     # allowed |value - nominal|
  misalign_rad: 0.0034
  scale: 0.01
  bias_mps2: 0.4903325          # 0.05 g
