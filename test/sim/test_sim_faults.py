"""Fault injection on the control pty (FAULT RUNAWAY / ENCODER_GAIN / ENCODER_FREEZE / CLEAR, STATE?).

The pty tests drive the rig as the cell does: the control port with pyserial, the motor with the
real MotorDriver, the encoder with the real EncoderDriver. The rig-level tests at the end check the
same faults' exact numbers in fast mode.
"""

import math
import re
import time
from pathlib import Path

import numpy as np
import pytest
import serial

from calib_rig.core.kinematics import (
    ENCODER_COUNTS_PER_REV as P,
    m_method_omega_rad_s,
    velocity_resolution_rad_s,
    wrapped_count_difference,
)
from calib_rig.core.parameters import load_truth
from calib_rig.devices.encoder_driver import EncoderDriver, EncoderSample
from calib_rig.devices.imu_driver import ImuDriver
from calib_rig.devices.motor_driver import MotorDriver
from calib_rig.devices.motor_protocol import MotorCommand, MotorCommandKind, MotorErrorCode, MotorReplyKind
from calib_rig.sim.config import RigConfig
from calib_rig.sim.errors import SimError
from calib_rig.sim.pty_server import RigPtyServer
from calib_rig.sim.rig import RigOutput, SimulatedRig

REPO = Path(__file__).resolve().parents[2]
NOISELESS = load_truth(REPO / 'config' / 'truth' / 'noiseless.yaml')
T_S = 0.002
Q_V = velocity_resolution_rad_s(sample_period_s=T_S)
OMEGA_MAX = RigConfig().motor.table_rating_rad_s  # the motor's no-load speed at the table, 36.65 rad/s
BRAKE = RigConfig().controller.estop_decel_rad_s2  # 5 rad/s²
IMU_RATE_HZ = RigConfig().imu.sample_rate_hz  # the simulator's default, which the drivers are told
LOG_LINE = re.compile(r'^sim t=\d+\.\d{3} s: FAULT .+$')


@pytest.fixture
def log() -> list[str]:
    """What the server logs (stderr otherwise), one line per FAULT command."""
    return []


@pytest.fixture
def server(log):
    rig = SimulatedRig(config=RigConfig(), truth=NOISELESS, seed=11)
    srv = RigPtyServer(rig, record_outputs=True, log=log.append)
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()
    assert srv.error is None


class Control:
    """The control pty as a test sends it one line and reads one reply."""

    def __init__(self, port: serial.Serial):
        self.port = port

    def __call__(self, line: str) -> str:
        self.port.write(line.encode() + b'\n')
        reply = self.port.readline().decode()
        assert reply.endswith('\n'), f'no reply to {line!r}'
        return reply.strip()

    def state(self) -> dict[str, object]:
        reply = self('STATE?')
        match = re.fullmatch(r'OK t=(\S+) omega=(\S+) angle=(\S+) faults=(\S+)', reply)
        assert match, reply
        t, omega, angle, faults = match.groups()
        return {'t': float(t), 'omega': float(omega), 'angle': float(angle),
                'faults': [] if faults == 'none' else faults.split(',')}


def open_control(srv: RigPtyServer) -> serial.Serial:
    return serial.Serial(srv.ports.control, timeout=2.0)


def pump(seconds, *, motor=None, encoder=None, imu=None):
    """Read the streams for ``seconds``, querying the motor (the host's keep-alive) every 0.1 s."""
    enc, acc, statuses = [], [], []
    end, next_query = time.monotonic() + seconds, 0.0
    while time.monotonic() < end:
        if encoder is not None:
            enc += encoder.read_samples(0.01)
        if imu is not None:
            acc += imu.read_samples(0.0 if encoder is not None else 0.01)
        if encoder is None and imu is None:
            time.sleep(0.01)
        if motor is not None and time.monotonic() > next_query:
            statuses.append(motor.query())
            next_query = time.monotonic() + 0.1
    return enc, acc, statuses


def m_method(samples: list[EncoderSample]):
    """(k of each interval's end, M-method ω over it) for consecutive samples."""
    k = np.array([s.sample_counter for s in samples])
    counts = np.array([s.position_counts for s in samples])
    assert np.all(np.diff(k) == 1)
    return k[1:], m_method_omega_rad_s(wrapped_count_difference(counts[1:], counts[:-1]), sample_period_s=T_S)


# --- pty level ----------------------------------------------------------------------------------------


