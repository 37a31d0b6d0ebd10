"""Encoder decoder card driver: frames off a serial port → stamped table-angle samples."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from calib_rig.core.kinematics import ENCODER_COUNTS_PER_REV
from calib_rig.devices.encoder_protocol import ENCODER_DEFAULT_BAUDRATE, EncoderFrame, EncoderFrameDecoder
from calib_rig.devices.stream_driver import StreamDriver

RAD_PER_COUNT = 2.0 * math.pi / ENCODER_COUNTS_PER_REV


@dataclass(frozen=True, kw_only=True)
class EncoderSample:
    stamp_s: float        # host time (the driver's clock) of the sampling instant
    sample_counter: int   # unwrapped: k of device time k·T_s
    position_counts: int  # 0 … 524 287
    angle_rad: float      # 2π · position / 524 288, in [0, 2π)
    status: int           # EncoderStatus flags


class EncoderDriver(StreamDriver[EncoderFrame]):
    """Reads the encoder card on ``url``; stamps are offset + k·T_s (see SampleClock)."""

    device = 'the encoder decoder card'

    def __init__(self, url: str, *, sample_period_s: float, baudrate: int = ENCODER_DEFAULT_BAUDRATE,
                 clock: Callable[[], float] = time.time, check_rate: bool = True):
        super().__init__(url, sample_period_s=sample_period_s, decoder=EncoderFrameDecoder(), baudrate=baudrate,
                         clock=clock, check_rate=check_rate)

    @property
    def sample_period_s(self) -> float:
        return self._timing.sample_period_s

    def read_samples(self, timeout_s: float) -> list[EncoderSample]:
        """Every sample that has arrived; waits up to ``timeout_s`` for at least one (see read_stamped)."""
        return [EncoderSample(stamp_s=stamp, sample_counter=counter, position_counts=f.position_counts,
                              angle_rad=f.position_counts * RAD_PER_COUNT, status=f.status)
                for counter, stamp, f in self.read_stamped(timeout_s)]
