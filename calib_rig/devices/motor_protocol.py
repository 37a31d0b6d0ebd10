"""DC-motor speed controller: binary command/reply frames, both sides in one module.

Frame (docs/protocols/motor.md), big-endian:

    0  2  sync: 0x4D 0x43 ('MC') host → controller, 0x4D 0x52 ('MR') controller → host
    2  1  uint8  kind (MotorCommandKind or MotorReplyKind)
    3  1  uint8  payload length n, fixed per kind (checked before waiting for the body)
    4  2  uint16 sequence number; a reply carries its command's
    6  n  payload (below)
  6+n  2  CRC-16/CCITT-FALSE over bytes 2 … 5+n

Payloads: SET_SPEED int32 µrad/s; SET_RAMP int32 µrad/s²; NAK uint8 error code;
STATUS int32 ω µrad/s, int32 ω_set µrad/s, int16 current 10 mA, uint8 flags (bit 0 enabled),
uint8 fault code. Speeds are the table's, positive counter-clockwise seen from above.
"""

from __future__ import annotations

import enum
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

from calib_rig.devices.framing import DecoderStats, FrameLength, ScannerDecoder, seal

COMMAND_SYNC = b'MC'
REPLY_SYNC = b'MR'
HEADER_SIZE = 6  # sync, kind, length, sequence
MOTOR_DEFAULT_BAUDRATE = 115_200
SPEED_LSB_PER_RAD_S = 1_000_000     # 1 µrad/s; int32 spans ±2147 rad/s
RAMP_LSB_PER_RAD_S2 = 1_000_000     # 1 µrad/s²
CURRENT_LSB_PER_A = 100             # 10 mA; int16 spans ±327.67 A (the motor draws 39 A)
SEQUENCE_MODULUS = 1 << 16
WATCHDOG_TIMEOUT_S = 1.0
STATUS_FLAG_ENABLED = 0x01

__all__ = [
    'COMMAND_SYNC', 'CURRENT_LSB_PER_A', 'DecoderStats', 'MOTOR_DEFAULT_BAUDRATE', 'MotorCommand',
    'MotorCommandDecoder', 'MotorCommandKind', 'MotorErrorCode', 'MotorReply', 'MotorReplyDecoder',
    'MotorReplyKind', 'RAMP_LSB_PER_RAD_S2', 'REPLY_SYNC', 'SEQUENCE_MODULUS', 'SPEED_LSB_PER_RAD_S',
    'WATCHDOG_TIMEOUT_S', 'encode_command', 'encode_reply',
]


class MotorCommandKind(enum.IntEnum):
    ENABLE = 0x01     # energise the drive; clears a latched fault (including ESTOP)
    DISABLE = 0x02    # de-energise; the table coasts
    SET_SPEED = 0x03  # ramp towards value rad/s at the ramp rate
    SET_RAMP = 0x04   # ramp rate value rad/s² for every later speed change
    STOP = 0x05       # ramp to 0, stay enabled
    ESTOP = 0x06      # zero torque and brake now; latch ESTOP_ACTIVE until ENABLE
    QUERY = 0x07      # answered by STATUS


class MotorReplyKind(enum.IntEnum):
    ACK = 0x81
    NAK = 0x82
    STATUS = 0x83


class MotorErrorCode(enum.IntEnum):
    """NAK error codes (1…7) and latched fault codes (7…12) share one table; 0 is none."""

    NONE = 0
    BAD_FRAME = 1            # CRC good but the controller cannot use the frame
    UNKNOWN_COMMAND = 2
    NOT_ENABLED = 3          # SET_SPEED while disabled
    SPEED_OUT_OF_RANGE = 4   # |ω| above the controller's own limit
    RAMP_OUT_OF_RANGE = 5    # α ≤ 0 or above the controller's own limit
    FAULT_LATCHED = 6        # SET_SPEED while a fault other than ESTOP is latched
    ESTOP_ACTIVE = 7         # SET_SPEED after ESTOP, before ENABLE; also the latched fault
    OVERCURRENT = 8
    OVERTEMPERATURE = 9
    UNDERVOLTAGE = 10
    FEEDBACK_LOSS = 11       # the controller lost its own speed feedback
    WATCHDOG = 12            # no valid command for WATCHDOG_TIMEOUT_S while spinning


@dataclass(frozen=True, kw_only=True)
class MotorCommand:
    kind: MotorCommandKind
    sequence: int
    value: float = 0.0  # rad/s for SET_SPEED, rad/s² for SET_RAMP, else 0


@dataclass(frozen=True, kw_only=True)
class MotorReply:
    kind: MotorReplyKind
    sequence: int
    error_code: MotorErrorCode = MotorErrorCode.NONE
    omega_rad_s: float = 0.0
    omega_setpoint_rad_s: float = 0.0
    current_a: float = 0.0
    enabled: bool = False
    fault_code: MotorErrorCode = MotorErrorCode.NONE


_VALUE = struct.Struct('>i')
_NAK = struct.Struct('>B')
_STATUS = struct.Struct('>iihBB')
_HEADER = struct.Struct('>BBH')

