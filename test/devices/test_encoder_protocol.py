"""Encoder card frame: hand-worked bytes and field limits."""

from __future__ import annotations

import pytest

from calib_rig.devices.encoder_protocol import (
    ENCODER_FRAME_SIZE,
    EncoderFrame,
    EncoderFrameDecoder,
    EncoderStatus,
    encode_encoder_frame,
)

# counter 0x01020304, position 524 287 (0x07FFFF), SIGNAL_LOSS; CRC over bytes 2…9 = 0xDC78
WORKED = EncoderFrame(sample_counter=0x01020304, position_counts=524_287, status=EncoderStatus.SIGNAL_LOSS)
WORKED_BYTES = bytes.fromhex('EB90 01020304 07FFFF 01 DC78')


def test_hand_worked_frame():
    assert encode_encoder_frame(WORKED) == WORKED_BYTES
    assert len(WORKED_BYTES) == ENCODER_FRAME_SIZE
    assert EncoderFrameDecoder().feed(WORKED_BYTES) == [WORKED]


@pytest.mark.parametrize('fields', [dict(sample_counter=-1, position_counts=0),
                                    dict(sample_counter=2**32, position_counts=0),
                                    dict(sample_counter=0, position_counts=524_288),
                                    dict(sample_counter=0, position_counts=-1),
                                    dict(sample_counter=0, position_counts=0, status=0x10)])
def test_encode_refuses_fields_the_frame_cannot_carry(fields):
    with pytest.raises(ValueError):
        encode_encoder_frame(EncoderFrame(**fields))
