"""The few fields the cell reads from its input messages, at their CDR offsets (no deserializer).

For a live node that takes raw messages by the hundred (nodes.common.PolledInputs) and for the
replay of a bag: one reader of the layout, used by both. Whoever uses them checks the first
message of each stream against a full deserializer (rclpy's or rosbags') and stops when they
disagree: the offsets are never guessed.
"""

from __future__ import annotations

import struct

import numpy as np
import numpy.typing as npt

HEAD = struct.Struct('<iII')   # header.stamp.sec, .nanosec, frame_id length: right after the 4-byte CDR header
_RATE_ACCEL = struct.Struct('<3d72x3d')   # angular_velocity, its covariance skipped, linear_acceleration
_U32 = struct.Struct('<I')
CDR_LE = b'\x00\x01'          # encapsulation: plain CDR, little endian

Vector = tuple[float, float, float]


def imu_fields(data: bytes) -> tuple[int, Vector, Vector]:
    """sensor_msgs/Imu: (stamp ns, linear_acceleration, angular_velocity) at their CDR offsets.

    After the header the message is 37 float64 (orientation 4, its covariance 9,
    angular_velocity 3, covariance 9, linear_acceleration 3, covariance 9),
    the first aligned to 8 bytes from the start of the CDR body.
    """
    sec, nsec, n = HEAD.unpack_from(data, 4)
    w = _RATE_ACCEL.unpack_from(data, 4 + ((12 + n + 7) & ~7) + 104)
    return sec * 1_000_000_000 + nsec, w[3:], w[:3]


def stamp_ns(data: bytes) -> int:
    """header.stamp (ns) of any message that starts with a std_msgs/Header."""
    sec, nsec, _ = HEAD.unpack_from(data, 4)
    return int(sec) * 1_000_000_000 + int(nsec)


def frame_id(data: bytes) -> str:
    """header.frame_id of any message that starts with a std_msgs/Header."""
    _, _, n = HEAD.unpack_from(data, 4)
    return data[16:16 + n - 1].decode('utf-8', errors='replace')   # n counts the terminating NUL


def motor_fields(data: bytes) -> tuple[int, int, int]:
    """calib_rig_msgs/MotorState: (stamp ns, state, leg_index): uint8 after the header, uint32 aligned to 4."""
    sec, nsec, n = HEAD.unpack_from(data, 4)
    at = 12 + n
    state = data[4 + at]
    (leg_index,) = _U32.unpack_from(data, 4 + ((at + 1 + 3) & ~3))
    return sec * 1_000_000_000 + nsec, state, leg_index


def _after_header(data: bytes, align: int) -> int:
    """Offset of the first field after the std_msgs/Header, aligned to ``align`` from the CDR body."""
    n = int(HEAD.unpack_from(data, 4)[2])
    return 4 + ((12 + n + align - 1) & ~(align - 1))


_F64 = struct.Struct('<d')
_VECTOR = struct.Struct('<3d')
_STAMP = struct.Struct('<iI')


def table_omega_rad_s(data: bytes) -> float:
    """calib_rig_msgs/TableState: omega_rad_s, after the counter (uint64) and the angle (float64)."""
    return float(_F64.unpack_from(data, _after_header(data, 8) + 16)[0])


def table_fields(data: bytes) -> tuple[int, float]:
    """calib_rig_msgs/TableState: (stamp ns, angle_rad): after the header a uint64 counter, then the angle."""
    sec, nsec, _ = HEAD.unpack_from(data, 4)
    (angle_rad,) = _F64.unpack_from(data, _after_header(data, 8) + 8)
    return sec * 1_000_000_000 + nsec, angle_rad


