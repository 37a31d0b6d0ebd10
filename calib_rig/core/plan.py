"""Test plans: which mountings, and what speed profile the table runs on each.

A plan is a YAML file in ``config/plans/``::

    name: default
    description: free text, say what the plan is for
    radius_m: 0.45            # sensor distance from the spin axis
    remount_s: 5.0            # optional (default 5.0): table at rest between legs
    legs:
      - name: upright
        mounting: {phi_deg: 45.0, psi_deg: -35.26, theta_deg: 0.0}   # T = R3(φ) R1(ψ) R2(θ)
        sensor_turned_180: false    # optional: this leg's sensor sits in the block turned 180° about the
                                    # block's normal (z) (the mounting is still the sensor's own φ, ψ, θ)
        profile:                                   # starts and ends at rest
          - {hold_s: 4.0, omega_rad_s: 0.0}        # static hold: the noise estimate
          - {ramp_to_rad_s: 18.0, alpha_rad_s2: 1.0}
          - {hold_s: 2.0, omega_rad_s: 18.0}
          - {ramp_to_rad_s: -18.0, alpha_rad_s2: 1.0}   # negative ω = clockwise
          ...

A hold keeps the speed the table already has (its ``omega_rad_s`` must equal
it: a step in speed is not something a table can do); a ramp changes speed at
the magnitude ``alpha_rad_s2`` towards ``ramp_to_rad_s``, through zero if the
sign changes. Every leg must hold still (ω = 0) for a while somewhere, which
is where the noise is measured, and must start and end at rest.

``sensor_turned_180`` places the sensor in the block two ways: on such a leg the block's own angle
error appears in the sensor frame as C δ, C = diag(−1, −1, 1), instead of δ, which separates the
block's rotation about its x and y axes from the sensor's misalignment (core.rig_model). It changes
nothing else: φ, ψ, θ are the sensor's orientation on the table either way.

The idealised trajectory assumes the table follows the ramps exactly. It is
what the plan tool predicts the calibration quality from, and what tests
generate synthetic data from; the real run uses the encoder instead.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from calib_rig.core.errors import PlanError
from calib_rig.core.kinematics import mounting_transform, sensor_frame_input_mps2, specific_force_table_frame_mps2
from calib_rig.core.yaml_files import load_yaml_file, parse_yaml_text

DEFAULT_REMOUNT_S = 5.0
# Speeds are compared to the limit with this slack, so that a plan written
# with the limit's printed value (rounded) is not refused for the last digit.
_SPEED_SLACK_RAD_S = 1e-9
# A hold must continue the current speed to within this (rad/s).
_CONTINUITY_TOL_RAD_S = 1e-6

# ψ at which, with φ = 45° and θ = 0, the centripetal direction is the sensor's
# (1, 1, 1)/√3 diagonal: every axis sees the same share of ω²r (chapter 2.1.2.1).
EQUAL_SHARE_PSI_DEG = -math.degrees(math.atan(1.0 / math.sqrt(2.0)))


@dataclass(frozen=True, kw_only=True)
class Mounting:
    """Euler angles of the sensor on the table, eq. 3.4–3.7."""

    phi_deg: float
    psi_deg: float
    theta_deg: float

    def transform(self) -> np.ndarray:
        """T = R3(φ) R1(ψ) R2(θ): table frame → sensor frame (kinematics.mounting_transform)."""
        return mounting_transform(phi_rad=math.radians(self.phi_deg), psi_rad=math.radians(self.psi_deg),
                                  theta_rad=math.radians(self.theta_deg))


def mounting_from_transform(transform: np.ndarray) -> Mounting:
    """The (φ, ψ, θ) of a table → sensor rotation T = R3(φ) R1(ψ) R2(θ).

    From the matrix under eq. 2.34: T[2,1] = −sin ψ, T[2,0] = cos ψ sin θ,
    T[2,2] = cos ψ cos θ, T[0,1] = cos ψ sin φ, T[1,1] = cos ψ cos φ. At
    cos ψ = 0 only φ + θ is defined; φ = 0 is chosen, and T[0,·] = (cos θ, 0, −sin θ).
    """
    t = np.asarray(transform, dtype=float)
    if t.shape != (3, 3) or not np.allclose(t @ t.T, np.eye(3), atol=1e-9) or np.linalg.det(t) < 0:
        raise ValueError('transform must be a 3x3 rotation matrix')
    psi = -math.asin(max(-1.0, min(1.0, t[2, 1])))
    if math.cos(psi) > 1e-12:
        theta = math.atan2(t[2, 0], t[2, 2])
        phi = math.atan2(t[0, 1], t[1, 1])
    else:
        phi, theta = 0.0, math.atan2(-t[0, 2], t[0, 0])
    # + 0.0 turns −0.0 into 0.0 for printing.
    return Mounting(phi_deg=math.degrees(phi) + 0.0, psi_deg=math.degrees(psi) + 0.0,
                    theta_deg=math.degrees(theta) + 0.0)


@dataclass(frozen=True, kw_only=True)
class Hold:
    """Keep the current speed for ``hold_s`` seconds."""

    hold_s: float
    omega_rad_s: float


@dataclass(frozen=True, kw_only=True)
class Ramp:
    """Change speed at ``alpha_rad_s2`` (a magnitude, > 0) until ``ramp_to_rad_s``."""

    ramp_to_rad_s: float
    alpha_rad_s2: float


Segment = Hold | Ramp


@dataclass(frozen=True, kw_only=True)
class Leg:
    """One mounting of the sensor and the speed profile run with it."""

    name: str
    mounting: Mounting
    profile: tuple[Segment, ...]
    sensor_turned_180: bool = False   # the sensor turned 180° about the block's normal (module doc)

    def transform(self) -> np.ndarray:
        return self.mounting.transform()

    @property
    def duration_s(self) -> float:
        return sum(segment_timing(self.profile)[0])

    @property
    def static_hold_s(self) -> float:
        """Total time held at ω = 0: the data the noise σ can be measured from."""
        return sum(s.hold_s for s in self.profile if isinstance(s, Hold) and s.omega_rad_s == 0.0)


@dataclass(frozen=True, kw_only=True)
class Plan:
    name: str
    description: str
    radius_m: float
    remount_s: float
    legs: tuple[Leg, ...]
    # The thesis's single-axis test (§2.1.1): the axis (x, y or z) the plan points at the spin axis;
    # the run then also fits core.single_axis's straight lines (single_axis.yaml in the run folder).
    single_axis: str | None = None
    source: str = '<memory>'

    @property
    def duration_s(self) -> float:
        return plan_duration_s(self)

    @property
    def max_abs_omega_rad_s(self) -> float:
        return max(abs(_segment_speed(s)) for leg in self.legs for s in leg.profile)

    @property
    def max_alpha_rad_s2(self) -> float:
        return max((s.alpha_rad_s2 for leg in self.legs for s in leg.profile if isinstance(s, Ramp)), default=0.0)


@dataclass(frozen=True, kw_only=True)
class Setpoint:
    """The idealised table motion at one instant. ``leg_index`` is −1 while remounting."""

    omega_rad_s: float
    alpha_rad_s2: float
    leg_index: int
    segment_index: int


@dataclass(frozen=True, kw_only=True, eq=False)
class Trajectory:
    """The idealised table motion sampled at a fixed rate (arrays of equal length N)."""

    time_s: np.ndarray
    omega_rad_s: np.ndarray
    alpha_rad_s2: np.ndarray
    angle_rad: np.ndarray
    leg_index: np.ndarray   # int, −1 during a remount (no data is taken then)

    @property
    def static_mask(self) -> np.ndarray:
        """Samples inside a leg with the table at rest: where the noise σ is measured."""
        mask: npt.NDArray[np.bool_] = (self.leg_index >= 0) & (self.omega_rad_s == 0.0) & (self.alpha_rad_s2 == 0.0)
        return mask


# --------------------------------------------------------------------------- loading

_TOP_REQUIRED = {'name': str, 'description': str, 'radius_m': float, 'legs': list}
_TOP_OPTIONAL = {'remount_s': float, 'single_axis': str}
_LEG_KEYS = {'name': str, 'mounting': dict, 'profile': list}
_LEG_OPTIONAL = {'sensor_turned_180': bool}
_MOUNTING_KEYS = {'phi_deg': float, 'psi_deg': float, 'theta_deg': float}
_HOLD_KEYS = {'hold_s': float, 'omega_rad_s': float}
_RAMP_KEYS = {'ramp_to_rad_s': float, 'alpha_rad_s2': float}


def load_plan(path: str | Path) -> Plan:
    """Read and parse a plan file (parse_plan); no limits are applied here (check_plan_limits)."""
    path = Path(path)
    return plan_from_mapping(load_yaml_file(path, what='plan file', error=PlanError), source=str(path))


def parse_plan(text: str, *, source: str) -> Plan:
    """A plan from its YAML text (a recorded copy, a file already read); PlanError naming ``source``."""
    return plan_from_mapping(parse_yaml_text(text, source=source, what='plan', error=PlanError), source=source)


def plan_from_mapping(document: Any, *, source: str) -> Plan:
    """The plan of a parsed document: keys, types, continuity, rest at each leg's ends, a static hold.

    Whether the table may run it is a separate question, asked with the cell's limits
    (check_plan_limits): parsing never needs a limit, so nobody has to invent one.
    """
    top = _mapping(document, _TOP_REQUIRED, _TOP_OPTIONAL, source=source, key='')
    radius_m = top['radius_m']
    if radius_m <= 0:
        raise PlanError(f'{source}: radius_m is {radius_m!r}; it must be > 0')
    remount_s = top.get('remount_s', DEFAULT_REMOUNT_S)
    if remount_s < 0:
        raise PlanError(f'{source}: remount_s is {remount_s!r}; it must be >= 0')
    if not top['legs']:
        raise PlanError(f'{source}: legs is empty; a plan needs at least one leg')
    single_axis = top.get('single_axis')
    if single_axis is not None and single_axis not in ('x', 'y', 'z'):
        raise PlanError(f'{source}: single_axis is {single_axis!r}; expected x, y or z (the radial axis)')
    legs = []
    for i, raw_leg in enumerate(top['legs']):
        key = f'legs[{i}]'
        leg = _mapping(raw_leg, _LEG_KEYS, _LEG_OPTIONAL, source=source, key=key)
        mounting = Mounting(**_mapping(leg['mounting'], _MOUNTING_KEYS, {}, source=source, key=f'{key}.mounting'))
        profile = tuple(_segment(raw, source=source, key=f'{key}.profile[{j}]')
                        for j, raw in enumerate(leg['profile']))
        _check_profile(profile, source=source, key=key)
        legs.append(Leg(name=leg['name'], mounting=mounting, profile=profile,
                        sensor_turned_180=leg.get('sensor_turned_180', False)))
    return Plan(name=top['name'], description=top['description'], radius_m=radius_m, remount_s=remount_s,
                legs=tuple(legs), single_axis=single_axis, source=source)


def check_plan_limits(plan: Plan, *, max_safe_omega_rad_s: float, max_alpha_rad_s2: float) -> None:
    """PlanError naming the plan's file and key of the first segment beyond a limit of the cell."""
    if not (max_safe_omega_rad_s > 0 and max_alpha_rad_s2 > 0):
        raise ValueError('max_safe_omega_rad_s and max_alpha_rad_s2 must be > 0')
    source = plan.source
    for i, leg in enumerate(plan.legs):
        for j, segment in enumerate(leg.profile):
            where = f'legs[{i}].profile[{j}]'
            speed_key = 'omega_rad_s' if isinstance(segment, Hold) else 'ramp_to_rad_s'
            speed = _segment_speed(segment)
            if abs(speed) > max_safe_omega_rad_s + _SPEED_SLACK_RAD_S:
                raise PlanError(f'{source}: {where}.{speed_key} = {speed:g} rad/s exceeds the safe speed limit '
                                f'{max_safe_omega_rad_s:.4g} rad/s (|{speed:g}| > {max_safe_omega_rad_s:.4g})')
            if isinstance(segment, Ramp) and segment.alpha_rad_s2 > max_alpha_rad_s2:
                raise PlanError(f'{source}: {where}.alpha_rad_s2 = {segment.alpha_rad_s2:g} rad/s² exceeds the '
                                f'limit {max_alpha_rad_s2:g} rad/s²')


