"""A rest hold that reads one count every sample does not make R zero: σ ≥ LSB/√12."""

import math
from pathlib import Path

import numpy as np
import pytest

from calib_rig.core.calibration import PairedSamples, noise_sigma_mps2
from calib_rig.core.spec import load_spec

REPO = Path(__file__).resolve().parents[2]
SPEC = REPO / 'config' / 'sensors' / 'adis16400.yaml'


def _rest_samples(measured):
    n = len(measured)
    return PairedSamples.from_lists(stamp_ns=np.arange(n) * 5_000_000, measured_mps2=measured,
                                    reference_mps2=np.tile([0.0, 0.0, 9.80665], (n, 1)),
                                    table_omega_rad_s=np.zeros(n), leg_index=np.zeros(n, dtype=int))


def test_a_quiet_axis_gets_the_quantisation_floor_and_a_noisy_one_its_own_sigma():
    spec = load_spec(SPEC)
    assert spec.resolution_mps2 == pytest.approx(3.33e-3 * 9.80665, rel=1e-4)
    rng = np.random.default_rng(7)
    measured = np.column_stack([rng.normal(0.1, 0.113, 400), rng.normal(-0.2, 0.113, 400),
                                np.full(400, 9.80665 - 0.29)])  # z: the same count every sample
    sigma = noise_sigma_mps2(_rest_samples(measured), noise_model='static', spec=spec)
    assert sigma[2] == pytest.approx(spec.resolution_mps2 / math.sqrt(12.0))
    assert sigma[:2] == pytest.approx([0.113, 0.113], rel=0.1)


def test_table_limits_come_from_the_cell_parameter_file(tmp_path):
    from calib_rig.core.cell_config import build_cell_config
    kwargs = dict(plan_file=REPO / 'config' / 'plans' / 'short.yaml', sensor_spec_file=SPEC, simulated=False)
    limits = build_cell_config(params_file=REPO / 'config' / 'cell.yaml', **kwargs).limits
    assert (limits.max_alpha_rad_s2, limits.range_margin) == (1.2, 0.9)
    (tmp_path / 'cell.yaml').write_text('/**/motor_command:\n  ros__parameters:\n    max_alpha_rad_s2: 1.5\n')
    assert build_cell_config(params_file=tmp_path / 'cell.yaml', **kwargs).limits.max_alpha_rad_s2 == 1.5
