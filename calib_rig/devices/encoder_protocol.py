"""Encoder decoder card: one frame per sample of the 19-bit absolute encoder.

Frame, 12 bytes, big-endian (docs/protocols/encoder.md):

    0  2  sync 0xEB 0x90
    2  4  uint32 sample counter k (wraps); the sample was taken at device time k·T_s
    6  3  uint24 position, 0 … 524 287 (bits 23…19 zero)
    9  1  uint8  status flags (EncoderStatus)
    10 2  CRC-16/CCITT-FALSE over bytes 2…9

T_s is configuration (default 0.002 s), not in the frame.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass

from calib_rig.core.kinematics import ENCODER_COUNTS_PER_REV
from calib_rig.devices.framing import DecoderStats, ScannerDecoder, fixed_length, seal

ENCODER_SYNC = b'\xEB\x90'
ENCODER_FRAME_SIZE = 12
ENCODER_DEFAULT_SAMPLE_PERIOD_S = 0.002
ENCODER_DEFAULT_BAUDRATE = 230_400  # 12 B × 10 bit × 500 Hz = 60 kbit/s; headroom to 1.9 kHz

_BODY = struct.Struct('>I3sB')  # counter, position (uint24), status

__all__ = [
    'DecoderStats', 'ENCODER_COUNTS_PER_REV', 'ENCODER_DEFAULT_BAUDRATE', 'ENCODER_DEFAULT_SAMPLE_PERIOD_S',
    'ENCODER_FRAME_SIZE', 'ENCODER_SYNC', 'EncoderFrame', 'EncoderFrameDecoder', 'EncoderStatus',
    'encode_encoder_frame',
]


class EncoderStatus(enum.IntFlag):
    """Status byte of a frame; bits 4…7 are reserved and sent as zero."""

    OK = 0
    SIGNAL_LOSS = 0x01        # no answer from the encoder head: position repeats the last good one
    ENCODER_CRC_ERROR = 0x02  # the head's own (BiSS/SSI) CRC failed: position repeats the last good one
    OVERSPEED = 0x04          # position moved ≥ half a revolution in one period: velocity is ambiguous
    TX_OVERRUN = 0x08         # the card's UART buffer overflowed: frames were dropped before this one


@dataclass(frozen=True, kw_only=True)
class EncoderFrame:
    sample_counter: int
    position_counts: int
    status: int = 0


def encode_encoder_frame(frame: EncoderFrame) -> bytes:
    if not 0 <= frame.sample_counter < 1 << 32:
        raise ValueError(f'sample counter {frame.sample_counter} is not a uint32')
    if not 0 <= frame.position_counts < ENCODER_COUNTS_PER_REV:
        raise ValueError(f'position {frame.position_counts} outside 0…{ENCODER_COUNTS_PER_REV - 1}')
    if not 0 <= frame.status <= 0x0F:
        raise ValueError(f'status 0x{frame.status:X} uses reserved bits')
    body = _BODY.pack(frame.sample_counter, frame.position_counts.to_bytes(3, 'big'), frame.status)
    return seal(ENCODER_SYNC, body)


def _parse(frame: bytes) -> EncoderFrame:
    counter, position, status = _BODY.unpack_from(frame, 2)
    position_counts = int.from_bytes(position, 'big')
    if position_counts >= ENCODER_COUNTS_PER_REV or status & 0xF0:
        raise ValueError('position beyond 19 bits or reserved status bits set')
    return EncoderFrame(sample_counter=counter, position_counts=position_counts, status=status)


class EncoderFrameDecoder(ScannerDecoder[EncoderFrame]):
    """Host side: ``feed`` bytes as they arrive, get whole frames; bad bytes are counted, not raised."""

    def __init__(self) -> None:
        super().__init__(sync=ENCODER_SYNC, frame_length=fixed_length(ENCODER_FRAME_SIZE), parse=_parse)
