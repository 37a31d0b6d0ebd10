import numpy as np
import pytest
import yaml

from calib_rig.core.error_model import apply_errors, correct_reading
from calib_rig.core.errors import ParameterFileError
from calib_rig.core.estimator import ErrorStateEstimator
from calib_rig.core.observability import analyse
from calib_rig.core.parameters import PARAMETER_NAMES, SIGN_CONVENTION, state_from_mapping
from calib_rig.core.results import build_calibration, read_calibration, state_from_calibration, write_calibration
from calib_rig.core.spec import judge
from core_synthetic import NOISE_SIGMA_MPS2, synthetic_run


def calibrate(run, spec):
    est = ErrorStateEstimator(noise_sigma_mps2=NOISE_SIGMA_MPS2)
    est.update_batch(measured_mps2=run.measured_mps2, reference_mps2=run.reference_mps2)
    estimate = est.result()
    report = analyse(estimate.information_matrix, prior_covariance=estimate.prior_covariance, plan=run.plan,
                     rate_hz=run.rate_hz, noise_sigma_mps2=NOISE_SIGMA_MPS2)
    verdict = judge(state=estimate.state, sigma=estimate.sigma,
                    observable=[report.determined[n] for n in PARAMETER_NAMES], spec=spec)
    return estimate, build_calibration(estimate=estimate, observability=report, verdict=verdict, sensor=spec.name,
                                       plan=run.plan.name, truth_state=run.truth)


def test_calibration_yaml_round_trip(tmp_path, default_run, adis_spec):
    estimate, result = calibrate(default_run, adis_spec)
    path = write_calibration(result, tmp_path / 'calibration.yaml')
    document = yaml.safe_load(path.read_text())
    assert list(document['parameters']) == list(PARAMETER_NAMES)
    assert document['sign_convention'] == SIGN_CONVENTION
    for k, name in enumerate(PARAMETER_NAMES):
        entry = document['parameters'][name]
        assert set(entry) == {'value', 'sigma', 'observable'}
        assert entry['observable'] is True
        assert entry['value'] == pytest.approx(estimate.state[k], rel=1e-12)
        assert entry['sigma'] == pytest.approx(estimate.sigma[k], rel=1e-12)
    assert document['verdict']['overall'] == 'pass'
    assert document['correction']['equation'] == 'a = M^-1 (z + beta)'
    assert document['observability']['rank'] == 12
    errors = document['simulation']['error']
    assert all(abs(errors[n]['error_over_sigma']) < 3 for n in PARAMETER_NAMES)
    # Read back: same numbers, and the correction undoes the sensor errors.
    again = read_calibration(path)
    np.testing.assert_allclose(state_from_calibration(again), estimate.state, rtol=1e-12)
    a = np.array([[3.0, -40.0, 9.8], [100.0, 20.0, -9.8]])
    z = apply_errors(default_run.truth, a)
    corrected = correct_reading(state_from_calibration(again), z)
    np.testing.assert_allclose(corrected, a, atol=0.01)
    np.testing.assert_allclose((z + again.correction.beta_mps2) @ again.correction.m_inverse.T, corrected, rtol=1e-9)
    # The contract's parameters: block is also what a --truth file looks like.
    np.testing.assert_allclose(state_from_mapping(document['parameters'], source='x'), estimate.state)


def test_unobservable_parameters_are_null(tmp_path, thesis_plan, adis_spec):
    run = synthetic_run(thesis_plan, seed=2)
    _, result = calibrate(run, adis_spec)
    path = write_calibration(result, tmp_path / 'calibration.yaml')
    document = yaml.safe_load(path.read_text())
    for name in PARAMETER_NAMES:
        assert document['parameters'][name] == {'value': None, 'sigma': None, 'observable': False}
        assert document['simulation']['error'][name] == {'error': None, 'error_over_sigma': None}
        assert document['simulation']['truth'][name] is not None
    assert document['correction'] is None and 'correction_note' in document
    assert document['verdict']['overall'] == 'not_observable'
    assert document['observability']['rank'] == 9
    assert len(document['observability']['unobservable_directions']) == 3
    assert any('rank 12' in line for line in document['observability']['advice'])
    again = read_calibration(path)
    assert not again.all_observable and again.correction is None
    assert all(p.value is None and p.sigma is None for p in again.parameters)
    with pytest.raises(ParameterFileError):
        state_from_calibration(again)


def test_read_rejects_a_number_for_an_unobservable_parameter(tmp_path, thesis_plan, adis_spec):
    _, result = calibrate(synthetic_run(thesis_plan, seed=2), adis_spec)
    path = write_calibration(result, tmp_path / 'calibration.yaml')
    document = yaml.safe_load(path.read_text())
    document['parameters']['bias_x']['value'] = 0.3
    path.write_text(yaml.safe_dump(document))
    with pytest.raises(Exception, match='not observable but carries a number'):
        read_calibration(path)
