"""The sensor's pose in the table frame, for a tf2 static transform ``table`` → ``imu_link``.

Frames (core.kinematics): the table frame rotates with the table, its origin on the spin axis,
axis 1 tangential (positive rotation), axis 2 the inward normal at the sensor, axis 3 up. The
sensor's nominal point is at radius r on the −axis-2 side: (0, −r, 0).

A leg's mounting T (kinematics.mounting_transform) maps table-frame components to sensor-frame
components, a_sensor = T a_table. tf2's transform from parent ``table`` to child ``imu_link`` holds
the child's pose in the parent: p_table = R p_imu + t, so R = Tᵀ and t = (0, −r, 0).

Several sensors: ``table`` is the frame of the block at azimuth 0 (the encoder's zero). A block at
azimuth az has its own table angle θ + az (sim.config, core.shared_rig), so its frame is ``table``
turned by +az about axis 3, Rz(az) = [[cos, −sin, 0], [sin, cos, 0], [0, 0, 1]] (an active rotation):
R = Rz(az) Tᵀ, t = Rz(az) (0, −r, 0) = (r sin az, −r cos az, 0).

Quaternions are written in ROS order (x, y, z, w), unit length, w ≥ 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

# How far from orthonormal a rotation may be (rounding of a product of three rotations).
_ORTHONORMAL_TOLERANCE = 1e-6


@dataclass(frozen=True, kw_only=True)
class FramePose:
    """A child frame's pose in its parent: translation (m) and rotation quaternion (x, y, z, w)."""

    translation_m: tuple[float, float, float]
    rotation_xyzw: tuple[float, float, float, float]


def quaternion_from_rotation(rotation: npt.ArrayLike) -> tuple[float, float, float, float]:
    """The unit quaternion (x, y, z, w), w ≥ 0, of a proper rotation matrix R (v' = R v).

    Shepperd's method: the largest of the four squared components is taken from the
    diagonal, the others from the off-diagonal sums, so no branch divides by a small number.
    ValueError when R is not 3×3, not orthonormal or a reflection (det −1).
    """
    r = np.asarray(rotation, dtype=float)
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise ValueError(f'a rotation is a finite 3×3 matrix, got shape {r.shape}')
    if not np.allclose(r @ r.T, np.eye(3), atol=_ORTHONORMAL_TOLERANCE):
        raise ValueError('the matrix is not orthonormal: not a rotation')
    if np.linalg.det(r) < 0:
        raise ValueError('the matrix has determinant −1: a reflection, not a rotation')
    trace = float(np.trace(r))
    candidates = (trace, r[0, 0], r[1, 1], r[2, 2])
    k = int(np.argmax(candidates))
    if k == 0:
        s = 2.0 * math.sqrt(max(1.0 + trace, 0.0))          # s = 4 w
        w, x, y, z = 0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s
    elif k == 1:
        s = 2.0 * math.sqrt(max(1.0 + r[0, 0] - r[1, 1] - r[2, 2], 0.0))   # s = 4 x
        w, x, y, z = (r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s
    elif k == 2:
        s = 2.0 * math.sqrt(max(1.0 + r[1, 1] - r[0, 0] - r[2, 2], 0.0))   # s = 4 y
        w, x, y, z = (r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(max(1.0 + r[2, 2] - r[0, 0] - r[1, 1], 0.0))   # s = 4 z
        w, x, y, z = (r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s
    q = np.array([x, y, z, w], dtype=float)
    q /= np.linalg.norm(q)
    if q[3] < 0:
        q = -q
    return float(q[0]), float(q[1]), float(q[2]), float(q[3])


def rotation_from_quaternion(quaternion_xyzw: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """The rotation matrix R (v' = R v) of a quaternion (x, y, z, w); it is normalised first."""
    q = np.asarray(quaternion_xyzw, dtype=float)
    norm = float(np.linalg.norm(q))
    if q.shape != (4,) or not math.isfinite(norm) or norm == 0.0:
        raise ValueError('a quaternion is 4 finite numbers, not all zero')
    x, y, z, w = q / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def sensor_pose_in_table(transform: npt.ArrayLike, *, radius_m: float, azimuth_rad: float = 0.0) -> FramePose:
    """imu_link's nominal pose in the table frame for a leg's mounting T (table → sensor components).

    Rotation Tᵀ (the sensor's axes written in table components are T's rows), translation (0, −r, 0);
    a block at ``azimuth_rad``: both turned by Rz(az) (module doc).
    """
    if not (math.isfinite(radius_m) and radius_m >= 0):
        raise ValueError(f'radius must be finite and >= 0 m, got {radius_m!r}')
    if not math.isfinite(azimuth_rad):
        raise ValueError(f'azimuth must be finite, got {azimuth_rad!r}')
    t = np.asarray(transform, dtype=float)
    cos, sin = math.cos(azimuth_rad), math.sin(azimuth_rad)
    turn = np.array([[cos, -sin, 0.0], [sin, cos, 0.0], [0.0, 0.0, 1.0]])
    return FramePose(translation_m=(float(radius_m) * sin, -float(radius_m) * cos, 0.0),
                     rotation_xyzw=quaternion_from_rotation(turn @ t.T))


__all__ = ['FramePose', 'quaternion_from_rotation', 'rotation_from_quaternion', 'sensor_pose_in_table']
