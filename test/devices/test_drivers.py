"""The three drivers over real pseudo-terminals: the test plays the device on the master fd."""

from __future__ import annotations

import os
import select
import threading
import time

import pytest

from calib_rig.core.errors import SpeedLimitError
from calib_rig.devices.encoder_driver import EncoderDriver
from calib_rig.devices.encoder_protocol import ENCODER_FRAME_SIZE, EncoderFrame, encode_encoder_frame
from calib_rig.devices.errors import DeviceTimeoutError, MotorControllerError, PortDisconnectedError, PortNotFoundError
from calib_rig.devices.imu_driver import ImuDriver
from calib_rig.devices.imu_protocol import ImuBurst, encode_imu_frame
from calib_rig.devices.motor_driver import MotorDriver
from calib_rig.devices.motor_protocol import (
    MotorCommandDecoder,
    MotorCommandKind,
    MotorErrorCode,
    MotorReply,
    MotorReplyKind,
    encode_reply,
)
from calib_rig.devices.serial_port import open_port

G = 9.80665


class Pty:
    """A pseudo-terminal: the driver opens ``path``, the test is the device on ``master``."""

    def __init__(self) -> None:
        self.master, self._slave = os.openpty()
        self.path = os.ttyname(self._slave)

    def write(self, data: bytes) -> None:
        os.write(self.master, data)

    def received(self, wait_s: float = 0.1) -> bytes:
        data = b''
        while select.select([self.master], [], [], wait_s)[0]:
            data += os.read(self.master, 4096)
        return data

    def close_master(self) -> None:
        if self.master >= 0:
            os.close(self.master)
            self.master = -1

    def close(self) -> None:
        self.close_master()
        os.close(self._slave)


@pytest.fixture
def pty():
    device = Pty()
    yield device
    device.close()


class ManualClock:
    def __init__(self, now_s: float) -> None:
        self.now_s = now_s

    def __call__(self) -> float:
        return self.now_s


def collect(driver, n: int, timeout_s: float = 2.0) -> list:
    samples, deadline = [], time.monotonic() + timeout_s
    while len(samples) < n and time.monotonic() < deadline:
        samples += driver.read_samples(0.05)
    return samples


# --- opening ---------------------------------------------------------------------------------

@pytest.mark.parametrize('make', [
    lambda url: open_port(url, baudrate=115200, timeout_s=0.1),
    lambda url: EncoderDriver(url, sample_period_s=0.002),
    lambda url: ImuDriver(url, sample_rate_hz=819.2, range_mps2=18.0 * 9.80665),
    lambda url: MotorDriver(url, max_speed_rad_s=10.0, max_ramp_rad_s2=5.0),
], ids=['open_port', 'encoder', 'imu', 'motor'])
def test_nonexistent_port_raises_port_not_found_naming_it(make):
    with pytest.raises(PortNotFoundError, match='/dev/does-not-exist-calib') as info:
        make('/dev/does-not-exist-calib')
    assert info.value.port == '/dev/does-not-exist-calib'


def test_unknown_url_scheme_is_port_not_found():
    with pytest.raises(PortNotFoundError, match='nope://x'):
        open_port('nope://x', baudrate=9600, timeout_s=0.1)


# --- encoder ---------------------------------------------------------------------------------

def encoder_bytes(counters, position=1000):
    return b''.join(encode_encoder_frame(EncoderFrame(sample_counter=k % 2**32, position_counts=position, status=0))
                    for k in counters)


