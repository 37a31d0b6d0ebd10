"""ADIS16400 bridge frame: register layout, two's complement, scale factors, saturation."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from calib_rig.devices import imu_protocol as imu
from calib_rig.devices.framing import seal
from calib_rig.devices.imu_driver import sample_from_burst

G = 9.80665

WORKED = imu.ImuBurst(sample_counter=3, supply_counts=2068, gyro_counts=(1, -1, 0), accel_counts=(300, -300, -8192),
                      magn_counts=(0, 0, 8191), temp_counts=-1, aux_adc_counts=0)
# ND set in every word. SUPPLY 2068 = 0x814 → 0x8814; −1 (14 bit) = 0x3FFF → 0xBFFF;
# +300 = 0x12C → 0x812C; −300 = 0x4000 − 300 = 0x3ED4 → 0xBED4; −8192 = 0x2000 → 0xA000;
# +8191 = 0x1FFF → 0x9FFF; TEMP −1 (12 bit) = 0xFFF → 0x8FFF; AUX 0 → 0x8000.
WORKED_BYTES = bytes.fromhex('A55A 00000003 8814 8001 BFFF 8000 812C BED4 A000 8000 8000 9FFF 8FFF 8000'
                             '0000 00D0')


def test_hand_worked_frame():
    assert imu.encode_imu_frame(WORKED) == WORKED_BYTES
    assert len(WORKED_BYTES) == imu.IMU_FRAME_SIZE
    assert imu.ImuFrameDecoder().feed(WORKED_BYTES) == [WORKED]


def test_flags_and_diag_stat_round_trip():
    burst = imu.ImuBurst(sample_counter=9, supply_counts=0, gyro_counts=(0, 0, 0), accel_counts=(0, 0, 0),
                         magn_counts=(0, 0, 0), temp_counts=0, aux_adc_counts=4095, new_data=False,
                         error_alarm=True, diag_stat=imu.DiagStat.OVERRANGE | imu.DiagStat.ZACCL_FAIL)
    frame = imu.encode_imu_frame(burst)
    assert frame[6:8] == b'\x40\x00' and frame[28:30] == b'\x4F\xFF' and frame[30:32] == b'\x80\x10'
    assert imu.ImuFrameDecoder().feed(frame) == [burst]


def test_unused_bits_of_12_bit_registers_are_ignored():
    frame = bytearray(imu.encode_imu_frame(WORKED))
    frame[6] |= 0x30  # bits 13…12 of SUPPLY_OUT
    resealed = seal(imu.IMU_SYNC, bytes(frame[2:-2]))
    assert imu.ImuFrameDecoder().feed(resealed)[0].supply_counts == 2068


def test_one_g_is_300_lsb_and_negative_values_round_to_nearest():
    counts, saturated = imu.accel_counts_from_mps2([G, -G, 0.0])
    assert counts.tolist() == [300, -300, 0] and not saturated.any()
    # 1.4 and 1.6 LSB round to 1 and 2
    counts, _ = imu.accel_counts_from_mps2(np.array([1.4, 1.6, -1.6]) * imu.ACCEL_MPS2_PER_LSB)
    assert counts.tolist() == [1, 2, -2]
    assert imu.ACCEL_MPS2_PER_LSB == pytest.approx(0.00333 * 9.80665)
    assert imu.accel_mps2_from_counts(300) == pytest.approx(300 * 0.00333 * 9.80665)


def test_accel_saturates_at_the_14_bit_limits_row_by_row():
    counts, saturated = imu.accel_counts_from_mps2([[30 * G, -30 * G, 27.0 * G], [0.0, 0.0, 0.0]])
    assert counts.tolist() == [[8191, -8192, 8108], [0, 0, 0]]
    assert saturated.tolist() == [[True, True, False], [False, False, False]]
    assert counts.dtype.kind == 'i' and counts.shape == (2, 3)


def test_gyro_and_temperature_scales():
    counts, saturated = imu.gyro_counts_from_rad_s([math.radians(1.0), -math.radians(0.05), math.radians(500)])
    assert counts.tolist() == [20, -1, 8191] and saturated.tolist() == [False, False, True]
    assert imu.gyro_rad_s_from_counts(20) == pytest.approx(math.radians(1.0))
    counts, saturated = imu.temperature_counts_from_c([25.0, 26.4, 24.86, 400.0])
    assert counts.tolist() == [0, 10, -1, 2047] and saturated.tolist() == [False, False, False, True]
    assert imu.temperature_c_from_counts(-1) == pytest.approx(24.86)
    assert imu.supply_v_from_counts(2068) == pytest.approx(5.000, abs=1e-3)


def test_non_finite_input_is_refused():
    with pytest.raises(ValueError):
        imu.accel_counts_from_mps2([np.nan, 0.0, 0.0])


RANGE_MPS2 = 18.0 * G   # the ADIS16400 spec's range (config/sensors/adis16400.yaml)


def test_driver_flags_saturation_beyond_18_g_although_14_bits_reach_27_g():
    counts, clipped = imu.accel_counts_from_mps2([20 * G, 0.0, G])
    assert not clipped.any()
    burst = imu.ImuBurst(sample_counter=0, supply_counts=2068, gyro_counts=(0, 0, 0),
                         accel_counts=tuple(int(c) for c in counts), magn_counts=(0, 0, 0), temp_counts=0,
                         aux_adc_counts=0)
    sample = sample_from_burst(burst, stamp_s=1.0, sample_counter=0, range_mps2=RANGE_MPS2)
    assert sample.saturated and sample.accel_mps2[0] == pytest.approx(20 * G, abs=imu.ACCEL_MPS2_PER_LSB)
    inside = sample_from_burst(replace(burst, accel_counts=(5404, 0, 300)),
                               stamp_s=1.0, sample_counter=0, range_mps2=RANGE_MPS2)
    assert 5404 * imu.ACCEL_MPS2_PER_LSB < RANGE_MPS2 and not inside.saturated


def test_driver_conversion_is_the_protocol_scales_bit_for_bit():
    """sample_from_burst converts in plain floats; the protocol's numpy conversions are the reference."""
    rng = np.random.default_rng(11)
    for _ in range(2000):
        accel, gyro = (rng.integers(imu.INT14_MIN, imu.INT14_MAX + 1, 3) for _ in range(2))
        burst = imu.ImuBurst(sample_counter=0, supply_counts=int(rng.integers(0, 4096)),
                             gyro_counts=tuple(int(c) for c in gyro), accel_counts=tuple(int(c) for c in accel),
                             magn_counts=(0, 0, 0), temp_counts=int(rng.integers(-2048, 2048)), aux_adc_counts=0)
        sample = sample_from_burst(burst, stamp_s=1.0, sample_counter=0, range_mps2=RANGE_MPS2)
        expected_accel = imu.accel_mps2_from_counts(burst.accel_counts)
        assert sample.accel_mps2 == tuple(expected_accel.tolist())
        assert sample.gyro_rad_s == tuple(imu.gyro_rad_s_from_counts(burst.gyro_counts).tolist())
        assert sample.temperature_c == float(imu.temperature_c_from_counts(burst.temp_counts))
        assert sample.supply_v == float(imu.supply_v_from_counts(burst.supply_counts))
        assert sample.saturated == bool(np.any(np.abs(expected_accel) > RANGE_MPS2))


@pytest.mark.parametrize('field, value', [('accel_counts', (8192, 0, 0)), ('gyro_counts', (0, -8193, 0)),
                                          ('temp_counts', 2048), ('supply_counts', 4096), ('aux_adc_counts', -1)])
def test_encode_refuses_counts_outside_the_register(field, value):
    with pytest.raises(ValueError, match='range'):
        imu.encode_imu_frame(replace(WORKED, **{field: value}))
