"""The rig's imperfections from the rig file reach the simulated physics, each against a hand computation.

Frames (core.kinematics): the table frame at the sensor has axis 1 tangential (positive
rotation), axis 2 the inward normal, axis 3 up the spin axis, so the nominal point sits at
p = (0, −r, 0) from the spin axis; T (table → sensor) is R3(φ) R1(ψ) R2(θ). The hand
computations below build every vector and rotation from scratch (np.cross, explicit
matrices), not from the simulator's helpers. docs/rig_imperfections.md states the semantics.
"""

import dataclasses
import hashlib
import math
import re
import time
from pathlib import Path

import numpy as np
import pytest

from calib_rig.core.kinematics import mounting_transform
from calib_rig.core.parameters import SensorTruth, nominal_state
from calib_rig.devices.encoder_driver import EncoderDriver
from calib_rig.devices.errors import SampleRateMismatchError
from calib_rig.devices.imu_driver import ImuDriver
from calib_rig.devices.motor_protocol import MotorCommand, MotorCommandKind
from calib_rig.sim.config import RigConfig, config_from_mapping, load_rig_config
from calib_rig.sim.errors import SimConfigError
from calib_rig.sim.pty_server import RigPtyServer
from calib_rig.sim.rig import RigOutput, SimulatedRig

REPO = Path(__file__).resolve().parents[2]
RIG_FILE = REPO / 'config' / 'rig' / 'sim_rig.yaml'
ERRORS = nominal_state()
ERRORS[:] = [0.0012, -0.002, 0.0008, 0.0015, -0.001, 0.0025, 1.004, 0.997, 1.006, 0.196, -0.118, 0.294]
NOISY = SensorTruth(state=ERRORS, noise_density_mps2_per_sqrt_hz=0.0049, bandwidth_hz=330.0)
NOISELESS = SensorTruth(state=ERRORS, noise_density_mps2_per_sqrt_hz=0.0, bandwidth_hz=330.0)
G0 = 9.80665
F_S = 200.0      # the rate these tests sample at (each config here sets it; not the default)
T_S = 0.002


def spin(omega_rad_s, *, ramp_rad_s2=1.2, at_s=0.1):
    return [(0.0, MotorCommand(kind=MotorCommandKind.ENABLE, sequence=1)),
            (0.0, MotorCommand(kind=MotorCommandKind.SET_RAMP, sequence=2, value=ramp_rad_s2)),
            (at_s, MotorCommand(kind=MotorCommandKind.SET_SPEED, sequence=3, value=omega_rad_s))]


def frame_rotation(axis, angle):
    """The frame rotation about axis 0/1/2 by ``angle`` (components of a fixed vector in the turned frame)."""
    c, s = math.cos(angle), math.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i] = r[j, j] = c
    r[i, j], r[j, i] = s, -s
    return r


def hand_input(transform, omega, alpha, angle, *, radius, lever_arms=None, g=G0, tilt=0.0, azimuth=0.0):
    """a_i = e_iᵀ T (α × q_i + ω × (ω × q_i) + g up), q_i = (0, −r, 0) + Tᵀ l_i, for N motion samples."""
    lever_arms = np.zeros((3, 3)) if lever_arms is None else lever_arms
    out = np.empty((len(omega), 3))
    for n, (w, a, th) in enumerate(zip(omega, alpha, angle)):
        w_vec, a_vec = np.array([0.0, 0.0, w]), np.array([0.0, 0.0, a])
        # Up, fixed in space, in the table frame turned by (θ − azimuth) from where axis 1 points uphill.
        up = frame_rotation(2, th - azimuth) @ np.array([math.sin(tilt), 0.0, math.cos(tilt)])
        for i in range(3):
            q = np.array([0.0, -radius, 0.0]) + transform.T @ lever_arms[i]
            f = np.cross(a_vec, q) + np.cross(w_vec, np.cross(w_vec, q)) + g * up
            out[n, i] = transform[i] @ f
    return out


# --- the default rig is the rig it was -------------------------------------------------------------

# Recorded from the code before the imperfections existed (same scenario, seed, truth):
# sha256 of the encoder + IMU wire bytes, and of the float64 truth arrays.
DEFAULT_WIRE_SHA256 = '8abed3cb7f977f7b0127207825c6508e2da838e293e9bd466046609f32b9ebbb'
DEFAULT_TRUTH_SHA256 = '7e3de722762d5b2eba8d53c9b442acc2dfb63d82e28ace56a4c700f6091076b3'


