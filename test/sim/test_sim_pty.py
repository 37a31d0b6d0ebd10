"""The key round trip: simulated rig → real ptys → the real drivers (pyserial) → the physics back."""

import math
import os
import time
from pathlib import Path

import numpy as np
import pytest
import serial

from calib_rig.core.error_model import apply_errors
from calib_rig.core.kinematics import (
    ENCODER_COUNTS_PER_REV as P,
    m_method_omega_rad_s,
    mounting_transform,
    velocity_resolution_rad_s,
    wrapped_count_difference,
)
from calib_rig.core.parameters import load_truth
from calib_rig.devices.encoder_driver import EncoderDriver
from calib_rig.devices.encoder_protocol import EncoderFrameDecoder, EncoderStatus
from calib_rig.devices.imu_driver import ImuDriver
from calib_rig.devices.imu_protocol import ACCEL_MPS2_PER_LSB
from calib_rig.devices.motor_driver import MotorDriver
from calib_rig.sim.config import RigConfig
from calib_rig.sim.pty_server import RigPtyServer
from calib_rig.sim.rig import RigOutput, SimulatedRig

IMU_RATE_HZ = RigConfig().imu.sample_rate_hz   # the simulator's default, which the drivers are told

REPO = Path(__file__).resolve().parents[2]
NOISELESS = load_truth(REPO / 'config' / 'truth' / 'noiseless.yaml')
T_S = 0.002


@pytest.fixture
def server():
    rig = SimulatedRig(config=RigConfig(), truth=NOISELESS, seed=3)
    srv = RigPtyServer(rig, record_outputs=True)
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()
    assert srv.error is None


def collect(encoder, imu, *, seconds, motor=None):
    """Read both streams for ``seconds``, querying the motor (the host's keep-alive) every 0.2 s."""
    enc, acc = [], []
    end, next_query = time.monotonic() + seconds, 0.0
    while time.monotonic() < end:
        enc += encoder.read_samples(0.02) if encoder else []
        acc += imu.read_samples(0.0 if encoder else 0.02) if imu else []
        if motor is not None and time.monotonic() > next_query:
            motor.query()
            next_query = time.monotonic() + 0.2
    return enc, acc


def test_round_trip_through_ptys_and_drivers_returns_the_physics(server):
    ports = server.ports
    with MotorDriver(ports.motor, max_speed_rad_s=18.0, max_ramp_rad_s2=1.43) as motor, \
            EncoderDriver(ports.encoder, sample_period_s=T_S) as encoder, \
            ImuDriver(ports.imu, sample_rate_hz=IMU_RATE_HZ, range_mps2=18.0 * 9.80665) as imu:
        motor.enable()
        motor.set_ramp(1.4)
        motor.set_speed(4.0)
        enc, acc = collect(encoder, imu, seconds=2.5, motor=motor)
        status = motor.query()
    truth = RigOutput.concatenate(server.take_outputs())
    assert status.enabled and status.omega_rad_s > 2.0

    # Encoder: every received position is floor(θ/2π·P) mod P of the true angle at k·T_s ...
    true_angle = dict(zip((f.sample_counter for f in truth.encoder_frames), truth.encoder_motion.angle_rad))
    true_omega = dict(zip((f.sample_counter for f in truth.encoder_frames), truth.encoder_motion.omega_rad_s))
    assert len(enc) > 1000 and encoder.stats.lost_frames == 0
    for s in enc:
        assert s.position_counts == math.floor(true_angle[s.sample_counter] / (2 * math.pi) * P) % P
    # ... so the M-method ω is the true mean speed over each T_s within Q_v (eq. 3.2) ...
    k = np.array([s.sample_counter for s in enc])
    counts = np.array([s.position_counts for s in enc])
    assert np.all(np.diff(k) == 1)
    omega_m = m_method_omega_rad_s(wrapped_count_difference(counts[1:], counts[:-1]), sample_period_s=T_S)
    mean_true = np.array([(true_angle[b] - true_angle[a]) / T_S for a, b in zip(k[:-1], k[1:])])
    q_v = velocity_resolution_rad_s(sample_period_s=T_S)
    assert np.abs(omega_m - mean_true).max() < q_v
    # ... and that mean is the rig's true ω at the interval's ends, averaged (α piecewise constant).
    ends = np.array([(true_omega[a] + true_omega[b]) / 2 for a, b in zip(k[:-1], k[1:])])
    assert np.abs(mean_true - ends).max() < 1e-3
    assert omega_m.max() > 2.0

    # IMU: the driver's reading is apply_errors(truth, true input) to the 14-bit LSB (noise is zero).
    truth_input = dict(zip((b.sample_counter for b in truth.imu_bursts), truth.imu_specific_force_sensor_mps2))
    assert len(acc) > 400 and imu.stats.lost_frames == 0
    measured = np.array([s.accel_mps2 for s in acc])
    expected = apply_errors(NOISELESS.state, np.array([truth_input[s.sample_counter] for s in acc]))
    assert np.abs(measured - expected).max() <= 0.5 * ACCEL_MPS2_PER_LSB + 1e-9
    assert np.ptp(measured, axis=0).max() > 2.0  # the centripetal input really varied


