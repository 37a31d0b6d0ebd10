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

Needs root and `ip` (iproute2); without them the test fails saying so, it does not skip.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from calib_rig.nodes.gateway import apply_environment, private_environment
from calib_rig.process import claim_ros_domain
from calib_rig.topics import GATEWAY_TOPICS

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
