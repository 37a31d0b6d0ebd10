"""A run's calibration.yaml in other tools' formats (no rclpy).

    python -m calib_rig.export runs/<run>/calibration.yaml --format imu_calib|kalibr|json [--out FILE]
        kalibr only: [--rate-hz R] [--sensor-spec FILE] [--rostopic /cell/imu/data]
                     [--accel-random-walk X] [--gyro-random-walk X]

The file is read by core.correction (so one with any ``observable: false`` is refused, naming them).
Ours is a = M⁻¹ (z + β), z the raw reading (error_model: z = M a − β).

- ``imu_calib`` (github.com/dpkoch/imu_calib, its ``calib_file``): ``SM`` (9 numbers, the 3×3 matrix row
  by row) and ``bias`` (3). Its apply_calib node computes ``corrected = SM · raw − bias``
  (AccelCalib::applyCalib): the bias is subtracted *after* the matrix, in corrected units. From
  a = M⁻¹ z + M⁻¹ β: **SM = M⁻¹ and bias = −M⁻¹ β**. (−β is the bias in raw units, subtracted *before*
  the matrix: a = M⁻¹ (z − (−β)); it is not imu_calib's number, which differs from it by (I − M⁻¹) β,
  ≈ 1e-3 m/s² for a 0.5 % scale error on a 0.2 m/s² bias.)
- ``kalibr`` (Kalibr's imu.yaml): ``accelerometer_noise_density``, ``accelerometer_random_walk``,
  ``gyroscope_noise_density``, ``gyroscope_random_walk``, ``rostopic``, ``update_rate``. Kalibr turns a
  density N into a per-sample σ_d = N · √update_rate; the densities written are the ones for which that
  σ_d is the per-sample noise of the stream at its rate: for the accelerometer, the run's measured
  noise (``estimator.noise_sigma_mps2``) through M⁻¹ (the corrected stream imu/data), the largest axis;
  for the gyroscope (not calibrated by the cell), the spec's per-sample σ (Appendix C, what the IMU
  driver publishes). Random walks: a single calibration run does not measure them (bias instability
  needs an Allan variance over hours at rest) and the spec file has no such value, so they are written
  ``null`` with a comment unless given (``--accel-random-walk``, ``--gyro-random-walk``): Kalibr needs
  a value > 0 there, so the file must be completed with a measured one rather than carry an invented one.
  The rate and the spec come from the options, else from the run folder's ``cell_config.yaml``
  (else, for the spec, ``config/sensor_spec.yaml`` of a replay's output folder).
- ``json``: the parameters with σ and units, the parameter covariance used (and whether it is the
  file's full matrix or the diagonal of its sigmas), the measured noise, and the correction
  (M, M_inverse, beta_mps2).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt
import yaml

from calib_rig.core.cell_config import CellConfig, load_cell_config
from calib_rig.core.correction import COVARIANCE_DIAGONAL, AccelCorrection, load_correction
from calib_rig.core.errors import CalibRigError, ParameterFileError
from calib_rig.core.parameters import PARAMETER_NAMES, PARAMETER_UNITS, SIGN_CONVENTION
from calib_rig.core.results import CORRECTION_EQUATION
from calib_rig.core.spec import SensorSpec, load_spec

FORMATS = ('imu_calib', 'kalibr', 'json')
JSON_FORMAT = 'calib_rig.correction/1'
DEFAULT_ROSTOPIC = '/cell/imu/data'
FloatArray = npt.NDArray[np.float64]


def imu_calib_parameters(correction: AccelCorrection) -> tuple[FloatArray, FloatArray]:
    """(SM, bias) of imu_calib for our correction: corrected = SM · raw − bias, SM = M⁻¹, bias = −M⁻¹ β."""
    sm = correction.m_inverse
    bias: FloatArray = -(sm @ correction.beta_mps2)
    return sm, bias


def apply_imu_calib(sm: npt.ArrayLike, bias: npt.ArrayLike, raw_mps2: npt.ArrayLike) -> FloatArray:
    """imu_calib's own rule (AccelCalib::applyCalib): corrected = SM · raw − bias, for (3,) or (N, 3)."""
    corrected: FloatArray = np.asarray(raw_mps2, dtype=float) @ np.asarray(sm, dtype=float).T \
        - np.asarray(bias, dtype=float)
    return corrected


def export_imu_calib(correction: AccelCorrection) -> str:
    sm, bias = imu_calib_parameters(correction)
    header = (f'# imu_calib calib_file (github.com/dpkoch/imu_calib), exported by calib_rig from {correction.source}\n'
              '# imu_calib applies: corrected = SM * raw - bias   (SM row by row; bias subtracted after SM)\n'
              f'# calib_rig: {CORRECTION_EQUATION} = M^-1 z + M^-1 beta, so SM = M^-1 and bias = -M^-1 beta\n'
              f'# (beta_mps2 = {_numbers(correction.beta_mps2)}; -beta is the bias in raw units, subtracted '
              'before M^-1, not this one)\n')
    body = yaml.safe_dump({'SM': [float(v) for v in sm.reshape(9)], 'bias': [float(v) for v in bias]},
                          default_flow_style=None, sort_keys=False, width=400)
    return header + body


