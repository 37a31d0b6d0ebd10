"""Applying a calibration.yaml to accelerometer readings, with the uncertainty of the result.

The correction of a raw reading z (m/s², the sensor's output) is

    a = M⁻¹ (z + β)                                  (error_model: z = M a − β)

with M the scale-and-misalignment matrix and β the bias of the file's
``parameters:`` (eq. 2.55 order, the cell's sign convention). Its covariance,
to first order in the two independent error sources,

    Cov(a) = J_z Σ_z J_zᵀ + J_θ Σ_θ J_θᵀ

- J_z = ∂a/∂z = M⁻¹;
- J_θ = ∂a/∂θ = −M⁻¹ H(a), from differentiating M(θ) a − β(θ) = z at fixed z,
  where H(a) is the 3×12 block of eq. 2.57 (error_model.measurement_matrices),
  so H(a) θ = M a − β: the bias columns of J_θ are +M⁻¹ and each M_ij column is
  −M⁻¹ e_i a_j (tests check it against a central finite difference);
- Σ_z: the measurement noise of one sample. The calibration's measured noise
  (``estimator.noise_sigma_mps2``, per axis, from the run's own rest holds) when
  the file has it, else the covariance the incoming message carries (REP-145),
  else none (``measurement_noise_source`` says which);
- Σ_θ: the 12×12 parameter covariance. A ``calibration.yaml`` of the cell gives
  each parameter's 1σ only, so Σ_θ = diag(σ²) (``covariance_source ==
  'diagonal'``: the correlations between parameters, e.g. a scale factor and
  the bias of the same axis, are left out). A file that also carries the full
  matrix uses it (``'full'``)::

      covariance:                         # optional, 12×12, (units of the parameters)²
        order: [misalign_xy, ..., bias_z] # exactly parameters.PARAMETER_NAMES, in that order
        matrix: [[...12...], ...]         # symmetric, positive semi-definite, sqrt(diag) = the sigmas

The parameter part does not average down over samples (every sample of a
run shares the same θ error); the noise part does.

A file that does not determine every parameter (any ``observable: false``) is
refused, naming them: there is no correction without all twelve. A malformed
file is refused with one line of ParameterFileError naming the file and key.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, cast

import numpy as np
import numpy.typing as npt

from calib_rig.core.error_model import measurement_matrices, scale_misalignment_matrix
from calib_rig.core.errors import ParameterFileError
from calib_rig.core.parameters import BIAS_SLICE, N_PARAMETERS, PARAMETER_NAMES
from calib_rig.core.results import FORMAT
from calib_rig.core.yaml_files import load_yaml_file, parse_yaml_text

FloatArray = npt.NDArray[np.float64]

COVARIANCE_FULL = 'full'            # the file's covariance: matrix
COVARIANCE_DIAGONAL = 'diagonal'    # diag(sigma²) of the per-parameter sigmas: correlations left out
NOISE_FROM_CALIBRATION = 'calibration'   # estimator.noise_sigma_mps2 of the file
NOISE_FROM_MESSAGE = 'message'           # the incoming reading's own covariance
NOISE_NONE = 'none'                      # neither: Σ_z = 0

# How far sqrt(diag) of a full covariance may differ from the file's sigmas (relative), and how
# far a correction: section may differ from the parameters (absolute, dimensionless / m/s²).
_SIGMA_RTOL = 1e-6
_CORRECTION_ATOL = 1e-9
_MAX_CONDITION = 1e6


@dataclass(frozen=True, kw_only=True, eq=False)
class AccelCorrection:
    """A fully determined calibration, ready to apply: a = M⁻¹ (z + β) and its covariance."""

    state: FloatArray                       # (12,) eq. 2.55 order
    parameter_covariance: FloatArray        # (12, 12) Σ_θ
    covariance_source: str                  # COVARIANCE_FULL or COVARIANCE_DIAGONAL
    noise_sigma_mps2: FloatArray | None     # (3,) the run's measured per-sample noise, if the file has it
    sensor: str = ''
    source: str = '<memory>'

    @cached_property
    def m(self) -> FloatArray:
        return scale_misalignment_matrix(self.state)

    @cached_property
    def m_inverse(self) -> FloatArray:
        # numpy's stubs type linalg results as floating[Any]; float64 in, float64 out.
        return cast('FloatArray', np.linalg.inv(self.m))

    @property
    def beta_mps2(self) -> FloatArray:
        return self.state[BIAS_SLICE].copy()

    @property
    def sigma(self) -> FloatArray:
        return cast('FloatArray', np.sqrt(np.diag(self.parameter_covariance)))

    @property
    def measurement_noise_source(self) -> str:
        """Where Σ_z comes from when a message offers its own covariance too."""
        return NOISE_FROM_CALIBRATION if self.noise_sigma_mps2 is not None else NOISE_FROM_MESSAGE


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + '...'


def _finite(raw: object, *, where: str) -> float:
    if isinstance(raw, bool) or not isinstance(raw, (int, float)) or not math.isfinite(raw):
        raise ParameterFileError(f'{where} is {_short(raw)}; expected a finite number')
    return float(raw)


def _vector(raw: object, n: int, *, where: str) -> FloatArray:
    if not isinstance(raw, Sequence) or isinstance(raw, str) or len(raw) != n:
        raise ParameterFileError(f'{where} is {_short(raw)}; expected a list of {n} numbers')
    return np.array([_finite(v, where=f'{where}[{i}]') for i, v in enumerate(raw)], dtype=np.float64)


def _matrix(raw: object, rows: int, cols: int, *, where: str) -> FloatArray:
    if not isinstance(raw, Sequence) or isinstance(raw, str) or len(raw) != rows:
        raise ParameterFileError(f'{where} is not a {rows}x{cols} matrix (a list of {rows} rows)')
    return np.array([_vector(row, cols, where=f'{where}[{i}]') for i, row in enumerate(raw)], dtype=np.float64)


def _parameters(raw: object, *, source: str) -> tuple[FloatArray, FloatArray]:
    """(values, sigmas) of a ``parameters:`` mapping; refuses any parameter the run did not determine."""
    if not isinstance(raw, Mapping):
        raise ParameterFileError(f'{source}: parameters must be a mapping of the 12 names '
                                 f'({", ".join(PARAMETER_NAMES)})')
    missing = [name for name in PARAMETER_NAMES if name not in raw]
    unknown = sorted(str(name) for name in raw if name not in PARAMETER_NAMES)
    if missing or unknown:
        what = '; '.join(part for part in (f'missing {", ".join(missing)}' if missing else '',
                                           f'unknown {", ".join(unknown)}' if unknown else '') if part)
        raise ParameterFileError(f'{source}: parameters: {what}; expected exactly {", ".join(PARAMETER_NAMES)}')
    undetermined = []
    for name in PARAMETER_NAMES:
        entry = raw[name]
        if not isinstance(entry, Mapping) or not isinstance(entry.get('observable'), bool):
            raise ParameterFileError(f'{source}: parameters.{name} must be a mapping with value, sigma and '
                                     'observable: true|false')
        if not entry['observable']:
            undetermined.append(name)
    if undetermined:
        which = ('any of the 12 parameters (all observable: false)' if len(undetermined) == N_PARAMETERS
                 else f'{len(undetermined)} of the 12 parameters: {", ".join(undetermined)} (observable: false)')
        raise ParameterFileError(
            f'{source}: the calibration does not determine {which}, so it cannot correct '
            'readings; calibrate with a plan that determines all 12 (see its observability.advice)')
    values = np.array([_finite(raw[name].get('value'), where=f'{source}: parameters.{name}.value')
                       for name in PARAMETER_NAMES])
    sigmas = np.array([_finite(raw[name].get('sigma'), where=f'{source}: parameters.{name}.sigma')
                       for name in PARAMETER_NAMES])
    negative = [name for name, s in zip(PARAMETER_NAMES, sigmas) if s < 0]
    if negative:
        raise ParameterFileError(f'{source}: parameters.{negative[0]}.sigma is negative')
    return values, sigmas


def _full_covariance(raw: object, sigmas: FloatArray, *, source: str) -> FloatArray:
    where = f'{source}: covariance'
    if not isinstance(raw, Mapping) or set(raw) != {'order', 'matrix'}:
        raise ParameterFileError(f'{where} must be a mapping with exactly order and matrix')
    order = raw['order']
    if not isinstance(order, Sequence) or isinstance(order, str) or list(order) != list(PARAMETER_NAMES):
        raise ParameterFileError(f'{where}.order must be the 12 parameter names in order: {", ".join(PARAMETER_NAMES)}')
    matrix = _matrix(raw['matrix'], N_PARAMETERS, N_PARAMETERS, where=f'{where}.matrix')
    scale = float(np.max(np.abs(matrix))) or 1.0
    if not np.allclose(matrix, matrix.T, rtol=0.0, atol=1e-12 * scale):
        raise ParameterFileError(f'{where}.matrix is not symmetric')
    if float(np.min(np.linalg.eigvalsh(matrix))) < -1e-12 * scale:
        raise ParameterFileError(f'{where}.matrix is not positive semi-definite')
    diag_sigma = np.sqrt(np.clip(np.diag(matrix), 0.0, None))
    off = [name for name, a, b in zip(PARAMETER_NAMES, diag_sigma, sigmas)
           if abs(a - b) > _SIGMA_RTOL * max(abs(b), 1e-300)]
    if off:
        raise ParameterFileError(f'{where}.matrix: sqrt of its diagonal disagrees with parameters.{off[0]}.sigma')
    symmetric: FloatArray = 0.5 * (matrix + matrix.T)
    return symmetric


def correction_from_mapping(document: object, *, source: str = '<memory>') -> AccelCorrection:
    """The correction of a parsed calibration.yaml document; ParameterFileError (one line) naming ``source``."""
    if not isinstance(document, Mapping):
        raise ParameterFileError(f'{source}: not a calibration file (expected a mapping, format: {FORMAT})')
    if document.get('format') != FORMAT:
        raise ParameterFileError(f'{source}: format is {_short(document.get("format"))}; expected {FORMAT}')
    values, sigmas = _parameters(document.get('parameters'), source=source)
    m = scale_misalignment_matrix(values)
    condition = float(np.linalg.cond(m))
    if not math.isfinite(condition) or condition > _MAX_CONDITION:
        raise ParameterFileError(f'{source}: the scale-and-misalignment matrix M of the parameters is singular '
                                 f'(condition number {condition:.3g}): not a sensor\'s calibration')
    correction = document.get('correction')
    if correction is not None:
        if not isinstance(correction, Mapping):
            raise ParameterFileError(f'{source}: correction must be a mapping (M, M_inverse, beta_mps2) or null')
        for key, expected in (('M', m), ('beta_mps2', values[BIAS_SLICE])):
            if key not in correction:
                raise ParameterFileError(f'{source}: correction.{key} is missing')
            given = (_matrix(correction[key], 3, 3, where=f'{source}: correction.{key}') if key == 'M'
                     else _vector(correction[key], 3, where=f'{source}: correction.{key}'))
            if not np.allclose(given, expected, rtol=0.0, atol=_CORRECTION_ATOL):
                raise ParameterFileError(f'{source}: correction.{key} disagrees with the parameters')
    estimator = document.get('estimator')
    noise = None
    if estimator is not None:
        if not isinstance(estimator, Mapping):
            raise ParameterFileError(f'{source}: estimator must be a mapping')
        if estimator.get('noise_sigma_mps2') is not None:
            noise = _vector(estimator['noise_sigma_mps2'], 3, where=f'{source}: estimator.noise_sigma_mps2')
            if np.any(noise < 0):
                raise ParameterFileError(f'{source}: estimator.noise_sigma_mps2 has a negative sigma')
    if document.get('covariance') is not None:
        covariance = _full_covariance(document['covariance'], sigmas, source=source)
        covariance_source = COVARIANCE_FULL
    else:
        covariance = np.diag(sigmas ** 2)
        covariance_source = COVARIANCE_DIAGONAL
    sensor = document.get('sensor')
    return AccelCorrection(state=values, parameter_covariance=covariance, covariance_source=covariance_source,
                           noise_sigma_mps2=noise, sensor='' if sensor is None else str(sensor), source=source)


def load_correction(path: str | Path) -> AccelCorrection:
    """Read a calibration.yaml (results.write_calibration's) as an AccelCorrection; see correction_from_mapping."""
    path = Path(path)
    return correction_from_mapping(load_yaml_file(path, what='calibration file'), source=str(path))


def parse_correction(text: str, *, source: str) -> AccelCorrection:
    """The correction of a calibration.yaml's text."""
    return correction_from_mapping(parse_yaml_text(text, source=source, what='calibration file'), source=source)


def correct(correction: AccelCorrection, raw_mps2: npt.ArrayLike) -> FloatArray:
    """a = M⁻¹ (z + β) for one (3,) or many (N, 3) raw readings z."""
    z = np.asarray(raw_mps2, dtype=np.float64)
    corrected: FloatArray = (z + correction.state[BIAS_SLICE]) @ correction.m_inverse.T
    return corrected


def parameter_jacobian(correction: AccelCorrection, corrected_mps2: npt.ArrayLike) -> FloatArray:
    """J_θ = ∂a/∂θ = −M⁻¹ H(a) at corrected readings a: shape (N, 3, 12) (or (3, 12) for one (3,) reading)."""
    a = np.asarray(corrected_mps2, dtype=np.float64)
    h = measurement_matrices(np.atleast_2d(a))
    jacobian = cast('FloatArray', -np.einsum('ij,njk->nik', correction.m_inverse, h))
    return jacobian[0] if a.ndim == 1 else jacobian


def measurement_covariance(correction: AccelCorrection,
                           message_covariance: npt.ArrayLike | None = None) -> tuple[FloatArray, str]:
    """Σ_z of one sample (3, 3) (or (N, 3, 3) from per-message covariances) and where it came from.

    The calibration's measured σ when the file has it; else the message's covariance (REP-145:
    all zeros or ``[0] == -1`` means unknown / not given, which is treated as none).
    """
    if correction.noise_sigma_mps2 is not None:
        return np.diag(correction.noise_sigma_mps2 ** 2), NOISE_FROM_CALIBRATION
    if message_covariance is not None:
        given = np.asarray(message_covariance, dtype=np.float64)
        given = given.reshape(given.shape[:-1] + (3, 3)) if given.shape[-1] == 9 else given
        if given.shape[-2:] != (3, 3):
            raise ValueError(f'a measurement covariance is 3x3 (or 9 row-major), not {given.shape}')
        flat = given.reshape(-1, 9)
        if np.all(np.isfinite(flat)) and not np.any(flat[:, 0] == -1.0) and np.any(flat != 0.0):
            return given, NOISE_FROM_MESSAGE
    return np.zeros((3, 3)), NOISE_NONE


def correct_with_covariance(correction: AccelCorrection, raw_mps2: npt.ArrayLike,
                            message_covariance: npt.ArrayLike | None = None) -> tuple[FloatArray, FloatArray, str]:
    """(a, Cov(a), noise source) for one (3,) or many (N, 3) readings; Cov(a) is (3, 3) or (N, 3, 3).

    Cov(a) = M⁻¹ Σ_z M⁻ᵀ + J_θ Σ_θ J_θᵀ (module docstring); ``message_covariance`` is the
    readings' own Σ_z, (3, 3), (9,), or one per reading, used only when the file has no noise σ.
    """
    z = np.asarray(raw_mps2, dtype=np.float64)
    single = z.ndim == 1
    z2 = np.atleast_2d(z)
    a = correct(correction, z2)
    sigma_z, noise_source = measurement_covariance(correction, message_covariance)
    m_inverse = correction.m_inverse
    noise_part = np.einsum('ij,...jk,lk->...il', m_inverse, sigma_z, m_inverse)
    j = parameter_jacobian(correction, a)
    parameter_part = np.einsum('nij,jk,nlk->nil', j, correction.parameter_covariance, j)
    covariance = cast('FloatArray', parameter_part + noise_part)
    if single:
        return cast('FloatArray', a[0]), cast('FloatArray', covariance[0]), noise_source
    return a, covariance, noise_source


def parameter_covariance_mapping(correction: AccelCorrection) -> dict[str, Any]:
    """The ``covariance:`` section a file may carry (order, matrix): what load_correction reads back as 'full'."""
    return {'order': list(PARAMETER_NAMES), 'matrix': correction.parameter_covariance.tolist()}


__all__ = ['COVARIANCE_DIAGONAL', 'COVARIANCE_FULL', 'NOISE_FROM_CALIBRATION', 'NOISE_FROM_MESSAGE', 'NOISE_NONE',
           'AccelCorrection', 'correct', 'correct_with_covariance', 'correction_from_mapping', 'load_correction',
           'measurement_covariance', 'parameter_covariance_mapping', 'parameter_jacobian', 'parse_correction']
