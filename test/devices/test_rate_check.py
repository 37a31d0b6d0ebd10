"""The drivers check the device's sample rate against the one they were told, early in the stream."""

from __future__ import annotations

import os
import threading
import time

import numpy as np
import pytest

from calib_rig.devices.encoder_driver import EncoderDriver
from calib_rig.devices.encoder_protocol import EncoderFrame, encode_encoder_frame
from calib_rig.devices.errors import SampleRateMismatchError
from calib_rig.devices.framing import RateCheck
from calib_rig.devices.imu_driver import ImuDriver
from calib_rig.devices.imu_protocol import ImuBurst, encode_imu_frame

RANGE_MPS2 = 18.0 * 9.80665


class Pty:
    """A pseudo-terminal: the driver opens ``path``, the test's device thread writes to ``master``."""

    def __init__(self) -> None:
        self.master, self._slave = os.openpty()
        self.path = os.ttyname(self._slave)

    def write(self, data: bytes) -> None:
        os.write(self.master, data)

    def close(self) -> None:
        os.close(self.master)
        os.close(self._slave)


def _stream(check: RateCheck, *, true_rate_hz: float, seconds: float, seed: int, backlog_s: float = 0.0,
            backlog_latency_s: float = 0.0) -> bool:
    """Frames at ``true_rate_hz`` arriving with serial latency of 0.1–30 ms, read in batches of 10;
    for the first ``backlog_s`` a starting host reads late: ``backlog_latency_s`` more, falling to none."""
    rng = np.random.default_rng(seed)
    n = int(seconds * true_rate_hz)
    for k in range(0, n, 10):
        true_s = (k + 9) / true_rate_hz
        late_s = backlog_latency_s * max(0.0, 1.0 - true_s / backlog_s) if backlog_s else 0.0
        receive_s = 100.0 + true_s + rng.uniform(1e-4, 0.03) + late_s
        if check.observe(k + 9, receive_s):
            return True
    return False


@pytest.mark.parametrize('true_rate_hz, expected_hz, mismatch', [
    (200.0, 200.0, False), (819.2, 819.2, False), (819.2 / 4, 200.0, True),    # 204.8 Hz: SMPL_PRD 3
    (819.2, 200.0, True), (500.0 * 1.0002, 500.0, False),                       # a 200 ppm crystal is no mismatch
])
def test_rate_check_measures_the_device_rate_despite_latency_jitter(true_rate_hz, expected_hz, mismatch):
    check = RateCheck(sample_period_s=1.0 / expected_hz)
    # A mismatch is measured three times (3 s each), a match once.
    assert _stream(check, true_rate_hz=true_rate_hz, seconds=10.0 if mismatch else 4.0, seed=3)
    assert 1.0 / check.measured_period_s == pytest.approx(true_rate_hz, rel=2e-3)
    assert check.mismatch is mismatch
    assert len(check.mismatched_periods_s) == (2 if mismatch else 0)
    assert all(1.0 / p == pytest.approx(true_rate_hz, rel=2e-3) for p in check.mismatched_periods_s)


def test_rate_check_measures_again_after_a_startup_backlog():
    """The host reads 0.15 s late at first, catching up over 2 s: the first 3 s measure ~5 % too fast (as a
    loaded start once did: 860.6 Hz for 819.2 Hz); the second attempt, backlog read, measures the device."""
    check = RateCheck(sample_period_s=1.0 / 819.2)
    assert _stream(check, true_rate_hz=819.2, seconds=7.0, seed=5, backlog_s=2.0, backlog_latency_s=0.15)
    assert len(check.mismatched_periods_s) == 1 and 1.0 / check.mismatched_periods_s[0] > 819.2 * 1.02
    assert 1.0 / check.measured_period_s == pytest.approx(819.2, rel=2e-3)
    assert not check.mismatch
    single = RateCheck(sample_period_s=1.0 / 819.2, attempts=1)
    assert _stream(single, true_rate_hz=819.2, seconds=4.0, seed=5, backlog_s=2.0, backlog_latency_s=0.15)
    assert single.mismatch   # what the one-attempt check said


