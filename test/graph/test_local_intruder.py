"""Defence in depth inside the private domain: a local process gone wrong changes nothing unseen.

The intruder is local: it joins the cell's private domain (domains.yaml in the run folder) the way the
cell's own nodes do. From another host it could not (test_gateway.py).

A second writer on a control topic stops the run and is named; the nodes' parameters, use_sim_time
included, cannot be changed while the cell runs.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import yaml

from calib_rig.bag.reader import BagReader
from calib_rig.cell.outcomes import Outcome
from calib_rig.process import apply_environment, private_environment

REPO = Path(__file__).resolve().parents[2]
SHORT_PLAN = REPO / 'config' / 'plans' / 'short.yaml'
INTRUDER = [sys.executable, str(REPO / 'test' / 'scripts' / 'local_intruder.py')]


def _private_env(env: dict, run_dir: Path) -> dict:
    """A local process on the cell's private domain (domains.yaml), as the cell's own nodes are started."""
    private = yaml.safe_load((run_dir / 'domains.yaml').read_text())['private']
    return apply_environment(dict(env, ROS_DOMAIN_ID=str(private)), private_environment('shm'))


def _start_cell(processes, env, tmp_path: Path, namespace: str):
    run_dir = tmp_path / 'run'
    cell = processes.start('cell', [sys.executable, '-m', 'calib_rig.cell', '--plan', str(SHORT_PLAN),
                                    '--namespace', namespace, '--out', str(run_dir), '--quiet'],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    log = run_dir / 'logs' / 'motor_command.log'
    deadline = time.monotonic() + 90
    while not (log.is_file() and 'leg 0 (upright) running' in log.read_text(errors='replace')):
        assert cell.alive() and time.monotonic() < deadline, 'the first leg did not start'
        time.sleep(0.2)
    return cell, run_dir


def test_a_second_imu_publisher_stops_the_run_and_is_named(tmp_path, ros_env, ros_domain_id, processes):
    namespace = f'/intrude_{ros_domain_id}'
    cell, run_dir = _start_cell(processes, ros_env, tmp_path, namespace)
    intruder = processes.start('intruder', INTRUDER + ['publish', f'{namespace}/imu/data_raw', '10'],
                               env=_private_env(ros_env, run_dir), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = cell.popen.communicate(timeout=120)
    assert cell.popen.returncode == int(Outcome.ABORTED), err.decode()[-3000:]
    failure = [line for line in err.decode().splitlines() if line.startswith('run_cell: FAILED')]
    assert len(failure) == 1 and 'imu/data_raw' in failure[0] and 'intruder' in failure[0], failure
    # The table was stopped, by the interlock's own guard or by the runner's (whichever saw it first);
    # no result was published.
    bag = BagReader(run_dir / 'bag')
    motor = [m.msg for m in bag.messages([bag.resolve('motor/state')])]
    assert any(m.state == 4 and ('intruder' in m.fault_reason or 'stopped on request' in m.fault_reason)
               for m in motor), motor[-1].fault_reason
    assert not (run_dir / 'calibration.yaml').exists()
    statuses = [s for m in bag.messages(['/diagnostics']) for s in m.msg.status if 'intruder' in s.message]
    assert statuses, 'no node named the intruder on /diagnostics'
    intruder.popen.communicate(timeout=30)


def test_parameters_cannot_be_changed_while_the_cell_runs(tmp_path, ros_env, ros_domain_id, processes):
    namespace = f'/params_{ros_domain_id}'
    cell, run_dir = _start_cell(processes, ros_env, tmp_path, namespace)
    for node in ('motor_command', 'imu_driver', 'encoder'):
        probe = processes.start(f'probe_{node}', INTRUDER + ['parameters', f'{namespace}/{node}'],
                                env=_private_env(ros_env, run_dir), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        out, err = probe.popen.communicate(timeout=60)
        answer = json.loads(out.decode().strip().splitlines()[-1])
        assert answer['results'] and not any(r['successful'] for r in answer['results']), (node, answer)
    # Undisturbed: a complete run whose exit status is its own verdict's (PASS or, as the default truth's
    # misalign_zy near its limit allows, INCONCLUSIVE).
    status = cell.popen.wait(timeout=180)
    calibration = yaml.safe_load((run_dir / 'calibration.yaml').read_text())
    assert calibration['run'] == {'complete': True}, calibration['run']
    assert status == int(Outcome[calibration['verdict']['overall'].upper()]), (status, calibration['verdict'])
    config = yaml.safe_load((run_dir / 'cell_config.yaml').read_text())
    assert config['files']['params']   # the values in force are the recorded ones
