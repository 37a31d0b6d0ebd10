"""The one transport of every driver: a pyserial port opened from a URL, with typed errors.

Any pyserial URL works: a device path (/dev/ttyUSB0), a pseudo-terminal path (the simulator),
socket://host:port, rfc2217://… On Linux a pty whose master side closed makes pyserial raise
SerialException ('device reports readiness to read but returned no data') or the ioctl behind
``in_waiting`` raise OSError EIO; both become PortDisconnectedError, as does a read that
returns b'' although data was signalled. Baud rate is ignored by ptys and sockets.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

import serial

from calib_rig.devices.errors import DeviceTimeoutError, PortDisconnectedError, PortNotFoundError

POLL_INTERVAL_S = 0.01  # the longest a read blocks before re-checking its deadline


def open_port(url: str, *, baudrate: int, timeout_s: float) -> serial.Serial:
    """Open ``url`` (8N1, no flow control) or raise PortNotFoundError naming it."""
    try:
        return serial.serial_for_url(url, baudrate=baudrate, timeout=timeout_s, write_timeout=max(timeout_s, 1.0))
    except (serial.SerialException, OSError, ValueError) as exc:
        raise PortNotFoundError(url, str(exc)) from None


class ByteTransport(Protocol):
    """What a driver needs from a port; SerialLink is the implementation, tests may swap it."""

    name: str

    def read(self, timeout_s: float) -> bytes: ...
    def write(self, data: bytes) -> None: ...
    def close(self) -> None: ...

    @property
    def is_open(self) -> bool: ...


class SerialLink:
    """A port that reads whatever is available, waiting at most ``timeout_s`` for the first byte."""

    def __init__(self, url: str, *, baudrate: int, clock: Callable[[], float] = time.monotonic):
        self.name = url
        self._clock = clock
        self._port = open_port(url, baudrate=baudrate, timeout_s=POLL_INTERVAL_S)
        self._broken: str | None = None

    @property
    def is_open(self) -> bool:
        return self._broken is None and self._port.is_open

    def _fail(self, reason: str) -> PortDisconnectedError:
        self._broken = reason
        self.close()
        return PortDisconnectedError(self.name, reason)

    def read(self, timeout_s: float) -> bytes:
        """All bytes available now, else the first to arrive within ``timeout_s``; b'' on timeout."""
        if self._broken is not None or not self._port.is_open:
            raise PortDisconnectedError(self.name, self._broken or 'port is closed')
        deadline = self._clock() + max(timeout_s, 0.0)
        try:
            while True:
                waiting = self._port.in_waiting
                data = self._port.read(waiting or 1)
                if data:
                    waiting = self._port.in_waiting
                    return data + self._port.read(waiting) if waiting else data
                if self._clock() >= deadline:
                    return b''
        except (serial.SerialException, OSError) as exc:
            raise self._fail(str(exc)) from None

    def write(self, data: bytes) -> None:
        if self._broken is not None or not self._port.is_open:
            raise PortDisconnectedError(self.name, self._broken or 'port is closed')
        try:
            written = self._port.write(data)
        except serial.SerialTimeoutException:
            write_timeout_s = self._port.write_timeout
            assert write_timeout_s is not None, 'only a port with a write timeout times out (open_port sets one)'
            raise DeviceTimeoutError(self.name, 'write drain', write_timeout_s) from None
        except (serial.SerialException, OSError) as exc:
            raise self._fail(str(exc)) from None
        if written is not None and written != len(data):
            raise self._fail(f'wrote {written} of {len(data)} bytes')

    def reset_input(self) -> None:
        """Drop bytes a previous session left in the receive buffer."""
        try:
            self._port.reset_input_buffer()
        except (serial.SerialException, OSError) as exc:
            raise self._fail(str(exc)) from None

    def close(self) -> None:
        try:
            self._port.close()
        except (serial.SerialException, OSError):
            pass  # closing a port whose device vanished must not hide the first error
