"""The two measuring devices of the rig: the absolute encoder and the ADIS16400.

Encoder (Table 4.1): sample k is taken at k·T_s and reports

    position_k = floor(θ(k T_s) / 2π · P) mod P,    P = 524 288 (19 bit)

IMU: burst k is taken at t_k = k / (f_s (1 + δ)) + τ (``imu.clock_error_ppm`` δ,
``imu.time_offset_s`` τ; the rig schedules it). The true input is the specific
force of ``core.kinematics`` at the true radius (nominal + radius error), with
the table's tilt (seen at the block's own table angle, the encoder's plus the block's
azimuth) and the site's g, turned into the sensor frame by the sensor's
true orientation T (the mounting with the block's angle error,
``block_error_rotation``). With lever arms l_i (sensor frame) axis i measures
the specific force at its own proof mass, the nominal point moved by Tᵀ l_i in
table coordinates:

    a_i = e_iᵀ T f(p + Tᵀ l_i),   p = (0, −r, 0) (axis 2 is the inward normal),
    f(q) = α × q + ω × (ω × q) + g_up,   ω = (0, 0, ω), α = (0, 0, α)

Rigid-body acceleration is linear in the position, so this is the kinematics'
f at p plus, per axis, (−α d₂ − ω² d₁, α d₁ − ω² d₂, 0) for d = Tᵀ l_i. The
sensor adds its errors (``core.error_model.apply_errors``, z = M a − β) and
white noise of per-sample standard deviation (Appendix C)

    σ = noise_density · √(1.6 · bandwidth)

then quantises to 14 bits (``accel_counts_from_mps2``). Samples are
instantaneous (the sensor's own filter is not modelled). The z gyro sees the
table rate, T (0, 0, ω) (the same all over the block: no lever arm),
plus small noise; the ±409.6 °/s (7.1 rad/s) 14-bit
gyro range is easily exceeded on this table, and is flagged like any
over-range: DIAG_STAT OVERRANGE and the EA bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from calib_rig.core.error_model import apply_errors
from calib_rig.core.kinematics import (
    rotation_1,
    rotation_2,
    rotation_3,
    sensor_frame_input_mps2,
    specific_force_table_frame_mps2,
)
from calib_rig.core.parameters import STANDARD_GRAVITY_MPS2, SensorTruth
from calib_rig.devices.encoder_protocol import EncoderFrame, EncoderStatus
from calib_rig.devices.framing import COUNTER_MODULUS
from calib_rig.devices.imu_protocol import (
    DiagStat,
    ImuBurst,
    accel_counts_from_mps2,
    gyro_counts_from_rad_s,
    supply_counts_from_v,
    temperature_counts_from_c,
)
from calib_rig.sim.config import EncoderConfig, GeometryConfig, ImuConfig

SUPPLY_V = 5.0  # the ADIS16400's nominal supply


def encoder_position_counts(angle_rad: npt.ArrayLike, *, counts_per_rev: int) -> int | npt.NDArray[np.int64]:
    """floor(θ / 2π · P) mod P for scalar or array angles (negative angles wrap too)."""
    counts = np.mod(np.floor(np.asarray(angle_rad, dtype=float) / (2.0 * math.pi) * counts_per_rev),
                    counts_per_rev).astype(np.int64)
    return int(counts) if counts.ndim == 0 else counts


def imu_noise_sigma_mps2(truth: SensorTruth) -> float:
    """Per-sample σ = noise_density · √(1.6 · bandwidth), Appendix C."""
    return truth.noise_density_mps2_per_sqrt_hz * math.sqrt(1.6 * truth.bandwidth_hz)


def block_error_rotation(angles_rad: tuple[float, float, float]) -> npt.NDArray[np.float64] | None:
    """R_err = R3(δz) R2(δy) R1(δx): the block turned about its x, then y, then z axis; None if all 0.

    Frame rotations as in core.kinematics, applied on the sensor side, T_true = R_err T:
    to first order R_err = I − [δ]×.
    """
    dx, dy, dz = (float(a) for a in angles_rad)
    if dx == 0.0 and dy == 0.0 and dz == 0.0:
        return None
    return rotation_3(dz) @ rotation_2(dy) @ rotation_1(dx)


def _axes(counts: npt.NDArray[np.int64]) -> tuple[int, int, int]:
    """One sample's (3,) counts as the (x, y, z) of an ImuBurst."""
    x, y, z = (int(v) for v in counts)
    return x, y, z