def test_runaway_ignores_stop_and_is_braked_by_estop(server, log):
    with (open_control(server) as port,
          MotorDriver(server.ports.motor, max_speed_rad_s=18.0, max_ramp_rad_s2=1.43) as motor,
          EncoderDriver(server.ports.encoder, sample_period_s=T_S) as encoder):
        control = Control(port)
        motor.enable()
        motor.set_ramp(1.4)
        motor.set_speed(1.0)
        pump(1.0, motor=motor, encoder=encoder)
        assert control('FAULT RUNAWAY 4.0') == 'OK'
        start = control.state()
        assert start['faults'] == ['RUNAWAY']
        motor.stop()  # acknowledged, and ignored
        motor.set_speed(0.5)
        motor.set_ramp(0.5)
        enc, _, statuses = pump(1.0, motor=motor, encoder=encoder)
        status = motor.query()
        during = control.state()
        # Both channels see the table accelerate at α = 4 rad/s² (a 1 ms loop latency aside).
        assert during['omega'] - start['omega'] == pytest.approx(4.0 * (during['t'] - start['t']), abs=0.05)
        assert during['omega'] > 4.5
        assert status.omega_rad_s == pytest.approx(during['omega'], abs=0.05)
        assert status.fault_code is MotorErrorCode.NONE and status.enabled
        assert all(b.omega_rad_s > a.omega_rad_s for a, b in zip(statuses, statuses[1:]))
        # The encoder's channel sees the same: its M-method ω climbs at 4 rad/s² past 4.5 rad/s.
        k, omega_m = m_method([s for s in enc if s.sample_counter * T_S > start['t'] + 0.01])
        assert len(k) > 300 and omega_m[-20:].mean() > 4.5
        assert np.polyfit(k * T_S, omega_m, 1)[0] == pytest.approx(4.0, abs=0.05)

        motor.emergency_stop()
        braked_from = control.state()
        while (now := control.state())['omega'] != 0.0:
            assert now['t'] - braked_from['t'] < 3.0, now
            motor.query()
            time.sleep(0.02)
        # The brake's 5 rad/s² stops it; the runaway is still injected but the latch holds the brake.
        assert now['t'] - braked_from['t'] == pytest.approx(braked_from['omega'] / BRAKE, abs=0.05)
        motor.stop()
        pump(0.2, motor=motor)
        status, after = motor.query(), control.state()
    assert status.fault_code is MotorErrorCode.ESTOP_ACTIVE and not status.enabled and status.omega_rad_s == 0.0
    assert after['omega'] == 0.0 and after['faults'] == ['RUNAWAY']
    assert log and LOG_LINE.match(log[0]) and log[0].endswith('FAULT RUNAWAY 4.0 applied')


def test_encoder_gain_makes_the_speed_channels_disagree_by_the_gain(server, log):
    gain = 1.5
    with (open_control(server) as port,
          MotorDriver(server.ports.motor, max_speed_rad_s=18.0, max_ramp_rad_s2=1.43) as motor,
          EncoderDriver(server.ports.encoder, sample_period_s=T_S) as encoder):
        control = Control(port)
        motor.enable()
        motor.set_ramp(1.4)
        motor.set_speed(2.0)
        enc_before, _, _ = pump(2.5, motor=motor, encoder=encoder)  # 1.43 s of ramp, then the lag decays
        before = control.state()
        assert control(f'FAULT ENCODER_GAIN {gain}') == 'OK'
        applied = control.state()
        enc_gain, _, statuses = pump(0.6, motor=motor, encoder=encoder)
        assert control('FAULT CLEAR') == 'OK'
        cleared = control.state()
        enc_after, _, _ = pump(0.4, motor=motor, encoder=encoder)
    truth = RigOutput.concatenate(server.take_outputs())
    true_angle = dict(zip((f.sample_counter for f in truth.encoder_frames), truth.encoder_motion.angle_rad))
    assert applied['faults'] == ['ENCODER_GAIN'] and cleared['faults'] == []
    assert encoder.stats.lost_frames == 0

    def true_mean_omega(k_end):
        return np.array([(true_angle[k] - true_angle[k - 1]) / T_S for k in k_end])

    # Before: the M-method ω is the true mean speed within Q_v.
    k, omega_m = m_method([s for s in enc_before if s.sample_counter * T_S <= before['t']][-200:])
    assert np.abs(omega_m - true_mean_omega(k)).max() < Q_V
    # Under the fault: exactly gain × the true mean speed (within Q_v), while the controller's ω is the truth.
    k, omega_m = m_method([s for s in enc_gain if s.sample_counter * T_S > applied['t']])
    assert len(k) > 200
    assert np.abs(omega_m - gain * true_mean_omega(k)).max() < Q_V
    reported = np.array([s.omega_rad_s for s in statuses])
    assert reported == pytest.approx(2.0, abs=0.01)  # the table and the controller's channel are unchanged
    assert omega_m.mean() / reported.mean() == pytest.approx(gain, rel=2e-3)
    assert omega_m.mean() - reported.mean() == pytest.approx((gain - 1) * 2.0, abs=0.01)
    # Cleared: the absolute encoder reports the true angle again, frame by frame.
    late = [s for s in enc_after if s.sample_counter * T_S > cleared['t']]
    assert len(late) > 100
    for s in late:
        assert s.position_counts == math.floor(true_angle[s.sample_counter] / (2 * math.pi) * P) % P
    assert any(line.endswith(f'FAULT ENCODER_GAIN {gain} applied') for line in log)
    assert log[-1].endswith('FAULT CLEAR applied (cleared: ENCODER_GAIN)')


