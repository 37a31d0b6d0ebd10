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
- 0.10724224488356397
- 0.10852888938326206
- 0.1029643843935249
parameters:
  misalign_xy:
    value: 0.0013366562870759705
    sigma: 0.0003228808354329506
    observable: true
  misalign_xz:
    value: -0.0020526769278143373
    sigma: 0.00022964699621841713
    observable: true
  misalign_yx:
    value: 0.0010402216348787711
    sigma: 0.00024830371985124275
    observable: true
  misalign_yz:
    value: 0.0015447867752227007
    sigma: 0.00023240216894879946
    observable: true
  misalign_zx:
    value: -0.0011096643187289085
    sigma: 0.0002355727973012141
    observable: true
  misalign_zy:
    value: 0.002712935936620075
    sigma: 0.00031000137783736504
    observable: true
  scale_x:
    value: 1.0034769381553184
    sigma: 0.0002453600328900517
    observable: true
  scale_y:
    value: 0.9967555954629947
    sigma: 0.00032675456305454543
    observable: true
  scale_z:
    value: 1.005984000027859
    sigma: 0.00022048653733224282
    observable: true
  bias_x:
    value: 0.19210358692287724
    sigma: 0.0031778318640714154
    observable: true
  bias_y:
    value: -0.11533698325402694
    sigma: 0.0032159575701814097
    observable: true
  bias_z:
    value: 0.2941513667376637
    sigma: 0.0030510706540182553
    observable: true