def _default_scenario(config):
    rig = SimulatedRig(config=config, truth=NOISY, seed=2024)
    first, _ = rig.run(spin(5.0), until_time_s=3.0)
    rig.mount(phi_rad=0.3, psi_rad=2.0, theta_rad=-0.4)
    return RigOutput.concatenate([first, rig.advance(4.0)])


def _truth_digest(out):
    arrays = [out.imu_specific_force_sensor_mps2, out.imu_expected_output_mps2, out.imu_motion.time_s,
              out.imu_motion.angle_rad, out.imu_motion.omega_rad_s, out.imu_motion.alpha_rad_s2,
              out.encoder_motion.time_s, out.encoder_motion.angle_rad]
    return hashlib.sha256(b''.join(np.ascontiguousarray(a, dtype=np.float64).tobytes() for a in arrays)).hexdigest()


def _at_f_s(config):
    """The scenario's IMU at F_S, the rate the digests were recorded at (the default rate is now 819.2 Hz)."""
    return dataclasses.replace(config, imu=dataclasses.replace(config.imu, sample_rate_hz=F_S))


def test_the_default_rig_file_gives_bit_identical_output():
    from_file = _default_scenario(_at_f_s(load_rig_config(RIG_FILE)))
    built_in = _default_scenario(_at_f_s(RigConfig()))
    assert len(from_file.imu_bursts) == 801 and len(from_file.encoder_frames) == 2001
    assert hashlib.sha256(from_file.encoder_bytes() + from_file.imu_bytes()).hexdigest() == DEFAULT_WIRE_SHA256
    assert _truth_digest(from_file) == DEFAULT_TRUTH_SHA256
    assert from_file.encoder_bytes() + from_file.imu_bytes() == built_in.encoder_bytes() + built_in.imu_bytes()
    assert _truth_digest(built_in) == DEFAULT_TRUTH_SHA256


def test_the_rig_file_documents_every_imperfection_with_its_default():
    text = RIG_FILE.read_text()
    for key in ('radius_error_m: 0.0', 'lever_arms_m:', 'x: [0.0, 0.0, 0.0]', 'y: [0.0, 0.0, 0.0]',
                'z: [0.0, 0.0, 0.0]', 'block_angle_error_rad: [0.0, 0.0, 0.0]', 'tilt_rad: 0.0',
                'tilt_azimuth_rad: 0.0', 'time_offset_s: 0.0', 'clock_error_ppm: 0.0', 'site:',
                'gravity_mps2: 9.80665'):
        assert key in text, key
    config = load_rig_config(RIG_FILE)
    assert config.geometry.lever_arms_m.as_rows() == ((0.0,) * 3,) * 3
    assert config.geometry.block_angle_error_rad == (0.0, 0.0, 0.0)
    assert (config.imu.time_offset_s, config.imu.clock_error_ppm, config.site.gravity_mps2) == (0.0, 0.0, G0)


# --- geometry ----------------------------------------------------------------------------------------

LEVER_ARMS = {'x': [0.012, 0.003, -0.004], 'y': [-0.005, 0.009, 0.002], 'z': [0.003, -0.006, 0.015]}


