"""Speed-controller driver: one command, one reply, limits enforced before anything is sent."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from calib_rig.core.errors import SpeedLimitError
from calib_rig.devices.errors import (
    DeviceProtocolError,
    DeviceTimeoutError,
    MotorControllerError,
    PortDisconnectedError,
)
from calib_rig.devices.motor_protocol import (
    MOTOR_DEFAULT_BAUDRATE,
    SEQUENCE_MODULUS,
    MotorCommand,
    MotorCommandKind,
    MotorErrorCode,
    MotorReply,
    MotorReplyDecoder,
    MotorReplyKind,
    encode_command,
)
from calib_rig.devices.serial_port import SerialLink


@dataclass(frozen=True, kw_only=True)
class MotorStatus:
    omega_rad_s: float           # measured table speed, + counter-clockwise from above
    omega_setpoint_rad_s: float  # where the controller's ramp is heading
    current_a: float
    enabled: bool
    fault_code: MotorErrorCode   # latched fault, NONE when healthy

    @property
    def faulted(self) -> bool:
        return self.fault_code is not MotorErrorCode.NONE


@dataclass(frozen=True, kw_only=True)
class MotorDriverStats:
    bytes_received: int
    frames_ok: int
    bad_checksum: int
    bad_header: int
    bad_payload: int
    bytes_discarded: int
    truncated: int
    commands_sent: int
    naks: int
    stale_replies: int  # replies whose sequence is not the pending command's (late or duplicated)
    timeouts: int


class MotorDriver:
    """Talks to the speed controller on ``url``. Not thread-safe: call it from one thread."""

    def __init__(self, url: str, *, max_speed_rad_s: float, max_ramp_rad_s2: float,
                 reply_timeout_s: float = 0.5, baudrate: int = MOTOR_DEFAULT_BAUDRATE):
        for name, value in (('max_speed_rad_s', max_speed_rad_s), ('max_ramp_rad_s2', max_ramp_rad_s2),
                            ('reply_timeout_s', reply_timeout_s)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be a finite value > 0, got {value!r}')
        self.max_speed_rad_s = max_speed_rad_s
        self.max_ramp_rad_s2 = max_ramp_rad_s2
        self.reply_timeout_s = reply_timeout_s
        self._decoder = MotorReplyDecoder()
        self._link = SerialLink(url, baudrate=baudrate)
        self._link.reset_input()
        self._sequence = 0
        self._commands_sent = self._naks = self._stale = self._timeouts = 0

    @property
    def port(self) -> str:
        return self._link.name

    @property
    def connected(self) -> bool:
        return self._link.is_open

    @property
    def stats(self) -> MotorDriverStats:
        return MotorDriverStats(**vars(self._decoder.stats), commands_sent=self._commands_sent, naks=self._naks,
                                stale_replies=self._stale, timeouts=self._timeouts)

    def enable(self) -> None:
        self._transact(MotorCommandKind.ENABLE)

    def disable(self) -> None:
        self._transact(MotorCommandKind.DISABLE)

    def set_speed(self, omega_rad_s: float) -> None:
        """Ramp the table to ``omega_rad_s``; over the limit raises SpeedLimitError and sends nothing."""
        if not (math.isfinite(omega_rad_s) and abs(omega_rad_s) <= self.max_speed_rad_s):
            raise SpeedLimitError(f'{self.port}: table speed {omega_rad_s!r} rad/s refused, limit is '
                                  f'±{self.max_speed_rad_s:.6g} rad/s; nothing was sent')
        self._transact(MotorCommandKind.SET_SPEED, omega_rad_s)

    def set_ramp(self, alpha_rad_s2: float) -> None:
        """Ramp rate for later speed changes; outside (0, max] raises SpeedLimitError and sends nothing."""
        if not (math.isfinite(alpha_rad_s2) and 0 < alpha_rad_s2 <= self.max_ramp_rad_s2):
            raise SpeedLimitError(f'{self.port}: ramp {alpha_rad_s2!r} rad/s² refused, allowed is '
                                  f'(0, {self.max_ramp_rad_s2:.6g}] rad/s²; nothing was sent')
        self._transact(MotorCommandKind.SET_RAMP, alpha_rad_s2)

    def stop(self) -> None:
        self._transact(MotorCommandKind.STOP)

    def emergency_stop(self) -> None:
        self._transact(MotorCommandKind.ESTOP)

    def query(self) -> MotorStatus:
        reply = self._transact(MotorCommandKind.QUERY, expect=MotorReplyKind.STATUS)
        return MotorStatus(omega_rad_s=reply.omega_rad_s, omega_setpoint_rad_s=reply.omega_setpoint_rad_s,
                           current_a=reply.current_a, enabled=reply.enabled, fault_code=reply.fault_code)

    def close(self) -> None:
        self._link.close()

    def __enter__(self) -> MotorDriver:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _transact(self, kind: MotorCommandKind, value: float = 0.0, *,
                  expect: MotorReplyKind = MotorReplyKind.ACK) -> MotorReply:
        self._sequence = (self._sequence + 1) % SEQUENCE_MODULUS
        sequence = self._sequence
        self._link.write(encode_command(MotorCommand(kind=kind, sequence=sequence, value=value)))
        self._commands_sent += 1
        deadline = time.monotonic() + self.reply_timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self._timeouts += 1
                raise DeviceTimeoutError(self.port, f'reply to {kind.name} (sequence {sequence})',
                                         self.reply_timeout_s)
            try:
                data = self._link.read(remaining)
            except PortDisconnectedError:
                self._decoder.flush()
                raise
            match = None
            for reply in self._decoder.feed(data) if data else []:
                if reply.sequence == sequence and match is None:
                    match = reply
                else:
                    self._stale += 1
            if match is None:
                continue
            if match.kind is MotorReplyKind.NAK:
                self._naks += 1
                raise MotorControllerError(match.error_code, port=self.port, command=kind.name)
            if match.kind is not expect:
                raise DeviceProtocolError(self.port, f'{kind.name} answered by {match.kind.name}, '
                                                     f'expected {expect.name}')
            return match
