"""The rig's own parameters around the sensor's 12: their Jacobians in the measurement model.

The sensor sees the true specific force, which differs from the reference the cell computes,
a_ref = T (α r, ω² r, g) (core.reference, core.kinematics), by the rig's errors ρ:

    z = M (a_ref + Σ_j (∂a/∂ρ_j) ρ_j) − β + v  ≈  H(a_ref) x + J ρ + v,   J = ∂a/∂ρ

linearised through M ≈ I (M − I is ~1e-3 and ρ's effect ~1e-3 of a: the dropped term is ~1e-6 of a,
far below the noise). Frames and signs as docs/rig_imperfections.md: table axis 1 tangential, 2 the
inward normal, 3 up; T maps table to sensor components; the nominal point is p = (0, −r, 0).

Per pair the table-frame input is recovered from the reference itself, f = Tᵀ a_ref = (α r, ω² r, g),
so α = f₁ / r and ω² = f₂ / r are exactly the values the reference model used (its windowed fit).

Columns (each a (3,) sensor-frame vector per pair; ``RIG_TERMS`` order):

- ``radius_error_m`` δr: p = (0, −(r + δr), 0) gives f = (α (r + δr), ω² (r + δr), g), so ∂a/∂δr = T (α, ω², 0).
- ``lever_arm_<i><c>_m``: component c (sensor frame) of axis i's proof-mass position l_i. With d = Tᵀ l_i
  the rigid-body term adds K d, K = [[−ω², −α, 0], [α, −ω², 0], [0, 0, 0]] (α × d + ω × (ω × d)), to
  axis i only (the size effect): ∂z_i/∂l_i = row i of T K Tᵀ, zero in the other rows.
- ``time_offset_s`` τ: the sample is taken at stamp + τ, so a = a_ref(t + τ) ≈ a_ref + ȧ_ref τ.
  ȧ_ref is the central difference of a_ref over the pairs' stamps within one leg (np.gradient; a gap
  longer than 1.5 sample periods starts a new stretch). τ is the offset at the run's first pair.
  Linearised once, about τ = 0, this underestimates τ: the reference is the encoder's ±w fit, which
  smooths each corner of the speed profile (a step of α, of the tangential input α r) that the sensor
  sees sharp, so the step's shift by τ correlates with the fitted ȧ_ref less than ȧ_ref with itself
  (noiseless simulation, τ = 5 ms, w = 20 ms: −32 % on rig_fast at 819.2 Hz, −8 % at 200 Hz, −7 % on
  the four-leg default). The estimate is therefore iterated (``retimed_reference``, core.calibration):
  the reference is re-read at each pair's estimated true time, interpolated along its own series, and
  the offset left is estimated again about the new point. At the fixed point the fit's smoothing error
  sits symmetric about the corner as the sensor saw it and no longer pulls τ.
- ``clock_error_ppm`` δ: a crystal fast by δ·1e-6 takes sample k at k / (f_s (1 + δ)) + τ ≈ s (1 − δ) + τ
  for a stamp s = k / f_s, so the true time minus the stamp drifts by −δ·1e-6 (s − s₀):
  ∂a/∂δ = −1e-6 (s − s₀) ȧ_ref (s₀ the first pair's stamp; docs/rig_imperfections.md).
- ``block_angle_<k>_rad``: the block turned by δ about its own axes, T_true = R_err T with
  R_err ≈ I − [δ]×, so a = a_ref + a_ref × δ: ∂a/∂δ_k = a_ref × e_k. A sensor placed in the block
  turned 180° about the block's normal (its z axis), C = diag(−1, −1, 1), sees C R_err Cᵀ: δ' = C δ,
  so on such a leg the x and y columns change sign. That is what separates them from the sensor's
  misalignment (which stays with the sensor); δ_z stays exactly a misalignment.
- ``tilt_<x|y>_rad`` t: the spin axis tilted by λ towards azimuth ψ_t, t = λ (cos ψ_t, sin ψ_t) in the
  frame of the table's angle at the run's first pair. Gravity in the table frame is then
  g (sin λ cos(θ − ψ_t), −sin λ sin(θ − ψ_t), cos λ) ≈ g (t_x cos θ + t_y sin θ, −t_x sin θ + t_y cos θ, 1),
  θ the table's angle since the first pair: ∂a/∂t_x = g T (cos θ, −sin θ, 0), ∂a/∂t_y = g T (sin θ, cos θ, 0).
  θ is the integral of the table's speed over the pairs (ExtendedSums: |ω| from the reference, its
  sign from the integral of α within the leg, the table at rest between legs); at rest the tilt is a
  bias, turning it is a once-per-revolution signal, so the speed separates it.
- ``gravity_mps2`` δg: ∂a/∂g = T e₃ (no tilt).
- ``encoder_rate``: an encoder whose angle scale is off by ε reports ω/(1 + ε), α/(1 + ε); the true
  input is (α (1 + ε) r, ω² (1 + ε)² r, g): ∂a/∂ε = T (α r, 2 ω² r, 0).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
import scipy.linalg

from calib_rig.core.error_model import measurement_matrices
from calib_rig.core.errors import ParameterFileError
from calib_rig.core.estimator import saturated_readings
from calib_rig.core.observability import ObservabilityReport, analyse_information, information_rank
from calib_rig.core.parameters import N_PARAMETERS, PARAMETER_INDEX, PARAMETER_NAMES, PARAMETER_UNITS, nominal_state
from calib_rig.core.plan import Plan
from calib_rig.core.yaml_files import load_yaml_file, parse_yaml_text

AXES = ('x', 'y', 'z')
LEVER_ARM_TERMS: tuple[str, ...] = tuple(f'lever_arm_{i}{c}_m' for i in AXES for c in AXES)
BLOCK_ANGLE_TERMS: tuple[str, ...] = tuple(f'block_angle_{k}_rad' for k in AXES)
TILT_TERMS: tuple[str, ...] = ('tilt_x_rad', 'tilt_y_rad')
# The terms that say when a sample was taken; the reference is re-read at their estimate (module doc).
TIMING_TERMS: tuple[str, ...] = ('time_offset_s', 'clock_error_ppm')
RIG_TERMS: tuple[str, ...] = ('radius_error_m', *LEVER_ARM_TERMS, 'time_offset_s', 'clock_error_ppm',
                              *BLOCK_ANGLE_TERMS, *TILT_TERMS, 'gravity_mps2', 'encoder_rate')
RIG_INDEX: dict[str, int] = {name: k for k, name in enumerate(RIG_TERMS)}
RIG_UNITS: dict[str, str] = {name: ('m' if name.endswith('_m') else 's' if name.endswith('_s') else
                                    'ppm' if name.endswith('_ppm') else 'rad' if name.endswith('_rad') else
                                    'm/s^2' if name.endswith('_mps2') else '1') for name in RIG_TERMS}
N_RIG_TERMS = len(RIG_TERMS)
# The sensor placed in the block turned 180° about the block's normal (z).
TURNED_180 = np.diag([-1.0, -1.0, 1.0])
# A stamp step longer than this many median periods breaks the stretch ȧ_ref is differenced over.
_GAP_PERIODS = 1.5


def reference_rate_mps3(stamp_s: npt.ArrayLike, reference_mps2: npt.ArrayLike,
                        leg_index: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """ȧ_ref per pair: np.gradient over the stamps within each unbroken stretch of one leg; 0 if alone."""
    t = np.asarray(stamp_s, dtype=float)
    a = np.asarray(reference_mps2, dtype=float).reshape(-1, 3)
    legs = np.asarray(leg_index)
    out = np.zeros_like(a)
    if len(t) < 2:
        return out
    for lo, hi in _stretches(t, legs):
        if hi - lo >= 2:
            out[lo:hi] = np.gradient(a[lo:hi], t[lo:hi], axis=0)
    return out


def _stretches(times: npt.NDArray[Any], leg_index: npt.ArrayLike) -> list[tuple[int, int]]:
    """[lo, hi) of each unbroken stretch of ≥ 2 stamps: a new leg, a gap over 1.5 median periods or a
    stamp not after the last starts one (``times`` in any unit)."""
    dt = np.diff(times)
    period = float(np.median(dt))
    breaks = np.flatnonzero((np.diff(np.asarray(leg_index)) != 0) | (dt > _GAP_PERIODS * period) | (dt <= 0)) + 1
    return list(zip(np.r_[0, breaks].tolist(), np.r_[breaks, len(times)].tolist()))


def true_minus_stamp_s(stamp_ns: npt.ArrayLike, *, first_stamp_ns: int,
                       timing: Mapping[str, float]) -> npt.NDArray[np.float64]:
    """When each pair's sample was taken, relative to its stamp: τ − δ·1e-6 (s − s₀) (module doc)."""
    elapsed_s = ((np.asarray(stamp_ns, dtype=np.int64) - int(first_stamp_ns)) * 1e-9).astype(np.float64)
    return timing.get('time_offset_s', 0.0) - 1e-6 * timing.get('clock_error_ppm', 0.0) * elapsed_s


