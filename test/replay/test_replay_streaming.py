"""The replay streams: pieces through calibrate give the one-batch answer, and a spool gives the live node's."""

from __future__ import annotations

import numpy as np

from calib_rig.core.calibration import CHUNK_PAIRS, PairedSamples, calibrate, noise_sigma_mps2, rest_hold_ids
from calib_rig.core.collector import STATE_RUNNING, PairCollector
from calib_rig.core.error_model import apply_errors
from calib_rig.core.estimator import ErrorStateEstimator, noise_sigma_from_static_mps2
from calib_rig.core.parameters import load_truth
from calib_rig.core.plan import load_plan, reference_input_mps2, sample_trajectory, scale_holds
from calib_rig.core.spec import load_spec
from calib_rig.replay import PairSpool
from conftest import REPO

SEED = 20261213


def _run(n_min: int = 2 * CHUNK_PAIRS + 1000) -> tuple[PairedSamples, object, object]:
    """A seeded two-mounting run of more than two pieces (config/plans/default.yaml at 200 Hz, longer holds)."""
    plan = load_plan(REPO / 'config' / 'plans' / 'default.yaml')
    plan = scale_holds(plan, factor=3.0)
    traj = sample_trajectory(plan, rate_hz=200.0)
    keep = traj.leg_index >= 0
    a = reference_input_mps2(plan, traj)[keep]
    truth = load_truth(REPO / 'config' / 'truth' / 'default.yaml')
    rng = np.random.default_rng(SEED)
    z = apply_errors(truth.state, a) + rng.normal(0.0, 0.11, a.shape)
    samples = PairedSamples(stamp_ns=(traj.time_s[keep] * 1e9).astype(np.int64), measured_mps2=z,
                            reference_mps2=a + rng.normal(0.0, 2e-3, a.shape),
                            table_omega_rad_s=np.abs(traj.omega_rad_s[keep]), leg_index=traj.leg_index[keep])
    assert len(samples) > n_min
    return samples, load_spec(REPO / 'config' / 'sensors' / 'adis16400.yaml'), plan


def test_a_spool_gives_bit_for_bit_what_the_same_pairs_in_memory_give(tmp_path):
    samples, spec, plan = _run()
    spool = PairSpool(tmp_path)
    for start in range(0, len(samples), 5000):   # appended in other pieces than it is read in
        spool.append(samples._subset(slice(start, start + 5000)))
    assert len(spool) == len(samples)
    live = calibrate(samples, spec=spec, plan=plan, imu_rate_hz=200.0)
    replayed = calibrate(spool, spec=spec, plan=plan, imu_rate_hz=200.0)
    assert np.array_equal(live.estimate.state, replayed.estimate.state)
    assert np.array_equal(live.estimate.covariance, replayed.estimate.covariance)
    spool.skip = 1000
    assert len(spool) == len(samples) - 1000
    assert np.array_equal(next(spool.chunks()).stamp_ns[:3], samples.stamp_ns[1000:1003])
    spool.close()


def test_pieces_give_the_one_batch_answer_to_rounding():
    samples, spec, plan = _run()
    outcome = calibrate(samples, spec=spec, plan=plan, imu_rate_hz=200.0)
    # The one-batch computation calibrate did before it went piecewise.
    rest = samples.at_rest
    sigma = noise_sigma_from_static_mps2(samples.measured_mps2[rest], segment_id=rest_hold_ids(samples))
    assert np.allclose(noise_sigma_mps2(samples, noise_model='static', spec=spec), sigma, rtol=1e-13, atol=0)
    one = ErrorStateEstimator(noise_sigma_mps2=sigma, sensor_range_mps2=spec.range_mps2)
    one.update_batch(measured_mps2=samples.measured_mps2, reference_mps2=samples.reference_mps2)
    result = one.result()
    assert np.max(np.abs(outcome.estimate.state - result.state) / result.sigma) < 1e-8
    assert np.max(np.abs(outcome.estimate.sigma / result.sigma - 1)) < 1e-11


def test_the_collector_hands_over_its_pairs_in_pieces():
    collector = PairCollector(imu_rate_hz=1e6, pair_memory_s=60.0)
    collector.add_motor_state(stamp_ns=0, state=STATE_RUNNING, leg_index=0)
    for k in range(10):
        collector.add_measured(k * 1000, (1.0, 2.0, float(k)))
        collector.keep(collector.add_reference(k * 1000, (1.0, 2.0, 3.0), (0.0, 0.0, 1.0)))
        if k == 3:
            first = collector.take()
    rest = collector.take()
    assert first.stamp_ns.tolist() == [0, 1000, 2000, 3000] and len(rest) == 6 and len(collector) == 0
    assert rest.measured_mps2[:, 2].tolist() == [4.0, 5.0, 6.0, 7.0, 8.0, 9.0]
