"""python -m calib_rig.export: each format read back and re-applied gives what core.correction gives."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from calib_rig.core.cell_config import Ports, Sampling, build_cell_config
from calib_rig.core.correction import correct, correct_with_covariance, load_correction
from calib_rig.core.parameters import PARAMETER_NAMES
from calib_rig.core.spec import load_spec
from calib_rig.export import apply_imu_calib, export, main

REPO = Path(__file__).resolve().parents[1]
COMPLETE = REPO / 'test' / 'data' / 'two_legs' / 'live_calibration.yaml'
SINGLE_MOUNTING = REPO / 'test' / 'data' / 'single_mounting' / 'live_calibration.yaml'
SPEC = REPO / 'config' / 'sensors' / 'adis16400.yaml'
RAW = np.array([[-4.2, -3.8, 7.9], [15.0, -9.0, 24.0], [0.3, 9.6, -1.1]])   # m/s², raw readings z


def test_imu_calib_round_trip_sm_is_m_inverse_and_bias_is_minus_m_inverse_beta(tmp_path):
    out = tmp_path / 'accel_calib.yaml'
    run = subprocess.run([sys.executable, '-m', 'calib_rig.export', str(COMPLETE), '--format', 'imu_calib',
                          '--out', str(out)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    document = yaml.safe_load(out.read_text())
    assert set(document) == {'SM', 'bias'} and len(document['SM']) == 9 and len(document['bias']) == 3
    sm = np.array(document['SM']).reshape(3, 3)        # imu_calib reads SM_(i/3, i%3) = SM[i]: row by row
    bias = np.array(document['bias'])
    correction = load_correction(COMPLETE)
    assert np.max(np.abs(apply_imu_calib(sm, bias, RAW) - correct(correction, RAW))) < 1e-12
    assert np.array_equal(sm, correction.m_inverse)
    assert np.max(np.abs(bias + correction.m_inverse @ correction.beta_mps2)) < 1e-15
    # Their bias is subtracted after SM: −β (our bias in raw units) in its place would be off by (I − M⁻¹) β.
    naive = apply_imu_calib(sm, -correction.beta_mps2, RAW)
    assert np.max(np.abs(naive - correct(correction, RAW))) > 5e-4


def _kalibr(text: str) -> dict:
    return yaml.safe_load(text)


def test_kalibr_noise_round_trips_to_the_per_sample_sigma_the_correction_uses():
    correction = load_correction(COMPLETE)
    document = _kalibr(export(COMPLETE, 'kalibr', rate_hz=50.0, spec_file=str(SPEC)))
    assert set(document) == {'accelerometer_noise_density', 'accelerometer_random_walk', 'gyroscope_noise_density',
                             'gyroscope_random_walk', 'rostopic', 'update_rate'}
    assert document['update_rate'] == 50.0 and document['rostopic'] == '/cell/imu/data'
    # Kalibr's discretisation σ_d = density · √update_rate gives back the noise part of core.correction's
    # covariance of a corrected sample (its largest axis), and the spec's per-sample gyro σ.
    noise_only = dataclasses.replace(correction, parameter_covariance=np.zeros((12, 12)))
    _, covariance, _ = correct_with_covariance(noise_only, RAW[0])
    sigma_d = document['accelerometer_noise_density'] * math.sqrt(document['update_rate'])
    assert sigma_d == pytest.approx(float(np.sqrt(np.max(np.diag(covariance)))), rel=1e-12)
    gyro_d = document['gyroscope_noise_density'] * math.sqrt(document['update_rate'])
    assert gyro_d == pytest.approx(load_spec(SPEC).gyro_noise_sigma_rad_s, rel=1e-12)
    # Not measured by one run: null (Kalibr needs > 0, so a person fills it in), unless given.
    assert document['accelerometer_random_walk'] is None and document['gyroscope_random_walk'] is None
    given = _kalibr(export(COMPLETE, 'kalibr', rate_hz=200.0, spec_file=str(SPEC), rostopic='/x/imu/data',
                           accel_random_walk=4e-4, gyro_random_walk=2e-5))
    assert (given['accelerometer_random_walk'], given['gyroscope_random_walk']) == (4e-4, 2e-5)
    assert given['rostopic'] == '/x/imu/data'
    assert given['accelerometer_noise_density'] * math.sqrt(200.0) == pytest.approx(sigma_d, rel=1e-12)


def test_kalibr_takes_rate_and_spec_from_the_run_folder(tmp_path):
    run = tmp_path / 'run'
    run.mkdir()
    shutil.copy(COMPLETE, run / 'calibration.yaml')
    cell = build_cell_config(plan_file=REPO / 'test' / 'data' / 'plans' / 'fixture_two_legs.yaml',
                             sensor_spec_file=SPEC, params_file=REPO / 'config' / 'cell.yaml',
                             truth_file=REPO / 'config' / 'truth' / 'default.yaml', simulated=True, run_id='export')
    cell = cell.with_devices(sampling=Sampling(imu_rate_hz=50.0, encoder_sample_period_s=0.002),
                             ports=Ports(motor='none:motor', encoder='none:encoder', imu='none:imu'))
    (run / 'cell_config.yaml').write_text(cell.to_yaml())
    from_folder = _kalibr(export(run / 'calibration.yaml', 'kalibr'))
    explicit = _kalibr(export(COMPLETE, 'kalibr', rate_hz=50.0, spec_file=str(SPEC)))
    assert from_folder == explicit


def test_json_round_trip_parameters_sigma_and_correction(tmp_path, capsys):
    assert main([str(COMPLETE), '--format', 'json']) == 0
    document = json.loads(capsys.readouterr().out)
    correction = load_correction(COMPLETE)
    assert document['equation'] == 'a = M^-1 (z + beta)'
    assert [document['parameters'][n]['value'] for n in PARAMETER_NAMES] == correction.state.tolist()
    assert [document['parameters'][n]['sigma'] for n in PARAMETER_NAMES] == correction.sigma.tolist()
    assert document['parameters']['bias_x']['unit'] == 'm/s^2'
    assert document['parameter_covariance']['source'] == 'diagonal'
    assert np.array_equal(document['parameter_covariance']['matrix'], correction.parameter_covariance)
    assert document['noise_sigma_mps2'] == correction.noise_sigma_mps2.tolist()
    c = document['correction']
    beta = np.array(c['beta_mps2'])
    from_inverse = (RAW + beta) @ np.array(c['M_inverse']).T
    from_solve = np.linalg.solve(np.array(c['M']), (RAW + beta).T).T
    for corrected in (from_inverse, from_solve):
        assert np.max(np.abs(corrected - correct(correction, RAW))) < 1e-12


def test_refusals_are_one_line_and_exit_1(tmp_path, capsys):
    for argv, expected in (([str(SINGLE_MOUNTING), '--format', 'json'], 'does not determine any of the 12'),
                           ([str(COMPLETE), '--format', 'kalibr'], '--rate-hz'),
                           ([str(COMPLETE), '--format', 'kalibr', '--rate-hz', '50'], '--sensor-spec'),
                           ([str(COMPLETE), '--format', 'kalibr', '--rate-hz', '50', '--sensor-spec', str(SPEC),
                             '--accel-random-walk', '0'], 'needs a finite value > 0'),
                           ([str(tmp_path / 'missing.yaml'), '--format', 'imu_calib'], 'not found')):
        status = main(argv)
        out, err = capsys.readouterr()
        assert status == 1 and out == '', (argv, out)
        assert err.count('\n') == 1 and expected in err, (argv, err)
