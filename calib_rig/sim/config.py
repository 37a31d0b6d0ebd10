"""Parameters of the simulated rig (``config/rig/sim_rig.yaml``) and their loader.

Defaults come from the thesis where it gives a number (§3.1 turntable, Table
3.1 motor, Table 4.1 encoder) and are stated assumptions where it does not
(belt ratio, mounting-block inertia, friction, controller time constant).

Every section is a frozen dataclass; the YAML file has one mapping per
section, keyed like the dataclass fields. Unknown keys are refused with the
file and the dotted key named, so a typo never silently falls back to a default.

The rig's imperfections (``geometry.radius_error_m``, ``geometry.lever_arms_m``,
``geometry.block_angle_error_rad``, ``geometry.tilt_rad``/``tilt_azimuth_rad``,
``imu.time_offset_s``, ``imu.clock_error_ppm``, ``site.gravity_mps2``) are true
values the simulated physics uses; each defaults to the perfect rig. Their exact
semantics and frames: docs/rig_imperfections.md.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from calib_rig.core.cell_config import MAX_SENSORS as MAX_SENSORS, is_sensor_id
from calib_rig.core.kinematics import ENCODER_COUNTS_PER_REV, rad_s_from_rpm
from calib_rig.core.parameters import STANDARD_GRAVITY_MPS2
from calib_rig.core.yaml_files import load_yaml_file
from calib_rig.devices.imu_protocol import IMU_INTERNAL_SAMPLE_RATE_HZ
from calib_rig.devices.motor_protocol import WATCHDOG_TIMEOUT_S
from calib_rig.sim.errors import SimConfigError

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

NEWTON_METRE_PER_INCH_POUND_FORCE = 0.1129848290276167  # 1 in·lbf = 0.0254 m × 4.4482216 N
IMU_MAX_SAMPLE_RATE_HZ = IMU_INTERNAL_SAMPLE_RATE_HZ  # ADIS16400's internal clock; slower rates decimate it
IMU_MIN_SAMPLE_RATE_HZ = 1.0

Vector3 = tuple[float, float, float]
_ZERO_3: Vector3 = (0.0, 0.0, 0.0)


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise SimConfigError(message)


@dataclass(frozen=True, kw_only=True)
class MotorConfig:
    """The DC motor of Table 3.1 behind a belt drive.

    Table 3.1: 12 V, 1750 RPM, 1/2 HP, 18 in·lbf, 39 A. The 1750 RPM is taken
    as the no-load speed (the motor cannot drive the table faster); the
    18 in·lbf as the torque the speed controller's current limit allows.
    Current is modelled as proportional to torque (a DC motor's k_t):
    i = i_full_load · τ / τ_rated.
    """

    rated_torque_n_m: float = 18.0 * NEWTON_METRE_PER_INCH_POUND_FORCE  # 2.034 N·m
    no_load_speed_rad_s: float = rad_s_from_rpm(1750.0)  # 183.3 rad/s
    full_load_current_a: float = 39.0
    # Assumption: a 5:1 belt reduction (the thesis shows a belt, not its ratio).
    gear_ratio: float = 5.0

    def __post_init__(self) -> None:
        _require(self.rated_torque_n_m > 0, 'motor.rated_torque_n_m must be > 0')
        _require(self.no_load_speed_rad_s > 0, 'motor.no_load_speed_rad_s must be > 0')
        _require(self.full_load_current_a > 0, 'motor.full_load_current_a must be > 0')
        _require(self.gear_ratio > 0, 'motor.gear_ratio must be > 0')

    @property
    def table_torque_limit_n_m(self) -> float:
        """Torque at the table when the motor gives its rated torque: G · τ_motor."""
        return self.gear_ratio * self.rated_torque_n_m

    @property
    def table_rating_rad_s(self) -> float:
        """The table's largest speed: motor no-load speed / G (36.7 rad/s = 350 RPM by default)."""
        return self.no_load_speed_rad_s / self.gear_ratio


@dataclass(frozen=True, kw_only=True)
class TableConfig:
    """The turntable of §3.1: an aluminium disc 90 cm across and 4 cm thick.

    I_disc = ½ m R², m = ρ π R² h = 2700 · π · 0.45² · 0.04 = 68.7 kg, so
    I_disc = 6.96 kg·m². The mounting block and sensor add
    ``extra_inertia_kg_m2`` (assumption: 0.5 kg at 0.45 m, m r² = 0.10 kg·m²).
    """

    disc_radius_m: float = 0.45
    disc_thickness_m: float = 0.04
    disc_density_kg_m3: float = 2700.0  # aluminium
    extra_inertia_kg_m2: float = 0.5 * 0.45 ** 2
    # Assumptions, small against the 10 N·m available: bearing drag and belt losses.
    viscous_friction_n_m_s_per_rad: float = 0.01
    coulomb_friction_n_m: float = 0.05
    # Assumption: a mounting block 10 cm across; two blocks' nominal centres closer than this collide.
    block_size_m: float = 0.1

    def __post_init__(self) -> None:
        _require(self.disc_radius_m > 0 and self.disc_thickness_m > 0 and self.disc_density_kg_m3 > 0,
                 'table: disc_radius_m, disc_thickness_m and disc_density_kg_m3 must be > 0')
        _require(self.extra_inertia_kg_m2 >= 0, 'table.extra_inertia_kg_m2 must be >= 0')
        _require(self.block_size_m > 0, 'table.block_size_m must be > 0')
        _require(self.viscous_friction_n_m_s_per_rad >= 0 and self.coulomb_friction_n_m >= 0,
                 'table: friction coefficients must be >= 0')

    @property
    def inertia_kg_m2(self) -> float:
        """I = ½ (ρ π R² h) R² + I_extra."""
        mass_kg = self.disc_density_kg_m3 * math.pi * self.disc_radius_m ** 2 * self.disc_thickness_m
        return 0.5 * mass_kg * self.disc_radius_m ** 2 + self.extra_inertia_kg_m2


@dataclass(frozen=True, kw_only=True)
class ControllerConfig:
    """The speed controller: setpoint ramp, first-order speed loop, brake, faults."""

    speed_loop_time_constant_s: float = 0.2
    default_ramp_rad_s2: float = 1.0  # below α_max ≈ 1.43 rad/s², so the default never saturates
    max_ramp_rad_s2: float = 5.0  # SET_RAMP above this is refused
    estop_decel_rad_s2: float = 5.0  # mechanical brake: 15 rad/s to rest in 3 s
    # The drive trips (fault OVERCURRENT, brake) when the loop has demanded more
    # than the current limit for this long: a ramp faster than α_max for a long spin-up.
    overcurrent_time_s: float = 5.0
    # Trip (fault WATCHDOG, brake) when no valid command came for this long while the
    # table turns or a speed is commanded; the protocol's WATCHDOG_TIMEOUT_S.
    watchdog_timeout_s: float = WATCHDOG_TIMEOUT_S
    integration_step_s: float = 0.001  # 1 kHz: the controller's loop rate and the physics step

    def __post_init__(self) -> None:
        _require(self.speed_loop_time_constant_s > 0, 'controller.speed_loop_time_constant_s must be > 0')
        _require(0 < self.default_ramp_rad_s2 <= self.max_ramp_rad_s2,
                 'controller: need 0 < default_ramp_rad_s2 <= max_ramp_rad_s2')
        _require(self.estop_decel_rad_s2 > 0, 'controller.estop_decel_rad_s2 must be > 0')
        _require(self.overcurrent_time_s > 0, 'controller.overcurrent_time_s must be > 0')
        _require(self.watchdog_timeout_s > 0, 'controller.watchdog_timeout_s must be > 0')
        # Explicit Euler on the first-order loop is stable and accurate only for dt ≪ τ.
        _require(0 < self.integration_step_s <= self.speed_loop_time_constant_s / 20,
                 'controller.integration_step_s must be > 0 and <= speed_loop_time_constant_s / 20')


@dataclass(frozen=True, kw_only=True)
class EncoderConfig:
    """The 19-bit absolute encoder of Table 4.1, sampled every T_s (M-method, eq. 3.1)."""

    sample_period_s: float = 0.002
    counts_per_rev: int = ENCODER_COUNTS_PER_REV

    def __post_init__(self) -> None:
        _require(self.sample_period_s > 0, 'encoder.sample_period_s must be > 0')
        _require(self.counts_per_rev > 1, 'encoder.counts_per_rev must be > 1')


@dataclass(frozen=True, kw_only=True)
class ImuConfig:
    """The ADIS16400's sampling and the channels the error model does not cover."""

    sample_rate_hz: float = 819.2
    # Gyro per-sample noise (ADIS16400: 0.05 °/s/√Hz · √(1.6 · 330 Hz) ≈ 1.1 °/s ≈ 0.02 rad/s).
    gyro_noise_rad_s: float = 0.02
    temperature_c: float = 25.0
    temperature_noise_c: float = 0.05
    # The IMU's timing against the rig's true time (the encoder's time base). Sample k is
    # taken at t_k = k / (f_s (1 + clock_error_ppm·1e-6)) + time_offset_s while its counter
    # says k, so a host stamping it k / f_s is off by t_k − k / f_s.
    time_offset_s: float = 0.0  # true time of sample 0 minus the time its stamp claims (0)
    clock_error_ppm: float = 0.0  # > 0: the crystal runs fast, samples come more often than f_s

    def __post_init__(self) -> None:
        _require(IMU_MIN_SAMPLE_RATE_HZ <= self.sample_rate_hz <= IMU_MAX_SAMPLE_RATE_HZ,
                 f'imu.sample_rate_hz {self.sample_rate_hz} is outside '
                 f'{IMU_MIN_SAMPLE_RATE_HZ}..{IMU_MAX_SAMPLE_RATE_HZ} Hz')
        _require(self.gyro_noise_rad_s >= 0 and self.temperature_noise_c >= 0,
                 'imu: noise values must be >= 0')
        _require(math.isfinite(self.time_offset_s), 'imu.time_offset_s must be finite')
        _require(math.isfinite(self.clock_error_ppm) and self.clock_error_ppm > -1e6,
                 'imu.clock_error_ppm must be finite and > -1e6 (the crystal must run)')

    @property
    def true_sample_rate_hz(self) -> float:
        """The rate the IMU really samples at, f_s (1 + clock_error_ppm·1e-6)."""
        return self.sample_rate_hz * (1.0 + self.clock_error_ppm * 1e-6)


@dataclass(frozen=True, kw_only=True)
class MountConfig:
    """Euler angles of the mounting block, T = R3(φ) R1(ψ) R2(θ) (eq. 3.7)."""

    # The 45° block: every sensor axis sees the centripetal and gravity inputs.
    phi_rad: float = math.pi / 4
    psi_rad: float = math.pi / 4
    theta_rad: float = 0.0


def _require_vector(value: object, name: str) -> None:
    _require(isinstance(value, tuple) and len(value) == 3
             and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value),
             f'{name} must be 3 finite numbers, got {value!r}')


