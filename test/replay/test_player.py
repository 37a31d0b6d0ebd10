"""The player feeds the live estimator node (use_sim_time) and it computes what the offline replay computes.

One bag (test/data/out_of_spec_fail) is played in two parts, under the
namespace /replay_test, at twice its speed, to the live estimator "A"
listening from the start, to a recorder, and (second part only) to a second
live estimator "B" under /late that starts after the first part: an
estimator that was not listening when the plan started. Then:

- A's calibration.yaml equals the offline replay of the fixture (to 1e-9;
  the same pairs, counted);
- the bag recorded from the graph, replayed offline, differs from B's result
  and says why (B had not heard the first pairs); with --as-live it equals
  B's result to 1e-9.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import yaml

from calib_rig.bag.qos import Durability, Reliability
from calib_rig.bag.reader import BagReader
from calib_rig.core.cell_config import Ports, Sampling, build_cell_config
from calib_rig.core.results import read_calibration
from calib_rig.process import stop_process
from calib_rig.replay import recorded_config, replay
from conftest import fixture_bag

REPO = Path(__file__).resolve().parents[2]
NS = '/replay_test'
FIXTURE = 'out_of_spec_fail'
RATE = 2.0
PART_1 = (6.0, 7.0)     # start offset, duration in the bag (s): from before the plan (leg 0 runs from 7.1 s) into leg 0
PART_2 = (13.0, 26.0)   # the rest, to past the plan's end
STREAMS = ['imu/data_raw', 'imu/reference', 'motor/state']
RTOL = 1e-9


def _estimator(processes, env, tmp: Path, name: str, namespace: str, config: dict, *extra: str):
    """A live estimator with the run's recorded plan, spec and truth, as the runner starts it (cell_config)."""
    # The estimator's settings as the fixture's run had them: it was recorded before the leg-end guard
    # and before the rig terms were estimated by default.
    params = yaml.safe_load((REPO / 'config' / 'cell.yaml').read_text())
    params['/**/estimator']['ros__parameters']['leg_end_guard_s'] = float(config['leg_end_guard_s'])
    params['/**/estimator']['ros__parameters']['estimate_rig_terms'] = config['estimate_rig_terms'] == 'true'
    params_file = tmp / f'{name}_cell.yaml'
    params_file.write_text(yaml.safe_dump(params))
    cell = build_cell_config(plan_file=config['plan'], sensor_spec_file=config['sensor_spec'],
                             params_file=params_file, truth_file=config['truth'], simulated=True,
                             run_id=f'player-test-{name}')
    # The fixture's IMU ran at 50 Hz; the ports are not the estimator's business, only named.
    cell = cell.with_devices(sampling=Sampling(imu_rate_hz=50.0, encoder_sample_period_s=0.002),
                             ports=Ports(motor='none:motor', encoder='none:encoder', imu='none:imu'))
    config_file = tmp / f'{name}_cell_config.yaml'
    config_file.write_text(cell.to_yaml())
    argv = [sys.executable, '-m', 'calib_rig.nodes.estimator', '--ros-args', '-r', f'__ns:={namespace}',
            '-p', 'use_sim_time:=true', '-p', f'cell_config_file:={config_file}',
            '-p', f'output_dir:={tmp / name}', *extra]
    return processes.start(name, argv, env=env, log_path=str(tmp / f'{name}.log'))


def _player(processes, env, tmp: Path, name: str, part, subscribers: int):
    offset, duration = part
    argv = [sys.executable, '-m', 'calib_rig.nodes.player', str(fixture_bag(FIXTURE)), '--rate', str(RATE),
            '--start-offset', str(offset), '--duration', str(duration), '--topics', *STREAMS,
            '--wait-for-subscribers', str(subscribers), '--delay', '0.2', '--linger', '0.5',
            '--ros-args', '-r', f'__ns:={NS}']
    return processes.start(name, argv, env=env, log_path=str(tmp / f'{name}.log'))


def _wait_result(log: Path, timeout_s: float, procs) -> None:
    """Until the estimator logs its result (after calibration.yaml, the report and the latched publish)."""
    deadline = time.monotonic() + timeout_s
    while 'pairs; written to' not in (log.read_text() if log.is_file() else ''):
        dead = [p for p in procs if not p.alive()]
        assert not dead, f'{dead[0].name} died: {Path(dead[0].log_path).read_text()[-2000:]}'
        assert time.monotonic() < deadline, f'no result in {log} within {timeout_s} s'
        time.sleep(0.2)


def _close(a, b) -> bool:
    return (a is None and b is None) or (a is not None and b is not None and abs(a - b) <= RTOL * abs(b))


