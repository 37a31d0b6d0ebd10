"""Several sensors on one table: the rig file's blocks, one IMU stream per sensor, one table.

The first sensor of a several-sensor rig is the single-sensor rig's sensor, byte for byte; each
other sensor sees the same table at its own radius, azimuth, block and clock, with noise of its
own; the pty server serves one IMU port per sensor, and one can fall silent while the rest go on.
"""

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from calib_rig.core.kinematics import sensor_frame_input_mps2, specific_force_table_frame_mps2
from calib_rig.core.parameters import load_truth
from calib_rig.devices.imu_driver import ImuDriver
from calib_rig.devices.motor_protocol import MotorCommand, MotorCommandKind
from calib_rig.sim.config import RigConfig, config_from_mapping, load_rig_config, with_imu_rate, with_sensor_count
from calib_rig.sim.errors import SimConfigError, SimError
from calib_rig.sim.pty_server import RigPtyServer, imu_port_name
from calib_rig.sim.rig import SimulatedRig

REPO = Path(__file__).resolve().parents[2]
NOISELESS = load_truth(REPO / 'config' / 'truth' / 'noiseless.yaml')
DEFAULT_TRUTH = load_truth(REPO / 'config' / 'truth' / 'default.yaml')
OUT_OF_SPEC = load_truth(REPO / 'config' / 'truth' / 'out_of_spec.yaml')
G0 = 9.80665


def spin(omega_rad_s, *, at_s=0.0):
    return [(at_s, MotorCommand(kind=MotorCommandKind.ENABLE, sequence=0)),
            (at_s, MotorCommand(kind=MotorCommandKind.SET_SPEED, sequence=1, value=omega_rad_s))]


def two_blocks(*, tilt_rad=0.0015, **second):
    return config_from_mapping({'geometry': {'tilt_rad': tilt_rad, 'tilt_azimuth_rad': 0.3},
                                'sensors': [{'id': 'left'}, {'id': 'right', **second}]}, source='rig.yaml')


# --- the rig file -----------------------------------------------------------------------------------


def test_a_rig_without_a_sensors_list_has_its_one_sensor():
    config = RigConfig()
    (block,) = config.sensor_blocks
    assert block.sensor_id == 'sensor_1' and block.geometry == config.geometry and block.imu == config.imu
    assert with_sensor_count(config, 1) is config


def test_sensor_entries_lay_their_keys_over_the_sections():
    config = two_blocks(geometry={'azimuth_rad': 3.0, 'radius_m': 0.4, 'lever_arms_m': {'x': [0.001, 0, 0]}},
                        imu={'time_offset_s': 0.002})
    left, right = config.sensor_blocks
    assert left.geometry == config.geometry and left.imu == config.imu
    assert right.geometry.azimuth_rad == 3.0 and right.geometry.radius_m == 0.4
    assert right.geometry.lever_arms_m.x == (0.001, 0.0, 0.0) and right.geometry.lever_arms_m.y == (0.0, 0.0, 0.0)
    assert right.geometry.tilt_rad == 0.0015    # the table's, not the block's
    assert right.imu.time_offset_s == 0.002 and right.imu.sample_rate_hz == config.imu.sample_rate_hz


def test_without_a_list_n_copies_stand_evenly_round_the_table():
    blocks = with_sensor_count(RigConfig(), 4).sensor_blocks
    assert [b.sensor_id for b in blocks] == ['sensor_1', 'sensor_2', 'sensor_3', 'sensor_4']
    assert [b.geometry.azimuth_rad for b in blocks] == pytest.approx([0, math.pi / 2, math.pi, 3 * math.pi / 2])
    assert all(b.geometry.radius_m == 0.45 for b in blocks)
    rated = with_imu_rate(with_sensor_count(RigConfig(), 3), 200.0)
    assert [b.imu.sample_rate_hz for b in rated.sensor_blocks] == [200.0] * 3 and rated.imu.sample_rate_hz == 200.0


