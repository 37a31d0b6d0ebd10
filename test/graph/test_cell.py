"""The whole cell as real processes over real DDS: a complete run, a node killed, Ctrl-C, bad input.

Each test has a ROS domain of its own and a namespace of its own, and ends every
process it started by its pid (the `processes` fixture).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from calib_rig.bag.reader import BagReader
from calib_rig.cell.runner import NICENESS, REALTIME_PRIORITY, UNPRIVILEGED_SHIFT
from calib_rig.core.cell_config import CellConfig, load_cell_config
from calib_rig.core.reference import ReferenceModel
from calib_rig.core.results import read_calibration

REPO = Path(__file__).resolve().parents[2]
SHORT_PLAN = REPO / 'config' / 'plans' / 'short.yaml'
CELL = [sys.executable, '-m', 'calib_rig.cell']
CELL_TOPICS = ('imu/data_raw', 'imu/reference', 'table/state', 'motor/state',
               'calibration/error_state', 'calibration/result')


def _wait_for(predicate, timeout_s: float, what: str, proc=None):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        if proc is not None and not proc.alive():
            pytest.fail(f'the cell runner exited ({proc.popen.returncode}) while waiting for {what}')
        time.sleep(0.1)
    pytest.fail(f'timed out after {timeout_s} s waiting for {what}')


def _log_says(path: Path, text: str) -> bool:
    return path.is_file() and text in path.read_text(errors='replace')


def test_complete_run_records_every_topic_and_an_integrator_hears_the_imu(tmp_path, ros_env, ros_domain_id,
                                                                         processes):
    namespace = f'/cell_test_{ros_domain_id}'
    listener = processes.start(
        'integrator', [sys.executable, str(REPO / 'test' / 'scripts' / 'integrator_imu_listener.py'),
                       f'{namespace}/imu/data_raw', '300'],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    run_dir = tmp_path / 'run'
    cell = processes.start('cell', CELL + ['--plan', str(SHORT_PLAN), '--seed', '3', '--namespace', namespace,
                                           '--out', str(run_dir), '--operator', 'A. Tester'],
                           env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = cell.popen.communicate(timeout=240)
    # The default truth has misalign_zy at 3/4 of its limit: the short plan's 2σ interval may straddle it.
    verdict = read_calibration(run_dir / 'calibration.yaml').verdict if (run_dir / 'calibration.yaml').is_file() else ''
    assert (cell.popen.returncode, verdict) in ((0, 'pass'), (11, 'inconclusive')), err.decode()[-3000:]
    assert 'calibration complete' in out.decode()
    # Not a terminal: plain progress lines every 10 s, no carriage-return frames.
    progress = [line for line in err.decode().splitlines() if line.startswith('leg ') or 'plan complete' in line]
    assert len(progress) >= 2 and '\r' not in err.decode(), err.decode()[-2000:]
    # The certificate and the bag's evidence, added once the recorder had closed the bag.
    report = (run_dir / 'report.md').read_text()
    assert '## Certificate' in report and 'A. Tester' in report and 'U (k = 2)' in report
    document = yaml.safe_load((run_dir / 'calibration.yaml').read_text())
    assert len(document['evidence']['content_sha256']) == 64 and document['run'] == {'complete': True}

    heard, listener_err = listener.popen.communicate(timeout=30)
    assert listener.popen.returncode == 0, listener_err.decode()
    imu = json.loads(heard.decode().strip().splitlines()[-1])
    assert imu['count'] == 300 and imu['frame_id'] == 'imu_link' and imu['stamps_increasing']
    assert imu['orientation_covariance_0'] == -1.0  # REP-145: orientation not measured
    assert imu['accel_covariance_diag'] == pytest.approx([0.1127 ** 2] * 3, rel=0.02)
    assert 9.0 < imu['min_norm'] and imu['max_norm'] < 40.0  # m/s², not g: gravity plus ≤ 22 m/s² centripetal

    for name in ('calibration.yaml', 'report.md', 'inputs.png', 'convergence.png', 'innovations.png',
                 'bag/metadata.yaml'):
        assert (run_dir / name).is_file(), name
    calibration = read_calibration(run_dir / 'calibration.yaml')
    assert calibration.observability['rank'] == 12
    for name, entry in calibration.simulation['error'].items():
        assert abs(entry['error_over_sigma']) < 4.0, (name, entry)

    bag = BagReader(run_dir / 'bag')
    counts = {topic: bag.topics[bag.resolve(topic)].count for topic in CELL_TOPICS}
    assert all(name.startswith(namespace) for name in bag.topics if name != '/diagnostics')
    # Every node's health went to /diagnostics, named under the cell's namespace.
    reporters = {status.name for message in bag.messages(['/diagnostics']) for status in message.msg.status}
    for node in ('imu_driver', 'encoder', 'reference_model', 'motor_command', 'estimator'):
        assert f'{namespace.strip("/")}/{node}' in reporters, reporters
    assert counts['calibration/result'] == 1
    # The IMU stream in the bag has no gap: every sample (1/f_s apart, the rate the run recorded) from the
    # first to the last.
    cell_config = load_cell_config(run_dir / 'cell_config.yaml')
    rate_hz = cell_config.sampling.imu_rate_hz
    guard_s = cell_config.nodes['estimator']['leg_end_guard_s']
    stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                       for m in _messages(bag, 'imu/data_raw')])
    assert len(stamps) == counts['imu/data_raw']
    assert np.max(np.diff(stamps)) < 1.5 / rate_hz
    assert len(stamps) == pytest.approx((stamps[-1] - stamps[0]) * rate_hz + 1, abs=1)
    table_stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                             for m in _messages(bag, 'table/state')])
    assert np.max(np.diff(table_stamps)) < 1.5 * 0.002
    used = calibration.estimator['n_pairs']
    # Every reference in the bag was paired, and nothing was lost on the way (calibration.yaml says so);
    # the result left out the last leg_end_guard_s (0.25 s: 205 pairs at 819.2 Hz) of each of the two legs.
    rejected = calibration.estimator['rejected']
    assert counts['imu/reference'] == used + rejected['leg_end_guard']
    guarded = guard_s * rate_hz
    assert 2 * (guarded - 1) <= rejected['leg_end_guard'] <= 2 * (guarded + 1), rejected
    assert rejected['imu_samples_lost'] == rejected['unpaired_reference'] == rejected['evicted'] == 0, rejected
    assert rejected['leg_samples_without_reference'] == rejected['leg_samples_after_last_reference'] == 0, rejected
    # ErrorState: at most one per batch the estimator reads, when the batch passes a 10th update.
    # (The live filter is not guarded: it updates with every pair made.)
    made = used + rejected['leg_end_guard']
    tenths = [m.msg.samples_used // 10 for m in bag.messages([bag.resolve('calibration/error_state')])]
    assert tenths and all(b > a for a, b in zip(tenths, tenths[1:])) and tenths[-1] <= made // 10
    assert counts['calibration/error_state'] == len(tenths) <= made // 10
    # The last ErrorState as an integrator reads it (packed by bag.fields.ErrorStatePacker, read by rosbags).
    last_state = list(bag.messages([bag.resolve('calibration/error_state')]))[-1].msg
    covariance = np.asarray(last_state.covariance).reshape(12, 12)
    assert last_state.header.frame_id == 'imu_link' and last_state.information_rank == 12
    assert (last_state.leg_index, last_state.leg_name) == (1, 'inverted'), last_state.leg_name
    assert np.array_equal(np.sqrt(np.diag(covariance)), last_state.sigma) and np.allclose(covariance, covariance.T)
    # The estimator used the samples taken while a leg ran: the plan's 34 s of legs.
    assert 34 * rate_hz * 0.9 < used < counts["imu/data_raw"]
    _offline_reference_equals_live(bag, cell_config)


def _offline_reference_equals_live(bag: BagReader, config: CellConfig) -> None:
    """The recorded streams through core.reference.ReferenceModel, the offline pipeline's step: what the node sent.

    The node and the offline pipeline run the same class; fed the encoder, IMU and motor streams the
    node heard, in the recorder's order, it gives the very references the node published, to the bit.
    """
    model = ReferenceModel(config.plan, half_window_s=config.nodes['reference_model']['half_window_s'],
                           encoder_sample_period_s=config.sampling.encoder_sample_period_s,
                           pending_timeout_s=config.nodes['reference_model']['pending_timeout_s'],
                           gravity_mps2=config.site.gravity_mps2)
    offline = []
    topics = {bag.resolve(t): t for t in ('imu/data_raw', 'table/state', 'motor/state')}
    for message in bag.messages(list(topics)):
        kind, msg = topics[message.topic], message.msg
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if kind == 'imu/data_raw':
            offline += model.add_imu(stamp_ns=stamp)
        elif kind == 'table/state':
            offline += model.add_encoder(stamp_ns=stamp, angle_rad=msg.angle_rad)
        else:
            offline += model.add_motor_state(stamp_ns=stamp, state=msg.state, leg_index=msg.leg_index)
    live = {m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec:
            (m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z)
            for m in _messages(bag, 'imu/reference')}
    assert [r.stamp_ns for r in offline] == sorted(live)
    assert all(tuple(float(v) for v in r.accel_mps2) == live[r.stamp_ns] for r in offline)


def _messages(bag: BagReader, topic: str):
    return (message.msg for message in bag.messages([bag.resolve(topic)]))


def _start_and_wait_for_running(tmp_path, ros_env, ros_domain_id, processes):
    run_dir = tmp_path / 'run'
    cell = processes.start('cell', CELL + ['--plan', str(SHORT_PLAN), '--namespace', f'/cell_kill_{ros_domain_id}',
                                           '--out', str(run_dir), '--quiet'],
                           env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    motor_log = run_dir / 'logs' / 'motor_command.log'
    _wait_for(lambda: _log_says(motor_log, 'leg 0 (upright) running'), 60, 'the first leg to run', cell)
    time.sleep(3.0)  # the table is spinning up
    return cell, run_dir


def _assert_table_at_rest_at_the_end(run_dir: Path) -> None:
    """The runner ended the processes only once the table was at rest: the encoder's last word is |ω| ≈ 0."""
    table = list(_messages(BagReader(run_dir / 'bag'), 'table/state'))
    assert abs(table[-1].omega_rad_s) < 0.02 and max(abs(m.omega_rad_s) for m in table) > 0.5   # it had turned