class ImuPacker:
    """sensor_msgs/Imu bytes from a template serialized once: stamp, angular_velocity, linear_acceleration set.

    The template (any Imu, serialized by rclpy with the frame_id to use) fixes everything
    else, covariances included; its length never changes, so the offsets hold for every message.
    """

    def __init__(self, template: bytes) -> None:
        if template[:2] != CDR_LE:
            raise ValueError('the Imu template is not little-endian plain CDR')
        self._template = bytes(template)
        body = _after_header(template, 8)       # orientation (4 d), its covariance (9 d)
        self._rate_at = body + 13 * 8
        self._accel_at = self._rate_at + 12 * 8  # after angular_velocity (3 d) and its covariance (9 d)

    def pack(self, stamp_ns: int, angular_velocity: Vector, linear_acceleration: Vector) -> bytes:
        out = bytearray(self._template)
        _STAMP.pack_into(out, 4, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
        _VECTOR.pack_into(out, self._rate_at, *angular_velocity)
        _VECTOR.pack_into(out, self._accel_at, *linear_acceleration)
        return bytes(out)


_TABLE_BODY = struct.Struct('<Q4d')   # sample_counter, angle_rad, omega_rad_s, alpha_rad_s2, omega_resolution_rad_s


class TableStatePacker:
    """calib_rig_msgs/TableState bytes from a template serialized once (it fixes the frame_id)."""

    def __init__(self, template: bytes) -> None:
        if template[:2] != CDR_LE:
            raise ValueError('the TableState template is not little-endian plain CDR')
        self._template = bytes(template)
        self._body_at = _after_header(template, 8)

    def pack(self, stamp_ns: int, *, sample_counter: int, angle_rad: float, omega_rad_s: float,
             alpha_rad_s2: float, omega_resolution_rad_s: float) -> bytes:
        out = bytearray(self._template)
        _STAMP.pack_into(out, 4, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
        _TABLE_BODY.pack_into(out, self._body_at, sample_counter, angle_rad, omega_rad_s, alpha_rad_s2,
                              omega_resolution_rad_s)
        return bytes(out)


# ErrorState after its header: state, sigma, covariance, innovation, innovation_covariance (12 + 12 + 144
# + 3 + 9 float64, contiguous), samples_used and samples_rejected (uint64), information_rank (uint8).
ERROR_STATE_FLOATS = 180
_ERROR_STATE_COUNTS = struct.Struct('<QQB')


class ErrorStatePacker:
    """calib_rig_msgs/ErrorState bytes from a template serialized once (it fixes the frame_id).

    rclpy converts a message object field by field (its 180 float64 from arrays) before it
    serializes; packing the CDR here costs a few µs. leg_index (uint32, aligned to 4 from the
    CDR body) and leg_name (string: uint32 length with the NUL, the bytes, the NUL) close it.
    """

    def __init__(self, template: bytes) -> None:
        if template[:2] != CDR_LE:
            raise ValueError('the ErrorState template is not little-endian plain CDR')
        body_at = _after_header(template, 8)
        self._prefix = bytes(template[:body_at])
        end = body_at + ERROR_STATE_FLOATS * 8 + _ERROR_STATE_COUNTS.size - 4   # from the CDR body (after 4 bytes)
        self._padding = bytes(((end + 3) & ~3) - end)

    def pack(self, stamp_ns: int, floats: npt.ArrayLike, *, samples_used: int, samples_rejected: int,
             information_rank: int, leg_index: int, leg_name: str) -> bytes:
        """``floats``: state, sigma, covariance (row-major), innovation, innovation_covariance, 180 in all."""
        values = np.asarray(floats, dtype='<f8')
        if values.shape != (ERROR_STATE_FLOATS,):
            raise ValueError(f'ErrorState takes {ERROR_STATE_FLOATS} float64, got an array of shape {values.shape}')
        out = bytearray(self._prefix)
        _STAMP.pack_into(out, 4, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
        name = leg_name.encode('utf-8') + b'\x00'
        out += values.tobytes()
        out += _ERROR_STATE_COUNTS.pack(samples_used, samples_rejected, information_rank)
        out += self._padding
        out += _U32.pack(leg_index) + _U32.pack(len(name)) + name
        return bytes(out)