def test_encoder_stamps_follow_counter_times_period_on_the_lower_envelope(pty):
    period = 0.002
    clock = ManualClock(100.0)
    with EncoderDriver(pty.path, sample_period_s=period, clock=clock) as driver:
        # true offset 90.0 s; batches are read 5 ms, then 1 ms (×10: the 4 ms is slewed out at
        # 0.5 ms a read), then 40 ms after their last sample
        stamps = {}
        latencies = [0.005] + [0.001] * 10 + [0.040]
        for batch, latency in enumerate(latencies):
            counters = range(5 * batch, 5 * batch + 5)
            clock.now_s = 90.0 + counters[-1] * period + latency
            pty.write(encoder_bytes(counters))
            stamps.update({s.sample_counter: s.stamp_s for s in collect(driver, 5)})
        n = 5 * len(latencies)
        assert sorted(stamps) == list(range(n))
        for k in range(n - 5, n):
            assert stamps[k] == pytest.approx(90.001 + k * period, abs=1e-5)  # 100 ppm ageing
        assert all(stamps[k + 1] > stamps[k] for k in range(n - 1))
        assert driver.stats.samples == n and driver.stats.lost_frames == 0


def test_encoder_sample_fields_lost_frames_and_wrap(pty):
    with EncoderDriver(pty.path, sample_period_s=0.002) as driver:
        pty.write(encode_encoder_frame(EncoderFrame(sample_counter=2**32 - 2, position_counts=131072, status=1)))
        pty.write(encoder_bytes([2**32 - 1, 2**32 + 2, 2**32 + 3]))
        samples = collect(driver, 4)
        assert [s.sample_counter for s in samples] == [2**32 - 2, 2**32 - 1, 2**32 + 2, 2**32 + 3]
        assert samples[0].angle_rad == pytest.approx(3.141592653589793 / 2) and samples[0].status == 1
        assert samples[2].stamp_s - samples[1].stamp_s == pytest.approx(3 * 0.002, abs=1e-6)
        assert driver.stats.lost_frames == 2 and driver.connected


def test_encoder_port_closed_mid_frame(pty):
    driver = EncoderDriver(pty.path, sample_period_s=0.002)
    try:
        frames = encoder_bytes([7, 8])
        pty.write(frames[:ENCODER_FRAME_SIZE + 5])
        samples = collect(driver, 1)
        deadline = time.monotonic() + 2.0
        while driver.stats.bytes_received < ENCODER_FRAME_SIZE + 5 and time.monotonic() < deadline:
            samples += driver.read_samples(0.01)
        assert [s.sample_counter for s in samples] == [7]
        pty.close_master()
        with pytest.raises(PortDisconnectedError, match=pty.path):
            driver.read_samples(0.5)
        assert driver.stats.truncated == 1 and not driver.connected
        with pytest.raises(PortDisconnectedError):  # the port stays gone; the frame is not recounted
            driver.read_samples(0.1)
        assert driver.stats.truncated == 1
    finally:
        driver.close()


def test_read_times_out_empty_when_the_device_is_silent(pty):
    with EncoderDriver(pty.path, sample_period_s=0.002) as driver:
        start = time.monotonic()
        assert driver.read_samples(0.1) == []
        assert 0.09 <= time.monotonic() - start < 0.5


# --- IMU -------------------------------------------------------------------------------------

def test_imu_samples_in_si_units_with_stamps_and_saturation(pty):
    rate_hz = 819.2 / 8
    clock = ManualClock(50.0)
    bursts = [ImuBurst(sample_counter=k, supply_counts=2068, gyro_counts=(20, 0, -20),
                       accel_counts=(300, -300, 6006 if k == 3 else 0), magn_counts=(0, 0, 0), temp_counts=10,
                       aux_adc_counts=0, error_alarm=(k == 4)) for k in (0, 1, 2, 3, 4, 6)]
    with ImuDriver(pty.path, sample_rate_hz=rate_hz, range_mps2=18.0 * 9.80665, clock=clock) as driver:
        pty.write(b'garbage' + b''.join(encode_imu_frame(b) for b in bursts))
        samples = collect(driver, 6)
        assert [s.sample_counter for s in samples] == [0, 1, 2, 3, 4, 6]
        first = samples[0]
        assert first.accel_mps2 == pytest.approx((300 * 0.00333 * G, -300 * 0.00333 * G, 0.0))
        assert first.gyro_rad_s == pytest.approx((0.017453292519943295, 0.0, -0.017453292519943295))
        assert first.temperature_c == pytest.approx(26.4) and first.supply_v == pytest.approx(5.0, abs=1e-3)
        assert [s.saturated for s in samples] == [False, False, False, True, False, False]  # 6006 LSB = 20 g
        assert [s.error_alarm for s in samples] == [False, False, False, False, True, False]
        assert samples[5].stamp_s - samples[0].stamp_s == pytest.approx(6 / rate_hz)
        stats = driver.stats
        assert (stats.lost_frames, stats.samples, stats.bytes_discarded) == (1, 6, len(b'garbage'))


