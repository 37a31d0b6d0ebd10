"""The correction node on a played run: imu/data_raw of a recorded bag → imu/data, heard by an integrator.

The fixture test/data/two_legs was recorded by a live cell (simulated sensor, config/truth/default.yaml,
50 Hz) and its live_calibration.yaml determines all 12 parameters. The bag's imu/data_raw is played
(4× its speed) to the correction node with that file; a listener that knows only sensor_msgs/Imu keeps
what it hears on imu/data. Then:

- every message is the raw one with a = M⁻¹ (z + β) (core.correction, to 1e-12) and its propagated
  covariance, everything else copied through, orientation_covariance[0] = -1 (REP-145);
- during the rest holds (the bag's imu/reference: ω = 0 and |a_ref| = g), per mounting, the mean
  corrected |a| equals g = 9.80665 m/s² within 3 σ, σ² = (standard error of the mean)² + (the propagated
  parameter σ of |a|)²; the raw |z| does not, by far;
- the spread of |a| in a hold is the propagated measurement-noise σ (the published covariance minus
  its parameter part);
- the node reports its health on /diagnostics.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from calib_rig.bag.reader import BagReader
from calib_rig.core.correction import correct_with_covariance, load_correction, parameter_jacobian
from calib_rig.core.parameters import STANDARD_GRAVITY_MPS2
from calib_rig.process import stop_process

REPO = Path(__file__).resolve().parents[2]
FIXTURE = REPO / 'test' / 'data' / 'two_legs'
BAG = FIXTURE / 'bag'
CALIBRATION = FIXTURE / 'live_calibration.yaml'
LISTENER = REPO / 'test' / 'scripts' / 'imu_stream_listener.py'
RATE = 4.0
PLAY = (7.0, 47.0)           # start offset, duration (s of the bag): the whole plan, both legs (7.5–53.1 s)
G = STANDARD_GRAVITY_MPS2


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _vector(v) -> np.ndarray:
    return np.array([v.x, v.y, v.z])


def _wait_for_text(path: Path, text: str, timeout_s: float, procs) -> None:
    deadline = time.monotonic() + timeout_s
    while text not in (path.read_text(errors='replace') if path.is_file() else ''):
        dead = [p for p in procs if not p.alive()]
        assert not dead, f'{dead[0].name} exited: {Path(dead[0].log_path).read_text()[-2000:]}'
        assert time.monotonic() < deadline, f'no "{text}" in {path} within {timeout_s} s'
        time.sleep(0.1)


def test_a_played_run_corrected_reads_g_at_rest_within_its_uncertainty(tmp_path, ros_env, ros_domain_id,
                                                                       processes):
    namespace = f'/correction_test_{ros_domain_id}'
    node = processes.start('correction', [
        sys.executable, '-m', 'calib_rig.nodes.correction', '--ros-args', '-r', f'__ns:={namespace}',
        '-p', f'calibration_file:={CALIBRATION}'], env=ros_env, log_path=str(tmp_path / 'correction.log'))
    heard = tmp_path / 'heard.json'
    listener = processes.start('listener', [sys.executable, str(LISTENER), f'{namespace}/imu/data', str(heard), '3'],
                               env=ros_env, log_path=str(tmp_path / 'listener.log'))
    _wait_for_text(tmp_path / 'listener.log', 'ready', 60, [node, listener])
    offset, duration = PLAY
    player = processes.start('player', [
        sys.executable, '-m', 'calib_rig.nodes.player', str(BAG), '--rate', str(RATE), '--start-offset', str(offset),
        '--duration', str(duration), '--topics', 'imu/data_raw', '--no-clock', '--wait-for-subscribers', '1',
        '--delay', '0.5', '--linger', '0.5', '--ros-args', '-r', f'__ns:={namespace}'],
        env=ros_env, log_path=str(tmp_path / 'player.log'))
    assert player.popen.wait(timeout=120) == 0, Path(player.log_path).read_text()
    assert listener.popen.wait(timeout=30) == 0, Path(listener.log_path).read_text()
    assert node.alive(), Path(node.log_path).read_text()
    assert stop_process(node, grace_s=10) == 0, Path(node.log_path).read_text()   # Ctrl-C: a clean stop
    log = Path(node.log_path).read_text()
    assert 'parameter covariance: diag(sigma^2)' in log and 'measurement noise: calibration' in log, log
    received = json.loads(heard.read_text())
    rows = {row['stamp_ns']: row for row in received['messages']}

    # Its health on /diagnostics (nodes.common.Diagnostics), named under the namespace.
    mine = [s for s in received['diagnostics'] if s['name'] == f'{namespace.lstrip("/")}/imu_correction']
    assert mine, {s['name'] for s in received['diagnostics']}
    streaming = [s for s in mine if s['message'] == 'correcting']
    assert streaming and all(s['level'] == 0 for s in streaming), mine
    last = streaming[-1]['values']
    assert last['parameter_covariance'] == 'diagonal' and last['measurement_noise'] == 'calibration', last
    assert int(last['published']) > 0 and last['non_finite_inputs'] == '0', last

    with BagReader(BAG) as bag:
        start = bag.start_ns + int(offset * 1e9)
        raw = {_stamp(m.msg): m.msg for m in bag.messages(['imu/data_raw'])
               if start <= m.timestamp_ns <= start + int(duration * 1e9)}
        reference = {_stamp(m.msg): m.msg for m in bag.messages(['imu/reference'])}
    assert len(rows) >= 0.95 * len(raw), (len(rows), len(raw))   # best effort, localhost: next to nothing lost
    assert set(rows) <= set(raw)

    # Every message: the raw one, linear acceleration corrected, the rest copied through.
    correction = load_correction(CALIBRATION)
    stamps = sorted(rows)
    z = np.array([_vector(raw[s].linear_acceleration) for s in stamps])
    a = np.array([rows[s]['accel'] for s in stamps])
    published = np.array([rows[s]['accel_covariance'] for s in stamps]).reshape(-1, 3, 3)
    expected_a, expected_cov, _ = correct_with_covariance(correction, z)
    assert np.max(np.abs(a - expected_a)) < 1e-12
    assert np.max(np.abs(published - expected_cov)) < 1e-15
    for s in stamps:
        row, msg = rows[s], raw[s]
        assert row['frame_id'] == msg.header.frame_id == 'imu_link'
        assert row['gyro'] == _vector(msg.angular_velocity).tolist()
        assert row['gyro_covariance'] == list(msg.angular_velocity_covariance)
        assert row['orientation_covariance'][0] == -1.0

    # Rest holds: the table at rest by the recorded reference (no rotation, input exactly gravity).
    rest = [s for s in stamps if s in reference
            and np.linalg.norm(_vector(reference[s].angular_velocity)) < 1e-9
            and abs(np.linalg.norm(_vector(reference[s].linear_acceleration)) - G) < 1e-9]
    mountings: dict[tuple, list[int]] = {}
    for s in rest:   # one gravity direction in the sensor frame per mounting
        mountings.setdefault(tuple(float(v) for v in np.round(_vector(reference[s].linear_acceleration), 3)),
                             []).append(s)
    assert len(mountings) == 2, list(mountings)
    measured = {}
    for gravity, hold in mountings.items():
        assert len(hold) >= 50, (gravity, len(hold))
        idx = [stamps.index(s) for s in hold]
        norm_a = np.linalg.norm(a[idx], axis=1)
        norm_z = np.linalg.norm(z[idx], axis=1)
        n = len(idx)
        u = a[idx].mean(axis=0) / np.linalg.norm(a[idx].mean(axis=0))
        j = parameter_jacobian(correction, a[idx].mean(axis=0))
        sigma_parameters = float(np.sqrt(u @ j @ correction.parameter_covariance @ j.T @ u))
        parameter_part = np.einsum('nij,jk,nlk->nil', parameter_jacobian(correction, a[idx]),
                                   correction.parameter_covariance, parameter_jacobian(correction, a[idx]))
        units = a[idx] / norm_a[:, np.newaxis]
        sigma_noise = np.sqrt(np.einsum('ni,nij,nj->n', units, published[idx] - parameter_part, units))
        standard_error = float(norm_a.std(ddof=1) / np.sqrt(n))
        sigma_mean = float(np.hypot(standard_error, sigma_parameters))
        corrected_error = float(norm_a.mean() - G)
        raw_error = float(norm_z.mean() - G)
        raw_standard_error = float(norm_z.std(ddof=1) / np.sqrt(n))
        measured[str(gravity)] = {'n': n, 'corrected_minus_g': corrected_error, 'sigma_mean': sigma_mean,
                                  'standard_error': standard_error, 'sigma_parameters': sigma_parameters,
                                  'raw_minus_g': raw_error, 'raw_standard_error': raw_standard_error,
                                  'spread': float(norm_a.std(ddof=1)), 'propagated_noise_sigma':
                                  float(sigma_noise.mean())}
        assert abs(corrected_error) < 3.0 * sigma_mean, measured[str(gravity)]
        assert abs(raw_error) > 3.0 * np.hypot(raw_standard_error, sigma_parameters), measured[str(gravity)]
        assert abs(raw_error) > 3.0 * abs(corrected_error), measured[str(gravity)]
        # The published covariance is honest: the spread of |a| at rest is its noise part (±30 % for n ≈ 75).
        assert 0.7 < norm_a.std(ddof=1) / sigma_noise.mean() < 1.3, measured[str(gravity)]
    (tmp_path / 'rest_holds.json').write_text(json.dumps(measured, indent=1))
    print(json.dumps(measured, indent=1))
