"""Evidence you can trust: a damaged bag never replays to a verdict, an aborted run never passes.

The bags here are the committed fixtures rewritten by calib_rig.bag.recover
(which writes them through BagWriter, so with chunk CRCs), or cut short
first, as a recorder killed mid-run leaves them.
"""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys

import pytest
import yaml

from bag_helpers import copy_prefix, copy_tree, corrupt_chunk, strip_crcs
from calib_rig.bag.integrity import check_mcap
from calib_rig.bag.reader import BagReader
from calib_rig.bag.recover import recover_bag
from calib_rig.core.results import overall_for_run, read_calibration
from calib_rig.core.spec import SpecVerdict, Verdict
from calib_rig.replay import main, replay
from conftest import expected, fixture_bag

SEED = 20261216


@pytest.fixture(scope='module')
def rewritten(tmp_path_factory):
    """two_legs rewritten by recover: the same messages, the current writer's chunks and CRCs."""
    out = tmp_path_factory.mktemp('rewritten') / 'two_legs'
    recover_bag(fixture_bag('two_legs'), out)
    return out


def test_a_corrupted_chunk_stops_the_replay_with_one_line_naming_the_chunk(rewritten, tmp_path):
    bag = shutil.copytree(rewritten, tmp_path / 'damaged')
    (mcap,) = bag.glob('*.mcap')
    # 64 random bytes inside an ErrorState message, which the replay itself never decodes:
    # without CRCs nothing could tell, and the replay would print its PASS.
    damage = corrupt_chunk(mcap, seed=SEED, topic='/cell/calibration/error_state')
    done = subprocess.run([sys.executable, '-m', 'calib_rig.replay', str(bag), '--out', str(tmp_path / 'out'),
                           '--no-report'], capture_output=True, text=True, timeout=120)
    print(done.stderr)
    assert done.returncode != 0, done.stdout
    assert damage.chunk.crc != 0, 'the writer wrote no chunk CRC'
    (line,) = done.stderr.strip().splitlines()
    assert line.startswith('replay: ') and str(mcap) in line, line
    assert f'chunk {damage.chunk.index} at byte {damage.chunk.offset}' in line, line
    assert f'0x{damage.chunk.crc:08x}' in line and f'0x{damage.computed_crc:08x}' in line, line
    assert not (tmp_path / 'out').exists()


@pytest.fixture(scope='module')
def aborted(tmp_path_factory):
    """two_legs cut at 85 % of its file (well into leg 1, before DONE), as a killed recorder leaves it, recovered."""
    root = tmp_path_factory.mktemp('aborted')
    mcap = fixture_bag('two_legs') / 'bag.mcap'
    cut = copy_prefix(mcap, root / 'killed' / 'bag.mcap', int(0.85 * mcap.stat().st_size))
    recover_bag(cut.parent, root / 'recovered')
    return root / 'recovered'


def test_the_recovered_bag_of_an_aborted_run_is_incomplete_and_never_passes(aborted, tmp_path, capsys):
    assert main([str(aborted), '--out', str(tmp_path / 'out'), '--no-report']) == 0
    out = capsys.readouterr().out
    document = yaml.safe_load((tmp_path / 'out' / 'calibration.yaml').read_text())
    run = document['run']
    assert run['complete'] is False
    assert 'before DONE' in run['reason'] and 'RUNNING in leg 1 (inverted; the plan fixture_two_legs has 2 legs)' \
        in run['reason'], run
    verdict = document['verdict']
    # Every parameter passes on these data (rank 12 after 3/4 of leg 1), yet the run did not finish.
    assert document['observability']['rank'] == 12
    assert {p['verdict'] for p in verdict['parameters'].values()} == {'pass'} and len(verdict['parameters']) == 12
    assert verdict['overall'] == 'inconclusive'
    assert verdict['reasons'] == [f'the run is incomplete: {run["reason"]}',
                                  'the parameters alone give pass; their own verdicts stay in verdict.parameters']
    assert read_calibration(tmp_path / 'out' / 'calibration.yaml').run_complete is False
    assert 'calibration INCONCLUSIVE; rank 12/12' in out
    assert f'run INCOMPLETE: {run["reason"]}. Overall verdict inconclusive, never pass; the parameters alone give ' \
           'pass' in out, out
    # The recovered bag carries CRCs (recover wrote it): the evidence says they were verified.
    assert document['evidence']['crc'].startswith('verified: ') and 'not verified' not in document['evidence']['crc']


