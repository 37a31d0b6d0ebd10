"""Helpers of the core tests: the repository's plans and specs, and seeded synthetic runs.

Synthetic data: the plan's idealised trajectory → kinematics (sensor-frame
input a) → error_model.apply_errors (z = M a − β) → seeded white noise.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib_rig.core.error_model import apply_errors
from calib_rig.core.kinematics import max_safe_omega_rad_s
from calib_rig.core.parameters import STANDARD_GRAVITY_MPS2
from calib_rig.core.plan import Plan, load_plan, reference_input_mps2, sample_trajectory

REPO = Path(__file__).resolve().parents[2]
PLANS = REPO / 'config' / 'plans'
SENSORS = REPO / 'config' / 'sensors'
RADIUS_M = 0.45
SENSOR_RANGE_MPS2 = 18.0 * STANDARD_GRAVITY_MPS2
TABLE_RATING_RAD_S = 36.65    # the simulated rig's motor no-load speed over its belt ratio
MAX_ALPHA_RAD_S2 = 1.0
SPEED_LIMIT_RAD_S = max_safe_omega_rad_s(radius_m=RADIUS_M, sensor_range_mps2=SENSOR_RANGE_MPS2,
                                         table_rating_rad_s=TABLE_RATING_RAD_S, max_alpha_rad_s2=MAX_ALPHA_RAD_S2)
NOISE_SIGMA_MPS2 = 0.5e-3 * STANDARD_GRAVITY_MPS2 * np.sqrt(1.6 * 330.0)   # Appendix C, ≈ 0.113

# A sensor inside the ADIS16400 tolerances (Table 4.2's magnitudes, brought inside the limits).
TRUTH = np.array([0.00243, -0.0012, -0.00170, 0.0021, -0.000262, -0.0028,
                  0.9998, 1.003, 1.006,
                  0.0384 * STANDARD_GRAVITY_MPS2, 0.0290 * STANDARD_GRAVITY_MPS2, -0.0419 * STANDARD_GRAVITY_MPS2])


def plan_by_name(name: str) -> Plan:
    return load_plan(PLANS / f'{name}.yaml')


@dataclass(frozen=True, kw_only=True, eq=False)
class SyntheticRun:
    plan: Plan
    rate_hz: float
    time_s: np.ndarray
    leg_index: np.ndarray
    static: np.ndarray         # table at rest (inside a leg)
    segment_id: np.ndarray     # distinct per (leg, segment) for pooled noise estimates
    reference_mps2: np.ndarray
    measured_mps2: np.ndarray
    truth: np.ndarray
    noise_sigma_mps2: float


def synthetic_run(plan: Plan, *, rate_hz: float = 200.0, seed: int = 7, truth: np.ndarray = TRUTH,
                  noise_sigma_mps2: float = NOISE_SIGMA_MPS2) -> SyntheticRun:
    trajectory = sample_trajectory(plan, rate_hz=rate_hz)
    keep = trajectory.leg_index >= 0
    reference = reference_input_mps2(plan, trajectory)[keep]
    rng = np.random.default_rng(seed)
    measured = apply_errors(truth, reference) + rng.normal(0.0, noise_sigma_mps2, reference.shape)
    static = trajectory.static_mask[keep]
    # Static runs of consecutive samples get their own id (each hold has its own gravity mean).
    segment_id = np.cumsum(np.r_[True, np.diff(static.astype(int)) != 0]
                           | np.r_[True, np.diff(trajectory.leg_index[keep]) != 0])
    return SyntheticRun(plan=plan, rate_hz=rate_hz, time_s=trajectory.time_s[keep],
                        leg_index=trajectory.leg_index[keep],
                        static=static, segment_id=segment_id, reference_mps2=reference, measured_mps2=measured,
                        truth=truth, noise_sigma_mps2=noise_sigma_mps2)


