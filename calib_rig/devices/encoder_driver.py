"""Encoder decoder card driver: frames off a serial port → stamped table-angle samples."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

from calib_rig.core.kinematics import ENCODER_COUNTS_PER_REV
from calib_rig.devices.encoder_protocol import ENCODER_DEFAULT_BAUDRATE, EncoderFrameDecoder
from calib_rig.devices.errors import PortDisconnectedError
from calib_rig.devices.framing import SampleClock, StreamStats
from calib_rig.devices.serial_port import SerialLink

RAD_PER_COUNT = 2.0 * math.pi / ENCODER_COUNTS_PER_REV


@dataclass(frozen=True, kw_only=True)
class EncoderSample:
    stamp_s: float        # host time (the driver's clock) of the sampling instant
    sample_counter: int   # unwrapped: k of device time k·T_s
    position_counts: int  # 0 … 524 287
    angle_rad: float      # 2π · position / 524 288, in [0, 2π)
    status: int           # EncoderStatus flags


class EncoderDriver:
    """Reads the encoder card on ``url``; stamps are offset + k·T_s (see SampleClock)."""

    def __init__(self, url: str, *, sample_period_s: float, baudrate: int = ENCODER_DEFAULT_BAUDRATE,
                 clock: Callable[[], float] = time.time):
        self._clock = clock
        self._timing = SampleClock(sample_period_s=sample_period_s)
        self._decoder = EncoderFrameDecoder()
        self._link = SerialLink(url, baudrate=baudrate)

    @property
    def port(self) -> str:
        return self._link.name

    @property
    def sample_period_s(self) -> float:
        return self._timing.sample_period_s

    @property
    def connected(self) -> bool:
        return self._link.is_open

    @property
    def stats(self) -> StreamStats:
        return self._timing.stats(self._decoder.stats)

    def read_samples(self, timeout_s: float) -> list[EncoderSample]:
        """Every sample that has arrived; waits up to ``timeout_s`` for at least one.

        Raises PortDisconnectedError (every call, once the port is gone); a frame cut off by
        the disconnection is counted in ``stats.truncated``.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                data = self._link.read(max(deadline - time.monotonic(), 0.0))
            except PortDisconnectedError:
                self._decoder.flush()
                raise
            received_s = self._clock()
            frames = self._decoder.feed(data) if data else []
            stamped = self._timing.stamp_frames(frames, [f.sample_counter for f in frames], received_s)
            if stamped or time.monotonic() >= deadline:
                return [EncoderSample(stamp_s=stamp, sample_counter=counter, position_counts=f.position_counts,
                                      angle_rad=f.position_counts * RAD_PER_COUNT, status=f.status)
                        for counter, stamp, f in stamped]

    def close(self) -> None:
        self._link.close()

    def __enter__(self) -> EncoderDriver:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()
