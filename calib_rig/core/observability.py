"""Which of the 12 parameters the data determine, and what would determine the rest.

Input: the information matrix Λ = Σ Hᵀ R⁻¹ H of the data (without the prior;
ErrorStateEstimator.information_matrix or crb.information_matrix_for_plan)
and the prior covariance P0.

Rank and condition number are taken of the Jacobi-scaled matrix
Λ̃ = D^{-1/2} Λ D^{-1/2}, D = diag(Λ): that removes the units (rad, 1, m/s²
columns differ by ~10⁴ in Λ) without depending on the prior. An eigenvalue
λ ≤ RANK_RTOL · λ_max of Λ̃ counts as zero. RANK_RTOL = 1e-9 sits far above
the rounding floor (~1e-15 · N terms) and far below any excitation the rig
produces on purpose (a 1 rad/s² ramp at 0.45 m against 150 m/s² centripetal
is ~1e-5 in λ).

A numerically non-zero direction can still carry almost nothing (a slightly
tilted table gives the single mounting a weak extra input). So the report
also looks at the data against the prior: with P0 = L Lᵀ the eigenvalues μ of
Lᵀ Λ L say how many times the data's information along a direction exceeds
the prior's; the posterior σ along it is the prior σ / √(1 + μ). A direction
is *unobservable* when μ < 1/SIGMA_REDUCTION² − 1, i.e. the data shrink its σ
by less than the factor 1/SIGMA_REDUCTION = 10.

A parameter is *undetermined* when its posterior σ is not below
SIGMA_REDUCTION × its prior σ, or when its unit vector has a component larger
than NULL_COMPONENT (in the prior-whitened coordinates) in the span of the
unobservable directions. Such a parameter's estimate is the prior's echo and
must not be reported as a result (results.py writes null for it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import numpy as np
import numpy.typing as npt
import scipy.linalg

from calib_rig.core.parameters import N_PARAMETERS, PARAMETER_NAMES, PARAMETER_UNITS

if TYPE_CHECKING:
    from calib_rig.core.estimator import NoiseSigma
    from calib_rig.core.plan import Mounting, Plan

RANK_RTOL = 1e-9
SIGMA_REDUCTION = 0.1
NULL_COMPONENT = 0.1
# Terms of a direction smaller than this (relative to its largest) are left out of its text.
_TERM_CUTOFF = 1e-3


@dataclass(frozen=True, kw_only=True)
class ParameterObservability:
    name: str
    determined: bool
    prior_sigma: float
    posterior_sigma: float
    sigma_ratio: float           # posterior σ / prior σ
    null_component: float        # ‖projection of the (whitened) unit vector on the unobservable span‖


@dataclass(frozen=True, kw_only=True, eq=False)
class UnobservableDirection:
    """x and x + t·vector give data that differ by at most the noise along this direction."""

    vector: npt.NDArray[np.float64]   # (12,) physical units, largest |component| = 1
    information_ratio: float     # μ: data information / prior information along it
    text: str                    # e.g. '1·misalign_xy − 2·misalign_xz + 1·scale_x − 24 m/s^2·bias_x'


@dataclass(frozen=True, kw_only=True, eq=False)
class MountingCandidate:
    name: str
    mounting: Mounting
    rank: int
    condition_number: float
    worst_sigma_ratio: float     # max over parameters of posterior σ / prior σ with the extra leg
    all_determined: bool


@dataclass(frozen=True, kw_only=True, eq=False)
class ObservabilityReport:
    rank: int
    n_parameters: int
    condition_number: float               # λmax/λmin of the Jacobi-scaled Λ; inf when rank < 12
    condition_number_observable: float    # λmax / smallest λ above the rank tolerance
    eigenvalues: npt.NDArray[np.float64]  # of the Jacobi-scaled Λ, ascending
    rank_rtol: float
    parameters: tuple[ParameterObservability, ...]
    directions: tuple[UnobservableDirection, ...]
    candidates: tuple[MountingCandidate, ...] = ()
    advice: tuple[str, ...] = ()

    @property
    def determined(self) -> dict[str, bool]:
        return {p.name: p.determined for p in self.parameters}

    @property
    def undetermined_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters if not p.determined)

    @property
    def all_observable(self) -> bool:
        return self.rank == self.n_parameters and not self.directions and all(p.determined for p in self.parameters)

    def summary(self) -> dict[str, object]:
        """Plain-YAML form for calibration.yaml and the report."""
        return {
            'rank': self.rank,
            'n_parameters': self.n_parameters,
            'rank_rtol': self.rank_rtol,
            'condition_number': None if math.isinf(self.condition_number) else float(self.condition_number),
            'condition_number_observable': float(self.condition_number_observable),
            'all_observable': self.all_observable,
            'undetermined_parameters': list(self.undetermined_names),
            'unobservable_directions': [d.text for d in self.directions],
            'advice': list(self.advice),
        }


def _direction_text(vector: npt.NDArray[np.float64], *, names: Sequence[str] = PARAMETER_NAMES,
                    units: Mapping[str, str] = PARAMETER_UNITS) -> str:
    """'δ = t·(a unit name + ...)': each coefficient in its parameter's unit."""
    terms = []
    for name, value in zip(names, vector):
        if abs(value) < _TERM_CUTOFF * np.max(np.abs(vector)):
            continue
        unit = units[name]
        coefficient = f'{abs(value):.3g}' + ('' if unit == '1' else f' {unit}')
        terms.append(('-' if value < 0 else '+', f'{coefficient} {name}'))
    text = ' '.join(f'{sign} {term}' if i else ('-' if sign == '-' else '') + term
                    for i, (sign, term) in enumerate(terms))
    return f't·({text})'



