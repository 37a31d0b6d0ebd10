"""The interlock's worst-case reaction times, met with both cores saturated by a competing load.

Stated (README, "Running the cell"), from the fault to the motor node's FAULT state (the stop command
goes to the controller in the same tick, before that state is stamped):

- a stale stream (the encoder card hangs): stale_timeout_s + 0.15 s = 0.65 s;
- an overspeed (the drive runs away): 0.15 s after the first encoder sample above the limit;
- the two speed channels disagreeing (the encoder reads 30 % fast): 0.15 s after the fault.

The faults are injected on the simulated rig's control port (docs/protocols/sim_control.md). The
load is two busy processes, bounded in time, ended by pid; the runner starts the motor node at a
higher scheduling priority than the rest of the cell. Each fault is met with one sensor, and with
four sensors at 819.2 Hz, the cell's heaviest graph, on top of that load.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
import serial
import yaml

from calib_rig.bag.reader import BagReader
from calib_rig.cell.outcomes import Outcome

REPO = Path(__file__).resolve().parents[2]
PLAN = REPO / 'config' / 'plans' / 'short.yaml'
MARGIN_S = 0.15
BUSY = 'import time\nend = time.monotonic() + 300\nwhile time.monotonic() < end:\n    pass\n'
# The encoder reading 30 % fast parts the channels by 0.3 ω: beyond the 0.5 rad/s tolerance at once only
# from this speed on (below it the measured time would include the ramp's climb to 1.67 rad/s).
DISAGREEMENT_FROM_RAD_S = 2.5


def _stamp_s(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


# The cell's own heaviest graph: four sensors at the IMU's fastest rate (18 processes, both cores full
# without any other load, bench/several_sensors_graph.py), on top of the competing load.
FOUR_SENSORS = ['--sensors', '4', '--imu-rate-hz', '819.2']


def _encoder_view_age_run_max_ms(bag: BagReader) -> float:
    """The motor node's last word on how old the encoder's ω it judged was (its /diagnostics status)."""
    ages = [float(kv.value) for m in bag.messages(['/diagnostics']) for status in m.msg.status
            if status.name.endswith('motor_command') for kv in status.values if kv.key == 'encoder_view_age_run_max_ms']
    assert ages, 'the motor node reported no encoder_view_age_run_max_ms'
    return ages[-1]


@pytest.mark.parametrize('sensors', [1, 4], ids=['one_sensor', 'four_sensors_at_819Hz'])
@pytest.mark.parametrize('fault', ['stale', 'overspeed', 'disagreement'])
def test_the_interlock_reacts_in_time_under_load(fault, sensors, tmp_path, ros_env, ros_domain_id, processes):
    for k in range(2):   # both cores busy, for at most 300 s
        processes.start(f'load_{k}', [sys.executable, '-c', BUSY], env=ros_env)
    namespace = f'/react_{ros_domain_id}'
    run_dir = tmp_path / 'run'
    cell = processes.start('cell', [sys.executable, '-m', 'calib_rig.cell', '--plan', str(PLAN),
                                    '--namespace', namespace, '--out', str(run_dir), '--quiet',
                                    *(FOUR_SENSORS if sensors == 4 else [])],
                           env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    motor_log = run_dir / 'logs' / 'motor_command.log'
    # Starting 18 processes against the load takes longer than 6 (not a safety timing).
    deadline = time.monotonic() + (120 if sensors == 1 else 240)
    while not (motor_log.is_file() and 'leg 0 (upright) running' in motor_log.read_text(errors='replace')):
        assert cell.alive() and time.monotonic() < deadline, 'the first leg did not start'
        time.sleep(0.1)
    time.sleep(4.0)   # the table is turning (the short plan's first ramp)
    control = yaml.safe_load((run_dir / 'sim_ports.yaml').read_text())['control']
    command = {'stale': 'FAULT ENCODER_FREEZE', 'overspeed': 'FAULT RUNAWAY 4.0',
               'disagreement': 'FAULT ENCODER_GAIN 1.3'}[fault]
    with serial.Serial(control, timeout=2.0) as port:
        while fault == 'disagreement':     # the true speed, from the simulated rig
            port.write(b'STATE?\n')
            omega = float(port.readline().decode().split('omega=')[1].split()[0])
            if abs(omega) >= DISAGREEMENT_FROM_RAD_S:
                break
            assert cell.alive() and time.monotonic() < deadline + 30, f'the table never reached {omega} rad/s'
            time.sleep(0.02)
        port.write(f'{command}\n'.encode())
        assert port.readline().strip() == b'OK'
        applied_s = time.time()
    out, err = cell.popen.communicate(timeout=120)
    assert cell.popen.returncode == int(Outcome.ABORTED), err.decode()[-2000:]
    bag = BagReader(run_dir / 'bag')
    motor = [m.msg for m in bag.messages([bag.resolve('motor/state')])]
    faulted = next(m for m in motor if m.state == 4)
    table = [m.msg for m in bag.messages([bag.resolve('table/state')])]
    if fault == 'stale':
        # A hung encoder during a ramp: its last ω and the controller's part ways too, whichever comes first.
        assert 'encoder (table/state) stale' in faulted.fault_reason or 'disagree' in faulted.fault_reason, \
            faulted.fault_reason
        last_s = max(_stamp_s(m) for m in table if _stamp_s(m) <= _stamp_s(faulted))
        reaction_s, bound_s = _stamp_s(faulted) - last_s, 0.5 + MARGIN_S
    elif fault == 'overspeed':
        threshold = faulted.omega_limit_rad_s * 1.05
        over = [_stamp_s(m) for m in table if abs(m.omega_rad_s) > threshold]
        if sensors == 4 and 'disagree' in faulted.fault_reason and not (over and over[0] < _stamp_s(faulted)):
            # Under the heaviest load the runaway can part the two speed channels (the encoder's ω is
            # the later) before the encoder reads above the limit: the table stops before the overspeed.
            print(f'overspeed: stopped by the speed channels disagreeing, before any encoder sample above '
                  f'the limit ({faulted.fault_reason})')
            assert motor[-1].state == 4 and motor[-1].omega_command_rad_s == 0.0
            return
        assert 'exceeds the limit' in faulted.fault_reason, faulted.fault_reason
        reaction_s, bound_s = _stamp_s(faulted) - over[0], MARGIN_S
    else:
        assert 'disagree' in faulted.fault_reason, faulted.fault_reason
        reaction_s, bound_s = _stamp_s(faulted) - applied_s, MARGIN_S
    print(f'{fault}, {sensors} sensor(s): reaction {reaction_s * 1e3:.0f} ms (bound {bound_s * 1e3:.0f} ms); '
          f'the encoder view at most {_encoder_view_age_run_max_ms(bag):.0f} ms old')
    assert 0.0 <= reaction_s <= bound_s, (fault, reaction_s, faulted.fault_reason)
    # And the table was braked or stopped: the last motor state reads a stopped command.
    assert motor[-1].state == 4 and motor[-1].omega_command_rad_s == 0.0
