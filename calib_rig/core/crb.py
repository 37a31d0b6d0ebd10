"""What a plan will achieve, before anything moves: the Cramér–Rao bound of the eq. 2.57 model.

The model z_k = H(a_k) x + v_k, v_k ~ N(0, σ² I) is linear and Gaussian, so the
Fisher information of the run is Σ H_kᵀ R⁻¹ H_k and, with the prior, the best
achievable covariance is

    P_CRB = (P0⁻¹ + Σ_k H_kᵀ R⁻¹ H_k)⁻¹

which is also exactly the covariance the Kalman filter (Q = 0) ends with. Here
the sum runs over the plan's idealised trajectory sampled at the IMU rate, so
it predicts the run's σ up to the difference between the idealised and the
real table motion and between the assumed and the real noise.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Literal, TypeVar

import numpy as np
import numpy.typing as npt

from calib_rig.core.error_model import measurement_matrices
from calib_rig.core.estimator import NoiseSigma, PriorSigma
from calib_rig.core.parameters import N_PARAMETERS
from calib_rig.core.plan import (
    Hold,
    Plan,
    Ramp,
    Segment,
    reference_input_mps2,
    sample_trajectory,
    scale_holds,
    segment_timing,
)
from calib_rig.core.rig_model import ExtendedEstimate, ExtendedSums, RigDescription, estimate_extended

_PIECE = 16_384
_Found = TypeVar('_Found')


@dataclass(frozen=True, kw_only=True, eq=False)
class CrbPrediction:
    plan_name: str
    duration_s: float
    rate_hz: float
    n_samples: int
    noise_sigma_mps2: npt.NDArray[np.float64]      # (3,)
    information_matrix: npt.NDArray[np.float64]    # Σ Hᵀ R⁻¹ H, data only
    prior_covariance: npt.NDArray[np.float64]
    covariance: npt.NDArray[np.float64]            # (P0⁻¹ + information)⁻¹

    @property
    def sigma(self) -> npt.NDArray[np.float64]:
        return np.sqrt(np.diag(self.covariance))


def plan_reference_mps2(plan: Plan, *, rate_hz: float,
                        **table_kwargs: float) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """The sensor-frame input of every sample taken during a leg: (a (N, 3), leg index (N,))."""
    trajectory = sample_trajectory(plan, rate_hz=rate_hz)
    reference = reference_input_mps2(plan, trajectory, **table_kwargs)
    in_leg = trajectory.leg_index >= 0
    return reference[in_leg], trajectory.leg_index[in_leg]


def information_matrix_for_reference(reference_mps2: npt.ArrayLike, *,
                                     noise_sigma_mps2: NoiseSigma) -> npt.NDArray[np.float64]:
    """Σ Hᵀ R⁻¹ H for given sensor-frame inputs, R = diag(σ²).

    Summed over pieces of 16 Ki samples: the H blocks of a whole long plan at
    819.2 Hz would be hundreds of MB, far slower to allocate than to multiply.
    """
    w = 1.0 / np.broadcast_to(np.asarray(noise_sigma_mps2, dtype=float), (3,))
    reference = np.asarray(reference_mps2, dtype=float).reshape(-1, 3)
    information = np.zeros((N_PARAMETERS, N_PARAMETERS))
    for start in range(0, len(reference), _PIECE):
        rows = (measurement_matrices(reference[start:start + _PIECE]) * w[None, :, None]).reshape(-1, N_PARAMETERS)
        information += rows.T @ rows
    return information


def information_matrix_for_plan(plan: Plan, *, rate_hz: float, noise_sigma_mps2: NoiseSigma,
                                **table_kwargs: float) -> npt.NDArray[np.float64]:
    reference, _ = plan_reference_mps2(plan, rate_hz=rate_hz, **table_kwargs)
    return information_matrix_for_reference(reference, noise_sigma_mps2=noise_sigma_mps2)


def predict(plan: Plan, *, rate_hz: float, noise_sigma_mps2: NoiseSigma,
            prior_sigma: PriorSigma = PriorSigma(), prior_covariance: npt.ArrayLike | None = None) -> CrbPrediction:
    """The 1σ each parameter reaches if the run goes as planned."""
    reference, _ = plan_reference_mps2(plan, rate_hz=rate_hz)
    information = information_matrix_for_reference(reference, noise_sigma_mps2=noise_sigma_mps2)
    p0 = prior_sigma.covariance() if prior_covariance is None else np.asarray(prior_covariance, dtype=float)
    lam = np.linalg.inv(p0) + information                       # P_CRB⁻¹ = P0⁻¹ + Σ Hᵀ R⁻¹ H
    scale = 1.0 / np.sqrt(np.diag(lam))                         # Jacobi scaling: columns differ by ~10⁴
    covariance = np.linalg.inv(lam * scale[:, None] * scale[None, :]) * scale[:, None] * scale[None, :]
    return CrbPrediction(plan_name=plan.name, duration_s=plan.duration_s, rate_hz=rate_hz,
                         n_samples=len(reference),
                         noise_sigma_mps2=np.broadcast_to(np.asarray(noise_sigma_mps2, float), (3,)).copy(),
                         information_matrix=information, prior_covariance=p0,
                         covariance=0.5 * (covariance + covariance.T))


def predict_extended(plan: Plan, *, rate_hz: float, noise_sigma_mps2: NoiseSigma, rig: RigDescription,
                     gravity_uncertainty_mps2: float, prior_sigma: PriorSigma = PriorSigma()) -> ExtendedEstimate:
    """The extended estimate a plan will give (core.rig_model), before anything moves.

    The same selection as a run's (which rig terms the data determine, which are type-B), its σ
    (the CRB of the extended model: (P0⁻¹ + Σ AᵀR⁻¹A)⁻¹, A = [H | J]) and its budget, over the plan's
    idealised trajectory. The values are the prior's (no data): only σ, u_c and the selection
    mean anything. ȧ_ref is differenced from the idealised input, whose α steps at the ramps'
    corners where the run's windowed fit rounds them, so the time-offset σ is slightly optimistic.
    """
    sums = plan_extended_sums(plan, rate_hz=rate_hz, noise_sigma_mps2=noise_sigma_mps2)
    return estimate_extended(sums, rig=rig, gravity_uncertainty_mps2=gravity_uncertainty_mps2,
                             sensor_prior_sigma=np.sqrt(np.diag(prior_sigma.covariance())))


def plan_extended_sums(plan: Plan, *, rate_hz: float, noise_sigma_mps2: NoiseSigma) -> ExtendedSums:
    """Σ AᵀR⁻¹A of the extended model over the plan's idealised trajectory (predict_extended's data).

    The measured input is the reference itself (the model's noiseless reading at nominal), so the
    moments are 0: only the information matters. core.shared_rig stacks these for several blocks.
    """
    trajectory = sample_trajectory(plan, rate_hz=rate_hz)
    in_leg = trajectory.leg_index >= 0
    reference, legs = plan_reference_mps2(plan, rate_hz=rate_hz)
    stamps = np.rint(trajectory.time_s[in_leg] * 1e9).astype(np.int64)
    omega = np.abs(trajectory.omega_rad_s[in_leg])
    sums = ExtendedSums(plan=plan, noise_sigma_mps2=noise_sigma_mps2)
    for start in range(0, len(reference), _PIECE):
        piece = slice(start, start + _PIECE)
        # z = the reference: the model's noiseless reading at nominal; the sums' values do not matter here.
        sums.add(stamp_ns=stamps[piece], measured_mps2=reference[piece], reference_mps2=reference[piece],
                 leg_index=legs[piece], table_omega_rad_s=omega[piece])
    return sums


def scale_speeds(plan: Plan, *, factor: float) -> Plan:
    """The same plan with every speed ``factor`` times as high (α kept, so ramps get shorter or longer)."""
    if factor <= 0:
        raise ValueError('factor must be > 0')

    def scaled(segment: Segment) -> Segment:
        if isinstance(segment, Hold):
            return replace(segment, omega_rad_s=segment.omega_rad_s * factor)
        return replace(segment, ramp_to_rad_s=segment.ramp_to_rad_s * factor)

    return replace(plan, legs=tuple(replace(leg, profile=tuple(scaled(s) for s in leg.profile)) for leg in plan.legs))


def _with_min_static(plan: Plan, *, min_static_hold_s: float) -> Plan:
    """Static holds no shorter than ``min_static_hold_s`` (the noise estimate needs them)."""
    def fixed(segment: Segment) -> Segment:
        if isinstance(segment, Hold) and segment.omega_rad_s == 0.0:
            return replace(segment, hold_s=max(segment.hold_s, min_static_hold_s))
        return segment

    return replace(plan, legs=tuple(replace(leg, profile=tuple(fixed(s) for s in leg.profile)) for leg in plan.legs))


@dataclass(frozen=True, kw_only=True, eq=False)
class ShortestPlan:
    plan: Plan
    prediction: CrbPrediction
    factor: float
    knob: str
    reached: bool            # False when even the largest factor tried misses the target
    extended: ExtendedEstimate | None = None   # with ``rig``: the prediction whose u_c was judged

    @property
    def judged_sigma(self) -> npt.NDArray[np.float64]:
        """What met (or missed) the target: u_c of the 12 with ``rig``, else the 12-state CRB σ."""
        if self.extended is not None:
            out: npt.NDArray[np.float64] = self.extended.combined_sigma[:N_PARAMETERS]
            return out
        return self.prediction.sigma


def shortest_plan(plan: Plan, *, rate_hz: float, noise_sigma_mps2: NoiseSigma,
                  target_sigma: npt.ArrayLike, knob: Literal['holds', 'speed'] = 'holds',
                  max_factor: float = 20.0, max_speed_rad_s: float | None = None,
                  min_static_hold_s: float = 2.0, prior_sigma: PriorSigma = PriorSigma(),
                  rel_tol: float = 1e-3, rig: RigDescription | None = None,
                  gravity_uncertainty_mps2: float | None = None) -> ShortestPlan:
    """The shortest plan, by scaling the holds (or the speeds), whose CRB meets ``target_sigma`` everywhere.

    With ``rig`` (and the site's ``gravity_uncertainty_mps2``) the judged σ is the extended model's
    combined u_c of the 12 (predict_extended): the rig terms estimated with them and the type-B rest.

    σ falls monotonically with either factor (more data; or, for speed,
    inputs ∝ ω² with the ramps lengthening), so a bisection on the factor
    finds the smallest one that reaches the target. ``knob='speed'`` never
    goes above ``max_speed_rad_s`` (default: the plan's own top speed).
    """
    target = np.broadcast_to(np.asarray(target_sigma, dtype=float), (N_PARAMETERS,))
    top = plan.max_abs_omega_rad_s
    build: Callable[[float], Plan]
    if knob == 'holds':
        low, high = 0.0, max_factor
        build = lambda f: _with_min_static(scale_holds(plan, factor=f), min_static_hold_s=min_static_hold_s)  # noqa: E731
    elif knob == 'speed':
        cap = (max_speed_rad_s if max_speed_rad_s is not None else top) / top
        low, high = 1e-3, cap
        build = lambda f: scale_speeds(plan, factor=f)  # noqa: E731
    else:
        raise ValueError(f'knob must be "holds" or "speed", not {knob!r}')

    if rig is not None and gravity_uncertainty_mps2 is None:
        raise ValueError('the extended criterion (rig=) needs the site\'s gravity_uncertainty_mps2')

    def meets(f: float) -> tuple[bool, ShortestPlan]:
        candidate = build(f)
        prediction = predict(candidate, rate_hz=rate_hz, noise_sigma_mps2=noise_sigma_mps2, prior_sigma=prior_sigma)
        extended = None
        if rig is not None:
            assert gravity_uncertainty_mps2 is not None
            extended = predict_extended(candidate, rate_hz=rate_hz, noise_sigma_mps2=noise_sigma_mps2, rig=rig,
                                        gravity_uncertainty_mps2=gravity_uncertainty_mps2, prior_sigma=prior_sigma)
        found = ShortestPlan(plan=candidate, prediction=prediction, factor=f, knob=knob, reached=True,
                             extended=extended)
        return bool(np.all(found.judged_sigma <= target)), found

    best, reached = smallest_factor(meets, low=low, high=high, rel_tol=rel_tol)
    return best if reached else replace(best, reached=False)


def smallest_factor(meets: Callable[[float], tuple[bool, _Found]], *, low: float, high: float,
                    rel_tol: float = 1e-3) -> tuple[_Found, bool]:
    """The smallest factor in [low, high] that ``meets``, by bisection (``meets`` monotone in the factor).

    Returns what ``meets`` gave for it and True; or, when even ``high`` misses, what it gave for ``high``
    and False. shortest_plan's search, for other criteria (core.shared_rig: every block of a table).
    """
    ok, best = meets(high)
    if not ok:
        return best, False
    ok_low, at_low = meets(low)
    if ok_low:
        return at_low, True
    while high - low > rel_tol * high:
        mid = 0.5 * (low + high)
        ok, found = meets(mid)
        if ok:
            high, best = mid, found
        else:
            low = mid
    return best, True


def ramp_time_s(plan: Plan) -> float:
    """Time spent ramping: the only source of tangential (α r) excitation."""
    return sum(duration for leg in plan.legs
               for segment, duration in zip(leg.profile, segment_timing(leg.profile)[0]) if isinstance(segment, Ramp))
