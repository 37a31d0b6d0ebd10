description: >
  Every error close to (inside) the ADIS16400 limits: bias ±0.045 g, scale
  1 ± 0.009, misalignment ±0.0032 rad, signs mixed. Tests that a calibration
  resolves a sensor that only just passes.
parameters:
  misalign_xy: 0.0032
  misalign_xz: -0.0031
  misalign_yx: -0.0030
  misalign_yz: 0.0033
  misalign_zx: 0.0031
  misalign_zy: -0.0032
  scale_x: 0.991
  scale_y: 1.009
  scale_z: 0.992
  bias_x: -0.441   # -0.045 g
  bias_y: 0.441    #  0.045 g
  bias_z: -0.431   # -0.044 g
noise:
  density_mps2_per_sqrt_hz: 0.0049
  bandwidth_hz: 330.0
