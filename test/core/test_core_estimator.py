
import numpy as np
import pytest

from calib_rig.core.batch_wls import solve_wls
from calib_rig.core.crb import predict
from calib_rig.core.error_model import apply_errors, measurement_matrix
from calib_rig.core.errors import EstimatorError
from calib_rig.core.estimator import (
    ErrorStateEstimator,
    PriorSigma,
    appendix_c_noise_sigma_mps2,
    noise_sigma_from_static_mps2,
)
from calib_rig.core.parameters import nominal_state
from core_synthetic import NOISE_SIGMA_MPS2, SENSOR_RANGE_MPS2, synthetic_run


def assert_same(a, b, *, rtol=1e-6):
    """Equal to ``rtol`` relative: states relative to max(|x|, σ), covariances to √(P_ii P_jj)."""
    sigma = np.sqrt(np.diag(b.covariance))
    state_error = np.abs(a.state - b.state) / np.maximum(np.abs(b.state), sigma)
    covariance_error = np.abs(a.covariance - b.covariance) / np.maximum(np.abs(b.covariance), np.outer(sigma, sigma))
    assert state_error.max() <= rtol, state_error
    assert covariance_error.max() <= rtol, covariance_error


def run_batch(run, **kwargs):
    est = ErrorStateEstimator(noise_sigma_mps2=run.noise_sigma_mps2, **kwargs)
    est.update_batch(measured_mps2=run.measured_mps2, reference_mps2=run.reference_mps2)
    return est


def test_appendix_c_sigma():
    # σ = density · √(1.6 BW): 0.5 mg/√Hz at 330 Hz.
    assert appendix_c_noise_sigma_mps2(noise_density_mps2_per_sqrt_hz=0.5e-3 * 9.80665, bandwidth_hz=330.0) == \
        pytest.approx(0.11267, rel=1e-4)


def test_sequential_batch_and_wls_agree(short_run):
    sequential = ErrorStateEstimator(noise_sigma_mps2=short_run.noise_sigma_mps2)
    for z, a in zip(short_run.measured_mps2, short_run.reference_mps2):
        assert sequential.update(measured_mps2=z, reference_mps2=a)
    batch = run_batch(short_run)
    prior = PriorSigma()
    wls = solve_wls(measured_mps2=short_run.measured_mps2, reference_mps2=short_run.reference_mps2,
                    noise_sigma_mps2=short_run.noise_sigma_mps2, prior_state=nominal_state(),
                    prior_covariance=prior.covariance())
    assert_same(sequential.result(), wls)
    assert_same(batch.result(), wls)
    np.testing.assert_allclose(sequential.information_matrix, batch.information_matrix, rtol=1e-9)
    assert sequential.n_used == batch.n_used == len(short_run.measured_mps2)
    # WLS residuals are white noise of the assumed σ.
    assert wls.residual_chi2 / wls.dof == pytest.approx(1.0, abs=0.05)


def test_batch_and_wls_agree_even_when_rank_deficient(thesis_plan):
    run = synthetic_run(thesis_plan, seed=5)
    wls = solve_wls(measured_mps2=run.measured_mps2, reference_mps2=run.reference_mps2,
                    noise_sigma_mps2=run.noise_sigma_mps2, prior_state=nominal_state(),
                    prior_covariance=PriorSigma().covariance())
    assert_same(run_batch(run).result(), wls)


def test_filterpy_update_is_joseph_form_and_keeps_prior_and_posterior():
    est = ErrorStateEstimator(noise_sigma_mps2=0.1)
    a = np.array([1.0, 2.0, 9.0])
    p_prior = est.covariance
    est.update(measured_mps2=apply_errors(nominal_state(), a), reference_mps2=a)
    h, r = measurement_matrix(a), 0.01 * np.eye(3)
    k = p_prior @ h.T @ np.linalg.inv(h @ p_prior @ h.T + r)                          # K = P⁻Hᵀ(HP⁻Hᵀ+R)⁻¹
    joseph = (np.eye(12) - k @ h) @ p_prior @ (np.eye(12) - k @ h).T + k @ r @ k.T   # Joseph form
    np.testing.assert_allclose(est.covariance, joseph, rtol=1e-10, atol=1e-16)
    np.testing.assert_array_equal(est.predicted_covariance, p_prior)
    np.testing.assert_array_equal(est.predicted_state, nominal_state())