def test_encoder_freeze_stops_the_frames_and_clear_resumes_them(server, log):
    with (open_control(server) as port,
          MotorDriver(server.ports.motor, max_speed_rad_s=18.0, max_ramp_rad_s2=1.43) as motor,
          EncoderDriver(server.ports.encoder, sample_period_s=T_S) as encoder,
          ImuDriver(server.ports.imu, sample_rate_hz=IMU_RATE_HZ, range_mps2=18.0 * 9.80665) as imu):
        control = Control(port)
        motor.enable()
        motor.set_speed(0.5)
        enc, _, _ = pump(0.3, motor=motor, encoder=encoder, imu=imu)
        assert len(enc) > 100
        assert control('FAULT ENCODER_FREEZE') == 'OK'
        frozen = control.state()
        in_flight, _, _ = pump(0.1, motor=motor, encoder=encoder, imu=imu)
        silent, acc, statuses = pump(0.5, motor=motor, encoder=encoder, imu=imu)
        still = control.state()
        assert control('FAULT CLEAR') == 'OK'
        cleared = control.state()
        resumed, _, _ = pump(0.3, motor=motor, encoder=encoder, imu=imu)
    assert frozen['faults'] == ['ENCODER_FREEZE'] and cleared['faults'] == []
    assert all(s.sample_counter * T_S <= frozen['t'] for s in in_flight)  # only what was sent before the fault
    assert silent == []
    # The rest goes on: the IMU streams, the controller answers, the table turns.
    assert len(acc) > 80 and len(statuses) >= 4 and all(s.omega_rad_s > 0.1 for s in statuses)
    assert still['angle'] > frozen['angle']
    # Nothing from the hung time is sent late; the first frame is the first one due after the clear.
    assert len(resumed) > 100 and still['t'] < resumed[0].sample_counter * T_S <= cleared['t'] + T_S
    assert np.all(np.diff([s.sample_counter for s in resumed]) == 1)
    assert encoder.stats.lost_frames > 0.5 / T_S  # the counter ran on while the card was hung
    assert [line.split(': ', 1)[1] for line in log] == [
        'FAULT ENCODER_FREEZE applied', 'FAULT CLEAR applied (cleared: ENCODER_FREEZE)']


