"""Hardware mode as it runs on a real rig: the simulator started on its own stands in for the hardware.

The runner gets a ports file (`--ports`), starts no simulator, and asks the operator at its terminal
to confirm each remount; this test is that operator: it reads the runner's prompt, remounts the
"hardware" through the simulator's control port (the person's hands), then presses Enter (a line on
the runner's standard input). No message can confirm a remount.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import serial
import yaml

from calib_rig.bag.reader import BagReader
from calib_rig.cell.outcomes import Outcome
from calib_rig.core.parameters import load_truth
from calib_rig.core.plan import load_plan
from calib_rig.core.results import read_calibration

REPO = Path(__file__).resolve().parents[2]
PLAN = REPO / 'test' / 'data' / 'plans' / 'fixture_two_legs.yaml'
TRUTH = REPO / 'config' / 'truth' / 'default.yaml'
PROMPT = re.compile(r'Mount (?:the sensor|every sensor \([\w, ]+\), each on its block,) for leg (\d+)/\d+ \(\w+\): '
                    r'φ (\S+)°, ψ (\S+)°, θ (\S+)°')


def _start_hardware(processes, env, tmp_path: Path, *, imu_rate_hz: float = 50.0, sensors: int = 1) -> dict:
    """The simulated rig as a process of its own, and the ports file an operator would write for it.

    Several sensors: the simulator's copies stand evenly round the table at 0.45 m, as the operator
    measured and wrote them into the ports file.
    """
    announced = tmp_path / 'sim_ports.json'
    processes.start('hardware', [sys.executable, '-m', 'calib_rig.sim', '--truth', str(TRUTH), '--seed', '8',
                                 '--config', str(REPO / 'config' / 'rig' / 'sim_rig.yaml'), '--sensors', str(sensors),
                                 '--imu-rate-hz', str(imu_rate_hz), '--ports-file', str(announced)],
                    env=env, log_path=str(tmp_path / 'hardware.log'))
    deadline = time.monotonic() + 30
    while not announced.is_file():
        assert time.monotonic() < deadline, (tmp_path / 'hardware.log').read_text()
        time.sleep(0.05)
    ports = json.loads(announced.read_text())
    places = ({'sensors': [{'id': f'block_{k}', 'radius_m': 0.45, 'azimuth_rad': 2 * math.pi * k / sensors}
                           for k in range(sensors)]} if sensors > 1 else {})
    (tmp_path / 'ports.yaml').write_text(yaml.safe_dump({
        'motor': ports['motor'], 'encoder': ports['encoder'], 'imu': ports['imu'], **places,
        'imu_sample_rate_hz': imu_rate_hz, 'encoder_sample_period_s': ports['encoder_sample_period_s']}))
    return ports


class Operator(threading.Thread):
    """Reads the runner's stderr; at each prompt remounts through the control port and presses Enter."""

    def __init__(self, cell, control_port: str, *, close_at_prompt: bool = False, think_s: float = 0.0) -> None:
        super().__init__(daemon=True)
        self.cell, self.control_port, self.close_at_prompt = cell, control_port, close_at_prompt
        self.think_s = think_s   # how long the person takes at each remount
        self.lines: list[str] = []
        self.mounted: list[int] = []

    def run(self) -> None:
        for raw in self.cell.popen.stderr:
            line = raw.decode(errors='replace').strip()
            self.lines.append(line)
            match = PROMPT.search(line)
            if not match:
                continue
            if self.close_at_prompt:
                self.cell.popen.stdin.close()   # end of input: nobody is at the terminal
                continue
            leg, *angles_deg = match.groups()
            time.sleep(self.think_s)
            angles = ' '.join(f'{math.radians(float(a)):.12g}' for a in angles_deg)
            with serial.Serial(self.control_port, timeout=2.0) as control:
                control.write(f'MOUNT {angles}\n'.encode())
                assert control.readline().strip() == b'OK'
            self.mounted.append(int(leg))
            self.cell.popen.stdin.write(b'\n')
            self.cell.popen.stdin.flush()