@dataclass(frozen=True, kw_only=True)
class LeverArmsConfig:
    """Where each axis's proof mass sits relative to the nominal point (the size effect), in m.

    Each is a 3-vector in the sensor frame (the sensor's x, y, z axes). Axis i measures
    the specific force at its own position: the nominal point (on the inward normal at the
    true radius) displaced by Tᵀ l_i in table coordinates, T the sensor's true orientation.
    """

    x: Vector3 = _ZERO_3
    y: Vector3 = _ZERO_3
    z: Vector3 = _ZERO_3

    def __post_init__(self) -> None:
        for axis in ('x', 'y', 'z'):
            _require_vector(getattr(self, axis), f'geometry.lever_arms_m.{axis}')

    def as_rows(self) -> tuple[Vector3, Vector3, Vector3]:
        """(l_x, l_y, l_z): row i is axis i's lever arm."""
        return self.x, self.y, self.z


@dataclass(frozen=True, kw_only=True)
class GeometryConfig:
    """Where the sensor really is. The errors here are the rig's, not the sensor's."""

    radius_m: float = 0.45  # the thesis's R (§2, Fig. 2.9)
    radius_error_m: float = 0.0  # true radius = radius_m + radius_error_m
    # Where on the table the block stands: its own table angle is the encoder's + azimuth_rad, so
    # only the tilt (fixed in space) sees it. One sensor: 0, the block defines the encoder's zero.
    azimuth_rad: float = 0.0
    # Spin-axis tilt from vertical (§3.5.2 measured up to 0.0015 rad). Gravity in the table
    # frame is g (sin λ cos(θ − θ_az), −sin λ sin(θ − θ_az), cos λ) (core.kinematics):
    # at table angle θ = tilt_azimuth_rad axis 1 reads +g sin λ, i.e. axis 1 points up by λ.
    tilt_rad: float = 0.0
    tilt_azimuth_rad: float = 0.0  # table angle at which the tilt raises axis 1 most
    lever_arms_m: LeverArmsConfig = field(default_factory=LeverArmsConfig)
    # Rotations (δx, δy, δz) of the block about its own x, then y, then z axes (the sensor
    # axes): T_true = R3(δz) R2(δy) R1(δx) T_nominal, on every mounting (docs/rig_imperfections.md).
    block_angle_error_rad: Vector3 = _ZERO_3
    mount: MountConfig = field(default_factory=MountConfig)

    def __post_init__(self) -> None:
        _require(self.radius_m + self.radius_error_m > 0, 'geometry: the true radius must be > 0')
        _require(abs(self.tilt_rad) < math.pi / 2, 'geometry.tilt_rad must be within ±π/2')
        _require_vector(self.block_angle_error_rad, 'geometry.block_angle_error_rad')

    @property
    def true_radius_m(self) -> float:
        return self.radius_m + self.radius_error_m


