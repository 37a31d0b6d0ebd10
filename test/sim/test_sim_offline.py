"""The offline pipeline (calib_rig.sim.offline): the simulated rig, the real reference fit, calibrate()."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from calib_rig.core.crb import predict
from calib_rig.core.parameters import N_PARAMETERS, load_truth
from calib_rig.core.plan import load_plan
from calib_rig.core.spec import load_spec
from calib_rig.sim.config import load_rig_config
from calib_rig.sim.offline import ReferenceCache, run_offline

REPO = Path(__file__).resolve().parents[2]
SEED = 20260508


@pytest.fixture(scope='module')
def setting():
    spec = load_spec(REPO / 'config/sensors/adis16400.yaml')
    config = load_rig_config(REPO / 'config/rig/sim_rig.yaml')
    truth = load_truth(REPO / 'config/truth/default.yaml')

    def plan(name):
        return load_plan(REPO / f'config/plans/{name}.yaml')
    return spec, config, truth, plan


def test_the_offline_run_executes_the_plan_as_the_motor_command_node_does(setting):
    """The motor states of an offline run come from core.plan_runner.PlanRunner, the node's state machine."""
    spec, config, truth, plan = setting
    short = plan('short')
    run = run_offline(short, config=config, truth=truth, seed=SEED)
    states = [(state, leg) for _, state, leg in run.motor_states]
    assert states == [(0, 0), (2, 0), (1, 0), (2, 1), (1, 1), (3, 1), (3, 1)]   # idle, remount, run, ..., done
    # The first leg starts after the node's start delay and settle (config/cell.yaml), on its 20 ms ticks.
    start_s = run.leg_windows_s[0][0]
    assert 2.5 <= start_s <= 2.7 and abs(start_s / 0.02 - round(start_s / 0.02)) < 1e-6
    # Each leg runs its profile and ends once the table is at rest again.
    for (t0, t1), leg in zip(run.leg_windows_s, short.legs):
        assert leg.duration_s <= t1 - t0 <= leg.duration_s + 1.5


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
    assert run.data_time_s == pytest.approx(sum(leg.duration_s for leg in short.legs), abs=1.0)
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


def test_a_single_axis_plan_also_writes_the_thesis_lines_to_the_run_folder(setting, tmp_path):
    """config/plans/single_axis_x.yaml (single_axis: x): the eq. 2.6–2.10 lines, from the run's own holds."""
    spec, config, truth, plan = setting
    single = plan('single_axis_x')
    assert single.single_axis == 'x'
    outcome = run_offline(single, config=config, truth=truth, seed=SEED).calibrate(spec=spec, plan=single,
                                                                                    out_dir=tmp_path)
    document = yaml.safe_load((tmp_path / 'single_axis.yaml').read_text())
    assert document['radial_axis'] == 'x' and outcome.single_axis is not None
    for name in ('scale_x', 'misalign_yx', 'misalign_zx'):
        entry = document['parameters'][name]
        assert abs(entry['value'] - truth.value(name)) < 4 * entry['sigma'], (name, entry)
