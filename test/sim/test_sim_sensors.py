"""Encoder and IMU models through the in-process rig (fast mode, no ptys)."""

import dataclasses
import math

import numpy as np
import pytest

from calib_rig.core.error_model import apply_errors
from calib_rig.core.kinematics import (
    ENCODER_COUNTS_PER_REV as P,
    mounting_transform,
    sensor_frame_input_mps2,
    specific_force_table_frame_mps2,
)
from calib_rig.core.parameters import SensorTruth, nominal_state
from calib_rig.devices.imu_protocol import ACCEL_MPS2_PER_LSB, DiagStat, accel_mps2_from_counts
from calib_rig.devices.motor_protocol import MotorCommand, MotorCommandKind, MotorErrorCode, MotorReplyKind
from calib_rig.sim.config import RigConfig, config_from_mapping
from calib_rig.sim.rig import SimulatedRig
from calib_rig.sim.sensors import encoder_position_counts

ERRORS = nominal_state()
ERRORS[:] = [0.0012, -0.002, 0.0008, 0.0015, -0.001, 0.0025, 1.004, 0.997, 1.006, 0.196, -0.118, 0.294]
NOISY = SensorTruth(state=ERRORS, noise_density_mps2_per_sqrt_hz=0.0049, bandwidth_hz=330.0)
NOISELESS = dataclasses.replace(NOISY, noise_density_mps2_per_sqrt_hz=0.0)


def spin(omega_rad_s, *, ramp_rad_s2=1.0, at_s=0.1):
    return [(0.0, MotorCommand(kind=MotorCommandKind.ENABLE, sequence=1)),
            (0.0, MotorCommand(kind=MotorCommandKind.SET_RAMP, sequence=2, value=ramp_rad_s2)),
            (at_s, MotorCommand(kind=MotorCommandKind.SET_SPEED, sequence=3, value=omega_rad_s))]


def test_encoder_quantisation_of_known_angles():
    count = 2 * math.pi / P
    cases = {0.0: 0, 1000.5 * count: 1000, 999.999 * count: 999, 2 * math.pi: 0, -1e-9: P - 1,
             (P - 0.5) * count: P - 1, 3 * 2 * math.pi + 123.5 * count: 123, -2 * math.pi - 0.5 * count: P - 1}
    for angle, counts in cases.items():
        assert encoder_position_counts(angle, counts_per_rev=P) == counts, angle
    assert list(encoder_position_counts(np.array([0.0, 2 * math.pi + 7.5 * count]), counts_per_rev=P)) == [0, 7]


def test_encoder_frames_sample_the_true_angle_every_ts_and_wrap():
    rig = SimulatedRig(config=RigConfig(), truth=NOISY, seed=1)
    output, replies = rig.run(spin(10.0, ramp_rad_s2=1.4), until_time_s=8.0)
    assert all(r.kind is MotorReplyKind.ACK for r in replies)
    motion = output.encoder_motion
    assert np.allclose(motion.time_s, np.arange(len(motion.time_s)) * 0.002)
    assert [f.sample_counter for f in output.encoder_frames] == list(range(len(motion.time_s)))
    counts = np.array([f.position_counts for f in output.encoder_frames])
    assert np.array_equal(counts, np.floor(motion.angle_rad / (2 * math.pi) * P).astype(np.int64) % P)
    assert motion.angle_rad[-1] > 4 * math.pi and counts.max() < P  # several revolutions, wrapped


def test_imu_noise_sigma_matches_appendix_c():
    # σ = 0.0049 · √(1.6 · 330) = 0.1126 m/s²; the 14-bit LSB adds LSB²/12 of variance.
    # 3 × 16 385 samples at rest: the sample σ has relative standard error 1/√(2N) = 0.32 %,
    # so 1.5 % is a ±4.7 SE tolerance.
    config = config_from_mapping({'imu': {'sample_rate_hz': 819.2}})
    rig = SimulatedRig(config=config, truth=NOISY, seed=7)
    output = rig.advance(20.0)
    measured = accel_mps2_from_counts(np.array([b.accel_counts for b in output.imu_bursts]))
    residual = measured - output.imu_expected_output_mps2
    sigma = 0.0049 * math.sqrt(1.6 * 330.0)
    assert rig.imu_noise_sigma_mps2 == pytest.approx(sigma)
    assert residual.size == 3 * 16385
    assert residual.std() == pytest.approx(math.sqrt(sigma ** 2 + ACCEL_MPS2_PER_LSB ** 2 / 12), rel=0.015)
    assert abs(residual.mean()) < 4 * sigma / math.sqrt(residual.size)


def test_noiseless_imu_is_the_error_model_quantised():
    rig = SimulatedRig(config=RigConfig(), truth=NOISELESS, seed=1)
    output, _ = rig.run(spin(6.0), until_time_s=8.0)
    measured = accel_mps2_from_counts(np.array([b.accel_counts for b in output.imu_bursts]))
    expected = apply_errors(ERRORS, output.imu_specific_force_sensor_mps2)
    assert np.abs(measured - expected).max() <= 0.5 * ACCEL_MPS2_PER_LSB + 1e-12
    # The true input is the kinematics of the true motion and the mounting.
    motion = output.imu_motion
    reference = sensor_frame_input_mps2(rig.transform, specific_force_table_frame_mps2(
        motion.omega_rad_s, motion.alpha_rad_s2, radius_m=0.45, table_angle_rad=motion.angle_rad))
    assert np.allclose(output.imu_specific_force_sensor_mps2, reference, atol=1e-12)
    assert np.allclose(motion.time_s, np.arange(len(motion.time_s)) / RigConfig().imu.sample_rate_hz)


