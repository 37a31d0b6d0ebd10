"""Batch weighted least squares of the eq. 2.57 model: the Kalman filter's independent check.

With a constant state (Q = 0) the Kalman filter's posterior is the minimiser of

    J(x) = (x − x0)ᵀ P0⁻¹ (x − x0) + Σ_k (z_k − H_k x)ᵀ R⁻¹ (z_k − H_k x),

i.e. weighted least squares with the prior as a pseudo-measurement x0 = x + e,
e ~ N(0, P0). This module solves it another way than the filter does: stack
the whitened rows [L⁻¹; R^{-1/2} H_k] x = [L⁻¹ x0; R^{-1/2} z_k] (P0 = L Lᵀ)
and solve by QR (no normal equations), covariance (AᵀA)⁻¹ = R_qr⁻¹ R_qr⁻ᵀ.
It is the generalisation to twelve unknowns of the thesis's single-axis LS
(eq. 2.11–2.16) and with a flat prior reduces to it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg

from calib_rig.core.error_model import measurement_matrices
from calib_rig.core.parameters import N_PARAMETERS


@dataclass(frozen=True, kw_only=True, eq=False)
class WlsResult:
    state: npt.NDArray[np.float64]          # (12,)
    covariance: npt.NDArray[np.float64]     # (12, 12)
    n_used: int
    residual_chi2: float       # Σ (z − H x)ᵀ R⁻¹ (z − H x) at the solution (data rows only)

    @property
    def sigma(self) -> npt.NDArray[np.float64]:
        return np.sqrt(np.diag(self.covariance))

    @property
    def dof(self) -> int:
        return 3 * self.n_used - N_PARAMETERS


def solve_wls(*, measured_mps2: npt.ArrayLike, reference_mps2: npt.ArrayLike,
              noise_sigma_mps2: float | Sequence[float] | npt.NDArray[np.float64], prior_state: npt.ArrayLike,
              prior_covariance: npt.ArrayLike, saturated: npt.ArrayLike | None = None) -> WlsResult:
    """Minimise J(x) of the module docstring. ``noise_sigma_mps2``: scalar, (3,) or per sample (N, 3)."""
    z = np.asarray(measured_mps2, dtype=float).reshape(-1, 3)
    a = np.asarray(reference_mps2, dtype=float).reshape(-1, 3)
    sigma = np.broadcast_to(np.asarray(noise_sigma_mps2, dtype=float), z.shape)
    keep = np.ones(len(z), dtype=bool) if saturated is None else ~np.asarray(saturated, dtype=bool)
    z, a, sigma = z[keep], a[keep], sigma[keep]
    x0 = np.asarray(prior_state, dtype=float)
    lower = np.linalg.cholesky(np.asarray(prior_covariance, dtype=float))           # P0 = L Lᵀ
    prior_rows = scipy.linalg.solve_triangular(lower, np.eye(N_PARAMETERS), lower=True)   # L⁻¹
    data_rows = (measurement_matrices(a) / sigma[:, :, None]).reshape(-1, N_PARAMETERS)    # R^{-1/2} H
    design = np.vstack([prior_rows, data_rows])
    target = np.concatenate([prior_rows @ x0, (z / sigma).reshape(-1)])
    q, r = np.linalg.qr(design, mode='reduced')                                     # A = Q R
    x = scipy.linalg.solve_triangular(r, q.T @ target)                              # R x = Qᵀ b
    r_inv = scipy.linalg.solve_triangular(r, np.eye(N_PARAMETERS))
    covariance = r_inv @ r_inv.T                                                    # (AᵀA)⁻¹ = R⁻¹R⁻ᵀ
    residual = (z - measurement_matrices(a) @ x) / sigma                           # R^{-1/2}(z − H x)
    return WlsResult(state=x, covariance=0.5 * (covariance + covariance.T), n_used=len(z),
                     residual_chi2=float(np.sum(residual ** 2)))
