"""The offline pipeline (calib_rig.sim.offline): the simulated rig, the real reference fit, calibrate()."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calib_rig.core.crb import predict
from calib_rig.core.parameters import N_PARAMETERS, load_truth
from calib_rig.core.plan import load_plan_for_sensor
from calib_rig.core.spec import load_spec
from calib_rig.devices.motor_protocol import MotorCommandKind
from calib_rig.sim.config import load_rig_config
from calib_rig.sim.offline import ReferenceCache, leg_schedule, run_offline

REPO = Path(__file__).resolve().parents[2]
SEED = 20260508


@pytest.fixture(scope='module')
def setting():
    spec = load_spec(REPO / 'config/sensors/adis16400.yaml')
    config = load_rig_config(REPO / 'config/rig/sim_rig.yaml')
    truth = load_truth(REPO / 'config/truth/default.yaml')

    def plan(name):
        return load_plan_for_sensor(REPO / f'config/plans/{name}.yaml', sensor_range_mps2=spec.range_mps2,
                                    table_rating_rad_s=config.motor.table_rating_rad_s, max_alpha_rad_s2=1.2)
    return spec, config, truth, plan


def test_leg_schedule_is_what_the_motor_command_node_sends(setting):
    *_, plan = setting
    leg = plan('short').legs[0]   # hold 2 s, ramp to 7 at 1, ramp to 0 at 1, hold 1 s
    schedule = leg_schedule(leg, start_s=10.0)
    assert [(t, c.kind, c.value) for t, c in schedule] == [
        (10.0, MotorCommandKind.SET_SPEED, 0.0),
        (12.0, MotorCommandKind.SET_RAMP, 1.0), (12.0, MotorCommandKind.SET_SPEED, 7.0),
        (19.0, MotorCommandKind.SET_RAMP, 1.0), (19.0, MotorCommandKind.SET_SPEED, 0.0),
        (26.0, MotorCommandKind.SET_SPEED, 0.0),
        (27.0, MotorCommandKind.STOP, 0.0)]


def test_short_plan_one_seed_is_rank_12_and_every_error_within_4_sigma(setting):
    spec, config, truth, plan = setting
    short = plan('short')
    cache = ReferenceCache()
    run = run_offline(short, config=config, truth=truth, seed=SEED, cache=cache)
    outcome = run.calibrate(spec=spec, plan=short)
    calibration, estimate = outcome.calibration, outcome.estimate
    assert calibration.observability['rank'] == N_PARAMETERS
    assert all(p.observable for p in calibration.parameters)
    error_over_sigma = (estimate.state - truth.state) / estimate.sigma
    assert np.all(np.abs(error_over_sigma) <= 4.0), error_over_sigma
    # Every IMU sample inside a leg got a reference; the real run pairs what the idealised plan samples.
    assert run.skipped == {'encoder_gap': 0, 'not_ready': 0}
    n_ideal = predict(short, rate_hz=config.imu.sample_rate_hz, noise_sigma_mps2=1.0).n_samples
    assert abs(len(run.samples) - n_ideal) <= 0.02 * n_ideal
    assert run.data_time_s == pytest.approx(short.duration_s - short.remount_s, abs=1.0)
    # The static holds measure the noise the truth injects (σ = 0.113 m/s²), to a few per cent.
    assert np.allclose(estimate.noise_sigma_mps2, 0.0049 * np.sqrt(1.6 * 330.0), rtol=0.1)
    # The encoder fit is deterministic; a second seed reuses it and pairs exactly as a fresh fit would.
    again = run_offline(short, config=config, truth=truth, seed=SEED + 1, cache=cache)
    fresh = run_offline(short, config=config, truth=truth, seed=SEED + 1)
    assert cache.hits == 1
    for field in ('stamp_ns', 'measured_mps2', 'reference_mps2', 'table_omega_rad_s', 'leg_index'):
        assert np.array_equal(getattr(again.samples, field), getattr(fresh.samples, field)), field


def test_thesis_single_mounting_reports_the_undetermined_parameters_as_not_observable(setting):
    spec, config, truth, plan = setting
    thesis = plan('thesis_single_mounting')
    run = run_offline(thesis, config=config, truth=truth, seed=SEED)
    calibration = run.calibrate(spec=spec, plan=thesis).calibration
    obs = calibration.observability
    assert obs['rank'] == 9 and len(obs['unobservable_directions']) == 3
    undetermined = set(obs['undetermined_parameters'])
    assert undetermined  # each axis's misalignments, scale and bias share its unobservable direction
    for p in calibration.parameters:
        if p.name in undetermined:
            assert not p.observable and p.value is None and p.sigma is None, p
    assert calibration.verdict == 'not_observable' and calibration.correction is None