@dataclass(frozen=True, kw_only=True)
class SiteConfig:
    """Where the rig stands."""

    gravity_mps2: float = STANDARD_GRAVITY_MPS2  # the true local g the simulated physics uses

    def __post_init__(self) -> None:
        _require(math.isfinite(self.gravity_mps2) and self.gravity_mps2 > 0, 'site.gravity_mps2 must be > 0')


# Keys of geometry and imu that belong to the table or the cell, never to one block.
COMMON_GEOMETRY_KEYS = ('tilt_rad', 'tilt_azimuth_rad')
COMMON_IMU_KEYS = ('sample_rate_hz',)
SENSOR_ENTRY_KEYS = ('id', 'geometry', 'imu')


def default_sensor_id(index: int) -> str:
    """``sensor_<n>``, counted from 1 as an operator counts the blocks."""
    return f'sensor_{index + 1}'


def _require_sensor_id(sensor_id: object, where: str) -> str:
    _require(is_sensor_id(sensor_id),
             f'{where} is {sensor_id!r}; expected a name of letters, digits and _ starting with a letter')
    return str(sensor_id)


@dataclass(frozen=True, kw_only=True)
class SensorBlock:
    """One sensor on its block: where the block is and how the sensor's IMU keeps time."""

    sensor_id: str
    geometry: GeometryConfig
    imu: ImuConfig

    @property
    def position_m(self) -> tuple[float, float]:
        """The block's nominal centre on the table, r (cos az, sin az)."""
        return (self.geometry.radius_m * math.cos(self.geometry.azimuth_rad),
                self.geometry.radius_m * math.sin(self.geometry.azimuth_rad))


