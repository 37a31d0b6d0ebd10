"""core.correction: a = M⁻¹ (z + β) from a calibration.yaml, and its propagated covariance."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from calib_rig.core.correction import (
    COVARIANCE_DIAGONAL,
    COVARIANCE_FULL,
    NOISE_FROM_CALIBRATION,
    NOISE_FROM_MESSAGE,
    NOISE_NONE,
    correct,
    correct_with_covariance,
    correction_from_mapping,
    load_correction,
    parameter_covariance_mapping,
    parameter_jacobian,
    parse_correction,
)
from calib_rig.core.error_model import apply_errors, correct_reading, scale_misalignment_matrix
from calib_rig.core.errors import ParameterFileError
from calib_rig.core.parameters import BIAS_SLICE, PARAMETER_NAMES, STANDARD_GRAVITY_MPS2, load_truth
from calib_rig.core.results import FORMAT

REPO = Path(__file__).resolve().parents[2]
COMPLETE = REPO / 'test' / 'data' / 'two_legs' / 'live_calibration.yaml'       # rank 12, all observable
SINGLE_MOUNTING = REPO / 'test' / 'data' / 'single_mounting' / 'live_calibration.yaml'   # rank 9: none determined
TRUTH = load_truth(REPO / 'config' / 'truth' / 'default.yaml').state


def document_of(state, sigma, *, noise=None, covariance=None) -> dict:
    """A calibration.yaml document (the fields the correction reads) for a state."""
    m = scale_misalignment_matrix(np.asarray(state))
    document = {'format': FORMAT, 'sensor': 'test',
                'parameters': {name: {'value': float(state[k]), 'sigma': float(sigma[k]), 'observable': True}
                               for k, name in enumerate(PARAMETER_NAMES)},
                'correction': {'equation': 'a = M^-1 (z + beta)', 'M': m.tolist(),
                               'M_inverse': np.linalg.inv(m).tolist(),
                               'beta_mps2': np.asarray(state)[BIAS_SLICE].tolist()}}
    if noise is not None:
        document['estimator'] = {'noise_sigma_mps2': list(noise)}
    if covariance is not None:
        document['covariance'] = {'order': list(PARAMETER_NAMES), 'matrix': np.asarray(covariance).tolist()}
    return document


def inputs(n: int, seed: int) -> np.ndarray:
    """Specific forces the cell sees: gravity in any direction plus up to ~2 g of table acceleration."""
    rng = np.random.default_rng(seed)
    directions = rng.normal(size=(n, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return STANDARD_GRAVITY_MPS2 * directions + rng.uniform(-20.0, 20.0, size=(n, 3))


def test_round_trip_truth_to_raw_to_corrected_is_the_input_to_1e_12():
    correction = correction_from_mapping(document_of(TRUTH, np.full(12, 1e-4)))
    a = inputs(1000, seed=1)
    z = apply_errors(TRUTH, a)
    corrected = correct(correction, z)
    assert np.max(np.abs(corrected - a)) < 1e-12
    assert np.max(np.abs(corrected - correct_reading(TRUTH, z))) < 1e-12
    one = correct(correction, z[0])
    assert one.shape == (3,) and np.max(np.abs(one - a[0])) < 1e-12
    a_cov, cov, _ = correct_with_covariance(correction, z)
    assert np.max(np.abs(a_cov - a)) < 1e-12 and cov.shape == (1000, 3, 3)


def test_the_cells_calibration_file_loads_with_its_noise_and_a_diagonal_covariance():
    correction = load_correction(COMPLETE)
    document = yaml.safe_load(COMPLETE.read_text())
    values = [document['parameters'][n]['value'] for n in PARAMETER_NAMES]
    sigmas = [document['parameters'][n]['sigma'] for n in PARAMETER_NAMES]
    assert correction.state.tolist() == values and correction.sigma.tolist() == pytest.approx(sigmas, rel=1e-15)
    assert correction.covariance_source == COVARIANCE_DIAGONAL   # a calibration.yaml carries sigmas only
    assert np.count_nonzero(correction.parameter_covariance - np.diag(np.diag(correction.parameter_covariance))) == 0
    assert correction.noise_sigma_mps2.tolist() == document['estimator']['noise_sigma_mps2']
    assert correction.measurement_noise_source == NOISE_FROM_CALIBRATION
    assert np.allclose(correction.m_inverse, document['correction']['M_inverse'], rtol=0, atol=1e-15)
    assert correction.sensor == 'ADIS16400'
    assert parse_correction(COMPLETE.read_text(), source='copy').state.tolist() == values


def test_parameter_jacobian_equals_a_central_finite_difference():
    correction = correction_from_mapping(document_of(TRUTH, np.full(12, 1e-4)))
    z = apply_errors(TRUTH, inputs(5, seed=2))
    analytic = parameter_jacobian(correction, correct(correction, z))
    assert analytic.shape == (5, 3, 12)
    numeric = np.zeros_like(analytic)
    step = 1e-6
    for k in range(12):
        up, down = TRUTH.copy(), TRUTH.copy()
        up[k] += step
        down[k] -= step
        numeric[:, :, k] = (correct_reading(up, z) - correct_reading(down, z)) / (2 * step)
    assert np.max(np.abs(analytic - numeric)) < 1e-7 * np.max(np.abs(analytic))
    # The bias columns are +M⁻¹: a reading's bias error passes through the inverse matrix.
    assert np.allclose(analytic[0][:, BIAS_SLICE], np.linalg.inv(scale_misalignment_matrix(TRUTH)), atol=1e-15)


def _monte_carlo(state, parameter_covariance, noise_covariance, z0, n: int, seed: int) -> np.ndarray:
    """Sample covariance of M(θ)⁻¹ (z + β(θ)) over θ ~ N(state, Σθ), z ~ N(z0, Σz)."""
    rng = np.random.default_rng(seed)
    thetas = rng.multivariate_normal(state, parameter_covariance, size=n, method='eigh')
    z = rng.multivariate_normal(z0, noise_covariance, size=n, method='eigh') if np.any(noise_covariance) \
        else np.tile(z0, (n, 1))
    m = np.stack([thetas[:, [6, 0, 1]], thetas[:, [2, 7, 3]], thetas[:, [4, 5, 8]]], axis=1)   # (n, 3, 3)
    a = np.linalg.solve(m, (z + thetas[:, 9:12])[:, :, np.newaxis])[:, :, 0]
    return np.cov(a, rowvar=False)


def _random_full_covariance(sigma, seed: int) -> np.ndarray:
    """A covariance with these sigmas and strong correlations (up to ±0.9)."""
    rng = np.random.default_rng(seed)
    g = rng.normal(size=(12, 12))
    c = g @ g.T + 0.2 * np.eye(12)
    d = np.sqrt(np.diag(c))
    correlation = c / np.outer(d, d)
    return correlation * np.outer(sigma, sigma)


@pytest.mark.parametrize('case', ['parameters only', 'noise only', 'both, diagonal', 'both, full'])
def test_propagated_covariance_matches_a_seeded_monte_carlo_within_5_percent(case):
    document = yaml.safe_load(COMPLETE.read_text())
    sigma = np.array([document['parameters'][n]['sigma'] for n in PARAMETER_NAMES]) * 10.0   # σθ × 10: visible
    noise = np.array(document['estimator']['noise_sigma_mps2'])
    full = _random_full_covariance(sigma, seed=5) if case == 'both, full' else None
    noise_given = None if case == 'parameters only' else noise
    state = np.array([document['parameters'][n]['value'] for n in PARAMETER_NAMES])
    parameter_sigma = np.zeros(12) if case == 'noise only' else sigma
    doc = document_of(state, parameter_sigma, noise=noise_given, covariance=full)
    correction = correction_from_mapping(doc)
    assert correction.covariance_source == (COVARIANCE_FULL if full is not None else COVARIANCE_DIAGONAL)
    noise_covariance = np.diag(noise ** 2) if noise_given is not None else np.zeros((3, 3))
    for z0 in (np.array([-4.2, -3.8, 7.9]), np.array([15.0, -9.0, 24.0])):   # at rest; spinning
        _, propagated, source = correct_with_covariance(correction, z0)
        assert source == (NOISE_FROM_CALIBRATION if noise_given is not None else NOISE_NONE)
        sampled = _monte_carlo(state, correction.parameter_covariance, noise_covariance, z0, n=200_000, seed=11)
        scale = np.sqrt(np.outer(np.diag(propagated), np.diag(propagated)))
        assert np.diag(sampled) == pytest.approx(np.diag(propagated), rel=0.05), case
        assert np.max(np.abs(sampled - propagated) / scale) < 0.05, case


def test_a_full_covariance_changes_the_result_and_the_diagonal_is_said_to_be_one():
    document = yaml.safe_load(COMPLETE.read_text())
    diagonal = correction_from_mapping(document)
    full_matrix = _random_full_covariance(diagonal.sigma, seed=3)
    full = correction_from_mapping({**document, 'covariance': {'order': list(PARAMETER_NAMES),
                                                                'matrix': full_matrix.tolist()}})
    assert (diagonal.covariance_source, full.covariance_source) == (COVARIANCE_DIAGONAL, COVARIANCE_FULL)
    assert np.allclose(full.parameter_covariance, full_matrix, rtol=0, atol=0)
    assert parameter_covariance_mapping(full)['matrix'] == full_matrix.tolist()
    z = np.array([15.0, -9.0, 24.0])
    _, c_diag, _ = correct_with_covariance(diagonal, z)
    _, c_full, _ = correct_with_covariance(full, z)
    assert not np.allclose(c_diag, c_full, rtol=0.01, atol=0)


def test_measurement_noise_comes_from_the_message_only_when_the_file_has_none():
    document = yaml.safe_load(COMPLETE.read_text())
    del document['estimator']
    correction = correction_from_mapping(document)
    assert correction.noise_sigma_mps2 is None and correction.measurement_noise_source == NOISE_FROM_MESSAGE
    z = np.array([-4.2, -3.8, 7.9])
    message = [0.02, 0, 0, 0, 0.03, 0, 0, 0, 0.04]
    _, with_message, source = correct_with_covariance(correction, z, message)
    _, without, none = correct_with_covariance(correction, z)
    m_inv = correction.m_inverse
    assert (source, none) == (NOISE_FROM_MESSAGE, NOISE_NONE)
    assert np.allclose(with_message - without, m_inv @ np.diag([0.02, 0.03, 0.04]) @ m_inv.T, rtol=1e-12, atol=0)
    # REP-145: covariance[0] = -1 means "not given", all zeros "unknown": no noise then.
    for absent in ([-1.0] + [0.0] * 8, [0.0] * 9):
        assert correct_with_covariance(correction, z, absent)[2] == NOISE_NONE
    # The file's measured σ wins over the message's.
    _, c, source = correct_with_covariance(load_correction(COMPLETE), z, message)
    assert source == NOISE_FROM_CALIBRATION


def test_refuses_a_calibration_that_does_not_determine_every_parameter_naming_them(tmp_path):
    with pytest.raises(ParameterFileError, match='any of the 12 parameters') as refused:
        load_correction(SINGLE_MOUNTING)
    assert str(SINGLE_MOUNTING) in str(refused.value) and '\n' not in str(refused.value)
    document = yaml.safe_load(COMPLETE.read_text())
    for name in ('misalign_zy', 'bias_x'):
        document['parameters'][name] = {'value': None, 'sigma': None, 'observable': False}
    path = tmp_path / 'partial.yaml'
    path.write_text(yaml.safe_dump(document))
    with pytest.raises(ParameterFileError) as refused:
        load_correction(path)
    message = str(refused.value)
    assert '2 of the 12 parameters: misalign_zy, bias_x (observable: false)' in message and str(path) in message


def _broken(change):
    document = yaml.safe_load(COMPLETE.read_text())
    change(document)
    return document


MALFORMED = {
    'wrong format': (lambda d: d.update(format='something/2'), 'format is'),
    'no parameters': (lambda d: d.pop('parameters'), 'parameters must be a mapping'),
    'missing parameter': (lambda d: d['parameters'].pop('scale_y'), 'missing scale_y'),
    'unknown parameter': (lambda d: d['parameters'].update(scale_w={'value': 1, 'sigma': 0, 'observable': True}),
                          'unknown scale_w'),
    'value not a number': (lambda d: d['parameters']['bias_z'].update(value='0.3'), 'parameters.bias_z.value'),
    'value NaN': (lambda d: d['parameters']['bias_z'].update(value=float('nan')), 'parameters.bias_z.value'),
    'observable missing': (lambda d: d['parameters']['scale_x'].pop('observable'), 'parameters.scale_x must be'),
    'negative sigma': (lambda d: d['parameters']['scale_x'].update(sigma=-1e-4), 'scale_x.sigma is negative'),
    'entry not a mapping': (lambda d: d['parameters'].update(scale_x=1.0), 'parameters.scale_x must be'),
    'correction disagrees': (lambda d: d['correction']['beta_mps2'].__setitem__(0, 0.5), 'correction.beta_mps2'),
    'correction M shape': (lambda d: d['correction'].update(M=[[1, 0, 0]]), 'correction.M'),
    'singular M': (lambda d: [d['parameters'][n].update(value=0.0) for n in PARAMETER_NAMES[:9]]
                   and d.pop('correction'), 'singular'),
    'noise not three': (lambda d: d['estimator'].update(noise_sigma_mps2=[0.1, 0.1]), 'noise_sigma_mps2'),
    'covariance shape': (lambda d: d.update(covariance={'order': list(PARAMETER_NAMES), 'matrix': [[1.0]]}),
                         'covariance.matrix'),
    'covariance order': (lambda d: d.update(covariance={'order': list(reversed(PARAMETER_NAMES)),
                                                        'matrix': np.eye(12).tolist()}), 'covariance.order'),
    'covariance sigmas': (lambda d: d.update(covariance={'order': list(PARAMETER_NAMES),
                                                         'matrix': np.eye(12).tolist()}), 'disagrees with'),
}


@pytest.mark.parametrize('case', sorted(MALFORMED))
def test_refuses_a_malformed_file_with_one_line_naming_the_key(case, tmp_path):
    change, expected = MALFORMED[case]
    path = tmp_path / 'calibration.yaml'
    path.write_text(yaml.safe_dump(_broken(change)))
    with pytest.raises(ParameterFileError) as refused:
        load_correction(path)
    message = str(refused.value)
    assert expected in message and message.startswith(str(path)) and '\n' not in message, message


def test_refuses_what_is_not_a_calibration_file(tmp_path):
    for name, text, expected in (('broken.yaml', 'parameters: [unclosed', 'not valid YAML'),
                                 ('list.yaml', '- 1\n- 2\n', 'not a calibration file'),
                                 ('empty.yaml', '', 'not a calibration file')):
        (tmp_path / name).write_text(text)
        with pytest.raises(ParameterFileError, match=expected) as refused:
            load_correction(tmp_path / name)
        assert '\n' not in str(refused.value)
    with pytest.raises(ParameterFileError, match='not found'):
        load_correction(tmp_path / 'missing.yaml')


def test_documents_are_not_modified():
    document = yaml.safe_load(COMPLETE.read_text())
    before = copy.deepcopy(document)
    correction_from_mapping(document)
    assert document == before