class EncoderModel:
    """Quantises true angles into encoder frames with a running uint32 sample counter."""

    def __init__(self, config: EncoderConfig):
        self.sample_period_s = config.sample_period_s
        self.counts_per_rev = config.counts_per_rev

    def frames(self, sample_indices: npt.NDArray[np.int64], angle_rad: npt.NDArray[np.float64]) -> list[EncoderFrame]:
        if len(sample_indices) == 0:
            return []
        positions = encoder_position_counts(angle_rad, counts_per_rev=self.counts_per_rev)
        return [EncoderFrame(sample_counter=int(k) % COUNTER_MODULUS, position_counts=int(p),
                             status=EncoderStatus.OK)
                for k, p in zip(sample_indices, np.atleast_1d(positions))]


@dataclass(frozen=True, kw_only=True)
class ImuSignals:
    """What the IMU model produced for N samples, with the truth behind it."""

    bursts: list[ImuBurst]
    specific_force_sensor_mps2: npt.NDArray[np.float64]  # (N, 3) true input a = T f
    expected_output_mps2: npt.NDArray[np.float64]  # (N, 3) noise-free sensor output z = M a − β
    accel_saturated: npt.NDArray[np.bool_]  # (N, 3)
    gyro_saturated: npt.NDArray[np.bool_]  # (N, 3)