def _last_motor_state(run_dir: Path):
    bag = BagReader(run_dir / 'bag')
    return list(_messages(bag, 'motor/state'))[-1]


def test_killing_a_node_stops_the_table_and_fails_the_run_naming_it(tmp_path, ros_env, ros_domain_id, processes):
    cell, run_dir = _start_and_wait_for_running(tmp_path, ros_env, ros_domain_id, processes)
    pids = yaml.safe_load((run_dir / 'pids.yaml').read_text())
    os.kill(pids['imu_driver'], signal.SIGKILL)
    out, err = cell.popen.communicate(timeout=90)
    assert cell.popen.returncode == 21, err.decode()   # Outcome.NODE_FAILURE
    assert 'imu_driver' in err.decode(), err.decode()
    _assert_table_at_rest_at_the_end(run_dir)
    # The interlock saw the IMU go silent and stopped the table before the runner ended everything.
    last = _last_motor_state(run_dir)
    assert last.state == 4 and last.omega_command_rad_s == 0.0  # STATE_FAULT
    assert 'IMU' in last.fault_reason or 'stopped on request' in last.fault_reason
    assert (run_dir / 'bag' / 'metadata.yaml').is_file()  # the bag was closed
    for _name, pid in pids.items():
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_killing_the_encoder_the_runner_judges_rest_by_the_controller_alone(tmp_path, ros_env, ros_domain_id,
                                                                           processes):
    # The runner reads the encoder only once it asks whether the table is at rest (CellMonitor.listen_to_encoder);
    # a dead encoder is never heard, and after ENCODER_JOIN_S the controller's speed alone says rest.
    cell, run_dir = _start_and_wait_for_running(tmp_path, ros_env, ros_domain_id, processes)
    pids = yaml.safe_load((run_dir / 'pids.yaml').read_text())
    os.kill(pids['encoder'], signal.SIGKILL)
    out, err = cell.popen.communicate(timeout=90)
    assert cell.popen.returncode == 21, err.decode()   # Outcome.NODE_FAILURE
    assert 'encoder' in err.decode() and 'ending the cell anyway' not in err.decode(), err.decode()
    last = _last_motor_state(run_dir)
    assert last.state == 4 and last.omega_command_rad_s == 0.0  # STATE_FAULT
    assert abs(last.omega_reported_rad_s) < 0.02, last      # at rest by the controller when the cell ended
    for _name, pid in pids.items():
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_ctrl_c_stops_the_table_first_then_everything(tmp_path, ros_env, ros_domain_id, processes):
    cell, run_dir = _start_and_wait_for_running(tmp_path, ros_env, ros_domain_id, processes)
    # Meanwhile: the interlock first, then the samples' path, then the rest (runner.NICENESS), on every thread.
    shift = 0 if os.geteuid() == 0 else UNPRIVILEGED_SHIFT
    for name, pid in yaml.safe_load((run_dir / 'pids.yaml').read_text()).items():
        threads = [int(task.name) for task in Path(f'/proc/{pid}/task').iterdir()]
        assert {os.getpriority(os.PRIO_PROCESS, t) for t in threads} == {NICENESS.get(name, 0) + shift}, name
        # The interlock's chain (the motor node and the encoder node) in the real-time class, on every thread;
        # the rest in the normal one. Without the right to it (not root) every thread is normal.
        priority = REALTIME_PRIORITY.get(name) if os.geteuid() == 0 else None
        policies = {(os.sched_getscheduler(t), os.sched_getparam(t).sched_priority) for t in threads}
        assert policies == ({(os.SCHED_FIFO, priority)} if priority else {(os.SCHED_OTHER, 0)}), (name, policies)
    assert set(REALTIME_PRIORITY) == {'motor_command', 'encoder'}
    assert NICENESS['motor_command'] < NICENESS['estimator'] < NICENESS.get('recorder', 0)
    cell.popen.send_signal(signal.SIGINT)
    out, err = cell.popen.communicate(timeout=90)
    assert cell.popen.returncode == 130, err.decode()
    assert 'interrupted' in err.decode()
    _assert_table_at_rest_at_the_end(run_dir)
    assert _log_says(run_dir / 'logs' / 'motor_command.log', 'stopped on request (motor/stop)')
    last = _last_motor_state(run_dir)
    assert last.state == 4 and last.omega_command_rad_s == 0.0
    assert (run_dir / 'bag' / 'metadata.yaml').is_file()