def test_state_reports_the_truth_and_every_active_fault(server, log):
    with open_control(server) as port:
        control = Control(port)
        rest = control.state()
        assert rest['omega'] == 0.0 and rest['angle'] == 0.0 and rest['faults'] == []
        assert 0.0 <= rest['t'] <= float(control('TIME?').split()[1])
        for line in ('FAULT ENCODER_FREEZE', 'FAULT ENCODER_GAIN -2', 'FAULT RUNAWAY 2.0'):
            assert control(line) == 'OK'
        time.sleep(0.3)
        spinning = control.state()
        assert spinning['faults'] == ['RUNAWAY', 'ENCODER_GAIN', 'ENCODER_FREEZE']
        # At least 0.25 of the 0.3 s waited here reached the sim's clock: a command is handled at the time its
        # loop iteration began, which may be before it arrived (on a loaded machine 0.5998 rad/s was seen).
        assert 0.25 * 2.0 <= spinning['omega'] <= (spinning['t'] - rest['t']) * 2.0  # + at rest
        assert spinning['angle'] > 0.0
        assert control('FAULT CLEAR') == 'OK'
        after = control.state()
        assert after['faults'] == [] and after['omega'] > 0.0  # the runaway's speed stays
        assert control('FAULT CLEAR') == 'OK'  # nothing to clear is not an error
    assert all(LOG_LINE.match(line) for line in log)
    assert [line.split(': ', 1)[1] for line in log] == [
        'FAULT ENCODER_FREEZE applied', 'FAULT ENCODER_GAIN -2 applied', 'FAULT RUNAWAY 2.0 applied',
        'FAULT CLEAR applied (cleared: RUNAWAY,ENCODER_GAIN,ENCODER_FREEZE)', 'FAULT CLEAR applied (cleared: none)']
    times = [float(line.split()[1].removeprefix('t=')) for line in log]
    assert times == sorted(times) and spinning['t'] <= times[3] <= after['t'] + 1e-3  # the first CLEAR


@pytest.mark.parametrize(('line', 'why'), [
    ('FAULT', 'FAULT needs a kind: one of RUNAWAY, ENCODER_GAIN, ENCODER_FREEZE, IMU_SILENT, CLEAR'),
    ('FAULT SMOKE', "unknown fault 'SMOKE'"),
    ('FAULT RUNAWAY', 'FAULT RUNAWAY needs 1 number <alpha_rad_s2>, got 0 arguments'),
    ('FAULT RUNAWAY 1 2', 'FAULT RUNAWAY needs 1 number <alpha_rad_s2>, got 2 arguments'),
    ('FAULT RUNAWAY fast', "FAULT RUNAWAY <alpha_rad_s2> is 'fast', not a number"),
    ('FAULT RUNAWAY -1', "FAULT RUNAWAY <alpha_rad_s2> must be > 0, got '-1'"),
    ('FAULT RUNAWAY 0', "FAULT RUNAWAY <alpha_rad_s2> must be > 0, got '0'"),
    ('FAULT RUNAWAY nan', "FAULT RUNAWAY <alpha_rad_s2> must be finite, got 'nan'"),
    ('FAULT ENCODER_GAIN', 'FAULT ENCODER_GAIN needs 1 number <gain>, got 0 arguments'),
    ('FAULT ENCODER_GAIN x2', "FAULT ENCODER_GAIN <gain> is 'x2', not a number"),
    ('FAULT ENCODER_GAIN inf', "FAULT ENCODER_GAIN <gain> must be finite, got 'inf'"),
    ('FAULT ENCODER_FREEZE now', "FAULT ENCODER_FREEZE takes no arguments, got 'now'"),
    ('FAULT CLEAR all', "FAULT CLEAR takes no arguments, got 'all'"),
    ('STATE? now', "STATE? takes no arguments, got 'now'"),
    ('SPIN 3', "unknown command 'SPIN' (known: MOUNT, TIME?, STATE?, FAULT)"),
])
def test_bad_commands_are_refused_naming_the_problem(server, log, line, why):
    with open_control(server) as port:
        control = Control(port)
        reply = control(line)
        assert reply.startswith('ERR ') and why in reply, reply
        assert control.state()['faults'] == []  # nothing was injected
        assert control('MOUNT 0 0 0') == 'OK'  # and the existing commands still work
        assert control('TIME?').startswith('TIME ')
    if line.startswith('FAULT'):
        assert len(log) == 1 and LOG_LINE.match(log[0])
        assert log[0].endswith(f'{line} refused: {reply.removeprefix("ERR ")}')
    else:
        assert log == []


# --- the rig, fast mode ---------------------------------------------------------------------------------


def command(kind, value=0.0):
    return MotorCommand(kind=kind, sequence=1, value=value)


def spinning_rig(omega_rad_s: float) -> SimulatedRig:
    rig = SimulatedRig(config=RigConfig(), truth=NOISELESS, seed=5)
    rig.run([(0.0, command(MotorCommandKind.ENABLE)), (0.0, command(MotorCommandKind.SET_RAMP, 1.4)),
             (0.0, command(MotorCommandKind.SET_SPEED, omega_rad_s))], until_time_s=3.0)
    assert rig.true_state().omega_rad_s == pytest.approx(omega_rad_s, abs=0.01)
    return rig


