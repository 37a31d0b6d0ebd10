"""ADIS16400 behind a microcontroller bridge: one frame per burst read.

Frame, 34 bytes, big-endian as the sensor shifts registers out of SPI (docs/protocols/imu.md):

    0  2  sync 0xA5 0x5A
    2  4  uint32 sample counter k (wraps); burst taken at device time k / f_s
    6 24  the 12 burst registers, datasheet order, each uint16 exactly as read:
          SUPPLY_OUT XGYRO_OUT YGYRO_OUT ZGYRO_OUT XACCL_OUT YACCL_OUT ZACCL_OUT
          XMAGN_OUT YMAGN_OUT ZMAGN_OUT TEMP_OUT AUX_ADC
   30  2  DIAG_STAT as read from the sensor after the burst
   32  2  CRC-16/CCITT-FALSE over bytes 2…31

Register word: bit 15 ND (new data), bit 14 EA (error/alarm, see DIAG_STAT), then
gyro/accel/magn: bits 13…0 two's complement; TEMP_OUT: bits 11…0 two's complement;
SUPPLY_OUT, AUX_ADC: bits 11…0 unsigned. Unused bits 13…12 of 12-bit registers are ignored.
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from calib_rig.core.parameters import STANDARD_GRAVITY_MPS2
from calib_rig.devices.framing import DecoderStats, ScannerDecoder, fixed_length, seal

IMU_SYNC = b'\xA5\x5A'
IMU_FRAME_SIZE = 34
IMU_INTERNAL_SAMPLE_RATE_HZ = 819.2  # f_s = 819.2 Hz / (SMPL_PRD + 1)
IMU_DEFAULT_BAUDRATE = 921_600       # 34 B × 10 bit × 819.2 Hz = 279 kbit/s

ACCEL_G_PER_LSB = 3.33e-3
ACCEL_MPS2_PER_LSB = ACCEL_G_PER_LSB * STANDARD_GRAVITY_MPS2
GYRO_DEG_S_PER_LSB = 0.05
GYRO_RAD_S_PER_LSB = math.radians(GYRO_DEG_S_PER_LSB)
MAGN_GAUSS_PER_LSB = 0.5e-3
SUPPLY_V_PER_LSB = 2.418e-3
TEMPERATURE_C_PER_LSB = 0.14
TEMPERATURE_C_AT_ZERO_COUNTS = 25.0

INT14_MIN, INT14_MAX = -(1 << 13), (1 << 13) - 1
INT12_MIN, INT12_MAX = -(1 << 11), (1 << 11) - 1
UINT12_MAX = (1 << 12) - 1

ND_BIT = 0x8000
EA_BIT = 0x4000

_BODY = struct.Struct('>I12HH')

__all__ = [
    'ACCEL_G_PER_LSB', 'ACCEL_MPS2_PER_LSB', 'DecoderStats', 'DiagStat',
    'GYRO_DEG_S_PER_LSB', 'GYRO_RAD_S_PER_LSB', 'IMU_DEFAULT_BAUDRATE', 'IMU_FRAME_SIZE',
    'IMU_INTERNAL_SAMPLE_RATE_HZ', 'IMU_SYNC', 'ImuBurst', 'ImuFrameDecoder', 'MAGN_GAUSS_PER_LSB',
    'SUPPLY_V_PER_LSB', 'TEMPERATURE_C_AT_ZERO_COUNTS', 'TEMPERATURE_C_PER_LSB',
    'accel_counts_from_mps2', 'accel_mps2_from_counts', 'encode_imu_frame', 'gyro_counts_from_rad_s',
    'magn_counts_from_gauss', 'magn_gauss_from_counts', 'supply_counts_from_v',
    'gyro_rad_s_from_counts', 'supply_v_from_counts', 'temperature_c_from_counts',
    'temperature_counts_from_c',
]


class DiagStat(enum.IntFlag):
    """ADIS16400 DIAG_STAT bits (datasheet Table 'DIAG_STAT bit descriptions')."""

    OK = 0
    POWER_LOW = 1 << 0
    POWER_HIGH = 1 << 1
    FLASH_UPDATE_FAIL = 1 << 2
    SPI_FAIL = 1 << 3
    OVERRANGE = 1 << 4
    SELF_TEST_FAIL = 1 << 5
    FLASH_CHECKSUM = 1 << 6
    ALARM1 = 1 << 8
    ALARM2 = 1 << 9
    ZGYRO_FAIL = 1 << 10
    YGYRO_FAIL = 1 << 11
    XGYRO_FAIL = 1 << 12
    XACCL_FAIL = 1 << 13
    YACCL_FAIL = 1 << 14
    ZACCL_FAIL = 1 << 15


@dataclass(frozen=True, kw_only=True)
class ImuBurst:
    """One burst in sensor counts (already sign-extended). ND/EA are the same in every register."""

    sample_counter: int
    supply_counts: int
    gyro_counts: tuple[int, int, int]
    accel_counts: tuple[int, int, int]
    magn_counts: tuple[int, int, int]
    temp_counts: int
    aux_adc_counts: int
    new_data: bool = True
    error_alarm: bool = False
    diag_stat: int = 0


def _signed_word(value: int, bits: int, flags: int, name: str) -> int:
    lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    if not lo <= value <= hi:
        raise ValueError(f'{name} = {value} outside the {bits}-bit range {lo}…{hi}')
    return flags | (value & ((1 << bits) - 1))


def _unsigned_word(value: int, bits: int, flags: int, name: str) -> int:
    if not 0 <= value < 1 << bits:
        raise ValueError(f'{name} = {value} outside the {bits}-bit range 0…{(1 << bits) - 1}')
    return flags | value


def _sign_extend(word: int, bits: int) -> int:
    value = word & ((1 << bits) - 1)
    return value - (1 << bits) if value & (1 << (bits - 1)) else value


def encode_imu_frame(burst: ImuBurst) -> bytes:
    if not 0 <= burst.sample_counter < 1 << 32:
        raise ValueError(f'sample counter {burst.sample_counter} is not a uint32')
    if not 0 <= burst.diag_stat <= 0xFFFF:
        raise ValueError(f'DIAG_STAT {burst.diag_stat} is not a uint16')
    flags = (ND_BIT if burst.new_data else 0) | (EA_BIT if burst.error_alarm else 0)
    words = [_unsigned_word(burst.supply_counts, 12, flags, 'SUPPLY_OUT')]
    for group, names in ((burst.gyro_counts, 'GYRO'), (burst.accel_counts, 'ACCL'), (burst.magn_counts, 'MAGN')):
        if len(group) != 3:
            raise ValueError(f'{names} needs 3 axes, got {len(group)}')
        words += [_signed_word(int(v), 14, flags, f'{axis}{names}_OUT') for axis, v in zip('XYZ', group)]
    words.append(_signed_word(burst.temp_counts, 12, flags, 'TEMP_OUT'))
    words.append(_unsigned_word(burst.aux_adc_counts, 12, flags, 'AUX_ADC'))
    return seal(IMU_SYNC, _BODY.pack(burst.sample_counter, *words, burst.diag_stat))


def _axes14(words: list[int]) -> tuple[int, int, int]:
    """The three sign-extended 14-bit values of one sensor's X, Y, Z registers."""
    x, y, z = (_sign_extend(w, 14) for w in words)
    return x, y, z


