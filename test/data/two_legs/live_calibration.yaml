# Calibration result of the accelerometer calibration cell (calib_rig).
# Sign convention: z_i = scale_i * a_i + misalign_ij * a_j + misalign_ik * a_k - bias_i + noise_i; a = reference specific force in the sensor frame (m/s^2), z = sensor output (m/s^2)
# Correction of a raw reading z (m/s^2): a = M^-1 (z + beta)
# value/sigma are null where the run does not determine the parameter.
format: calib_rig.calibration/1
sign_convention: z_i = scale_i * a_i + misalign_ij * a_j + misalign_ik * a_k - bias_i + noise_i; a = reference specific force
  in the sensor frame (m/s^2), z = sensor output (m/s^2)
units: {misalign: rad, scale: '1', bias: m/s^2}
created: '2026-12-13T18:01:02+00:00'
sensor: ADIS16400
plan: fixture_two_legs
parameters:
  misalign_xy: {value: 0.0013664952915438512, sigma: 0.0003599583092631751, observable: true}
  misalign_xz: {value: -0.002113080015415866, sigma: 0.0002553922107655264, observable: true}
  misalign_yx: {value: 0.0009964145331154291, sigma: 0.000252060385423346, observable: true}
  misalign_yz: {value: 0.0016299881266445668, sigma: 0.0002352475851535213, observable: true}
  misalign_zx: {value: -0.0012222600672428792, sigma: 0.0002541387322123148, observable: true}
  misalign_zy: {value: 0.0024989848732357898, sigma: 0.0003342997875806968, observable: true}
  scale_x: {value: 1.003501193581638, sigma: 0.00027364470243437724, observable: true}
  scale_y: {value: 0.9966197936933876, sigma: 0.0003315658900995302, observable: true}
  scale_z: {value: 1.0059728542028377, sigma: 0.00023718730438387263, observable: true}
  bias_x: {value: 0.1919493259355278, sigma: 0.0035337779466877595, observable: true}
  bias_y: {value: -0.11608731936281895, sigma: 0.0032550441445415553, observable: true}
  bias_z: {value: 0.2917214021137793, sigma: 0.0032818833369794463, observable: true}
verdict:
  overall: pass
  confidence_sigma: 2.0
  rule: 'd = value - nominal, interval d +- 2 sigma: pass if inside [-limit, limit], fail if entirely outside, inconclusive
    if it straddles a limit, not_observable if the data do not determine it; overall pass only if all 12 are observable and
    pass'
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
  - [1.003501193581638, 0.0013664952915438512, -0.002113080015415866]
  - [0.0009964145331154291, 0.9966197936933876, 0.0016299881266445668]
  - [-0.0012222600672428792, 0.0024989848732357898, 1.0059728542028377]
  M_inverse:
  - [0.9965149361568746, -0.0013716057408675543, 0.0020954357654103532]
  - [-0.000998293985254234, 1.0033971215688346, -0.0016279115909484418]
  - [0.0012132485775781532, -0.00249425287878393, 0.994069198901331]
  beta_mps2: [0.1919493259355278, -0.11608731936281895, 0.2917214021137793]
observability:
  rank: 12
  n_parameters: 12
  rank_rtol: 1.0e-09
  condition_number: 6.077763279880616
  condition_number_observable: 6.077763279880616
  all_observable: true
  undetermined_parameters: []
  unobservable_directions: []
  advice: []
estimator:
  n_samples_used: 2252
  n_saturated: 0
  noise_sigma_mps2: [0.11935095196020085, 0.10993677420269309, 0.11084326102816473]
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
  n_rest_pairs: 155
  legs: [0, 1]
  rejected:
    expired_measured: 427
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
    misalign_xy: {error: 0.00016649529154385135, error_over_sigma: 0.46254048665986547}
    misalign_xz: {error: -0.00011308001541586584, error_over_sigma: -0.4427700244925783}
    misalign_yx: {error: 0.0001964145331154291, error_over_sigma: 0.7792360262622888}
    misalign_yz: {error: 0.00012998812664456673, error_over_sigma: 0.5525588139820317}
    misalign_zx: {error: -0.00022226006724287918, error_over_sigma: -0.874561957982842}
    misalign_zy: {error: -1.0151267642102835e-06, error_over_sigma: -0.003036576156858136}
    scale_x: {error: -0.0004988064183619745, error_over_sigma: -1.8228250498713503}
    scale_y: {error: -0.0003802063066123962, error_over_sigma: -1.1466990965152206}
    scale_z: {error: -2.7145797162342333e-05, error_over_sigma: -0.11444877807797242}
    bias_x: {error: -0.0040506740644722095, error_over_sigma: -1.1462729479844485}
    bias_y: {error: 0.001912680637181044, error_over_sigma: 0.5876051298377793}
    bias_z: {error: -0.0022785978862207013, error_over_sigma: -0.6942958211055299}
