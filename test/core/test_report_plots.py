"""The report's plots for a metrology engineer: residuals over time and against the expected normal,
convergence against the spec limits, inputs with a z − a panel; each written, each a real picture."""

import numpy as np
import pytest
from matplotlib.image import imread

from calib_rig.core.error_model import apply_errors
from calib_rig.core.estimator import ErrorStateEstimator
from calib_rig.core.report import (
    RunSeries,
    plot_residual_histogram,
    plot_residuals,
    prediction_state,
    residuals_mps2,
    robust_sigma,
    write_report,
)
from calib_rig.core.results import conclude
from core_synthetic import NOISE_SIGMA_MPS2, synthetic_run

PLOTS = ('inputs.png', 'residuals.png', 'residual_histogram.png', 'convergence.png', 'innovations.png')


def _calibrated(run, measured=None):
    measured = run.measured_mps2 if measured is None else measured
    est = ErrorStateEstimator(noise_sigma_mps2=NOISE_SIGMA_MPS2)
    history = est.update_batch(measured_mps2=measured, reference_mps2=run.reference_mps2, history_stride=40)
    series = RunSeries(time_s=run.time_s, reference_mps2=run.reference_mps2, measured_mps2=measured,
                       history=history)
    return est, series


def _write(run, spec, out_dir, measured=None, *, history=True):
    est, series = _calibrated(run, measured)
    if not history:   # the residual plots and table only: no convergence or innovations to draw
        series = RunSeries(time_s=series.time_s, reference_mps2=series.reference_mps2,
                           measured_mps2=series.measured_mps2)
    calibration = conclude(estimate=est.result(), spec=spec, plan=run.plan, rate_hz=run.rate_hz, truth_state=run.truth)
    return write_report(out_dir=out_dir, calibration=calibration, spec=spec, plan=run.plan, series=series)


def _assert_a_picture(path):
    data = path.read_bytes()
    assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 30_000, (path.name, len(data))
    pixels = imread(path)[..., :3]
    height, width = pixels.shape[:2]
    assert width >= 1000 and height >= 650, (path.name, pixels.shape)
    # Not blank: a good share of the pixels is drawn (not white), in more than one colour.
    drawn = np.any(pixels < 0.9, axis=-1)
    assert 0.03 < drawn.mean() < 0.9, (path.name, drawn.mean())
    assert len(np.unique((pixels[drawn] * 8).astype(int), axis=0)) > 10, path.name


def test_the_report_writes_every_plot_and_each_is_a_real_picture(tmp_path, short_run, adis_spec):
    text = _write(short_run, adis_spec, tmp_path).read_text()
    for name in PLOTS:
        _assert_a_picture(tmp_path / name)
        assert f'![{name}]({name})' in text
    assert '## Residuals' in text and '| axis | mean (m/s²) | RMS (m/s²) |' in text


def test_residuals_are_the_noise_when_the_model_fits(short_run, adis_spec):
    est, series = _calibrated(short_run)
    calibration = conclude(estimate=est.result(), spec=adis_spec, plan=short_run.plan, rate_hz=short_run.rate_hz)
    state = prediction_state(calibration, series)
    assert state is not None and state == pytest.approx(est.result().state)
    r = residuals_mps2(series, state)
    # r = z − (M a − β) with the estimate: white noise of the injected σ, mean ~0.
    assert np.abs(r.mean(axis=0)).max() < 3 * NOISE_SIGMA_MPS2 / np.sqrt(len(r)) + 1e-3
    assert r.std(axis=0) == pytest.approx([NOISE_SIGMA_MPS2] * 3, rel=0.03)
    assert robust_sigma(r[:, 0]) == pytest.approx(NOISE_SIGMA_MPS2, rel=0.05)
    # With the truth the residual is exactly the noise that was added.
    noise = short_run.measured_mps2 - apply_errors(short_run.truth, short_run.reference_mps2)
    assert residuals_mps2(series, short_run.truth) == pytest.approx(noise)


def test_an_unobservable_run_still_gets_residuals_from_the_filter_state(tmp_path, thesis_plan, adis_spec):
    run = synthetic_run(thesis_plan, seed=9)
    est, series = _calibrated(run)
    calibration = conclude(estimate=est.result(), spec=adis_spec, plan=run.plan, rate_hz=run.rate_hz)
    assert not calibration.all_observable
    state = prediction_state(calibration, series)
    assert state is not None and state == pytest.approx(series.history.state[-1])
    # The unobservable directions do not change the prediction: the residuals are still the noise.
    assert residuals_mps2(series, state).std(axis=0) == pytest.approx([NOISE_SIGMA_MPS2] * 3, rel=0.05)
    sigma = [NOISE_SIGMA_MPS2] * 3
    _assert_a_picture(plot_residuals(series, tmp_path / 'residuals.png', state=state, noise_sigma_mps2=sigma))
    _assert_a_picture(plot_residual_histogram(series, tmp_path / 'residual_histogram.png', state=state,
                                              noise_sigma_mps2=sigma, resolution_mps2=adis_spec.resolution_mps2))


def test_an_outlier_shows_in_the_residual_table_and_saturated_samples_are_left_out(tmp_path, short_run, adis_spec):
    measured = short_run.measured_mps2.copy()
    k = len(measured) // 2
    measured[k] = measured[k] + np.array([7.8, 8.0, -16.3])     # a sample paired with the wrong mounting
    measured[k + 10, 1] = adis_spec.range_mps2                 # saturated: not a residual at all
    text = _write(short_run, adis_spec, tmp_path, measured=measured, history=False).read_text()
    assert not (tmp_path / 'convergence.png').exists()
    rows = {line.split('|')[1].strip(): [c.strip() for c in line.split('|')[2:-1]]
            for line in text.splitlines() if line.startswith('| x |') or line.startswith('| y |')
            or line.startswith('| z |')}
    for axis in 'xyz':
        assert rows[axis][-1] == '1', rows        # beyond 5 noise σ: the one outlier
        rms, robust = float(rows[axis][1]), float(rows[axis][2])
        assert robust == pytest.approx(NOISE_SIGMA_MPS2, rel=0.1) and rms > 1.2 * robust
    _assert_a_picture(tmp_path / 'residuals.png')