# --- motor -----------------------------------------------------------------------------------

class FakeController(threading.Thread):
    """The controller's state machine as docs/protocols/motor.md states it, on the pty master."""

    def __init__(self, fd: int, *, max_speed_rad_s: float = 100.0, silent_for: int = 0, delay_s: float = 0.0,
                 stale_first: bool = False):
        super().__init__(daemon=True)
        self.fd, self.max_speed_rad_s = fd, max_speed_rad_s
        self.silent_for, self.delay_s, self.stale_first = silent_for, delay_s, stale_first
        self.commands = []
        self.enabled, self.fault = False, MotorErrorCode.NONE
        self.setpoint_rad_s = 0.0
        self._halt = threading.Event()

    def answer(self, cmd) -> MotorReply:
        nak = lambda code: MotorReply(kind=MotorReplyKind.NAK, sequence=cmd.sequence, error_code=code)  # noqa: E731
        kind = cmd.kind
        if kind is MotorCommandKind.QUERY:
            return MotorReply(kind=MotorReplyKind.STATUS, sequence=cmd.sequence, omega_rad_s=self.setpoint_rad_s,
                              omega_setpoint_rad_s=self.setpoint_rad_s, current_a=0.5, enabled=self.enabled,
                              fault_code=self.fault)
        if kind is MotorCommandKind.ENABLE:
            self.enabled, self.fault, self.setpoint_rad_s = True, MotorErrorCode.NONE, 0.0
        elif kind is MotorCommandKind.DISABLE:
            self.enabled = False
        elif kind is MotorCommandKind.ESTOP:
            self.enabled, self.fault, self.setpoint_rad_s = False, MotorErrorCode.ESTOP_ACTIVE, 0.0
        elif kind is MotorCommandKind.STOP:
            self.setpoint_rad_s = 0.0
        elif kind is MotorCommandKind.SET_SPEED:
            if self.fault is MotorErrorCode.ESTOP_ACTIVE:
                return nak(MotorErrorCode.ESTOP_ACTIVE)
            if not self.enabled:
                return nak(MotorErrorCode.NOT_ENABLED)
            if abs(cmd.value) > self.max_speed_rad_s:
                return nak(MotorErrorCode.SPEED_OUT_OF_RANGE)
            self.setpoint_rad_s = cmd.value
        return MotorReply(kind=MotorReplyKind.ACK, sequence=cmd.sequence)

    def run(self) -> None:
        decoder = MotorCommandDecoder()
        while not self._halt.is_set():
            if not select.select([self.fd], [], [], 0.01)[0]:
                continue
            for cmd in decoder.feed(os.read(self.fd, 4096)):
                self.commands.append(cmd)
                if self.silent_for > 0:
                    self.silent_for -= 1
                    continue
                time.sleep(self.delay_s)
                if self.stale_first:
                    self.stale_first = False
                    os.write(self.fd, encode_reply(MotorReply(kind=MotorReplyKind.ACK, sequence=cmd.sequence - 1)))
                os.write(self.fd, encode_reply(self.answer(cmd)))

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=2.0)


@pytest.fixture
def controller(pty, request):
    device = FakeController(pty.master, **getattr(request, 'param', {}))
    device.start()
    yield device
    device.stop()


