# Calibration result of the accelerometer calibration cell (calib_rig).
# Sign convention: z_i = scale_i * a_i + misalign_ij * a_j + misalign_ik * a_k - bias_i + noise_i; a = reference specific force in the sensor frame (m/s^2), z = sensor output (m/s^2)
# Correction of a raw reading z (m/s^2): a = M^-1 (z + beta)
# value/sigma are null where the run does not determine the parameter.
format: calib_rig.calibration/1
sign_convention: z_i = scale_i * a_i + misalign_ij * a_j + misalign_ik * a_k - bias_i + noise_i; a = reference specific force
  in the sensor frame (m/s^2), z = sensor output (m/s^2)
units: {misalign: rad, scale: '1', bias: m/s^2}
created: '2026-12-15T11:02:58+00:00'
sensor: ADIS16400
plan: fixture_two_legs
run: {complete: true}
parameters:
  misalign_xy: {value: 0.0013366562870759705, sigma: 0.0003228808354329506, observable: true}
  misalign_xz: {value: -0.0020526769278143373, sigma: 0.00022964699621841713, observable: true}
  misalign_yx: {value: 0.0010402216348787711, sigma: 0.00024830371985124275, observable: true}
  misalign_yz: {value: 0.0015447867752227007, sigma: 0.00023240216894879946, observable: true}
  misalign_zx: {value: -0.0011096643187289085, sigma: 0.0002355727973012141, observable: true}
  misalign_zy: {value: 0.002712935936620075, sigma: 0.00031000137783736504, observable: true}
  scale_x: {value: 1.0034769381553184, sigma: 0.0002453600328900517, observable: true}
  scale_y: {value: 0.9967555954629947, sigma: 0.00032675456305454543, observable: true}
  scale_z: {value: 1.005984000027859, sigma: 0.00022048653733224282, observable: true}
  bias_x: {value: 0.19210358692287724, sigma: 0.0031778318640714154, observable: true}
  bias_y: {value: -0.11533698325402694, sigma: 0.0032159575701814097, observable: true}
  bias_z: {value: 0.2941513667376637, sigma: 0.0030510706540182553, observable: true}
verdict:
  overall: pass
  reasons: []
  confidence_sigma: 2.0
  rule: 'd = value - nominal, interval d +- 2 sigma: pass if inside [-limit, limit], fail if entirely outside, inconclusive
    if it straddles a limit, not_observable if the data do not determine it; overall pass only if all 12 are observable and
    pass, and the run is complete (an incomplete run is inconclusive overall whatever its parameters)'
  parameters:
    misalign_xy: {verdict: pass, nominal: 0.0, limit: 0.0034}
    misalign_xz: {verdict: pass, nominal: 0.0, limit: 0.0034}
    misalign_yx: {verdict: pass, nominal: 0.0, limit: 0.0034}
    misalign_yz: {verdict: pass, nominal: 0.0, limit: 0.0034}
    misalign_zx: {verdict: pass, nominal: 0.0, limit: 0.0034}
    misalign_zy: {verdict: pass, nominal: 0.0, limit: 0.0034}
    scale_x: {verdict: pass, nominal: 1.0, limit: 0.01}
    scale_y: {verdict: pass, nominal: 1.0, limit: 0.01}
    scale_z: {verdict: pass, nominal: 1.0, limit: 0.01}
    bias_x: {verdict: pass, nominal: 0.0, limit: 0.4903325}
    bias_y: {verdict: pass, nominal: 0.0, limit: 0.4903325}
    bias_z: {verdict: pass, nominal: 0.0, limit: 0.4903325}
correction:
  equation: a = M^-1 (z + beta)
  M:
  - [1.0034769381553184, 0.0013366562870759705, -0.0020526769278143373]
  - [0.0010402216348787711, 0.9967555954629947, 0.0015447867752227007]
  - [-0.0011096643187289085, 0.002712935936620075, 1.005984000027859]
  M_inverse:
  - [0.9965387509554449, -0.0013419055569636005, 0.002035464838069441]
  - [-0.0010417033154939755, 1.0032605608429623, -0.0015427302291200265]
  - [0.0011020548721402414, -0.0027070715776242307, 0.9940580009058676]
  beta_mps2: [0.19210358692287724, -0.11533698325402694, 0.2941513667376637]
observability:
  rank: 12
  n_parameters: 12
  rank_rtol: 1.0e-09
  condition_number: 6.136816409282628
  condition_number_observable: 6.136816409282628
  all_observable: true
  undetermined_parameters: []
  unobservable_directions: []
  advice: []
estimator:
  n_samples_used: 2252
  n_saturated: 0
  noise_sigma_mps2: [0.10724224488356397, 0.10852888938326206, 0.1029643843935249]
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
  n_pairs: 2252
  n_rest_pairs: 153
  legs: [0, 1]
  rejected:
    expired_measured: 469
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
    misalign_xy: {error: 0.0001366562870759706, error_over_sigma: 0.423240626507697}
    misalign_xz: {error: -5.2676927814337277e-05, error_over_sigma: -0.22938217647853004}
    misalign_yx: {error: 0.00024022163487877107, error_over_sigma: 0.9674508099302193}
    misalign_yz: {error: 4.4786775222700704e-05, error_over_sigma: 0.19271238054825418}
    misalign_zx: {error: -0.00010966431872890849, error_over_sigma: -0.46552199568563385}
    misalign_zy: {error: 0.00021293593662007494, error_over_sigma: 0.6868870651658419}
    scale_x: {error: -0.0005230618446816493, error_over_sigma: -2.131813557899377}
    scale_y: {error: -0.00024440453700524944, error_over_sigma: -0.7479758957932311}
    scale_z: {error: -1.59999721409676e-05, error_over_sigma: -0.0725666625026536}
    bias_x: {error: -0.003896413077122768, error_over_sigma: -1.2261231065040399}
    bias_y: {error: 0.0026630167459730514, error_over_sigma: 0.8280633956942512}
    bias_z: {error: 0.00015136673766369402, error_over_sigma: 0.04961102341708943}