def test_mount_via_the_control_pty(server):
    ports = server.ports
    g = np.array([0.0, 0.0, 9.80665])
    with (serial.Serial(ports.control, timeout=2.0) as control,
          ImuDriver(ports.imu, sample_rate_hz=IMU_RATE_HZ, range_mps2=18.0 * 9.80665) as imu):
        control.write(b'TIME?\n')
        word, value = control.readline().decode().split()
        assert word == 'TIME' and 0.0 <= float(value) <= server.sim_time_s + 0.1
        for bad in (b'MOUNT 1 2\n', b'MOUNT a b c\n', b'SPIN 3\n', b'MOUNT nan 0 0\n', b'MOUNT 0 0 0 SIDEWAYS\n'):
            control.write(bad)
            assert control.readline().startswith(b'ERR '), bad
        _, before = collect(None, imu, seconds=0.3)
        angles = dict(phi_rad=0.0, psi_rad=math.pi, theta_rad=0.1)  # the block inverted, slightly pitched
        control.write(b'MOUNT 0 0 0 TURNED\n')     # the sensor turned in the block: accepted
        assert control.readline() == b'OK\n'
        control.write(b'MOUNT %r %r %r\n' % (angles['phi_rad'], angles['psi_rad'], angles['theta_rad']))
        assert control.readline() == b'OK\n'
        control.write(b'TIME?\n')
        mounted_by_s = float(control.readline().split()[1])
        _, after = collect(None, imu, seconds=0.3)
    lsb = 0.5 * ACCEL_MPS2_PER_LSB + 1e-9
    old = apply_errors(NOISELESS.state, mounting_transform(phi_rad=math.pi / 4, psi_rad=math.pi / 4, theta_rad=0) @ g)
    new = apply_errors(NOISELESS.state, mounting_transform(**angles) @ g)
    assert before and np.abs(np.array([s.accel_mps2 for s in before]) - old).max() <= lsb
    late = [s for s in after if s.sample_counter / IMU_RATE_HZ > mounted_by_s]
    assert late and np.abs(np.array([s.accel_mps2 for s in late]) - new).max() <= lsb
    assert late[-1].accel_mps2[2] < -9.0  # z now points down


def test_readers_may_come_and_go_and_get_fresh_data(server):
    ports = server.ports
    for _ in range(3):
        with serial.Serial(ports.encoder, timeout=0.2) as port:
            assert len(port.read(120)) == 120
        time.sleep(0.2)  # the server sees the hang-up and drops what is unread
    assert server.running and server.port_stats()['encoder'].frames_dropped_no_reader > 0
    with EncoderDriver(ports.encoder, sample_period_s=T_S) as encoder:
        first = encoder.read_samples(1.0)[0]
    assert first.sample_counter * T_S >= server.sim_time_s - 0.1  # no stale frames from earlier readers


def test_a_reader_that_does_not_read_costs_frames_not_the_server():
    rig = SimulatedRig(config=RigConfig(), truth=NOISELESS, seed=3)
    with RigPtyServer(rig, time_scale=10.0, max_pending_bytes=2048) as srv:
        with serial.Serial(srv.ports.encoder, timeout=0.2) as port:
            time.sleep(0.8)  # 8 s of sim: 48 kB of frames against ~18 kB of kernel buffer + 2 kB queue
            stats = srv.port_stats()['encoder']
            assert srv.running and stats.frames_dropped_overrun > 0
            decoder, frames = EncoderFrameDecoder(), []
            end = time.monotonic() + 0.5
            while time.monotonic() < end:
                frames += decoder.feed(port.read(4096))
        assert srv.error is None
    assert any(f.status & EncoderStatus.TX_OVERRUN for f in frames)
    assert decoder.stats.bad_checksum == 0 and decoder.stats.truncated == 0  # only whole frames were dropped


def test_a_one_shot_writer_on_the_control_pty_is_heard(server):
    # `echo "MOUNT 0 3.14159 0" > <control pty>`: the writer closes at once; the command still acts.
    fd = os.open(server.ports.control, os.O_WRONLY | os.O_NOCTTY)
    try:
        os.write(fd, b'MOUNT 0 3.14159 0\n')
    finally:
        os.close(fd)
    deadline = time.monotonic() + 2.0
    while server.rig.mount_angles_rad != (0.0, 3.14159, 0.0):
        assert time.monotonic() < deadline, server.rig.mount_angles_rad
        time.sleep(0.01)