def _cell(processes, env, tmp_path: Path, namespace: str, *extra: str):
    return processes.start('cell', [sys.executable, '-m', 'calib_rig.cell', '--ports', str(tmp_path / 'ports.yaml'),
                                    '--plan', str(PLAN), '--namespace', namespace, '--out', str(tmp_path / 'run'),
                                    '--quiet', *extra],
                           env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def test_hardware_mode_runs_the_plan_with_each_remount_confirmed_at_the_terminal(tmp_path, ros_env, ros_domain_id,
                                                                                processes):
    ports = _start_hardware(processes, ros_env, tmp_path)
    # The person takes 18 s at each of the two mounts, longer in all than the plan's time allowance leaves
    # (30 s beyond its duration): the time a remount waits for the operator does not count against it.
    slack_s, think_s = 30.0, 18.0
    cell = _cell(processes, ros_env, tmp_path, f'/hw_{ros_domain_id}',
                 '--timeout-s', f'{load_plan(PLAN).duration_s + slack_s:g}')
    cell.popen.stdin.write(b'\n')   # an Enter before anything is asked: refused, nothing moves
    cell.popen.stdin.flush()
    operator = Operator(cell, ports['control'], think_s=think_s)
    operator.start()
    # The default truth's misalign_zy sits at 3/4 of its limit; this plan's 2σ at 50 Hz may straddle it.
    assert cell.popen.wait(timeout=240) in (int(Outcome.PASS), int(Outcome.INCONCLUSIVE)), \
        '\n'.join(operator.lines[-30:])
    operator.join(5)
    assert operator.mounted == [1, 2]
    assert any('remount not confirmed: no remount is awaited' in line for line in operator.lines)
    calibration = read_calibration(tmp_path / 'run' / 'calibration.yaml')
    assert calibration.observability['rank'] == 12
    truth = load_truth(TRUTH)
    budget = calibration.uncertainty['parameters']   # the rig terms are estimated by default: judge on u_c
    for parameter in calibration.parameters:   # hardware mode knows no truth: the test checks it
        assert abs(parameter.value - truth.value(parameter.name)) < 4 * budget[parameter.name]['combined'], parameter
    config = yaml.safe_load((tmp_path / 'run' / 'cell_config.yaml').read_text())
    assert config['simulated'] is False and config['sampling']['imu_rate_hz'] == 50.0
    table = [m.msg for m in BagReader(tmp_path / 'run' / 'bag').messages(
        [f'/hw_{ros_domain_id}/table/state'])]
    assert abs(table[-1].omega_rad_s) < 0.02


def test_hardware_mode_with_two_sensors_the_ports_file_lists_them_and_each_gets_its_result(
        tmp_path, ros_env, ros_domain_id, processes):
    ports = _start_hardware(processes, ros_env, tmp_path, sensors=2)
    cell = _cell(processes, ros_env, tmp_path, f'/hw2_{ros_domain_id}')
    operator = Operator(cell, ports['control'])
    operator.start()
    status = cell.popen.wait(timeout=300)
    operator.join(5)
    assert status in (int(Outcome.PASS), int(Outcome.INCONCLUSIVE)), '\n'.join(operator.lines[-30:])
    assert operator.mounted == [1, 2]
    assert any('Mount every sensor (block_0, block_1), each on its block, for leg 1/2' in line
               for line in operator.lines)
    summary = yaml.safe_load((tmp_path / 'run' / 'summary.yaml').read_text())
    assert [s['id'] for s in summary['sensors']] == ['block_0', 'block_1']
    truth = load_truth(TRUTH)
    for block in ('block_0', 'block_1'):
        calibration = read_calibration(tmp_path / 'run' / 'sensors' / block / 'calibration.yaml')
        budget = calibration.uncertainty['parameters']
        for parameter in calibration.parameters:
            assert abs(parameter.value - truth.value(parameter.name)) < 4 * budget[parameter.name]['combined'], \
                (block, parameter)
        config = yaml.safe_load((tmp_path / 'run' / 'sensors' / block / 'cell_config.yaml').read_text())
        assert config['simulated'] is False and 'truth' not in config['files'] and config['sensor']['id'] == block


@pytest.mark.parametrize(('sensors', 'message'), [
    (None, '2 IMU ports need sensors: a list of as many {id, radius_m, azimuth_rad}'),
    ([{'id': 'a', 'radius_m': 0.45, 'azimuth_rad': 0.0}], '2 IMU ports need sensors'),
    ([{'id': 'a', 'radius_m': 0.45, 'azimuth_rad': 0.0}, {'id': 'b', 'radius_m': 0.45}], 'sensors[1] must be'),
])
def test_two_imu_ports_without_their_blocks_are_refused_in_one_line(sensors, message, tmp_path, ros_env, processes):
    _start_hardware(processes, ros_env, tmp_path, sensors=2)
    document = yaml.safe_load((tmp_path / 'ports.yaml').read_text())
    document.pop('sensors')
    if sensors is not None:
        document['sensors'] = sensors
    (tmp_path / 'ports.yaml').write_text(yaml.safe_dump(document))
    cell = _cell(processes, ros_env, tmp_path, '/hw_bad')
    _, err = cell.popen.communicate(timeout=90)
    failure = [line for line in err.decode().splitlines() if line.startswith('run_cell:')]
    assert cell.popen.returncode == int(Outcome.BAD_INPUT) and len(failure) == 1, err.decode()
    assert 'ports.yaml' in failure[0] and message in failure[0], failure[0]
    assert not (tmp_path / 'run').exists()


def test_end_of_input_at_a_remount_aborts_with_the_table_at_rest(tmp_path, ros_env, ros_domain_id, processes):
    ports = _start_hardware(processes, ros_env, tmp_path)
    cell = _cell(processes, ros_env, tmp_path, f'/hw_eof_{ros_domain_id}')
    operator = Operator(cell, ports['control'], close_at_prompt=True)
    operator.start()
    assert cell.popen.wait(timeout=120) == int(Outcome.ABORTED), '\n'.join(operator.lines[-30:])
    operator.join(5)
    failure = [line for line in operator.lines if line.startswith('run_cell: FAILED')]
    assert len(failure) == 1 and 'end of input' in failure[0] and 'leg 1/2' in failure[0]
    table = [m.msg for m in BagReader(tmp_path / 'run' / 'bag').messages(
        [f'/hw_eof_{ros_domain_id}/table/state'])]
    assert np.max(np.abs([m.omega_rad_s for m in table])) < 0.02   # the table never moved


def test_a_port_with_the_wrong_device_is_one_line_and_nothing_moves(tmp_path, ros_env, processes):
    ports = _start_hardware(processes, ros_env, tmp_path)
    document = yaml.safe_load((tmp_path / 'ports.yaml').read_text())
    document['motor'] = ports['imu']   # the IMU's stream where the speed controller should answer
    document['imu'] = ports['motor']
    (tmp_path / 'ports.yaml').write_text(yaml.safe_dump(document))
    cell = _cell(processes, ros_env, tmp_path, '/hw_wrong')
    out, err = cell.popen.communicate(input=b'', timeout=120)   # and nobody at the terminal
    failure = [line for line in err.decode().splitlines() if line.startswith('run_cell: FAILED')]
    assert cell.popen.returncode == int(Outcome.NODE_FAILURE) and len(failure) == 1, err.decode()[-3000:]
    assert 'motor_command' in failure[0] or 'imu_driver' in failure[0]
