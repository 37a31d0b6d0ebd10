"""The resynchronisation contract, identical for the four decoders (framing.py docstring)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from calib_rig.devices import encoder_protocol as enc, imu_protocol as imu, motor_protocol as mot
from calib_rig.devices.framing import seal


@dataclass(frozen=True)
class Protocol:
    name: str
    sync: bytes
    decoder: Callable
    encode: Callable
    random_frame: Callable  # rng -> frame object


def _encoder_frame(rng):
    return enc.EncoderFrame(sample_counter=int(rng.integers(0, 2**32)),
                            position_counts=int(rng.integers(0, 524288)), status=int(rng.integers(0, 16)))


def _imu_burst(rng):
    i14 = lambda: tuple(int(v) for v in rng.integers(-8192, 8192, size=3))  # noqa: E731
    return imu.ImuBurst(sample_counter=int(rng.integers(0, 2**32)), supply_counts=int(rng.integers(0, 4096)),
                        gyro_counts=i14(), accel_counts=i14(), magn_counts=i14(),
                        temp_counts=int(rng.integers(-2048, 2048)), aux_adc_counts=int(rng.integers(0, 4096)),
                        new_data=bool(rng.integers(0, 2)), error_alarm=bool(rng.integers(0, 2)),
                        diag_stat=int(rng.integers(0, 2**16)))


def _motor_command(rng):
    kind = mot.MotorCommandKind(int(rng.choice(list(mot.MotorCommandKind))))
    value = int(rng.integers(-2**31, 2**31)) / 1e6 if kind in (mot.MotorCommandKind.SET_SPEED,
                                                              mot.MotorCommandKind.SET_RAMP) else 0.0
    return mot.MotorCommand(kind=kind, sequence=int(rng.integers(0, 2**16)), value=value)


def _motor_reply(rng):
    kind = mot.MotorReplyKind(int(rng.choice(list(mot.MotorReplyKind))))
    code = lambda: mot.MotorErrorCode(int(rng.choice(list(mot.MotorErrorCode))))  # noqa: E731
    sequence = int(rng.integers(0, 2**16))
    if kind is mot.MotorReplyKind.NAK:
        return mot.MotorReply(kind=kind, sequence=sequence, error_code=code())
    if kind is mot.MotorReplyKind.STATUS:
        return mot.MotorReply(kind=kind, sequence=sequence, omega_rad_s=int(rng.integers(-2**31, 2**31)) / 1e6,
                              omega_setpoint_rad_s=int(rng.integers(-2**31, 2**31)) / 1e6,
                              current_a=int(rng.integers(-2**15, 2**15)) / 1e2, enabled=bool(rng.integers(0, 2)),
                              fault_code=code())
    return mot.MotorReply(kind=kind, sequence=sequence)


PROTOCOLS = [
    Protocol('encoder', enc.ENCODER_SYNC, enc.EncoderFrameDecoder, enc.encode_encoder_frame, _encoder_frame),
    Protocol('imu', imu.IMU_SYNC, imu.ImuFrameDecoder, imu.encode_imu_frame, _imu_burst),
    Protocol('motor_command', mot.COMMAND_SYNC, mot.MotorCommandDecoder, mot.encode_command, _motor_command),
    Protocol('motor_reply', mot.REPLY_SYNC, mot.MotorReplyDecoder, mot.encode_reply, _motor_reply),
]
parametrize = pytest.mark.parametrize('proto', PROTOCOLS, ids=[p.name for p in PROTOCOLS])


def clean_frames(proto, rng, n):
    """n random frames whose bytes hold no sync word except at offset 0, so counts are exact."""
    frames = []
    while len(frames) < n:
        frame = proto.random_frame(rng)
        if proto.encode(frame)[1:].find(proto.sync) < 0:
            frames.append(frame)
    return frames


def garbage(proto, rng, n):
    """n random bytes none of which can begin a sync word."""
    data = rng.integers(0, 256, size=4 * n, dtype=np.uint8).tobytes().replace(proto.sync[:1], b'')
    return data[:n]


def assert_accounted(decoder, decoded_bytes):
    """Every byte fed is in a good frame, discarded, or still pending."""
    s = decoder.stats
    assert s.bytes_received == decoded_bytes + s.bytes_discarded + decoder.pending_bytes


@parametrize
def test_round_trip(proto):
    rng = np.random.default_rng(1)
    frames = [proto.random_frame(rng) for _ in range(300)]
    decoder = proto.decoder()
    assert decoder.feed(b''.join(proto.encode(f) for f in frames)) == frames
    assert decoder.stats.frames_ok == 300 and decoder.stats.bytes_discarded == 0


@parametrize
def test_split_at_every_byte_boundary(proto):
    frames = clean_frames(proto, np.random.default_rng(2), 3)
    stream = b''.join(proto.encode(f) for f in frames)
    for cut in range(len(stream) + 1):
        decoder = proto.decoder()
        assert decoder.feed(stream[:cut]) + decoder.feed(stream[cut:]) == frames, cut
        s = decoder.stats
        assert (s.frames_ok, s.bad_checksum, s.bad_header, s.truncated, s.bytes_discarded) == (3, 0, 0, 0, 0)
    decoder = proto.decoder()
    assert [f for byte in stream for f in decoder.feed(bytes([byte]))] == frames


@parametrize
def test_garbage_between_frames_is_discarded_and_counted(proto):
    rng = np.random.default_rng(3)
    frames = clean_frames(proto, rng, 5)
    pieces = [garbage(proto, rng, int(rng.integers(1, 40))) for _ in frames]
    stream = b''.join(g + proto.encode(f) for g, f in zip(pieces, frames)) + garbage(proto, rng, 7)
    decoder = proto.decoder()
    assert decoder.feed(stream) == frames
    assert decoder.stats.bytes_discarded == sum(map(len, pieces)) + 7
    assert decoder.stats.bad_checksum == decoder.stats.truncated == 0


@parametrize
def test_bad_checksum_drops_one_frame(proto):
    rng = np.random.default_rng(4)
    frames = clean_frames(proto, rng, 3)
    middle = bytearray(proto.encode(frames[1]))
    middle[-3] ^= 0x01  # a body byte: the header still parses, the CRC does not match
    assert bytes(middle)[1:].find(proto.sync) < 0
    decoder = proto.decoder()
    out = decoder.feed(proto.encode(frames[0]) + bytes(middle) + proto.encode(frames[2]))
    assert out == [frames[0], frames[2]]
    assert (decoder.stats.bad_checksum, decoder.stats.bytes_discarded, decoder.stats.truncated) == (1, len(middle), 0)


@parametrize
def test_frame_cut_short_by_a_new_frame(proto):
    rng = np.random.default_rng(5)
    first, *following = clean_frames(proto, rng, 4)
    encoded = proto.encode(first)
    tail = b''.join(proto.encode(f) for f in following)
    for cut in range(2, len(encoded)):
        decoder = proto.decoder()
        assert decoder.feed(encoded[:cut] + tail) == following, cut
        s = decoder.stats
        # Cut before the motor header is whole, the next frame's bytes fail the header check;
        # cut at the last byte, the new sync straddles the candidate's end: a checksum failure.
        assert s.truncated + s.bad_header + s.bad_checksum == 1 and s.bytes_discarded == cut, cut
        if 4 <= cut <= len(encoded) - 2:
            assert s.truncated == 1, cut
        assert_accounted(decoder, len(tail))


@parametrize
def test_flush_counts_a_partial_frame_once(proto):
    frame = clean_frames(proto, np.random.default_rng(6), 1)[0]
    encoded = proto.encode(frame)
    decoder = proto.decoder()
    assert decoder.feed(encoded + encoded[:5]) == [frame]
    decoder.flush()
    decoder.close()
    s = decoder.stats
    assert (s.truncated, s.bytes_discarded, decoder.pending_bytes) == (1, 5, 0)
    assert decoder.feed(encoded) == [frame]  # usable again after a flush


@parametrize
def test_random_bytes_never_raise_and_every_byte_is_accounted(proto):
    rng = np.random.default_rng(7)
    noise = rng.integers(0, 256, size=20_000, dtype=np.uint8).tobytes()
    frames = [proto.random_frame(rng) for _ in range(20)]
    tail = b''.join(proto.encode(f) for f in frames)
    stream = noise + tail
    decoder = proto.decoder()
    out, pos = [], 0
    while pos < len(stream):
        step = int(rng.integers(1, 64))
        out += decoder.feed(stream[pos:pos + step])
        pos += step
    # Noise may hide a frame-shaped candidate, but resynchronisation never skips a real sync word.
    assert out[-20:] == frames
    assert_accounted(decoder, sum(len(proto.encode(f)) for f in out))


BAD_PAYLOADS = [
    (PROTOCOLS[0], b'\x00\x00\x00\x01' + (524288).to_bytes(3, 'big') + b'\x00'),  # position beyond 19 bits
    (PROTOCOLS[0], b'\x00\x00\x00\x01' + (5).to_bytes(3, 'big') + b'\x10'),       # reserved status bit
    (PROTOCOLS[3], bytes([mot.MotorReplyKind.NAK, 1, 0, 1, 200])),                    # unknown error code
]


@pytest.mark.parametrize('proto, body', BAD_PAYLOADS, ids=['position', 'status', 'nak_code'])
def test_valid_crc_with_impossible_content_is_bad_payload(proto, body):
    decoder = proto.decoder()
    good = proto.random_frame(np.random.default_rng(8))
    assert decoder.feed(seal(proto.sync, body) + proto.encode(good)) == [good]
    assert decoder.stats.bad_payload == 1
    assert decoder.stats.bytes_discarded == len(seal(proto.sync, body))


@pytest.mark.parametrize('header', [bytes([0x7F, 0]), bytes([mot.MotorCommandKind.SET_SPEED, 0]),
                                    bytes([mot.MotorCommandKind.QUERY, 4])],
                         ids=['unknown_kind', 'short_length', 'long_length'])
def test_motor_header_check_drops_one_byte_and_resyncs(header):
    proto = PROTOCOLS[2]
    good = mot.MotorCommand(kind=mot.MotorCommandKind.ENABLE, sequence=9)
    bad = mot.COMMAND_SYNC + header + b'\x00\x01'
    decoder = proto.decoder()
    assert decoder.feed(bad + mot.encode_command(good)) == [good]
    assert (decoder.stats.bad_header, decoder.stats.bytes_discarded) == (1, len(bad))