@pytest.mark.parametrize(('document', 'message'), [
    ({'sensors': [{'id': 'a'}, {'id': 'a', 'geometry': {'azimuth_rad': 1.0}}]}, r"the id 'a' is given twice"),
    ({'sensors': [{'id': 'a'}, {'id': 'b'}]}, r'a and b stand 0 m apart.*two blocks at one place'),
    ({'sensors': [{}, {'geometry': {'radius_m': 0.40}}]}, r'sensor_1 and sensor_2 stand 0\.05 m apart'),
    ({'sensors': [{'geometry': {'tilt_rad': 0.1}}]}, r'sensors\[0\]\.geometry\.tilt_rad is common to the table'),
    ({'sensors': [{'imu': {'sample_rate_hz': 100}}]}, r'sensors\[0\]\.imu\.sample_rate_hz is common to the table'),
    ({'sensors': []}, r'sensors must be a list of 1\.\.4 blocks'),
    ({'sensors': [{'id': '2nd'}]}, r"sensors\[0\]\.id is '2nd'; expected a name of letters"),
    ({'sensors': [{'id': 'a b'}]}, r"sensors\[0\]\.id is 'a b'"),
    ({'sensors': [{'name': 'a'}]}, r'unknown key sensors\[0\]\.name'),
    ({'sensors': [{'geometry': {'radius_m': 'far'}}]}, r"sensors\[0\]\.geometry\.radius_m is 'far', not a number"),
    ({'sensors': [{'geometry': {'azimuth_rad': a}} for a in range(5)]}, r'5 blocks; the table carries 1\.\.4'),
])
def test_bad_sensor_lists_are_refused_naming_file_and_key(document, message):
    with pytest.raises(SimConfigError, match=r'rig\.yaml: .*' + message):
        config_from_mapping(document, source='rig.yaml')


def test_more_sensors_than_the_list_places_are_refused(tmp_path):
    path = tmp_path / 'rig.yaml'
    path.write_text(yaml.safe_dump({'sensors': [{'id': 'a'}, {'id': 'b', 'geometry': {'azimuth_rad': 2.0}}]}))
    config = load_rig_config(path)
    assert [b.sensor_id for b in with_sensor_count(config, 1).sensor_blocks] == ['a']
    with pytest.raises(SimConfigError, match=r'3 sensors asked for, but the rig file places 2'):
        with_sensor_count(config, 3)
    with pytest.raises(SimConfigError, match=r'5 sensors: the table carries 1\.\.4'):
        with_sensor_count(RigConfig(), 5)


# --- the rig ----------------------------------------------------------------------------------------


def test_the_first_sensor_is_the_single_sensor_rigs_byte_for_byte():
    single = SimulatedRig(config=RigConfig(), truth=DEFAULT_TRUTH, seed=5)
    several = SimulatedRig(config=with_sensor_count(RigConfig(), 3), truth=DEFAULT_TRUTH, seed=5)
    one, _ = single.run(spin(8.0), until_time_s=4.0)
    three, _ = several.run(spin(8.0), until_time_s=4.0)
    assert three.encoder_bytes() == one.encoder_bytes()
    assert three.imu_bytes(0) == one.imu_bytes()
    assert len(three.imus) == 3 and all(len(imu.bursts) == len(one.imu_bursts) for imu in three.imus)
    # Same block, same truth, same table: the noise is each sensor's own.
    assert three.imu_bytes(1) != three.imu_bytes(0) and three.imu_bytes(2) != three.imu_bytes(1)


