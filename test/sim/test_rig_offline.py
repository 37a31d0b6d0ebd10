"""The extended estimate (core.rig_model) on the offline pipeline: the rig's imperfections injected in the
simulator, the cell's own reference fit and calibrate(rig=...)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from calib_rig.core.observability import candidate_mountings
from calib_rig.core.parameters import PARAMETER_NAMES, load_truth
from calib_rig.core.plan import Leg, load_plan, with_extra_leg
from calib_rig.core.results import read_calibration
from calib_rig.core.rig_model import LEVER_ARM_TERMS, TILT_TERMS, load_rig_description
from calib_rig.core.site import Site
from calib_rig.core.spec import load_spec
from calib_rig.sim.config import LeverArmsConfig, load_rig_config
from calib_rig.sim.offline import run_offline
from calib_rig.sim.sensors import imu_noise_sigma_mps2

REPO = Path(__file__).resolve().parents[2]
SEED = 20261215
# A surveyed site: g known to 2e-5 m/s², so the rig's own terms dominate the budget.
SURVEYED = Site(gravity_mps2=9.80665, gravity_uncertainty_mps2=2e-5, how='measured')
# Inside the rig file's ±1 mm lever-arm tolerance (config/rig/cell_rig.yaml).
SMALL_LEVER_ARMS = LeverArmsConfig(x=(0.0008, -0.0005, 0.0003), y=(-0.0004, 0.0007, 0.0006),
                                   z=(0.0005, 0.0002, -0.0009))


@pytest.fixture(scope='module')
def setting():
    return (load_spec(REPO / 'config/sensors/adis16400.yaml'), load_rig_config(REPO / 'config/rig/sim_rig.yaml'),
            load_truth(REPO / 'config/truth/default.yaml'), load_plan(REPO / 'config/plans/default.yaml'),
            load_rig_description())


def _rig(config, *, geometry=None, imu=None):
    return dataclasses.replace(config, geometry=dataclasses.replace(config.geometry, **(geometry or {})),
                               imu=dataclasses.replace(config.imu, **(imu or {})))


@pytest.fixture(scope='module')
def imperfect_default(setting):
    """Default plan; radius 1 mm long, lever arms within tolerance, IMU 2 ms late and its clock 50 ppm fast."""
    spec, config, truth, plan, rig = setting
    rig_config = _rig(config, geometry=dict(radius_error_m=0.001, lever_arms_m=SMALL_LEVER_ARMS),
                      imu=dict(time_offset_s=0.002, clock_error_ppm=50.0))
    return run_offline(plan, config=rig_config, truth=truth, seed=SEED)


def test_the_12_state_model_is_wrong_by_tens_of_sigma_on_an_imperfect_rig(setting, imperfect_default):
    spec, _, truth, plan, _ = setting
    outcome = imperfect_default.calibrate(spec=spec, plan=plan)
    estimate = outcome.estimate
    assert np.max(np.abs((estimate.state - truth.state) / estimate.sigma)) > 20.0
    # Without a rig file calibrate is the 12-state estimate as before: no rig terms, no budget.
    assert outcome.extended is None and outcome.calibration.rig is None and outcome.calibration.uncertainty is None


def test_the_extended_estimate_covers_the_truth_and_says_what_the_plan_cannot_determine(setting, imperfect_default,
                                                                                         tmp_path):
    spec, _, truth, plan, rig = setting
    outcome = imperfect_default.calibrate(spec=spec, plan=plan, rig=rig, site=SURVEYED, out_dir=tmp_path)
    extended = outcome.extended
    assert extended is not None
    # Two mountings with gravity along one line: the radius looks exactly like an anisotropic scale;
    # the lever arms are separable but barely informed, so they are estimated from their tolerance as
    # prior and stay undetermined; the time offset and the clock are determined by the ramps.
    # (The tilt, none here, is determined by the turning table: a once-per-revolution signal.)
    assert set(extended.estimated_rig_terms) == {'time_offset_s', 'clock_error_ppm', *TILT_TERMS, *LEVER_ARM_TERMS}
    assert [n for n in extended.estimated_rig_terms if extended.determined[n]] == ['time_offset_s', 'clock_error_ppm',
                                                                                  *TILT_TERMS]
    type_b = [t.name for t in extended.type_b]
    assert {'radius_error_m', 'gravity_mps2', 'encoder_rate'} <= set(type_b)
    error = outcome.estimate.state - truth.state
    combined = extended.combined_sigma[:12]
    assert np.all(np.abs(error / combined) <= 3.0), error / combined
    # The statistical σ alone does not cover the radius error: the type-B terms are what does.
    assert np.max(np.abs(error / extended.statistical_sigma[:12])) > 5.0
    document = yaml.safe_load((tmp_path / 'calibration.yaml').read_text())
    rig_doc = document['rig']
    for name in ('time_offset_s', 'clock_error_ppm', *TILT_TERMS):
        entry, sim = rig_doc['parameters'][name], rig_doc['simulation'][name]
        assert entry['observable'] and abs(sim['error_over_sigma']) <= 3.0, (name, entry, sim)
    # Undetermined rig terms are said to be so, never a number.
    assert rig_doc['parameters']['radius_error_m'] == {'value': None, 'sigma': None, 'observable': False}
    assert 'radius_error_m' in rig_doc['observability']['not_determined']
    # An estimated but undetermined term has its number, near 0 ± its prior, and is said to be undetermined.
    for name in LEVER_ARM_TERMS:
        entry, sim = rig_doc['parameters'][name], rig_doc['simulation'][name]
        assert entry['observable'] is False and name in rig_doc['observability']['not_determined']
        assert entry['prior_sigma'] == pytest.approx(0.001 / np.sqrt(3))
        assert 0.5 * entry['prior_sigma'] < entry['sigma'] <= entry['prior_sigma']
        assert abs(sim['error_over_combined']) <= 3.0, (name, entry, sim)
    # The 12 keep their contract; σ is the statistical one, the verdict the combined one.
    budget = document['uncertainty']['parameters']
    for name in PARAMETER_NAMES:
        assert document['parameters'][name]['sigma'] == pytest.approx(budget[name]['statistical'])
        assert budget[name]['expanded'] == pytest.approx(2 * budget[name]['combined'])
        parts = [budget[name]['statistical'], *budget[name]['type_b'].values()]
        assert budget[name]['combined'] == pytest.approx(float(np.sqrt(np.sum(np.square(parts)))))
    assert document['uncertainty']['terms']['radius_error_m']['standard_uncertainty'] == pytest.approx(
        0.001 / np.sqrt(3))
    assert document['uncertainty']['terms']['gravity_mps2']['standard_uncertainty'] == 2e-5
    assert 'u_c' in document['verdict']['rule']
    again = read_calibration(tmp_path / 'calibration.yaml')
    assert again.rig == rig_doc and again.uncertainty == document['uncertainty']


def test_the_verdict_judges_the_combined_uncertainty(setting, imperfect_default):
    spec, _, truth, plan, rig = setting
    outcome = imperfect_default.calibrate(spec=spec, plan=plan, rig=rig, site=SURVEYED)
    calibration, extended = outcome.calibration, outcome.extended
    combined = extended.combined_sigma
    limits, nominal = spec.limits(), spec.nominal()
    for k, name in enumerate(PARAMETER_NAMES):
        d = outcome.estimate.state[k] - nominal[k]
        low, high = d - 2 * combined[k], d + 2 * combined[k]
        expected = ('pass' if -limits[k] <= low and high <= limits[k] else
                    'fail' if high < -limits[k] or low > limits[k] else 'inconclusive')
        assert calibration.parameter_verdicts[name]['verdict'] == expected, name


def test_a_block_angle_error_inside_its_tolerance_is_covered_by_the_type_b_budget(setting):
    """The block turned by 0.4 mrad about each axis: indistinguishable from misalignment (docs/rig_imperfections.md)."""
    spec, config, truth, plan, rig = setting
    run = run_offline(plan, config=_rig(config, geometry=dict(block_angle_error_rad=(0.0004, -0.0004, 0.0004))),
                      truth=truth, seed=SEED + 1)
    outcome = run.calibrate(spec=spec, plan=plan, rig=rig, site=SURVEYED)
    extended = outcome.extended
    assert not any(name.startswith('block_angle') for name in extended.estimated_rig_terms)
    error = outcome.estimate.state - truth.state
    misalign = slice(0, 6)
    # (u_A carries the lever arms' priors, so the block's error stands out of it by 3σ, not more.)
    assert np.max(np.abs(error[misalign] / extended.statistical_sigma[misalign])) > 3.0
    assert np.all(np.abs(error / extended.combined_sigma[:12]) <= 3.0), error / extended.combined_sigma[:12]


def _four_legs(plan):
    """The default plan and two more mountings (the observability advice's θ + 90° and inverted + φ + 90°):
    gravity then visits three directions in the sensor frame."""
    candidates = dict(candidate_mountings(plan.legs[0].mounting))
    for name in ('theta + 90°', 'block inverted and sensor turned 90° (psi + 180°, phi + 90°)'):
        plan = with_extra_leg(plan, leg=Leg(name=name, mounting=candidates[name], profile=plan.legs[0].profile))
    return plan


def test_more_gravity_directions_determine_the_radius_error_and_lever_arms(setting):
    spec, config, truth, plan, rig = setting
    four = _four_legs(plan)
    rig_config = _rig(config, geometry=dict(radius_error_m=0.001, lever_arms_m=SMALL_LEVER_ARMS),
                      imu=dict(time_offset_s=0.002))
    run = run_offline(four, config=rig_config, truth=truth, seed=SEED + 2)
    outcome = run.calibrate(spec=spec, plan=four, rig=rig, site=SURVEYED)
    extended = outcome.extended
    assert 'radius_error_m' in extended.estimated_rig_terms
    assert any(name in extended.estimated_rig_terms for name in LEVER_ARM_TERMS)
    error = outcome.estimate.state - truth.state
    assert np.all(np.abs(error / extended.combined_sigma[:12]) <= 3.0), error / extended.combined_sigma[:12]
    for name, sim in outcome.calibration.rig['simulation'].items():
        if sim['error'] is not None:
            assert abs(sim['error_over_combined']) <= 3.0, (name, sim)


def test_report_md_carries_the_budget_per_parameter_and_the_certificate_uses_u_c(setting, imperfect_default,
                                                                                  tmp_path):
    from calib_rig.core.cell_config import build_cell_config
    from calib_rig.core.certificate import certificate_markdown

    spec, _, _, plan, rig = setting
    outcome = imperfect_default.calibrate(spec=spec, plan=plan, rig=rig, site=SURVEYED, out_dir=tmp_path)
    report = (tmp_path / 'report.md').read_text()
    document = yaml.safe_load((tmp_path / 'calibration.yaml').read_text())
    budget = document['uncertainty']
    assert '## Uncertainty budget' in report and '## Rig terms' in report
    table = report.split('## Uncertainty budget')[1].split('Type-B input quantities')[0]
    rows = {line.split('|')[1].strip(): [c.strip().strip('*') for c in line.split('|')[2:-1]]
            for line in table.splitlines() if line.startswith('| ') and not line.startswith('| contribution')}
    # One row per contribution: statistical, every type-B term, combined, expanded; one column per parameter.
    assert list(rows) == ['statistical u_A', *budget['terms'], '**combined u_c**', '**expanded U (k = 2)**']
    for k, name in enumerate(PARAMETER_NAMES):
        assert float(rows['statistical u_A'][k]) == pytest.approx(budget['parameters'][name]['statistical'], rel=0.06)
        assert float(rows['radius_error_m'][k]) == pytest.approx(budget['parameters'][name]['type_b']['radius_error_m'],
                                                                 rel=0.06, abs=1e-12)
        assert float(rows['**expanded U (k = 2)**'][k]) == pytest.approx(budget['parameters'][name]['expanded'],
                                                                          rel=0.06)
    assert '| time_offset_s | s |' in report
    config = build_cell_config(plan_file=REPO / 'config/plans/default.yaml',
                               sensor_spec_file=REPO / 'config/sensors/adis16400.yaml',
                               params_file=REPO / 'config/cell.yaml', simulated=True,
                               truth_file=REPO / 'config/truth/default.yaml')
    certificate = certificate_markdown(calibration=document, config=config, operator='t', software_version='0',
                                       sensor_identity='sim')
    line = next(row for row in certificate.splitlines() if row.startswith('| scale_x |'))
    expanded = float(line.split('|')[4])
    assert expanded == pytest.approx(budget['parameters']['scale_x']['expanded'], rel=0.01)
    assert outcome.calibration.uncertainty == budget


def test_alpha_omega_and_the_reference_rate_taken_from_the_pairs_match_the_simulated_truth(setting):
    """The Jacobians read α = f₁/r and ω² = f₂/r off the reference (f = Tᵀ a_ref) and difference a_ref over the
    stamps for ȧ: against the perfect rig's true input, away from the ramps' corners (the fit's window)."""
    from calib_rig.core.rig_model import reference_rate_mps3

    spec, config, truth, plan, rig = setting
    run = run_offline(plan, config=config, truth=truth, seed=SEED + 3)
    samples = run.samples
    transforms = np.array([leg.transform() for leg in plan.legs])[samples.leg_index]
    f_ref = np.einsum('nji,nj->ni', transforms, samples.reference_mps2)
    f_true = np.einsum('nji,nj->ni', transforms, run.true_input_mps2)
    alpha_ref, alpha_true = f_ref[:, 0] / plan.radius_m, f_true[:, 0] / plan.radius_m
    omega_sq_ref, omega_sq_true = f_ref[:, 1] / plan.radius_m, f_true[:, 1] / plan.radius_m
    t = samples.stamp_ns * 1e-9
    rate_ref = reference_rate_mps3(t, samples.reference_mps2, samples.leg_index)
    rate_true = reference_rate_mps3(t, run.true_input_mps2, samples.leg_index)
    # Away from where the table's α changes (the speed loop rounds the ramps' corners; the fit's window
    # lags there): |dα/dt| of the truth below 0.2 rad/s³, more than 90 % of the run.
    clean = np.abs(np.gradient(alpha_true, t)) < 0.2
    assert np.count_nonzero(clean) > 0.9 * len(t)
    # α: the encoder's 19-bit steps through the fit leave noise of a few 0.01 rad/s², no bias.
    alpha_error = (alpha_ref - alpha_true)[clean]
    assert abs(float(np.mean(alpha_error))) < 2e-3 and np.percentile(np.abs(alpha_error), 99) < 0.05
    assert np.max(np.abs(omega_sq_ref - omega_sq_true)[clean]) < 1e-4 * np.max(omega_sq_true)
    # ȧ: differencing the fit adds noise (~12 % rms of the signal at 200 Hz, ~27 % at 819.2 Hz: adjacent
    # pairs are closer) but no scale error: the time offset's column is right on average, and its noise
    # times the largest τ the rig file allows is a tenth of the sensor's noise or less.
    slope = float(np.sum(rate_ref[clean] * rate_true[clean]) / np.sum(rate_true[clean] ** 2))
    assert abs(slope - 1.0) < 0.01, slope
    rate_noise_mps3 = float(np.sqrt(np.mean((rate_ref - rate_true)[clean] ** 2)))
    sensor_sigma_mps2 = imu_noise_sigma_mps2(truth)
    assert rate_noise_mps3 * rig.half_width['time_offset_s'] < 0.1 * sensor_sigma_mps2, rate_noise_mps3


def test_a_tilted_spin_axis_is_estimated_from_the_turning_table(setting):
    """The thesis's 0.0015 rad tilt: at rest it is a bias, turning a once-per-revolution signal, which
    determines it; the sensor's 12 stay covered."""
    spec, config, truth, plan, rig = setting
    run = run_offline(plan, config=_rig(config, geometry=dict(tilt_rad=0.0015, tilt_azimuth_rad=0.7)),
                      truth=truth, seed=SEED + 3)
    outcome = run.calibrate(spec=spec, plan=plan, rig=rig, site=SURVEYED)
    extended = outcome.extended
    assert all(extended.determined[name] for name in TILT_TERMS)
    for name, sim in outcome.calibration.rig['simulation'].items():
        if name in TILT_TERMS:
            assert abs(sim['error_over_sigma']) <= 3.0, (name, sim)
    tilt = math.hypot(*(extended.state[extended.names.index(n)] for n in TILT_TERMS))
    assert tilt == pytest.approx(0.0015, abs=3 * max(extended.statistical_sigma[extended.names.index(n)]
                                                     for n in TILT_TERMS))
    error = outcome.estimate.state - truth.state
    assert np.all(np.abs(error / extended.combined_sigma[:12]) <= 3.0), error / extended.combined_sigma[:12]


def test_the_time_offset_is_iterated_where_one_linearisation_misses_a_tenth_of_it(setting, monkeypatch):
    """The encoder fit smooths the profile's corners the sensor sees sharp (core.rig_model, time_offset_s):
    linearised once about 0 the offset comes out short; re-reading the reference at the estimated true
    times finds it. Noiseless, only the offset injected, the runner's default plan."""
    import calib_rig.core.calibration as calibration

    spec, config, _, _, rig = setting
    plan = load_plan(REPO / 'config/plans/rig_fast.yaml')
    tau_s = 0.005
    run = run_offline(plan, config=_rig(config, imu=dict(time_offset_s=tau_s, sample_rate_hz=200.0)),
                      truth=load_truth(REPO / 'config/truth/noiseless.yaml'), seed=SEED)
    iterated = run.calibrate(spec=spec, plan=plan, rig=rig, site=SURVEYED).calibration.rig
    assert iterated['timing_passes'] > 1
    assert abs(iterated['simulation']['time_offset_s']['error']) < 0.005 * tau_s, iterated['simulation']
    monkeypatch.setattr(calibration, 'TIMING_MAX_PASSES', 1)
    once = run.calibrate(spec=spec, plan=plan, rig=rig, site=SURVEYED).calibration.rig
    assert once['timing_passes'] == 1
    assert once['simulation']['time_offset_s']['error'] < -0.05 * tau_s, once['simulation']
