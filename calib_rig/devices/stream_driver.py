"""What the two streaming drivers (encoder, IMU) share: a port, a decoder, and the sample clock."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Generic, Protocol, Self, TypeVar

from calib_rig.devices.errors import PortDisconnectedError
from calib_rig.devices.framing import DecoderStats, SampleClock, StreamStats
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

    def __init__(self, url: str, *, sample_period_s: float, decoder: FrameDecoder[FrameT], baudrate: int,
                 clock: Callable[[], float] = time.time):
        self._clock = clock
        self._timing = SampleClock(sample_period_s=sample_period_s)
        self._decoder = decoder
        self._link = SerialLink(url, baudrate=baudrate)

    @property
    def port(self) -> str:
        return self._link.name

    @property
    def connected(self) -> bool:
        return self._link.is_open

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
            if stamped or time.monotonic() >= deadline:
                return stamped

    def close(self) -> None:
        self._link.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