class ImuModel:
    """The ADIS16400 with injected errors. Each noise source has its own seeded stream."""

    def __init__(self, *, config: ImuConfig, geometry: GeometryConfig, truth: SensorTruth,
                 rng_streams: tuple[np.random.Generator, np.random.Generator, np.random.Generator],
                 gravity_mps2: float = STANDARD_GRAVITY_MPS2):
        self.sample_rate_hz = config.sample_rate_hz  # what the counter claims: k / f_s
        self.true_sample_rate_hz = config.true_sample_rate_hz  # f_s (1 + δ)
        self.time_offset_s = config.time_offset_s  # τ
        self._config = config
        self._geometry = geometry
        self._gravity_mps2 = gravity_mps2
        arms = np.array(geometry.lever_arms_m.as_rows(), dtype=float)  # row i: l_i, sensor frame
        self._lever_arms_m = arms if np.any(arms != 0.0) else None
        self._truth = truth
        self.accel_sigma_mps2 = imu_noise_sigma_mps2(truth)
        self._accel_rng, self._gyro_rng, self._temp_rng = rng_streams
        self._supply_counts = int(supply_counts_from_v(SUPPLY_V)[0])

    def true_input_mps2(self, *, transform: npt.NDArray[np.float64], angle_rad: npt.ArrayLike,
                        omega_rad_s: npt.ArrayLike, alpha_rad_s2: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """a_i = e_iᵀ T f(p + Tᵀ l_i) at the true radius, tilt and g, shape (N, 3) (module doc).

        ``transform``: the sensor's true orientation T (table frame → sensor frame).
        """
        geometry = self._geometry
        # The block's own table angle: the encoder's plus where it stands (only the tilt sees it).
        block_angle_rad = np.asarray(angle_rad, dtype=float) + geometry.azimuth_rad
        specific_force = specific_force_table_frame_mps2(
            omega_rad_s, alpha_rad_s2, radius_m=geometry.true_radius_m, table_angle_rad=block_angle_rad,
            tilt_rad=geometry.tilt_rad, tilt_azimuth_rad=geometry.tilt_azimuth_rad,
            gravity_mps2=self._gravity_mps2)
        accel = np.atleast_2d(sensor_frame_input_mps2(transform, specific_force))
        if self._lever_arms_m is None:
            return accel
        # d_i = Tᵀ l_i in table coordinates: row i of L T. Per axis, the change of α × q + ω × (ω × q).
        t = np.asarray(transform, dtype=float)
        displacement = self._lever_arms_m @ t
        d1, d2 = displacement[:, 0], displacement[:, 1]  # (3,): one per sensor axis
        alpha = np.asarray(alpha_rad_s2, dtype=float).reshape(-1, 1)
        omega_sq = np.asarray(omega_rad_s, dtype=float).reshape(-1, 1) ** 2
        tangential = -alpha * d2 - omega_sq * d1  # (N, 3): table axis 1 of axis i's extra force
        normal = alpha * d1 - omega_sq * d2  # table axis 2
        result: npt.NDArray[np.float64] = accel + t[:, 0] * tangential + t[:, 1] * normal
        return result

    def sample(self, *, sample_indices: npt.NDArray[np.int64], transform: npt.NDArray[np.float64],
               angle_rad: npt.NDArray[np.float64], omega_rad_s: npt.NDArray[np.float64],
               alpha_rad_s2: npt.NDArray[np.float64]) -> ImuSignals:
        """The bursts of samples ``sample_indices`` from the motion at their true times; ``transform``: true T."""
        n = len(sample_indices)
        if n == 0:  # cheap when a tick holds no IMU sample
            empty = np.empty((0, 3))
            return ImuSignals(bursts=[], specific_force_sensor_mps2=empty, expected_output_mps2=empty,
                              accel_saturated=empty.astype(bool), gyro_saturated=empty.astype(bool))
        accel_true = self.true_input_mps2(transform=transform, angle_rad=angle_rad, omega_rad_s=omega_rad_s,
                                          alpha_rad_s2=alpha_rad_s2).reshape(n, 3)
        expected = apply_errors(self._truth.state, accel_true).reshape(n, 3)
        # Always draw, even with σ = 0, so the streams do not depend on the truth file's noise.
        accel_noise = self._accel_rng.standard_normal((n, 3)) * self.accel_sigma_mps2
        accel_counts, accel_saturated = accel_counts_from_mps2(expected + accel_noise)
        # Rate vector (0, 0, ω) in the table frame, turned into the sensor frame: T (0, 0, ω) = ω T[:, 2].
        rate = np.asarray(omega_rad_s, dtype=float).reshape(n, 1) * transform[:, 2]
        rate = rate + self._gyro_rng.standard_normal((n, 3)) * self._config.gyro_noise_rad_s
        gyro_counts, gyro_saturated = gyro_counts_from_rad_s(rate)
        temperature = self._config.temperature_c + self._temp_rng.standard_normal(n) * self._config.temperature_noise_c
        temp_counts, _ = temperature_counts_from_c(temperature)
        overrange: npt.NDArray[np.bool_] = np.any(accel_saturated, axis=1) | np.any(gyro_saturated, axis=1)
        bursts = [
            ImuBurst(sample_counter=int(k) % COUNTER_MODULUS, supply_counts=self._supply_counts,
                     gyro_counts=_axes(gyro_counts[i]), accel_counts=_axes(accel_counts[i]),
                     magn_counts=(0, 0, 0), temp_counts=int(temp_counts[i]), aux_adc_counts=0,
                     new_data=True, error_alarm=bool(overrange[i]),
                     diag_stat=int(DiagStat.OVERRANGE) if overrange[i] else 0)
            for i, k in enumerate(sample_indices)
        ]
        return ImuSignals(bursts=bursts, specific_force_sensor_mps2=accel_true, expected_output_mps2=expected,
                          accel_saturated=accel_saturated, gyro_saturated=gyro_saturated)
