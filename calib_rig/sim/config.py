"""Parameters of the simulated rig (``config/rig/sim_rig.yaml``) and their loader.

Defaults come from the thesis where it gives a number (§3.1 turntable, Table
3.1 motor, Table 4.1 encoder) and are stated assumptions where it does not
(belt ratio, mounting-block inertia, friction, controller time constant).

Every section is a frozen dataclass; the YAML file has one mapping per
section, keyed like the dataclass fields. Unknown keys are refused with the
file and the dotted key named, so a typo never silently falls back to a default.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from calib_rig.core.kinematics import ENCODER_COUNTS_PER_REV, rad_s_from_rpm
from calib_rig.core.yaml_files import load_yaml_file
from calib_rig.devices.imu_protocol import IMU_INTERNAL_SAMPLE_RATE_HZ
from calib_rig.devices.motor_protocol import WATCHDOG_TIMEOUT_S
from calib_rig.sim.errors import SimConfigError

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

NEWTON_METRE_PER_INCH_POUND_FORCE = 0.1129848290276167  # 1 in·lbf = 0.0254 m × 4.4482216 N
IMU_MAX_SAMPLE_RATE_HZ = IMU_INTERNAL_SAMPLE_RATE_HZ  # ADIS16400's internal clock; slower rates decimate it
IMU_MIN_SAMPLE_RATE_HZ = 1.0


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

    def __post_init__(self) -> None:
        _require(self.disc_radius_m > 0 and self.disc_thickness_m > 0 and self.disc_density_kg_m3 > 0,
                 'table: disc_radius_m, disc_thickness_m and disc_density_kg_m3 must be > 0')
        _require(self.extra_inertia_kg_m2 >= 0, 'table.extra_inertia_kg_m2 must be >= 0')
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

    sample_rate_hz: float = 200.0
    # Gyro per-sample noise (ADIS16400: 0.05 °/s/√Hz · √(1.6 · 330 Hz) ≈ 1.1 °/s ≈ 0.02 rad/s).
    gyro_noise_rad_s: float = 0.02
    temperature_c: float = 25.0
    temperature_noise_c: float = 0.05

    def __post_init__(self) -> None:
        _require(IMU_MIN_SAMPLE_RATE_HZ <= self.sample_rate_hz <= IMU_MAX_SAMPLE_RATE_HZ,
                 f'imu.sample_rate_hz {self.sample_rate_hz} is outside '
                 f'{IMU_MIN_SAMPLE_RATE_HZ}..{IMU_MAX_SAMPLE_RATE_HZ} Hz')
        _require(self.gyro_noise_rad_s >= 0 and self.temperature_noise_c >= 0,
                 'imu: noise values must be >= 0')


@dataclass(frozen=True, kw_only=True)
class MountConfig:
    """Euler angles of the mounting block, T = R3(φ) R1(ψ) R2(θ) (eq. 3.7)."""

    # The 45° block: every sensor axis sees the centripetal and gravity inputs.
    phi_rad: float = math.pi / 4
    psi_rad: float = math.pi / 4
    theta_rad: float = 0.0


@dataclass(frozen=True, kw_only=True)
class GeometryConfig:
    """Where the sensor really is. The errors here are the rig's, not the sensor's."""

    radius_m: float = 0.45  # the thesis's R (§2, Fig. 2.9)
    radius_error_m: float = 0.0  # true radius = radius_m + radius_error_m
    tilt_rad: float = 0.0  # spin axis tilt from vertical (§3.5.2 measured up to 0.0015 rad)
    tilt_azimuth_rad: float = 0.0  # table angle at which the tilt lowers axis 1
    mount: MountConfig = field(default_factory=MountConfig)

    def __post_init__(self) -> None:
        _require(self.radius_m + self.radius_error_m > 0, 'geometry: the true radius must be > 0')
        _require(abs(self.tilt_rad) < math.pi / 2, 'geometry.tilt_rad must be within ±π/2')

    @property
    def true_radius_m(self) -> float:
        return self.radius_m + self.radius_error_m


@dataclass(frozen=True, kw_only=True)
class RigConfig:
    """The whole simulated rig."""

    motor: MotorConfig = field(default_factory=MotorConfig)
    table: TableConfig = field(default_factory=TableConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    geometry: GeometryConfig = field(default_factory=GeometryConfig)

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


def config_from_mapping(mapping: Mapping[str, Any] | None, *, source: str = '<mapping>') -> RigConfig:
    """A RigConfig from a parsed YAML document; absent keys keep their defaults."""
    return _build(RigConfig, mapping, source=source, prefix='')


def load_rig_config(path: str | Path) -> RigConfig:
    """Read ``config/rig/sim_rig.yaml`` (or another rig file)."""
    path = Path(path)
    document = load_yaml_file(path, what='rig config file', error=SimConfigError)
    return config_from_mapping(document, source=str(path))