def test_radius_error_and_lever_arms_give_each_axis_the_force_at_its_own_proof_mass():
    config = config_from_mapping({'geometry': {'radius_error_m': 0.003, 'lever_arms_m': LEVER_ARMS}})
    rig = SimulatedRig(config=config, truth=NOISELESS, seed=1)
    output, _ = rig.run(spin(5.0), until_time_s=8.0)
    motion = output.imu_motion
    arms = np.array([LEVER_ARMS[a] for a in 'xyz'])
    transform = mounting_transform(phi_rad=math.pi / 4, psi_rad=math.pi / 4, theta_rad=0.0)
    expected = hand_input(transform, motion.omega_rad_s, motion.alpha_rad_s2, motion.angle_rad, radius=0.453,
                          lever_arms=arms)
    actual = output.imu_specific_force_sensor_mps2
    np.testing.assert_allclose(actual, expected, rtol=1e-9, atol=1e-12)   # ramp and hold alike
    # In the hold (ω = 5 rad/s, α → 0) the size effect is real: ω² |d| ≈ 0.3 m/s² against a point sensor.
    hold = motion.time_s > 7.0
    assert np.all(np.abs(motion.omega_rad_s[hold] - 5.0) < 1e-6)
    point = hand_input(transform, motion.omega_rad_s[hold], motion.alpha_rad_s2[hold], motion.angle_rad[hold],
                       radius=0.453)
    assert np.abs(actual[hold] - point).max() > 0.1
    # ... and it is the centripetal force at the displaced point, axis by axis.
    for i in range(3):
        q = np.array([0.0, -0.453, 0.0]) + transform.T @ arms[i]
        centripetal = 25.0 * -np.array([q[0], q[1], 0.0]) + np.array([0.0, 0.0, G0])
        assert actual[hold][:, i] == pytest.approx(transform[i] @ centripetal, rel=1e-6)
    # The truth output is what the error model turns into the sensor output.
    assert np.allclose(output.imu_expected_output_mps2, actual @ np.array(
        [[1.004, 0.0012, -0.002], [0.0008, 0.997, 0.0015], [-0.001, 0.0025, 1.006]]).T - ERRORS[9:], atol=1e-12)


def test_block_angle_error_turns_the_sensor_about_the_block_axes_on_every_mounting():
    dx, dy, dz = 0.01, -0.02, 0.015
    config = config_from_mapping({'geometry': {'block_angle_error_rad': [dx, dy, dz]}})
    rig = SimulatedRig(config=config, truth=NOISELESS, seed=1)
    r_err = frame_rotation(2, dz) @ frame_rotation(1, dy) @ frame_rotation(0, dx)
    g_table = np.array([0.0, 0.0, G0])
    nominal = mounting_transform(phi_rad=math.pi / 4, psi_rad=math.pi / 4, theta_rad=0.0)
    at_rest = rig.advance(1.0).imu_specific_force_sensor_mps2
    assert np.allclose(at_rest, r_err @ nominal @ g_table, rtol=0, atol=1e-12)
    # To first order R_err = I − [δ]×: the gravity direction turns by −δ × (T g).
    first_order = nominal @ g_table - np.cross([dx, dy, dz], nominal @ g_table)
    assert np.abs(at_rest[0] - first_order).max() < 2 * G0 * 0.025 ** 2
    assert np.abs(at_rest[0] - nominal @ g_table).max() > 0.1
    assert np.array_equal(rig.transform, nominal) and np.allclose(rig.true_transform, r_err @ nominal, atol=1e-15)
    # Remounted, the block keeps its error.
    angles = dict(phi_rad=0.3, psi_rad=math.pi, theta_rad=-0.2)
    rig.mount(**angles)
    remounted = rig.advance(2.0).imu_specific_force_sensor_mps2
    assert np.allclose(remounted, r_err @ mounting_transform(**angles) @ g_table, rtol=0, atol=1e-12)


def test_a_sensor_turned_in_the_block_sees_the_block_error_as_c_r_c():
    # Turned 180° about the block's normal (a plan leg's sensor_turned_180; MOUNT ... TURNED), at
    # the same φ, ψ, θ: the block's error acts in the sensor's axes as C R_err Cᵀ (core.rig_model),
    # δx and δy with their signs flipped, δz as it was.
    dx, dy, dz = 0.01, -0.02, 0.015
    config = config_from_mapping({'geometry': {'block_angle_error_rad': [dx, dy, dz]}})
    rig = SimulatedRig(config=config, truth=NOISELESS, seed=1)
    c = np.diag([-1.0, -1.0, 1.0])
    r_err = frame_rotation(2, dz) @ frame_rotation(1, dy) @ frame_rotation(0, dx)
    angles = dict(phi_rad=0.3, psi_rad=math.pi, theta_rad=-0.2)
    rig.mount(**angles, sensor_turned_180=True)
    nominal = mounting_transform(**angles)
    assert np.allclose(rig.true_transform, c @ r_err @ c.T @ nominal, rtol=0, atol=1e-15)
    flipped = frame_rotation(2, dz) @ frame_rotation(1, -dy) @ frame_rotation(0, -dx)
    assert np.allclose(c @ r_err @ c.T, flipped, atol=1e-15)
    g_table = np.array([0.0, 0.0, G0])
    assert np.allclose(rig.advance(1.0).imu_specific_force_sensor_mps2, c @ r_err @ c.T @ nominal @ g_table,
                       rtol=0, atol=1e-12)
    rig.mount(**angles)     # placed the first way again: R_err
    assert np.allclose(rig.true_transform, r_err @ nominal, rtol=0, atol=1e-15) and not rig.sensor_turned_180