def test_rate_check_waits_out_a_backlog_longer_than_one_attempt():
    """A start so loaded that the host reads late for 5 s (0.3 s late at first): the first two attempts measure
    too fast; the third, the backlog read, measures the device. The check with two attempts named a mismatch."""
    check = RateCheck(sample_period_s=1.0 / 819.2)
    assert _stream(check, true_rate_hz=819.2, seconds=10.0, seed=6, backlog_s=5.0, backlog_latency_s=0.3)
    assert len(check.mismatched_periods_s) == 2
    assert all(1.0 / p > 819.2 * 1.01 for p in check.mismatched_periods_s)
    assert 1.0 / check.measured_period_s == pytest.approx(819.2, rel=2e-3) and not check.mismatch
    two = RateCheck(sample_period_s=1.0 / 819.2, attempts=2)
    assert _stream(two, true_rate_hz=819.2, seconds=10.0, seed=6, backlog_s=5.0, backlog_latency_s=0.3)
    assert two.mismatch


def test_rate_check_undecided_before_its_span():
    check = RateCheck(sample_period_s=1 / 200.0)
    assert not _stream(check, true_rate_hz=200.0, seconds=2.5, seed=1)
    assert not check.decided and not check.mismatch


class _Device(threading.Thread):
    """Plays a streaming device on a pty's master at its own rate, in real time."""

    def __init__(self, pty: Pty, *, rate_hz: float, frame) -> None:
        super().__init__(daemon=True)
        self.pty, self.rate_hz, self.frame = pty, rate_hz, frame
        self.halt = threading.Event()

    def run(self) -> None:
        t0, k = time.monotonic(), 0
        while not self.halt.is_set():
            due = int((time.monotonic() - t0) * self.rate_hz)
            data = b''.join(self.frame(i) for i in range(k, due + 1))
            k = due + 1
            try:
                self.pty.write(data)
            except OSError:
                return
            time.sleep(0.005)


def _read_until_error(driver, timeout_s: float = 25.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        driver.read_samples(0.05)
    return None


def _imu_frame(k: int) -> bytes:
    return encode_imu_frame(ImuBurst(sample_counter=k, supply_counts=2068, gyro_counts=(0, 0, 0),
                                     accel_counts=(0, 0, 300), magn_counts=(0, 0, 0), temp_counts=0,
                                     aux_adc_counts=0))


def test_imu_driver_told_200_hz_stops_naming_both_rates_when_the_device_sends_819_hz():
    pty = Pty()
    device = _Device(pty, rate_hz=819.2, frame=_imu_frame)
    device.start()
    try:
        with ImuDriver(pty.path, sample_rate_hz=200.0, range_mps2=RANGE_MPS2) as driver:
            with pytest.raises(SampleRateMismatchError) as error:
                _read_until_error(driver)
        message = str(error.value)
        assert pty.path in message and '819' in message and '200 Hz is expected' in message
    finally:
        device.halt.set()
        device.join(2.0)
        pty.close()


def test_encoder_driver_at_the_right_rate_streams_on_and_reports_the_measured_period():
    pty = Pty()
    device = _Device(pty, rate_hz=500.0, frame=lambda k: encode_encoder_frame(
        EncoderFrame(sample_counter=k, position_counts=(k * 7) % 524288, status=0)))
    device.start()
    try:
        with EncoderDriver(pty.path, sample_period_s=0.002) as driver:
            deadline = time.monotonic() + 15.0
            while driver.measured_period_s is None and time.monotonic() < deadline:
                driver.read_samples(0.05)
            assert driver.measured_period_s == pytest.approx(0.002, rel=0.005)
    finally:
        device.halt.set()
        device.join(2.0)
        pty.close()
