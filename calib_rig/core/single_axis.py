"""The thesis's single-axis mode (§2.1.1, eq. 2.6–2.30): straight-line least squares per axis.

With axis i along the inward radial direction the input is a_i = ω² r on i
only (plus gravity on the vertical axis, and α r on the tangential one while
ramping). Least-squares lines against a_i then give (eq. 2.7, 2.9, 2.10):

    z_i = SF_i a_i + b_i            slope: scale_i,         b_i = −β_i + θ_ik a_k
    z_j = θ_ji a_i + b_j            slope: misalign_ji      (θ_ji: z_j's response to a_i, eq. 2.57)
    z_k = θ_ki a_i + b_k            slope: misalign_ki

The intercept is what the thesis calls −β (eq. 2.7); in the full model it
also holds the constant inputs' terms (θ_ik g on the vertical axis k), so it
equals −β_i only for a perfectly aligned sensor. ``bias_mps2`` reports −b_i
with that caveat. Only samples taken at constant speed should be fitted
(the thesis assumes α r = 0; a ramp's α r on the tangential axis would enter
that axis's line through SF_j), see ``hold_mask``.

Names follow eq. 2.57: misalign_ji multiplies a_i in z_j. The thesis's eq.
2.9 writes the same coefficient θ_ij ("of the j axis with respect to i").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

AXES = ('x', 'y', 'z')


@dataclass(frozen=True, kw_only=True)
class LineFit:
    """y = slope · x + intercept by eq. 2.29–2.30, with the LS covariance σ² (XᵀX)⁻¹."""

    slope: float
    intercept: float
    slope_sigma: float
    intercept_sigma: float
    residual_sigma: float
    n_samples: int


def line_fit(x: npt.ArrayLike, y: npt.ArrayLike, *, noise_sigma: float | None = None) -> LineFit:
    """Least-squares line (eq. 2.11–2.16 solved in closed form, eq. 2.29–2.30).

    ``noise_sigma`` None: the σ of y is estimated from the residuals (N − 2 dof).
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    n = len(x)
    if n < 3 or len(y) != n:
        raise ValueError('need at least 3 (x, y) pairs of equal length')
    sx, sy, sxx = x.sum(), y.sum(), (x * x).sum()
    # Eq. 2.29–2.30 in centred form: the raw sums cancel catastrophically when x̄² ≫ var(x).
    xm, ym = sx / n, sy / n
    sxx_c = np.sum((x - xm) ** 2)                                # N²σ_x²/N = |M|/N, eq. 2.22
    if sxx_c <= 0:
        raise ValueError('x does not vary: the slope is undetermined (|M| = 0, eq. 2.18)')
    slope = float(np.sum((x - xm) * (y - ym)) / sxx_c)           # a, eq. 2.25 / 2.29
    intercept = float(ym - slope * xm)                           # b, eq. 2.26 / 2.30
    residual = y - (slope * x + intercept)
    residual_sigma = float(np.sqrt(np.sum(residual ** 2) / (n - 2)))
    sigma = residual_sigma if noise_sigma is None else float(noise_sigma)
    # (XᵀX)⁻¹ = [[N, −Σx], [−Σx, Σx²]] / |M|, |M| = N Σx² − (Σx)² = N · Σ(x − x̄)²
    det = n * sxx_c
    return LineFit(slope=slope, intercept=intercept, slope_sigma=sigma * float(np.sqrt(n / det)),
                   intercept_sigma=sigma * float(np.sqrt(sxx / det)), residual_sigma=residual_sigma, n_samples=n)