def test_player_feeds_the_live_estimator_as_the_offline_replay_computes(tmp_path, ros_env, processes):
    with BagReader(fixture_bag(FIXTURE)) as bag:
        recorded = recorded_config(bag)
        config = {k: str(v) for k, v in recorded.write_files(tmp_path / 'config').items()}
        config['leg_end_guard_s'] = str(recorded.leg_end_guard_s)
        config['estimate_rig_terms'] = 'true' if recorded.estimate_rig_terms else 'false'
        counts_in_bag = {t: i.count for t, i in bag.topics.items()}
    late = [f'/late/calibration/{t}' for t in ('config', 'result', 'error_state')]
    recorder = processes.start('recorder', [
        sys.executable, '-m', 'calib_rig.nodes.recorder', '--ros-args', '-p', f'output_dir:={tmp_path / "graph_bag"}',
        '-p', 'discovery_period_s:=0.2', '-p', f'topics:=[{",".join([f"{NS}/{t}" for t in STREAMS] + late)}]'],
        env=ros_env, log_path=str(tmp_path / 'recorder.log'))
    estimator_a = _estimator(processes, ros_env, tmp_path, 'live_a', NS, config)
    player_1 = _player(processes, ros_env, tmp_path, 'player_1', PART_1, subscribers=2)   # A and the recorder
    assert player_1.popen.wait(timeout=90) == 0, Path(player_1.log_path).read_text()
    # B hears the second part only: the player waits for A, B and the recorder before it plays.
    estimator_b = _estimator(processes, ros_env, tmp_path, 'live_b', '/late', config,
                             *[x for t in STREAMS for x in ('-r', f'{t}:={NS}/{t}')])
    player_2 = _player(processes, ros_env, tmp_path, 'player_2', PART_2, subscribers=3)
    assert player_2.popen.wait(timeout=120) == 0, Path(player_2.log_path).read_text()
    _wait_result(tmp_path / 'live_a.log', 90, [estimator_a, estimator_b])
    _wait_result(tmp_path / 'live_b.log', 90, [estimator_a, estimator_b])
    time.sleep(1.0)   # B's latched result reaches the recorder
    assert stop_process(recorder, grace_s=10) == 0, Path(recorder.log_path).read_text()

    # Every message was played; A's result is the offline replay's, pair for pair.
    played = Path(player_1.log_path).read_text() + Path(player_2.log_path).read_text()
    assert 'played' in played
    offline = replay(fixture_bag(FIXTURE), out_dir=tmp_path / 'offline', report=False)
    live_a = read_calibration(tmp_path / 'live_a' / 'calibration.yaml')
    assert live_a.estimator['n_pairs'] == offline.outcome.calibration.estimator['n_pairs']
    assert live_a.verdict == offline.outcome.calibration.verdict == 'fail'
    mine = offline.outcome.calibration.by_name()
    for p in live_a.parameters:
        assert p.observable == mine[p.name].observable
        assert _close(p.value, mine[p.name].value) and _close(p.sigma, mine[p.name].sigma), p.name

    # The graph's bag: every played stream sample, with its offered QoS; B's outputs.
    with BagReader(tmp_path / 'graph_bag') as graph:
        for t in STREAMS:
            assert graph.topics[f'{NS}/{t}'].count == sum(1 for _ in graph.records([f'{NS}/{t}']))
        assert graph.topics[f'{NS}/imu/data_raw'].offered_qos[0].reliability == Reliability.BEST_EFFORT
        assert graph.topics[f'{NS}/motor/state'].offered_qos[0].reliability == Reliability.RELIABLE
        assert graph.topics['/late/calibration/result'].offered_qos[0].durability == Durability.TRANSIENT_LOCAL
        (result,) = [m.msg for m in graph.messages(['/late/calibration/result'])]
        stamp = result.header.stamp.sec * 10**9 + result.header.stamp.nanosec
        with BagReader(fixture_bag(FIXTURE)) as bag:
            assert bag.start_ns <= stamp <= bag.end_ns   # B's clock was the bag's: /clock from the player
        graph_reference = graph.topics[f'{NS}/imu/reference'].count
    assert graph_reference == counts_in_bag['/cell/imu/reference']   # no sample lost on the way

    # B missed the first pairs: the replay of the graph's bag says so, and --as-live reproduces B.
    plain = replay(tmp_path / 'graph_bag', out_dir=tmp_path / 'plain', report=False)
    assert plain.live is not None and not plain.live.agrees
    assert any('had not used the first' in line for line in plain.live.explanation), plain.live.explanation
    assert plain.live.skip_for_live and plain.live.skip_for_live > 0
    as_live = replay(tmp_path / 'graph_bag', out_dir=tmp_path / 'as_live', as_live=True, report=False)
    assert as_live.live.agrees, (as_live.live.line(), as_live.live.explanation)
    live_b = read_calibration(tmp_path / 'live_b' / 'calibration.yaml')
    got = as_live.outcome.calibration.by_name()
    assert live_b.estimator['n_pairs'] == as_live.outcome.calibration.estimator['n_pairs']
    for p in live_b.parameters:
        assert _close(p.value, got[p.name].value) and _close(p.sigma, got[p.name].sigma), p.name


def test_the_player_offers_the_recorded_qos_and_reroots_the_cell_namespace():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

    from calib_rig.nodes.player import cell_namespace, playback_profile
    with BagReader(fixture_bag(FIXTURE)) as bag:
        assert cell_namespace(bag.topics) == '/cell'
        sensor = playback_profile(bag.topics['/cell/imu/data_raw'].offered_qos)
        latched = playback_profile(bag.topics['/cell/calibration/result'].offered_qos)
        motor_offer = bag.topics['/cell/motor/state'].offered_qos
        motor = playback_profile(motor_offer)
    assert (sensor.reliability, sensor.durability) == (ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)
    assert (latched.reliability, latched.durability) == (ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
    # Recorded volatile (before the motor node kept its history), played transient-local: the cell's
    # readers of the motor state ask for it (nodes.common.MOTOR_STATE_QOS).
    assert [o.durability.name for o in motor_offer] == ['VOLATILE']
    assert (motor.reliability, motor.durability) == (ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
    assert sensor.history == HistoryPolicy.KEEP_LAST and sensor.depth == 100   # the graph reports neither
    assert cell_namespace(['/diagnostics', '/a/b/x', '/a/b/y/z']) == '/a/b'
    assert cell_namespace(['/x', '/y']) == '/'