def _scaled_spectrum(lam: npt.NDArray[np.float64], *,
                     rank_rtol: float) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    """Eigenvalues of Λ̃ = D^{-1/2} Λ D^{-1/2} (ascending) and which of them count as non-zero."""
    diag = np.diag(lam).copy()
    scale = 1.0 / np.sqrt(np.where(diag > 0, diag, 1.0))       # a column the data never touch stays zero
    # numpy's stubs type linalg results as floating[Any]; float64 in, float64 out.
    eig = cast('npt.NDArray[np.float64]', np.linalg.eigvalsh(lam * scale[:, None] * scale[None, :]))
    top = max(float(eig[-1]), 0.0)
    nonzero: npt.NDArray[np.bool_] = eig > rank_rtol * top if top > 0 else np.zeros_like(eig, dtype=bool)
    return eig, nonzero


def information_rank(information_matrix: npt.ArrayLike, *, rank_rtol: float = RANK_RTOL) -> int:
    """Rank of the information matrix, counted as analyse_information counts it."""
    lam = np.asarray(information_matrix, dtype=float)
    return int(np.count_nonzero(_scaled_spectrum(0.5 * (lam + lam.T), rank_rtol=rank_rtol)[1]))


def analyse_information(information_matrix: npt.ArrayLike, *, prior_covariance: npt.ArrayLike,
                        rank_rtol: float = RANK_RTOL, sigma_reduction: float = SIGMA_REDUCTION,
                        null_component: float = NULL_COMPONENT, names: Sequence[str] = PARAMETER_NAMES,
                        units: Mapping[str, str] = PARAMETER_UNITS) -> ObservabilityReport:
    """Rank, conditioning, per-parameter verdict and unobservable directions (module docstring).

    ``names``/``units``: the state's parameters, by default the sensor's 12; core.rig_model passes the
    extended state (the 12 and the rig parameters) and the same rules apply to every one of them.
    """
    lam = 0.5 * (np.asarray(information_matrix, dtype=float) + np.asarray(information_matrix, dtype=float).T)
    p0 = np.asarray(prior_covariance, dtype=float)
    n_parameters = len(names)
    if lam.shape != (n_parameters, n_parameters) or p0.shape != lam.shape:
        raise ValueError(f'information matrix and prior covariance must be {n_parameters}x{n_parameters}')

    # Rank and conditioning of the Jacobi-scaled information (unit-free, prior-free).
    eig, nonzero = _scaled_spectrum(lam, rank_rtol=rank_rtol)
    rank = int(np.count_nonzero(nonzero))
    condition = float(eig[-1] / eig[0]) if rank == n_parameters else math.inf
    condition_observable = float(eig[-1] / eig[nonzero][0]) if rank else math.inf

    # Data against prior: eigen-decomposition of Lᵀ Λ L (P0 = L Lᵀ).
    lower = np.linalg.cholesky(p0)
    mu, vectors = np.linalg.eigh(lower.T @ lam @ lower)
    mu_min = 1.0 / sigma_reduction ** 2 - 1.0
    weak = mu < mu_min
    weak_basis = vectors[:, weak]
    directions = []
    if weak_basis.size:
        # Near-degenerate μ make eigh's basis of the weak span arbitrary (it mixes axes).
        # Re-express the span in a sparse basis: pick one pivot parameter per direction
        # (QR with column pivoting, largest physical components first) and make each
        # vector 1 at its own pivot and 0 at the others. For the block-diagonal model
        # this gives one vector per sensor axis.
        physical = lower @ weak_basis                            # back to physical units, (12, k)
        _, _, pivots = scipy.linalg.qr(physical.T, pivoting=True)
        pivots = np.sort(pivots[:physical.shape[1]])
        sparse = physical @ np.linalg.inv(physical[pivots, :])
        sparse[np.abs(sparse) < 1e-12] = 0.0
        whitened_sparse = np.linalg.solve(lower, sparse)
        for j in range(sparse.shape[1]):
            w = whitened_sparse[:, j] / np.linalg.norm(whitened_sparse[:, j])
            directions.append(UnobservableDirection(
                vector=sparse[:, j] / sparse[np.argmax(np.abs(sparse[:, j])), j],
                information_ratio=float(max(w @ (lower.T @ lam @ lower) @ w, 0.0)),
                text=_direction_text(sparse[:, j] / sparse[np.argmax(np.abs(sparse[:, j])), j], names=names,
                                     units=units)))
    # Posterior covariance (P0⁻¹ + Λ)⁻¹ = L (I + LᵀΛL)⁻¹ Lᵀ.
    posterior = lower @ (vectors / (1.0 + np.maximum(mu, 0.0))) @ vectors.T @ lower.T
    prior_sigma = np.sqrt(np.diag(p0))
    posterior_sigma = np.sqrt(np.diag(posterior))
    # Whitened unit vector of parameter k: row k of L⁻¹ scaled; for diagonal P0 it is e_k.
    whitened_units = np.linalg.solve(lower, np.eye(n_parameters) * prior_sigma[None, :])
    whitened_units /= np.linalg.norm(whitened_units, axis=0, keepdims=True)
    parameters = []
    for k, name in enumerate(names):
        ratio = float(posterior_sigma[k] / prior_sigma[k])
        component = float(np.linalg.norm(weak_basis.T @ whitened_units[:, k])) if weak_basis.size else 0.0
        parameters.append(ParameterObservability(
            name=name, determined=ratio < sigma_reduction and component <= null_component,
            prior_sigma=float(prior_sigma[k]), posterior_sigma=float(posterior_sigma[k]),
            sigma_ratio=ratio, null_component=component))
    return ObservabilityReport(rank=rank, n_parameters=n_parameters, condition_number=condition,
                               condition_number_observable=condition_observable, eigenvalues=eig,
                               rank_rtol=rank_rtol, parameters=tuple(parameters), directions=tuple(directions))