def motor(pty, **kwargs) -> MotorDriver:
    return MotorDriver(pty.path, **{'max_speed_rad_s': 20.0, 'max_ramp_rad_s2': 5.0, 'reply_timeout_s': 0.3,
                                    **kwargs})


def test_motor_commands_get_replies_with_their_sequence(pty, controller):
    with motor(pty) as driver:
        driver.set_ramp(2.0)
        driver.enable()
        driver.set_speed(-12.5)
        status = driver.query()
        assert status.enabled and status.omega_setpoint_rad_s == -12.5 and status.current_a == 0.5
        assert not status.faulted
        driver.stop()
        assert driver.query().omega_setpoint_rad_s == 0.0
        driver.disable()
        assert [c.sequence for c in controller.commands] == list(range(1, 8))
        assert [c.kind for c in controller.commands][:3] == [MotorCommandKind.SET_RAMP, MotorCommandKind.ENABLE,
                                                             MotorCommandKind.SET_SPEED]
        assert controller.commands[0].value == 2.0 and controller.commands[2].value == -12.5
        assert driver.stats.commands_sent == 7 and driver.stats.stale_replies == 0


def test_motor_nak_raises_with_the_code(pty, controller):
    with motor(pty) as driver:
        with pytest.raises(MotorControllerError, match='NOT_ENABLED') as info:
            driver.set_speed(1.0)
        assert info.value.code is MotorErrorCode.NOT_ENABLED and pty.path in str(info.value)
        driver.enable()
        driver.emergency_stop()
        with pytest.raises(MotorControllerError) as info:
            driver.set_speed(1.0)
        assert info.value.code is MotorErrorCode.ESTOP_ACTIVE
        assert driver.query().fault_code is MotorErrorCode.ESTOP_ACTIVE
        driver.enable()  # clears the latch
        driver.set_speed(1.0)
        assert driver.stats.naks == 2


@pytest.mark.parametrize('call', [lambda d: d.set_speed(20.001), lambda d: d.set_speed(-25.0),
                                  lambda d: d.set_speed(float('nan')), lambda d: d.set_ramp(5.5),
                                  lambda d: d.set_ramp(0.0)],
                         ids=['over', 'under', 'nan', 'ramp_over', 'ramp_zero'])
def test_motor_refuses_over_limit_before_sending_a_byte(pty, call):
    with motor(pty) as driver:
        with pytest.raises(SpeedLimitError, match=pty.path):
            call(driver)
        assert pty.received(0.1) == b''
        assert driver.stats.commands_sent == 0


def test_motor_no_reply_is_a_timeout(pty):
    with motor(pty, reply_timeout_s=0.1) as driver:
        start = time.monotonic()
        with pytest.raises(DeviceTimeoutError, match='ENABLE'):
            driver.enable()
        assert 0.1 <= time.monotonic() - start < 0.5
        assert pty.received() != b'' and driver.stats.timeouts == 1


@pytest.mark.parametrize('controller', [{'delay_s': 0.15}], indirect=True)
def test_motor_late_reply_is_skipped_as_stale_on_the_next_command(pty, controller):
    with motor(pty, reply_timeout_s=0.1) as driver:
        with pytest.raises(DeviceTimeoutError):
            driver.enable()
        controller.delay_s = 0.0
        time.sleep(0.1)
        driver.query()
        assert driver.stats.stale_replies == 1


@pytest.mark.parametrize('controller', [{'stale_first': True}], indirect=True)
def test_motor_reply_with_wrong_sequence_is_skipped(pty, controller):
    with motor(pty) as driver:
        driver.enable()
        assert driver.stats.stale_replies == 1 and driver.stats.frames_ok == 2


def test_motor_port_gone_raises_port_disconnected(pty):
    with motor(pty) as driver:
        pty.close_master()
        with pytest.raises(PortDisconnectedError, match=pty.path):
            driver.query()
        assert not driver.connected