def test_each_sensor_sees_the_tilt_at_its_own_azimuth_and_the_table_at_its_own_radius():
    config = two_blocks(geometry={'azimuth_rad': 2.0, 'radius_m': 0.3, 'radius_error_m': 0.001})
    rig = SimulatedRig(config=config, truth=[NOISELESS, OUT_OF_SPEC], seed=1)
    output, _ = rig.run(spin(5.0), until_time_s=5.0)
    for k, (block, imu) in enumerate(zip(config.sensor_blocks, output.imus)):
        motion = imu.motion
        expected = sensor_frame_input_mps2(rig.sensor_true_transform(k), specific_force_table_frame_mps2(
            motion.omega_rad_s, motion.alpha_rad_s2, radius_m=block.geometry.true_radius_m,
            table_angle_rad=motion.angle_rad + block.geometry.azimuth_rad, tilt_rad=0.0015, tilt_azimuth_rad=0.3))
        assert np.allclose(imu.specific_force_sensor_mps2, expected, atol=1e-12), block.sensor_id
    # The same instants, the same table: the two differ by their radius (ω² r) and their tilt.
    assert np.array_equal(output.imus[0].motion.time_s, output.imus[1].motion.time_s)
    assert rig.truths == (NOISELESS, OUT_OF_SPEC) and rig.sensor_ids == ('left', 'right')
    with pytest.raises(SimError, match='3 truths for 2 sensors'):
        SimulatedRig(config=config, truth=[NOISELESS] * 3, seed=1)


def test_each_sensor_keeps_its_own_clock_and_is_sent_when_the_latest_is():
    # The right IMU's samples are taken 4 ms late on a crystal 200 ppm fast; the left's as stamped.
    config = two_blocks(geometry={'azimuth_rad': 2.0}, imu={'time_offset_s': 0.004, 'clock_error_ppm': 200.0})
    rig = SimulatedRig(config=config, truth=NOISELESS, seed=1)
    outputs = [rig.advance(t) for t in np.arange(0.05, 3.0, 0.05)]
    left = np.concatenate([o.imus[0].motion.time_s for o in outputs])
    right = np.concatenate([o.imus[1].motion.time_s for o in outputs])
    rate_hz = config.imu.sample_rate_hz
    assert np.allclose(left, np.arange(len(left)) / rate_hz, atol=1e-12)
    assert np.allclose(right, np.arange(len(right)) / (rate_hz * (1 + 200e-6)) + 0.004, atol=1e-12)
    # Every stream goes out d = 4 ms after its counter's schedule: no sample before it is taken.
    for output in outputs:
        for imu in output.imus:
            assert np.all(imu.motion.time_s <= output.end_time_s + 1e-12)
        assert np.all(output.encoder_motion.time_s <= output.end_time_s - 0.004 + 1e-9)


def test_a_remount_turns_every_block_and_each_keeps_its_own_error():
    config = two_blocks(tilt_rad=0.0, geometry={'azimuth_rad': 2.0, 'block_angle_error_rad': [0.0, 0.0, 0.01]})
    rig = SimulatedRig(config=config, truth=NOISELESS, seed=1)
    rig.mount(phi_rad=0.3, psi_rad=math.pi, theta_rad=-0.2)
    output = rig.advance(0.5)
    gravity = np.array([0.0, 0.0, G0])
    left, right = output.imus
    assert np.allclose(left.specific_force_sensor_mps2, rig.transform @ gravity)
    assert np.allclose(right.specific_force_sensor_mps2, rig.sensor_true_transform(1) @ gravity)
    assert not np.allclose(rig.sensor_true_transform(1), rig.transform)


def test_a_silenced_imu_sends_nothing_while_the_others_go_on():
    rig = SimulatedRig(config=with_sensor_count(RigConfig(), 2), truth=NOISELESS, seed=1)
    before = rig.advance(0.5)
    rig.inject_imu_silence('sensor_2')
    assert rig.injected_faults == ('IMU_SILENT:sensor_2',)
    during = rig.advance(1.0)
    assert len(before.imus[1].bursts) == len(before.imus[0].bursts) > 0
    assert len(during.imus[1].bursts) == 0 and len(during.imus[0].bursts) > 400
    assert rig.clear_faults() == ('IMU_SILENT:sensor_2',)
    after = rig.advance(1.5)
    # Its counter ran on: the bursts resume at the present sample, not where they stopped.
    assert after.imus[1].bursts[0].sample_counter == after.imus[0].bursts[0].sample_counter
    with pytest.raises(SimError, match=r"no sensor 'sensor_9' on this rig \(its sensors: sensor_1, sensor_2\)"):
        rig.inject_imu_silence('sensor_9')


