"""Bad input: one line naming the file and the problem, a non-zero exit, and the input untouched."""

from __future__ import annotations

import shutil
import subprocess
import sys

import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from bag_helpers import IMU, T0_NS, copy_prefix, make_imu, tree_hash
from calib_rig.bag.qos import SENSOR_DATA
from calib_rig.bag.typestore import cell_typestore
from calib_rig.bag.writer import BagWriter
from calib_rig.replay import main
from conftest import fixture_bag

SEED = 606


def _bag_of(path, topics: dict[str, str], *, typestore=None, count: int = 5):
    """A bag with these topics (name → type) and a few seeded messages on each."""
    ts = typestore or cell_typestore()
    rng = np.random.default_rng(SEED)
    with BagWriter(path, typestore=ts) as writer:
        for topic, msgtype in topics.items():
            writer.add_topic(topic, msgtype, offered_qos=[SENSOR_DATA])
        for i in range(count):
            for topic, msgtype in topics.items():
                imu = make_imu(ts, T0_NS + i * 5_000_000, rng)
                if msgtype == IMU:
                    msg = imu
                elif msgtype == 'std_msgs/msg/String':
                    msg = ts.types[msgtype](data='not a motor state')
                else:   # acme_msgs/msg/Accel
                    msg = ts.types[msgtype](header=imu.header, linear_acceleration=imu.linear_acceleration)
                writer.write(topic, T0_NS + i * 5_000_000, bytes(ts.serialize_cdr(msg, msgtype)))
    return path


@pytest.fixture(scope='module')
def bad(tmp_path_factory):
    root = tmp_path_factory.mktemp('bad')
    (root / 'notes.txt').write_text('a calibration report, not a bag\n')
    (root / 'empty_dir').mkdir()
    src = fixture_bag('out_of_spec_fail')
    mcap = src / 'bag.mcap'
    shutil.copytree(src, root / 'truncated')
    copy_prefix(mcap, root / 'truncated' / 'bag.mcap', mcap.stat().st_size // 2)
    copy_prefix(mcap, root / 'truncated_file.mcap', mcap.stat().st_size // 3)
    _bag_of(root / 'no_cell_topics', {'/cell/imu/data_raw': IMU})
    # imu/reference of a type this code base has never heard of (its definition is in the bag only).
    store = get_typestore(Stores.ROS2_JAZZY)
    text = 'std_msgs/Header header\ngeometry_msgs/Vector3 linear_acceleration\n'
    store.register(get_types_from_msg(text, 'acme_msgs/msg/Accel'))
    _bag_of(root / 'unknown_type', {'/cell/imu/data_raw': IMU, '/cell/imu/reference': 'acme_msgs/msg/Accel',
                                    '/cell/motor/state': IMU},
            typestore=store)
    _bag_of(root / 'wrong_type', {'/cell/imu/data_raw': IMU, '/cell/imu/reference': IMU,
                                  '/cell/motor/state': 'std_msgs/msg/String'})
    return root


CASES = {  # input → (file the line must name, problem text)
    'notes.txt': ('notes.txt', 'not a bag'),
    'empty_dir': ('empty_dir', 'empty folder'),
    'missing': ('missing', 'no such file or folder'),
    'truncated': ('truncated/bag.mcap', 'truncated MCAP'),
    'truncated_file.mcap': ('truncated_file.mcap', 'truncated MCAP'),
    'no_cell_topics': ('no_cell_topics', 'lacks imu/reference, motor/state'),
    'unknown_type': ('unknown_type/unknown_type.mcap', 'acme_msgs/msg/Accel, unknown to the typestore'),
    'wrong_type': ('wrong_type/wrong_type.mcap', "std_msgs/msg/String, not the cell's calib_rig_msgs/msg/MotorState"),
}


@pytest.mark.parametrize('name', sorted(CASES))
def test_bad_input_is_one_line_naming_the_file_and_the_problem(bad, tmp_path, capsys, name):
    path = bad / name
    before = tree_hash(path) if path.exists() else None
    assert main([str(path), '--out', str(tmp_path / 'out')]) == 1
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and not captured.out, captured
    where, problem = CASES[name]
    assert lines[0].startswith('replay: ') and str(bad / where) in lines[0] and problem in lines[0], lines[0]
    assert (tree_hash(path) if path.exists() else None) == before   # nothing in the input is ever modified
    assert not (tmp_path / 'out' / 'calibration.yaml').exists()


def test_the_cli_exits_non_zero_with_one_line_and_points_a_truncated_bag_at_recovery(bad, tmp_path):
    done = subprocess.run([sys.executable, '-m', 'calib_rig.replay', str(bad / 'truncated'), '--out',
                           str(tmp_path / 'out')], capture_output=True, text=True, timeout=60)
    assert done.returncode == 1 and not done.stdout
    (line,) = done.stderr.strip().splitlines()
    assert str(bad / 'truncated' / 'bag.mcap') in line and 'recover it with python -m calib_rig.bag.recover' in line


def test_a_failed_replay_leaves_no_output_folder(tmp_path):
    assert main([str(fixture_bag('two_legs')), '--out', str(tmp_path / 'out'), '--sensor-spec',
                 str(tmp_path / 'missing.yaml')]) == 1
    assert not (tmp_path / 'out').exists()
