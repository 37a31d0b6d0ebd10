
from calib_rig.core.crb import predict
from calib_rig.core.estimator import ErrorStateEstimator
from calib_rig.core.parameters import PARAMETER_NAMES
from calib_rig.core.report import RunSeries, write_report
from calib_rig.core.results import conclude
from core_synthetic import NOISE_SIGMA_MPS2, synthetic_run


def _report(run, spec, out_dir):
    est = ErrorStateEstimator(noise_sigma_mps2=NOISE_SIGMA_MPS2)
    history = est.update_batch(measured_mps2=run.measured_mps2, reference_mps2=run.reference_mps2, history_stride=40)
    calibration = conclude(estimate=est.result(), spec=spec, plan=run.plan, rate_hz=run.rate_hz, truth_state=run.truth)
    series = RunSeries(time_s=run.time_s, reference_mps2=run.reference_mps2, measured_mps2=run.measured_mps2,
                       history=history)
    crb = predict(run.plan, rate_hz=run.rate_hz, noise_sigma_mps2=NOISE_SIGMA_MPS2)
    return write_report(out_dir=out_dir, calibration=calibration, spec=spec, plan=run.plan, series=series, crb=crb)


def test_report_for_a_good_run(tmp_path, short_run, adis_spec):
    path = _report(short_run, adis_spec, tmp_path)
    text = path.read_text()
    # The short plan's σ (3e-4 rad) leave misalign_zy (truth −0.0028) straddling ±0.0034 at 2σ.
    assert 'Verdict: INCONCLUSIVE' in text and '| misalign_zy | rad |' in text
    assert 'Rank 12 of 12' in text and 'a = M^-1 (z + beta)' in text
    assert all(f'| {name} |' in text for name in PARAMETER_NAMES)
    for png in ('inputs.png', 'convergence.png', 'innovations.png'):
        data = (tmp_path / png).read_bytes()
        assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 10_000
        assert f'![{png}]({png})' in text


def test_report_for_the_single_mounting(tmp_path, thesis_plan, adis_spec):
    text = _report(synthetic_run(thesis_plan, seed=9), adis_spec, tmp_path).read_text()
    assert 'NOT_OBSERVABLE' in text and 'Rank 9 of 12' in text and 'No correction' in text
    assert text.count('not_observable') == 12 and text.count('- `t·(') == 3