# --------------------------------------------------------------------------- advice

# G swaps the table's tangential and radial axes and reverses the vertical:
# the block turned upside down about the horizontal line at 45° between them.
_FLIP_DIAGONAL = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def candidate_mountings(base: Mounting) -> list[tuple[str, Mounting]]:
    """Second mountings to try, derived from ``base`` (a plan.Mounting)."""
    from calib_rig.core.plan import Mounting, mounting_from_transform

    flipped = mounting_from_transform(base.transform() @ _FLIP_DIAGONAL)
    return [
        ('block inverted (psi + 180°)',
         Mounting(phi_deg=base.phi_deg, psi_deg=base.psi_deg + 180.0, theta_deg=base.theta_deg)),
        ('sensor turned 90° on the block (phi + 90°)',
         Mounting(phi_deg=base.phi_deg + 90.0, psi_deg=base.psi_deg, theta_deg=base.theta_deg)),
        ('theta + 90°',
         Mounting(phi_deg=base.phi_deg, psi_deg=base.psi_deg, theta_deg=base.theta_deg + 90.0)),
        ('block inverted and sensor turned 90° (psi + 180°, phi + 90°)',
         Mounting(phi_deg=base.phi_deg + 90.0, psi_deg=base.psi_deg + 180.0, theta_deg=base.theta_deg)),
        ('block inverted about the 45° horizontal (tangential ↔ radial, gravity reversed)', flipped),
    ]


