"""Several sensors on one table, as real processes over real DDS: one run tests them all.

One motor command, encoder, reference model and recorder for the table; each sensor's IMU driver
and estimator in ``<cell>/<sensor id>``; each sensor's result in ``sensors/<id>/``, equal to the
replay of the run's bag for that sensor; ``summary.yaml`` and the exit status over all of them; the
table's tilt once from all of them (``table.yaml``), equal to the replay of the whole run.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from calib_rig.bag.reader import BagReader
from calib_rig.core.cell_config import load_cell_config
from calib_rig.core.parameters import PARAMETER_NAMES, load_truth
from calib_rig.core.results import read_calibration
from calib_rig.replay.cli import main as replay_main
from calib_rig.replay.run import replay, replay_run

REPO = Path(__file__).resolve().parents[2]
SHORT_PLAN = REPO / 'config' / 'plans' / 'short.yaml'
CELL = [sys.executable, '-m', 'calib_rig.cell']
TILT_RAD, TILT_AZIMUTH_RAD = 1.5e-3, 0.7
TRUTHS = (REPO / 'config' / 'truth' / 'default.yaml', REPO / 'config' / 'truth' / 'out_of_spec.yaml')


def test_two_sensors_one_run_each_result_its_own_and_equal_to_its_replay(tmp_path, ros_env, ros_domain_id,
                                                                         processes, capsys):
    namespace = f'/cell_two_{ros_domain_id}'
    # An integrator on the factory domain hears the second sensor through the gateway, at its own name.
    listener = processes.start(
        'integrator', [sys.executable, str(REPO / 'test' / 'scripts' / 'integrator_imu_listener.py'),
                       f'{namespace}/sensor_2/imu/data_raw', '300'],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    run_dir = tmp_path / 'run'
    # The table's spin axis tilted: the tilt estimated once from both blocks must find it.
    rig = yaml.safe_load((REPO / 'config' / 'rig' / 'sim_rig.yaml').read_text())
    rig['geometry'].update(tilt_rad=TILT_RAD, tilt_azimuth_rad=TILT_AZIMUTH_RAD)
    (tmp_path / 'tilted_rig.yaml').write_text(yaml.safe_dump(rig))
    cell = processes.start('cell', CELL + ['--plan', str(SHORT_PLAN), '--seed', '3', '--namespace', namespace,
                                           '--out', str(run_dir), '--sensors', '2', '--operator', 'A. Tester',
                                           '--truth', str(TRUTHS[0]), '--truth', str(TRUTHS[1]),
                                           '--rig', str(tmp_path / 'tilted_rig.yaml')],
                           env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = cell.popen.communicate(timeout=300)
    out_text, err_text = out.decode(), err.decode()
    # The second sensor is out of spec: the run fails, whatever the first's verdict.
    assert cell.popen.returncode == 10, err_text[-3000:]
    summary = yaml.safe_load((run_dir / 'summary.yaml').read_text())
    assert summary['outcome'] == 'FAIL' and summary['exit_status'] == 10
    assert [s['id'] for s in summary['sensors']] == ['sensor_1', 'sensor_2']
    first, second = summary['sensors']
    assert second['verdict'] == 'FAIL' and first['verdict'] in ('PASS', 'INCONCLUSIVE')
    assert first['azimuth_rad'] == 0.0 and second['azimuth_rad'] == pytest.approx(math.pi)
    assert 'sensor_1: ' in out_text and 'sensor_2: FAIL' in out_text
    # The progress line shows every sensor.
    progress = [line for line in err_text.splitlines() if line.startswith('leg ')]
    assert progress and all('| sensor_1: ' in line and '| sensor_2: ' in line for line in progress), err_text[-2000:]

    pids = yaml.safe_load((run_dir / 'pids.yaml').read_text())
    for node in ('estimator', 'imu_driver'):
        assert {f'{node}@sensor_1', f'{node}@sensor_2'} <= pids.keys()
    # One motor command, encoder and reference model for the table.
    assert {'motor_command', 'encoder', 'reference_model'} <= pids.keys() and 'estimator' not in pids

    with BagReader(run_dir / 'bag') as bag:
        topics = set(bag.topics)
        frames = {sensor: next(iter(bag.messages([f'{namespace}/{sensor}/imu/data_raw']))).msg.header.frame_id
                  for sensor in ('sensor_1', 'sensor_2')}
    for sensor in ('sensor_1', 'sensor_2'):
        assert {f'{namespace}/{sensor}/{t}' for t in ('imu/data_raw', 'imu/reference', 'calibration/result',
                                                       'calibration/config')} <= topics
    assert {f'{namespace}/table/state', f'{namespace}/motor/state'} <= topics
    assert not any(t.endswith('/sensor_1/table/state') or t == f'{namespace}/imu/data_raw' for t in topics)
    assert frames == {'sensor_1': 'sensor_1/imu_link', 'sensor_2': 'sensor_2/imu_link'}   # a frame each

    for index, sensor in enumerate(('sensor_1', 'sensor_2')):
        folder = run_dir / 'sensors' / sensor
        config = load_cell_config(folder / 'cell_config.yaml')
        assert config.sensor is not None and config.sensor.sensor_id == sensor and config.plan.radius_m == 0.45
        assert config.truth is not None and config.truth.state.tolist() == load_truth(TRUTHS[index]).state.tolist()
        live = read_calibration(folder / 'calibration.yaml')
        assert live.verdict == summary['sensors'][index]['verdict'].lower().replace(' ', '_')
        document = yaml.safe_load((folder / 'calibration.yaml').read_text())
        assert document['evidence']['pairs_in_bag'] > 10_000 and 'pairs_missing_from_bag' not in document['evidence']
        assert '## Certificate' in (folder / 'report.md').read_text()
        # The replay of the run's bag for this sensor gives its result.
        replayed = replay(run_dir / 'bag', out_dir=tmp_path / f'replay_{sensor}', sensor=sensor, report=False)
        assert replayed.live is not None and replayed.live.agrees, replayed.live
        again = read_calibration(tmp_path / f'replay_{sensor}' / 'calibration.yaml').by_name()
        for name, parameter in live.by_name().items():
            assert (again[name].value, again[name].sigma) == (parameter.value, parameter.sigma), (sensor, name)
        assert len(live.parameters) == len(PARAMETER_NAMES)
    with pytest.raises(Exception, match=r'several sensors \(sensor_1, sensor_2\): give --sensor ID'):
        replay(run_dir / 'bag', out_dir=tmp_path / 'replay_which', report=False)

    # The table's tilt once from both sensors (table.yaml), found where the simulated table leans; the blocks
    # agree on it; the replay of the whole run writes the same document.
    table = yaml.safe_load((run_dir / 'table.yaml').read_text())
    tilt = table['tilt']
    assert table['sensors'] == ['sensor_1', 'sensor_2'] and tilt['estimated'] and tilt['from_sensors'] == 2
    truth = TILT_RAD * np.array([math.cos(TILT_AZIMUTH_RAD), math.sin(TILT_AZIMUTH_RAD)])
    error = np.array(tilt['value_rad']) - truth
    assert np.all(np.abs(error) < 3 * np.array(tilt['combined_rad'])), (error, tilt['combined_rad'])
    assert tilt['consistency']['consistent'], tilt['consistency']
    for sensor in ('sensor_1', 'sensor_2'):
        own = tilt['per_sensor'][sensor]
        assert abs(own['direction_from_common_rad']) < 3 * own['direction_sigma_rad'], own
    assert summary['table']['tilt_estimated'] and summary['table']['blocks_agree'] and summary['table']['file']
    assert 'table: tilt (' in out_text and 'from 2 sensors together' in out_text
    whole = replay_run(run_dir / 'bag', out_dir=tmp_path / 'replay_all', report=False)
    assert whole.table == table
    assert sorted(whole.sensors) == ['sensor_1', 'sensor_2']
    assert (tmp_path / 'replay_all' / 'sensors' / 'sensor_2' / 'calibration.yaml').is_file()
    # The command line's way to it, which a person types.
    assert replay_main([str(run_dir / 'bag'), '--out', str(tmp_path / 'replay_cli'), '--all-sensors',
                        '--no-report']) == 0
    printed = capsys.readouterr().out
    assert 'sensor_2: calibration FAIL' in printed and 'table: tilt (' in printed, printed
    assert yaml.safe_load((tmp_path / 'replay_cli' / 'table.yaml').read_text()) == table

    heard, listener_err = listener.popen.communicate(timeout=30)
    assert listener.popen.returncode == 0, listener_err.decode()
    imu = json.loads(heard.decode().strip().splitlines()[-1])
    assert imu['count'] == 300 and imu['frame_id'] == 'sensor_2/imu_link'


def _two_blocks_at_one_place(tmp_path: Path) -> Path:
    rig = yaml.safe_load((REPO / 'config' / 'rig' / 'sim_rig.yaml').read_text())
    rig['sensors'] = [{'id': 'left'}, {'id': 'right', 'geometry': {'azimuth_rad': 0.1}}]   # 4.5 cm apart
    path = tmp_path / 'rig.yaml'
    path.write_text(yaml.safe_dump(rig))
    return path


BAD_INPUT = {
    'two_blocks_at_one_place': (lambda tmp: ['--sensors', '2', '--rig', str(_two_blocks_at_one_place(tmp))],
                                ['rig.yaml', 'left and right stand 0.045 m apart', 'two blocks at one place']),
    'five_sensors': (lambda tmp: ['--sensors', '5'], ['--sensors 5 is outside 1..4']),
    'more_truths_than_sensors': (lambda tmp: ['--sensors', '2'] + [a for t in TRUTHS + TRUTHS[:1]
                                                                    for a in ('--truth', str(t))],
                                 ['3 --truth files for 2 sensors']),
    'more_sensors_than_the_rig_file_places': (
        lambda tmp: ['--sensors', '3', '--rig', str(_two_blocks_at_one_place(tmp).with_name('two.yaml'))],
        ['two.yaml', '3 sensors asked for, but the rig file places 2']),
}


@pytest.mark.parametrize('case', sorted(BAD_INPUT))
def test_bad_sensor_input_fails_at_start_with_one_line(case, tmp_path, ros_env, processes):
    if case == 'more_sensors_than_the_rig_file_places':
        rig = yaml.safe_load((REPO / 'config' / 'rig' / 'sim_rig.yaml').read_text())
        rig['sensors'] = [{'id': 'left'}, {'id': 'right', 'geometry': {'azimuth_rad': 3.0}}]
        (tmp_path / 'two.yaml').write_text(yaml.safe_dump(rig))
    make_args, expected = BAD_INPUT[case]
    args = ['--out', str(tmp_path / 'run'), '--quiet', '--plan', str(SHORT_PLAN), *make_args(tmp_path)]
    cell = processes.start('cell', CELL + args, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _, err = cell.popen.communicate(timeout=90)
    text = err.decode()
    failure = [line for line in text.splitlines() if line.startswith('run_cell:')]
    assert len(failure) == 1, text
    for fragment in expected:
        assert fragment in failure[0], text
    assert cell.popen.returncode == 2 and not (tmp_path / 'run').exists()   # refused before anything started


def _control(run_dir: Path, line: str) -> str:
    """One line to the simulator's control port (what only the simulated rig has), its reply."""
    import time
    deadline = time.monotonic() + 60
    while not (run_dir / 'sim_ports.yaml').is_file():
        assert time.monotonic() < deadline, 'the simulator never announced its ports'
        time.sleep(0.05)
    path = yaml.safe_load((run_dir / 'sim_ports.yaml').read_text())['control']
    with open(path, 'r+b', buffering=0) as port:
        port.write(line.encode() + b'\n')
        reply = b''
        while not reply.endswith(b'\n') and time.monotonic() < deadline:
            reply += port.read(256)
    return reply.decode().strip()


