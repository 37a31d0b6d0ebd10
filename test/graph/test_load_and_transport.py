"""The result does not depend on the machine's load or on the transport (issue 12).

A live calibration at 819.2 Hz while busy loops keep both cores busy, and one with the cell's
own DDS traffic over UDP (loopback, as between hosts) instead of shared memory: each time the
live result equals the replay of its own bag to 1e-9 relative, because the estimator's
pairing waits for late data (core.pairing: a merge by stamp, no timeout), and calibration.yaml
says what, if anything, was lost on the way.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from calib_rig.cell.outcomes import Outcome
from calib_rig.core.results import read_calibration
from calib_rig.replay import replay

REPO = Path(__file__).resolve().parents[2]
SHORT_PLAN = REPO / 'config' / 'plans' / 'short.yaml'
IMU_RATE_HZ = 819.2
# The competing load: one busy loop per core, bounded in time (and ended by pid at teardown).
BUSY_LOOP = [sys.executable, '-c', 'import time\nend = time.monotonic() + 240\nwhile time.monotonic() < end: pass']
LOSS_KEYS = ('imu_samples_lost_in_legs', 'unpaired_reference', 'evicted', 'leg_samples_without_reference',
             'leg_samples_after_last_reference')


def _run_cell(processes, env, run_dir: Path, namespace: str, *extra: str) -> None:
    cell = processes.start('cell', [sys.executable, '-m', 'calib_rig.cell', '--plan', str(SHORT_PLAN),
                                    '--imu-rate-hz', f'{IMU_RATE_HZ:g}', '--namespace', namespace,
                                    '--out', str(run_dir), '--quiet', *extra],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = cell.popen.communicate(timeout=400)
    # The default truth has misalign_zy at 3/4 of its limit: the short plan may be inconclusive.
    assert cell.popen.returncode in (int(Outcome.PASS), int(Outcome.INCONCLUSIVE)), err.decode()[-3000:]


def _live_equals_replay(run_dir: Path, tmp_path: Path) -> dict:
    calibration = read_calibration(run_dir / 'calibration.yaml')
    rejected = calibration.estimator['rejected']
    result = replay(run_dir / 'bag', out_dir=tmp_path / 'replay', report=False)
    assert result.live is not None and result.live.agrees, (result.live and result.live.line(),
                                                           result.live and result.live.explanation, rejected)
    # What the live estimator lost, if anything, is said in its calibration.yaml; the replay of a
    # bag that holds everything the estimator had finds no more and no less.
    assert result.rejected['imu_samples_lost_in_legs'] <= rejected['imu_samples_lost_in_legs']
    return rejected


def test_at_819_hz_under_a_competing_load_the_live_result_is_the_replay_of_its_bag(
        tmp_path, ros_env, ros_domain_id, processes):
    for core in range(2):
        processes.start(f'busy_{core}', BUSY_LOOP)
    run_dir = tmp_path / 'run'
    _run_cell(processes, ros_env, run_dir, f'/loaded_{ros_domain_id}')
    rejected = _live_equals_replay(run_dir, tmp_path)
    assert all(rejected[key] == 0 for key in LOSS_KEYS), rejected


@pytest.mark.parametrize('transport', ['localhost'])
def test_at_819_hz_over_udp_the_live_result_is_the_replay_of_its_bag(
        tmp_path, ros_env, ros_domain_id, processes, transport):
    run_dir = tmp_path / 'run'
    _run_cell(processes, ros_env, run_dir, f'/udp_{ros_domain_id}', '--private-transport', transport)
    rejected = _live_equals_replay(run_dir, tmp_path)
    assert all(rejected[key] == 0 for key in LOSS_KEYS), rejected