def test_runaway_accelerates_in_the_direction_of_motion_to_the_no_load_limit_and_holds_it():
    rig = spinning_rig(-1.0)
    rig.inject_runaway(10.0)
    out, replies = rig.run([(3.5, command(MotorCommandKind.STOP)), (3.6, command(MotorCommandKind.DISABLE)),
                            (3.7, command(MotorCommandKind.SET_SPEED, 1.0))], until_time_s=8.0)
    assert all(r.kind is MotorReplyKind.ACK for r in replies)
    motion = out.encoder_motion
    accelerating = (motion.time_s > 3.01) & (motion.time_s < 3.0 + (OMEGA_MAX - 1.0) / 10.0 - 0.01)
    assert motion.alpha_rad_s2[accelerating] == pytest.approx(-10.0)
    assert motion.omega_rad_s[motion.time_s > 7.0] == pytest.approx(-OMEGA_MAX, abs=1e-9)
    status = rig.drive_status()
    assert status.omega_rad_s == pytest.approx(-OMEGA_MAX) and status.enabled
    assert status.fault is MotorErrorCode.NONE and status.omega_setpoint_rad_s == pytest.approx(-1.0, abs=1e-3)


def test_runaway_is_braked_by_the_watchdog_when_the_host_falls_silent():
    rig = spinning_rig(1.0)
    rig.inject_runaway(2.0)
    rig.run([], until_time_s=6.0, keepalive_period_s=0.0)  # the last command went at 2.75 s
    status = rig.drive_status()
    assert status.fault is MotorErrorCode.WATCHDOG and status.omega_rad_s == 0.0
    assert rig.injected_faults == ('RUNAWAY',)


def test_cleared_runaway_keeps_its_speed_and_obeys_again():
    rig = spinning_rig(1.0)
    rig.inject_runaway(4.0)
    rig.run([(3.2, command(MotorCommandKind.STOP))], until_time_s=4.0)
    omega = rig.true_state().omega_rad_s
    assert omega == pytest.approx(1.0 + 4.0 * 1.0, abs=0.01)
    assert rig.clear_faults() == ('RUNAWAY',) and rig.injected_faults == ()
    held = omega + 4.0 * RigConfig().controller.integration_step_s  # the runaway drives the step under way
    rig.run([], until_time_s=4.5)
    assert rig.true_state().omega_rad_s == pytest.approx(held, abs=1e-9)  # held, not ramped to the old STOP
    rig.run([(4.5, command(MotorCommandKind.STOP))], until_time_s=5.5)
    # The 1.4 rad/s² ramp, tracked with the first-order loop's lag r τ (1 − e^(−t/τ)), τ = 0.2 s.
    assert rig.true_state().omega_rad_s == pytest.approx(held - 1.4 + 1.4 * 0.2 * (1 - math.exp(-5)), abs=2e-3)


def test_encoder_gain_positions_are_anchored_at_the_fault_and_wrap():
    rig = spinning_rig(3.0)
    rig.run([], until_time_s=3.5)
    anchor = rig.true_state().angle_rad
    rig.inject_encoder_gain(-2.5)
    out, _ = rig.run([], until_time_s=8.0)  # ~13.5 rad of table, −34 rad reported: several wraps
    reported = anchor + -2.5 * (out.encoder_motion.angle_rad - anchor)
    expected = np.mod(np.floor(reported / (2 * math.pi) * P), P)
    assert np.array_equal([f.position_counts for f in out.encoder_frames], expected)
    assert reported.min() < anchor - 4 * 2 * math.pi
    with pytest.raises(SimError, match='finite'):
        rig.inject_encoder_gain(math.nan)
    with pytest.raises(SimError, match='> 0'):
        rig.inject_runaway(-1.0)


def test_frozen_encoder_sends_nothing_and_resumes_at_the_present_sample():
    rig = spinning_rig(1.0)
    rig.inject_encoder_freeze()
    out, _ = rig.run([], until_time_s=4.0)
    # The IMU goes on: its samples of (3 s, 4 s], k / f_s.
    assert out.encoder_frames == [] and len(out.encoder_motion.time_s) == 0
    assert len(out.imu_bursts) == math.floor(4.0 * IMU_RATE_HZ) - math.floor(3.0 * IMU_RATE_HZ)
    rig.clear_faults()
    out, _ = rig.run([], until_time_s=4.1)
    assert [f.sample_counter for f in out.encoder_frames] == list(range(2001, 2051))
