# Calibration result of the accelerometer calibration cell (calib_rig).
# Sign convention: z_i = scale_i * a_i + misalign_ij * a_j + misalign_ik * a_k - bias_i + noise_i; a = reference specific force in the sensor frame (m/s^2), z = sensor output (m/s^2)
# Correction of a raw reading z (m/s^2): a = M^-1 (z + beta)
# value/sigma are null where the run does not determine the parameter.
format: calib_rig.calibration/1
sign_convention: z_i = scale_i * a_i + misalign_ij * a_j + misalign_ik * a_k - bias_i + noise_i; a = reference specific force
  in the sensor frame (m/s^2), z = sensor output (m/s^2)
units: {misalign: rad, scale: '1', bias: m/s^2}
created: '2026-12-15T11:05:54+00:00'
sensor: ADIS16400
plan: fixture_single_mounting
run: {complete: true}
parameters:
  misalign_xy: {value: null, sigma: null, observable: false}
  misalign_xz: {value: null, sigma: null, observable: false}
  misalign_yx: {value: null, sigma: null, observable: false}
  misalign_yz: {value: null, sigma: null, observable: false}
  misalign_zx: {value: null, sigma: null, observable: false}
  misalign_zy: {value: null, sigma: null, observable: false}
  scale_x: {value: null, sigma: null, observable: false}
  scale_y: {value: null, sigma: null, observable: false}
  scale_z: {value: null, sigma: null, observable: false}
  bias_x: {value: null, sigma: null, observable: false}
  bias_y: {value: null, sigma: null, observable: false}
  bias_z: {value: null, sigma: null, observable: false}
verdict:
  overall: not_observable
  reasons: []
  confidence_sigma: 2.0
  rule: 'd = value - nominal, interval d +- 2 sigma: pass if inside [-limit, limit], fail if entirely outside, inconclusive
    if it straddles a limit, not_observable if the data do not determine it; overall pass only if all 12 are observable and
    pass, and the run is complete (an incomplete run is inconclusive overall whatever its parameters)'
  parameters:
    misalign_xy: {verdict: not_observable, nominal: 0.0, limit: 0.0034}
    misalign_xz: {verdict: not_observable, nominal: 0.0, limit: 0.0034}
    misalign_yx: {verdict: not_observable, nominal: 0.0, limit: 0.0034}
    misalign_yz: {verdict: not_observable, nominal: 0.0, limit: 0.0034}
    misalign_zx: {verdict: not_observable, nominal: 0.0, limit: 0.0034}
    misalign_zy: {verdict: not_observable, nominal: 0.0, limit: 0.0034}
    scale_x: {verdict: not_observable, nominal: 1.0, limit: 0.01}
    scale_y: {verdict: not_observable, nominal: 1.0, limit: 0.01}
    scale_z: {verdict: not_observable, nominal: 1.0, limit: 0.01}
    bias_x: {verdict: not_observable, nominal: 0.0, limit: 0.4903325}
    bias_y: {verdict: not_observable, nominal: 0.0, limit: 0.4903325}
    bias_z: {verdict: not_observable, nominal: 0.0, limit: 0.4903325}
correction: null
correction_note: 'no correction: not all 12 parameters are observable from this run (see observability.advice)'
observability:
  rank: 9
  n_parameters: 12
  rank_rtol: 1.0e-09
  condition_number: null
  condition_number_observable: 196.80809078706756
  all_observable: false
  undetermined_parameters: [misalign_xy, misalign_xz, misalign_yx, misalign_yz, misalign_zx, misalign_zy, scale_x, scale_y,
    scale_z, bias_x, bias_y, bias_z]
  unobservable_directions:
  - t·(1 rad misalign_yx - 1 scale_y)
  - t·(1 rad misalign_zx - 1 rad misalign_zy)
  - t·(-1 rad misalign_xy + 1 scale_x)
  - t·(-0.0833 rad misalign_xy + 0.0833 rad misalign_xz + 1 m/s^2 bias_x)
  - t·(0.0833 rad misalign_yz - 0.0833 scale_y + 1 m/s^2 bias_y)
  - t·(-0.0833 rad misalign_zy + 0.0833 scale_z + 1 m/s^2 bias_z)
  advice:
  - 12 of 12 parameters are not determined by this data (rank 9, 6 unobservable direction(s)); they are not reported.
  - 'add a leg with block inverted and sensor turned 90° (psi + 180°, phi + 90°): phi_deg 135, psi_deg 144.7, theta_deg 0
    -> rank 12, condition number 7.25'
  - 'add a leg with block inverted about the 45° horizontal (tangential ↔ radial, gravity reversed): phi_deg 135, psi_deg
    0, theta_deg 144.7 -> rank 12, condition number 16.7'
  - 'add a leg with block inverted (psi + 180°): phi_deg 45, psi_deg 144.7, theta_deg 0 -> rank 12, condition number 139'
  - 'theta + 90° alone would not do: rank 12, worst σ ratio 0.091'
  - 'sensor turned 90° on the block (phi + 90°) alone would not do: rank 12, worst σ ratio 0.14'
estimator:
  n_samples_used: 625
  n_saturated: 0
  noise_sigma_mps2: [0.117606671799542, 0.11614033282667477, 0.11331176082963605]
  prior_sigma:
    misalign_xy: 0.1
    misalign_xz: 0.1
    misalign_yx: 0.1
    misalign_yz: 0.1
    misalign_zx: 0.1
    misalign_zy: 0.1
    scale_x: 0.1
    scale_y: 0.1
    scale_z: 0.1
    bias_x: 1.0
    bias_y: 1.0
    bias_z: 1.0
  noise_model: static
  n_pairs: 625
  n_rest_pairs: 76
  legs: [0]
  rejected:
    expired_measured: 380
    expired_reference: 0
    out_of_order: 0
    duplicate: 0
    saturated: 0
simulation:
  truth:
    misalign_xy: 0.0012
    misalign_xz: -0.002
    misalign_yx: 0.0008
    misalign_yz: 0.0015
    misalign_zx: -0.001
    misalign_zy: 0.0025
    scale_x: 1.004
    scale_y: 0.997
    scale_z: 1.006
    bias_x: 0.196
    bias_y: -0.118
    bias_z: 0.294
  error:
    misalign_xy: {error: null, error_over_sigma: null}
    misalign_xz: {error: null, error_over_sigma: null}
    misalign_yx: {error: null, error_over_sigma: null}
    misalign_yz: {error: null, error_over_sigma: null}
    misalign_zx: {error: null, error_over_sigma: null}
    misalign_zy: {error: null, error_over_sigma: null}
    scale_x: {error: null, error_over_sigma: null}
    scale_y: {error: null, error_over_sigma: null}
    scale_z: {error: null, error_over_sigma: null}
    bias_x: {error: null, error_over_sigma: null}
    bias_y: {error: null, error_over_sigma: null}
    bias_z: {error: null, error_over_sigma: null}
