"""Turntable kinematics of chapters 2 and 3: input acceleration, mounting, encoder velocity.

Frames
------
Table frame at the sensor (rotates with the table), after eq. 2.31:
axis 1 along the tangential direction of positive rotation, axis 2 along the
inward normal (towards the spin axis), axis 3 up along the spin axis.

Input
-----
An accelerometer measures specific force, f = a − g_vec. With g_vec pointing
down, a sensor at rest reads +g on an axis pointing up. In the table frame

    f = (α r,  ω² r,  g)                         (eq. 2.2 plus gravity)

The thesis (eq. 2.35–2.37) carries gravity as −g in the third component,
which is the reading of a sensor hung upside down; we use the physical sign.

Mounting
--------
Sensor-frame input a = T f with T = R3(φ) R1(ψ) R2(θ) (eq. 3.4–3.7). The
matrix the thesis prints under eq. 2.34 equals this product; the order
"R1 R2 R3" written in eq. 2.34 does not, so eq. 3.7 is the one used.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from calib_rig.core.errors import SpeedLimitError
from calib_rig.core.parameters import STANDARD_GRAVITY_MPS2

ENCODER_COUNTS_PER_REV = 524_288  # 19-bit absolute encoder (Table 4.1)


def rotation_3(phi_rad: float) -> npt.NDArray[np.float64]:
    """R3(φ), eq. 3.4: frame rotation about axis 3."""
    c, s = math.cos(phi_rad), math.sin(phi_rad)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_2(theta_rad: float) -> npt.NDArray[np.float64]:
    """R2(θ), eq. 3.5: frame rotation about axis 2."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def rotation_1(psi_rad: float) -> npt.NDArray[np.float64]:
    """R1(ψ), eq. 3.6: frame rotation about axis 1."""
    c, s = math.cos(psi_rad), math.sin(psi_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])


def mounting_transform(*, phi_rad: float, psi_rad: float, theta_rad: float) -> npt.NDArray[np.float64]:
    """T = R3(φ) R1(ψ) R2(θ), eq. 3.7: table frame → sensor frame."""
    return rotation_3(phi_rad) @ rotation_1(psi_rad) @ rotation_2(theta_rad)


def specific_force_table_frame_mps2(
    omega_rad_s: npt.ArrayLike,
    alpha_rad_s2: npt.ArrayLike,
    *,
    radius_m: float,
    table_angle_rad: npt.ArrayLike = 0.0,
    tilt_rad: float = 0.0,
    tilt_azimuth_rad: float = 0.0,
    gravity_mps2: float = STANDARD_GRAVITY_MPS2,
) -> npt.NDArray[np.float64]:
    """f = (α r, ω² r, g) in the table frame, shape (N, 3) (or (3,) for scalars).

    A table whose spin axis is tilted by λ from vertical sees gravity turn
    with the table angle θ measured from the tilt's azimuth:
    g (sin λ cos θ, −sin λ sin θ, cos λ). With λ = 0 this is (0, 0, g).
    """
    omega = np.asarray(omega_rad_s, dtype=float)
    alpha = np.asarray(alpha_rad_s2, dtype=float)
    angle = np.asarray(table_angle_rad, dtype=float) - tilt_azimuth_rad
    omega, alpha, angle = np.broadcast_arrays(omega, alpha, angle)
    sin_tilt, cos_tilt = math.sin(tilt_rad), math.cos(tilt_rad)
    return np.stack([
        alpha * radius_m + gravity_mps2 * sin_tilt * np.cos(angle),
        omega ** 2 * radius_m - gravity_mps2 * sin_tilt * np.sin(angle),
        np.full_like(omega, gravity_mps2 * cos_tilt),
    ], axis=-1)


