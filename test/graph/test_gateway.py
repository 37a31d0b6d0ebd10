"""The gateway (calib_rig.nodes.gateway) as processes over real DDS: one way, read-only, and the cell out of reach.

a. One host, two domains, everything on shared memory (the factory side discovers across the subnet,
   and no packet of a test may leave this machine): every topic crosses, the gateway's factory node
   serves nothing and subscribes to nothing, and what a hostile participant publishes on the factory
   domain does not come out on the private one.
b. Two hosts: two network namespaces joined by a veth pair, addresses from TEST-NET-2 (198.51.100.0/24,
   never routed) inside them only. The cell (a stand-in publisher, a watcher and the gateway) in one;
   an integrator and a hostile participant that sweeps domains 0..101, multicast and unicast to the
   cell host's address, in the other: with the gateway's private side on shared memory it finds the
   gateway only; with --private-transport localhost it gets into the cell (the reason for the default).
   Processes in the factory namespace use UDP only
   (FASTDDS_BUILTIN_TRANSPORTS=UDPv4): /dev/shm is shared by the namespaces of this machine, and a
   host across a network has no way into another's shared memory.
c. The real cell across the two hosts: ``python -m calib_rig.cell`` (simulator on ptys, every node, the
   gateway onto the factory domain) in the cell namespace; the integrator and the hostile sweep in the
   other. The factory gets every read-only topic and the result; the hostile finds the gateway only;
   the run's bag holds the cell's messages only (its replay is the live result, its IMU stream is the
   driver's grid).

Needs root and `ip` (iproute2); without them the test fails saying so, it does not skip.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml
from rclpy.serialization import serialize_message

from calib_rig.bag.reader import BagReader
from calib_rig.cell.outcomes import Outcome
from calib_rig.core.results import read_calibration
from calib_rig.nodes.common import message_class
from calib_rig.process import apply_environment, claim_ros_domain, private_environment
from calib_rig.replay import replay
from calib_rig.topics import (
    CELL_TOPIC_TYPES,
    GATEWAY_TOPICS,
    TOPIC_DIAGNOSTICS,
    TOPIC_IMU,
    TOPIC_IMU_CORRECTED,
    TOPIC_RESULT,
)

REPO = Path(__file__).resolve().parents[2]
SCRIPTS = REPO / 'test' / 'scripts'
PYTHON = sys.executable
NAMESPACE = '/cell'
GATEWAY = [PYTHON, '-m', 'calib_rig.nodes.gateway', '--namespace', NAMESPACE]
SOURCE = [PYTHON, str(SCRIPTS / 'cell_topics_source.py'), NAMESPACE, '50']
LISTENER = [PYTHON, str(SCRIPTS / 'gateway_listener.py'), NAMESPACE]
HOSTILE = [PYTHON, str(SCRIPTS / 'hostile_participant.py')]
FORWARDED = sorted(topic if topic.startswith('/') else f'{NAMESPACE}/{topic}' for topic, _, _ in GATEWAY_TOPICS)
# What else a hostile participant could publish on had it reached the private domain: the watcher counts those too.
WATCHED_EXTRA = ['--extra', '/rosout=rcl_interfaces/msg/Log', '/parameter_events=rcl_interfaces/msg/ParameterEvent']
SHM_ONLY = private_environment('shm')


@pytest.fixture
def factory_domain():
    """A second domain of this test's own: the factory network's."""
    try:
        domain, handle = claim_ros_domain()
    except RuntimeError as exc:
        pytest.fail(str(exc))
    try:
        yield domain
    finally:
        handle.close()


def _env(domain: int, overrides) -> dict[str, str]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1')
    return apply_environment(env, overrides)


def _report(proc, timeout_s: float) -> dict:
    out, err = proc.popen.communicate(timeout=timeout_s)
    assert proc.popen.returncode == 0, f'{proc.name} exited {proc.popen.returncode}: {err.decode()[-3000:]}'
    lines = out.decode().strip().splitlines()
    assert lines, f'{proc.name} printed nothing: {err.decode()[-3000:]}'
    return json.loads(lines[-1])


def _stop_and_report(proc, *, after_s: float = 1.5) -> dict:
    """A listener's report once it is told to stop (SIGINT), ``after_s`` from now: what is in flight lands."""
    time.sleep(after_s)
    proc.popen.send_signal(signal.SIGINT)
    return _report(proc, 30)