# --- on pseudo-terminals ----------------------------------------------------------------------------


def _read_for(drivers, seconds):
    samples = [[] for _ in drivers]
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for k, driver in enumerate(drivers):
            samples[k] += driver.read_samples(0.005)
    return samples


def _control(path, line):
    with open(path, 'r+b', buffering=0) as port:
        port.write(line.encode() + b'\n')
        deadline = time.monotonic() + 5.0
        reply = b''
        while not reply.endswith(b'\n') and time.monotonic() < deadline:
            reply += port.read(256)
    return reply.decode().strip()


def test_one_imu_port_per_sensor_each_streaming_its_own_sensor():
    config = with_imu_rate(with_sensor_count(RigConfig(), 3), 200.0)
    rig = SimulatedRig(config=config, truth=[NOISELESS, OUT_OF_SPEC, NOISELESS], seed=2)
    with RigPtyServer(rig) as server:
        ports = server.ports
        assert len(set(ports.imus)) == 3 and ports.imu == ports.imus[0]
        assert ports.as_dict()['imu'] == list(ports.imus)
        with contextlib.ExitStack() as opened:
            drivers = [opened.enter_context(ImuDriver(path, sample_rate_hz=200.0, range_mps2=18.0 * G0))
                       for path in ports.imus]
            samples = _read_for(drivers, 1.5)
            assert all(len(s) > 150 for s in samples), [len(s) for s in samples]
            # At rest each reads its truth's z: the out-of-spec sensor differs from the noiseless ones.
            z = [np.mean([s.accel_mps2[2] for s in stream]) for stream in samples]
            assert abs(z[0] - z[2]) < 0.01 and abs(z[1] - z[0]) > 0.05
            assert _control(ports.control, 'FAULT IMU_SILENT sensor_2') == 'OK'
            assert _control(ports.control, 'FAULT IMU_SILENT nobody').startswith("ERR no sensor 'nobody'")
            assert _control(ports.control, 'STATE?').endswith('faults=IMU_SILENT:sensor_2')
            _read_for(drivers, 0.2)     # what was on its way when the fault came
            quiet = _read_for(drivers, 1.0)
            assert len(quiet[1]) == 0 and len(quiet[0]) > 150 and len(quiet[2]) > 150
        stats = server.port_stats()
        assert {imu_port_name(k) for k in range(3)} <= stats.keys()
    assert server.error is None


def test_the_cli_serves_n_sensors_and_refuses_more_truths_than_sensors(tmp_path):
    ports_file = tmp_path / 'ports.json'
    truth = str(REPO / 'config' / 'truth' / 'noiseless.yaml')
    bad = subprocess.run([sys.executable, '-m', 'calib_rig.sim', '--sensors', '2', '--truth', truth,
                          '--truth', truth, '--truth', truth], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and '3 --truth files for 2 sensors' in bad.stderr
    bad = subprocess.run([sys.executable, '-m', 'calib_rig.sim', '--sensors', '0'],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and '--sensors 0 is outside 1..4' in bad.stderr
    process = subprocess.Popen([sys.executable, '-m', 'calib_rig.sim', '--sensors', '2', '--truth', truth,
                                '--ports-file', str(ports_file)], stdout=subprocess.PIPE, text=True)
    try:
        info = json.loads(process.stdout.readline())
        assert info['sensor_ids'] == ['sensor_1', 'sensor_2'] and len(info['imu']) == 2
        assert all(os.path.exists(path) for path in info['imu'])
        assert json.loads(ports_file.read_text()) == info
    finally:
        os.kill(process.pid, signal.SIGTERM)
        assert process.wait(timeout=30) == 0
        process.stdout.close()
    assert not ports_file.exists()
