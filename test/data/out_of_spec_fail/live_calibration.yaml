# Calibration result of the accelerometer calibration cell (calib_rig).
# Sign convention: z_i = scale_i * a_i + misalign_ij * a_j + misalign_ik * a_k - bias_i + noise_i; a = reference specific force in the sensor frame (m/s^2), z = sensor output (m/s^2)
# Correction of a raw reading z (m/s^2): a = M^-1 (z + beta)
# value/sigma are null where the run does not determine the parameter.
format: calib_rig.calibration/1
sign_convention: z_i = scale_i * a_i + misalign_ij * a_j + misalign_ik * a_k - bias_i + noise_i; a = reference specific force
  in the sensor frame (m/s^2), z = sensor output (m/s^2)
units: {misalign: rad, scale: '1', bias: m/s^2}
created: '2026-12-15T11:06:41+00:00'
sensor: ADIS16400
plan: fixture_two_legs_short
run: {complete: true}
parameters:
  misalign_xy: {value: 0.0011258529406694895, sigma: 0.001356465353529387, observable: true}
  misalign_xz: {value: 0.0005718355071657083, sigma: 0.0006883268813318568, observable: true}
  misalign_yx: {value: -0.0014238262836789614, sigma: 0.0012682875910206824, observable: true}
  misalign_yz: {value: 0.001980541932521253, sigma: 0.0007073376626899292, observable: true}
  misalign_zx: {value: 0.004941233786943544, sigma: 0.0012911574339572872, observable: true}
  misalign_zy: {value: -0.002843885355574028, sigma: 0.0014190634942623645, observable: true}
  scale_x: {value: 1.0028404088899436, sigma: 0.0012342013785802233, observable: true}
  scale_y: {value: 1.017317633735466, sigma: 0.001393928159887218, observable: true}
  scale_z: {value: 0.9974499975895478, sigma: 0.0007200928034324812, observable: true}
  bias_x: {value: 0.7861279709936023, sigma: 0.004244192173502935, observable: true}
  bias_y: {value: -0.09906664148095602, sigma: 0.004361419375628812, observable: true}
  bias_z: {value: 0.19752217089198076, sigma: 0.004440072431833433, observable: true}
verdict:
  overall: fail
  reasons: []
  confidence_sigma: 2.0
  rule: 'd = value - nominal, interval d +- 2 sigma: pass if inside [-limit, limit], fail if entirely outside, inconclusive
    if it straddles a limit, not_observable if the data do not determine it; overall pass only if all 12 are observable and
    pass, and the run is complete (an incomplete run is inconclusive overall whatever its parameters)'
  parameters:
    misalign_xy: {verdict: inconclusive, nominal: 0.0, limit: 0.0034}
    misalign_xz: {verdict: pass, nominal: 0.0, limit: 0.0034}
    misalign_yx: {verdict: inconclusive, nominal: 0.0, limit: 0.0034}
    misalign_yz: {verdict: pass, nominal: 0.0, limit: 0.0034}
    misalign_zx: {verdict: inconclusive, nominal: 0.0, limit: 0.0034}
    misalign_zy: {verdict: inconclusive, nominal: 0.0, limit: 0.0034}
    scale_x: {verdict: pass, nominal: 1.0, limit: 0.01}
    scale_y: {verdict: fail, nominal: 1.0, limit: 0.01}
    scale_z: {verdict: pass, nominal: 1.0, limit: 0.01}
    bias_x: {verdict: fail, nominal: 0.0, limit: 0.4903325}
    bias_y: {verdict: pass, nominal: 0.0, limit: 0.4903325}
    bias_z: {verdict: pass, nominal: 0.0, limit: 0.4903325}
correction:
  equation: a = M^-1 (z + beta)
  M:
  - [1.0028404088899436, 0.0011258529406694895, 0.0005718355071657083]
  - [-0.0014238262836789614, 1.017317633735466, 0.001980541932521253]
  - [0.004941233786943544, -0.002843885355574028, 0.9974499975895478]
  M_inverse:
  - [0.9971688730650989, -0.0011051465211106678, -0.0005694799544890503]
  - [0.0014052355239940364, 0.9829701479562687, -0.00195259628524658]
  - [-0.004935834588247491, 0.002808075796117736, 1.0025537755177896]
  beta_mps2: [0.7861279709936023, -0.09906664148095602, 0.19752217089198076]
observability:
  rank: 12
  n_parameters: 12
  rank_rtol: 1.0e-09
  condition_number: 17.241782710594492
  condition_number_observable: 17.241782710594492
  all_observable: true
  undetermined_parameters: []
  unobservable_directions: []
  advice: []
estimator:
  n_samples_used: 1251
  n_saturated: 0
  noise_sigma_mps2: [0.11219654524883162, 0.1152958011747194, 0.11737524732936352]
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
  n_pairs: 1251
  n_rest_pairs: 154
  legs: [0, 1]
  rejected:
    expired_measured: 467
    expired_reference: 0
    out_of_order: 0
    duplicate: 0
    saturated: 0
simulation:
  truth:
    misalign_xy: 0.001
    misalign_xz: 0.0005
    misalign_yx: -0.0015
    misalign_yz: 0.002
    misalign_zx: 0.006
    misalign_zy: -0.0008
    scale_x: 1.003
    scale_y: 1.02
    scale_z: 0.998
    bias_x: 0.785
    bias_y: -0.098
    bias_z: 0.196
  error:
    misalign_xy: {error: 0.00012585294066948943, error_over_sigma: 0.09278006278747385}
    misalign_xz: {error: 7.183550716570832e-05, error_over_sigma: 0.10436248984888172}
    misalign_yx: {error: 7.617371632103864e-05, error_over_sigma: 0.060060286689185505}
    misalign_yz: {error: -1.9458067478746958e-05, error_over_sigma: -0.027508880843061592}
    misalign_zx: {error: -0.0010587662130564562, error_over_sigma: -0.8200132572612995}
    misalign_zy: {error: -0.002043885355574028, error_over_sigma: -1.4403057818328622}
    scale_x: {error: -0.00015959111005625637, error_over_sigma: -0.1293071882968108}
    scale_y: {error: -0.0026823662645341084, error_over_sigma: -1.9243217417683398}
    scale_z: {error: -0.0005500024104522216, error_over_sigma: -0.7637937885651874}
    bias_x: {error: 0.0011279709936022897, error_over_sigma: 0.26576812441349024}
    bias_y: {error: -0.0010666414809560182, error_over_sigma: -0.244562925298197}
    bias_z: {error: 0.0015221708919807564, error_over_sigma: 0.34282568929899376}
