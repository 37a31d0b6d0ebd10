"""Several sensors on one turntable: the extended model's information and CRB with the table's terms shared.

Issue 14, item 3. N sensors (1..4) sit on their own mounting blocks, block i at radius r_i and table
azimuth az_i, all on one table with one motor and one encoder, all following one plan (the same speed
profile and mounting sequence; at each remount every block is remounted). Each block's extended model
is core.rig_model's, in that block's own table frame; what is one physical quantity for the whole
table is one state (or one type-B input) for all of them:

- common, estimated: the spin axis's tilt t = (tilt_x_rad, tilt_y_rad), one vector fixed to the
  table's frame at the encoder's angle at the first pair (the encoder's zero of the run). Block i's
  own table angle is θ_enc + az_i (core.kinematics: gravity in block i's table frame
  g (sin λ cos(θ_enc + az_i − ψ_t), −sin λ sin(θ_enc + az_i − ψ_t), cos λ)), so rig_model's tilt
  columns taken at θ + az_i apply to the common t. Expanding cos/sin(θ + az_i), the same columns at
  θ alone (what block i's own sums hold) apply to

      t_i = Q(az_i) t,   Q(az) = [[cos az, sin az], [−sin az, cos az]]

  i.e. block i's own (tilt_x, tilt_y) are the common vector's components in axes turned by +az_i
  (the vector turned by −az_i). Estimated when the plan determines it: when some block's own
  selection (rig_model.estimate_extended) estimates it; otherwise a common type-B input.
- common, type-B: ``gravity_mps2`` (the site's) and ``encoder_rate`` (the one encoder's scale). One
  input quantity each: every sensor's estimate moves with the same value, so their results are
  correlated through them (``SharedEstimate.correlation``).
- per block: the sensor's 12, and the block's rig terms: radius error, lever arms, block angles, and
  the timing τ, δ (each IMU has its own clock and latency; the encoder's latency enters every τ the
  same way, but it is one offset added to each IMU's, not separable from it, so τ stays per block).
  Which of them are estimated and which are type-B is each block's own selection
  (rig_model.estimate_extended on its own sums), unchanged by the sharing.

The stacked state is X = [t (2, when estimated); per block i: its 12, its estimated rig terms]. Block
i's local column vector v_i (rig_model.COLUMN_NAMES: its 12, then RIG_TERMS) is v_i = L_i [X; B], B
the type-B inputs (common ones, then each block's own), L_i a selection with Q(az_i) in the tilt rows.
With G_i = Σ A_iᵀR⁻¹A_i and m_i = Σ A_iᵀR⁻¹(z − H x0) of block i's ExtendedSums:

    F = Σ_i L_iᵀ G_i L_i,   Λ = P0⁻¹ + F_XX,   P = Λ⁻¹,   δX = P Σ_i (L_iᵀ m_i)_X
    c = ∂X̂/∂B = P F_XB,     cov = P + c diag(u_B²) cᵀ,   u_c = √diag(cov)      (GUM eq. 10, 16)

P0 from the rig file's tolerances (u = a/√3) and the sensor's prior, as estimate_extended's. With
one block at az = 0 this is exactly estimate_extended (the tilt first in the state). The blocks'
sums must start at one instant (the same first pair): θ of each is then the same encoder angle.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt
import scipy.linalg

from calib_rig.core.crb import plan_extended_sums, scale_speeds, smallest_factor
from calib_rig.core.estimator import NoiseSigma, PriorSigma
from calib_rig.core.observability import ObservabilityReport, analyse_information
from calib_rig.core.parameters import N_PARAMETERS, PARAMETER_NAMES, nominal_state
from calib_rig.core.plan import Plan
from calib_rig.core.rig_model import (
    ALWAYS_TYPE_B,
    COLUMN_NAMES,
    COLUMN_UNITS,
    N_COLUMNS,
    TILT_TERMS,
    BudgetTerm,
    ExtendedEstimate,
    ExtendedSums,
    InformationSums,
    RigDescription,
    estimate_extended,
)

COMMON_TYPE_B: tuple[str, ...] = ALWAYS_TYPE_B      # one g, one encoder for the whole table
_TILT_ROWS = [COLUMN_NAMES.index(t) for t in TILT_TERMS]


@dataclass(frozen=True, kw_only=True)
class BlockPlacement:
    """Where a mounting block stands: its radius and its azimuth on the table (from the encoder's zero)."""

    radius_m: float
    azimuth_rad: float = 0.0


def evenly_spaced(n_blocks: int, *, radius_m: float) -> tuple[BlockPlacement, ...]:
    """``n_blocks`` at one radius, azimuths 2π k / n."""
    if n_blocks < 1:
        raise ValueError(f'n_blocks must be >= 1, got {n_blocks}')
    return tuple(BlockPlacement(radius_m=radius_m, azimuth_rad=2.0 * math.pi * k / n_blocks) for k in range(n_blocks))


def tilt_rotation(azimuth_rad: float) -> npt.NDArray[np.float64]:
    """Q(az): block-local tilt components from the common ones, t_i = Q t (module doc)."""
    c, s = math.cos(azimuth_rad), math.sin(azimuth_rad)
    return np.array([[c, s], [-s, c]])


def sensor_label(sensor: int, name: str) -> str:
    """The stacked state's name of block ``sensor``'s own quantity ``name``: ``s<k>.<name>``."""
    return f's{sensor}.{name}'


@dataclass(frozen=True, kw_only=True, eq=False)
class SharedEstimate:
    """The stacked estimate of N blocks on one table, its budget, and each block's estimate alone."""

    azimuths_rad: tuple[float, ...]
    names: tuple[str, ...]                      # X: TILT_TERMS (when estimated), then s<k>.<12 and rig terms>
    state: npt.NDArray[np.float64]              # x0 + δX (x0: sensor nominal, rig terms 0)
    covariance: npt.NDArray[np.float64]         # P, statistical
    prior_covariance: npt.NDArray[np.float64]
    information_matrix: npt.NDArray[np.float64]  # F_XX, data only
    observability: ObservabilityReport          # over X (core.observability's rules)
    type_b: tuple[BudgetTerm, ...]              # B, names as in ``type_b_names``
    type_b_owner: tuple[int | None, ...]        # the block a type-B input belongs to; None: the table's
    sensitivity: npt.NDArray[np.float64]        # (len(X), len(B)): ∂X̂/∂B = P F_XB
    alone: tuple[ExtendedEstimate, ...]         # each block by itself (its own tilt, in its own frame)
    tilt_estimated: bool

    @property
    def n_sensors(self) -> int:
        return len(self.alone)

    @property
    def type_b_names(self) -> tuple[str, ...]:
        return tuple(t.name if k is None else sensor_label(k, t.name) for t, k in zip(self.type_b, self.type_b_owner))

    def index(self, name: str, sensor: int | None = None) -> int:
        """Row of X: a common name (sensor None) or block ``sensor``'s own."""
        return self.names.index(name if sensor is None else sensor_label(sensor, name))

    def sensor_rows(self, sensor: int) -> list[int]:
        """Rows of block ``sensor``'s 12 in X."""
        return [self.index(name, sensor) for name in PARAMETER_NAMES]

    @property
    def statistical_sigma(self) -> npt.NDArray[np.float64]:
        return np.sqrt(np.diag(self.covariance))

    def combined_covariance(self, *, only: str | None = None) -> npt.NDArray[np.float64]:
        """P + c diag(u²) cᵀ: every pair of X's estimates, the type-B inputs independent of each other.

        ``only``: the part of one common type-B input (``encoder_rate``, ``gravity_mps2``) alone, c_j c_jᵀ u_j².
        """
        u = np.array([t.standard_uncertainty for t in self.type_b])
        if only is not None:
            j = self.type_b_names.index(only)
            out: npt.NDArray[np.float64] = np.outer(self.sensitivity[:, j], self.sensitivity[:, j]) * u[j] ** 2
        else:
            out = self.covariance + (self.sensitivity * u[None, :] ** 2) @ self.sensitivity.T
        return out

    @property
    def combined_sigma(self) -> npt.NDArray[np.float64]:
        """u_c of every state of X (as ExtendedEstimate.combined_sigma)."""
        out: npt.NDArray[np.float64] = np.sqrt(np.diag(self.combined_covariance()))
        return out

    def sensor_sigma(self, sensor: int) -> npt.NDArray[np.float64]:
        """u_A of block ``sensor``'s 12, shared."""
        return self.statistical_sigma[self.sensor_rows(sensor)]

    def sensor_combined(self, sensor: int) -> npt.NDArray[np.float64]:
        """u_c of block ``sensor``'s 12, shared."""
        return self.combined_sigma[self.sensor_rows(sensor)]

    def tilt_covariance(self, *, combined: bool = True) -> npt.NDArray[np.float64] | None:
        """(2, 2) of the common tilt, shared (None when it is type-B)."""
        if not self.tilt_estimated:
            return None
        rows = [self.index(t) for t in TILT_TERMS]
        cov = self.combined_covariance() if combined else self.covariance
        out: npt.NDArray[np.float64] = cov[np.ix_(rows, rows)]
        return out

    def alone_tilt_covariance(self, sensor: int, *, combined: bool = True) -> npt.NDArray[np.float64] | None:
        """(2, 2) of block ``sensor``'s own tilt estimate, alone, turned into the common frame: Qᵀ C Q."""
        estimate = self.alone[sensor]
        if not all(t in estimate.names for t in TILT_TERMS):
            return None
        rows = [estimate.names.index(t) for t in TILT_TERMS]
        cov = extended_combined_covariance(estimate) if combined else estimate.covariance
        q = tilt_rotation(self.azimuths_rad[sensor])
        out: npt.NDArray[np.float64] = q.T @ cov[np.ix_(rows, rows)] @ q
        return out

    def correlation(self, first: int, second: int, *, names: Sequence[str] = PARAMETER_NAMES,
                    only: str | None = None) -> npt.NDArray[np.float64]:
        """The correlation of each of ``names`` (default the 12) of block ``first`` with the same one of block
        ``second``, of their combined covariance; with ``only``, of the part one common type-B input makes
        (c_first c_second u_j² over the two whole u_c): e.g. the encoder's scale, which a block whose radius is
        estimated takes into that radius (2 ε r on the centripetal input) rather than into its 12.
        """
        a, b = [self.index(n, first) for n in names], [self.index(n, second) for n in names]
        whole = self.combined_covariance()
        part = whole if only is None else self.combined_covariance(only=only)
        out: npt.NDArray[np.float64] = part[a, b] / np.sqrt(whole[a, a] * whole[b, b])
        return out


def extended_combined_covariance(estimate: ExtendedEstimate) -> npt.NDArray[np.float64]:
    """P + c diag(u²) cᵀ of one block's ExtendedEstimate (its combined_sigma is the square root of the diagonal)."""
    u = np.array([t.standard_uncertainty for t in estimate.type_b])
    c = estimate.sensitivity
    out: npt.NDArray[np.float64] = estimate.covariance + (c * u[None, :] ** 2) @ c.T
    return out


def estimate_shared(sums: Sequence[InformationSums], *, azimuths_rad: Sequence[float], rig: RigDescription,
                    gravity_uncertainty_mps2: float, sensor_prior_sigma: npt.ArrayLike,
                    rig_shifts: Sequence[Mapping[str, float]] | None = None) -> SharedEstimate:
    """The stacked estimate of the blocks whose ExtendedSums are ``sums`` (module doc).

    ``sums[i]``: block i's own sums, its tilt columns at its own θ since the first pair (every block's
    first pair at the same instant); ``azimuths_rad[i]`` its azimuth. The same ExtendedSums object may be
    given for several identical blocks (its own selection is computed once). One linearisation: the
    timing iteration of core.calibration is not repeated here; ``rig_shifts[i]``, the timing point block
    i's sums were taken about (its final pass, estimate_extended's ``rig_shift``), makes its own terms
    that point plus what the sums add, as estimate_extended does.
    """
    if len(sums) != len(azimuths_rad) or not sums:
        raise ValueError(f'one azimuth per block and at least one block: {len(sums)} sums, '
                         f'{len(azimuths_rad)} azimuths')
    shifts = [dict(shift) for shift in rig_shifts] if rig_shifts is not None else [{} for _ in sums]
    if len(shifts) != len(sums):
        raise ValueError(f'one rig shift per block: {len(sums)} sums, {len(shifts)} shifts')
    sensor_prior = np.asarray(sensor_prior_sigma, dtype=float)
    cache: dict[tuple[int, tuple[tuple[str, float], ...]], ExtendedEstimate] = {}
    keys = [(id(s), tuple(sorted(shift.items()))) for s, shift in zip(sums, shifts)]
    for s, shift, key in zip(sums, shifts, keys):
        if key not in cache:
            cache[key] = estimate_extended(s, rig=rig, gravity_uncertainty_mps2=gravity_uncertainty_mps2,
                                           sensor_prior_sigma=sensor_prior, rig_shift=shift)
    alone = tuple(cache[key] for key in keys)

    # X: the common tilt when some block's own selection estimates it, then each block's 12 and estimated terms.
    tilt_estimated = any(t in e.names for e in alone for t in TILT_TERMS)
    own_estimated = [[n for n in e.names if n not in TILT_TERMS] for e in alone]
    x_names: list[str] = list(TILT_TERMS) if tilt_estimated else []
    x_prior: list[float] = [rig.standard_uncertainty(t) for t in TILT_TERMS] if tilt_estimated else []
    for k, names in enumerate(own_estimated):
        x_names += [sensor_label(k, n) for n in names]
        x_prior += [float(sensor_prior[PARAMETER_NAMES.index(n)]) if n in PARAMETER_NAMES
                    else rig.standard_uncertainty(n) for n in names]
    # B: the table's type-B inputs (g, the encoder, the tilt when not estimated), then each block's own.
    common_terms = {t.name: t for e in alone for t in e.type_b if t.name in COMMON_TYPE_B or t.name in TILT_TERMS}
    common_b = [*([] if tilt_estimated else TILT_TERMS), *COMMON_TYPE_B]
    b_terms: list[BudgetTerm] = [common_terms[n] for n in common_b]
    b_owner: list[int | None] = [None] * len(common_b)
    b_names: list[str] = list(common_b)
    for k, e in enumerate(alone):
        own = [t for t in e.type_b if t.name not in COMMON_TYPE_B and t.name not in TILT_TERMS]
        b_terms += own
        b_owner += [k] * len(own)
        b_names += [sensor_label(k, t.name) for t in own]
    labels = x_names + b_names
    column = {name: c for c, name in enumerate(labels)}
    n_x, n_all = len(x_names), len(labels)

    f_all = np.zeros((n_all, n_all))
    moment = np.zeros(n_all)
    for k, (s, e) in enumerate(zip(sums, alone)):
        mapping = np.zeros((N_COLUMNS, n_all))          # v_k = L_k [X; B]
        own_names = [*own_estimated[k], *(t.name for t in e.type_b if t.name not in COMMON_TYPE_B
                                           and t.name not in TILT_TERMS)]
        for name in own_names:
            mapping[COLUMN_NAMES.index(name), column[sensor_label(k, name)]] = 1.0
        for name in COMMON_TYPE_B:
            mapping[COLUMN_NAMES.index(name), column[name]] = 1.0
        mapping[np.ix_(_TILT_ROWS, [column[t] for t in TILT_TERMS])] = tilt_rotation(float(azimuths_rad[k]))
        f_all += mapping.T @ s.gram @ mapping
        moment += mapping.T @ s.moment

    lam_data = f_all[:n_x, :n_x]
    p0 = np.diag(np.asarray(x_prior) ** 2)
    lam = lam_data + np.diag(1.0 / np.diag(p0))
    scale = 1.0 / np.sqrt(np.diag(lam))                 # Jacobi scaling, as rig_model's solve: units differ by ~10⁶
    factor = scipy.linalg.cho_factor(lam * scale[:, None] * scale[None, :])
    p = scipy.linalg.cho_solve(factor, np.eye(n_x)) * scale[:, None] * scale[None, :]
    p = 0.5 * (p + p.T)
    # A block's sums taken about a shifted timing point: its terms are the shift plus what the sums add, and
    # the prior (centred at 0 for the total) is centred at −shift for what they add (estimate_extended).
    x_shift = np.zeros(n_x)
    for k, shift in enumerate(shifts):
        for name, value in shift.items():
            if sensor_label(k, name) in x_names:
                x_shift[x_names.index(sensor_label(k, name))] = value
    dx = p @ (moment[:n_x] - x_shift / np.diag(p0))
    sensitivity = p @ f_all[:n_x, n_x:]                 # c = ∂X̂/∂B = P F_XB
    x0 = x_shift.copy()
    for k in range(len(alone)):
        for j, name in enumerate(PARAMETER_NAMES):
            x0[x_names.index(sensor_label(k, name))] = nominal_state()[j]
    units = {label: COLUMN_UNITS[label.split('.', 1)[-1]] for label in x_names}
    report = analyse_information(lam_data, prior_covariance=p0, names=x_names, units=units)
    return SharedEstimate(azimuths_rad=tuple(float(a) for a in azimuths_rad), names=tuple(x_names), state=x0 + dx,
                          covariance=p, prior_covariance=p0, information_matrix=lam_data, observability=report,
                          type_b=tuple(b_terms), type_b_owner=tuple(b_owner), sensitivity=sensitivity, alone=alone,
                          tilt_estimated=tilt_estimated)


def predict_shared(plan: Plan, *, blocks: Sequence[BlockPlacement], rate_hz: float, noise_sigma_mps2: NoiseSigma,
                   rig: RigDescription, gravity_uncertainty_mps2: float,
                   prior_sigma: PriorSigma = PriorSigma()) -> SharedEstimate:
    """What N blocks on one table following ``plan`` will give, before anything moves (crb.predict_extended's
    prediction, stacked). Each block's plan is ``plan`` at its own radius; the same noise for all."""
    if not blocks:
        raise ValueError('at least one block')
    by_radius: dict[float, ExtendedSums] = {}
    for block in blocks:
        if block.radius_m not in by_radius:
            by_radius[block.radius_m] = plan_extended_sums(replace(plan, radius_m=block.radius_m), rate_hz=rate_hz,
                                                           noise_sigma_mps2=noise_sigma_mps2)
    return estimate_shared([by_radius[b.radius_m] for b in blocks], azimuths_rad=[b.azimuth_rad for b in blocks],
                           rig=rig, gravity_uncertainty_mps2=gravity_uncertainty_mps2,
                           sensor_prior_sigma=np.sqrt(np.diag(prior_sigma.covariance())))


def worst_ratio(shared: SharedEstimate, target_sigma: npt.ArrayLike) -> tuple[float, int, int]:
    """max over blocks and the 12 of u_c / target: (ratio, block, parameter index)."""
    target = np.broadcast_to(np.asarray(target_sigma, dtype=float), (N_PARAMETERS,))
    ratios = np.array([shared.sensor_combined(k) / target for k in range(shared.n_sensors)])
    k, j = np.unravel_index(int(np.argmax(ratios)), ratios.shape)
    return float(ratios[k, j]), int(k), int(j)


@dataclass(frozen=True, kw_only=True, eq=False)
class SharedShortest:
    plan: Plan
    shared: SharedEstimate
    factor: float
    reached: bool                    # False when even the top speed allowed misses the target on some block
    worst: tuple[float, int, int]    # (u_c / target, block, parameter index) of the tightest at this plan


def shortest_shared_plan(plan: Plan, *, blocks: Sequence[BlockPlacement], rate_hz: float,
                         noise_sigma_mps2: NoiseSigma, target_sigma: npt.ArrayLike, rig: RigDescription,
                         gravity_uncertainty_mps2: float, max_speed_rad_s: float,
                         prior_sigma: PriorSigma = PriorSigma(), rel_tol: float = 1e-3) -> SharedShortest:
    """The shortest plan by speed (crb.shortest_plan's knob='speed', crb.scale_speeds) whose shared u_c meets
    ``target_sigma`` on all 12 of EVERY block.

    ``max_speed_rad_s``: the table's limit, the tightest block's (the largest radius, the smallest range:
    a = ω² r); the search never scales the plan's top speed above it.
    """
    target = np.broadcast_to(np.asarray(target_sigma, dtype=float), (N_PARAMETERS,))

    def meets(f: float) -> tuple[bool, SharedShortest]:
        candidate = scale_speeds(plan, factor=f)
        shared = predict_shared(candidate, blocks=blocks, rate_hz=rate_hz, noise_sigma_mps2=noise_sigma_mps2,
                                rig=rig, gravity_uncertainty_mps2=gravity_uncertainty_mps2, prior_sigma=prior_sigma)
        worst = worst_ratio(shared, target)
        return worst[0] <= 1.0, SharedShortest(plan=candidate, shared=shared, factor=f, reached=True, worst=worst)

    best, reached = smallest_factor(meets, low=1e-3, high=max_speed_rad_s / plan.max_abs_omega_rad_s, rel_tol=rel_tol)
    return best if reached else replace(best, reached=False)
