description: >
  The default errors with zero noise: every reading is exactly M a - beta,
  quantised to 14 bits. For round-trip tests and for checking an estimator's
  bias without noise.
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
  bias_x: 0.196
  bias_y: -0.118
  bias_z: 0.294
noise:
  density_mps2_per_sqrt_hz: 0.0
  bandwidth_hz: 330.0