def _wait_for_line(path: Path, text: str, proc, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.is_file() and text in path.read_text(errors='replace'):
            return
        if not proc.alive():
            pytest.fail(f'{proc.name} exited ({proc.popen.returncode}): {path.read_text(errors="replace")[-3000:]}')
        time.sleep(0.1)
    pytest.fail(f'{proc.name} did not print {text!r} within {timeout_s} s')


def _assert_gateway_surface(gateway: dict) -> None:
    """What the gateway's node shows on the factory domain: the forwarded publishers and nothing else."""
    assert gateway['services'] == [], gateway      # no parameter services, no type description service
    assert gateway['clients'] == [], gateway
    assert gateway['subscriptions'] == [], gateway  # nothing on the factory domain reaches the cell
    assert gateway['publishers'] == FORWARDED, gateway  # no /rosout, no /parameter_events either


def _assert_heard_every_topic(integrator: dict) -> None:
    missing = [topic for topic in FORWARDED if integrator['source'][topic] < 1]
    assert not missing, (missing, integrator)
    assert integrator['source'][f'{NAMESPACE}/calibration/result'] == 1  # latched, published once before
    # A message rclpy could not turn into Python (seen once under a full CI load, cause not found): counted
    # with its first bytes by the listener; more than a stray one would be a defect of the forwarding.
    heard = sum(sum(integrator[kind].values()) for kind in ('source', 'foreign', 'other'))
    bad = sum(n for n, _ in integrator['undecodable'].values())
    assert bad <= max(1, heard // 1000), integrator['undecodable']


def _assert_nothing_foreign(watcher: dict) -> None:
    """The watcher on the private domain: the source's messages, none of the hostile's, no hostile node."""
    assert all(watcher['source'][topic] > 0 for topic in FORWARDED), watcher
    assert sum(watcher['foreign'].values()) == 0, watcher['foreign']
    assert not [name for name in watcher['nodes'] if 'hostile' in name], watcher['nodes']
    assert {f'{NAMESPACE}/gateway', f'{NAMESPACE}/cell_topics_source'} <= set(watcher['nodes']), watcher['nodes']


def test_gateway_refuses_to_put_the_cell_on_the_factory_domain(ros_domain_id, processes):
    env = _env(ros_domain_id, SHM_ONLY)
    same = processes.start('gateway', GATEWAY + ['--factory-domain', str(ros_domain_id)], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _, err = same.popen.communicate(timeout=30)
    assert same.popen.returncode == 2 and 'domain of its own' in err.decode(), err.decode()
    env.pop('ROS_DOMAIN_ID')
    unset = processes.start('gateway', GATEWAY, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _, err = unset.popen.communicate(timeout=30)
    assert unset.popen.returncode == 2 and 'ROS_DOMAIN_ID' in err.decode(), err.decode()


def test_same_host_every_topic_crosses_one_way_and_the_factory_side_serves_nothing(
        tmp_path, ros_domain_id, factory_domain, processes):
    private, factory = ros_domain_id, factory_domain
    # Shared memory for every process, the gateway's factory side included.
    on_private, on_factory = _env(private, SHM_ONLY), _env(factory, SHM_ONLY)
    source = processes.start('source', SOURCE, env=on_private, log_path=str(tmp_path / 'source.log'))
    gateway = processes.start('gateway', GATEWAY + ['--factory-domain', str(factory), '--factory-transports', 'SHM'],
                              env=on_private,
                              log_path=str(tmp_path / 'gateway.log'))
    watcher = processes.start('watcher', LISTENER + ['60'] + WATCHED_EXTRA, env=on_private,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _wait_for_line(tmp_path / 'source.log', 'ready', source)
    _wait_for_line(tmp_path / 'gateway.log', 'gateway:', gateway)
    integrator = processes.start('integrator', LISTENER + ['60', '--gateway', 'gateway'], env=on_factory,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    hostile = processes.start('hostile', HOSTILE + ['--domains', str(factory), '--duration', '9', '--discover', '3'],
                              env=on_factory, stdout=subprocess.PIPE, stderr=subprocess.PIPE)

    attack = _report(hostile, 30)
    heard = _stop_and_report(integrator)
    seen = _stop_and_report(watcher, after_s=0.0)

    _assert_heard_every_topic(heard)
    _assert_gateway_surface(heard['gateway'])
    # The hostile participant saw the forwarded topics, found no service, and its messages did go out:
    # the integrator got them on the factory domain...
    on_b = attack['found'][str(factory)]
    assert set(FORWARDED) <= set(on_b['topics']) and on_b['services'] == {}, on_b
    assert all(attack['published'].get(str(factory), {}).get(topic, 0) > 0 for topic in FORWARDED), attack
    assert sum(heard['foreign'].values()) > 0, heard['foreign']
    # ...and none on the private one.
    _assert_nothing_foreign(seen)
    assert processes.stop_all(grace_s=5.0)['gateway'] == 0


@dataclass
class Hosts:
    cell: str
    factory: str
    cell_address: str = '198.51.100.1'
    factory_address: str = '198.51.100.2'


def _ip(*args: str) -> None:
    result = subprocess.run(['ip', *args], capture_output=True, text=True)
    if result.returncode != 0:
        pytest.fail(f'ip {" ".join(args)}: {result.stderr.strip()}')


@pytest.fixture
def two_hosts(ros_domain_id):
    """Namespaces "cell" and "factory" (named after this test's domain) joined by a veth pair; deleted after."""
    if shutil.which('ip') is None:
        pytest.fail('`ip` (iproute2) is not installed: this test makes network namespaces with it '
                    '(apt-get install iproute2)')
    if os.geteuid() != 0:
        pytest.fail('making network namespaces needs root')
    hosts = Hosts(cell=f'calib_gw_cell_{ros_domain_id}', factory=f'calib_gw_factory_{ros_domain_id}')
    ends = {hosts.cell: (f'gwc{ros_domain_id}', hosts.cell_address),
            hosts.factory: (f'gwf{ros_domain_id}', hosts.factory_address)}
    try:
        for name in ends:  # left over from a run that was killed
            subprocess.run(['ip', 'netns', 'del', name], capture_output=True)
        for name in ends:
            _ip('netns', 'add', name)
        (cell_end, _), (factory_end, _) = ends.values()
        _ip('link', 'add', cell_end, 'netns', hosts.cell, 'type', 'veth', 'peer', 'name', factory_end,
            'netns', hosts.factory)
        for name, (end, address) in ends.items():
            _ip('-n', name, 'addr', 'add', f'{address}/24', 'dev', end)
            _ip('-n', name, 'link', 'set', 'lo', 'up')
            _ip('-n', name, 'link', 'set', end, 'up')
            _ip('-n', name, 'route', 'add', '224.0.0.0/4', 'dev', end)
        yield hosts
    finally:
        for name in ends:
            subprocess.run(['ip', 'netns', 'del', name], capture_output=True)


def _run_across_hosts(tmp_path, hosts: Hosts, processes, private: int, factory: int, private_transport: str):
    """The cell in one namespace, the integrator and a 16 s hostile sweep of domains 0..101 in the other.

    Returns (hostile report, integrator report, watcher report, the hostile's wall time in s).
    """
    def in_cell(argv):
        return ['ip', 'netns', 'exec', hosts.cell, *argv]

    def in_factory(argv):
        return ['ip', 'netns', 'exec', hosts.factory, *argv]

    on_private = _env(private, private_environment(private_transport))
    factory_host = {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
                    'ROS_STATIC_PEERS': None}
    source = processes.start('source', in_cell(SOURCE), env=on_private, log_path=str(tmp_path / 'source.log'))
    gateway = processes.start('gateway', in_cell(GATEWAY + ['--factory-domain', str(factory),
                                                            '--private-transport', private_transport]),
                              env=on_private, log_path=str(tmp_path / 'gateway.log'))
    watcher = processes.start('watcher', in_cell(LISTENER + ['60'] + WATCHED_EXTRA), env=on_private,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _wait_for_line(tmp_path / 'source.log', 'ready', source)
    _wait_for_line(tmp_path / 'gateway.log', 'gateway:', gateway)
    integrator = processes.start('integrator', in_factory(LISTENER + ['60', '--gateway', 'gateway']),
                                 env=_env(factory, factory_host), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    started = time.monotonic()
    hostile = processes.start('hostile', in_factory(HOSTILE + ['--domains', '0-101', '--peers', hosts.cell_address,
                                                               '--duration', '16', '--discover', '6']),
                              env=_env(0, factory_host), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    attack = _report(hostile, 40)
    wall_s = time.monotonic() - started
    heard = _stop_and_report(integrator)
    seen = _stop_and_report(watcher, after_s=0.0)
    assert processes.stop_all(grace_s=5.0)['gateway'] == 0
    assert attack['domains'] == 102 and attack['elapsed_s'] <= 20.0 and wall_s <= 24.0, (attack['elapsed_s'], wall_s)
    # Whatever else, it published on every name it saw on the factory domain, and that reached the integrator.
    assert all(attack['published'].get(str(factory), {}).get(topic, 0) > 0 for topic in FORWARDED), attack
    assert sum(heard['foreign'].values()) > 0, heard['foreign']
    return attack, heard, seen


def test_across_hosts_the_integrator_hears_everything_and_a_hostile_sweep_finds_only_the_gateway(
        tmp_path, two_hosts, processes, ros_domain_id, factory_domain):
    attack, heard, seen = _run_across_hosts(tmp_path, two_hosts, processes, ros_domain_id, factory_domain, 'shm')
    _assert_heard_every_topic(heard)
    _assert_gateway_surface(heard['gateway'])
    # Of 102 domains, the sweep found something on the factory domain only: the private domain is not
    # visible from another host, not by multicast and not by unicast to the cell host's address.
    assert set(attack['found']) == {str(factory_domain)}, attack['found']
    on_b = attack['found'][str(factory_domain)]
    assert on_b['services'] == {} and attack['calls'] == {}, (on_b, attack['calls'])
    assert f'{NAMESPACE}/gateway' in on_b['nodes'] and set(FORWARDED) <= set(on_b['topics']), on_b
    # What it published reached the integrator (above), and nothing of it reached the private domain.
    _assert_nothing_foreign(seen)


def test_across_hosts_localhost_discovery_alone_lets_a_static_peer_into_the_private_domain(
        tmp_path, two_hosts, processes, ros_domain_id, factory_domain):
    """Why the gateway's private side is shared memory only: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST is not a wall.

    rmw_fastrtps's LOCALHOST stops multicast and announces to 127.0.0.1 only, but keeps its sockets on
    every interface: a participant given the host's address (ROS_STATIC_PEERS) and sweeping domain ids
    finds the cell, calls its services and publishes into it, and the gateway then forwards the forgeries.
    Should this test start failing, a newer rmw closes that hole; the gateway's docstring says otherwise.
    """
    attack, heard, seen = _run_across_hosts(tmp_path, two_hosts, processes, ros_domain_id, factory_domain,
                                            'localhost')
    assert str(ros_domain_id) in attack['found'], attack['found']
    assert f'{NAMESPACE}/cell_topics_source' in attack['found'][str(ros_domain_id)]['nodes'], attack['found']
    assert sum(seen['foreign'].values()) > 0 and '/hostile' in seen['nodes'], seen


# c. The real cell. The fixture plan: two legs of 22.5 s and a 2 s remount, 47 s of plan at 50 Hz.
CELL_NET = '/cell_net'
CELL_PLAN = REPO / 'test' / 'data' / 'plans' / 'fixture_two_legs.yaml'
CELL_IMU_RATE_HZ = 50.0
CELL_INTEGRATOR = [PYTHON, str(SCRIPTS / 'cell_integrator_listener.py'), CELL_NET]
HOSTILE_SWEEP_S = 25.0
# The run took 78-83 s here with a CI run alongside (47 s of plan, the start, the estimator's report
# before it publishes the result); the bound is for a machine far more loaded.
CELL_TIMEOUT_S = 240.0


def _in(namespace: str, argv: list[str]) -> list[str]:
    return ['ip', 'netns', 'exec', namespace, *argv]


def _cell_name(topic: str) -> str:
    return topic if topic.startswith('/') else f'{CELL_NET}/{topic}'


# What the gateway's factory node publishes, and what the cell really sends of it: imu/data is the
# correction node's, which a cell run does not start.
CELL_FORWARDED = sorted(_cell_name(topic) for topic, _, _ in GATEWAY_TOPICS)
CELL_READ_ONLY = sorted(_cell_name(topic) for topic, _, _ in GATEWAY_TOPICS if topic != TOPIC_IMU_CORRECTED)


def _end_the_cell(cell, run_dir: Path) -> None:
    """The runner asked to stop (it stops its nodes, table first); then whatever of its run is left, by pid.

    Its nodes are sessions of their own (calib_rig.process), so a runner ended hard leaves them running:
    each pid of its pids.yaml still alive and still this run's process (its command line names the run
    folder or this cell's namespace) is ended too.
    """
    if cell.alive():
        cell.popen.send_signal(signal.SIGINT)
        try:
            cell.popen.wait(timeout=60)
        except subprocess.TimeoutExpired:
            pass
    pids_file = run_dir / 'pids.yaml'
    pids = yaml.safe_load(pids_file.read_text()) if pids_file.is_file() else {}
    ports_file = run_dir / 'sim_ports.yaml'
    if ports_file.is_file():   # the simulator is in pids.yaml only once every node was started
        pids.setdefault('simulator', yaml.safe_load(ports_file.read_text()).get('pid'))
    for pid in pids.values():
        try:
            cmdline = Path(f'/proc/{pid}/cmdline').read_bytes().replace(b'\0', b' ').decode(errors='replace')
        except (OSError, TypeError):
            continue
        if str(run_dir) not in cmdline and f'--namespace {CELL_NET}' not in cmdline:
            continue   # gone, and the pid is someone else's now
        for sig in (signal.SIGINT, signal.SIGKILL):
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                break
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline and Path(f'/proc/{pid}').exists() and not _zombie(pid):
                time.sleep(0.1)
            if not Path(f'/proc/{pid}').exists() or _zombie(pid):
                break


def _zombie(pid: int) -> bool:
    try:
        return Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0] == 'Z'
    except (OSError, IndexError):
        return True


def _last_status(bag: BagReader, name: str) -> dict[str, str]:
    """The key values of the last /diagnostics status called ``name`` in the bag."""
    values: dict[str, str] = {}
    for message in bag.messages([TOPIC_DIAGNOSTICS]):
        for status in message.msg.status:
            if status.name == name:
                values = {kv.key: kv.value for kv in status.values}
    return values


def _lost_pairs_live(comparison, estimator_status: dict[str, str]) -> bool:
    """Whether the live estimator only MISSED pairs of the bag (fewer, never more at any ErrorState), as its
    diagnostics report (samples best-effort delivery dropped, or given up by its memory bound)."""
    if comparison is None or comparison.live_samples_used >= comparison.replay_samples_used:
        return False
    if any('beyond the bag' in line or 'more than the bag holds' in line for line in comparison.explanation):
        return False
    lost = ('imu_samples_lost_in_legs', 'unpaired_reference', 'evicted')
    return sum(int(estimator_status.get(key, 0)) for key in lost) > 0


def _floats(values) -> list[float | None]:
    return [None if math.isnan(float(v)) else float(v) for v in values]


def _close(a: float | None, b: float | None, rtol: float = 1e-9) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return abs(a - b) <= rtol * abs(b)


def _assert_bag_is_the_cells_alone(bag: BagReader, imu_rate_hz: float) -> int:
    """One writer per stream, no forgery anywhere, and the IMU stream on the driver's grid; returns its gaps.

    The driver stamps sample k at offset + k/f (devices.framing.SampleClock): consecutive stamps are a
    period apart to within the offset's slew, which may pull a stamp in by at most MAX_SLEW (a quarter) of
    a period per frame while the clock acquires and moves it by 200 ppm after; a frame never sent (lost)
    is a whole number of periods. A duplicate, a stamp out of order or one off that grid (a default
    message has stamp 0) is not the driver's.
    """
    for relative in CELL_TOPIC_TYPES:
        info = bag.topics[bag.resolve(relative)]
        assert len(info.offered_qos) == 1, (relative, info.offered_qos)   # one publisher's worth
    forgeries = {}
    for name, info in bag.topics.items():
        forgery = serialize_message(message_class(info.msgtype)())   # what the hostile publishes
        forgeries[name] = sum(1 for _, _, data in bag.records([name]) if data == forgery)
    assert sum(forgeries.values()) == 0, forgeries
    period = 1.0 / imu_rate_hz
    stamps_ns = [m.msg.header.stamp.sec * 10**9 + m.msg.header.stamp.nanosec
                 for m in bag.messages([bag.resolve(TOPIC_IMU)])]
    assert len(stamps_ns) == bag.topics[bag.resolve(TOPIC_IMU)].count and len(stamps_ns) > 1000
    assert len(set(stamps_ns)) == len(stamps_ns), 'duplicate imu/data_raw stamps'
    gaps, off_grid = 0, []
    for k, (a, b) in enumerate(zip(stamps_ns, stamps_ns[1:])):
        step_s = (b - a) * 1e-9
        periods = round(step_s / period)
        if periods < 1 or not (0.75 * periods * period - 1e-6 <= step_s <= 1.0002 * periods * period + 1e-6):
            off_grid.append((k, a, b))
        gaps += max(periods - 1, 0)
    assert not off_grid, off_grid[:10]
    return gaps


def test_across_hosts_the_real_cell_serves_the_factory_and_a_hostile_sweep_gets_nothing_into_its_bag(
        tmp_path, two_hosts, processes, ros_domain_id):
    """The operator's runner in the cell namespace, its gateway onto this test's domain F; the factory's side.

    For the first HOSTILE_SWEEP_S of the run the hostile participant sweeps domains 0..101 from the
    factory host (multicast and unicast to the cell host), publishes on every name it sees and calls
    every service it finds. The cell (on a private domain of the runner's own claim, shared memory
    only) must not notice: the run ends with its verdict, its monitor saw no foreign writer (else it
    aborts, 20), and the bag, replayed offline, gives the live result to 1e-9 from the cell's own samples.
    Only when the live estimator itself lost pairs (a machine too loaded: its diagnostics count lost
    samples, the replay's comparison shows fewer, never more, pairs than the bag's) is that last equality
    not checked, with a warning.
    """
    hosts, factory = two_hosts, ros_domain_id
    run_dir = tmp_path / 'run'
    factory_host = {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
                    'ROS_STATIC_PEERS': None}
    integrator = processes.start('integrator', _in(hosts.factory, CELL_INTEGRATOR + ['300']),
                                 env=_env(factory, factory_host), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    started = time.monotonic()
    cell = processes.start('cell', _in(hosts.cell, [
        PYTHON, '-m', 'calib_rig.cell', '--plan', str(CELL_PLAN), '--imu-rate-hz', f'{CELL_IMU_RATE_HZ:g}',
        '--seed', '21', '--namespace', CELL_NET, '--factory-domain', str(factory), '--out', str(run_dir),
        '--quiet']), env=_env(factory, {}), log_path=str(tmp_path / 'cell.log'))
    try:
        # The sweep starts once the gateway's factory side exists (the cell's first seconds), so the
        # hostile's 102 participants are not all made while the cell's first nodes start on the same cores.
        _wait_for_line(run_dir / 'logs' / 'gateway.log', 'gateway:', cell, timeout_s=60.0)
        hostile_from_s = time.monotonic() - started
        # At a lower priority: on a real factory floor it has a CPU of its own, not the cell's.
        hostile = processes.start('hostile', _in(hosts.factory, ['nice', '-n', '10', *HOSTILE,
            '--domains', '0-101', '--peers', hosts.cell_address, '--duration', f'{HOSTILE_SWEEP_S:g}',
            '--discover', '6']), env=_env(0, factory_host), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        attack = _report(hostile, HOSTILE_SWEEP_S + 20)
        hostile_s = time.monotonic() - started
        try:
            cell.popen.wait(timeout=CELL_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f'the cell did not end within {CELL_TIMEOUT_S:g} s: '
                        f'{(tmp_path / "cell.log").read_text(errors="replace")[-3000:]}')
        cell_s = time.monotonic() - started
    finally:
        _end_the_cell(cell, run_dir)
    heard = _stop_and_report(integrator)
    log = (tmp_path / 'cell.log').read_text(errors='replace')

    # The run: a verdict, its calibration.yaml, the domains it used.
    calibration_file = run_dir / 'calibration.yaml'
    verdict = read_calibration(calibration_file).verdict if calibration_file.is_file() else ''
    assert (cell.popen.returncode, verdict) in ((Outcome.PASS, 'pass'), (Outcome.INCONCLUSIVE, 'inconclusive')), \
        (cell.popen.returncode, log[-3000:])
    domains = yaml.safe_load((run_dir / 'domains.yaml').read_text())
    assert domains['factory'] == factory and domains['private'] != factory, domains
    print(f'cell {cell_s:.1f} s ({cell.popen.returncode}), hostile {hostile_from_s:.1f}..{hostile_s:.1f} s; '
          f'domains {domains}; '
          f'hostile found {json.dumps(attack["found"])}, calls {attack["calls"]}; integrator foreign '
          f'{sum(heard["foreign"].values())}')

    # The hostile: 102 domains within its time; something on F only, and there the gateway, no service.
    assert attack['domains'] == 102 and attack['elapsed_s'] <= HOSTILE_SWEEP_S + 4, attack['elapsed_s']
    assert set(attack['found']) == {str(factory)}, attack['found']   # the private domain not among them
    on_f = attack['found'][str(factory)]
    assert on_f['services'] == {} and attack['calls'] == {}, (on_f['services'], attack['calls'])
    assert [node for node in on_f['nodes'] if node.startswith(CELL_NET)] == [f'{CELL_NET}/gateway'], on_f['nodes']
    assert set(CELL_FORWARDED) <= set(on_f['topics']), on_f['topics']
    assert set(attack['published']) == {str(factory)}, attack['published']
    assert all(attack['published'][str(factory)].get(topic, 0) > 0 for topic in CELL_FORWARDED), attack['published']
    assert sum(heard['foreign'].values()) > 0, heard['foreign']    # its forgeries went out on F

    # The integrator: every read-only topic of the cell, the result once, and it is the run's.
    missing = [topic for topic in CELL_READ_ONLY if heard['cell'][topic] < 1]
    assert not missing, (missing, heard['cell'])
    assert heard['cell'][_cell_name(TOPIC_RESULT)] == 1, heard['cell']
    ns = CELL_NET.strip('/')
    for node in ('imu_driver', 'encoder', 'reference_model', 'motor_command', 'estimator'):
        assert f'{ns}/{node}' in heard['statuses'], heard['statuses']

    with BagReader(run_dir / 'bag') as bag:
        (recorded,) = [m.msg for m in bag.messages([bag.resolve(TOPIC_RESULT)])]
        imu_count = bag.topics[bag.resolve(TOPIC_IMU)].count
        gaps = _assert_bag_is_the_cells_alone(bag, CELL_IMU_RATE_HZ)
        estimator_status = _last_status(bag, f'{ns}/estimator')
    got = heard['result']
    assert got['run_id'] == run_dir.name and got['samples_used'] == int(recorded.samples_used), got
    assert (got['value'], got['sigma']) == (_floats(recorded.value), _floats(recorded.sigma))  # the bytes, unchanged
    assert heard['cell'][_cell_name(TOPIC_IMU)] >= 0.9 * imu_count, (heard['cell'], imu_count)
    assert gaps <= 0.01 * imu_count, gaps   # lost, not foreign; but the cell on one host loses (next to) none

    # The bag replayed offline: the run's result, pair for pair (nothing in the pairs that is not the bag's).
    offline = replay(run_dir / 'bag', out_dir=tmp_path / 'replay', report=False)
    live = read_calibration(calibration_file)
    mine = offline.outcome.calibration
    comparison = getattr(offline, 'live', None)
    if live.estimator['n_pairs'] != mine.estimator['n_pairs'] and _lost_pairs_live(comparison, estimator_status):
        # A machine too loaded for the live estimator: it missed pairs the recorder kept (its own diagnostics
        # say so), so the replay cannot equal it. Still none beyond the bag's at any of its ErrorStates.
        warnings.warn(f'the live estimator missed pairs under load, the replay cannot equal it: '
                      f'{comparison.line()}; {comparison.explanation}; estimator: {estimator_status}', stacklevel=1)
        return
    assert live.estimator['n_pairs'] == mine.estimator['n_pairs'] and live.verdict == mine.verdict, \
        (comparison.line() if comparison else None, comparison.explanation if comparison else None)
    by_name = mine.by_name()
    for p in live.parameters:
        assert p.observable == by_name[p.name].observable, p.name
        assert _close(p.value, by_name[p.name].value) and _close(p.sigma, by_name[p.name].sigma), p.name
    if comparison is not None:
        assert comparison.agrees, (comparison.line(), comparison.explanation)


def test_streams_are_read_on_the_private_side_only_while_a_factory_subscriber_wants_them(
        tmp_path, ros_domain_id, factory_domain, processes):
    """The gateway in this process, the stand-in cell in another: with nobody on the factory domain the
    streams have no private reader (each costs Fast DDS's delivery on both ends) and the states are read
    every 50 ms; a factory subscriber makes the gateway read its stream within a demand check and hear it,
    and once it leaves, the private reader goes again. The states and the latched topics are read throughout."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from calib_rig.nodes.gateway import (
        DEMAND_CHECK_PERIOD_S,
        POLL_PERIOD_S,
        STATES_POLL_PERIOD_S,
        Gateway,
        _environment,
    )
    from calib_rig.topics import IMU_TYPE, MOTOR_TYPE, TOPIC_MOTOR, TOPIC_TABLE

    source = processes.start('source', SOURCE, env=_env(ros_domain_id, SHM_ONLY), log_path=str(tmp_path / 'source.log'))
    _wait_for_line(tmp_path / 'source.log', 'ready', source)
    streams = {(topic, kind) for topic, _, kind in GATEWAY_TOPICS if kind == 'sensor'}
    assert {TOPIC_IMU, TOPIC_TABLE} <= {topic for topic, _ in streams}
    gateway = Gateway(namespace=NAMESPACE, private_domain=ros_domain_id, factory_domain=factory_domain,
                      factory_transports='SHM', topics=[(TOPIC_IMU, IMU_TYPE, 'sensor'),
                                                        (TOPIC_MOTOR, MOTOR_TYPE, 'reliable')])
    context = Context()
    try:
        def private_readers() -> set[str]:
            names = gateway.private_node.get_subscriber_names_and_types_by_node('gateway', NAMESPACE)
            return {name for name, _ in names}

        def spin_until(condition, timeout_s: float) -> bool:
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                gateway.executor.spin_once(timeout_sec=0.01)
                if condition():
                    return True
            return False

        imu, motor = f'{NAMESPACE}/{TOPIC_IMU}', f'{NAMESPACE}/{TOPIC_MOTOR}'
        # Nobody wants the stream: no private reader of it, the states read at the slow period.
        assert spin_until(lambda: gateway.forwarded[TOPIC_MOTOR] > 0, 10.0), gateway.forwarded
        spin_until(lambda: False, 3 * DEMAND_CHECK_PERIOD_S)
        assert gateway.on_demand_topics() == {TOPIC_IMU: False}
        assert private_readers() == {motor} and gateway.forwarded[TOPIC_IMU] == 0
        assert gateway.poll_period_s == pytest.approx(STATES_POLL_PERIOD_S)
        _, _, values = gateway._status()
        status = {kv.key: kv.value for kv in values}
        assert status[f'on demand {TOPIC_IMU}'] == 'not read: no factory subscriber', status

        # An integrator subscribes on the factory domain: the stream is read and reaches it.
        with _environment({'FASTDDS_BUILTIN_TRANSPORTS': 'SHM'}):
            rclpy.init(args=[], context=context, domain_id=factory_domain)
            integrator = Node('integrator', context=context, start_parameter_services=False)
        integrator_executor = SingleThreadedExecutor(context=context)
        integrator_executor.add_node(integrator)
        heard: list[bytes] = []
        best_effort = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
        subscription = integrator.create_subscription(message_class(IMU_TYPE), imu, heard.append, best_effort, raw=True)

        def integrator_heard() -> bool:
            integrator_executor.spin_once(timeout_sec=0.0)
            return len(heard) >= 10
        assert spin_until(integrator_heard, 10.0), (gateway.on_demand_topics(), gateway.forwarded)
        assert gateway.on_demand_topics() == {TOPIC_IMU: True} and private_readers() == {imu, motor}
        assert gateway.poll_period_s == pytest.approx(POLL_PERIOD_S)

        # It leaves: the private reader goes with it, the states go on.
        integrator.destroy_subscription(subscription)
        assert spin_until(lambda: not gateway.on_demand_topics()[TOPIC_IMU], 10.0)
        assert spin_until(lambda: private_readers() == {motor}, 5.0), private_readers()
        forwarded_motor = gateway.forwarded[TOPIC_MOTOR]
        assert spin_until(lambda: gateway.forwarded[TOPIC_MOTOR] > forwarded_motor, 5.0)
        assert gateway.poll_period_s == pytest.approx(STATES_POLL_PERIOD_S)
    finally:
        gateway.close()
        context.try_shutdown()