def _parse(frame: bytes) -> ImuBurst:
    counter, *words, diag = _BODY.unpack_from(frame, 2)
    return ImuBurst(
        sample_counter=counter,
        supply_counts=words[0] & UINT12_MAX,
        gyro_counts=_axes14(words[1:4]),
        accel_counts=_axes14(words[4:7]),
        magn_counts=_axes14(words[7:10]),
        temp_counts=_sign_extend(words[10], 12),
        aux_adc_counts=words[11] & UINT12_MAX,
        # The sensor sets ND/EA alike in every word; a burst is new only if all words say so.
        new_data=all(w & ND_BIT for w in words),
        error_alarm=any(w & EA_BIT for w in words),
        diag_stat=diag,
    )


class ImuFrameDecoder(ScannerDecoder[ImuBurst]):
    """Host side: ``feed`` bytes as they arrive, get whole bursts; bad bytes are counted, not raised."""

    def __init__(self) -> None:
        super().__init__(sync=IMU_SYNC, frame_length=fixed_length(IMU_FRAME_SIZE), parse=_parse)


# --- scale conversions -------------------------------------------------------------------------

def _quantise(value: npt.ArrayLike, per_lsb: float, lo: int, hi: int,
              what: str) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.bool_]]:
    """counts = round(value / LSB), clipped to [lo, hi]; saturated marks the clipped elements."""
    scaled = np.asarray(value, dtype=float) / per_lsb
    if not np.all(np.isfinite(scaled)):
        raise ValueError(f'{what}: non-finite value')
    raw = np.rint(scaled)
    saturated = (raw < lo) | (raw > hi)
    return np.clip(raw, lo, hi).astype(np.int64), saturated


