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

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from calib_rig.core.errors import ParameterFileError
from calib_rig.core.yaml_files import load_yaml_file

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
        raw: Any = entry.get('value') if isinstance(entry, Mapping) else entry   # YAML: float() decides
        try:
            state[PARAMETER_INDEX[name]] = float(raw)
        except (TypeError, ValueError):
            raise ParameterFileError(f'{source}: parameters.{name} is {raw!r}, not a number') from None
    if not np.all(np.isfinite(state)):
        raise ParameterFileError(f'{source}: a parameter is not finite')
    return state


def load_truth(path: str | Path) -> SensorTruth:
    """Read a truth file: ``parameters:`` by contract name, plus ``noise:``."""
    path = Path(path)
    document = load_yaml_file(path, what='truth file')
    if not isinstance(document, Mapping) or 'parameters' not in document:
        raise ParameterFileError(f'{path}: expected a mapping with a "parameters:" key')
    unknown = sorted(set(document) - {'parameters', 'noise', 'description'})
    if unknown:
        raise ParameterFileError(f'{path}: unknown top-level key(s) {unknown}')
    state = state_from_mapping(document['parameters'] or {}, source=str(path))
    noise = document.get('noise') or {}
    unknown = sorted(set(noise) - {'density_mps2_per_sqrt_hz', 'bandwidth_hz'})
    if unknown:
        raise ParameterFileError(f'{path}: unknown key(s) under noise: {unknown}')
    density = float(noise.get('density_mps2_per_sqrt_hz', 0.5e-3 * STANDARD_GRAVITY_MPS2))
    bandwidth = float(noise.get('bandwidth_hz', 330.0))
    if density < 0 or bandwidth <= 0:
        raise ParameterFileError(f'{path}: noise density must be >= 0 and bandwidth > 0')
    return SensorTruth(state=state, noise_density_mps2_per_sqrt_hz=density, bandwidth_hz=bandwidth)