def test_a_complete_run_is_marked_complete_and_its_bag_pinned_in_the_evidence(rewritten, tmp_path):
    result = replay(rewritten, out_dir=tmp_path / 'out', report=False)
    document = yaml.safe_load((tmp_path / 'out' / 'calibration.yaml').read_text())
    assert document['run'] == {'complete': True} and document['verdict']['reasons'] == []
    assert document['verdict']['overall'] == expected('two_legs')['verdict']   # the rewrite changes no message
    (mcap,) = rewritten.glob('*.mcap')
    with BagReader(rewritten) as bag:
        count = bag.message_count
    assert document['evidence'] == {
        'bag': str(rewritten.resolve()), 'files': [mcap.name],
        'content_sha256': hashlib.sha256(mcap.read_bytes()).hexdigest(), 'messages': count,
        'crc': check_mcap(mcap).line()}
    assert result.outcome.calibration.evidence == document['evidence']
    assert result.outcome.calibration.run_complete


def test_a_bag_written_before_crcs_replays_with_its_crcs_reported_not_verified(tmp_path):
    old = copy_tree(fixture_bag('single_mounting'), tmp_path / 'old_bag')
    strip_crcs(old / 'bag.mcap')   # as the writer wrote every bag before the CRCs
    replay(old, out_dir=tmp_path / 'out', report=False)
    document = yaml.safe_load((tmp_path / 'out' / 'calibration.yaml').read_text())
    assert document['evidence']['crc'].startswith('not verified (written without CRCs')
    assert document['run'] == {'complete': True} and document['verdict']['overall'] == 'not_observable'


@pytest.mark.parametrize('data_verdict', list(Verdict))
def test_an_incomplete_run_is_inconclusive_whatever_its_parameters_say(data_verdict):
    verdict = SpecVerdict(overall=data_verdict, parameters=(), confidence_sigma=2.0, spec_name='adis16400')
    assert overall_for_run(verdict, run_complete=True) == (data_verdict.value, ())
    overall, reasons = overall_for_run(verdict, run_complete=False, incomplete_reason='the plan stopped in FAULT')
    assert overall == 'inconclusive' and reasons[0] == 'the run is incomplete: the plan stopped in FAULT'
    assert f'the parameters alone give {data_verdict.value}' in reasons[1]
    with pytest.raises(ValueError, match='needs its incomplete_reason'):
        overall_for_run(verdict, run_complete=False)
    with pytest.raises(ValueError, match='complete run'):
        overall_for_run(verdict, run_complete=True, incomplete_reason='why')


def test_a_failed_run_says_which_parameters_did_not_pass_and_why(tmp_path, capsys):
    """verdict.reasons of a complete run: each parameter that did not pass, in calibration.yaml and on the line."""
    assert main([str(fixture_bag('out_of_spec_fail')), '--out', str(tmp_path / 'out'), '--no-report']) == 0
    out = capsys.readouterr().out
    document = yaml.safe_load((tmp_path / 'out' / 'calibration.yaml').read_text())
    verdict = document['verdict']
    assert document['run'] == {'complete': True} and verdict['overall'] == 'fail'
    not_passed = [name for name, p in verdict['parameters'].items() if p['verdict'] != 'pass']
    assert not_passed and [r.split(':')[0] for r in verdict['reasons']] == not_passed, verdict['reasons']
    failed = [r for r, name in zip(verdict['reasons'], not_passed) if verdict['parameters'][name]['verdict'] == 'fail']
    assert failed and all('lies entirely outside the limit' in r and '(2 sigma)' in r for r in failed), failed
    assert f'not passed: {"; ".join(verdict["reasons"])}' in out, out
