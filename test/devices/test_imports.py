"""The device layer stays pure Python: no rclpy, importable without ROS."""

from __future__ import annotations

import pathlib
import socket
import subprocess
import sys
import threading

import pytest

from calib_rig.devices.encoder_driver import EncoderDriver
from calib_rig.devices.encoder_protocol import EncoderFrame, encode_encoder_frame
from calib_rig.devices.errors import PortDisconnectedError, PortNotFoundError

DEVICES = pathlib.Path(__file__).resolve().parents[2] / 'calib_rig' / 'devices'


def test_no_rclpy_in_the_device_layer():
    for path in DEVICES.glob('*.py'):
        assert 'rclpy' not in path.read_text(), path
    modules = [f'calib_rig.devices.{p.stem}' for p in DEVICES.glob('*.py') if p.stem != '__init__']
    code = f'import sys; [__import__(m) for m in {modules!r}]; assert "rclpy" not in sys.modules'
    subprocess.run([sys.executable, '-c', code], check=True, cwd=DEVICES.parents[1])


def test_socket_url_carries_the_same_driver():
    server = socket.create_server(('127.0.0.1', 0))
    port = server.getsockname()[1]
    accepted = []
    thread = threading.Thread(target=lambda: accepted.append(server.accept()[0]))
    thread.start()
    try:
        driver = EncoderDriver(f'socket://127.0.0.1:{port}', sample_period_s=0.002)
        thread.join(timeout=2.0)
        peer = accepted[0]
        try:
            frame = encode_encoder_frame(EncoderFrame(sample_counter=5, position_counts=9, status=0))
            peer.sendall(frame + b'\xEB\x90\x00')
            samples = []
            while not samples:
                samples = driver.read_samples(1.0)
            assert samples[0].sample_counter == 5
            peer.close()
            with pytest.raises(PortDisconnectedError, match=f'socket://127.0.0.1:{port}'):
                for _ in range(100):
                    driver.read_samples(0.05)
            assert driver.stats.truncated == 1
        finally:
            peer.close()
            driver.close()
    finally:
        server.close()
        thread.join(timeout=2.0)


def test_refused_socket_is_port_not_found():
    probe = socket.create_server(('127.0.0.1', 0))
    port = probe.getsockname()[1]
    probe.close()
    with pytest.raises(PortNotFoundError, match=str(port)):
        EncoderDriver(f'socket://127.0.0.1:{port}', sample_period_s=0.002)
