"""CRC-16/CCITT-FALSE and the counter-to-host-time stamping."""

from __future__ import annotations

import numpy as np
import pytest

from calib_rig.devices.framing import COUNTER_MODULUS, MAX_SLEW, SampleClock, crc16_ccitt_false, seal


def crc_bitwise(data: bytes) -> int:
    """The CRC as its definition reads: shift each message bit through poly 0x1021, init 0xFFFF."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def test_crc_check_value_of_the_catalogue():
    assert crc16_ccitt_false(b'123456789') == 0x29B1
    assert crc16_ccitt_false(b'') == 0xFFFF


def test_table_crc_equals_bitwise_definition():
    rng = np.random.default_rng(10)
    for n in (1, 2, 7, 34, 300):
        data = rng.integers(0, 256, size=n, dtype=np.uint8).tobytes()
        assert crc16_ccitt_false(data) == crc_bitwise(data)


def test_seal_appends_crc_of_body_big_endian():
    assert seal(b'\xEB\x90', b'123456789') == b'\xEB\x90123456789\x29\xB1'


def test_unwrap_counts_lost_duplicate_and_wrap():
    clock = SampleClock(sample_period_s=0.002)
    raw = [COUNTER_MODULUS - 2, COUNTER_MODULUS - 1, 0, 3, 3, 4]
    got = [clock.unwrap(k) for k in raw]
    assert got == [COUNTER_MODULUS - 2, COUNTER_MODULUS - 1, COUNTER_MODULUS, COUNTER_MODULUS + 3, None,
                   COUNTER_MODULUS + 4]
    assert (clock.samples, clock.lost_frames, clock.duplicate_frames, clock.counter_resets) == (5, 2, 1, 0)


def test_counter_jumping_back_is_a_restart_with_a_new_time_base():
    clock = SampleClock(sample_period_s=0.01)
    assert [k for k, _, _ in clock.stamp_frames(['a', 'b'], [1000, 1001], 20.0)] == [1000, 1001]
    stamped = clock.stamp_frames(['c', 'd'], [0, 1], 30.0)
    assert clock.counter_resets == 1 and clock.lost_frames == 0
    assert stamped[1][1] == pytest.approx(30.0)  # re-anchored on the new base, not 1001 periods off
    assert stamped[0][1] == pytest.approx(29.99)


def test_lower_envelope_keeps_the_least_latency_offset():
    period = 0.002
    clock = SampleClock(sample_period_s=period)
    # true offset 1.000 s; the first read waits 12 ms, then reads wait 0.5 ms, one waits 60 ms
    batches = [(range(0, 5), 1.000 + 4 * period + 0.012)]
    batches += [(range(k, k + 5), 1.000 + (k + 4) * period + 0.0005) for k in range(5, 200, 5)]
    batches += [(range(200, 205), 1.000 + 204 * period + 0.060)]
    stamps = []
    for counters, received in batches:
        stamps += clock.stamp_frames(list(counters), list(counters), received)
    last = stamps[-5:]
    for counter, stamp, _ in last:
        assert stamp == pytest.approx(1.0005 + counter * period, abs=1e-5)  # not jittered by the 60 ms
    # One period apart, to within the slew that spreads the envelope's drift allowance over the read.
    assert np.diff([s for _, s, _ in last]) == pytest.approx(np.full(4, period), abs=200e-6 * period)
    # The 11.5 ms the first read overestimated is slewed out (MAX_SLEW of a period per read), never
    # stepped: stamps only increase, by at least (1 - MAX_SLEW) of a period.
    steps = np.diff([s for _, s, _ in stamps])
    assert np.all(steps >= (1 - MAX_SLEW) * period - 1e-12)


def test_envelope_follows_a_slow_device_clock():
    # device crystal 50 ppm slow: true offset grows 50 µs per s; a pure minimum would stick
    period, slow = 0.01, 50e-6
    clock = SampleClock(sample_period_s=period)
    for k in range(0, 100_000, 100):  # 1000 s of device time, a read each second, 1 ms latency
        clock.stamp_frames([k], [k], k * period * (1 + slow) + 0.001)
    truth = 99_900 * period * (1 + slow)
    assert clock.stamp_s(99_900) == pytest.approx(truth, abs=2e-3)
    assert truth - 99_900 * period == pytest.approx(0.04995)  # the error a pure minimum would make
