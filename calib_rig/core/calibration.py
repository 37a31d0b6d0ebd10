"""From the run's paired samples to its result: one function for the live node and the replay.

The live estimator node filters sample by sample for its ErrorState stream,
and keeps every pair it used. At the end of the run, and offline from the
bag, the final result is computed here, the same way from the same pairs:

1. R: σ per axis measured from the run's own rest holds (pooled about each
   hold's mean) or Appendix C's σ = density·√(1.6·BW) from the spec;
2. the 12-state filter over all pairs in time order (its information-form
   batch path: identical to the sequential filter with Q = 0);
3. observability, the verdict against the spec, calibration.yaml, report.md
   and the plots.

So the bag of a live run reproduces the live result exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from calib_rig.core.crb import predict
from calib_rig.core.estimator import (ErrorStateEstimator, EstimateResult, PriorSigma,
                                      appendix_c_noise_sigma_mps2, noise_sigma_from_static_mps2)
from calib_rig.core.plan import Plan
from calib_rig.core.report import RunSeries, write_report
from calib_rig.core.results import CalibrationResult, conclude, write_calibration
from calib_rig.core.spec import SensorSpec

NOISE_MODELS = ('static', 'appendix_c')
# A pair is "at rest" when the table's spin is below this (rad/s): the input is gravity alone.
REST_OMEGA_RAD_S = 1e-3


@dataclass(frozen=True, kw_only=True, eq=False)
class PairedSamples:
    """Time-ordered pairs of the run (arrays of length N)."""

    stamp_ns: np.ndarray          # (N,) int64, the IMU sample's stamp
    measured_mps2: np.ndarray     # (N, 3) imu/data_raw linear_acceleration
    reference_mps2: np.ndarray    # (N, 3) imu/reference linear_acceleration
    table_omega_rad_s: np.ndarray  # (N,) |table spin| from the reference's angular_velocity
    leg_index: np.ndarray         # (N,) int

    def __len__(self) -> int:
        return len(self.stamp_ns)

    @property
    def at_rest(self) -> np.ndarray:
        return self.table_omega_rad_s < REST_OMEGA_RAD_S

    def select_legs(self, legs: Sequence[int]) -> PairedSamples:
        keep = np.isin(self.leg_index, np.asarray(list(legs), dtype=int))
        return PairedSamples(stamp_ns=self.stamp_ns[keep], measured_mps2=self.measured_mps2[keep],
                             reference_mps2=self.reference_mps2[keep],
                             table_omega_rad_s=self.table_omega_rad_s[keep], leg_index=self.leg_index[keep])

    @classmethod
    def from_lists(cls, *, stamp_ns, measured_mps2, reference_mps2, table_omega_rad_s, leg_index) -> PairedSamples:
        return cls(stamp_ns=np.asarray(stamp_ns, dtype=np.int64),
                   measured_mps2=np.asarray(measured_mps2, dtype=float).reshape(-1, 3),
                   reference_mps2=np.asarray(reference_mps2, dtype=float).reshape(-1, 3),
                   table_omega_rad_s=np.asarray(table_omega_rad_s, dtype=float),
                   leg_index=np.asarray(leg_index, dtype=int))


def rest_hold_ids(samples: PairedSamples) -> np.ndarray:
    """A label per at-rest sample: consecutive at-rest samples of one leg form one hold."""
    rest = samples.at_rest
    boundary = np.r_[True, (np.diff(rest.astype(int)) != 0) | (np.diff(samples.leg_index) != 0)]
    return np.cumsum(boundary)[rest]


def noise_sigma_mps2(samples: PairedSamples, *, noise_model: str, spec: SensorSpec) -> np.ndarray:
    """R's σ per axis by the chosen model (module doc, step 1)."""
    if noise_model == 'appendix_c':
        return np.full(3, appendix_c_noise_sigma_mps2(noise_density_mps2_per_sqrt_hz=spec.noise_density_mps2_per_sqrt_hz,
                                                      bandwidth_hz=spec.bandwidth_hz))
    if noise_model != 'static':
        raise ValueError(f'noise_model must be one of {NOISE_MODELS}, got {noise_model!r}')
    rest = samples.at_rest
    return noise_sigma_from_static_mps2(samples.measured_mps2[rest], segment_id=rest_hold_ids(samples))


@dataclass(frozen=True, kw_only=True, eq=False)
class RunOutcome:
    estimate: EstimateResult
    calibration: CalibrationResult
    calibration_path: Path | None
    report_path: Path | None


def calibrate(samples: PairedSamples, *, spec: SensorSpec, plan: Plan | None, noise_model: str = 'static',
              imu_rate_hz: float | None = None, truth_state: np.ndarray | None = None,
              prior_sigma: PriorSigma = PriorSigma(), out_dir: str | Path | None = None,
              history_points: int = 400, rejected: dict | None = None) -> RunOutcome:
    """Steps 1–3 of the module doc; writes calibration.yaml, report.md and plots into out_dir if given."""
    if len(samples) == 0:
        raise ValueError('no paired samples: nothing to calibrate from')
    sigma = noise_sigma_mps2(samples, noise_model=noise_model, spec=spec)
    estimator = ErrorStateEstimator(noise_sigma_mps2=sigma, prior_sigma=prior_sigma,
                                    sensor_range_mps2=spec.range_mps2)
    stride = max(1, len(samples) // max(history_points, 1))
    history = estimator.update_batch(measured_mps2=samples.measured_mps2, reference_mps2=samples.reference_mps2,
                                     history_stride=stride)
    estimate = estimator.result()
    calibration = conclude(estimate=estimate, spec=spec, plan=plan, rate_hz=imu_rate_hz, truth_state=truth_state)
    extra = {'noise_model': noise_model, 'n_pairs': int(len(samples)),
             'n_rest_pairs': int(np.count_nonzero(samples.at_rest)),
             'legs': sorted(int(k) for k in np.unique(samples.leg_index))}
    if rejected:
        extra['rejected'] = {k: int(v) for k, v in rejected.items()}
    calibration = replace(calibration, estimator={**calibration.estimator, **extra})
    calibration_path = report_path = None
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        calibration_path = write_calibration(calibration, out / 'calibration.yaml')
        t0 = samples.stamp_ns[0]
        series = RunSeries(time_s=(samples.stamp_ns - t0) * 1e-9, reference_mps2=samples.reference_mps2,
                           measured_mps2=samples.measured_mps2, history=history)
        crb = None
        if plan is not None and imu_rate_hz:
            crb = predict(plan, rate_hz=imu_rate_hz, noise_sigma_mps2=sigma, prior_sigma=prior_sigma)
        report_path = write_report(out_dir=out, calibration=calibration, spec=spec, plan=plan, series=series, crb=crb)
    return RunOutcome(estimate=estimate, calibration=calibration, calibration_path=calibration_path,
                      report_path=report_path)