def test_block_angle_error_reaches_the_gyro_and_the_lever_arm_directions():
    delta = [0.03, 0.02, -0.04]
    config = config_from_mapping({'geometry': {'block_angle_error_rad': delta, 'lever_arms_m': LEVER_ARMS,
                                               'tilt_rad': 0.004, 'tilt_azimuth_rad': 1.1},
                                  'imu': {'gyro_noise_rad_s': 0.0}, 'site': {'gravity_mps2': 9.7803}})
    rig = SimulatedRig(config=config, truth=NOISELESS, seed=1)
    output, _ = rig.run(spin(4.0), until_time_s=6.0)
    motion = output.imu_motion
    true_t = (frame_rotation(2, delta[2]) @ frame_rotation(1, delta[1]) @ frame_rotation(0, delta[0])
              @ mounting_transform(phi_rad=math.pi / 4, psi_rad=math.pi / 4, theta_rad=0.0))
    expected = hand_input(true_t, motion.omega_rad_s, motion.alpha_rad_s2, motion.angle_rad, radius=0.45,
                          lever_arms=np.array([LEVER_ARMS[a] for a in 'xyz']), g=9.7803, tilt=0.004, azimuth=1.1)
    np.testing.assert_allclose(output.imu_specific_force_sensor_mps2, expected, rtol=1e-9, atol=1e-12)
    gyro = np.array([b.gyro_counts for b in output.imu_bursts]) * math.radians(0.05)
    rate = motion.omega_rad_s[:, None] * true_t[:, 2]   # T_true (0, 0, ω): the rate is the same all over the block
    assert np.abs(gyro - rate).max() <= 0.5 * math.radians(0.05) + 1e-12


def test_tilt_turns_gravity_with_the_table_angle_as_documented():
    # Identity mount, so sensor axes = table axes. At table angle = azimuth axis 1 points up by λ.
    lam = 0.01
    flat = {'mount': {'phi_rad': 0.0, 'psi_rad': 0.0, 'theta_rad': 0.0}, 'tilt_rad': lam}
    for azimuth, expected in ((0.0, (math.sin(lam), 0.0, math.cos(lam))),
                              (-math.pi / 2, (0.0, -math.sin(lam), math.cos(lam)))):   # a quarter turn on: e2 downhill
        rig = SimulatedRig(config=config_from_mapping({'geometry': {**flat, 'tilt_azimuth_rad': azimuth}}),
                           truth=NOISELESS, seed=1)
        at_rest = rig.advance(0.5).imu_specific_force_sensor_mps2
        assert np.allclose(at_rest, G0 * np.array(expected), rtol=0, atol=1e-12), azimuth


def test_site_gravity_is_the_specific_force_at_rest():
    g = 9.7803   # the equator
    config = config_from_mapping({'site': {'gravity_mps2': g}, 'geometry': {'tilt_rad': 0.0015}})
    rig = SimulatedRig(config=config, truth=NOISELESS, seed=1)
    at_rest = rig.advance(1.0).imu_specific_force_sensor_mps2
    assert np.allclose(np.linalg.norm(at_rest, axis=1), g, rtol=1e-14)
    assert np.allclose(at_rest, rig.transform @ np.array([0.0015 * g, 0.0, g]), atol=g * 0.0015 ** 2)


# --- IMU timing --------------------------------------------------------------------------------------