def test_radius_error_and_tilt_reach_the_true_input():
    config = config_from_mapping({'geometry': {'radius_m': 0.45, 'radius_error_m': 0.002, 'tilt_rad': 0.0015,
                                               'tilt_azimuth_rad': 0.3}})
    rig = SimulatedRig(config=config, truth=NOISELESS, seed=1)
    output, _ = rig.run(spin(4.0), until_time_s=6.0)
    motion = output.imu_motion
    reference = sensor_frame_input_mps2(rig.transform, specific_force_table_frame_mps2(
        motion.omega_rad_s, motion.alpha_rad_s2, radius_m=0.452, table_angle_rad=motion.angle_rad,
        tilt_rad=0.0015, tilt_azimuth_rad=0.3))
    assert np.allclose(output.imu_specific_force_sensor_mps2, reference, atol=1e-12)


def test_mount_changes_the_sensor_frame_input_as_kinematics_predicts():
    rig = SimulatedRig(config=RigConfig(), truth=NOISELESS, seed=1)
    before = rig.advance(0.5)
    angles = dict(phi_rad=0.3, psi_rad=math.pi, theta_rad=-0.2)  # the block turned over
    rig.mount(**angles)
    after = rig.advance(1.0)
    gravity = np.array([0.0, 0.0, 9.80665])
    assert np.allclose(before.imu_specific_force_sensor_mps2, rig_default_transform() @ gravity)
    assert np.allclose(after.imu_specific_force_sensor_mps2, mounting_transform(**angles) @ gravity)
    assert after.imu_specific_force_sensor_mps2[0, 2] < 0  # z now sees −g·cos θ


def rig_default_transform():
    return mounting_transform(phi_rad=math.pi / 4, psi_rad=math.pi / 4, theta_rad=0.0)


def test_gyro_sees_the_table_rate_in_the_sensor_frame():
    rig = SimulatedRig(config=RigConfig(), truth=NOISELESS, seed=1)
    output, _ = rig.run(spin(3.0), until_time_s=6.0)
    gyro = np.array([b.gyro_counts for b in output.imu_bursts]) * math.radians(0.05)
    expected = output.imu_motion.omega_rad_s[:, None] * rig.transform[:, 2]
    assert np.abs(gyro - expected).max() < 5 * 0.02 + math.radians(0.05)  # 5 σ of the gyro noise + 1 LSB


def test_same_seed_same_bytes_different_seed_differs_chunking_irrelevant():
    def run(seed, chunks):
        rig = SimulatedRig(config=RigConfig(), truth=NOISY, seed=seed)
        outputs = [rig.run(spin(3.0), until_time_s=0.5, keepalive_period_s=0)[0]]
        outputs += [rig.advance(t) for t in np.linspace(0.5, 3.0, chunks + 1)[1:]]
        return b''.join(o.encoder_bytes() + o.imu_bytes() for o in outputs), \
            b''.join(o.imu_bytes() for o in outputs)

    all_a, imu_a = run(11, 1)
    all_b, imu_b = run(11, 1)
    assert all_a == all_b
    assert run(11, 37)[1] == imu_a  # the same stream however the time is cut
    assert run(12, 1)[1] != imu_a


def test_saturation_is_flagged():
    # Identity mount at r = 2 m: y sees ω² r = 288 m/s² at 12 rad/s, beyond the 14-bit ±267.5 m/s².
    config = config_from_mapping({'geometry': {'radius_m': 2.0, 'mount': {'phi_rad': 0, 'psi_rad': 0}}})
    rig = SimulatedRig(config=config, truth=NOISELESS, seed=1)
    output, _ = rig.run(spin(12.0, ramp_rad_s2=1.4), until_time_s=12.0)
    last = output.imu_bursts[-1]
    assert output.imu_accel_saturated[-1].tolist() == [False, True, False]
    assert last.accel_counts[1] == 8191 and last.error_alarm and last.diag_stat & DiagStat.OVERRANGE
    assert not output.imu_bursts[0].error_alarm


def test_motor_replies_follow_the_protocol():
    rig = SimulatedRig(config=RigConfig(), truth=NOISY, seed=1)
    schedule = [(0.0, MotorCommand(kind=MotorCommandKind.SET_SPEED, sequence=9, value=1.0)),
                *spin(50.0),
                (2.0, MotorCommand(kind=MotorCommandKind.SET_SPEED, sequence=4, value=2.0)),
                (6.0, MotorCommand(kind=MotorCommandKind.QUERY, sequence=5))]
    _, replies = rig.run(schedule, until_time_s=6.0)
    by_seq = {r.sequence: r for r in replies}
    assert by_seq[9].kind is MotorReplyKind.NAK and by_seq[9].error_code is MotorErrorCode.NOT_ENABLED
    assert by_seq[3].kind is MotorReplyKind.NAK and by_seq[3].error_code is MotorErrorCode.SPEED_OUT_OF_RANGE
    assert by_seq[4].kind is MotorReplyKind.ACK
    status = by_seq[5]
    assert status.kind is MotorReplyKind.STATUS and status.enabled and status.fault_code is MotorErrorCode.NONE
    assert status.omega_setpoint_rad_s == pytest.approx(2.0) and status.omega_rad_s == pytest.approx(2.0, abs=0.01)
    # Without keep-alives the watchdog stops a turning table.
    quiet = SimulatedRig(config=RigConfig(), truth=NOISY, seed=1)
    quiet.run(spin(2.0), until_time_s=3.0, keepalive_period_s=0)
    assert quiet.drive_status().fault is MotorErrorCode.WATCHDOG
