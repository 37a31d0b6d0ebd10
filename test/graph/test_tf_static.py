"""/tf_static as an integrator on the factory domain gets it: table -> imu_link per leg, latched, through the gateway.

The reference model publishes the mounted leg's nominal pose (core.frames) on /tf_static on the cell's
private domain; the gateway republishes it, read-only, onto the factory domain with tf2's static QoS. A tf2
static listener there that starts after the first leg began still gets leg 0's transform (transient local
across the gateway), then leg 1's when it runs; the one publisher it sees is the gateway, announcing ROS 2
Jazzy's TFMessage type and type hash. Where tf2_msgs is not importable the gateway leaves /tf_static out
and says so; any other missing type stays a startup error.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from calib_rig.bag.reader import BagReader
from calib_rig.core.frames import sensor_pose_in_table
from calib_rig.core.plan import load_plan
from calib_rig.nodes.common import LATCHED_QOS
from calib_rig.process import claim_ros_domain
from calib_rig.topics import GATEWAY_OPTIONAL_TOPICS, GATEWAY_TOPICS, IMU_TYPE, TF_TYPE, TOPIC_IMU, TOPIC_TF_STATIC

REPO = Path(__file__).resolve().parents[2]
SHORT_PLAN = REPO / 'config' / 'plans' / 'short.yaml'
LISTENER = [sys.executable, str(REPO / 'test' / 'scripts' / 'tf_static_listener.py')]
# ROS 2 Jazzy's RIHS01 of tf2_msgs/msg/TFMessage (its sources: test/test_tf2_msgs.py).
JAZZY_TYPE_HASH = 'RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087'


def _wait_for_log(path: Path, text: str, proc, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not (path.is_file() and text in path.read_text(errors='replace')):
        if not proc.alive():
            pytest.fail(f'the cell runner exited ({proc.popen.returncode}) before {path.name} said {text!r}')
        if time.monotonic() > deadline:
            pytest.fail(f'{path.name} did not say {text!r} within {timeout_s} s')
        time.sleep(0.2)


def _last_status(bag: BagReader, name: str) -> dict[str, str]:
    values: dict[str, str] = {}
    for message in bag.messages(['/diagnostics']):
        for status in message.msg.status:
            if status.name == name:
                values = {kv.key: kv.value for kv in status.values}
    return values


def test_the_gateway_forwards_tf_static_with_tf2s_static_qos():
    assert (TOPIC_TF_STATIC, TF_TYPE, 'latched') in GATEWAY_TOPICS and TOPIC_TF_STATIC in GATEWAY_OPTIONAL_TOPICS
    # tf2_ros's StaticBroadcasterQoS: keep last 1, reliable, transient local.
    assert (LATCHED_QOS.depth, LATCHED_QOS.reliability.name, LATCHED_QOS.durability.name) == \
        (1, 'RELIABLE', 'TRANSIENT_LOCAL')


def test_a_late_tf2_listener_on_the_factory_domain_gets_each_legs_table_to_imu_link(
        tmp_path, ros_env, ros_domain_id, processes):
    namespace = f'/tf_static_{ros_domain_id}'
    run_dir = tmp_path / 'run'
    # The factory domain is the test's own (ROS_DOMAIN_ID of ros_env); the cell claims a private one.
    cell = processes.start('cell', [sys.executable, '-m', 'calib_rig.cell', '--plan', str(SHORT_PLAN), '--seed', '5',
                                    '--namespace', namespace, '--out', str(run_dir), '--quiet'],
                           env=ros_env, log_path=str(tmp_path / 'cell.log'))
    _wait_for_log(run_dir / 'logs' / 'motor_command.log', 'leg 0 (upright) running', cell, timeout_s=90)
    # Leg 0's transform went out at the reference model's start, before this listener exists.
    listener = processes.start('tf_static_listener', LISTENER + ['300'], env=ros_env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    first = listener.popen.stdout.readline().decode()
    assert first.startswith('listening'), (first, listener.popen.stderr.read().decode()[-3000:]
                                           if not listener.alive() else '')
    try:
        cell.popen.wait(timeout=240)
    except subprocess.TimeoutExpired:
        pytest.fail(f'the cell did not end within 240 s: {(tmp_path / "cell.log").read_text(errors="replace")[-3000:]}')
    listener.popen.send_signal(signal.SIGINT)
    out, err = listener.popen.communicate(timeout=30)
    assert listener.popen.returncode == 0, err.decode()[-3000:]
    heard = json.loads(out.decode().strip().splitlines()[-1])
    log = (tmp_path / 'cell.log').read_text(errors='replace')
    assert cell.popen.returncode in (0, 11), log[-3000:]   # PASS, or INCONCLUSIVE as the default truth allows

    plan = load_plan(SHORT_PLAN)
    expected = [sensor_pose_in_table(leg.transform(), radius_m=plan.radius_m) for leg in plan.legs]
    assert len(expected) == 2
    # One message per leg, each the one transform table -> imu_link of that leg's nominal pose.
    assert [[(t['parent'], t['child']) for t in m['transforms']] for m in heard['messages']] == \
        [[('table', 'imu_link')]] * 2, heard['messages']
    for message, pose in zip(heard['messages'], expected):
        (transform,) = message['transforms']
        assert transform['translation'] == pytest.approx(list(pose.translation_m), abs=1e-12)
        assert transform['translation'] == pytest.approx([0.0, -0.45, 0.0], abs=1e-12)
        assert transform['rotation_xyzw'] == pytest.approx(list(pose.rotation_xyzw), abs=1e-12)
    # Leg 0's was published before the listener started (latched across the gateway); leg 1's after.
    leg0, leg1 = (m['transforms'][0]['stamp_s'] for m in heard['messages'])
    assert leg0 < heard['started_s'] < leg1, (leg0, heard['started_s'], leg1)
    # The one publisher on the factory domain is the gateway, read-only, with Jazzy's type and hash.
    assert heard['publishers'] == [{'node': f'{namespace}/gateway', 'type': TF_TYPE, 'type_hash': JAZZY_TYPE_HASH,
                                    'reliability': 'RELIABLE', 'durability': 'TRANSIENT_LOCAL'}], heard['publishers']

    # On the private side, as the run's bag holds the diagnostics: the model published leg 1's last, the
    # gateway forwarded two messages.
    ns = namespace.strip('/')
    with BagReader(run_dir / 'bag') as bag:
        model = _last_status(bag, f'{ns}/reference_model')
        gateway = _last_status(bag, f'{ns}/gateway')
    assert model.get('tf_static') == 'table -> imu_link, leg 1', model
    assert gateway.get(f'forwarded {TOPIC_TF_STATIC}') == '2', gateway


def test_without_tf2_msgs_the_gateway_leaves_tf_static_out_and_says_so(ros_domain_id):
    """An optional topic whose type is not importable is left out; any other missing type refuses the start."""
    from calib_rig.nodes.common import StartupError
    from calib_rig.nodes.gateway import Gateway

    missing_tf = (TOPIC_TF_STATIC, 'no_such_tf2_msgs/msg/TFMessage', 'latched')
    with pytest.raises(StartupError, match='imu/data_raw: message type no_such_msgs/msg/Imu is not importable'):
        Gateway(private_domain=ros_domain_id, factory_domain=ros_domain_id + 1,
                topics=[(TOPIC_IMU, 'no_such_msgs/msg/Imu', 'sensor'), missing_tf])
    factory, handle = claim_ros_domain()
    namespace = f'/tf_missing_{ros_domain_id}'
    try:
        gateway = Gateway(namespace=namespace, private_domain=ros_domain_id, factory_domain=factory,
                          factory_transports='SHM', topics=[(TOPIC_IMU, IMU_TYPE, 'sensor'), missing_tf])
        try:
            assert gateway.forwarded == {TOPIC_IMU: 0}
            assert list(gateway.not_forwarded) == [TOPIC_TF_STATIC]
            assert 'no_such_tf2_msgs' in gateway.not_forwarded[TOPIC_TF_STATIC]
            published = gateway.factory_node.get_publisher_names_and_types_by_node('gateway', namespace)
            assert [name for name, _ in published] == [f'{namespace}/{TOPIC_IMU}']
            _level, _message, values = gateway._status()
            keys = {kv.key: kv.value for kv in values}
            assert 'no_such_tf2_msgs' in keys[f'not forwarded {TOPIC_TF_STATIC}'], keys
        finally:
            gateway.close()
    finally:
        handle.close()