def sensor_frame_input_mps2(transform: npt.ArrayLike,
                            specific_force_table_mps2: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """a = T f for one (3,) or many (N, 3) table-frame inputs."""
    return np.asarray(specific_force_table_mps2, dtype=np.float64) @ np.asarray(transform, dtype=np.float64).T


def wrapped_count_difference(later_counts: npt.ArrayLike, earlier_counts: npt.ArrayLike, *,
                             counts_per_rev: int = ENCODER_COUNTS_PER_REV) -> npt.NDArray[np.int64]:
    """m_e of eq. 3.1 for an absolute encoder: the shortest signed step, modulo one revolution."""
    half = counts_per_rev // 2
    diff = (np.asarray(later_counts, dtype=np.int64) - np.asarray(earlier_counts, dtype=np.int64) + half)
    return np.mod(diff, counts_per_rev) - half


def wrapped_count_step(later_counts: int, earlier_counts: int, *, counts_per_rev: int = ENCODER_COUNTS_PER_REV) -> int:
    """wrapped_count_difference for two plain ints (the encoder's per-sample path: numpy costs ~5 us a call
    on scalars); Python's % is numpy's floor modulo, so the same step."""
    half = counts_per_rev // 2
    return (later_counts - earlier_counts + half) % counts_per_rev - half


def m_method_omega_rad_s(delta_counts: npt.ArrayLike, *, sample_period_s: float,
                         counts_per_rev: int = ENCODER_COUNTS_PER_REV) -> npt.NDArray[np.float64]:
    """ω̄ = 2π m_e / (P T_s), eq. 3.1 (T_m = T_s, eq. 3.3)."""
    return 2.0 * math.pi * np.asarray(delta_counts, dtype=float) / (counts_per_rev * sample_period_s)


def m_method_omega_step_rad_s(delta_counts: int, *, sample_period_s: float,
                              counts_per_rev: int = ENCODER_COUNTS_PER_REV) -> float:
    """m_method_omega_rad_s for one plain int, in plain floats: the same operations, the same bits."""
    return 2.0 * math.pi * float(delta_counts) / (counts_per_rev * sample_period_s)


def velocity_resolution_rad_s(*, sample_period_s: float, counts_per_rev: int = ENCODER_COUNTS_PER_REV) -> float:
    """Q_v = 2π / (P T_s), eq. 3.2: one count per sampling period."""
    return 2.0 * math.pi / (counts_per_rev * sample_period_s)


def alpha_from_omega_rad_s2(omega_rad_s: npt.ArrayLike, *, sample_period_s: float) -> npt.NDArray[np.float64]:
    """α_k = (ω_k − ω_{k−1}) / T_s for successive M-method velocities; one fewer element."""
    return np.diff(np.asarray(omega_rad_s, dtype=float)) / sample_period_s


def max_safe_omega_rad_s(*, radius_m: float, sensor_range_mps2: float, table_rating_rad_s: float,
                         range_margin: float = 0.9, max_alpha_rad_s2: float = 0.0,
                         gravity_mps2: float = STANDARD_GRAVITY_MPS2) -> float:
    """The largest table speed this mounting may be spun at.

    Whatever the orientation, no sensor axis can see more than |f|, so
    |f|² = (α r)² + (ω² r)² + g² ≤ (margin · range)² keeps every axis in range.
    The table's own rating caps the result.
    """
    if radius_m <= 0 or sensor_range_mps2 <= 0 or table_rating_rad_s <= 0 or not 0 < range_margin <= 1:
        raise ValueError('radius, sensor range and table rating must be > 0 and margin in (0, 1]')
    budget_sq = (range_margin * sensor_range_mps2) ** 2 - gravity_mps2 ** 2 - (max_alpha_rad_s2 * radius_m) ** 2
    if budget_sq <= 0:
        raise SpeedLimitError(f'sensor range {sensor_range_mps2:.3g} m/s² leaves no room above gravity '
                              'and tangential acceleration: the table may not spin at all')
    centripetal_max_mps2 = math.sqrt(budget_sq)
    return min(math.sqrt(centripetal_max_mps2 / radius_m), table_rating_rad_s)


def rpm_from_rad_s(omega_rad_s: float) -> float:
    return omega_rad_s * 60.0 / (2.0 * math.pi)


def rad_s_from_rpm(speed_rpm: float) -> float:
    return speed_rpm * 2.0 * math.pi / 60.0
