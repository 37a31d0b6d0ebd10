"""Typed errors of the device layer. Each message names the port (the pyserial URL)."""

from __future__ import annotations

import enum

from calib_rig.core.errors import CalibRigError


class DeviceError(CalibRigError):
    """Base of every error a device driver raises on purpose."""

    def __init__(self, port: str, message: str):
        super().__init__(f'{port}: {message}')
        self.port = port


class PortNotFoundError(DeviceError):
    """The port could not be opened (missing device, refused socket, bad URL, busy)."""

    def __init__(self, port: str, reason: str = ''):
        super().__init__(port, 'cannot open serial port' + (f' ({reason})' if reason else ''))
        self.reason = reason


class PortDisconnectedError(DeviceError):
    """An open port failed on read or write, or its other side went away."""

    def __init__(self, port: str, reason: str = ''):
        super().__init__(port, 'serial port disconnected' + (f' ({reason})' if reason else ''))
        self.reason = reason


class DeviceTimeoutError(DeviceError):
    """The device did not answer (or a write did not drain) in time."""

    def __init__(self, port: str, what: str, timeout_s: float):
        super().__init__(port, f'no {what} within {timeout_s:g} s')
        self.timeout_s = timeout_s


class SampleRateMismatchError(DeviceError):
    """The device streams at another rate than the host was told: every stamp would be wrong."""

    def __init__(self, port: str, *, device: str, expected_hz: float, measured_hz: float):
        super().__init__(port, f'{device} delivers {measured_hz:.4g} Hz but {expected_hz:.4g} Hz is expected '
                               '(configured rate and device rate differ)')
        self.expected_hz = expected_hz
        self.measured_hz = measured_hz


class DeviceProtocolError(DeviceError):
    """The device answered with something the protocol does not allow here."""


class MotorControllerError(DeviceError):
    """The speed controller refused a command (NAK); ``code`` is a MotorErrorCode."""

    def __init__(self, code: enum.IntEnum, *, port: str = '', command: str = ''):
        name = getattr(code, 'name', str(code))
        what = f'{command} refused' if command else 'command refused'
        super().__init__(port or '<motor>', f'{what} by the speed controller: {name} ({int(code)})')
        self.code = code
        self.command = command