def test_a_runner_killed_outright_takes_every_process_with_it_and_the_bag_is_closed(
        tmp_path, ros_env, ros_domain_id, processes):
    """SIGKILL of the runner alone (not its group; the OOM killer does this): each node, the recorder and the
    simulator are sent SIGTERM by the kernel (end_with_runner), so none goes on turning the table, and the
    recorder closes the bag."""
    cell, run_dir = _start_and_wait_for_running(tmp_path, ros_env, ros_domain_id, processes)
    pids = yaml.safe_load((run_dir / 'pids.yaml').read_text())
    assert {'simulator', 'recorder', 'motor_command', 'estimator'} <= set(pids), pids
    os.kill(cell.pid, signal.SIGKILL)
    cell.popen.communicate(timeout=30)

    def alive() -> list[str]:
        """Names still running (an ended orphan is a zombie until pid 1 reaps it: ended)."""
        out = []
        for name, pid in pids.items():
            try:
                state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
            except (FileNotFoundError, ProcessLookupError):
                continue
            if state != 'Z':
                out.append(name)
        return out

    _wait_for(lambda: not alive(), 30, 'every process of the killed runner to end', None)
    assert (run_dir / 'bag' / 'metadata.yaml').is_file()   # closed by the recorder, not recovered
    with BagReader(run_dir / 'bag') as bag:
        assert bag.topics[bag.resolve('imu/data_raw')].count > 0