@dataclass(frozen=True, kw_only=True)
class SingleAxisFit:
    axis: str                       # the radial axis i
    scale: LineFit                  # z_i against a_i: slope SF_i
    cross: dict[str, LineFit]       # 'misalign_ji' → z_j against a_i: slope θ_ji

    @property
    def scale_value(self) -> float:
        return self.scale.slope

    @property
    def bias_mps2(self) -> float:
        """−intercept: the thesis's β of eq. 2.7 (= β_i − θ_ik a_k for a constant input a_k on axis k)."""
        return -self.scale.intercept

    def values(self) -> dict[str, tuple[float, float]]:
        """Parameter name → (value, 1σ) for what this test determines."""
        out = {f'scale_{self.axis}': (self.scale.slope, self.scale.slope_sigma)}
        out.update({name: (fit.slope, fit.slope_sigma) for name, fit in self.cross.items()})
        return out


def hold_mask(alpha_rad_s2: npt.ArrayLike, *, tolerance_rad_s2: float = 1e-9) -> npt.NDArray[np.bool_]:
    """Samples at constant speed (|α| ≤ tolerance): those the single-axis LS assumes."""
    return np.abs(np.asarray(alpha_rad_s2, dtype=np.float64)) <= tolerance_rad_s2


def hold_mask_from_speed(stamp_ns: np.ndarray, omega_rad_s: np.ndarray, *, span_s: float = 0.1,
                         max_alpha_rad_s2: float = 0.05) -> np.ndarray:
    """Samples at constant speed from the measured table speed: |Δω| over ``span_s`` below α_max · span.

    What a live run has instead of the plan's idealised α: the reference's fitted ω. At
    0.05 rad/s² the tangential α r left on the tangential axis is 0.02 m/s² at 0.45 m.
    """
    t = np.asarray(stamp_ns, dtype=np.int64) * 1e-9
    w = np.asarray(omega_rad_s, dtype=float)
    lo = np.searchsorted(t, t - span_s / 2, side='left')
    hi = np.clip(np.searchsorted(t, t + span_s / 2, side='right') - 1, 0, len(t) - 1)
    dt = t[hi] - t[lo]
    alpha: npt.NDArray[np.float64] = np.divide(np.abs(w[hi] - w[lo]), dt, out=np.full(len(t), np.inf),
                                               where=dt > 0.5 * span_s)
    return alpha <= max_alpha_rad_s2


def fit_single_axis(*, axis: str, reference_mps2: npt.ArrayLike, measured_mps2: npt.ArrayLike,
                    noise_sigma_mps2: float | None = None) -> SingleAxisFit:
    """LS lines of all three outputs against the radial axis's input a_i (eq. 2.7, 2.9, 2.10)."""
    if axis not in AXES:
        raise ValueError(f'axis must be one of {AXES}, not {axis!r}')
    a = np.asarray(reference_mps2, dtype=float).reshape(-1, 3)
    z = np.asarray(measured_mps2, dtype=float).reshape(-1, 3)
    i = AXES.index(axis)
    scale = line_fit(a[:, i], z[:, i], noise_sigma=noise_sigma_mps2)
    cross = {f'misalign_{AXES[j]}{axis}': line_fit(a[:, i], z[:, j], noise_sigma=noise_sigma_mps2)
             for j in range(3) if j != i}
    return SingleAxisFit(axis=axis, scale=scale, cross=cross)


def single_axis_document(fit: SingleAxisFit, *, plan_name: str) -> dict[str, object]:
    """What ``single_axis.yaml`` in the run folder holds: each line's values with 1σ, and the caveat."""
    return {
        'format': 'calib_rig.single_axis/1',
        'plan': plan_name,
        'method': 'thesis single-axis mode, eq. 2.6-2.10: least-squares lines against the radial input',
        'radial_axis': fit.axis,
        'parameters': {name: {'value': value, 'sigma': sigma} for name, (value, sigma) in fit.values().items()},
        f'bias_{fit.axis}_thesis': {
            'value': fit.bias_mps2, 'sigma': fit.scale.intercept_sigma,
            'note': 'minus the intercept: beta_i - theta_ik a_k, equal to beta_i only for an aligned sensor'},
        'n_samples': fit.scale.n_samples,
        'residual_sigma_mps2': fit.scale.residual_sigma,
    }
