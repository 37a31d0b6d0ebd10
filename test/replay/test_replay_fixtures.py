"""Re-estimating the committed bags of live runs reproduces what the live estimator wrote, to 1e-9."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from bag_helpers import tree_hash
from calib_rig.bag.reader import BagReader
from calib_rig.core.parameters import PARAMETER_NAMES
from calib_rig.core.results import read_calibration
from calib_rig.replay import AGREEMENT_RTOL, replay
from conftest import DATA, FIXTURES, REPO, expected, fixture_bag

RTOL = 1e-9


def _close(a: float | None, b: float | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return abs(a - b) <= RTOL * abs(b)


@pytest.fixture(scope='module')
def replays(tmp_path_factory):
    """One offline replay per fixture (calibration.yaml only), and the input's hash before and after."""
    out = {}
    for name in FIXTURES:
        before = tree_hash(fixture_bag(name))
        result = replay(fixture_bag(name), out_dir=tmp_path_factory.mktemp(name) / 'out', report=False)
        out[name] = (result, before, tree_hash(fixture_bag(name)))
    return out


def test_each_fixture_replays_to_its_expected_parameters_flags_and_verdict(replays, fixture_name):
    result, before, after = replays[fixture_name]
    want = expected(fixture_name)
    got = read_calibration(result.out_dir / 'calibration.yaml')
    by_name = got.by_name()
    for name in PARAMETER_NAMES:
        p, e = by_name[name], want['parameters'][name]
        assert p.observable == e['observable'], name
        assert _close(p.value, e['value']) and _close(p.sigma, e['sigma']), (name, p, e)
    assert got.verdict == want['verdict']
    assert got.observability['rank'] == want['rank']
    assert got.estimator['n_pairs'] == want['n_pairs'] == result.n_pairs
    assert got.estimator['n_samples_used'] == want['n_samples_used']
    assert np.allclose(got.estimator['noise_sigma_mps2'], want['noise_sigma_mps2'], rtol=RTOL, atol=0)
    assert before == after   # the input bag is never modified


def test_each_fixture_equals_the_live_result_recorded_in_its_bag(replays, fixture_name):
    result, _, _ = replays[fixture_name]
    live = result.live
    assert live is not None and live.agrees, live.line()
    assert live.max_value_rdiff <= AGREEMENT_RTOL and live.max_sigma_rdiff <= AGREEMENT_RTOL
    assert live.live_samples_used == live.replay_samples_used
    # And the live run folder's own calibration.yaml, written by the estimator node.
    live_yaml = read_calibration(DATA / fixture_name / 'live_calibration.yaml').by_name()
    for p in result.outcome.calibration.parameters:
        assert _close(p.value, live_yaml[p.name].value) and _close(p.sigma, live_yaml[p.name].sigma), p.name


def test_the_verdicts_cover_pass_not_observable_and_fail(replays):
    verdicts = {name: replays[name][0].outcome.calibration.verdict for name in FIXTURES}
    assert verdicts['single_mounting'] == 'not_observable'
    assert verdicts['out_of_spec_fail'] == 'fail'
    assert verdicts['two_legs'] in ('pass', 'inconclusive')   # whichever the live run got (expected.yaml)
    single = replays['single_mounting'][0].outcome.calibration
    assert single.observability['rank'] == 9
    assert all(p.value is None and p.sigma is None for p in single.parameters if not p.observable)


def test_the_settings_come_from_the_bag(replays, tmp_path):
    result, _, _ = replays['out_of_spec_fail']
    s = result.settings
    assert s.source == 'recorded in the bag' and s.noise_model == 'static' and s.pair_memory_s == 60.0
    assert s.imu_rate_hz == 50.0
    assert (result.out_dir / 'config' / 'plan.yaml').read_text() == \
        (REPO / 'test' / 'data' / 'plans' / 'fixture_two_legs_short.yaml').read_text()
    assert 'out of specification' in (result.out_dir / 'config' / 'truth.yaml').read_text()
    assert result.outcome.calibration.simulation is not None   # the truth came along


def test_the_cli_writes_the_run_folder_outputs_and_says_its_speed(tmp_path):
    bag = fixture_bag('out_of_spec_fail')
    before = tree_hash(bag)
    done = subprocess.run([sys.executable, '-m', 'calib_rig.replay', str(bag), '--out', str(tmp_path / 'out')],
                          capture_output=True, text=True, timeout=120, env={**os.environ, 'MPLBACKEND': 'Agg'})
    assert done.returncode == 0, done.stderr
    assert tree_hash(bag) == before
    for name in ('calibration.yaml', 'report.md', 'inputs.png', 'convergence.png', 'innovations.png'):
        assert (tmp_path / 'out' / name).is_file(), name
    assert 'calibration FAIL; rank 12/12' in done.stdout
    assert f'live result in the bag: the same ({expected("out_of_spec_fail")["n_pairs"]} pairs' in done.stdout
    # The speed is said (a number); how fast is bench/replay_speed.py's to measure, not a loaded test's.
    factor = float(done.stdout.split('x real time')[0].rsplit('(', 1)[1])
    assert factor > 0.0
    assert not any(p.name.startswith('.replay-pairs') for p in (tmp_path / 'out').iterdir())   # spool removed


def test_replay_sh_runs_the_cli(tmp_path):
    done = subprocess.run([str(REPO / 'scripts' / 'replay.sh'), str(fixture_bag('single_mounting')),
                           '--out', str(tmp_path / 'out'), '--no-report'],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert 'calibration NOT_OBSERVABLE; rank 9/12' in done.stdout
    assert (tmp_path / 'out' / 'calibration.yaml').is_file() and not (tmp_path / 'out' / 'report.md').exists()


def test_records_scan_gives_rosbags_own_sequence():
    for name in FIXTURES:
        with BagReader(fixture_bag(name)) as bag:
            assert list(bag.records()) == [(m.topic, m.timestamp_ns, m.data) for m in bag.raw_messages()]
            some = ['imu/reference', 'motor/state']
            assert list(bag.records(some)) == [(m.topic, m.timestamp_ns, m.data) for m in bag.raw_messages(some)]
