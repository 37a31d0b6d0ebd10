"""The 12 sensor-error parameters: names, order, and the truth/result file format.

State order is the thesis's eq. 2.55:

    x = [θxy θxz θyx θyz θzx θzy  SFx SFy SFz  βx βy βz]

and the names are those of the design's ``calibration.yaml`` contract.
Units: misalignment in rad, scale factor dimensionless (nominal 1),
bias in m/s².

Sign convention (eq. 2.57, also written into every calibration.yaml):

    z_i = SF_i a_i + θ_ij a_j + θ_ik a_k − β_i + v_i
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from calib_rig.core.errors import ParameterFileError
from calib_rig.core.yaml_files import load_yaml_file, parse_yaml_text

PARAMETER_NAMES: tuple[str, ...] = (
    'misalign_xy', 'misalign_xz',
    'misalign_yx', 'misalign_yz',
    'misalign_zx', 'misalign_zy',
    'scale_x', 'scale_y', 'scale_z',
    'bias_x', 'bias_y', 'bias_z',
)
N_PARAMETERS = len(PARAMETER_NAMES)
PARAMETER_INDEX: dict[str, int] = {name: i for i, name in enumerate(PARAMETER_NAMES)}
PARAMETER_UNITS: dict[str, str] = {
    name: ('rad' if name.startswith('misalign') else '1' if name.startswith('scale') else 'm/s^2')
    for name in PARAMETER_NAMES
}
MISALIGN_SLICE = slice(0, 6)
SCALE_SLICE = slice(6, 9)
BIAS_SLICE = slice(9, 12)

SIGN_CONVENTION = ('z_i = scale_i * a_i + misalign_ij * a_j + misalign_ik * a_k - bias_i + noise_i; '
                   'a = reference specific force in the sensor frame (m/s^2), z = sensor output (m/s^2)')

STANDARD_GRAVITY_MPS2 = 9.80665


def nominal_state() -> npt.NDArray[np.float64]:
    """The error-free sensor: unit scale factors, no misalignment, no bias."""
    state = np.zeros(N_PARAMETERS)
    state[SCALE_SLICE] = 1.0
    return state


@dataclass(frozen=True, kw_only=True)
class SensorTruth:
    """Injected sensor errors and noise for the simulator (a ``--truth`` file)."""

    state: npt.NDArray[np.float64]
    noise_density_mps2_per_sqrt_hz: float
    bandwidth_hz: float

    def value(self, name: str) -> float:
        return float(self.state[PARAMETER_INDEX[name]])


def state_from_mapping(parameters: Mapping[str, object], *, source: str) -> npt.NDArray[np.float64]:
    """Parse a ``parameters:`` mapping (``name: value`` or ``name: {value: v}``)."""
    unknown = sorted(set(parameters) - set(PARAMETER_NAMES))
    if unknown:
        raise ParameterFileError(f'{source}: unknown parameter name(s) {unknown}; '
                                 f'expected names from {list(PARAMETER_NAMES)}')
    state = nominal_state()
    for name, entry in parameters.items():
        raw = entry.get('value') if isinstance(entry, Mapping) else entry
        if isinstance(raw, bool) or not isinstance(raw, (int, float)) or not math.isfinite(raw):
            raise ParameterFileError(f'{source}: parameters.{name} is {raw!r}; expected a finite number')
        state[PARAMETER_INDEX[name]] = float(raw)
    return state


def load_truth(path: str | Path) -> SensorTruth:
    """Read a truth file: ``parameters:`` by contract name, plus ``noise:`` (parse_truth)."""
    path = Path(path)
    return truth_from_mapping(load_yaml_file(path, what='truth file'), source=str(path))


def parse_truth(text: str, *, source: str) -> SensorTruth:
    """A truth from its YAML text (a recorded copy); ParameterFileError naming ``source``."""
    return truth_from_mapping(parse_yaml_text(text, source=source, what='truth file'), source=source)


def truth_from_mapping(document: object, *, source: str) -> SensorTruth:
    if not isinstance(document, Mapping) or 'parameters' not in document:
        raise ParameterFileError(f'{source}: expected a mapping with a "parameters:" key')
    unknown = sorted(set(document) - {'parameters', 'noise', 'description'}, key=str)
    if unknown:
        raise ParameterFileError(f'{source}: unknown key {unknown[0]}; expected parameters, noise, description')
    parameters = document['parameters'] or {}
    if not isinstance(parameters, Mapping):
        raise ParameterFileError(f'{source}: parameters must be a mapping of name: value')
    state = state_from_mapping(parameters, source=source)
    noise = document.get('noise') or {}
    if not isinstance(noise, Mapping):
        raise ParameterFileError(f'{source}: noise must be a mapping')
    unknown = sorted(set(noise) - {'density_mps2_per_sqrt_hz', 'bandwidth_hz'}, key=str)
    if unknown:
        raise ParameterFileError(f'{source}: unknown key noise.{unknown[0]}; '
                                 'expected density_mps2_per_sqrt_hz, bandwidth_hz')
    values = {}
    for key, default in (('density_mps2_per_sqrt_hz', 0.5e-3 * STANDARD_GRAVITY_MPS2), ('bandwidth_hz', 330.0)):
        raw = noise.get(key, default)
        if isinstance(raw, bool) or not isinstance(raw, (int, float)) or not math.isfinite(raw):
            raise ParameterFileError(f'{source}: noise.{key} is {raw!r}; expected a finite number')
        values[key] = float(raw)
    if values['density_mps2_per_sqrt_hz'] < 0 or values['bandwidth_hz'] <= 0:
        raise ParameterFileError(f'{source}: noise density must be >= 0 and bandwidth > 0')
    return SensorTruth(state=state, noise_density_mps2_per_sqrt_hz=values['density_mps2_per_sqrt_hz'],
                       bandwidth_hz=values['bandwidth_hz'])
