description: >
  A typical ADIS16400, every error inside the datasheet (bias within ±0.05 g,
  scale 1 ± 0.01, axis-to-axis misalignment within ±0.0034 rad). The simulator
  default. SI units: rad, 1, m/s^2; z_i = scale_i a_i + misalign_ij a_j +
  misalign_ik a_k - bias_i + noise_i.
parameters:
  misalign_xy: 0.0012
  misalign_xz: -0.0020
  misalign_yx: 0.0008
  misalign_yz: 0.0015
  misalign_zx: -0.0010
  misalign_zy: 0.0025
  scale_x: 1.004
  scale_y: 0.997
  scale_z: 1.006
  bias_x: 0.196    # 0.020 g
  bias_y: -0.118   # -0.012 g
  bias_z: 0.294    # 0.030 g
noise:
  density_mps2_per_sqrt_hz: 0.0049  # 0.5 mg/sqrt(Hz), ADIS16400 datasheet
  bandwidth_hz: 330.0               # Appendix C: sigma = density * sqrt(1.6 * BW) = 0.11 m/s^2
