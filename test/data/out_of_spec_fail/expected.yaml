# Expected replay result of test/data/out_of_spec_fail/bag: the live run's own calibration
# (test/data/make_fixtures.py wrote it; the offline replay reproduced it to 1e-9).
fixture: out_of_spec_fail
purpose: 'the out_of_spec truth: a FAIL verdict'
recorded_with:
  plan: test/data/plans/fixture_two_legs_short.yaml
  truth: config/truth/out_of_spec.yaml
  seed: 13
  imu_rate_hz: 50.0
  namespace: /cell
verdict: fail
rank: 12
n_pairs: 885
n_samples_used: 885
noise_sigma_mps2:
- 0.11484127870797527
- 0.11729493053081382
- 0.11251148057856936
parameters:
  misalign_xy:
    value: 0.001464446272715288
    sigma: 0.001712284507714052
    observable: true
  misalign_xz:
    value: 0.0008531028034405494
    sigma: 0.0007575203491544681
    observable: true
  misalign_yx:
    value: -0.0021730340336254435
    sigma: 0.001570772217905947
    observable: true
  misalign_yz:
    value: 0.0024260321871086843
    sigma: 0.0007737018784524954
    observable: true
  misalign_zx:
    value: 0.00893607280334372
    sigma: 0.0015067326781786604
    observable: true
  misalign_zy:
    value: -0.0025993222515650434
    sigma: 0.001677557748108818
    observable: true
  scale_x:
    value: 1.0033681895211366
    sigma: 0.0015379236863630676
    observable: true
  scale_y:
    value: 1.0214784996679611
    sigma: 0.0017488566501197226
    observable: true
  scale_z:
    value: 0.9987377914491993
    sigma: 0.0007421554275752124
    observable: true
  bias_x:
    value: 0.7864867826495866
    sigma: 0.005309807969317065
    observable: true
  bias_y:
    value: -0.09475003050982236
    sigma: 0.00542323704042447
    observable: true
  bias_z:
    value: 0.20692879130155664
    sigma: 0.0052021034491112365
    observable: true