def _numbers(values: Sequence[float] | FloatArray) -> str:
    return '[' + ', '.join(f'{float(v):.6g}' for v in values) + ']'


def corrected_noise_sigma_mps2(correction: AccelCorrection) -> FloatArray:
    """Per-axis per-sample σ of the corrected stream from the run's measured noise: sqrt(diag(M⁻¹ Σ_z M⁻ᵀ))."""
    if correction.noise_sigma_mps2 is None:
        raise ParameterFileError(f'{correction.source}: no estimator.noise_sigma_mps2: the accelerometer noise '
                                 'density for Kalibr is the run\'s measured noise')
    m_inverse = correction.m_inverse
    covariance = m_inverse @ np.diag(correction.noise_sigma_mps2 ** 2) @ m_inverse.T
    sigma: FloatArray = np.sqrt(np.diag(covariance))
    return sigma


def _positive_or_none(value: float | None, *, what: str) -> float | None:
    if value is None:
        return None
    if not math.isfinite(value) or value <= 0:
        raise ParameterFileError(f'{what} = {value!r}: Kalibr needs a finite value > 0')
    return float(value)


def export_kalibr(correction: AccelCorrection, *, rate_hz: float, spec: SensorSpec, rostopic: str = DEFAULT_ROSTOPIC,
                  accel_random_walk: float | None = None, gyro_random_walk: float | None = None) -> str:
    if not math.isfinite(rate_hz) or rate_hz <= 0:
        raise ParameterFileError(f'rate {rate_hz!r} Hz: the IMU rate must be > 0')
    accel_random_walk = _positive_or_none(accel_random_walk, what='--accel-random-walk')
    gyro_random_walk = _positive_or_none(gyro_random_walk, what='--gyro-random-walk')
    root = math.sqrt(rate_hz)
    accel_sigma = corrected_noise_sigma_mps2(correction)
    gyro_sigma = spec.gyro_noise_sigma_rad_s
    document = {
        'accelerometer_noise_density': float(np.max(accel_sigma)) / root,
        'accelerometer_random_walk': accel_random_walk,
        'gyroscope_noise_density': gyro_sigma / root if gyro_sigma > 0 else None,
        'gyroscope_random_walk': gyro_random_walk,
        'rostopic': rostopic,
        'update_rate': float(rate_hz),
    }
    not_measured = ('not measured by a calibration run (needs an Allan variance over hours at rest) and not in '
                    'the spec: null; set it before Kalibr reads the file (it needs a value > 0)')
    comments = {
        'accelerometer_noise_density': (f'[m/s^2/sqrt(Hz)] sigma/sqrt(update_rate): sigma = '
                                        f'{np.max(accel_sigma):.6g} m/s^2, the largest per-sample noise of the '
                                        f'corrected stream (x, y, z: {_numbers(accel_sigma)}), measured at rest'),
        'accelerometer_random_walk': ('[m/s^3/sqrt(Hz)] ' + ('given on the command line' if accel_random_walk
                                                             else not_measured)),
        'gyroscope_noise_density': ((f'[rad/s/sqrt(Hz)] sigma/sqrt(update_rate): sigma = {gyro_sigma:.6g} rad/s, '
                                     f'the spec\'s ({spec.name}, Appendix C); the gyroscope is not calibrated')
                                    if gyro_sigma > 0 else f'the spec ({spec.source}) gives no gyro noise density'),
        'gyroscope_random_walk': ('[rad/s^2/sqrt(Hz)] ' + ('given on the command line' if gyro_random_walk
                                                           else not_measured)),
        'rostopic': 'the calibrated stream (calib_rig_correction)',
        'update_rate': '[Hz] the IMU rate of the run',
    }
    lines = [f'# Kalibr IMU configuration (imu.yaml), exported by calib_rig from {correction.source}',
             '# Kalibr discretises a density N at update_rate f as sigma_d = N * sqrt(f): the densities below',
             '# give Kalibr the per-sample noise of this stream at this rate (not the sensor\'s physical',
             f'# density: the spec\'s is {spec.noise_density_mps2_per_sqrt_hz:g} m/s^2/sqrt(Hz) over its '
             f'{spec.bandwidth_hz:g} Hz bandwidth).']
    for key, value in document.items():
        text = yaml.safe_dump({key: value}, default_flow_style=False, width=400).strip()
        lines.append(f'{text}   # {comments[key]}')
    return '\n'.join(lines) + '\n'


