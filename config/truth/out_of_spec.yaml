description: >
  A failing part: bias_x (0.08 g), scale_y (1.02) and misalign_zx (0.006 rad)
  are outside the ADIS16400 limits (±0.05 g, 1 ± 0.01, ±0.0034 rad); the
  others are inside. A calibration must report it as out of specification.
parameters:
  misalign_xy: 0.0010
  misalign_xz: 0.0005
  misalign_yx: -0.0015
  misalign_yz: 0.0020
  misalign_zx: 0.0060   # out of spec
  misalign_zy: -0.0008
  scale_x: 1.003
  scale_y: 1.020        # out of spec
  scale_z: 0.998
  bias_x: 0.785         # 0.080 g, out of spec
  bias_y: -0.098        # -0.010 g
  bias_z: 0.196         #  0.020 g
noise:
  density_mps2_per_sqrt_hz: 0.0049
  bandwidth_hz: 330.0
