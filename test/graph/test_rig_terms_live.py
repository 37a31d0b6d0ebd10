"""The extended estimate on a live run (issue 11): the rig's own terms estimated with the 12 by the live
estimator node, and the same by the replay of its bag.

The simulated rig's radius is 1 mm longer than the plan says (0.22 %: less than anyone can promise about
where a proof mass sits in its package). The operator's runner with ``--rig-terms`` gives a result whose
combined uncertainty covers the truth; the replay of the run's bag, with the settings the bag recorded,
equals it; the same bag replayed with the 12-state model alone is wrong by many of its own σ.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import yaml

from calib_rig.cell.outcomes import Outcome
from calib_rig.core.parameters import PARAMETER_NAMES
from calib_rig.replay import replay

REPO = Path(__file__).resolve().parents[2]
SHORT_PLAN = REPO / 'config' / 'plans' / 'short.yaml'
RADIUS_ERROR_M = 0.001


def test_a_live_run_with_rig_terms_covers_a_radius_error_and_equals_its_replay(
        tmp_path, ros_env, ros_domain_id, processes):
    sim_rig = tmp_path / 'sim_rig.yaml'
    sim_rig.write_text(yaml.safe_dump({'geometry': {'radius_error_m': RADIUS_ERROR_M}}))
    run_dir = tmp_path / 'run'
    cell = processes.start('cell', [sys.executable, '-m', 'calib_rig.cell', '--plan', str(SHORT_PLAN),
                                    '--rig', str(sim_rig), '--rig-terms', '--seed', '11',
                                    '--namespace', f'/rig_terms_{ros_domain_id}', '--out', str(run_dir), '--quiet'],
                           env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = cell.popen.communicate(timeout=400)
    # With the radius unknown to ±1 mm the short plan's U may reach a limit: pass or inconclusive.
    assert cell.popen.returncode in (int(Outcome.PASS), int(Outcome.INCONCLUSIVE)), err.decode()[-3000:]
    document = yaml.safe_load((run_dir / 'calibration.yaml').read_text())
    # The live node estimated the rig terms and stated the budget; the 12's combined u covers the truth.
    # (The short plan's two mountings cannot separate the radius: it is a type-B term of the budget.)
    assert {'time_offset_s', 'clock_error_ppm'} <= set(document['rig']['estimated'])
    assert 'radius_error_m' in document['rig']['type_b'] and 'radius_error_m' in document['uncertainty']['terms']
    errors = document['simulation']['error']
    for name in PARAMETER_NAMES:
        assert abs(errors[name]['error_over_combined']) <= 3.0, (name, errors[name])
    # The bag says how its result was computed, and its replay gives the live result.
    result = replay(run_dir / 'bag', out_dir=tmp_path / 'replay', report=False)
    # (the rig terms on because the bag recorded estimate_rig_terms: true, with the rig file and the site)
    assert result.settings.source == 'recorded in the bag'
    assert result.settings.rig is not None and result.settings.site is not None
    assert result.live is not None and result.live.agrees, (result.live.line(), result.live.explanation)
    replayed = yaml.safe_load((tmp_path / 'replay' / 'calibration.yaml').read_text())
    assert replayed['uncertainty']['parameters'] == document['uncertainty']['parameters']
    # The same bag with the 12-state model: its σ does not hold the radius error.
    twelve = replay(run_dir / 'bag', out_dir=tmp_path / 'twelve', report=False, rig_terms=False)
    assert twelve.outcome.extended is None and twelve.outcome.calibration.rig is None
    errors_12 = twelve.outcome.calibration.simulation['error']
    worst = max(abs(errors_12[name]['error_over_sigma']) for name in PARAMETER_NAMES)
    assert worst > 5.0, errors_12