@pytest.mark.parametrize('offset_s', [0.0137, -0.0213])
def test_time_offset_samples_the_motion_at_k_over_fs_plus_the_offset(offset_s):
    config = config_from_mapping({'imu': {'sample_rate_hz': F_S, 'time_offset_s': offset_s}})
    rig = SimulatedRig(config=config, truth=NOISELESS, seed=1)
    output, _ = rig.run(spin(6.0), until_time_s=3.0)   # ramping at 1.2 rad/s² from 0.1 s
    motion, enc = output.imu_motion, output.encoder_motion
    k = np.array([b.sample_counter for b in output.imu_bursts])
    assert k[0] == 0 and np.array_equal(k, np.arange(len(k)))
    assert np.allclose(motion.time_s, k / F_S + offset_s, rtol=0, atol=1e-12)
    # The encoder's truth (true time j·T_s), interpolated to k/f_s + τ, is the motion the IMU saw.
    ramp = (motion.time_s > 1.0) & (motion.time_s < 2.9)
    t = k[ramp] / F_S + offset_s
    omega, alpha, angle = (np.interp(t, enc.time_s, x) for x in (enc.omega_rad_s, enc.alpha_rad_s2, enc.angle_rad))
    assert np.abs(motion.omega_rad_s[ramp] - omega).max() < 1e-6
    transform = mounting_transform(phi_rad=math.pi / 4, psi_rad=math.pi / 4, theta_rad=0.0)
    hand = hand_input(transform, omega, alpha, angle, radius=0.45)
    actual = output.imu_specific_force_sensor_mps2[ramp]
    assert np.abs(actual - hand).max() < 1e-4       # ω, α interpolated between 2 ms encoder samples
    stamped = hand_input(transform, np.interp(k[ramp] / F_S, enc.time_s, enc.omega_rad_s), alpha, angle,
                         radius=0.45)
    assert np.abs(actual - stamped).max() > 0.02    # what the stamp claims is measurably different


@pytest.mark.parametrize('offset_s', [0.0137, -0.0213])
def test_frames_go_out_on_the_counter_schedule_never_before_they_are_taken(offset_s):
    # Sent: encoder j at j·T_s + d, IMU k at k/f_s + d, d = max(τ, 0); the burst's content is τ from that.
    config = config_from_mapping({'imu': {'sample_rate_hz': F_S, 'time_offset_s': offset_s}})
    rig = SimulatedRig(config=config, truth=NOISELESS, seed=1)
    sent_encoder, sent_imu = {}, {}
    for until in np.arange(1, 1001) * 0.0005:
        output = rig.advance(until)
        sent_encoder.update({f.sample_counter: until for f in output.encoder_frames})
        sent_imu.update({b.sample_counter: (until, t) for b, t in zip(output.imu_bursts, output.imu_motion.time_s)})
    delay = max(offset_s, 0.0)
    late = [sent - (j * T_S + delay) for j, sent in sent_encoder.items()]
    assert len(sent_encoder) > 240 and min(late) > -1e-9 and max(late) < 0.0005 + 1e-9
    late = [sent - (k / F_S + delay) for k, (sent, _) in sent_imu.items()]
    assert len(sent_imu) > 95 and min(late) > -1e-9 and max(late) < 0.0005 + 1e-9
    assert all(sent >= taken - 1e-12 for sent, taken in sent_imu.values())
    assert sorted(sent_imu) == list(range(len(sent_imu))) and sorted(sent_encoder) == list(range(len(sent_encoder)))


def test_clock_error_takes_sample_k_at_k_over_fs_times_one_plus_delta():
    ppm, offset_s = 5000.0, -0.004
    config = config_from_mapping({'imu': {'sample_rate_hz': F_S, 'clock_error_ppm': ppm, 'time_offset_s': offset_s}})
    rig = SimulatedRig(config=config, truth=NOISELESS, seed=1)
    output, _ = rig.run(spin(3.0), until_time_s=10.0)
    k = np.array([b.sample_counter for b in output.imu_bursts])
    assert np.array_equal(k, np.arange(len(k)))
    true_rate = F_S * (1 + ppm * 1e-6)
    assert np.allclose(output.imu_motion.time_s, k / true_rate + offset_s, rtol=0, atol=1e-12)
    assert len(k) == 2011    # k / 201 Hz up to 10 s inclusive, all sent by then (d = 0): 2011 samples, not 2001
    assert config.imu.true_sample_rate_hz == true_rate


def _read_until_rate_decided(imu, seconds):
    deadline = time.monotonic() + seconds
    while imu.measured_period_s is None and time.monotonic() < deadline:
        imu.read_samples(0.05)
    return imu.measured_period_s


def test_clock_error_live_the_driver_measures_the_true_rate_and_passes_the_one_percent_check():
    config = config_from_mapping({'imu': {'sample_rate_hz': F_S, 'clock_error_ppm': 5000.0}})
    with RigPtyServer(SimulatedRig(config=config, truth=NOISELESS, seed=1)) as server:
        with ImuDriver(server.ports.imu, sample_rate_hz=F_S, range_mps2=18.0 * G0) as imu:
            period_s = _read_until_rate_decided(imu, 10.0)
    assert server.error is None
    assert period_s is not None
    # 0.5 % fast, measured to ~0.1 %: the driver sees the real rate, which is within its 1 % check.
    assert period_s * F_S * 1.005 == pytest.approx(1.0, abs=1e-3)
    assert abs(period_s * F_S - 1.0) > 3e-3