def _start_two(tmp_path, ros_env, ros_domain_id, processes, *extra):
    run_dir = tmp_path / 'run'
    cell = processes.start('cell', CELL + ['--plan', str(SHORT_PLAN), '--seed', '4', '--quiet', '--sensors', '2',
                                           '--namespace', f'/cell_silent_{ros_domain_id}', '--out', str(run_dir),
                                           *extra],
                           env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    return cell, run_dir


def test_a_sensor_silent_mid_run_is_aborted_and_named_and_the_other_finishes(tmp_path, ros_env, ros_domain_id,
                                                                            processes):
    import time
    cell, run_dir = _start_two(tmp_path, ros_env, ros_domain_id, processes)
    motor_log = run_dir / 'logs' / 'motor_command.log'
    deadline = time.monotonic() + 120
    while not (motor_log.is_file() and 'running' in motor_log.read_text(errors='replace')):
        assert time.monotonic() < deadline and cell.alive(), 'the plan never started'
        time.sleep(0.1)
    time.sleep(3.0)   # well into the first leg
    assert _control(run_dir, 'FAULT IMU_SILENT sensor_2') == 'OK'
    out, err = cell.popen.communicate(timeout=300)
    # The table went on for sensor_1, which has its result; sensor_2's run is aborted, named with why.
    assert cell.popen.returncode == 20, err.decode()[-3000:]
    summary = yaml.safe_load((run_dir / 'summary.yaml').read_text())
    first, second = summary['sensors']
    assert summary['outcome'] == 'ABORTED' and 'aborted' not in first and first['verdict'] in ('PASS', 'INCONCLUSIVE')
    assert 'the IMU stream ended before the plan did' in second['aborted'] and second['verdict'] != 'PASS'
    assert 'sensor_2: ABORTED (the IMU stream ended' in out.decode()
    assert 'sensor_2/imu/data_raw stale' in (run_dir / 'logs' / 'motor_command.log').read_text()
    assert read_calibration(run_dir / 'sensors' / 'sensor_1' / 'calibration.yaml').run_complete
    live = read_calibration(run_dir / 'sensors' / 'sensor_2' / 'calibration.yaml')
    assert not live.run_complete
    # Nothing was lost for the sensor that worked, and the aborted one replays as it ran.
    document = yaml.safe_load((run_dir / 'sensors' / 'sensor_1' / 'calibration.yaml').read_text())
    assert document['estimator']['rejected']['imu_samples_lost_in_legs'] == 0
    replayed = replay(run_dir / 'bag', out_dir=tmp_path / 'replay_2', sensor='sensor_2', report=False)
    assert replayed.live is not None and replayed.live.agrees, replayed.live
    assert not read_calibration(tmp_path / 'replay_2' / 'calibration.yaml').run_complete
    # The table's tilt needs two sensors that finished: not estimated, and why.
    table = yaml.safe_load((run_dir / 'table.yaml').read_text())
    assert not table['tilt']['estimated'] and 'need two' in table['tilt']['why']
    assert list(table['excluded']) == ['sensor_2'] and 'did not complete' in table['excluded']['sensor_2']
    assert summary['table']['tilt_estimated'] is False
    assert 'table: tilt not estimated' in out.decode() and 'left out: sensor_2' in out.decode()


def test_a_sensor_that_does_not_answer_at_start_stops_the_start_naming_it(tmp_path, ros_env, ros_domain_id,
                                                                         processes):
    cell, run_dir = _start_two(tmp_path, ros_env, ros_domain_id, processes)
    assert _control(run_dir, 'FAULT IMU_SILENT sensor_2') == 'OK'   # before the motor node starts
    _, err = cell.popen.communicate(timeout=240)
    text = err.decode()
    failure = [line for line in text.splitlines() if line.startswith('run_cell: FAILED')]
    assert cell.popen.returncode == 20 and len(failure) == 1, text[-3000:]
    assert 'sensor_2/imu/data_raw never heard' in failure[0] and 'sensor_1' not in failure[0], failure[0]
    assert not (run_dir / 'summary.yaml').exists()
