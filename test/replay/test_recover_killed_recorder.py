"""A recorder killed with SIGKILL mid-run: its bag is recovered, loses at most ~flush_period_s, and replays.

The player plays a fixture (every topic, as the cell published them) under
/crash at twice its speed; the recorder node records the namespace as in a
cell run; mid-way through the first leg the test kills the recorder by its
pid with SIGKILL. The bag then has no metadata.yaml and an MCAP without
footer; calib_rig.bag.recover rebuilds a new bag from it (the input stays
untouched), and the replay re-estimates what was saved: one leg's worth, so
rank 9 and the parameters one mounting cannot determine reported as such, and
the run marked incomplete (no DONE): inconclusive overall.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

from bag_helpers import tree_hash
from calib_rig.bag.errors import TruncatedBagError
from calib_rig.bag.reader import BagReader
from calib_rig.bag.writer import DEFAULT_FLUSH_PERIOD_S
from calib_rig.replay import replay
from conftest import fixture_bag

NS = '/crash'
RATE = 2.0
KILL_AT_BAG_S = 20.0        # two_legs: leg 0 runs from +10.3 s to +32.8 s of its bag


def test_a_bag_whose_recorder_was_killed_is_recovered_and_replays(tmp_path, ros_env, processes):
    bag = tmp_path / 'bag'
    recorder = processes.start('recorder', [
        sys.executable, '-m', 'calib_rig.nodes.recorder', '--ros-args', '-r', f'__ns:={NS}',
        '-p', f'output_dir:={bag}', '-p', 'discovery_period_s:=0.2'], env=ros_env,
        log_path=str(tmp_path / 'recorder.log'))
    player = processes.start('player', [
        sys.executable, '-m', 'calib_rig.nodes.player', str(fixture_bag('two_legs')), '--rate', str(RATE),
        '--wait-for-subscribers', '1', '--ros-args', '-r', f'__ns:={NS}'], env=ros_env,
        log_path=str(tmp_path / 'player.log'))
    deadline = time.monotonic() + 60
    while 'playing' not in Path(player.log_path).read_text():
        assert player.alive() and time.monotonic() < deadline, Path(player.log_path).read_text()
        time.sleep(0.1)
    # The player waits for the recorder's subscriptions, then plays: kill once KILL_AT_BAG_S have gone by.
    time.sleep(KILL_AT_BAG_S / RATE + 1.0)
    assert recorder.alive(), Path(recorder.log_path).read_text()
    killed_ns = time.time_ns()
    os.kill(recorder.pid, signal.SIGKILL)
    recorder.popen.wait(timeout=10)
    assert not (bag / 'metadata.yaml').exists()
    try:
        BagReader(bag)
        raise AssertionError('a killed bag should not read as whole')
    except TruncatedBagError as exc:
        assert 'recover it' in str(exc)

    before = tree_hash(bag)
    done = subprocess.run([sys.executable, '-m', 'calib_rig.bag.recover', str(bag), '--out', str(tmp_path / 'rec')],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert tree_hash(bag) == before
    assert re.search(r'recovered \d+ messages on \d+ topics', done.stdout) and 'time span' in done.stdout
    with BagReader(tmp_path / 'rec') as recovered:
        assert {'/crash/imu/data_raw', '/crash/imu/reference', '/crash/motor/state',
                '/crash/calibration/config'} <= set(recovered.topics)
        # What a SIGKILL loses: the open chunk, at most flush_period_s old (plus the flush timer's half period).
        lost_s = (killed_ns - recovered.end_ns) / 1e9
        print(f'SIGKILL lost the last {lost_s:.3f} s of data (bound 1.5 x flush_period_s)')
        assert 0 <= lost_s <= 1.5 * DEFAULT_FLUSH_PERIOD_S + 0.2, lost_s

    result = replay(tmp_path / 'rec', out_dir=tmp_path / 'out', report=False)
    calibration = result.outcome.calibration
    assert result.n_pairs > 100 and calibration.estimator['legs'] == [0]
    assert calibration.observability['rank'] == 9
    assert {v['verdict'] for v in calibration.parameter_verdicts.values()} >= {'not_observable'}
    # The plan never reached DONE: incomplete, so inconclusive overall whatever the parameters say.
    assert not calibration.run_complete and 'before DONE' in calibration.incomplete_reason
    assert calibration.verdict == 'inconclusive' and 'alone give not_observable' in calibration.verdict_reasons[1]
    assert result.live is None   # the run never got to its result