def test_clock_error_live_the_stamps_follow_a_slow_crystal():
    # 200 ppm slow (the rig tolerance of issue 11): the true offset grows 0.2 ms/s, twice what the
    # envelope may rise before the drift is measured; once it is, the stamps follow the device.
    ppm = -200.0
    config = config_from_mapping({'imu': {'sample_rate_hz': F_S, 'clock_error_ppm': ppm}})
    with RigPtyServer(SimulatedRig(config=config, truth=NOISELESS, seed=1)) as server:
        anchor_s = server.system_time_at_sim_zero_s
        with ImuDriver(server.ports.imu, sample_rate_hz=F_S, range_mps2=18.0 * G0) as imu:
            samples = []
            end = time.monotonic() + 25.0
            while time.monotonic() < end:
                samples += imu.read_samples(0.05)
            drift_ppm = imu.stats.clock_drift_ppm
    assert server.error is None
    # The offset grows at 200 ppm (the device slow), as the driver's diagnostics report it.
    assert drift_ppm is not None and drift_ppm == pytest.approx(-ppm, abs=20.0)
    k = np.array([s.sample_counter for s in samples])
    late_s = np.array([s.stamp_s for s in samples]) - (anchor_s + k / (F_S * (1 + ppm * 1e-6)))
    settled = late_s[k / F_S >= k[0] / F_S + 18.0]
    assert len(settled) > 500
    # After the true time by the least latency (a sample is never stamped before it was taken), and
    # steady: the old envelope, rising at 100 ppm at most, fell 0.1 ms/s behind and stamped early.
    assert settled.min() >= 0.0 and settled.max() - settled.min() < 0.5e-3, (settled.min(), settled.max())


def test_clock_error_live_beyond_one_percent_is_refused_by_the_driver():
    config = config_from_mapping({'imu': {'sample_rate_hz': F_S, 'clock_error_ppm': 20000.0}})
    with RigPtyServer(SimulatedRig(config=config, truth=NOISELESS, seed=1)) as server:
        with ImuDriver(server.ports.imu, sample_rate_hz=F_S, range_mps2=18.0 * G0) as imu:
            with pytest.raises(SampleRateMismatchError) as error:
                _read_until_rate_decided(imu, 20.0)
    assert error.value.measured_hz == pytest.approx(F_S * 1.02, rel=1e-3)