def _where(source: str, key: str) -> str:
    return f'{source}: {key}' if key else f'{source}:'


def _number(value: Any, *, source: str, key: str) -> float:
    # YAML's true/false are Python bools, which are ints: refuse them as numbers.
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PlanError(f'{_where(source, key)} is {value!r} ({type(value).__name__}); expected a number')
    if not math.isfinite(value):
        raise PlanError(f'{_where(source, key)} is {value!r}; expected a finite number')
    return float(value)


def _mapping(value: Any, required: Mapping[str, type], optional: Mapping[str, type], *,
             source: str, key: str) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise PlanError(f'{_where(source, key or "top level")} is {type(value).__name__}; expected a mapping')
    prefix = f'{key}.' if key else ''
    unknown = sorted(set(value) - set(required) - set(optional), key=str)
    if unknown:
        raise PlanError(f'{source}: unknown key {prefix}{unknown[0]}'
                        f'{" (and " + str(unknown[1:]) + ")" if unknown[1:] else ""}; '
                        f'expected {sorted(required) + sorted(optional)}')
    missing = sorted(set(required) - set(value))
    if missing:
        raise PlanError(f'{source}: missing key {prefix}{missing[0]}'
                        f'{" (and " + str(missing[1:]) + ")" if missing[1:] else ""}')
    out: dict[str, Any] = {}
    for name, raw in value.items():
        kind = {**required, **optional}[name]
        where = f'{prefix}{name}'
        if kind is float:
            out[name] = _number(raw, source=source, key=where)
        elif not isinstance(raw, kind):
            raise PlanError(f'{source}: {where} is {raw!r} ({type(raw).__name__}); expected {kind.__name__}')
        else:
            out[name] = raw
    return out


