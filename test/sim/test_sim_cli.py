"""``python -m calib_rig.sim`` as a process: ports file, SIGTERM, bad arguments."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from calib_rig.devices.imu_driver import ImuDriver

REPO = Path(__file__).resolve().parents[2]


def start(*args, **kwargs):
    return subprocess.Popen([sys.executable, '-m', 'calib_rig.sim', *args], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kwargs)


def end(proc):
    """Terminate by pid, wait with a timeout, kill as the fallback; returns the exit status."""
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=10)
    proc.stdout.close()
    proc.stderr.close()
    return proc.returncode


def test_cli_writes_its_ports_file_serves_and_exits_0_on_sigterm(tmp_path):
    ports_file = tmp_path / 'ports.json'
    proc = start('--truth', 'config/truth/default.yaml', '--seed', '4', '--config', 'config/rig/sim_rig.yaml',
                 '--imu-rate-hz', '100', '--ports-file', str(ports_file))
    try:
        deadline = time.monotonic() + 15
        while not ports_file.exists():
            assert proc.poll() is None, proc.stderr.read()
            assert time.monotonic() < deadline, 'no ports file'
            time.sleep(0.05)
        ports = json.loads(ports_file.read_text())
        assert {'motor', 'encoder', 'imu', 'control'} <= ports.keys()
        assert ports['imu_sample_rate_hz'] == 100.0 and ports['pid'] == proc.pid
        assert all(os.path.exists(ports[name]) for name in ('motor', 'encoder', 'imu', 'control'))
        with ImuDriver(ports["imu"], sample_rate_hz=100.0, range_mps2=18.0 * 9.80665) as imu:
            samples = imu.read_samples(2.0)
        assert samples and abs(sum(a * a for a in samples[0].accel_mps2) ** 0.5 - 9.8) < 1.0  # at rest: |g|
        # The announced anchor puts each sample's true time on the host clock (bench/live_stamps.py):
        # a stamp comes after it, by the serial latency, never before.
        anchor_s = ports['system_time_at_sim_zero_s']
        late_s = [s.stamp_s - (anchor_s + s.sample_counter / 100.0) for s in samples]
        assert 0.0 <= min(late_s) and max(late_s) < 0.05, late_s
    finally:
        status = end(proc)
    assert status == 0
    assert not ports_file.exists()  # paths of closed ptys do not outlive the server


@pytest.mark.parametrize('args, names', [
    (['--truth', 'config/truth/missing.yaml'], 'missing.yaml: truth file not found'),
    (['--imu-rate-hz', '900'], '--imu-rate-hz 900'),
    (['--imu-rate-hz', '0.5'], '--imu-rate-hz 0.5'),
    (['--config', 'config/truth/default.yaml'], 'unknown key description'),
])
def test_cli_bad_arguments_exit_2_with_one_line(args, names):
    proc = start(*args)
    try:
        _, stderr = proc.communicate(timeout=15)
    finally:
        end(proc)
    assert proc.returncode == 2
    assert len(stderr.strip().splitlines()) == 1 and names in stderr
