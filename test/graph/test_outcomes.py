"""The operator script's exit status, one per outcome (calib_rig.cell.outcomes), on real short runs.

PASS (0), NODE FAILURE (21), INTERRUPTED (130) and BAD INPUT (2) are checked in test_cell.py,
ABORTED (20) in test_hardware_mode.py; here the three verdicts that are not PASS.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from calib_rig.cell.outcomes import Outcome
from calib_rig.core.results import read_calibration

REPO = Path(__file__).resolve().parents[2]
PLANS = REPO / 'test' / 'data' / 'plans'
TRUTH = REPO / 'config' / 'truth'
CELL = [sys.executable, '-m', 'calib_rig.cell']


def _spec_with_scale_tolerance(tmp_path: Path, tolerance: float) -> Path:
    spec = yaml.safe_load((REPO / 'config' / 'sensors' / 'adis16400.yaml').read_text())
    spec['tolerances']['scale'] = tolerance
    path = tmp_path / 'spec.yaml'
    path.write_text(yaml.safe_dump(spec))
    return path


@pytest.mark.parametrize('case', ['fail', 'inconclusive', 'not_observable'])
def test_each_verdict_has_its_exit_status(case, tmp_path, ros_env, ros_domain_id, processes):
    args = ['--seed', '5', '--imu-rate-hz', '50', '--namespace', f'/outcome_{ros_domain_id}',
            '--out', str(tmp_path / 'run'), '--quiet']
    if case == 'fail':
        args += ['--plan', str(PLANS / 'fixture_two_legs_short.yaml'), '--truth', str(TRUTH / 'out_of_spec.yaml')]
        expected, verdict = Outcome.FAIL, 'fail'
    elif case == 'inconclusive':
        # A scale tolerance exactly at the default truth's largest scale error (scale_z, 1.006) puts the
        # limit inside any 2σ interval around that estimate, so more data would be needed to decide.
        truth = yaml.safe_load((TRUTH / 'default.yaml').read_text())['parameters']
        tolerance = max(abs(float(truth[f'scale_{axis}']) - 1.0) for axis in 'xyz')
        args += ['--plan', str(PLANS / 'fixture_two_legs.yaml'),
                 '--sensor-spec', str(_spec_with_scale_tolerance(tmp_path, tolerance))]
        expected, verdict = Outcome.INCONCLUSIVE, 'inconclusive'
    else:
        args += ['--plan', str(PLANS / 'fixture_single_mounting.yaml')]
        expected, verdict = Outcome.NOT_OBSERVABLE, 'not_observable'
    cell = processes.start('cell', CELL + args, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = cell.popen.communicate(timeout=240)
    assert cell.popen.returncode == int(expected), err.decode()[-3000:]
    assert read_calibration(tmp_path / 'run' / 'calibration.yaml').verdict == verdict