def test_default_plan_estimates_within_3_sigma(default_run):
    result = run_batch(default_run).result()
    error_over_sigma = (result.state - default_run.truth) / result.sigma
    assert np.all(np.abs(error_over_sigma) < 3.0), error_over_sigma
    # ... and the σ are small against the ADIS16400 tolerances (a tenth of them or better).
    assert np.all(result.sigma[:6] < 3.4e-4) and np.all(result.sigma[6:9] < 1e-3) and np.all(result.sigma[9:] < 0.049)


def test_sigma_equals_crb_prediction(default_plan, default_run):
    crb = predict(default_plan, rate_hz=default_run.rate_hz, noise_sigma_mps2=NOISE_SIGMA_MPS2)
    exact = run_batch(default_run).result()
    np.testing.assert_allclose(exact.sigma, crb.sigma, rtol=1e-9)      # same R: the filter's P is the CRB
    # With R measured from the run's static holds, the σ match to the accuracy of that estimate.
    measured_sigma = noise_sigma_from_static_mps2(default_run.measured_mps2[default_run.static],
                                                  segment_id=default_run.segment_id[default_run.static])
    assert measured_sigma == pytest.approx(NOISE_SIGMA_MPS2, rel=0.05)
    est = ErrorStateEstimator(noise_sigma_mps2=measured_sigma)
    est.update_batch(measured_mps2=default_run.measured_mps2, reference_mps2=default_run.reference_mps2)
    np.testing.assert_allclose(est.result().sigma, crb.sigma, rtol=0.05)


def test_state_carries_across_legs(default_run):
    whole = run_batch(default_run)
    by_leg = ErrorStateEstimator(noise_sigma_mps2=default_run.noise_sigma_mps2)
    for leg in np.unique(default_run.leg_index):
        mask = default_run.leg_index == leg
        by_leg.update_batch(measured_mps2=default_run.measured_mps2[mask],
                            reference_mps2=default_run.reference_mps2[mask])
    assert_same(by_leg.result(), whole.result(), rtol=1e-8)
    np.testing.assert_allclose(by_leg.information_matrix, whole.information_matrix, rtol=1e-12)