@pytest.mark.parametrize('offset_s', [-0.04, 0.04])
def test_time_offset_live_the_content_is_tau_away_from_the_arrival_based_stamp(offset_s):
    config = config_from_mapping({'imu': {'sample_rate_hz': F_S, 'time_offset_s': offset_s}})
    server = RigPtyServer(SimulatedRig(config=config, truth=NOISELESS, seed=1), record_outputs=True)
    with server, EncoderDriver(server.ports.encoder, sample_period_s=T_S) as encoder, \
            ImuDriver(server.ports.imu, sample_rate_hz=F_S, range_mps2=18.0 * G0) as imu:
        enc, acc = [], []
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            enc += encoder.read_samples(0.01)
            acc += imu.read_samples(0.0)
    truth = RigOutput.concatenate(server.take_outputs())
    assert server.error is None and len(enc) > 500 and len(acc) > 200
    taken_s = dict(zip((b.sample_counter for b in truth.imu_bursts), truth.imu_motion.time_s))
    # Host time → true time through the encoder, whose frame j is the motion at j·T_s.
    host_minus_true = np.median([s.stamp_s - s.sample_counter * T_S for s in enc[len(enc) // 4:]])
    gap = np.array([(s.stamp_s - host_minus_true) - taken_s[s.sample_counter] for s in acc[len(acc) // 4:]])
    assert np.median(gap) == pytest.approx(-offset_s, abs=0.005)


# --- the loader --------------------------------------------------------------------------------------

@pytest.mark.parametrize('yaml_text, message', [
    ('geometry:\n  lever_arms_m:\n    w: [0, 0, 0]\n', r'unknown key geometry\.lever_arms_m\.w '),
    ('geometry:\n  lever_arms_m:\n    x: [0.001, 0]\n', r'lever_arms_m\.x is \[0\.001, 0\]; expected a list of 3'),
    ('geometry:\n  lever_arms_m:\n    y: [0, 0, 0, 0]\n', r'geometry\.lever_arms_m\.y is .*expected a list of 3'),
    ('geometry:\n  lever_arms_m:\n    z: 0.001\n', r'geometry\.lever_arms_m\.z is 0\.001; expected a list of 3'),
    ('geometry:\n  lever_arms_m:\n    x: [0, .nan, 0]\n', r'geometry\.lever_arms_m\.x is .*expected 3 finite numbers'),
    ('geometry:\n  lever_arms_m:\n    x: [0, a, 0]\n', r'geometry\.lever_arms_m\.x is .*expected 3 finite numbers'),
    ('geometry:\n  lever_arms_m:\n    x: [true, 0, 0]\n', r'geometry\.lever_arms_m\.x is .*expected 3 finite numbers'),
    ('geometry:\n  lever_arms_m: [0, 0, 0]\n', r'geometry\.lever_arms_m must be a mapping'),
    ('geometry:\n  block_angle_error_rad: [0.01, 0.02]\n', r'geometry\.block_angle_error_rad is .*list of 3'),
    ('geometry:\n  block_angle_error_rad: 0.01\n', r'geometry\.block_angle_error_rad is 0\.01; expected a list'),
    ('geometry:\n  block_angle_error_rad: [.inf, 0, 0]\n', r'geometry\.block_angle_error_rad is .*3 finite'),
    ('geometry:\n  block_angle_error_rad: {x: 0.01}\n', r'geometry\.block_angle_error_rad is .*list of 3'),
    ('geometry:\n  radius_error_m: .nan\n', r'geometry\.radius_error_m is nan; expected a finite number'),
    ('geometry:\n  tilt_rad: [0.001]\n', r'geometry\.tilt_rad is \[0\.001\], not a number'),
    ('imu:\n  time_offset_s: .inf\n', r'imu\.time_offset_s is inf; expected a finite number'),
    ('imu:\n  time_offset_s: soon\n', r"imu\.time_offset_s is 'soon', not a number"),
    ('imu:\n  clock_error_ppm: -.inf\n', r'imu\.clock_error_ppm is -inf; expected a finite number'),
    ('imu:\n  clock_error_ppm: -1000000\n', r'imu\.clock_error_ppm must be finite and > -1e6'),
    ('imu:\n  clock_error: 5\n', r'unknown key imu\.clock_error '),
    ('site:\n  gravity_mps2: .nan\n', r'site\.gravity_mps2 is nan; expected a finite number'),
    ('site:\n  gravity_mps2: 0\n', r'site\.gravity_mps2 must be > 0'),
    ('site:\n  g: 9.8\n', r'unknown key site\.g '),
    ('site: 9.8\n', r'site must be a mapping'),
    ('sites:\n  gravity_mps2: 9.8\n', r'unknown key sites '),
])
def test_bad_imperfections_are_refused_in_one_line_naming_file_and_key(tmp_path, yaml_text, message):
    path = tmp_path / 'my_rig.yaml'
    path.write_text(yaml_text)
    with pytest.raises(SimConfigError) as error:
        load_rig_config(path)
    text = str(error.value)
    assert '\n' not in text and text.startswith(f'{path}: '), text
    assert re.search(message, text), text


def test_imperfections_are_true_values_any_sign_allowed():
    config = config_from_mapping({
        'geometry': {'radius_error_m': -0.002, 'lever_arms_m': {'x': [-0.01, 0, 0], 'z': [0, 0, -0.02]},
                     'block_angle_error_rad': [-0.01, 0.0, -0.003], 'tilt_rad': -0.001, 'tilt_azimuth_rad': -2.0},
        'imu': {'time_offset_s': -0.01, 'clock_error_ppm': -80}, 'site': {'gravity_mps2': 9.83}})
    assert config.geometry.true_radius_m == pytest.approx(0.448)
    assert config.geometry.lever_arms_m.as_rows() == ((-0.01, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, -0.02))
    assert config.imu.true_sample_rate_hz == pytest.approx(RigConfig().imu.sample_rate_hz * (1 - 80e-6))
    assert config.site.gravity_mps2 == 9.83