@dataclass(frozen=True, kw_only=True)
class RigConfig:
    """The whole simulated rig.

    ``geometry`` and ``imu`` describe the one sensor of a single-sensor rig. A rig file with a
    ``sensors`` list carries one block per entry, each entry's ``geometry`` and ``imu`` keys laid
    over those sections (``sensor_blocks``); the tilt and the sample rate stay the table's.
    """

    motor: MotorConfig = field(default_factory=MotorConfig)
    table: TableConfig = field(default_factory=TableConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    site: SiteConfig = field(default_factory=SiteConfig)
    sensors: tuple[SensorBlock, ...] = ()   # empty: the one sensor of geometry and imu

    def __post_init__(self) -> None:
        blocks = self.sensor_blocks
        _require(len(blocks) <= MAX_SENSORS, f'sensors: {len(blocks)} blocks; the table carries 1..{MAX_SENSORS}')
        ids = [b.sensor_id for b in blocks]
        if len(set(ids)) != len(ids):
            raise SimConfigError(f'sensors: the id {_first_repeat(ids)!r} is given twice')
        for i, first in enumerate(blocks):
            for second in blocks[i + 1:]:
                gap_m = math.dist(first.position_m, second.position_m)
                _require(gap_m >= self.table.block_size_m,
                         f'sensors: {first.sensor_id} and {second.sensor_id} stand {gap_m:.3g} m apart, less than '
                         f'a block ({self.table.block_size_m:g} m, table.block_size_m): two blocks at one place')
        for block in blocks:
            _require(block.imu.sample_rate_hz == self.imu.sample_rate_hz and block.geometry.tilt_rad
                     == self.geometry.tilt_rad and block.geometry.tilt_azimuth_rad == self.geometry.tilt_azimuth_rad,
                     f'sensors: {block.sensor_id} differs from the table in its tilt or the IMU rate')

    @property
    def sensor_blocks(self) -> tuple[SensorBlock, ...]:
        """Every sensor on the table, in order (one, of geometry and imu, without a sensors list)."""
        if self.sensors:
            return self.sensors
        return (SensorBlock(sensor_id=default_sensor_id(0), geometry=self.geometry, imu=self.imu),)

    @property
    def max_alpha_rad_s2(self) -> float:
        """Torque-limited α at rest: (G τ_rated − τ_coulomb) / I ≈ 1.43 rad/s²."""
        return ((self.motor.table_torque_limit_n_m - self.table.coulomb_friction_n_m)
                / self.table.inertia_kg_m2)


_Config = TypeVar('_Config', bound='DataclassInstance')


def _build(cls: type[_Config], mapping: object, *, source: str, prefix: str) -> _Config:
    """Instantiate dataclass ``cls`` from a mapping, refusing unknown keys and non-numbers."""
    where = prefix.rstrip('.') or 'top level'
    if mapping is None:
        mapping = {}
    if not isinstance(mapping, Mapping):
        raise SimConfigError(f'{source}: {where} must be a mapping, not {type(mapping).__name__}')
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(mapping) - known)
    if unknown:
        raise SimConfigError(f'{source}: unknown key {prefix}{unknown[0]} '
                             f'(known under {where}: {sorted(known)})')
    values: dict[str, Any] = {}
    for name, raw in mapping.items():
        kind = hints[name]
        if isinstance(kind, type) and dataclasses.is_dataclass(kind):
            values[name] = _build(kind, raw, source=source, prefix=f'{prefix}{name}.')
            continue
        if typing.get_origin(kind) is tuple:
            values[name] = _vector(raw, len(typing.get_args(kind)), source=source, key=f'{prefix}{name}')
            continue
        if isinstance(raw, bool) or not isinstance(raw, (int, float)):
            raise SimConfigError(f'{source}: {prefix}{name} is {raw!r}, not a number')
        if not math.isfinite(raw):
            raise SimConfigError(f'{source}: {prefix}{name} is {raw!r}; expected a finite number')
        if kind is int and float(raw) != int(raw):
            raise SimConfigError(f'{source}: {prefix}{name} is {raw!r}, not an integer')
        values[name] = int(raw) if kind is int else float(raw)
    try:
        return cls(**values)
    except SimConfigError as exc:
        raise SimConfigError(f'{source}: {exc}') from None