def test_batch_history_matches_sequential(short_run):
    n = 3000
    z, a = short_run.measured_mps2[:n], short_run.reference_mps2[:n]
    sequential = ErrorStateEstimator(noise_sigma_mps2=short_run.noise_sigma_mps2)
    states, sigmas, innovations = [], [], []
    for zi, ai in zip(z, a):
        sequential.update(measured_mps2=zi, reference_mps2=ai)
        states.append(sequential.state)
        sigmas.append(np.sqrt(np.diag(sequential.covariance)))
        innovations.append(sequential.innovation_mps2)
    batch = ErrorStateEstimator(noise_sigma_mps2=short_run.noise_sigma_mps2)
    history = batch.update_batch(measured_mps2=z, reference_mps2=a, history_stride=70)
    assert history.sample_index[-1] == n - 1 and len(history.sample_index) == -(-n // 70)
    states, sigmas, innovations = np.array(states), np.array(sigmas), np.array(innovations)
    scale = np.maximum(np.abs(states[history.sample_index]), sigmas[history.sample_index])
    assert np.max(np.abs(history.state - states[history.sample_index]) / scale) < 1e-6
    np.testing.assert_allclose(history.sigma, sigmas[history.sample_index], rtol=1e-6)
    np.testing.assert_allclose(history.innovation_mps2, innovations[history.innovation_sample_index], rtol=1e-6,
                               atol=1e-9)


def test_saturated_samples_are_rejected_and_counted(short_run):
    z, a = short_run.measured_mps2.copy(), short_run.reference_mps2
    flags = np.zeros(len(z), dtype=bool)
    flags[::97] = True
    z[flags] = 1e3      # garbage a clipped sensor might give
    flagged = ErrorStateEstimator(noise_sigma_mps2=short_run.noise_sigma_mps2)
    flagged.update_batch(measured_mps2=z, reference_mps2=a, saturated=flags)
    clean = ErrorStateEstimator(noise_sigma_mps2=short_run.noise_sigma_mps2)
    clean.update_batch(measured_mps2=z[~flags], reference_mps2=a[~flags])
    assert flagged.n_saturated == flags.sum() and flagged.n_used == (~flags).sum()
    assert_same(flagged.result(), clean.result(), rtol=1e-9)
    # Sequential path: the flag, or a reading at the configured range.
    est = ErrorStateEstimator(noise_sigma_mps2=0.1, sensor_range_mps2=SENSOR_RANGE_MPS2)
    assert not est.update(measured_mps2=[0.0, 0.0, 9.8], reference_mps2=[0.0, 0.0, 9.8], saturated=True)
    assert not est.update(measured_mps2=[SENSOR_RANGE_MPS2, 0.0, 9.8], reference_mps2=[200.0, 0.0, 9.8])
    assert est.update(measured_mps2=[0.0, 0.0, 9.8], reference_mps2=[0.0, 0.0, 9.8])
    assert (est.n_saturated, est.n_used) == (2, 1)


def test_a_batch_names_its_last_used_pair():
    # The node stamps its ErrorState with the batch's last used pair: a clipped last reading is not it.
    est = ErrorStateEstimator(noise_sigma_mps2=0.1, sensor_range_mps2=SENSOR_RANGE_MPS2)
    g = [0.0, 0.0, 9.8]
    est.update_batch(measured_mps2=[g, g, [SENSOR_RANGE_MPS2, 0.0, 9.8]], reference_mps2=[g, g, [200.0, 0.0, 9.8]])
    assert est.last_batch_used_index == 1
    est.update_batch(measured_mps2=[g, g], reference_mps2=[g, g], saturated=[True, True])
    assert est.last_batch_used_index is None and est.n_used == 2


def test_broken_covariance_raises():
    with pytest.raises(EstimatorError, match='not positive definite'):
        ErrorStateEstimator(noise_sigma_mps2=0.1, prior_covariance=-np.eye(12))
    bad = np.eye(12)
    bad[0, 1] = 0.5
    with pytest.raises(EstimatorError, match='not symmetric'):
        ErrorStateEstimator(noise_sigma_mps2=0.1, prior_covariance=bad)
    est = ErrorStateEstimator(noise_sigma_mps2=0.1)
    with pytest.raises(EstimatorError, match='not positive definite'):
        est.set_state(state=nominal_state(), covariance=np.diag([1.0] * 11 + [-1e-3]))
    # P corrupted behind the filter's back: the next update refuses, keeps the last good estimate.
    est._kf.P[3, 3] = -5.0
    before = est.state
    with pytest.raises(EstimatorError):
        est.update(measured_mps2=[0.1, 0.2, 9.8], reference_mps2=[0.0, 0.0, 9.8])
    np.testing.assert_array_equal(est.state, before)
    with pytest.raises(EstimatorError):
        est.update_batch(measured_mps2=np.zeros((5, 3)), reference_mps2=np.ones((5, 3)))


def test_non_finite_input_raises():
    est = ErrorStateEstimator(noise_sigma_mps2=0.1)
    with pytest.raises(EstimatorError, match='non-finite'):
        est.update(measured_mps2=[np.nan, 0.0, 9.8], reference_mps2=[0.0, 0.0, 9.8])
    assert est.n_used == 0 and np.all(np.isfinite(est.state))
    z = np.tile([0.0, 0.0, 9.8], (10, 1))
    a = z.copy()
    a[4, 1] = np.inf
    with pytest.raises(EstimatorError, match='sample 4'):
        est.update_batch(measured_mps2=z, reference_mps2=a)


def test_process_noise_batch_falls_back_to_sequential(short_run):
    q = np.full(12, 1e-14)
    n = 800
    batch = ErrorStateEstimator(noise_sigma_mps2=short_run.noise_sigma_mps2, process_noise=q)
    history = batch.update_batch(measured_mps2=short_run.measured_mps2[:n],
                                 reference_mps2=short_run.reference_mps2[:n], history_stride=300)
    sequential = ErrorStateEstimator(noise_sigma_mps2=short_run.noise_sigma_mps2, process_noise=q)
    for z, a in zip(short_run.measured_mps2[:n], short_run.reference_mps2[:n]):
        sequential.update(measured_mps2=z, reference_mps2=a)
    np.testing.assert_array_equal(batch.state, sequential.state)
    assert list(history.sample_index) == [299, 599, 799]
    no_q = ErrorStateEstimator(noise_sigma_mps2=short_run.noise_sigma_mps2)
    no_q.update_batch(measured_mps2=short_run.measured_mps2[:n], reference_mps2=short_run.reference_mps2[:n])
    assert np.all(np.diag(batch.covariance) > np.diag(no_q.covariance))


def test_noise_from_static_pools_holds():
    rng = np.random.default_rng(2)
    hold_a = np.array([0.0, 0.0, 9.8]) + rng.normal(0.0, 0.1, (4000, 3))
    hold_b = np.array([5.0, -5.0, -7.0]) + rng.normal(0.0, 0.1, (4000, 3))
    sigma = noise_sigma_from_static_mps2(np.vstack([hold_a, hold_b]), segment_id=np.r_[np.zeros(4000), np.ones(4000)])
    np.testing.assert_allclose(sigma, 0.1, rtol=0.03)
    with pytest.raises(ValueError):
        noise_sigma_from_static_mps2(hold_a[:5])


def test_batch_in_pieces_equals_batch_at_once(default_plan):
    """The batch path's result does not depend on how the run is cut (its speed is bench/replay_speed.py's)."""
    run = synthetic_run(default_plan, rate_hz=819.2, seed=3)
    whole = ErrorStateEstimator(noise_sigma_mps2=run.noise_sigma_mps2)
    whole.update_batch(measured_mps2=run.measured_mps2, reference_mps2=run.reference_mps2)
    pieces = ErrorStateEstimator(noise_sigma_mps2=run.noise_sigma_mps2)
    cut = len(run.measured_mps2) // 3
    for part in (slice(0, cut), slice(cut, None)):
        pieces.update_batch(measured_mps2=run.measured_mps2[part], reference_mps2=run.reference_mps2[part])
    assert np.allclose(pieces.result().state, whole.result().state, rtol=0, atol=1e-10)
    assert np.allclose(pieces.result().sigma, whole.result().sigma, rtol=1e-9)


@pytest.mark.parametrize('n_before, n_batch', [(0, 1), (0, 5), (40, 4), (2000, 7)])
def test_last_innovation_after_a_batch_equals_the_sequential_innovation(short_run, n_before, n_batch):
    """The live node folds each poll's pairs in with one update_batch and reports the last pair's innovation
    (ErrorState.innovation) from the posterior: the same y and S as the pair's own sequential update."""
    z, a = short_run.measured_mps2, short_run.reference_mps2
    sequential = ErrorStateEstimator(noise_sigma_mps2=short_run.noise_sigma_mps2)
    batched = ErrorStateEstimator(noise_sigma_mps2=short_run.noise_sigma_mps2)
    if n_before:
        sequential.update_batch(measured_mps2=z[:n_before], reference_mps2=a[:n_before])
        batched.update_batch(measured_mps2=z[:n_before], reference_mps2=a[:n_before])
    for i in range(n_before, n_before + n_batch):
        sequential.update(measured_mps2=z[i], reference_mps2=a[i])
    batched.update_batch(measured_mps2=z[n_before:n_before + n_batch], reference_mps2=a[n_before:n_before + n_batch])
    last = n_before + n_batch - 1
    y, s = batched.last_innovation(measured_mps2=z[last], reference_mps2=a[last])
    scale = np.sqrt(np.diag(sequential.innovation_covariance))
    assert np.max(np.abs(y - sequential.innovation_mps2) / scale) < 1e-6
    np.testing.assert_allclose(s, sequential.innovation_covariance, rtol=1e-6, atol=1e-12 * scale.max() ** 2)
    # A different pair's innovation is not this one's: the identity holds for the last pair only.
    y_wrong, _ = batched.last_innovation(measured_mps2=z[last - 1] if last else z[1], reference_mps2=a[last])
    assert np.max(np.abs(y_wrong - sequential.innovation_mps2) / scale) > 0.01


def test_direct_lapack_cholesky_gives_scipys_cho_factor_and_cho_solve_bit_for_bit():
    """The estimator calls LAPACK's dpotrf/dpotrs itself (less Python per live poll): the same bits as
    scipy.linalg.cho_factor / cho_solve, so results and replays do not move."""
    import scipy.linalg

    from calib_rig.core.estimator import _cholesky_solve, _cholesky_upper
    rng = np.random.default_rng(5)
    for _ in range(50):
        a = rng.normal(size=(12, 30)) * np.logspace(-4, 4, 12)[:, None]
        lam = a @ a.T
        scale = 1.0 / np.sqrt(np.diag(lam))
        scaled = lam * scale[:, None] * scale[None, :]
        rhs = rng.normal(size=12)
        factor = scipy.linalg.cho_factor(scaled)
        mine = _cholesky_upper(scaled)
        assert np.array_equal(_cholesky_solve(mine, rhs), scipy.linalg.cho_solve(factor, rhs))
        assert np.array_equal(_cholesky_solve(mine, np.eye(12)), scipy.linalg.cho_solve(factor, np.eye(12)))
    with pytest.raises(np.linalg.LinAlgError):
        _cholesky_upper(-np.eye(12))
