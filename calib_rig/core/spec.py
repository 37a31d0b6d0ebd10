"""Sensor specifications (config/sensors/*.yaml) and the pass / fail verdict.

A spec file::

    name: ADIS16400
    description: free text
    range_mps2: 176.5197                 # ±18 g
    noise: {density_mps2_per_sqrt_hz: 0.004903325, bandwidth_hz: 330.0}
    tolerances: {misalign_rad: 0.0034, scale: 0.01, bias_mps2: 0.4903325}   # allowed |value − nominal|

Verdict per parameter, with d = value − nominal, L the tolerance and the
k-σ interval [d − kσ, d + kσ] (k = 2 by default):

- not_observable: the data do not determine it (observability.py);
- pass: the whole interval lies inside [−L, L];
- fail: the whole interval lies outside [−L, L];
- inconclusive: the interval straddles a limit (more data would decide).

Overall: pass only if all 12 are observable and pass; otherwise fail if any
fails, else not_observable if any is, else inconclusive.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping, Sequence, Set
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from calib_rig.core.errors import ParameterFileError
from calib_rig.core.estimator import appendix_c_noise_sigma_mps2
from calib_rig.core.parameters import N_PARAMETERS, PARAMETER_NAMES, nominal_state
from calib_rig.core.yaml_files import load_yaml_file, parse_yaml_text

DEFAULT_CONFIDENCE_SIGMA = 2.0


class Verdict(str, enum.Enum):
    PASS = 'pass'
    FAIL = 'fail'
    INCONCLUSIVE = 'inconclusive'
    NOT_OBSERVABLE = 'not_observable'


@dataclass(frozen=True, kw_only=True)
class SensorSpec:
    name: str
    description: str
    range_mps2: float
    noise_density_mps2_per_sqrt_hz: float
    bandwidth_hz: float
    misalign_limit_rad: float
    scale_limit: float
    bias_limit_mps2: float
    # Gyro noise density, only for the covariance the IMU driver publishes (0: not specified).
    gyro_noise_density_rad_s_per_sqrt_hz: float = 0.0
    resolution_mps2: float = 0.0      # one LSB of the output; its rounding is noise the rest holds may not show
    source: str = '<memory>'

    @property
    def noise_sigma_mps2(self) -> float:
        """Per-sample white-noise σ, Appendix C."""
        return appendix_c_noise_sigma_mps2(noise_density_mps2_per_sqrt_hz=self.noise_density_mps2_per_sqrt_hz,
                                           bandwidth_hz=self.bandwidth_hz)

    @property
    def gyro_noise_sigma_rad_s(self) -> float:
        """Per-sample gyro σ by the same Appendix C rule, σ = density · √(1.6 · BW)."""
        return self.gyro_noise_density_rad_s_per_sqrt_hz * math.sqrt(1.6 * self.bandwidth_hz)

    def limits(self) -> npt.NDArray[np.float64]:
        """Allowed |value − nominal| per parameter, eq. 2.55 order."""
        return np.array([self.limit(name) for name in PARAMETER_NAMES])

    def limit(self, name: str) -> float:
        if name.startswith('misalign'):
            return self.misalign_limit_rad
        if name.startswith('scale'):
            return self.scale_limit
        return self.bias_limit_mps2

    @staticmethod
    def nominal() -> npt.NDArray[np.float64]:
        return nominal_state()


def _number(value: object, *, source: str, key: str, positive: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterFileError(f'{source}: {key} is {value!r}; expected a finite number')
    if positive and value <= 0:
        raise ParameterFileError(f'{source}: {key} is {value!r}; it must be > 0')
    return float(value)


def _keys(mapping: object, *, required: Set[str], optional: Set[str] = frozenset(), source: str,
          key: str) -> Mapping[str, object]:
    if not isinstance(mapping, Mapping):
        raise ParameterFileError(f'{source}: {key or "top level"} must be a mapping')
    prefix = f'{key}.' if key else ''
    unknown = sorted(set(mapping) - required - optional, key=str)
    if unknown:
        raise ParameterFileError(f'{source}: unknown key {prefix}{unknown[0]}; expected {sorted(required | optional)}')
    missing = sorted(required - set(mapping))
    if missing:
        raise ParameterFileError(f'{source}: missing key {prefix}{missing[0]}')
    return mapping


def load_spec(path: str | Path) -> SensorSpec:
    """Read and parse a sensor spec file (parse_spec)."""
    path = Path(path)
    return spec_from_mapping(load_yaml_file(path, what='sensor spec file'), source=str(path))


def parse_spec(text: str, *, source: str) -> SensorSpec:
    """A sensor spec from its YAML text (a recorded copy); ParameterFileError naming ``source``."""
    return spec_from_mapping(parse_yaml_text(text, source=source, what='sensor spec'), source=source)


def spec_from_mapping(document: Any, *, source: str) -> SensorSpec:
    top = _keys(document, required={'name', 'range_mps2', 'noise', 'tolerances'},
                optional={'description', 'resolution_mps2'}, source=source, key='')
    noise = _keys(top['noise'], required={'density_mps2_per_sqrt_hz', 'bandwidth_hz'},
                  optional={'gyro_density_rad_s_per_sqrt_hz'}, source=source, key='noise')
    tol = _keys(top['tolerances'], required={'misalign_rad', 'scale', 'bias_mps2'}, source=source, key='tolerances')
    return SensorSpec(
        name=str(top['name']), description=str(top.get('description', '')),
        range_mps2=_number(top['range_mps2'], source=source, key='range_mps2'),
        noise_density_mps2_per_sqrt_hz=_number(noise['density_mps2_per_sqrt_hz'], source=source,
                                               key='noise.density_mps2_per_sqrt_hz'),
        bandwidth_hz=_number(noise['bandwidth_hz'], source=source, key='noise.bandwidth_hz'),
        gyro_noise_density_rad_s_per_sqrt_hz=(
            _number(noise['gyro_density_rad_s_per_sqrt_hz'], source=source, key='noise.gyro_density_rad_s_per_sqrt_hz',
                    positive=False) if 'gyro_density_rad_s_per_sqrt_hz' in noise else 0.0),
        misalign_limit_rad=_number(tol['misalign_rad'], source=source, key='tolerances.misalign_rad'),
        scale_limit=_number(tol['scale'], source=source, key='tolerances.scale'),
        bias_limit_mps2=_number(tol['bias_mps2'], source=source, key='tolerances.bias_mps2'),
        resolution_mps2=(_number(top['resolution_mps2'], source=source, key='resolution_mps2')
                         if 'resolution_mps2' in top else 0.0),
        source=source)


@dataclass(frozen=True, kw_only=True)
class ParameterVerdict:
    name: str
    verdict: Verdict
    value: float | None
    sigma: float | None
    nominal: float
    limit: float
    deviation: float | None          # value − nominal
    interval: tuple[float, float] | None   # deviation ± k σ


@dataclass(frozen=True, kw_only=True)
class SpecVerdict:
    overall: Verdict
    parameters: tuple[ParameterVerdict, ...]
    confidence_sigma: float
    spec_name: str

    def by_name(self) -> dict[str, ParameterVerdict]:
        return {p.name: p for p in self.parameters}


def judge_parameter(*, deviation: float, sigma: float, limit: float, k_sigma: float = DEFAULT_CONFIDENCE_SIGMA,
                    observable: bool = True) -> Verdict:
    """The rule of the module docstring for one parameter."""
    if not observable:
        return Verdict.NOT_OBSERVABLE
    low, high = deviation - k_sigma * sigma, deviation + k_sigma * sigma
    if -limit <= low and high <= limit:
        return Verdict.PASS
    if high < -limit or low > limit:
        return Verdict.FAIL
    return Verdict.INCONCLUSIVE


def overall_verdict(verdicts: Sequence[Verdict]) -> Verdict:
    if verdicts and all(v is Verdict.PASS for v in verdicts):
        return Verdict.PASS
    for outcome in (Verdict.FAIL, Verdict.NOT_OBSERVABLE):
        if any(v is outcome for v in verdicts):
            return outcome
    return Verdict.INCONCLUSIVE


def judge(*, state: npt.ArrayLike, sigma: npt.ArrayLike, observable: Sequence[bool], spec: SensorSpec,
          k_sigma: float = DEFAULT_CONFIDENCE_SIGMA) -> SpecVerdict:
    """Verdict on every parameter and overall; unobservable values are ignored, never judged."""
    state, sigma = np.asarray(state, dtype=float), np.asarray(sigma, dtype=float)
    if state.shape != (N_PARAMETERS,) or sigma.shape != (N_PARAMETERS,) or len(observable) != N_PARAMETERS:
        raise ValueError('state, sigma and observable need 12 entries each')
    nominal, limits = spec.nominal(), spec.limits()
    out = []
    for k, name in enumerate(PARAMETER_NAMES):
        if not observable[k]:
            out.append(ParameterVerdict(name=name, verdict=Verdict.NOT_OBSERVABLE, value=None, sigma=None,
                                        nominal=float(nominal[k]), limit=float(limits[k]), deviation=None,
                                        interval=None))
            continue
        deviation = float(state[k] - nominal[k])
        verdict = judge_parameter(deviation=deviation, sigma=float(sigma[k]), limit=float(limits[k]), k_sigma=k_sigma)
        out.append(ParameterVerdict(name=name, verdict=verdict, value=float(state[k]), sigma=float(sigma[k]),
                                    nominal=float(nominal[k]), limit=float(limits[k]), deviation=deviation,
                                    interval=(deviation - k_sigma * float(sigma[k]),
                                              deviation + k_sigma * float(sigma[k]))))
    return SpecVerdict(overall=overall_verdict([p.verdict for p in out]), parameters=tuple(out),
                       confidence_sigma=k_sigma, spec_name=spec.name)
