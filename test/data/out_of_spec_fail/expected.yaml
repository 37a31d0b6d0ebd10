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
n_pairs: 1251
n_samples_used: 1251
noise_sigma_mps2:
- 0.11219654524883162
- 0.1152958011747194
- 0.11737524732936352
parameters:
  misalign_xy:
    value: 0.0011258529406694895
    sigma: 0.001356465353529387
    observable: true
  misalign_xz:
    value: 0.0005718355071657083
    sigma: 0.0006883268813318568
    observable: true
  misalign_yx:
    value: -0.0014238262836789614
    sigma: 0.0012682875910206824
    observable: true
  misalign_yz:
    value: 0.001980541932521253
    sigma: 0.0007073376626899292
    observable: true
  misalign_zx:
    value: 0.004941233786943544
    sigma: 0.0012911574339572872
    observable: true
  misalign_zy:
    value: -0.002843885355574028
    sigma: 0.0014190634942623645
    observable: true
  scale_x:
    value: 1.0028404088899436
    sigma: 0.0012342013785802233
    observable: true
  scale_y:
    value: 1.017317633735466
    sigma: 0.001393928159887218
    observable: true
  scale_z:
    value: 0.9974499975895478
    sigma: 0.0007200928034324812
    observable: true
  bias_x:
    value: 0.7861279709936023
    sigma: 0.004244192173502935
    observable: true
  bias_y:
    value: -0.09906664148095602
    sigma: 0.004361419375628812
    observable: true
  bias_z:
    value: 0.19752217089198076
    sigma: 0.004440072431833433
    observable: true