def retimed_reference(stamp_ns: npt.NDArray[np.int64], series: npt.NDArray[np.float64],
                      leg_index: npt.NDArray[np.int64], *, rows: slice,
                      shift_s: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """``series`` (N, k) read at stamp + ``shift_s`` for the pairs ``rows``, linearly interpolated along the
    unbroken stretch each pair belongs to (as ``reference_rate_mps3`` cuts them), held at a stretch's ends.

    The pairs around ``rows`` are context only: a shift reaches into the neighbours of a piece. Each value
    is v_j + f (v_j+1 − v_j) with f from whole-nanosecond stamp differences, so a piece read with any
    context gives the numbers the whole series gives.
    """
    stamps = np.asarray(stamp_ns, dtype=np.int64)
    values = np.asarray(series, dtype=float).reshape(len(stamps), -1)
    out = values[rows].copy()
    if len(stamps) < 2:
        return out
    row_lo, row_hi, _ = rows.indices(len(stamps))
    shift = np.asarray(shift_s, dtype=float).reshape(-1)
    for lo, hi in _stretches(stamps, leg_index):
        a, b = max(lo, row_lo), min(hi, row_hi)
        if a >= b or hi - lo < 2:
            continue
        own = stamps[lo:hi]
        # j: the last stamp of the stretch at or before the target (the stretch's first/last interval at its ends)
        target_ns = stamps[a:b] + np.floor(shift[a - row_lo:b - row_lo] * 1e9).astype(np.int64)
        j = np.clip(np.searchsorted(own, target_ns, side='right') - 1, 0, hi - lo - 2)
        frac = ((stamps[a:b] - own[j]) * 1e-9 + shift[a - row_lo:b - row_lo]) / ((own[j + 1] - own[j]) * 1e-9)
        frac = np.clip(frac, 0.0, 1.0)[:, None]
        v = values[lo:hi]
        out[a - row_lo:b - row_lo] = v[j] + frac * (v[j + 1] - v[j])
    return out


def rig_jacobians(*, reference_mps2: npt.ArrayLike, transforms: npt.ArrayLike, radius_m: float,
                  reference_rate_mps3: npt.ArrayLike, elapsed_s: npt.ArrayLike,
                  turned: npt.ArrayLike | None = None,
                  table_angle_rad: npt.ArrayLike | None = None) -> npt.NDArray[np.float64]:
    """J = ∂a/∂ρ for every pair, shape (N, 3, N_RIG_TERMS), columns in RIG_TERMS order (module doc).

    ``transforms`` (N, 3, 3): each pair's T; ``elapsed_s``: stamp − the first pair's stamp;
    ``turned`` (N,) bool: the pair's leg has the sensor turned 180° in the block;
    ``table_angle_rad`` (N,): the table's angle since the first pair (the tilt's columns; 0 if not given).
    """
    a = np.asarray(reference_mps2, dtype=float).reshape(-1, 3)
    t_mat = np.asarray(transforms, dtype=float).reshape(-1, 3, 3)
    a_dot = np.asarray(reference_rate_mps3, dtype=float).reshape(-1, 3)
    elapsed = np.asarray(elapsed_s, dtype=float).reshape(-1)
    n = len(a)
    f = np.einsum('nji,nj->ni', t_mat, a)                       # f = Tᵀ a = (α r, ω² r, g)
    alpha = f[:, 0] / radius_m
    omega_sq = f[:, 1] / radius_m
    j = np.zeros((n, 3, N_RIG_TERMS))
    zero = np.zeros(n)

    def sensor(table: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        out: npt.NDArray[np.float64] = np.einsum('nij,nj->ni', t_mat, table)   # T v
        return out

    j[:, :, RIG_INDEX['radius_error_m']] = sensor(np.stack([alpha, omega_sq, zero], axis=1))
    k_mat = np.zeros((n, 3, 3))                                 # K of the module doc
    k_mat[:, 0, 0], k_mat[:, 0, 1] = -omega_sq, -alpha
    k_mat[:, 1, 0], k_mat[:, 1, 1] = alpha, -omega_sq
    tkt = t_mat @ k_mat @ t_mat.transpose(0, 2, 1)              # T K Tᵀ: sensor-frame lever arm → input
    for i, axis in enumerate(AXES):
        for c, comp in enumerate(AXES):
            j[:, i, RIG_INDEX[f'lever_arm_{axis}{comp}_m']] = tkt[:, i, c]
    j[:, :, RIG_INDEX['time_offset_s']] = a_dot
    j[:, :, RIG_INDEX['clock_error_ppm']] = -1e-6 * elapsed[:, None] * a_dot
    sign = np.ones((n, 3))
    if turned is not None:
        flags = np.asarray(turned, dtype=bool).reshape(-1)
        sign[flags] = np.diag(TURNED_180)
    for k, name in enumerate(BLOCK_ANGLE_TERMS):
        e_k = np.zeros(3)
        e_k[k] = 1.0
        j[:, :, RIG_INDEX[name]] = np.cross(a, e_k) * sign[:, k:k + 1]   # a × (C e_k)
    theta = np.zeros(n) if table_angle_rad is None else np.asarray(table_angle_rad, dtype=float).reshape(-1)
    cos, sin = np.cos(theta), np.sin(theta)
    g = f[:, 2]
    j[:, :, RIG_INDEX['tilt_x_rad']] = sensor(np.stack([g * cos, -g * sin, zero], axis=1))
    j[:, :, RIG_INDEX['tilt_y_rad']] = sensor(np.stack([g * sin, g * cos, zero], axis=1))
    j[:, :, RIG_INDEX['gravity_mps2']] = t_mat[:, :, 2]                       # T e₃
    j[:, :, RIG_INDEX['encoder_rate']] = sensor(np.stack([f[:, 0], 2.0 * f[:, 1], zero], axis=1))
    return j


def leg_transforms(transforms: Sequence[npt.NDArray[np.float64]],
                   leg_index: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """(N, 3, 3): each pair's leg transform."""
    stack = np.asarray(transforms, dtype=float).reshape(-1, 3, 3)
    out: npt.NDArray[np.float64] = stack[np.asarray(leg_index, dtype=int)]
    return out


# --------------------------------------------------------------------------- the rig file

# Tolerance keys of the rig file → the terms they state (one half-width for a group of terms).
TOLERANCE_TERMS: dict[str, tuple[str, ...]] = {
    'radius_error_m': ('radius_error_m',),
    'lever_arm_m': LEVER_ARM_TERMS,
    'time_offset_s': ('time_offset_s',),
    'clock_error_ppm': ('clock_error_ppm',),
    'block_angle_rad': BLOCK_ANGLE_TERMS,
    'tilt_rad': TILT_TERMS,
    'encoder_rate': ('encoder_rate',),
}
# Terms never tried as estimated states. g: with the radius free the data fix only ratios of lengths
# to g (M, r, l all scale with g). The encoder's scale error ε: on the centripetal input it is a
# radius error 2εr, on the tangential one εr, so only the weak α r excitation could tell them apart.
ALWAYS_TYPE_B = ('gravity_mps2', 'encoder_rate')
# The order candidates are tried in: the terms that act on every axis first (the radius, the timing,
# the block), then the per-axis lever arms, so a lever arm never takes the place of a common term.
TRY_ORDER: tuple[str, ...] = ('radius_error_m', 'time_offset_s', 'clock_error_ppm', *TILT_TERMS,
                              *BLOCK_ANGLE_TERMS, *LEVER_ARM_TERMS)
DEFAULT_RIG_DESCRIPTION = Path(__file__).resolve().parents[2] / 'config' / 'rig' / 'cell_rig.yaml'
SQRT3 = math.sqrt(3.0)


@dataclass(frozen=True, kw_only=True)
class RigDescription:
    """What the cell knows of its rig (config/rig/cell_rig.yaml): a tolerance per rig term.

    Each tolerance is the half-width a of a rectangular distribution (GUM 4.3.7), standard
    uncertainty u = a/√3. It is the prior σ of a term the run's data determine and the type-B
    standard uncertainty of one they do not. g's standard uncertainty is the site's (core.site).
    """

    half_width: Mapping[str, float]           # term name (RIG_TERMS but gravity) → a
    source: str = '<memory>'

    def standard_uncertainty(self, name: str) -> float:
        return self.half_width[name] / SQRT3


def rig_description_from_mapping(document: Any, *, source: str) -> RigDescription:
    """The rig file; ParameterFileError with one line naming the file and the key on anything wrong."""
    if not isinstance(document, Mapping):
        raise ParameterFileError(f'{source}: the rig file must be a mapping with a tolerances section')
    unknown = sorted(set(document) - {'description', 'tolerances'}, key=str)
    if unknown:
        raise ParameterFileError(f'{source}: unknown key {unknown[0]}; expected [description, tolerances]')
    tolerances = document.get('tolerances')
    if not isinstance(tolerances, Mapping):
        raise ParameterFileError(f'{source}: tolerances must be a mapping of {sorted(TOLERANCE_TERMS)}')
    unknown = sorted(set(tolerances) - set(TOLERANCE_TERMS), key=str)
    if unknown:
        raise ParameterFileError(f'{source}: unknown key tolerances.{unknown[0]}; expected {sorted(TOLERANCE_TERMS)}')
    missing = sorted(set(TOLERANCE_TERMS) - set(tolerances))
    if missing:
        raise ParameterFileError(f'{source}: missing key tolerances.{missing[0]} (a rig term without a tolerance '
                                 'would be fixed at zero)')
    half_width: dict[str, float] = {}
    for key, terms in TOLERANCE_TERMS.items():
        value = tolerances[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ParameterFileError(f'{source}: tolerances.{key} is {value!r}; expected a finite number')
        if value <= 0:
            raise ParameterFileError(f'{source}: tolerances.{key} is {value!r}; a half-width must be > 0 '
                                     '(nothing is known exactly)')
        for term in terms:
            half_width[term] = float(value)
    return RigDescription(half_width=half_width, source=source)


def load_rig_description(path: str | Path = DEFAULT_RIG_DESCRIPTION) -> RigDescription:
    path = Path(path)
    return rig_description_from_mapping(load_yaml_file(path, what='rig file'), source=str(path))


def parse_rig_description(text: str, *, source: str) -> RigDescription:
    return rig_description_from_mapping(parse_yaml_text(text, source=source, what='rig file'), source=source)


# --------------------------------------------------------------------------- the extended estimate

N_COLUMNS = N_PARAMETERS + N_RIG_TERMS          # [H | J]: the sensor's 12, then RIG_TERMS
COLUMN_NAMES: tuple[str, ...] = (*PARAMETER_NAMES, *RIG_TERMS)
COLUMN_UNITS: dict[str, str] = {**PARAMETER_UNITS, **RIG_UNITS}


class InformationSums(Protocol):
    """What the extended estimate reads of a block's sums: ExtendedSums, or its totals saved after a run."""

    @property
    def gram(self) -> npt.NDArray[np.float64]: ...       # Σ AᵀR⁻¹A, (N_COLUMNS, N_COLUMNS)

    @property
    def moment(self) -> npt.NDArray[np.float64]: ...     # Σ AᵀR⁻¹(z − H x0), (N_COLUMNS,)

    @property
    def residual_sq(self) -> float: ...                  # Σ (z − H x0)ᵀ R⁻¹ (z − H x0)

    @property
    def n_used(self) -> int: ...


@dataclass(frozen=True, kw_only=True, eq=False)
class SumTotals:
    """An ExtendedSums' totals, without the pairs' bookkeeping: what a finished block leaves behind."""

    gram: npt.NDArray[np.float64]
    moment: npt.NDArray[np.float64]
    residual_sq: float
    n_used: int


class ExtendedSums:
    """Σ Aᵀ R⁻¹ A and Σ Aᵀ R⁻¹ (z − H x0) over the pairs, A = [H | J] (all N_COLUMNS columns).

    Fed piece by piece (core.calibration's chunks); the selection of what is estimated and what is
    type-B happens afterwards on these sums, so it costs no second pass over the data.
    """

    def __init__(self, *, plan: Plan, noise_sigma_mps2: npt.ArrayLike, sensor_range_mps2: float | None = None) -> None:
        self._settings = (plan, noise_sigma_mps2, sensor_range_mps2)
        self.radius_m = plan.radius_m
        self.transforms = np.array([leg.transform() for leg in plan.legs])
        self.turned = np.array([leg.sensor_turned_180 for leg in plan.legs], dtype=bool)   # plan's two-way placement
        self.weight = 1.0 / np.broadcast_to(np.asarray(noise_sigma_mps2, dtype=float), (3,))   # R^{-1/2}
        self.sensor_range_mps2 = sensor_range_mps2
        self.gram = np.zeros((N_COLUMNS, N_COLUMNS))
        self.moment = np.zeros(N_COLUMNS)
        self.residual_sq = 0.0
        self.n_used = 0
        self.first_stamp_ns: int | None = None
        self._tail: tuple[npt.NDArray[np.int64], npt.NDArray[np.float64], npt.NDArray[np.int64]] | None = None
        # The table's angle since the first pair, carried from piece to piece (module doc, tilt):
        # (stamp ns, signed ω, leg, ∫α within the leg, θ) of the last pair seen.
        self._spin: tuple[int, float, int, float, float] | None = None

    def totals(self) -> SumTotals:
        return SumTotals(gram=self.gram.copy(), moment=self.moment.copy(), residual_sq=self.residual_sq,
                         n_used=self.n_used)

    def empty_like(self) -> ExtendedSums:
        """Sums of no pairs yet, for the same plan, noise and range (another pass over the pairs)."""
        plan, noise_sigma_mps2, sensor_range_mps2 = self._settings
        return ExtendedSums(plan=plan, noise_sigma_mps2=noise_sigma_mps2, sensor_range_mps2=sensor_range_mps2)

    def _table_angle_rad(self, stamp_ns: npt.NDArray[np.int64], reference_mps2: npt.NDArray[np.float64],
                         table_omega_rad_s: npt.NDArray[np.float64],
                         leg_index: npt.NDArray[np.int64]) -> npt.NDArray[np.float64]:
        """θ per pair: the trapezoid integral of the signed speed; the sign of |ω| is that of ∫α dt in the leg."""
        legs = np.asarray(leg_index, dtype=int)
        t_mat = self.transforms[legs]
        alpha = np.einsum('nji,nj->ni', t_mat, reference_mps2)[:, 0] / self.radius_m   # f₁ = α r
        t = np.asarray(stamp_ns, dtype=np.int64)
        last_t, last_w, last_leg, last_int, last_theta = self._spin or (int(t[0]), 0.0, int(legs[0]), 0.0, 0.0)
        dt = np.diff(np.r_[last_t, t]) * 1e-9
        new_leg = legs != np.r_[last_leg, legs[:-1]]
        # ∫α dt, restarting at 0 where a leg starts (the table is at rest between legs).
        increments = alpha * dt
        increments[new_leg] = 0.0
        total = np.cumsum(increments)
        starts = np.flatnonzero(new_leg)
        base = np.full(len(t), last_int)
        for k, start in enumerate(starts):
            end = starts[k + 1] if k + 1 < len(starts) else len(t)
            base[start:end] = -total[start]
        integral = base + total
        omega = np.abs(np.asarray(table_omega_rad_s, dtype=float)) * np.sign(integral)
        theta = last_theta + np.cumsum(0.5 * (np.r_[last_w, omega[:-1]] + omega) * dt)
        self._spin = (int(t[-1]), float(omega[-1]), int(legs[-1]), float(integral[-1]), float(theta[-1]))
        out: npt.NDArray[np.float64] = theta
        return out

    def add(self, *, stamp_ns: npt.NDArray[np.int64], measured_mps2: npt.NDArray[np.float64],
            reference_mps2: npt.NDArray[np.float64], leg_index: npt.NDArray[np.int64],
            table_omega_rad_s: npt.NDArray[np.float64]) -> None:
        """One piece of pairs, in time order; ``table_omega_rad_s`` the table's |ω| (for its angle, the tilt)."""
        if not len(stamp_ns):
            return
        if self.first_stamp_ns is None:
            self.first_stamp_ns = int(stamp_ns[0])
        theta = self._table_angle_rad(stamp_ns, reference_mps2, table_omega_rad_s, leg_index)
        # ȧ at a piece's first pair is the central difference across the cut (with the previous piece's last).
        if self._tail is not None:
            s_all = np.r_[self._tail[0], stamp_ns]
            a_all = np.vstack([self._tail[1], reference_mps2])
            l_all = np.r_[self._tail[2], leg_index]
        else:
            s_all, a_all, l_all = stamp_ns, reference_mps2, leg_index
        elapsed_all = (s_all - self.first_stamp_ns) * 1e-9
        rate_all = reference_rate_mps3(elapsed_all, a_all, l_all)
        skip = 0 if self._tail is None else 1
        rate = rate_all[skip:]
        self._tail = (stamp_ns[-1:], reference_mps2[-1:], leg_index[-1:])
        # The last pair of a piece is differenced one-sided; the next piece does not revisit it (1 pair in
        # CHUNK_PAIRS, and a one-sided difference of a smooth fit is still ȧ to O(Δt)). The live node and
        # the replay cut at the same places, so they still compute the same numbers.
        used = ~saturated_readings(measured_mps2, sensor_range_mps2=self.sensor_range_mps2)
        legs = np.asarray(leg_index, dtype=int)[used]
        a = reference_mps2[used]
        j = rig_jacobians(reference_mps2=a, transforms=self.transforms[legs], radius_m=self.radius_m,
                          reference_rate_mps3=rate[used], elapsed_s=elapsed_all[skip:][used],
                          turned=self.turned[legs], table_angle_rad=theta[used])
        h = measurement_matrices(a)
        rows = (np.concatenate([h, j], axis=2) * self.weight[None, :, None]).reshape(-1, N_COLUMNS)
        r = ((measured_mps2[used] - h @ nominal_state()) * self.weight[None, :]).reshape(-1)   # R^{-1/2}(z − H x0)
        self.gram += rows.T @ rows
        self.moment += rows.T @ r
        self.residual_sq += float(r @ r)
        self.n_used += int(np.count_nonzero(used))


@dataclass(frozen=True, kw_only=True)
class BudgetTerm:
    """One type-B input quantity of the budget (GUM 4.3)."""

    name: str
    standard_uncertainty: float       # u_j
    distribution: str                 # 'rectangular' (u = a/√3) or 'normal' (the site's stated u)
    half_width: float | None          # a, for a rectangular one
    why: str                          # why it is type-B: not determined by this run, or never determinable


@dataclass(frozen=True, kw_only=True, eq=False)
class ExtendedEstimate:
    """The sensor's 12 and the rig terms the data determine, the budget of the rest."""

    names: tuple[str, ...]                          # the estimated state: the 12, then the estimated rig terms
    state: npt.NDArray[np.float64]                  # x (sensor at nominal + δ; rig terms about 0)
    covariance: npt.NDArray[np.float64]             # posterior of the estimated state
    prior_covariance: npt.NDArray[np.float64]
    information_matrix: npt.NDArray[np.float64]     # data only, estimated state
    observability: ObservabilityReport              # over the estimated state
    type_b: tuple[BudgetTerm, ...]
    sensitivity: npt.NDArray[np.float64]            # (len(names), len(type_b)): ∂x̂/∂ρ_j = P Aᵀ R⁻¹ J_j
    tried: tuple[tuple[str, bool], ...]             # each candidate rig term, in the order tried, and kept?
    separable: dict[str, bool]                      # each rig term: its column independent of the 12's (rank 13)?
    n_used: int
    residual_chi2: float
    rig_shift: dict[str, float] = field(default_factory=dict)   # the point the reference was re-read about
    timing_passes: int = 1                                       # passes over the pairs (core.calibration)

    def timing(self) -> dict[str, float]:
        """The estimated ``TIMING_TERMS`` (the true time of a pair: stamp + τ − δ·1e-6 (s − s₀))."""
        return {name: float(self.state[self.names.index(name)]) for name in TIMING_TERMS if name in self.names}

    def timing_step(self) -> float:
        """The largest change of a timing term against the point the sums were taken about, in its σ."""
        sigma = self.statistical_sigma
        return max((abs(value - self.rig_shift.get(name, 0.0)) / float(sigma[self.names.index(name)])
                    for name, value in self.timing().items()), default=0.0)

    @property
    def sensor_state(self) -> npt.NDArray[np.float64]:
        return self.state[:N_PARAMETERS].copy()

    @property
    def sensor_covariance(self) -> npt.NDArray[np.float64]:
        """Marginal over the rig terms: the 12×12 block of the extended posterior."""
        return self.covariance[:N_PARAMETERS, :N_PARAMETERS].copy()

    @property
    def statistical_sigma(self) -> npt.NDArray[np.float64]:
        return np.sqrt(np.diag(self.covariance))

    @property
    def type_b_contributions(self) -> npt.NDArray[np.float64]:
        """|c_ij| u_j per estimated parameter and type-B term, (len(names), len(type_b))."""
        u = np.array([t.standard_uncertainty for t in self.type_b])
        out: npt.NDArray[np.float64] = np.abs(self.sensitivity) * u[None, :]
        return out

    @property
    def combined_sigma(self) -> npt.NDArray[np.float64]:
        """u_c = √(u_A² + Σ_j (c_ij u_j)²), GUM eq. 10 with uncorrelated inputs."""
        out: npt.NDArray[np.float64] = np.sqrt(self.statistical_sigma ** 2
                                               + np.sum(self.type_b_contributions ** 2, axis=1))
        return out

    @property
    def estimated_rig_terms(self) -> tuple[str, ...]:
        return self.names[N_PARAMETERS:]

    @property
    def determined(self) -> dict[str, bool]:
        return self.observability.determined


def _type_b_term(name: str, *, rig: RigDescription, gravity_uncertainty_mps2: float, why: str) -> BudgetTerm:
    if name == 'gravity_mps2':
        return BudgetTerm(name=name, standard_uncertainty=gravity_uncertainty_mps2, distribution='normal',
                          half_width=None, why=why)
    return BudgetTerm(name=name, standard_uncertainty=rig.standard_uncertainty(name), distribution='rectangular',
                      half_width=rig.half_width[name], why=why)


def _prior_sigma(name: str, *, rig: RigDescription, sensor_prior: npt.NDArray[np.float64]) -> float:
    if name in PARAMETER_INDEX:
        return float(sensor_prior[PARAMETER_INDEX[name]])
    return rig.standard_uncertainty(name)


def _solve(sums: InformationSums, state_names: Sequence[str], *, prior_sigma: Sequence[float],
           prior_mean: Sequence[float] | None = None
           ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64],
                      npt.NDArray[np.float64]]:
    """(δx, P, Λ_data, P0) of the estimated state: Λ = P0⁻¹ + Σ AᵀR⁻¹A, δx = Λ⁻¹ (Σ AᵀR⁻¹(z − H x0) + P0⁻¹ m0).

    ``prior_mean`` m0: the prior's centre relative to x0 (0 unless the data were re-read about a shifted point).
    """
    idx = [COLUMN_NAMES.index(n) for n in state_names]
    lam_data = sums.gram[np.ix_(idx, idx)]
    p0 = np.diag(np.asarray(prior_sigma, dtype=float) ** 2)
    lam = lam_data + np.diag(1.0 / np.diag(p0))
    scale = 1.0 / np.sqrt(np.diag(lam))                         # Jacobi scaling: units differ by ~10⁶
    factor = scipy.linalg.cho_factor(lam * scale[:, None] * scale[None, :])
    rhs = sums.moment[idx] if prior_mean is None else sums.moment[idx] + np.asarray(prior_mean) / np.diag(p0)
    dx = scale * scipy.linalg.cho_solve(factor, scale * rhs)
    p = scipy.linalg.cho_solve(factor, np.eye(len(idx))) * scale[:, None] * scale[None, :]
    return dx, 0.5 * (p + p.T), lam_data, p0


def estimate_extended(sums: InformationSums, *, rig: RigDescription, gravity_uncertainty_mps2: float,
                      sensor_prior_sigma: npt.ArrayLike,
                      rig_shift: Mapping[str, float] | None = None) -> ExtendedEstimate:
    """Which rig terms this run determines, the estimate of the extended state, and the type-B rest.

    Every rig term the plan's data can separate from the 12 (``separable_terms``) is estimated with
    them, its tolerance's standard uncertainty as its prior: that is the same knowledge a type-B term
    carries, and what the data add to it is used, so the 12's marginal σ is never larger than the
    type-B budget would make it (a term the run informs little stays near its prior and carries its
    uncertainty into the 12's σ). Candidates are tried one at a time in TRY_ORDER (radius, time
    offset, clock, tilt, block angles, lever arms); a separable term is left out only if with it a sensor
    parameter that was determined (core.observability: σ 10× below its prior) no longer is. A term
    the data cannot separate at all is never estimated from its prior's echo: it is a type-B term with
    its tolerance, as are g and the encoder's scale (ALWAYS_TYPE_B). None is silently fixed at zero,
    and a plan that leaves some of the 12 undetermined (one mounting) still gets the rig terms it
    separates. ``determined`` says which estimated rig terms the data fix 10× better than their prior.

    ``rig_shift``: the point the sums were taken about when the reference was re-read at shifted times
    (``TIMING_TERMS``, core.calibration): the estimate is that shift plus what these sums add, and the
    prior (centred at 0 for the total) is centred at −shift for what they add.
    """
    shift = dict(rig_shift or {})
    if gravity_uncertainty_mps2 < 0 or not math.isfinite(gravity_uncertainty_mps2):
        raise ValueError(f'gravity uncertainty must be finite and >= 0, got {gravity_uncertainty_mps2!r}')
    sensor_prior = np.asarray(sensor_prior_sigma, dtype=float)
    separable = separable_terms(sums)
    names: list[str] = list(PARAMETER_NAMES)
    tried: list[tuple[str, bool]] = []
    dropped: list[str] = []

    def determined_of(state: list[str]) -> dict[str, bool]:
        prior = [_prior_sigma(n, rig=rig, sensor_prior=sensor_prior) for n in state]
        _, _, lam_data, p0 = _solve(sums, state, prior_sigma=prior)
        return analyse_information(lam_data, prior_covariance=p0, names=state, units=COLUMN_UNITS).determined

    determined = determined_of(names)
    for term in TRY_ORDER:
        keep = separable[term]
        if keep:
            trial = [*names, term]
            with_term = determined_of(trial)
            keep = all(with_term[n] for n in PARAMETER_NAMES if determined[n])
        tried.append((term, keep))
        if keep:
            names, determined = trial, with_term
        else:
            dropped.append(term)
    prior = [_prior_sigma(n, rig=rig, sensor_prior=sensor_prior) for n in names]
    shifted = [shift.get(n, 0.0) for n in names]
    dx, p, lam_data, p0 = _solve(sums, names, prior_sigma=prior, prior_mean=[-v for v in shifted] if shift else None)
    report = analyse_information(lam_data, prior_covariance=p0, names=names, units=COLUMN_UNITS)
    x0 = np.r_[nominal_state(), np.zeros(len(names) - N_PARAMETERS)] + shifted
    type_b = tuple(
        [_type_b_term(t, rig=rig, gravity_uncertainty_mps2=gravity_uncertainty_mps2,
                      why=('separable from the sensor parameters, but estimating it would leave a sensor '
                           'parameter undetermined: its tolerance' if separable[t] else
                           'looks exactly like the sensor parameters in this plan (no amount of its data '
                           'separates it): its tolerance'))
         for t in dropped]
        + [_type_b_term(t, rig=rig, gravity_uncertainty_mps2=gravity_uncertainty_mps2,
                        why='no data of this model separate it: ' + ('the site\'s stated uncertainty'
                                                                       if t == 'gravity_mps2' else 'its tolerance'))
           for t in ALWAYS_TYPE_B])
    idx = [COLUMN_NAMES.index(n) for n in names]
    b_idx = [COLUMN_NAMES.index(t.name) for t in type_b]
    sensitivity = p @ sums.gram[np.ix_(idx, b_idx)]            # c = ∂x̂/∂ρ = P Aᵀ R⁻¹ J
    # χ² at the solution: Σ r² − 2 δxᵀ η + δxᵀ Λ_data δx (the prior rows left out).
    eta = sums.moment[idx]
    chi2 = float(sums.residual_sq - 2.0 * dx @ eta + dx @ lam_data @ dx)
    return ExtendedEstimate(names=tuple(names), state=x0 + dx, covariance=p, prior_covariance=p0,
                            information_matrix=lam_data, observability=report, type_b=type_b,
                            sensitivity=sensitivity, tried=tuple(tried), separable=separable, n_used=sums.n_used,
                            residual_chi2=chi2, rig_shift=shift)


def separable_terms(sums: InformationSums) -> dict[str, bool]:
    """Per rig term: does adding it to the 12 raise the rank of the data's information by one?

    Prior-free (core.observability's Jacobi-scaled rank): False means the term's signature is a linear
    combination of the sensor's, so no amount of this plan's data separates it (a block angle on a
    one-way placement, a radius error with gravity along one line in the sensor frame).
    """
    sensor = list(range(N_PARAMETERS))
    base = information_rank(sums.gram[np.ix_(sensor, sensor)])
    out = {}
    for term in RIG_TERMS:
        idx = [*sensor, COLUMN_NAMES.index(term)]
        out[term] = information_rank(sums.gram[np.ix_(idx, idx)]) == base + 1
    return out


# --------------------------------------------------------------------------- calibration.yaml

COVERAGE_FACTOR = 2.0     # U = k u_c, k = 2 (≈ 95 % for a normal distribution), as a laboratory states it
BUDGET_METHOD = ('GUM (JCGM 100:2008): u_c = sqrt(u_A^2 + sum_j (c_j u_j)^2), inputs uncorrelated; u_A the '
                 'statistical sigma marginal over the estimated rig terms; c_j = d(estimate)/d(rho_j) of the '
                 'same least squares; u_j = a/sqrt(3) for a rectangular tolerance +-a of the rig file, the '
                 "site's standard uncertainty for g; U = k u_c")


def rig_section(extended: ExtendedEstimate, *, truth: Mapping[str, float] | None = None) -> dict[str, Any]:
    """calibration.yaml's ``rig:``: every rig term with value, sigma, observable (null where not estimated).

    An estimated term has its value and σ whether or not the run determined it; ``observable`` says
    whether it did (σ 10× below ``prior_sigma``, its tolerance's u): one that is not stays near 0 ± u.
    """
    sigma, combined = extended.statistical_sigma, extended.combined_sigma
    prior = np.sqrt(np.diag(extended.prior_covariance))
    determined = extended.determined
    terms: dict[str, dict[str, Any]] = {}
    for name in RIG_TERMS:
        if name in extended.names:
            k = extended.names.index(name)
            # sigma: statistical (the contract's 1σ); combined: with the type-B terms, as for the 12
            terms[name] = {'value': float(extended.state[k]), 'sigma': float(sigma[k]),
                           'observable': bool(determined[name]), 'combined': float(combined[k]),
                           'prior_sigma': float(prior[k])}
        else:
            terms[name] = {'value': None, 'sigma': None, 'observable': False}
    kept = set(extended.estimated_rig_terms)
    section: dict[str, Any] = {
        'model': ('z = M (a_ref + J rho) - beta + v; rho the rig terms (core.rig_model); time_offset_s is the '
                  "offset at the run's first pair, clock_error_ppm the IMU clock's rate error"),
        'units': {name: RIG_UNITS[name] for name in RIG_TERMS},
        'parameters': terms,
        'estimated': list(extended.estimated_rig_terms),
        # 1: linearised about 0; more: the reference re-read at the estimated true times (module doc)
        'timing_passes': int(extended.timing_passes),
        # How far the last pass moved the timing terms, in their σ: above core.calibration's 0.01 the passes
        # ran out before the iteration settled (its remaining distance is a few times this step).
        'timing_last_step_sigma': float(extended.timing_step()),
        'type_b': [t.name for t in extended.type_b],
        'observability': {
            'rank': extended.observability.rank, 'n_parameters': extended.observability.n_parameters,
            'condition_number': (None if math.isinf(extended.observability.condition_number)
                                 else float(extended.observability.condition_number)),
            'not_determined': [name for name in RIG_TERMS if name not in kept or not determined[name]],
            # False: no amount of this plan's data separates it from the 12 (core.rig_model.separable_terms)
            'separable_from_sensor': dict(extended.separable),
        },
    }
    if truth is not None:
        errors: dict[str, Any] = {}
        for name, true_value in truth.items():
            entry = terms.get(name)
            if entry is None or entry['value'] is None:
                errors[name] = {'truth': float(true_value), 'error': None, 'error_over_sigma': None}
            else:
                error = entry['value'] - float(true_value)
                errors[name] = {'truth': float(true_value), 'error': error, 'error_over_sigma': error / entry['sigma'],
                                'error_over_combined': error / entry['combined']}
        section['simulation'] = errors
    return section


def budget_section(extended: ExtendedEstimate) -> dict[str, Any]:
    """calibration.yaml's ``uncertainty:``: the budget of each of the 12 (statistical, each term, u_c, U)."""
    contributions = extended.type_b_contributions
    combined = extended.combined_sigma
    statistical = extended.statistical_sigma
    parameters: dict[str, dict[str, Any]] = {}
    for k, name in enumerate(PARAMETER_NAMES):
        parameters[name] = {
            'statistical': float(statistical[k]),
            'type_b': {t.name: float(contributions[k, j]) for j, t in enumerate(extended.type_b)},
            'sensitivity': {t.name: float(extended.sensitivity[k, j]) for j, t in enumerate(extended.type_b)},
            'combined': float(combined[k]),
            'expanded': float(COVERAGE_FACTOR * combined[k]),
        }
    return {
        'method': BUDGET_METHOD,
        'coverage_factor': COVERAGE_FACTOR,
        'terms': {t.name: {'standard_uncertainty': t.standard_uncertainty, 'distribution': t.distribution,
                           'half_width': t.half_width, 'unit': RIG_UNITS[t.name], 'why': t.why}
                  for t in extended.type_b},
        'parameters': parameters,
    }