def _vector(raw: object, size: int, *, source: str, key: str) -> tuple[float, ...]:
    """A YAML list of ``size`` finite numbers as a tuple of floats."""
    if not isinstance(raw, (list, tuple)) or len(raw) != size:
        raise SimConfigError(f'{source}: {key} is {raw!r}; expected a list of {size} numbers')
    for item in raw:
        if isinstance(item, bool) or not isinstance(item, (int, float)) or not math.isfinite(item):
            raise SimConfigError(f'{source}: {key} is {raw!r}; expected {size} finite numbers')
    return tuple(float(item) for item in raw)


def _first_repeat(items: list[str]) -> str:
    return next(item for i, item in enumerate(items) if item in items[:i])


def _overlay(base: object, entry: object, *, where: str, common: tuple[str, ...], source: str) -> dict[str, Any]:
    """The section's mapping with one sensor's keys laid over it (nested mappings merged)."""
    if entry is None:
        entry = {}
    if not isinstance(entry, Mapping):
        raise SimConfigError(f'{source}: {where} must be a mapping, not {type(entry).__name__}')
    shared = sorted(set(entry) & set(common))
    if shared:
        raise SimConfigError(f'{source}: {where}.{shared[0]} is common to the table; set it once, '
                             f'in the top-level section')
    merged = dict(base) if isinstance(base, Mapping) else {}
    for key, value in entry.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            value = {**merged[key], **value}
        merged[key] = value
    return merged


