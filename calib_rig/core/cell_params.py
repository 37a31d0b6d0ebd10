"""The limits the motor command node will enforce, read from the cell's ROS parameter file.

The cell runner and the plan tool check a plan against the same numbers the
motor node gets, so a plan refused by one is refused by all three.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from calib_rig.core.parameters import STANDARD_GRAVITY_MPS2
from calib_rig.core.yaml_files import load_yaml_file

DEFAULT_CELL_PARAMS = Path(__file__).resolve().parents[2] / 'config' / 'cell.yaml'


@dataclass(frozen=True, kw_only=True)
class MotorLimits:
    sensor_range_g: float = 18.0
    range_margin: float = 0.9
    table_rating_rad_s: float = 36.6
    max_alpha_rad_s2: float = 1.2

    @property
    def sensor_range_mps2(self) -> float:
        return self.sensor_range_g * STANDARD_GRAVITY_MPS2


def motor_limits(params_file: str | Path = DEFAULT_CELL_PARAMS) -> MotorLimits:
    """The motor_command section (``/**/motor_command: ros__parameters:``) over the node's defaults."""
    document = load_yaml_file(params_file, what='cell parameter file') or {}
    values = {}
    for key, section in document.items() if isinstance(document, dict) else ():
        if str(key).rstrip('/').endswith('motor_command') and isinstance(section, dict):
            params = section.get('ros__parameters') or {}
            values.update({k: float(v) for k, v in params.items() if k in MotorLimits.__dataclass_fields__})
    return MotorLimits(**values)