def accel_counts_from_mps2(accel_mps2: npt.ArrayLike) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.bool_]]:
    """(counts, saturated) for (3,) or (N, 3) m/s²; 1 g → round(1 / 3.33e-3) = 300 LSB."""
    return _quantise(accel_mps2, ACCEL_MPS2_PER_LSB, INT14_MIN, INT14_MAX, 'acceleration')


def accel_mps2_from_counts(counts: npt.ArrayLike) -> npt.NDArray[np.float64]:
    return np.asarray(counts, dtype=float) * ACCEL_MPS2_PER_LSB


def gyro_counts_from_rad_s(omega_rad_s: npt.ArrayLike) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.bool_]]:
    return _quantise(omega_rad_s, GYRO_RAD_S_PER_LSB, INT14_MIN, INT14_MAX, 'angular rate')


def gyro_rad_s_from_counts(counts: npt.ArrayLike) -> npt.NDArray[np.float64]:
    return np.asarray(counts, dtype=float) * GYRO_RAD_S_PER_LSB


def temperature_counts_from_c(temperature_c: npt.ArrayLike) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.bool_]]:
    """(counts, saturated); TEMP_OUT = (T − 25 °C) / 0.14 °C, 12-bit two's complement."""
    offset_c = np.asarray(temperature_c, dtype=float) - TEMPERATURE_C_AT_ZERO_COUNTS
    return _quantise(offset_c, TEMPERATURE_C_PER_LSB, INT12_MIN, INT12_MAX, 'temperature')


def temperature_c_from_counts(counts: npt.ArrayLike) -> npt.NDArray[np.float64]:
    return TEMPERATURE_C_AT_ZERO_COUNTS + np.asarray(counts, dtype=float) * TEMPERATURE_C_PER_LSB


def supply_counts_from_v(supply_v: npt.ArrayLike) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.bool_]]:
    return _quantise(supply_v, SUPPLY_V_PER_LSB, 0, UINT12_MAX, 'supply voltage')


def supply_v_from_counts(counts: npt.ArrayLike) -> npt.NDArray[np.float64]:
    return np.asarray(counts, dtype=float) * SUPPLY_V_PER_LSB


def magn_counts_from_gauss(field_gauss: npt.ArrayLike) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.bool_]]:
    return _quantise(field_gauss, MAGN_GAUSS_PER_LSB, INT14_MIN, INT14_MAX, 'magnetic field')


def magn_gauss_from_counts(counts: npt.ArrayLike) -> npt.NDArray[np.float64]:
    return np.asarray(counts, dtype=float) * MAGN_GAUSS_PER_LSB
