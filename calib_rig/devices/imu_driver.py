"""ADIS16400 bridge driver: bursts off a serial port → stamped samples in SI units."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from calib_rig.devices.imu_protocol import (
    ACCEL_MPS2_PER_LSB,
    GYRO_RAD_S_PER_LSB,
    IMU_DEFAULT_BAUDRATE,
    SUPPLY_V_PER_LSB,
    TEMPERATURE_C_AT_ZERO_COUNTS,
    TEMPERATURE_C_PER_LSB,
    ImuBurst,
    ImuFrameDecoder,
)
from calib_rig.devices.stream_driver import StreamDriver


@dataclass(frozen=True, kw_only=True)
class ImuSample:
    stamp_s: float                            # host time (the driver's clock) of the burst
    sample_counter: int                       # unwrapped: k of device time k / f_s
    accel_mps2: tuple[float, float, float]    # specific force, sensor axes
    gyro_rad_s: tuple[float, float, float]
    temperature_c: float
    saturated: bool                           # some |accel| axis beyond the sensor's specified range
    error_alarm: bool                         # EA bit: read diag_stat (DiagStat flags)
    diag_stat: int = 0
    supply_v: float = 0.0
    new_data: bool = True                     # False: the bridge read before the sensor updated


def sample_from_burst(burst: ImuBurst, *, stamp_s: float, sample_counter: int, range_mps2: float) -> ImuSample:
    """``range_mps2``: the sensor's specified range (its spec file); the 14 bits reach further.

    The scale conversions of imu_protocol (counts × LSB) in plain floats: the same products, bit for
    bit, without numpy's cost per call on three numbers (~25 µs a sample, 2 % of a core at 819.2 Hz).
    """
    ax, ay, az = (float(c) * ACCEL_MPS2_PER_LSB for c in burst.accel_counts)
    wx, wy, wz = (float(c) * GYRO_RAD_S_PER_LSB for c in burst.gyro_counts)
    return ImuSample(
        stamp_s=stamp_s, sample_counter=sample_counter,
        accel_mps2=(ax, ay, az),
        gyro_rad_s=(wx, wy, wz),
        temperature_c=TEMPERATURE_C_AT_ZERO_COUNTS + float(burst.temp_counts) * TEMPERATURE_C_PER_LSB,
        saturated=abs(ax) > range_mps2 or abs(ay) > range_mps2 or abs(az) > range_mps2,
        error_alarm=burst.error_alarm, diag_stat=burst.diag_stat,
        supply_v=float(burst.supply_counts) * SUPPLY_V_PER_LSB, new_data=burst.new_data)


class ImuDriver(StreamDriver[ImuBurst]):
    """Reads the IMU bridge on ``url``; stamps are offset + k / f_s (see SampleClock)."""

    device = 'the IMU'

    def __init__(self, url: str, *, sample_rate_hz: float, range_mps2: float, baudrate: int = IMU_DEFAULT_BAUDRATE,
                 clock: Callable[[], float] = time.time, check_rate: bool = True):
        if not sample_rate_hz > 0:
            raise ValueError(f'sample rate must be > 0 Hz, got {sample_rate_hz!r}')
        if not range_mps2 > 0:
            raise ValueError(f'range must be > 0 m/s², got {range_mps2!r}')
        self.range_mps2 = range_mps2
        super().__init__(url, sample_period_s=1.0 / sample_rate_hz, decoder=ImuFrameDecoder(), baudrate=baudrate,
                         clock=clock, check_rate=check_rate)

    @property
    def sample_rate_hz(self) -> float:
        return 1.0 / self._timing.sample_period_s

    def read_samples(self, timeout_s: float) -> list[ImuSample]:
        """Every sample that has arrived; waits up to ``timeout_s`` for at least one (see read_stamped)."""
        return [sample_from_burst(b, stamp_s=stamp, sample_counter=counter, range_mps2=self.range_mps2)
                for counter, stamp, b in self.read_stamped(timeout_s)]
