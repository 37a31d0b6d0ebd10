import numpy as np
import pytest

from calib_rig.core.crb import information_matrix_for_plan
from calib_rig.core.estimator import ErrorStateEstimator, PriorSigma
from calib_rig.core.observability import analyse_information
from calib_rig.core.parameters import PARAMETER_INDEX, STANDARD_GRAVITY_MPS2
from calib_rig.core.plan import Plan, sample_trajectory
from calib_rig.core.single_axis import fit_single_axis, hold_mask, line_fit
from core_synthetic import NOISE_SIGMA_MPS2, plan_by_name, synthetic_run


def test_line_fit_by_hand():
    # x = 1..4, y = 3, 5, 7, 9.5: N = 4, Σx = 10, Σy = 24.5, Σx² = 30, Σxy = 72
    # a = (4·72 − 10·24.5) / (4·30 − 10²) = 43/20 = 2.15              (eq. 2.29)
    # b = (10·72 − 30·24.5) / (10² − 4·30) = −15/−20 = 0.75           (eq. 2.30)
    fit = line_fit([1.0, 2.0, 3.0, 4.0], [3.0, 5.0, 7.0, 9.5], noise_sigma=0.5)
    assert fit.slope == pytest.approx(2.15) and fit.intercept == pytest.approx(0.75)
    # Var(a) = σ² N / |M|, Var(b) = σ² Σx² / |M|, |M| = 4·30 − 100 = 20   (eq. 2.17–2.18)
    assert fit.slope_sigma == pytest.approx(0.5 * np.sqrt(4 / 20))
    assert fit.intercept_sigma == pytest.approx(0.5 * np.sqrt(30 / 20))
    with pytest.raises(ValueError, match='does not vary'):
        line_fit([2.0, 2.0, 2.0], [1.0, 2.0, 3.0])


# axis → (vertical axis, its gravity sign) in the single_axis_{axis} plans
VERTICAL = {'x': ('z', 1.0), 'y': ('z', 1.0), 'z': ('x', 1.0)}


@pytest.mark.parametrize('axis', ['x', 'y', 'z'])
def test_single_axis_agrees_with_kalman(axis):
    plan = plan_by_name(f'single_axis_{axis}')
    run = synthetic_run(plan, seed={'x': 21, 'y': 22, 'z': 23}[axis])
    trajectory = sample_trajectory(plan, rate_hz=run.rate_hz)
    holds = hold_mask(trajectory.alpha_rad_s2[trajectory.leg_index >= 0])
    # The mounting puts axis i along the radius: at the holds only a_i varies.
    i = 'xyz'.index(axis)
    assert np.ptp(run.reference_mps2[holds][:, i]) > 100.0
    assert np.ptp(np.delete(run.reference_mps2[holds], i, axis=1), axis=0).max() < 1e-9
    fit = fit_single_axis(axis=axis, reference_mps2=run.reference_mps2[holds], measured_mps2=run.measured_mps2[holds],
                          noise_sigma_mps2=NOISE_SIGMA_MPS2)
    est = ErrorStateEstimator(noise_sigma_mps2=NOISE_SIGMA_MPS2)
    est.update_batch(measured_mps2=run.measured_mps2, reference_mps2=run.reference_mps2)
    kf = est.result()
    determined = analyse_information(kf.information_matrix, prior_covariance=kf.prior_covariance).determined
    assert set(fit.values()) == {f'scale_{axis}'} | {f'misalign_{j}{axis}' for j in 'xyz' if j != axis}
    for name, (value, sigma) in fit.values().items():
        k = PARAMETER_INDEX[name]
        assert determined[name], name                       # the filter sees it too, from one mounting
        # The filter used a superset of the samples: the difference has variance σ_LS² − σ_KF².
        spread = np.sqrt(sigma ** 2 - kf.sigma[k] ** 2)
        assert abs(value - kf.state[k]) < 3 * spread, name
        assert abs(value - run.truth[k]) < 3 * sigma, name
    # The thesis's "bias" (−intercept) is β_i − θ_ik g with k the vertical axis.
    vertical, sign = VERTICAL[axis]
    misalign = run.truth[PARAMETER_INDEX[f'misalign_{axis}{vertical}']]
    expected = run.truth[PARAMETER_INDEX[f'bias_{axis}']] - misalign * sign * STANDARD_GRAVITY_MPS2
    assert abs(fit.bias_mps2 - expected) < 3 * fit.scale.intercept_sigma
    # ... which the filter also determines, as that combination.
    c = np.zeros(12)
    c[PARAMETER_INDEX[f'bias_{axis}']] = 1.0
    c[PARAMETER_INDEX[f'misalign_{axis}{vertical}']] = -sign * STANDARD_GRAVITY_MPS2
    assert abs(c @ kf.state - fit.bias_mps2) < 3 * fit.scale.intercept_sigma
    assert np.sqrt(c @ kf.covariance @ c) < 0.1


def test_three_single_axis_mountings_together_are_rank_12():
    legs = tuple(leg for axis in 'xyz' for leg in plan_by_name(f'single_axis_{axis}').legs)
    plan = Plan(name='nine_positions', description='', radius_m=0.45, remount_s=5.0, legs=legs)
    report = analyse_information(information_matrix_for_plan(plan, rate_hz=200.0, noise_sigma_mps2=NOISE_SIGMA_MPS2),
                                 prior_covariance=PriorSigma().covariance())
    assert report.rank == 12 and report.all_observable