BAD_INPUT = ['speed_above_limit', 'unknown_plan_key', 'missing_port', 'parameter_out_of_range', 'misspelled_key',
             'spec_for_8_g', 'rate_given_as_parameter']


@pytest.mark.parametrize('case', BAD_INPUT)
def test_bad_input_fails_at_start_with_one_line(case, tmp_path, ros_env, processes):
    args = ['--out', str(tmp_path / 'run'), '--quiet']
    params = yaml.safe_load((REPO / 'config' / 'cell.yaml').read_text())
    if case == 'speed_above_limit':
        plan = yaml.safe_load(SHORT_PLAN.read_text())
        plan['legs'][0]['profile'][1]['ramp_to_rad_s'] = 31.8  # 304 RPM, the thesis's speed: 46 g at 0.45 m
        (tmp_path / 'plan.yaml').write_text(yaml.safe_dump(plan))
        args += ['--plan', str(tmp_path / 'plan.yaml')]
        expected = ['plan.yaml', 'legs[0].profile[1].ramp_to_rad_s', 'limit']
    elif case == 'unknown_plan_key':
        plan = yaml.safe_load(SHORT_PLAN.read_text())
        plan['legs'][1]['mounting']['chi_deg'] = 3.0
        (tmp_path / 'plan.yaml').write_text(yaml.safe_dump(plan))
        args += ['--plan', str(tmp_path / 'plan.yaml')]
        expected = ['plan.yaml', 'chi_deg']
    elif case == 'missing_port':
        (tmp_path / 'ports.yaml').write_text('motor: /dev/ttyUSB_motor\nencoder: /dev/ttyUSB_enc\n'
                                             'imu: /dev/ttyUSB_imu\n'
                                             'imu_sample_rate_hz: 819.2\nencoder_sample_period_s: 0.002\n')
        args += ['--ports', str(tmp_path / 'ports.yaml'), '--plan', str(SHORT_PLAN)]
        expected = ['ports.yaml', '/dev/ttyUSB_motor', 'does not exist']
    elif case == 'spec_for_8_g':
        spec = yaml.safe_load((REPO / 'config' / 'sensors' / 'adis16400.yaml').read_text())
        spec['range_mps2'] = 8 * 9.80665
        (tmp_path / 'spec_8g.yaml').write_text(yaml.safe_dump(spec))
        args += ['--sensor-spec', str(tmp_path / 'spec_8g.yaml'),    # the two-mounting plan: 18 rad/s
                 '--plan', str(REPO / 'config' / 'plans' / 'default.yaml')]
        expected = ['default.yaml', 'spec_8g.yaml', 'exceeds the safe speed limit 12.47 rad/s']
    else:
        section = params['/**/motor_command']['ros__parameters']
        if case == 'parameter_out_of_range':
            section['stale_timeout_s'] = 100.0
            expected = ['cell.yaml', 'motor_command.ros__parameters.stale_timeout_s', 'outside']
        elif case == 'misspelled_key':
            section['stale_timout_s'] = section.pop('stale_timeout_s')
            expected = ['cell.yaml', 'unknown parameter', 'stale_timout_s']
        else:   # the IMU rate is the device's, not a parameter
            params['/**/imu_driver']['ros__parameters']['sample_rate_hz'] = 200.0
            expected = ['cell.yaml', 'imu_driver.ros__parameters.sample_rate_hz']
        (tmp_path / 'cell.yaml').write_text(yaml.safe_dump(params))
        args += ['--params', str(tmp_path / 'cell.yaml'), '--plan', str(SHORT_PLAN)]
    cell = processes.start('cell', CELL + args, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = cell.popen.communicate(timeout=90)
    text = err.decode()
    failure = [line for line in text.splitlines() if line.startswith('run_cell:')]
    assert len(failure) == 1, text
    for fragment in expected:
        assert fragment in failure[0], text
    assert cell.popen.returncode == 2 and not (tmp_path / 'run').exists()  # refused before anything started
