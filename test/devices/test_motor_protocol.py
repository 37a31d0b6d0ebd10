"""Speed-controller frames: hand-worked bytes, scaling, both directions."""

from __future__ import annotations

import pytest

from calib_rig.devices.motor_protocol import (
    MotorCommand,
    MotorCommandDecoder,
    MotorCommandKind,
    MotorErrorCode,
    MotorReply,
    MotorReplyDecoder,
    MotorReplyKind,
    encode_command,
    encode_reply,
)

# SET_SPEED, sequence 7, −1.5 rad/s = −1 500 000 µrad/s = 0xFFE91CA0; CRC over 03 04 0007 FFE91CA0 = 0xD9AE
SET_SPEED_BYTES = bytes.fromhex('4D43 03 04 0007 FFE91CA0 D9AE')
# ACK to sequence 7: CRC over 81 00 0007 = 0x5FAB
ACK_BYTES = bytes.fromhex('4D52 81 00 0007 5FAB')
# STATUS to sequence 7: ω = ω_set = 1.5 rad/s = 0x0016E360 µrad/s, 39.00 A (Table 3.1 full load) = 3900 × 10 mA
# = 0x0F3C, flags 01 (enabled), fault 00; CRC over 83 0C 0007 0016E360 0016E360 0F3C 01 00 = 0x2388
STATUS_BODY = bytes.fromhex('83 0C 0007 0016E360 0016E360 0F3C 01 00')
STATUS_BYTES = bytes.fromhex('4D52') + STATUS_BODY + bytes.fromhex('2388')


def bitwise_crc16_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE one bit at a time, independent of the table-driven code under test."""
    crc = 0xFFFF
    for byte in data:
        for bit in range(7, -1, -1):
            feedback = ((crc >> 15) ^ (byte >> bit)) & 1
            crc = (crc << 1) & 0xFFFF
            if feedback:
                crc ^= 0x1021
    return crc


def test_hand_worked_crcs():
    assert bitwise_crc16_ccitt_false(b'123456789') == 0x29B1
    for frame in (SET_SPEED_BYTES, ACK_BYTES, STATUS_BYTES):
        assert bitwise_crc16_ccitt_false(frame[2:-2]) == int.from_bytes(frame[-2:], 'big')


def test_hand_worked_command_and_reply():
    cmd = MotorCommand(kind=MotorCommandKind.SET_SPEED, sequence=7, value=-1.5)
    assert encode_command(cmd) == SET_SPEED_BYTES
    assert MotorCommandDecoder().feed(SET_SPEED_BYTES) == [cmd]
    ack = MotorReply(kind=MotorReplyKind.ACK, sequence=7)
    assert encode_reply(ack) == ACK_BYTES
    assert MotorReplyDecoder().feed(ACK_BYTES) == [ack]


def test_hand_worked_status_at_full_load_current():
    status = MotorReply(kind=MotorReplyKind.STATUS, sequence=7, omega_rad_s=1.5, omega_setpoint_rad_s=1.5,
                        current_a=39.0, enabled=True, fault_code=MotorErrorCode.NONE)
    assert encode_reply(status) == STATUS_BYTES
    assert MotorReplyDecoder().feed(STATUS_BYTES) == [status]


def test_status_reply_scaling():
    status = MotorReply(kind=MotorReplyKind.STATUS, sequence=65535, omega_rad_s=31.415926, omega_setpoint_rad_s=-2.0,
                        current_a=-1.23, enabled=True, fault_code=MotorErrorCode.OVERCURRENT)
    frame = encode_reply(status)
    # current in 10 mA units: −1.23 A = −123 = 0xFF85
    assert frame[6:10] == (31_415_926).to_bytes(4, 'big') and frame[14:16] == bytes.fromhex('FF85')
    assert frame[16:18] == b'\x01\x08'
    assert MotorReplyDecoder().feed(frame) == [status]


@pytest.mark.parametrize('current_a, field', [(327.67, '7FFF'), (-327.68, '8000'), (39.004, '0F3C'), (0.004, '0000'),
                                               (-0.006, 'FFFF')])
def test_current_is_carried_in_10_mA_units(current_a, field):
    frame = encode_reply(MotorReply(kind=MotorReplyKind.STATUS, sequence=1, current_a=current_a))
    assert frame[14:16] == bytes.fromhex(field)


@pytest.mark.parametrize('current_a', [327.68, -327.69, float('inf')])
def test_current_beyond_the_int16_field_is_refused(current_a):
    with pytest.raises(ValueError, match='current'):
        encode_reply(MotorReply(kind=MotorReplyKind.STATUS, sequence=1, current_a=current_a))


def test_value_is_rounded_to_the_nearest_micro_unit():
    frame = encode_command(MotorCommand(kind=MotorCommandKind.SET_RAMP, sequence=1, value=0.1234567))
    assert MotorCommandDecoder().feed(frame)[0].value == 0.123457


def test_a_command_is_never_decoded_as_a_reply():
    frame = encode_command(MotorCommand(kind=MotorCommandKind.QUERY, sequence=3))
    decoder = MotorReplyDecoder()
    assert decoder.feed(frame) == [] and decoder.stats.bytes_discarded == len(frame)


@pytest.mark.parametrize('cmd', [MotorCommand(kind=MotorCommandKind.SET_SPEED, sequence=1, value=2148.0),
                                 MotorCommand(kind=MotorCommandKind.SET_SPEED, sequence=1, value=float('nan')),
                                 MotorCommand(kind=MotorCommandKind.STOP, sequence=65536)])
def test_encode_refuses_what_the_frame_cannot_carry(cmd):
    with pytest.raises(ValueError):
        encode_command(cmd)