def _segment(value: Any, *, source: str, key: str) -> Segment:
    if isinstance(value, Mapping) and 'hold_s' in value:
        return Hold(**_mapping(value, _HOLD_KEYS, {}, source=source, key=key))
    if isinstance(value, Mapping) and 'ramp_to_rad_s' in value:
        return Ramp(**_mapping(value, _RAMP_KEYS, {}, source=source, key=key))
    raise PlanError(f'{source}: {key} is {value!r}; expected a hold {{hold_s, omega_rad_s}} '
                    'or a ramp {ramp_to_rad_s, alpha_rad_s2}')


def _segment_speed(segment: Segment) -> float:
    return segment.omega_rad_s if isinstance(segment, Hold) else segment.ramp_to_rad_s


def _check_profile(profile: Sequence[Segment], *, source: str, key: str) -> None:
    if not profile:
        raise PlanError(f'{source}: {key}.profile is empty')
    omega = 0.0   # every leg starts at rest
    for j, segment in enumerate(profile):
        where = f'{key}.profile[{j}]'
        if isinstance(segment, Hold):
            if segment.hold_s < 0:
                raise PlanError(f'{source}: {where}.hold_s = {segment.hold_s:g} s; it must be >= 0')
            if abs(segment.omega_rad_s - omega) > _CONTINUITY_TOL_RAD_S:
                raise PlanError(f'{source}: {where}.omega_rad_s = {segment.omega_rad_s:g} rad/s but the table '
                                f'is at {omega:g} rad/s there; a speed change needs a ramp')
        else:
            if not segment.alpha_rad_s2 > 0:
                raise PlanError(f'{source}: {where}.alpha_rad_s2 = {segment.alpha_rad_s2:g} rad/s²; it must be > 0')
            omega = segment.ramp_to_rad_s
    if abs(omega) > _CONTINUITY_TOL_RAD_S:
        raise PlanError(f'{source}: {key}.profile ends at {omega:g} rad/s; a leg must end at rest '
                        '(add a ramp_to_rad_s: 0.0)')
    if not any(isinstance(s, Hold) and s.omega_rad_s == 0.0 and s.hold_s > 0 for s in profile):
        raise PlanError(f'{source}: {key}.profile has no static hold (hold_s > 0 at omega_rad_s: 0.0); '
                        'each leg needs one for the noise estimate')


