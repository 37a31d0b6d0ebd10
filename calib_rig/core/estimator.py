"""The 12-state error-state Kalman filter of §2.1.2.3–2.1.2.5 (eq. 2.50–2.57).

State x = [θxy θxz θyx θyz θzx θzy SFx SFy SFz βx βy βz] (eq. 2.55), constant:

    x_k = F x_{k-1} + w,  F = I,  w ~ N(0, Q)      (Q = 0 by default: the errors are constants)
    z_k = H(a_k) x_k + v,  v ~ N(0, R)             (eq. 2.56/2.57, H from error_model.measurement_matrix)

with a_k the reference (encoder + mounting) input in the sensor frame and z_k
the raw IMU reading: the raw one, not a smoothed one (design.md; Appendix C's
two-state smoother would bias the estimate).

Noise R = σ² I₃. σ comes from Appendix C's formula σ = noise_density·√(1.6·BW)
(appendix_c_noise_sigma_mps2) or, better, from the run's static holds
(noise_sigma_from_static_mps2); it may differ per axis.

Prior x0 = nominal_state() (no misalignment, unit scale, no bias) with
P0 = diag(σ0²) where by default σ0 = 0.1 rad (misalignment), 0.1 (scale),
1 m/s² (bias), 1σ. That is broad (ten to thirty times the ADIS16400's
tolerances) but finite, and it is what the directions the data cannot see
fall back to: with one mounting three combinations keep (nearly) their prior
σ, and observability.py says so rather than letting them pass as results.

Two paths give the same numbers (Q = 0, up to rounding):

- ``update``: one sample, through filterpy's KalmanFilter (Joseph-form update,
  prior and posterior kept). For the live node.
- ``update_batch``: N samples at once in information form,
  P⁻¹ ← P⁻¹ + Σ Hᵀ R⁻¹ H,  x ← x + P Σ Hᵀ R⁻¹ (z − H x), which for a constant
  state is exactly N sequential updates. For replay; optional history every k samples.

Both carry the state and covariance across mounting legs (the sensor errors
do not change when the block is turned) and accumulate the data-only
information matrix Σ Hᵀ R⁻¹ H for observability.py.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, TypeAlias

import numpy as np
import numpy.typing as npt
import scipy.linalg
from filterpy.kalman import KalmanFilter

from calib_rig.core.error_model import measurement_matrices, measurement_matrix
from calib_rig.core.errors import EstimatorError
from calib_rig.core.parameters import BIAS_SLICE, MISALIGN_SLICE, N_PARAMETERS, SCALE_SLICE, nominal_state

DIM_Z = 3
# R's σ: one for all three axes, or one per axis.
NoiseSigma: TypeAlias = float | Sequence[float] | npt.NDArray[np.float64]
# P is "symmetric" while max|P − Pᵀ| <= this × max|P|; Joseph form keeps it
# there to rounding (~1e-16), so anything larger means the numbers broke.
SYMMETRY_RTOL = 1e-8


class _KalmanFilter(Protocol):
    """What this module uses of filterpy's KalmanFilter (filterpy ships no types): float64 arrays,
    x and y as columns."""

    x: npt.NDArray[np.float64]
    P: npt.NDArray[np.float64]
    x_prior: npt.NDArray[np.float64]
    P_prior: npt.NDArray[np.float64]
    x_post: npt.NDArray[np.float64]
    P_post: npt.NDArray[np.float64]
    F: npt.NDArray[np.float64]
    Q: npt.NDArray[np.float64]
    R: npt.NDArray[np.float64]
    y: npt.NDArray[np.float64]
    S: npt.NDArray[np.float64]

    def predict(self) -> None: ...

    def update(self, z: npt.NDArray[np.float64], R: npt.NDArray[np.float64] | None = None,
               H: npt.NDArray[np.float64] | None = None) -> None: ...


def appendix_c_noise_sigma_mps2(*, noise_density_mps2_per_sqrt_hz: float, bandwidth_hz: float) -> float:
    """σ = noise density · √(1.6 · BW), Appendix C (1.6 ≈ the noise bandwidth of the sensor's filter)."""
    if noise_density_mps2_per_sqrt_hz < 0 or bandwidth_hz <= 0:
        raise ValueError('noise density must be >= 0 and bandwidth > 0')
    return noise_density_mps2_per_sqrt_hz * math.sqrt(1.6 * bandwidth_hz)


def noise_sigma_from_static_mps2(measured_mps2: npt.ArrayLike, *, segment_id: npt.ArrayLike | None = None,
                                 min_samples: int = 20) -> npt.NDArray[np.float64]:
    """Per-axis white-noise σ from samples taken with the table at rest.

    At rest the input is gravity alone, constant within a hold, so the scatter
    of each axis about its hold's mean is the noise. Several holds (different
    legs see gravity differently) are pooled about their own means:
    σ² = Σ_holds Σ (z − z̄_hold)² / (N − n_holds).
    """
    z = np.asarray(measured_mps2, dtype=float).reshape(-1, DIM_Z)
    ids = np.zeros(len(z), dtype=int) if segment_id is None else np.asarray(segment_id)
    noise = StaticNoise()
    noise.add(z, segment_id=ids)
    return noise.sigma_mps2(min_samples=min_samples)


class StaticNoise:
    """noise_sigma_from_static_mps2 fed piece by piece: a hold may span several pieces.

    Per hold the count, mean and Σ (z − z̄)² are kept and merged across pieces
    (Chan et al.: M2 = M2_a + M2_b + δ² n_a n_b / n), so a long run needs
    memory per hold, not per sample.
    """

    def __init__(self) -> None:
        # id → (n, mean (3,), M2 (3,))
        self._holds: dict[int, tuple[int, npt.NDArray[np.float64], npt.NDArray[np.float64]]] = {}

    def add(self, measured_mps2: npt.ArrayLike, *, segment_id: npt.ArrayLike) -> None:
        z = np.asarray(measured_mps2, dtype=float).reshape(-1, DIM_Z)
        ids = np.asarray(segment_id)
        if len(ids) != len(z):
            raise ValueError('segment_id must have one entry per sample')
        if not len(z):
            return
        unique, inverse = np.unique(ids, return_inverse=True)
        sums = np.zeros((len(unique), DIM_Z))
        np.add.at(sums, inverse, z)
        counts = np.bincount(inverse)
        means = sums / counts[:, None]
        m2 = np.zeros((len(unique), DIM_Z))
        np.add.at(m2, inverse, (z - means[inverse]) ** 2)
        for k, hold in enumerate(unique.tolist()):
            n_b, mean_b, m2_b = int(counts[k]), means[k], m2[k]
            if hold in self._holds:
                n_a, mean_a, m2_a = self._holds[hold]
                n = n_a + n_b
                delta = mean_b - mean_a
                self._holds[hold] = (n, mean_a + delta * (n_b / n), m2_a + m2_b + delta ** 2 * (n_a * n_b / n))
            else:
                self._holds[hold] = (n_b, mean_b, m2_b)

    @property
    def n_samples(self) -> int:
        return sum(n for n, _, _ in self._holds.values())

    def sigma_mps2(self, *, min_samples: int = 20) -> npt.NDArray[np.float64]:
        n_samples, n_holds = self.n_samples, len(self._holds)
        if n_samples - n_holds < min_samples:
            raise ValueError(f'only {n_samples} static samples in {n_holds} hold(s); '
                             f'need at least {min_samples} degrees of freedom for the noise estimate')
        m2: npt.NDArray[np.float64] = np.sum([m2 for _, _, m2 in self._holds.values()], axis=0)
        return np.sqrt(m2 / (n_samples - n_holds))


def saturated_readings(measured_mps2: npt.ArrayLike, *, sensor_range_mps2: float | None) -> npt.NDArray[np.bool_]:
    """(N,) bool: a reading with an axis at or beyond the range is clipped (the filter does not use it)."""
    z = np.asarray(measured_mps2, dtype=float)
    if sensor_range_mps2 is None:
        return np.zeros(z.shape[:-1], dtype=bool)
    saturated: npt.NDArray[np.bool_] = np.any(np.abs(z) >= sensor_range_mps2, axis=-1)
    return saturated


@dataclass(frozen=True, kw_only=True)
class PriorSigma:
    """1σ of the prior about nominal_state(); P0 = diag(σ0²)."""

    misalign_rad: float = 0.1
    scale: float = 0.1
    bias_mps2: float = 1.0

    def covariance(self) -> npt.NDArray[np.float64]:
        sigma = np.empty(N_PARAMETERS)
        sigma[MISALIGN_SLICE], sigma[SCALE_SLICE], sigma[BIAS_SLICE] = self.misalign_rad, self.scale, self.bias_mps2
        if not np.all(sigma > 0) or not np.all(np.isfinite(sigma)):
            raise ValueError(f'prior sigmas must be finite and > 0, got {self}')
        return np.diag(sigma ** 2)


@dataclass(frozen=True, kw_only=True, eq=False)
class EstimateResult:
    """Where the estimate stands: posterior state and covariance plus the bookkeeping."""

    state: npt.NDArray[np.float64]                 # (12,), eq. 2.55 order, SI units
    covariance: npt.NDArray[np.float64]            # (12, 12) posterior P
    prior_state: npt.NDArray[np.float64]           # x0 the run started from
    prior_covariance: npt.NDArray[np.float64]      # P0 the run started from
    information_matrix: npt.NDArray[np.float64]    # Σ Hᵀ R⁻¹ H over the used samples, without the prior
    noise_sigma_mps2: npt.NDArray[np.float64]      # (3,) σ of R when the last sample was used
    n_used: int
    n_saturated: int

    @property
    def sigma(self) -> npt.NDArray[np.float64]:
        return np.sqrt(np.diag(self.covariance))


@dataclass(frozen=True, kw_only=True, eq=False)
class BatchHistory:
    """The sequential filter's trajectory at every ``stride``-th used sample of a batch.

    Row c describes chunk c of ``stride`` used samples: ``sample_index`` is the
    index (into the batch's input arrays) of the chunk's last sample, after
    which ``state``/``sigma`` hold; ``innovation_mps2`` and
    ``innovation_sigma_mps2`` belong to the chunk's first sample,
    y = z − H x⁻ with S = H P⁻ Hᵀ + R against the estimate before it: exactly
    what the sequential filter computes at that sample.
    """

    sample_index: npt.NDArray[np.intp]             # (K,)
    state: npt.NDArray[np.float64]                 # (K, 12)
    sigma: npt.NDArray[np.float64]                 # (K, 12)
    innovation_sample_index: npt.NDArray[np.intp]  # (K,)
    innovation_mps2: npt.NDArray[np.float64]       # (K, 3)
    innovation_sigma_mps2: npt.NDArray[np.float64]  # (K, 3) √diag(S)


def _as_noise_sigma(noise_sigma_mps2: NoiseSigma) -> npt.NDArray[np.float64]:
    sigma = np.broadcast_to(np.asarray(noise_sigma_mps2, dtype=float), (DIM_Z,)).copy()
    if not np.all(np.isfinite(sigma)) or not np.all(sigma > 0):
        raise ValueError(f'noise sigma must be finite and > 0, got {noise_sigma_mps2!r}')
    return sigma


def _as_process_noise(process_noise: npt.ArrayLike | None) -> npt.NDArray[np.float64]:
    if process_noise is None:
        return np.zeros((N_PARAMETERS, N_PARAMETERS))
    q = np.asarray(process_noise, dtype=float)
    if q.ndim <= 1:
        q = np.diag(np.broadcast_to(q, (N_PARAMETERS,)))
    if q.shape != (N_PARAMETERS, N_PARAMETERS) or not np.all(np.isfinite(q)):
        raise ValueError('process_noise must be a scalar, 12 variances or a 12x12 matrix per sample')
    if not np.allclose(q, q.T) or np.min(np.linalg.eigvalsh(q)) < 0:
        raise ValueError('process_noise must be symmetric positive semi-definite')
    return q


def check_covariance(covariance: npt.ArrayLike, *, what: str) -> None:
    """Raise EstimatorError unless ``covariance`` is finite, symmetric and positive definite."""
    p = np.asarray(covariance)
    if p.shape != (N_PARAMETERS, N_PARAMETERS) or not np.all(np.isfinite(p)):
        raise EstimatorError(f'{what}: covariance is not a finite {N_PARAMETERS}x{N_PARAMETERS} matrix')
    scale = np.max(np.abs(p))
    asymmetry = np.max(np.abs(p - p.T))
    if asymmetry > SYMMETRY_RTOL * scale:
        raise EstimatorError(f'{what}: covariance is not symmetric (max |P − Pᵀ| = {asymmetry:.3g}, '
                             f'max |P| = {scale:.3g})')
    try:
        np.linalg.cholesky(p)
    except np.linalg.LinAlgError:
        low = float(np.min(np.linalg.eigvalsh(0.5 * (p + p.T))))
        raise EstimatorError(f'{what}: covariance is not positive definite (smallest eigenvalue {low:.3g})') from None


class ErrorStateEstimator:
    """The 12-state filter; see the module docstring. Not thread-safe.

    Typical use::

        est = ErrorStateEstimator(noise_sigma_mps2=0.113)
        est.update(measured_mps2=z, reference_mps2=a)            # live, one pair
        est.update_batch(measured_mps2=Z, reference_mps2=A)      # replay, N pairs
        result = est.result()                                    # EstimateResult
    """

    def __init__(self, *, noise_sigma_mps2: NoiseSigma, prior_sigma: PriorSigma = PriorSigma(),
                 prior_state: npt.ArrayLike | None = None, prior_covariance: npt.ArrayLike | None = None,
                 process_noise: npt.ArrayLike | None = None,
                 sensor_range_mps2: float | None = None) -> None:
        """``prior_covariance`` overrides ``prior_sigma``; ``process_noise`` is Q per sample (variances);
        ``sensor_range_mps2`` (if given) marks any reading with an axis at or beyond it as saturated."""
        x0 = nominal_state() if prior_state is None else np.asarray(prior_state, dtype=float).copy()
        p0 = prior_sigma.covariance() if prior_covariance is None else np.asarray(prior_covariance, dtype=float).copy()
        if x0.shape != (N_PARAMETERS,) or not np.all(np.isfinite(x0)):
            raise EstimatorError(f'prior state must be {N_PARAMETERS} finite numbers')
        check_covariance(p0, what='prior')
        self._prior_state, self._prior_covariance = x0, p0
        self._noise_sigma = _as_noise_sigma(noise_sigma_mps2)
        self._q = _as_process_noise(process_noise)
        self._sensor_range_mps2 = sensor_range_mps2
        self._kf: _KalmanFilter = KalmanFilter(dim_x=N_PARAMETERS, dim_z=DIM_Z)
        self._kf.x = x0.reshape(-1, 1).copy()
        self._kf.P = p0.copy()
        self._kf.x_prior, self._kf.P_prior = self._kf.x.copy(), p0.copy()
        self._kf.x_post, self._kf.P_post = self._kf.x.copy(), p0.copy()
        self._kf.F = np.eye(N_PARAMETERS)      # constant errors: x_k = x_{k-1}
        self._kf.Q = self._q.copy()
        self._kf.R = np.diag(self._noise_sigma ** 2)
        self._information = np.zeros((N_PARAMETERS, N_PARAMETERS))
        self._batch_information: tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]] | None = None
        self._n_used = 0
        self._n_saturated = 0
        self.last_batch_used_index: int | None = None   # in the last update_batch's pairs

    # ------------------------------------------------------------------ state

    @property
    def state(self) -> npt.NDArray[np.float64]:
        return self._kf.x[:, 0].copy()

    @property
    def covariance(self) -> npt.NDArray[np.float64]:
        return self._kf.P.copy()

    @property
    def predicted_state(self) -> npt.NDArray[np.float64]:
        """x⁻ of the last update, before the measurement (filterpy's x_prior; a batch's starting state)."""
        return self._kf.x_prior[:, 0].copy()

    @property
    def predicted_covariance(self) -> npt.NDArray[np.float64]:
        """P⁻ of the last update (filterpy's P_prior)."""
        return self._kf.P_prior.copy()

    @property
    def initial_state(self) -> npt.NDArray[np.float64]:
        """x0 the run started from."""
        return self._prior_state.copy()

    @property
    def initial_covariance(self) -> npt.NDArray[np.float64]:
        """P0 the run started from: what unobservable directions fall back to."""
        return self._prior_covariance.copy()

    @property
    def innovation_mps2(self) -> npt.NDArray[np.float64]:
        """y = z − H x⁻ of the last sequential update (eq. 2.45)."""
        return self._kf.y[:, 0].copy()

    @property
    def innovation_covariance(self) -> npt.NDArray[np.float64]:
        """S = H P⁻ Hᵀ + R of the last sequential update."""
        return np.array(self._kf.S, dtype=float)

    def last_innovation(self, *, measured_mps2: npt.ArrayLike,
                        reference_mps2: npt.ArrayLike) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """(y, S) of the last pair folded in, from the posterior alone: what ``update`` would have left in
        innovation_mps2 / innovation_covariance had that pair come last on its own, also after update_batch.

        With A = H P⁻ Hᵀ, S = A + R and the posterior P: B = H P Hᵀ = A − A S⁻¹ A = A S⁻¹ R, so
        R S⁻¹ = I − B R⁻¹ =: G; and the posterior residual r = z − H x = R S⁻¹ y. Hence
        y = G⁻¹ r and S = G⁻¹ R: 3×3 work, no second solve of the 12 states.
        """
        z = np.asarray(measured_mps2, dtype=float).reshape(DIM_Z)
        h = measurement_matrix(np.asarray(reference_mps2, dtype=float).reshape(DIM_Z))
        r_var = self._noise_sigma ** 2
        b = h @ self._kf.P @ h.T
        g = np.eye(DIM_Z) - b / r_var[None, :]
        residual = z - h @ self._kf.x[:, 0]
        y = np.asarray(np.linalg.solve(g, residual), dtype=np.float64)
        s = np.linalg.solve(g, np.diag(r_var))
        return y, np.asarray(0.5 * (s + s.T), dtype=np.float64)

    @property
    def information_matrix(self) -> npt.NDArray[np.float64]:
        return self._information.copy()

    @property
    def noise_sigma_mps2(self) -> npt.NDArray[np.float64]:
        return self._noise_sigma.copy()

    @property
    def n_used(self) -> int:
        return self._n_used

    @property
    def n_saturated(self) -> int:
        return self._n_saturated

    @property
    def has_process_noise(self) -> bool:
        return bool(np.any(self._q))

    def set_noise_sigma_mps2(self, noise_sigma_mps2: NoiseSigma) -> None:
        """R = diag(σ²) for the samples that follow (e.g. once the first static hold has measured σ)."""
        self._noise_sigma = _as_noise_sigma(noise_sigma_mps2)
        self._kf.R = np.diag(self._noise_sigma ** 2)

    def set_state(self, *, state: npt.ArrayLike, covariance: npt.ArrayLike) -> None:
        """Replace x and P (e.g. to resume a run); the covariance is checked first."""
        x = np.asarray(state, dtype=float)
        if x.shape != (N_PARAMETERS,) or not np.all(np.isfinite(x)):
            raise EstimatorError(f'state must be {N_PARAMETERS} finite numbers')
        check_covariance(covariance, what='set_state')
        self._kf.x = x.reshape(-1, 1).copy()
        self._kf.P = np.array(covariance, dtype=float)

    def result(self) -> EstimateResult:
        return EstimateResult(state=self.state, covariance=self.covariance, prior_state=self._prior_state.copy(),
                              prior_covariance=self._prior_covariance.copy(),
                              information_matrix=self.information_matrix, noise_sigma_mps2=self.noise_sigma_mps2,
                              n_used=self._n_used, n_saturated=self._n_saturated)

    # ------------------------------------------------------------------ sequential path

    def _is_saturated(self, z: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        return saturated_readings(z, sensor_range_mps2=self._sensor_range_mps2)

    def update(self, *, measured_mps2: npt.ArrayLike, reference_mps2: npt.ArrayLike, saturated: bool = False) -> bool:
        """One (z, a) pair. Returns False (and counts it) when the reading is saturated and so not used."""
        z = np.asarray(measured_mps2, dtype=float).reshape(DIM_Z)
        a = np.asarray(reference_mps2, dtype=float).reshape(DIM_Z)
        if saturated or self._is_saturated(z):
            # A clipped reading is not z = M a − β + v; using it would bias every parameter.
            self._n_saturated += 1
            return False
        x_before, p_before = self._kf.x.copy(), self._kf.P.copy()
        kf = self._kf
        H = measurement_matrix(a)              # H_k, eq. 2.57: H x = M a − β
        kf.predict()                           # x⁻ = F x (2.50, F = I);  P⁻ = F P Fᵀ + Q (2.51)
        try:
            check_covariance(kf.P, what=f'update {self._n_used + 1} (prior P⁻)')
        except EstimatorError:
            kf.x, kf.P = x_before, p_before
            raise
        kf.update(z.reshape(DIM_Z, 1), H=H)    # y = z − H x⁻ (2.45);  S = H P⁻ Hᵀ + R
        #                                        K = P⁻ Hᵀ S⁻¹ (2.52);   x = x⁻ + K y (2.53)
        #                                        P = (I − KH) P⁻ (I − KH)ᵀ + K R Kᵀ (Joseph form of 2.54)
        try:
            self._check(what=f'update {self._n_used + 1}')
        except EstimatorError:
            kf.x, kf.P = x_before, p_before    # keep the last good estimate for inspection
            raise
        kf.P = 0.5 * (kf.P + kf.P.T)           # remove the rounding asymmetry (checked above to be tiny)
        r_inv = 1.0 / self._noise_sigma ** 2
        self._information += H.T @ (r_inv[:, None] * H)   # Σ Hᵀ R⁻¹ H
        self._n_used += 1
        return True

    def _check(self, *, what: str) -> None:
        if not np.all(np.isfinite(self._kf.x)):
            raise EstimatorError(f'{what}: the state went non-finite ({self._kf.x[:, 0]}); '
                                 'a measurement or reference was NaN/inf or the covariance broke')
        check_covariance(self._kf.P, what=what)

    # ------------------------------------------------------------------ batch path

    def update_batch(self, *, measured_mps2: npt.ArrayLike, reference_mps2: npt.ArrayLike,
                     saturated: npt.ArrayLike | None = None, history_stride: int = 0) -> BatchHistory | None:
        """N pairs at once, the same result as N calls of ``update``.

        ``saturated`` (N,) bool marks readings not to use (they are counted).
        With ``history_stride`` = k > 0 the filter's state and σ after every
        k-th used sample are returned (BatchHistory); memory ~1.2 kB per row.
        With Q ≠ 0 the information form does not apply and the samples go
        through the sequential path one by one (slower, same answer).
        """
        z = np.asarray(measured_mps2, dtype=float).reshape(-1, DIM_Z)
        a = np.asarray(reference_mps2, dtype=float).reshape(-1, DIM_Z)
        if len(z) != len(a):
            raise ValueError(f'{len(z)} measurements but {len(a)} references')
        skip = self._is_saturated(z)
        if saturated is not None:
            flags = np.asarray(saturated, dtype=bool).reshape(-1)
            if len(flags) != len(z):
                raise ValueError('saturated must have one flag per sample')
            skip = skip | flags
        used_in_batch = np.flatnonzero(~skip)
        # Which of the batch's pairs was used last (None: none was): the node's ErrorState is its.
        self.last_batch_used_index = int(used_in_batch[-1]) if len(used_in_batch) else None
        if self.has_process_noise:
            return self._update_batch_sequential(z, a, skip, history_stride)
        used = np.flatnonzero(~skip)
        if not np.all(np.isfinite(z[used])) or not np.all(np.isfinite(a[used])):
            bad = used[~np.all(np.isfinite(np.c_[z[used], a[used]]), axis=1)]
            raise EstimatorError(f'update_batch: a measurement or reference is NaN/inf (first at sample {int(bad[0])})')
        # Error-state form: with δx = x − x0 the prior mean of δx is 0, so
        # δx = (P0⁻¹ + Σ Hᵀ R⁻¹ H)⁻¹ Σ Hᵀ R⁻¹ (z − H x0). The residuals z − H x0 are
        # ~100 times smaller than z, which keeps the sums free of cancellation.
        w = 1.0 / self._noise_sigma                                   # R^{-1/2}
        x0, p0 = self._kf.x[:, 0].copy(), self._kf.P.copy()
        h = measurement_matrices(a[used])                             # H_k, (M, 3, 12)
        hw = h * w[None, :, None]                                     # R^{-1/2} H
        rw = (z[used] - h @ x0) * w[None, :]                          # R^{-1/2} (z − H x0), (M, 3)
        # Λ0 = P⁻¹. After a batch the posterior Λ is kept with the P it belongs to, so a run fed in
        # pieces adds up information instead of inverting P back each time (which loses ~1e-11 a piece).
        kept = self._batch_information
        lam0 = (kept[1] if kept is not None and kept[0] is self._kf.P
                else _spd_inverse(p0, what='update_batch (current P)'))
        rows = hw.reshape(-1, N_PARAMETERS)
        d_lam = rows.T @ rows                                         # Σ Hᵀ R⁻¹ H
        d_eta = rows.T @ rw.reshape(-1)                               # Σ Hᵀ R⁻¹ (z − H x0)
        history = None
        if history_stride > 0 and len(used):
            history = self._history(used, hw, rw, lam0, x0, history_stride)
        dx, p = _solve_information(lam0 + d_lam, d_eta, what='update_batch')
        x = x0 + dx                                                   # x = x0 + δx
        kf = self._kf
        kf.x_prior, kf.P_prior = x0.reshape(-1, 1), p0            # the batch's prior is the state it started from
        kf.x, kf.P = x.reshape(-1, 1), p
        kf.x_post, kf.P_post = kf.x.copy(), kf.P.copy()
        self._batch_information = (kf.P, lam0 + d_lam)   # valid while kf.P is this very array
        self._information += d_lam
        self._n_used += len(used)
        self._n_saturated += int(np.count_nonzero(skip))
        return history

    def _history(self, used: npt.NDArray[np.intp], hw: npt.NDArray[np.float64], rw: npt.NDArray[np.float64],
                 lam0: npt.NDArray[np.float64], x0: npt.NDArray[np.float64], stride: int) -> BatchHistory:
        """Estimate after each chunk of ``stride`` used samples (error-state information form as in update_batch)."""
        m = len(used)
        n_chunks = -(-m // stride)
        pad = n_chunks * stride - m
        # Chunk sums by one batched matmul: pad with zero rows (they add nothing).
        hw_p = np.concatenate([hw, np.zeros((pad, DIM_Z, N_PARAMETERS))]).reshape(n_chunks, stride * DIM_Z, -1)
        rw_p = np.concatenate([rw, np.zeros((pad, DIM_Z))]).reshape(n_chunks, stride * DIM_Z)
        lam = np.cumsum(np.matmul(hw_p.transpose(0, 2, 1), hw_p), axis=0) + lam0        # Λ after each chunk
        eta = np.cumsum(np.matmul(hw_p.transpose(0, 2, 1), rw_p[:, :, None])[:, :, 0], axis=0)   # Σ Hᵀ R⁻¹ (z − H x0)
        scale = 1.0 / np.sqrt(np.einsum('cii->ci', lam))                                  # Jacobi scaling
        lam_s = lam * scale[:, :, None] * scale[:, None, :]
        try:
            np.linalg.cholesky(lam_s)                                                    # SPD check
        except np.linalg.LinAlgError:
            raise EstimatorError('update_batch history: information matrix not positive definite') from None
        p = np.linalg.inv(lam_s) * scale[:, :, None] * scale[:, None, :]                 # P = Λ⁻¹
        x = x0 + np.matmul(p, eta[:, :, None])[:, :, 0]                                  # x = x0 + P η
        # The first sample of chunk c is updated from the estimate after chunk c−1.
        x_before = np.vstack([x0[None, :], x[:-1]])
        p_before = np.concatenate([np.linalg.inv(lam0)[None], p[:-1]])
        first = np.arange(n_chunks) * stride
        sigma_r = self._noise_sigma
        h_first = hw[first] * sigma_r[None, :, None]                                     # un-whiten: H
        residual0 = rw[first] * sigma_r[None, :]                                         # z − H x0
        innovation = residual0 - np.matmul(h_first, (x_before - x0)[:, :, None])[:, :, 0]  # y = z − H x⁻
        s = np.matmul(np.matmul(h_first, p_before), h_first.transpose(0, 2, 1)) + np.diag(sigma_r ** 2)
        last = np.minimum(first + stride, m) - 1
        return BatchHistory(sample_index=used[last], state=x, sigma=np.sqrt(np.einsum('cii->ci', p)),
                            innovation_sample_index=used[first], innovation_mps2=innovation,
                            innovation_sigma_mps2=np.sqrt(np.einsum('cii->ci', s)))

    def _update_batch_sequential(self, z: npt.NDArray[np.float64], a: npt.NDArray[np.float64],
                                 skip: npt.NDArray[np.bool_], stride: int) -> BatchHistory | None:
        rows = []
        first_index, first_y, first_s = -1, np.zeros(DIM_Z), np.zeros(DIM_Z)
        count, last_index = 0, -1
        for i in range(len(z)):
            if not self.update(measured_mps2=z[i], reference_mps2=a[i], saturated=bool(skip[i])):
                continue
            if stride > 0 and count % stride == 0:
                first_index, first_y = i, self.innovation_mps2
                first_s = np.sqrt(np.diag(self.innovation_covariance))
            if stride > 0 and count % stride == stride - 1:
                rows.append((i, first_index, self.state, np.sqrt(np.diag(self._kf.P)), first_y, first_s))
            count, last_index = count + 1, i
        if stride <= 0 or count == 0:
            return None
        if count % stride != 0:   # a last, partial chunk
            rows.append((last_index, first_index, self.state, np.sqrt(np.diag(self._kf.P)), first_y, first_s))
        cols = list(zip(*rows))
        return BatchHistory(sample_index=np.array(cols[0]), innovation_sample_index=np.array(cols[1]),
                            state=np.array(cols[2]), sigma=np.array(cols[3]), innovation_mps2=np.array(cols[4]),
                            innovation_sigma_mps2=np.array(cols[5]))


def _cholesky_upper(matrix: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """LAPACK dpotrf, upper, as scipy.linalg.cho_factor calls it (the same bits) without its checks and
    wrappers (~0.5 ms of Python per poll of the live estimator); LinAlgError when not positive definite."""
    factor, info = scipy.linalg.lapack.dpotrf(matrix, lower=False, clean=False)
    if info != 0:
        raise np.linalg.LinAlgError(f'dpotrf info {info}: not positive definite')
    return np.asarray(factor, dtype=np.float64)


def _cholesky_solve(factor: npt.NDArray[np.float64], rhs: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """LAPACK dpotrs with _cholesky_upper's factor: scipy.linalg.cho_solve's result, bit for bit."""
    x, info = scipy.linalg.lapack.dpotrs(factor, rhs, lower=False)
    if info != 0:
        raise ValueError(f'dpotrs info {info}')
    return np.asarray(x, dtype=np.float64)


def _spd_inverse(matrix: npt.NDArray[np.float64], *, what: str) -> npt.NDArray[np.float64]:
    check_covariance(matrix, what=what)
    scale = 1.0 / np.sqrt(np.diag(matrix))
    factor = _cholesky_upper(matrix * scale[:, None] * scale[None, :])
    inv = _cholesky_solve(factor, np.eye(len(matrix))) * scale[:, None] * scale[None, :]
    return 0.5 * (inv + inv.T)


def _solve_information(lam: npt.NDArray[np.float64], eta: npt.NDArray[np.float64], *,
                       what: str) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Λ⁻¹ η and P = Λ⁻¹ by Cholesky of the Jacobi-scaled Λ (units differ by ~10⁴ between columns)."""
    if not np.all(np.isfinite(lam)) or not np.all(np.isfinite(eta)):
        raise EstimatorError(f'{what}: information matrix or vector is not finite')
    diag = np.diag(lam)
    if np.any(diag <= 0):
        raise EstimatorError(f'{what}: information matrix has a non-positive diagonal')
    scale = 1.0 / np.sqrt(diag)
    try:
        factor = _cholesky_upper(lam * scale[:, None] * scale[None, :])
    except np.linalg.LinAlgError:
        raise EstimatorError(f'{what}: information matrix is not positive definite') from None
    x = scale * _cholesky_solve(factor, scale * eta)
    p = _cholesky_solve(factor, np.eye(len(lam))) * scale[:, None] * scale[None, :]
    p = 0.5 * (p + p.T)
    if not np.all(np.isfinite(x)) or not np.all(np.isfinite(p)):
        raise EstimatorError(f'{what}: the state or covariance went non-finite')
    check_covariance(p, what=what)
    return x, p
