"""The ground everything stands on: custom messages over real DDS, one definition source, a pure core."""

from __future__ import annotations

import ast
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPTS = REPO / 'test' / 'scripts'
PURE_PACKAGES = ('core', 'devices', 'sim', 'bag', 'replay')


def test_custom_messages_cross_two_processes(ros_env, processes):
    publisher = processes.start('publisher', [sys.executable, str(SCRIPTS / 'publish_custom_messages.py')],
                                env=ros_env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    receiver = processes.start('receiver', [sys.executable, str(SCRIPTS / 'receive_custom_messages.py')],
                               env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        out, err = receiver.popen.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        pytest.fail('the receiver heard nothing from the publisher process within 30 s')
    assert receiver.popen.returncode == 0, err.decode()
    assert publisher.alive()
    received = json.loads(out.decode().strip().splitlines()[-1])
    error_state = received['error_state']
    assert error_state['state'] == pytest.approx([0.001 * i for i in range(12)])
    assert error_state['covariance_sum'] == sum(range(144))
    assert error_state['innovation'] == pytest.approx([0.1, -0.2, 0.3])
    assert error_state['samples_used'] == 4321
    assert error_state['leg_name'] == 'inverted'
    assert error_state['stamp'] == [1234, 5678]
    result = received['result']
    assert result['run_id'] == 'run-42'
    assert result['names'][0] == 'misalign_xy' and result['names'][-1] == 'bias_z'
    assert result['value'][:6] == [None] * 6  # NaN survives the wire: unobservable is never a number
    assert result['value'][6:] == pytest.approx([1.001, 0.999, 1.0, 0.1, -0.2, 0.3])
    assert result['observable'] == [False] * 6 + [True] * 6
    assert result['summary'] == 'hello from another process'


def test_rclpy_bytes_deserialize_with_the_rosbags_typestore_from_msg_defs():
    from rclpy.serialization import serialize_message

    from calib_rig.bag.typestore import cell_message_definitions, cell_typestore

    sys.path.insert(0, str(SCRIPTS))
    try:
        from publish_custom_messages import build_messages
    finally:
        sys.path.remove(str(SCRIPTS))
    error_state, result = build_messages()
    typestore = cell_typestore()
    assert set(cell_message_definitions()) >= {'calib_rig_msgs/msg/ErrorState',
                                               'calib_rig_msgs/msg/CalibrationResult'}

    decoded = typestore.deserialize_cdr(serialize_message(error_state), 'calib_rig_msgs/msg/ErrorState')
    assert np.allclose(decoded.state, error_state.state)
    assert np.allclose(decoded.covariance, error_state.covariance)
    assert decoded.leg_name == 'inverted' and decoded.samples_used == 4321
    assert decoded.header.stamp.sec == 1234 and decoded.header.frame_id == 'imu_link'

    decoded = typestore.deserialize_cdr(serialize_message(result), 'calib_rig_msgs/msg/CalibrationResult')
    assert list(decoded.parameter_names) == list(result.parameter_names)
    assert all(math.isnan(v) for v in decoded.value[:6])
    assert list(decoded.observable) == list(result.observable)
    assert decoded.summary == result.summary
    # and back: rosbags' bytes are what rclpy reads
    from rclpy.serialization import deserialize_message

    from calib_rig_msgs.msg import ErrorState
    again = deserialize_message(bytes(typestore.serialize_cdr(
        typestore.deserialize_cdr(serialize_message(error_state), 'calib_rig_msgs/msg/ErrorState'),
        'calib_rig_msgs/msg/ErrorState')), ErrorState)
    assert list(again.state) == list(error_state.state)


def test_msg_definitions_installed_match_the_source():
    """The generated package was built from exactly the .msg files in msg_defs/ (one source of truth)."""
    import os
    for prefix in os.environ['AMENT_PREFIX_PATH'].split(os.pathsep):
        installed = Path(prefix) / 'share' / 'calib_rig_msgs' / 'msg'
        if installed.is_dir():
            break
    else:
        pytest.fail('calib_rig_msgs is not installed under AMENT_PREFIX_PATH: run scripts/setup.sh')
    for source in sorted((REPO / 'msg_defs' / 'msg').glob('*.msg')):
        assert (installed / source.name).read_text() == source.read_text(), source.name


def _pure_modules():
    for package in PURE_PACKAGES:
        yield from sorted((REPO / 'calib_rig' / package).rglob('*.py'))


def test_pure_core_has_no_rclpy_import_statement():
    offenders = []
    for path in _pure_modules():
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            offenders += [f'{path.relative_to(REPO)}:{node.lineno} imports {n}' for n in names
                          if n.split('.')[0] == 'rclpy' or n.startswith('calib_rig.nodes')]
    assert not offenders, '\n'.join(offenders)


def test_pure_core_imports_without_rclpy_even_transitively():
    """Import every pure module in a fresh interpreter where importing rclpy raises."""
    modules = ['.'.join(p.relative_to(REPO).with_suffix('').parts).removesuffix('.__init__')
               for p in _pure_modules()]
    probe = (
        'import sys, importlib.abc\n'
        'class Block(importlib.abc.MetaPathFinder):\n'
        '    def find_spec(self, name, path, target=None):\n'
        '        if name == "rclpy" or name.startswith("rclpy."):\n'
        '            raise ImportError("rclpy imported by the pure core")\n'
        'sys.meta_path.insert(0, Block())\n'
        f'for m in {modules!r}:\n'
        '    __import__(m)\n'
        'print(len(sys.modules))\n')
    done = subprocess.run([sys.executable, '-c', probe], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