# --------------------------------------------------------------------------- timing

def segment_timing(profile: Sequence[Segment]) -> tuple[list[float], list[float], list[float]]:
    """Per segment of a leg's profile: duration (s), speed at its start (rad/s), signed α (rad/s²)."""
    durations, starts, alphas = [], [], []
    omega = 0.0
    for segment in profile:
        starts.append(omega)
        if isinstance(segment, Hold):
            durations.append(segment.hold_s)
            alphas.append(0.0)
        else:
            delta = segment.ramp_to_rad_s - omega
            durations.append(abs(delta) / segment.alpha_rad_s2)   # t = |Δω| / α
            alphas.append(math.copysign(segment.alpha_rad_s2, delta) if delta else 0.0)
            omega = segment.ramp_to_rad_s
    return durations, starts, alphas


@dataclass(frozen=True, kw_only=True, eq=False)
class _SegmentTable:
    t_start_s: np.ndarray
    t_end_s: np.ndarray
    omega_start_rad_s: np.ndarray
    alpha_rad_s2: np.ndarray
    angle_start_rad: np.ndarray
    leg_index: np.ndarray
    segment_index: np.ndarray


def _segment_table(plan: Plan) -> _SegmentTable:
    t0, rows = 0.0, []
    angle = 0.0
    for leg_index, leg in enumerate(plan.legs):
        if leg_index > 0:
            rows.append((t0, t0 + plan.remount_s, 0.0, 0.0, angle, -1, -1))
            t0 += plan.remount_s
        for segment_index, (duration, omega0, alpha) in enumerate(zip(*segment_timing(leg.profile))):
            rows.append((t0, t0 + duration, omega0, alpha, angle, leg_index, segment_index))
            angle += omega0 * duration + 0.5 * alpha * duration ** 2   # θ = ω0 t + α t²/2
            t0 += duration
    columns = list(zip(*rows))
    return _SegmentTable(
        t_start_s=np.array(columns[0]), t_end_s=np.array(columns[1]), omega_start_rad_s=np.array(columns[2]),
        alpha_rad_s2=np.array(columns[3]), angle_start_rad=np.array(columns[4]),
        leg_index=np.array(columns[5], dtype=int), segment_index=np.array(columns[6], dtype=int))