def export_json(correction: AccelCorrection) -> str:
    document = {
        'format': JSON_FORMAT,
        'source': correction.source,
        'sensor': correction.sensor,
        'sign_convention': SIGN_CONVENTION,
        'equation': CORRECTION_EQUATION,
        'parameters': {name: {'value': float(correction.state[k]), 'sigma': float(correction.sigma[k]),
                              'unit': PARAMETER_UNITS[name]} for k, name in enumerate(PARAMETER_NAMES)},
        'parameter_covariance': {
            'source': correction.covariance_source,
            'note': ('diag(sigma^2): the file gives each parameter\'s sigma only, correlations are left out'
                     if correction.covariance_source == COVARIANCE_DIAGONAL else 'the file\'s full covariance'),
            'order': list(PARAMETER_NAMES), 'matrix': correction.parameter_covariance.tolist()},
        'noise_sigma_mps2': (None if correction.noise_sigma_mps2 is None
                             else [float(v) for v in correction.noise_sigma_mps2]),
        'correction': {'M': correction.m.tolist(), 'M_inverse': correction.m_inverse.tolist(),
                       'beta_mps2': [float(v) for v in correction.beta_mps2]},
    }
    return json.dumps(document, indent=2) + '\n'


def _run_config(calibration: Path) -> CellConfig | None:
    """The run folder's cell_config.yaml next to the calibration, if there is one."""
    path = calibration.parent / 'cell_config.yaml'
    return load_cell_config(path) if path.is_file() else None


def kalibr_inputs(calibration: Path, *, rate_hz: float | None, spec_file: str | None) -> tuple[float, SensorSpec]:
    """The IMU rate and the spec: the options, else the run folder's cell_config.yaml (or a replay's config/)."""
    config = _run_config(calibration) if rate_hz is None or spec_file is None else None
    if rate_hz is None:
        if config is None or config.sampling is None:
            raise ParameterFileError(f'{calibration}: no cell_config.yaml with the IMU rate next to it: give '
                                     '--rate-hz R (Kalibr\'s update_rate)')
        rate_hz = config.sampling.imu_rate_hz
    if spec_file is not None:
        spec = load_spec(spec_file)
    elif config is not None:
        spec = config.spec
    elif (calibration.parent / 'config' / 'sensor_spec.yaml').is_file():
        spec = load_spec(calibration.parent / 'config' / 'sensor_spec.yaml')
    else:
        raise ParameterFileError(f'{calibration}: no run configuration next to it: give --sensor-spec FILE '
                                 '(the gyroscope noise)')
    return float(rate_hz), spec


def export(calibration: str | Path, fmt: str, *, rate_hz: float | None = None, spec_file: str | None = None,
           rostopic: str = DEFAULT_ROSTOPIC, accel_random_walk: float | None = None,
           gyro_random_walk: float | None = None) -> str:
    """The text of ``calibration`` in format ``fmt`` (FORMATS); CalibRigError (one line) on bad input."""
    calibration = Path(calibration)
    correction = load_correction(calibration)
    if fmt == 'imu_calib':
        return export_imu_calib(correction)
    if fmt == 'json':
        return export_json(correction)
    if fmt == 'kalibr':
        rate, spec = kalibr_inputs(calibration, rate_hz=rate_hz, spec_file=spec_file)
        return export_kalibr(correction, rate_hz=rate, spec=spec, rostopic=rostopic,
                             accel_random_walk=accel_random_walk, gyro_random_walk=gyro_random_walk)
    raise ParameterFileError(f'unknown format {fmt!r}; expected one of {", ".join(FORMATS)}')


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='python -m calib_rig.export', description=__doc__.split('\n')[0])
    parser.add_argument('calibration', help='a run\'s calibration.yaml (all 12 parameters determined)')
    parser.add_argument('--format', required=True, choices=FORMATS, dest='fmt')
    parser.add_argument('--out', help='write here (default: standard output)')
    parser.add_argument('--rate-hz', type=float, help='kalibr: the IMU rate (default: the run\'s cell_config.yaml)')
    parser.add_argument('--sensor-spec', help='kalibr: the sensor spec (default: the run\'s)')
    parser.add_argument('--rostopic', default=DEFAULT_ROSTOPIC, help=f'kalibr: the topic (default {DEFAULT_ROSTOPIC})')
    parser.add_argument('--accel-random-walk', type=float, help='kalibr: m/s^3/sqrt(Hz), measured elsewhere')
    parser.add_argument('--gyro-random-walk', type=float, help='kalibr: rad/s^2/sqrt(Hz), measured elsewhere')
    args = parser.parse_args(argv)
    try:
        text = export(args.calibration, args.fmt, rate_hz=args.rate_hz, spec_file=args.sensor_spec,
                      rostopic=args.rostopic, accel_random_walk=args.accel_random_walk,
                      gyro_random_walk=args.gyro_random_walk)
        if args.out:
            Path(args.out).write_text(text)
        else:
            sys.stdout.write(text)
    except CalibRigError as exc:
        print(f'export: {" ".join(str(exc).split())}', file=sys.stderr)
        return 1
    except OSError as exc:
        print(f'export: cannot write {args.out}: {exc.strerror}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