COMMAND_PAYLOAD_SIZE: dict[int, int] = {
    MotorCommandKind.ENABLE: 0, MotorCommandKind.DISABLE: 0, MotorCommandKind.SET_SPEED: _VALUE.size,
    MotorCommandKind.SET_RAMP: _VALUE.size, MotorCommandKind.STOP: 0, MotorCommandKind.ESTOP: 0,
    MotorCommandKind.QUERY: 0,
}
REPLY_PAYLOAD_SIZE: dict[int, int] = {
    MotorReplyKind.ACK: 0, MotorReplyKind.NAK: _NAK.size, MotorReplyKind.STATUS: _STATUS.size,
}
_VALUE_SCALE = {MotorCommandKind.SET_SPEED: SPEED_LSB_PER_RAD_S, MotorCommandKind.SET_RAMP: RAMP_LSB_PER_RAD_S2}


def _scaled(value: float, lsb_per_unit: int, fmt: str, what: str) -> int:
    bits = 8 * struct.calcsize(fmt)
    lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    if not math.isfinite(value) or not lo <= round(value * lsb_per_unit) <= hi:
        raise ValueError(f'{what} {value!r} does not fit the {bits}-bit field')
    return round(value * lsb_per_unit)


def _frame(sync: bytes, kind: int, sequence: int, payload: bytes) -> bytes:
    if not 0 <= sequence < SEQUENCE_MODULUS:
        raise ValueError(f'sequence {sequence} is not a uint16')
    return seal(sync, _HEADER.pack(kind, len(payload), sequence) + payload)


def encode_command(cmd: MotorCommand) -> bytes:
    kind = MotorCommandKind(cmd.kind)
    payload = b''
    if kind in _VALUE_SCALE:
        payload = _VALUE.pack(_scaled(cmd.value, _VALUE_SCALE[kind], '>i', kind.name))
    return _frame(COMMAND_SYNC, kind, cmd.sequence, payload)


def encode_reply(reply: MotorReply) -> bytes:
    kind = MotorReplyKind(reply.kind)
    if kind is MotorReplyKind.NAK:
        payload = _NAK.pack(MotorErrorCode(reply.error_code))
    elif kind is MotorReplyKind.STATUS:
        payload = _STATUS.pack(
            _scaled(reply.omega_rad_s, SPEED_LSB_PER_RAD_S, '>i', 'omega'),
            _scaled(reply.omega_setpoint_rad_s, SPEED_LSB_PER_RAD_S, '>i', 'omega setpoint'),
            _scaled(reply.current_a, CURRENT_LSB_PER_A, '>h', 'current'),
            STATUS_FLAG_ENABLED if reply.enabled else 0,
            MotorErrorCode(reply.fault_code))
    else:
        payload = b''
    return _frame(REPLY_SYNC, kind, reply.sequence, payload)


def _length_rule(table: dict[int, int]) -> FrameLength:
    def frame_length(buffer: bytearray, start: int) -> int | None:
        if len(buffer) - start < 4:
            return None
        expected = table.get(buffer[start + 2])
        if expected is None or buffer[start + 3] != expected:
            return 0
        return HEADER_SIZE + expected + 2
    return frame_length


def _parse_command(frame: bytes) -> MotorCommand:
    kind_code, _, sequence = _HEADER.unpack_from(frame, 2)
    kind = MotorCommandKind(kind_code)
    value = 0.0
    if kind in _VALUE_SCALE:
        value = _VALUE.unpack_from(frame, HEADER_SIZE)[0] / _VALUE_SCALE[kind]
    return MotorCommand(kind=kind, sequence=sequence, value=value)


def _parse_reply(frame: bytes) -> MotorReply:
    kind_code, _, sequence = _HEADER.unpack_from(frame, 2)
    kind = MotorReplyKind(kind_code)
    if kind is MotorReplyKind.NAK:
        # An unknown code raises ValueError here: counted as bad_payload, as the module promises.
        return MotorReply(kind=kind, sequence=sequence, error_code=MotorErrorCode(frame[HEADER_SIZE]))
    if kind is MotorReplyKind.STATUS:
        omega, setpoint, current, flags, fault = _STATUS.unpack_from(frame, HEADER_SIZE)
        return MotorReply(kind=kind, sequence=sequence, omega_rad_s=omega / SPEED_LSB_PER_RAD_S,
                          omega_setpoint_rad_s=setpoint / SPEED_LSB_PER_RAD_S,
                          current_a=current / CURRENT_LSB_PER_A, enabled=bool(flags & STATUS_FLAG_ENABLED),
                          fault_code=MotorErrorCode(fault))
    return MotorReply(kind=kind, sequence=sequence)


_FrameT = TypeVar('_FrameT')


class _Decoder(ScannerDecoder[_FrameT]):
    def __init__(self, sync: bytes, table: dict[int, int], parse: Callable[[bytes], _FrameT]) -> None:
        super().__init__(sync=sync, frame_length=_length_rule(table), parse=parse)


class MotorCommandDecoder(_Decoder[MotorCommand]):
    """Controller side: bytes from the host → commands. Bad frames are counted, never answered."""

    def __init__(self) -> None:
        super().__init__(COMMAND_SYNC, COMMAND_PAYLOAD_SIZE, _parse_command)

    def feed(self, data: bytes | bytearray | memoryview) -> list[MotorCommand]:
        return self._scanner.feed(data)


class MotorReplyDecoder(_Decoder[MotorReply]):
    """Host side: bytes from the controller → replies."""

    def __init__(self) -> None:
        super().__init__(REPLY_SYNC, REPLY_PAYLOAD_SIZE, _parse_reply)

    def feed(self, data: bytes | bytearray | memoryview) -> list[MotorReply]:
        return self._scanner.feed(data)
