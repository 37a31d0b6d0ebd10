# Calibration result of the accelerometer calibration cell (calib_rig).
# Sign convention: z_i = scale_i * a_i + misalign_ij * a_j + misalign_ik * a_k - bias_i + noise_i; a = reference specific force in the sensor frame (m/s^2), z = sensor output (m/s^2)
# Correction of a raw reading z (m/s^2): a = M^-1 (z + beta)
# value/sigma are null where the run does not determine the parameter.
format: calib_rig.calibration/1
sign_convention: z_i = scale_i * a_i + misalign_ij * a_j + misalign_ik * a_k - bias_i + noise_i; a = reference specific force
  in the sensor frame (m/s^2), z = sensor output (m/s^2)
units: {misalign: rad, scale: '1', bias: m/s^2}
created: '2026-12-13T17:59:23+00:00'
sensor: ADIS16400
plan: fixture_two_legs_short
parameters:
  misalign_xy: {value: 0.001464446272715288, sigma: 0.001712284507714052, observable: true}
  misalign_xz: {value: 0.0008531028034405494, sigma: 0.0007575203491544681, observable: true}
  misalign_yx: {value: -0.0021730340336254435, sigma: 0.001570772217905947, observable: true}
  misalign_yz: {value: 0.0024260321871086843, sigma: 0.0007737018784524954, observable: true}
  misalign_zx: {value: 0.00893607280334372, sigma: 0.0015067326781786604, observable: true}
  misalign_zy: {value: -0.0025993222515650434, sigma: 0.001677557748108818, observable: true}
  scale_x: {value: 1.0033681895211366, sigma: 0.0015379236863630676, observable: true}
  scale_y: {value: 1.0214784996679611, sigma: 0.0017488566501197226, observable: true}
  scale_z: {value: 0.9987377914491993, sigma: 0.0007421554275752124, observable: true}
  bias_x: {value: 0.7864867826495866, sigma: 0.005309807969317065, observable: true}
  bias_y: {value: -0.09475003050982236, sigma: 0.00542323704042447, observable: true}
  bias_z: {value: 0.20692879130155664, sigma: 0.0052021034491112365, observable: true}
verdict:
  overall: fail
  confidence_sigma: 2.0
  rule: 'd = value - nominal, interval d +- 2 sigma: pass if inside [-limit, limit], fail if entirely outside, inconclusive
    if it straddles a limit, not_observable if the data do not determine it; overall pass only if all 12 are observable and
    pass'
  parameters:
    misalign_xy: {verdict: inconclusive, nominal: 0.0, limit: 0.0034}
    misalign_xz: {verdict: pass, nominal: 0.0, limit: 0.0034}
    misalign_yx: {verdict: inconclusive, nominal: 0.0, limit: 0.0034}
    misalign_yz: {verdict: inconclusive, nominal: 0.0, limit: 0.0034}
    misalign_zx: {verdict: fail, nominal: 0.0, limit: 0.0034}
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
  - [1.0033681895211366, 0.001464446272715288, 0.0008531028034405494]
  - [-0.0021730340336254435, 1.0214784996679611, 0.0024260321871086843]
  - [0.00893607280334372, -0.0025993222515650434, 0.9987377914491993]
  M_inverse:
  - [0.9966475688520023, -0.0014310047942372236, -0.0008478413239078837]
  - [0.002141375854033672, 0.9789640001753708, -0.002379828828487176]
  - [-0.008911797655834863, 0.002560662562342108, 1.001265195921679]
  beta_mps2: [0.7864867826495866, -0.09475003050982236, 0.20692879130155664]
observability:
  rank: 12
  n_parameters: 12
  rank_rtol: 1.0e-09
  condition_number: 15.374648461469365
  condition_number_observable: 15.374648461469365
  all_observable: true
  undetermined_parameters: []
  unobservable_directions: []
  advice: []
estimator:
  n_samples_used: 885
  n_saturated: 0
  noise_sigma_mps2: [0.11484127870797527, 0.11729493053081382, 0.11251148057856936]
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
  n_pairs: 885
  n_rest_pairs: 124
  legs: [0, 1]
  rejected:
    expired_measured: 875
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
    misalign_xy: {error: 0.00046444627271528794, error_over_sigma: 0.2712436342342061}
    misalign_xz: {error: 0.00035310280344054944, error_over_sigma: 0.4661297928625641}
    misalign_yx: {error: -0.0006730340336254434, error_over_sigma: -0.4284733495749558}
    misalign_yz: {error: 0.00042603218710868425, error_over_sigma: 0.5506412727868829}
    misalign_zx: {error: 0.0029360728033437193, error_over_sigma: 1.9486355117039384}
    misalign_zy: {error: -0.0017993222515650434, error_over_sigma: -1.072584388581255}
    scale_x: {error: 0.0003681895211367081, error_over_sigma: 0.2394068863113844}
    scale_y: {error: 0.0014784996679610973, error_over_sigma: 0.8454092951871628}
    scale_z: {error: 0.0007377914491992765, error_over_sigma: 0.9941198592453956}
    bias_x: {error: 0.001486782649586571, error_over_sigma: 0.2800068586619334}
    bias_y: {error: 0.00324996949017764, error_over_sigma: 0.599267460734718}
    bias_z: {error: 0.010928791301556634, error_over_sigma: 2.100840824959716}
