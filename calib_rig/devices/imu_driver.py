"""ADIS16400 bridge driver: bursts off a serial port → stamped samples in SI units."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from calib_rig.devices.imu_protocol import (
    IMU_DEFAULT_BAUDRATE,
    ImuBurst,
    ImuFrameDecoder,
    accel_mps2_from_counts,
    gyro_rad_s_from_counts,
    supply_v_from_counts,
    temperature_c_from_counts,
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
    """``range_mps2``: the sensor's specified range (its spec file); the 14 bits reach further."""
    accel = accel_mps2_from_counts(burst.accel_counts)
    ax, ay, az = (float(a) for a in accel)
    wx, wy, wz = (float(w) for w in gyro_rad_s_from_counts(burst.gyro_counts))
    return ImuSample(
        stamp_s=stamp_s, sample_counter=sample_counter,
        accel_mps2=(ax, ay, az),
        gyro_rad_s=(wx, wy, wz),
        temperature_c=float(temperature_c_from_counts(burst.temp_counts)),
        saturated=bool(np.any(np.abs(accel) > range_mps2)),
        error_alarm=burst.error_alarm, diag_stat=burst.diag_stat,
        supply_v=float(supply_v_from_counts(burst.supply_counts)), new_data=burst.new_data)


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