def _sensor_blocks(document: Mapping[str, Any], entries: object, *, source: str) -> tuple[SensorBlock, ...]:
    """The ``sensors`` list: each entry ``{id, geometry, imu}`` over the top-level sections."""
    if not isinstance(entries, list) or not entries:
        raise SimConfigError(f'{source}: sensors must be a list of 1..{MAX_SENSORS} blocks, got {entries!r}')
    blocks = []
    for i, entry in enumerate(entries):
        where = f'sensors[{i}]'
        if not isinstance(entry, Mapping):
            raise SimConfigError(f'{source}: {where} must be a mapping, not {type(entry).__name__}')
        unknown = sorted(set(entry) - set(SENSOR_ENTRY_KEYS), key=str)
        if unknown:
            raise SimConfigError(f'{source}: unknown key {where}.{unknown[0]} (known: {list(SENSOR_ENTRY_KEYS)})')
        sensor_id = entry.get('id', default_sensor_id(i))
        try:
            sensor_id = _require_sensor_id(sensor_id, f'{where}.id')
        except SimConfigError as exc:
            raise SimConfigError(f'{source}: {exc}') from None
        geometry = _overlay(document.get('geometry'), entry.get('geometry'), where=f'{where}.geometry',
                            common=COMMON_GEOMETRY_KEYS, source=source)
        imu = _overlay(document.get('imu'), entry.get('imu'), where=f'{where}.imu', common=COMMON_IMU_KEYS,
                       source=source)
        blocks.append(SensorBlock(
            sensor_id=sensor_id,
            geometry=_build(GeometryConfig, geometry, source=source, prefix=f'{where}.geometry.'),
            imu=_build(ImuConfig, imu, source=source, prefix=f'{where}.imu.')))
    return tuple(blocks)


def config_from_mapping(mapping: Mapping[str, Any] | None, *, source: str = '<mapping>') -> RigConfig:
    """A RigConfig from a parsed YAML document; absent keys keep their defaults."""
    if not isinstance(mapping, Mapping) or 'sensors' not in mapping:
        return _build(RigConfig, mapping, source=source, prefix='')
    common = {key: value for key, value in mapping.items() if key != 'sensors'}
    blocks = _sensor_blocks(mapping, mapping['sensors'], source=source)
    try:
        return dataclasses.replace(_build(RigConfig, common, source=source, prefix=''), sensors=blocks)
    except SimConfigError as exc:
        raise SimConfigError(f'{source}: {exc}') from None


def with_imu_rate(config: RigConfig, rate_hz: float) -> RigConfig:
    """The rig with every IMU sampling at ``rate_hz`` (the command line's --imu-rate-hz)."""
    blocks = tuple(dataclasses.replace(b, imu=dataclasses.replace(b.imu, sample_rate_hz=rate_hz))
                   for b in config.sensors)
    return dataclasses.replace(config, imu=dataclasses.replace(config.imu, sample_rate_hz=rate_hz), sensors=blocks)


def with_sensor_count(config: RigConfig, n_sensors: int) -> RigConfig:
    """The rig carrying ``n_sensors`` blocks.

    A rig file with a ``sensors`` list: its first ``n_sensors`` (more than it lists are refused).
    Without one: ``n_sensors`` copies of its one sensor, spaced evenly round the table at its
    radius (azimuth + 2π k / n), so ``--sensors N`` needs no rig file of its own.
    """
    if not 1 <= n_sensors <= MAX_SENSORS:
        raise SimConfigError(f'{n_sensors} sensors: the table carries 1..{MAX_SENSORS}')
    if config.sensors:
        if n_sensors > len(config.sensors):
            raise SimConfigError(f'{n_sensors} sensors asked for, but the rig file places '
                                 f'{len(config.sensors)} (its sensors list)')
        return dataclasses.replace(config, sensors=config.sensors[:n_sensors])
    if n_sensors == 1:
        return config
    geometry = config.geometry
    blocks = tuple(SensorBlock(sensor_id=default_sensor_id(k), imu=config.imu, geometry=dataclasses.replace(
        geometry, azimuth_rad=geometry.azimuth_rad + 2.0 * math.pi * k / n_sensors)) for k in range(n_sensors))
    return dataclasses.replace(config, sensors=blocks)


def load_rig_config(path: str | Path) -> RigConfig:
    """Read ``config/rig/sim_rig.yaml`` (or another rig file)."""
    path = Path(path)
    document = load_yaml_file(path, what='rig config file', error=SimConfigError)
    return config_from_mapping(document, source=str(path))
