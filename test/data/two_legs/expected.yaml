# Expected replay result of test/data/two_legs/bag: the live run's own calibration
# (test/data/make_fixtures.py wrote it; the offline replay reproduced it to 1e-9).
fixture: two_legs
purpose: two mountings, rank 12; the default truth has misalign_zy at 3/4 of its limit, so the verdict is PASS or
  INCONCLUSIVE as the noise falls (the live run decides; expected.yaml says which)
recorded_with:
  plan: test/data/plans/fixture_two_legs.yaml
  truth: config/truth/default.yaml
  seed: 11
  imu_rate_hz: 50.0
  namespace: /cell
verdict: pass
rank: 12
n_pairs: 2252
n_samples_used: 2252
noise_sigma_mps2:
- 0.11935095196020085
- 0.10993677420269309
- 0.11084326102816473
parameters:
  misalign_xy:
    value: 0.0013664952915438512
    sigma: 0.0003599583092631751
    observable: true
  misalign_xz:
    value: -0.002113080015415866
    sigma: 0.0002553922107655264
    observable: true
  misalign_yx:
    value: 0.0009964145331154291
    sigma: 0.000252060385423346
    observable: true
  misalign_yz:
    value: 0.0016299881266445668
    sigma: 0.0002352475851535213
    observable: true
  misalign_zx:
    value: -0.0012222600672428792
    sigma: 0.0002541387322123148
    observable: true
  misalign_zy:
    value: 0.0024989848732357898
    sigma: 0.0003342997875806968
    observable: true
  scale_x:
    value: 1.003501193581638
    sigma: 0.00027364470243437724
    observable: true
  scale_y:
    value: 0.9966197936933876
    sigma: 0.0003315658900995302
    observable: true
  scale_z:
    value: 1.0059728542028377
    sigma: 0.00023718730438387263
    observable: true
  bias_x:
    value: 0.1919493259355278
    sigma: 0.0035337779466877595
    observable: true
  bias_y:
    value: -0.11608731936281895
    sigma: 0.0032550441445415553
    observable: true
  bias_z:
    value: 0.2917214021137793
    sigma: 0.0032818833369794463
    observable: true