def plan_duration_s(plan: Plan) -> float:
    """Legs plus a remount between each pair of legs."""
    return sum(leg.duration_s for leg in plan.legs) + plan.remount_s * (len(plan.legs) - 1)


def leg_start_times_s(plan: Plan) -> tuple[float, ...]:
    starts, t0 = [], 0.0
    for leg in plan.legs:
        starts.append(t0)
        t0 += leg.duration_s + plan.remount_s
    return tuple(starts)


def _locate(table: _SegmentTable, time_s: np.ndarray) -> np.ndarray:
    # Zero-length segments never own an instant: searchsorted on the end times
    # gives the first segment whose end lies after t.
    index = np.searchsorted(table.t_end_s, time_s, side='right')
    return np.clip(index, 0, len(table.t_end_s) - 1)


def setpoint_at(plan: Plan, *, time_s: float) -> Setpoint:
    """The idealised ω, α and leg at time t (the last segment's end state after the plan ends)."""
    table = _segment_table(plan)
    if time_s < 0:
        raise ValueError(f'time_s = {time_s} is before the plan starts')
    i = int(_locate(table, np.array([time_s]))[0])
    dt = min(time_s, table.t_end_s[i]) - table.t_start_s[i]
    after_end = time_s >= table.t_end_s[-1]
    alpha = 0.0 if after_end else float(table.alpha_rad_s2[i])
    return Setpoint(omega_rad_s=float(table.omega_start_rad_s[i] + table.alpha_rad_s2[i] * dt),
                    alpha_rad_s2=alpha, leg_index=int(table.leg_index[i]),
                    segment_index=int(table.segment_index[i]))


