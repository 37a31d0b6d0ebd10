"""What the two streaming drivers (encoder, IMU) share: a port, a decoder, and the sample clock."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Generic, Protocol, Self, TypeVar

from calib_rig.devices.errors import PortDisconnectedError, SampleRateMismatchError
from calib_rig.devices.framing import DecoderStats, RateCheck, SampleClock, StreamStats
from calib_rig.devices.serial_port import SerialLink


class CountedFrame(Protocol):
    """A frame of a streaming device: it carries the device's uint32 sample counter."""

    @property
    def sample_counter(self) -> int: ...


FrameT = TypeVar('FrameT', bound=CountedFrame)


class FrameDecoder(Protocol[FrameT]):
    @property
    def stats(self) -> DecoderStats: ...

    def feed(self, data: bytes) -> list[FrameT]: ...

    def flush(self) -> None: ...


class StreamDriver(Generic[FrameT]):
    """Reads frames that carry a ``sample_counter``; stamps are offset + k·T (see SampleClock)."""

    device = 'the device'   # for messages: what streams on this port

    def __init__(self, url: str, *, sample_period_s: float, decoder: FrameDecoder[FrameT], baudrate: int,
                 clock: Callable[[], float] = time.time, check_rate: bool = True):
        self._clock = clock
        self._timing = SampleClock(sample_period_s=sample_period_s)
        # The period is the host's belief about the device: checked against what arrives (RateCheck).
        self._rate_check = RateCheck(sample_period_s=sample_period_s) if check_rate else None
        self._resets_seen = 0
        self._decoder = decoder
        self._link = SerialLink(url, baudrate=baudrate)

    @property
    def port(self) -> str:
        return self._link.name

    @property
    def connected(self) -> bool:
        return self._link.is_open

    @property
    def measured_period_s(self) -> float | None:
        """The device's own sample period as measured from the stream, once the rate check decided."""
        return None if self._rate_check is None else self._rate_check.measured_period_s

    @property
    def stats(self) -> StreamStats:
        return self._timing.stats(self._decoder.stats)

    def read_stamped(self, timeout_s: float) -> list[tuple[int, float, FrameT]]:
        """(unwrapped counter, stamp_s, frame) of every frame that has arrived; waits up to
        ``timeout_s`` for at least one.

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
            if stamped and self._rate_check is not None and not self._rate_check.decided:
                self._check_rate(stamped[-1][0], received_s)
            if stamped or time.monotonic() >= deadline:
                return stamped

    def _check_rate(self, counter: int, received_s: float) -> None:
        check = self._rate_check
        assert check is not None
        if self._timing.counter_resets != self._resets_seen:
            self._resets_seen = self._timing.counter_resets
            check.restart()
        if check.observe(counter, received_s) and check.mismatch:
            assert check.measured_period_s is not None
            raise SampleRateMismatchError(self.port, device=self.device, expected_hz=1.0 / check.sample_period_s,
                                          measured_hz=1.0 / check.measured_period_s)

    def close(self) -> None:
        self._link.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
