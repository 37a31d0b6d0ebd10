# Expected replay result of test/data/single_mounting/bag: the live run's own calibration
# (test/data/make_fixtures.py wrote it; the offline replay reproduced it to 1e-9).
fixture: single_mounting
purpose: 'one mounting: rank 9, the unobservable parameters reported as such'
recorded_with:
  plan: test/data/plans/fixture_single_mounting.yaml
  truth: config/truth/default.yaml
  seed: 12
  imu_rate_hz: 50.0
  namespace: /cell
verdict: not_observable
rank: 9
n_pairs: 625
n_samples_used: 625
noise_sigma_mps2:
- 0.117606671799542
- 0.11614033282667477
- 0.11331176082963605
parameters:
  misalign_xy:
    value: null
    sigma: null
    observable: false
  misalign_xz:
    value: null
    sigma: null
    observable: false
  misalign_yx:
    value: null
    sigma: null
    observable: false
  misalign_yz:
    value: null
    sigma: null
    observable: false
  misalign_zx:
    value: null
    sigma: null
    observable: false
  misalign_zy:
    value: null
    sigma: null
    observable: false
  scale_x:
    value: null
    sigma: null
    observable: false
  scale_y:
    value: null
    sigma: null
    observable: false
  scale_z:
    value: null
    sigma: null
    observable: false
  bias_x:
    value: null
    sigma: null
    observable: false
  bias_y:
    value: null
    sigma: null
    observable: false
  bias_z:
    value: null
    sigma: null
    observable: false
