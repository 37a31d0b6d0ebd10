"""Re-estimating the same evidence with other settings; old bags; bags other readers open."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader

from bag_helpers import tree_hash
from calib_rig.bag.reader import BagReader, schema_type_hash
from calib_rig.bag.writer import BagWriter
from calib_rig.core.estimator import appendix_c_noise_sigma_mps2
from calib_rig.core.spec import load_spec
from calib_rig.replay import main, replay
from conftest import FIXTURES, expected, fixture_bag


def rewrite(src: Path, dst: Path, *, version: int = 9, definitions: dict[str, str] | None = None) -> Path:
    """A copy of a bag through BagWriter, message bytes unchanged; ``definitions``: topic → new .msg text."""
    definitions = definitions or {}
    with BagReader(src) as bag, BagWriter(dst, version=version) as writer:
        for topic, info in bag.topics.items():
            msgdef = definitions.get(topic, info.msgdef)
            type_hash = schema_type_hash(msgdef, info.msgtype) if topic in definitions else info.type_hash
            writer.add_topic(topic, info.msgtype, offered_qos=info.offered_qos, msgdef=msgdef, type_hash=type_hash)
        for topic, stamp, data in bag.records():
            writer.write(topic, stamp, data)
    return dst


def _sigmas(result):
    return {p.name: p.sigma for p in result.outcome.calibration.parameters}


def test_another_noise_model_uses_the_spec_sigma(tmp_path):
    static = replay(fixture_bag('out_of_spec_fail'), out_dir=tmp_path / 'static', report=False)
    other = replay(fixture_bag('out_of_spec_fail'), out_dir=tmp_path / 'appc', noise_model='appendix_c', report=False)
    spec = load_spec(static.settings.spec_file)
    sigma = appendix_c_noise_sigma_mps2(noise_density_mps2_per_sqrt_hz=spec.noise_density_mps2_per_sqrt_hz,
                                        bandwidth_hz=spec.bandwidth_hz)
    assert other.outcome.calibration.estimator['noise_model'] == 'appendix_c'
    assert other.outcome.calibration.estimator['noise_sigma_mps2'] == [sigma] * 3
    assert other.outcome.calibration.estimator['n_pairs'] == static.outcome.calibration.estimator['n_pairs']
    assert _sigmas(other) != _sigmas(static)
    assert other.live is not None and not other.live.agrees   # honestly not the live run's result any more


def test_one_leg_of_two_reports_what_it_cannot_determine(tmp_path):
    both = replay(fixture_bag('two_legs'), out_dir=tmp_path / 'both', report=False)
    one = replay(fixture_bag('two_legs'), out_dir=tmp_path / 'one', legs=[0], report=False)
    calibration = one.outcome.calibration
    assert calibration.estimator['legs'] == [0]
    assert calibration.observability['rank'] == 9
    assert calibration.verdict == 'not_observable'
    undetermined = [p for p in calibration.parameters if not p.observable]
    assert undetermined and all(p.value is None and p.sigma is None for p in undetermined)
    assert calibration.estimator['n_pairs'] < both.outcome.calibration.estimator['n_pairs']
    # Leg 1 of two again gives rank 9; both legs by option equal the default.
    assert replay(fixture_bag('two_legs'), out_dir=tmp_path / 'l1', legs=[1],
                  report=False).outcome.calibration.observability['rank'] == 9
    again = replay(fixture_bag('two_legs'), out_dir=tmp_path / 'l01', legs=[0, 1], report=False)
    assert _sigmas(again) == _sigmas(both)


def test_another_sensor_spec_judges_the_same_estimate_against_its_limits(tmp_path):
    base = replay(fixture_bag('two_legs'), out_dir=tmp_path / 'base', report=False)
    spec = yaml.safe_load(Path(base.settings.spec_file).read_text())
    spec['name'] = 'ADIS16400-tight'
    spec['tolerances']['misalign_rad'] = 0.0005      # a grade the part cannot meet
    (tmp_path / 'tight.yaml').write_text(yaml.safe_dump(spec))
    tight = replay(fixture_bag('two_legs'), out_dir=tmp_path / 'tight', sensor_spec=tmp_path / 'tight.yaml',
                   report=False)
    calibration = tight.outcome.calibration
    assert calibration.sensor == 'ADIS16400-tight'
    assert calibration.parameter_verdicts['misalign_zy']['limit'] == 0.0005
    assert calibration.verdict == 'fail'
    assert _sigmas(tight) == _sigmas(base)   # same evidence, same noise: the estimate is the same


def test_cli_options_and_their_errors(tmp_path, capsys):
    bag = fixture_bag('single_mounting')
    done = subprocess.run([sys.executable, '-m', 'calib_rig.replay', str(bag), '--out', str(tmp_path / 'a'),
                           '--noise-model', 'appendix_c', '--legs', '0', '--pair-memory-s', '5', '--no-report'],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert 'noise appendix_c' in done.stdout and 'legs 0;' in done.stdout and 'rank 9/12' in done.stdout
    for args, problem in ((['--out', tmp_path / 'a'], 'exists and is not empty'),
                          (['--out', bag / 'inside'], 'must not be inside the bag'),
                          (['--out', tmp_path / 'b', '--legs', '3'], 'has legs 0..0'),
                          (['--out', tmp_path / 'c', '--sensor-spec', tmp_path / 'nope.yaml'], 'nope.yaml')):
        assert main([str(bag), *map(str, args)]) == 1, args
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and problem in err, (args, err)
    assert not (bag / 'inside').exists()
    with pytest.raises(SystemExit):   # the node's own range (core.node_params), said by argparse
        main([str(bag), '--out', str(tmp_path / 'd'), '--pair-memory-s', '0.5'])
    assert 'pair-memory-s' in capsys.readouterr().err


def _changed(bag: Path, old: str, new: str) -> str:
    with BagReader(bag) as reader:
        text = reader.topics['/cell/motor/state'].msgdef
    assert old in text
    return text.replace(old, new, 1)


def test_a_bag_recorded_before_a_compatible_definition_change_still_replays(tmp_path):
    src = fixture_bag('out_of_spec_fail')
    old = rewrite(src, tmp_path / 'old', definitions={'/cell/motor/state': _changed(src, 'string leg_name',
                                                                                      'string leg_label')})
    before = tree_hash(old)
    result = replay(old, out_dir=tmp_path / 'out', report=False)
    assert tree_hash(old) == before
    assert any('calib_rig_msgs/msg/MotorState' in n and 'decoded with the definition embedded in the bag' in n
               for n in result.notes), result.notes
    assert result.live is not None and result.live.agrees, result.live.line()   # the same result as ever
    want = expected('out_of_spec_fail')['parameters']
    # The fixture's expected values to the last bits that a change of the summation order moves (1e-12).
    got = {p.name: p.value for p in result.outcome.calibration.parameters}
    assert got == pytest.approx({n: want[n]['value'] for n in want}, rel=1e-12, abs=1e-15)


def test_a_bag_whose_definition_lost_a_field_the_replay_needs_fails_in_one_line_naming_the_type(tmp_path):
    src = fixture_bag('out_of_spec_fail')
    old = rewrite(src, tmp_path / 'old', definitions={'/cell/motor/state': _changed(src, 'uint32 leg_index',
                                                                                      'uint32 leg_number')})
    before = tree_hash(old)
    done = subprocess.run([sys.executable, '-m', 'calib_rig.replay', str(old), '--out', str(tmp_path / 'out')],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 1
    (line,) = done.stderr.strip().splitlines()
    assert 'calib_rig_msgs/msg/MotorState' in line and 'old.mcap' in line and 'leg_index' in line, line
    assert 'another definition' in line
    assert tree_hash(old) == before


def test_a_version_8_bag_replays_the_same_and_the_mcap_package_reads_the_fixtures(tmp_path):
    src = fixture_bag('out_of_spec_fail')
    v8 = rewrite(src, tmp_path / 'v8', version=8)
    info = yaml.safe_load((v8 / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 8
    assert isinstance(info['topics_with_message_count'][0]['topic_metadata']['offered_qos_profiles'], str)
    result = replay(v8, out_dir=tmp_path / 'out', report=False)
    assert result.live is not None and result.live.agrees
    for name in FIXTURES:   # a reader other than rosbags: the mcap package, with the embedded definitions
        bag = fixture_bag(name)
        meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
        with (bag / meta['relative_file_paths'][0]).open('rb') as stream:
            reader = make_reader(stream)
            summary = reader.get_summary()
            counts = {}
            for schema, channel, _message in reader.iter_messages():
                assert schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
        assert sum(counts.values()) == meta['message_count']
        schemas = {s.name: s.data.decode() for s in summary.schemas.values()}
        assert 'uint32 leg_index' in schemas['calib_rig_msgs/msg/MotorState']
        assert 'geometry_msgs/Vector3 linear_acceleration' in schemas['sensor_msgs/msg/Imu']
        assert {t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']} == counts


def test_the_replay_and_the_run_config_never_import_rclpy():
    code = ('import sys, calib_rig.replay, calib_rig.core.run_config; '
            'assert not [m for m in sys.modules if m.startswith("rclpy")], "rclpy imported"')
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr


def test_the_cell_runner_passes_bag_version_to_the_recorder(tmp_path):
    """--bag-version overrides the params file's recorder setting, recorded as an override in cell_config."""
    from calib_rig.cell.runner import parse_args, prepare
    config, run_dir, *_ = prepare(parse_args(['--bag-version', '8', '--out', str(tmp_path / 'run')]))
    assert config.nodes['recorder']['bag_version'] == 8 and config.overrides == {'recorder': {'bag_version': 8}}
    assert not run_dir.exists()   # preparing writes nothing
    default, *_ = prepare(parse_args(['--out', str(tmp_path / 'other')]))
    assert default.nodes['recorder']['bag_version'] == 9 and not default.overrides