def sample_trajectory(plan: Plan, *, rate_hz: float) -> Trajectory:
    """The idealised trajectory at ``rate_hz`` from t = 0 to the end of the plan."""
    if rate_hz <= 0:
        raise ValueError('rate_hz must be > 0')
    table = _segment_table(plan)
    n = int(math.floor(plan_duration_s(plan) * rate_hz + 1e-9)) + 1
    time_s = np.arange(n) / rate_hz
    i = _locate(table, time_s)
    dt = np.minimum(time_s, table.t_end_s[i]) - table.t_start_s[i]
    alpha = table.alpha_rad_s2[i]
    return Trajectory(
        time_s=time_s,
        omega_rad_s=table.omega_start_rad_s[i] + alpha * dt,                  # ω = ω0 + α t
        alpha_rad_s2=alpha.copy(),
        angle_rad=table.angle_start_rad[i] + table.omega_start_rad_s[i] * dt + 0.5 * alpha * dt ** 2,
        leg_index=table.leg_index[i].copy())


def reference_input_mps2(plan: Plan, trajectory: Trajectory, **table_kwargs: float) -> np.ndarray:
    """Sensor-frame input a = T_leg f(ω, α) for each sample, shape (N, 3); NaN while remounting.

    ``table_kwargs`` go to kinematics.specific_force_table_frame_mps2 (tilt_rad, gravity_mps2, ...).
    """
    force = specific_force_table_frame_mps2(trajectory.omega_rad_s, trajectory.alpha_rad_s2,
                                            radius_m=plan.radius_m, table_angle_rad=trajectory.angle_rad,
                                            **table_kwargs)
    out = np.full_like(force, np.nan)
    for leg_index, leg in enumerate(plan.legs):
        mask = trajectory.leg_index == leg_index
        out[mask] = sensor_frame_input_mps2(leg.transform(), force[mask])
    return out


# --------------------------------------------------------------------------- editing and writing

def scale_holds(plan: Plan, *, factor: float, static_too: bool = True) -> Plan:
    """The same plan with every hold ``factor`` times as long (ramps are fixed by α)."""
    if factor < 0:
        raise ValueError('factor must be >= 0')

    def scaled(segment: Segment) -> Segment:
        if isinstance(segment, Hold) and (static_too or segment.omega_rad_s != 0.0):
            return replace(segment, hold_s=segment.hold_s * factor)
        return segment

    legs = tuple(replace(leg, profile=tuple(scaled(s) for s in leg.profile)) for leg in plan.legs)
    return replace(plan, legs=legs)


def with_extra_leg(plan: Plan, *, leg: Leg) -> Plan:
    return replace(plan, legs=plan.legs + (leg,))


def plan_to_mapping(plan: Plan) -> dict[str, Any]:
    """The YAML document of a plan (load_plan reads it back to an equal Plan)."""
    def segment(s: Segment) -> dict[str, float]:
        if isinstance(s, Hold):
            return {'hold_s': s.hold_s, 'omega_rad_s': s.omega_rad_s}
        return {'ramp_to_rad_s': s.ramp_to_rad_s, 'alpha_rad_s2': s.alpha_rad_s2}

    return {
        'name': plan.name, 'description': plan.description, 'radius_m': plan.radius_m,
        'remount_s': plan.remount_s,
        **({'single_axis': plan.single_axis} if plan.single_axis else {}),
        'legs': [{'name': leg.name,
                  'mounting': {'phi_deg': leg.mounting.phi_deg, 'psi_deg': leg.mounting.psi_deg,
                               'theta_deg': leg.mounting.theta_deg},
                  **({'sensor_turned_180': True} if leg.sensor_turned_180 else {}),
                  'profile': [segment(s) for s in leg.profile]} for leg in plan.legs],
    }


def dump_plan(plan: Plan, path: str | Path) -> None:
    Path(path).write_text(yaml.safe_dump(plan_to_mapping(plan), sort_keys=False, default_flow_style=None))