def advise_extra_mounting(plan: Plan, *, rate_hz: float, noise_sigma_mps2: NoiseSigma,
                          prior_covariance: npt.ArrayLike, base_leg: int = 0,
                          candidates: Sequence[tuple[str, Mounting]] | None = None) -> tuple[MountingCandidate, ...]:
    """Append one leg (the base leg's profile at each candidate mounting) and analyse the result.

    Returned best first: full rank and every parameter determined, then by condition number.
    """
    from calib_rig.core.crb import information_matrix_for_plan
    from calib_rig.core.plan import Leg, with_extra_leg

    base = plan.legs[base_leg]
    results = []
    for name, mounting in (candidates if candidates is not None else candidate_mountings(base.mounting)):
        extended = with_extra_leg(plan, leg=Leg(name=name, mounting=mounting, profile=base.profile))
        information = information_matrix_for_plan(extended, rate_hz=rate_hz, noise_sigma_mps2=noise_sigma_mps2)
        report = analyse_information(information, prior_covariance=prior_covariance)
        results.append(MountingCandidate(
            name=name, mounting=mounting, rank=report.rank, condition_number=report.condition_number,
            worst_sigma_ratio=max(p.sigma_ratio for p in report.parameters),
            all_determined=report.all_observable))
    return tuple(sorted(results, key=lambda c: (not c.all_determined, -c.rank, c.condition_number)))


def analyse(information_matrix: npt.ArrayLike, *, prior_covariance: npt.ArrayLike, plan: Plan | None = None,
            rate_hz: float | None = None, noise_sigma_mps2: NoiseSigma | None = None) -> ObservabilityReport:
    """analyse_information plus, when something is undetermined and the plan is given, mounting advice."""
    report = analyse_information(information_matrix, prior_covariance=prior_covariance)
    if report.all_observable:
        return report
    advice = [f'{len(report.undetermined_names)} of {N_PARAMETERS} parameters are not determined by this data '
              f'(rank {report.rank}, {len(report.directions)} unobservable direction(s)); they are not reported.']
    candidates: tuple[MountingCandidate, ...] = ()
    if plan is not None and rate_hz is not None and noise_sigma_mps2 is not None:
        candidates = advise_extra_mounting(plan, rate_hz=rate_hz, noise_sigma_mps2=noise_sigma_mps2,
                                           prior_covariance=prior_covariance)
        good = [c for c in candidates if c.all_determined]
        for c in good:
            m = c.mounting
            advice.append(f'add a leg with {c.name}: phi_deg {m.phi_deg:.4g}, psi_deg {m.psi_deg:.4g}, '
                          f'theta_deg {m.theta_deg:.4g} -> rank {c.rank}, condition number {c.condition_number:.3g}')
        if not good:
            advice.append('none of the candidate second mountings determines all 12; '
                          'add tangential excitation (ramps) or a mounting that changes the gravity direction '
                          'in the sensor frame')
        for c in candidates:
            if not c.all_determined:
                advice.append(f'{c.name} alone would not do: rank {c.rank}, worst σ ratio {c.worst_sigma_ratio:.2g}')
    return ObservabilityReport(**{**report.__dict__, 'candidates': candidates, 'advice': tuple(advice)})
