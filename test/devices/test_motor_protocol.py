"""Speed-controller frames: hand-worked bytes, scaling, both directions."""

from __future__ import annotations

import pytest

from calib_rig.devices.motor_protocol import (
    MotorCommand, MotorCommandDecoder, MotorCommandKind, MotorErrorCode, MotorReply, MotorReplyDecoder,
    MotorReplyKind, encode_command, encode_reply,
)

# SET_SPEED, sequence 7, −1.5 rad/s = −1 500 000 µrad/s = 0xFFE91CA0; CRC over 03 04 0007 FFE91CA0 = 0xD9AE
SET_SPEED_BYTES = bytes.fromhex('4D43 03 04 0007 FFE91CA0 D9AE')
# ACK to sequence 7: CRC over 81 00 0007 = 0x5FAB
ACK_BYTES = bytes.fromhex('4D52 81 00 0007 5FAB')


def test_hand_worked_command_and_reply():
    cmd = MotorCommand(kind=MotorCommandKind.SET_SPEED, sequence=7, value=-1.5)
    assert encode_command(cmd) == SET_SPEED_BYTES
    assert MotorCommandDecoder().feed(SET_SPEED_BYTES) == [cmd]
    ack = MotorReply(kind=MotorReplyKind.ACK, sequence=7)
    assert encode_reply(ack) == ACK_BYTES
    assert MotorReplyDecoder().feed(ACK_BYTES) == [ack]


def test_status_reply_scaling():
    status = MotorReply(kind=MotorReplyKind.STATUS, sequence=65535, omega_rad_s=31.415926, omega_setpoint_rad_s=-2.0,
                        current_a=-1.234, enabled=True, fault_code=MotorErrorCode.OVERCURRENT)
    frame = encode_reply(status)
    assert frame[6:10] == (31_415_926).to_bytes(4, 'big') and frame[14:16] == (-1234).to_bytes(2, 'big', signed=True)
    assert frame[16:18] == b'\x01\x08'
    assert MotorReplyDecoder().feed(frame) == [status]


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
