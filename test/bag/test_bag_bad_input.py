"""Bad input gives one line naming the file and the problem, from the reader and from the info CLI."""

from __future__ import annotations

import shutil
import subprocess
import sys

import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from bag_helpers import ERROR_STATE, MSG_DIR, T0_NS, copy_prefix, make_imu, tree_hash, write_cell_bag
from calib_rig.bag.errors import BagError, MessageDefinitionError, MissingTopicsError, NotABagError, TruncatedBagError
from calib_rig.bag.reader import BagReader
from calib_rig.bag.typestore import cell_message_definitions, cell_typestore
from calib_rig.bag.writer import BagWriter

CELL_TOPICS = ['imu/data_raw', 'error_state', 'calibration_result']


@pytest.fixture(scope='module')
def good_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('good') / 'run'
    write_cell_bag(path, cell_typestore(), imu_count=100)
    return path


def _typestore_with(changes: dict[str, str]):
    """A Jazzy typestore with msg_defs/ registered, some definitions replaced or added."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name, text in {**cell_message_definitions(), **changes}.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def _bag_of(path, store, topic, msgtype, msg):
    with BagWriter(path, typestore=store) as writer:
        writer.add_topic(topic, msgtype)
        writer.write(topic, T0_NS, bytes(store.serialize_cdr(msg, msgtype)))
    return path


@pytest.fixture(scope='module')
def bad_inputs(tmp_path_factory, good_bag):
    root = tmp_path_factory.mktemp('bad')
    (root / 'notes.txt').write_text('a calibration report, not a bag\n')
    (root / 'junk').mkdir()
    (root / 'junk' / 'readme.md').write_text('hello\n')
    (root / 'empty').mkdir()
    (root / 'empty.mcap').write_bytes(b'')
    mcap = good_bag / 'run.mcap'
    copy_prefix(mcap, root / 'cut.mcap', mcap.stat().st_size // 2)
    shutil.copytree(good_bag, root / 'cut_in_bag')
    copy_prefix(mcap, root / 'cut_in_bag' / 'run.mcap', 5000)
    shutil.copytree(good_bag, root / 'bad_yaml')
    (root / 'bad_yaml' / 'metadata.yaml').write_text('rosbag2_bagfile_information: [\n')
    return root


BAD = {  # name → (error class, problem text)
    'notes.txt': (NotABagError, 'not a bag'),
    'junk': (NotABagError, 'no metadata.yaml and no .mcap file'),
    'empty': (NotABagError, 'empty folder'),
    'empty.mcap': (NotABagError, 'empty file'),
    'missing': (NotABagError, 'no such file or folder'),
    'cut.mcap': (TruncatedBagError, 'truncated MCAP'),
    'cut_in_bag': (TruncatedBagError, 'truncated MCAP'),
    'bad_yaml': (BagError, 'metadata'),
}


@pytest.mark.parametrize('name', sorted(BAD))
def test_bad_input_is_one_line_naming_the_file(bad_inputs, name):
    path = bad_inputs / name
    before = tree_hash(path) if path.exists() else None
    error, problem = BAD[name]
    with pytest.raises(error) as caught:
        BagReader(path, required_topics=CELL_TOPICS)
    text = str(caught.value)
    assert '\n' not in text and str(path) in text and problem in text, text
    if name.startswith('cut'):
        assert 'python -m calib_rig.bag.recover' in text
        assert (str(path / 'run.mcap') if path.is_dir() else str(path)) in text
    assert (tree_hash(path) if path.exists() else None) == before


def test_a_bag_without_the_cells_topics(tmp_path):
    store = cell_typestore()
    path = _bag_of(tmp_path / 'imu_only', store, '/cell/imu/data_raw', 'sensor_msgs/msg/Imu',
                   make_imu(store, T0_NS, np.random.default_rng(1)))
    with pytest.raises(MissingTopicsError) as caught:
        BagReader(path, required_topics=CELL_TOPICS)
    text = str(caught.value)
    assert '\n' not in text and str(path) in text and 'error_state, calibration_result' in text
    with BagReader(path) as bag, pytest.raises(MissingTopicsError, match='has no topic /nope'):
        bag.messages(['/nope'])


def test_a_topic_whose_type_the_typestore_does_not_know(tmp_path):
    extra = 'std_msgs/Header header\nfloat64 torque_nm\n'
    store = _typestore_with({'calib_rig_msgs/msg/Extra': extra})
    msg = store.types['calib_rig_msgs/msg/Extra'](store.types['std_msgs/msg/Header'](
        store.types['builtin_interfaces/msg/Time'](1, 2), 'table_link'), 1.5)
    path = _bag_of(tmp_path / 'extra', store, '/cell/extra', 'calib_rig_msgs/msg/Extra', msg)
    with pytest.raises(MessageDefinitionError) as caught:
        BagReader(path, required_topics=['extra'])
    text = str(caught.value)
    assert '\n' not in text and str(path / 'extra.mcap') in text
    assert 'calib_rig_msgs/msg/Extra' in text and 'message definitions' in text and 'changed or are missing' in text
    with BagReader(path) as bag:  # the raw bytes still read: only deserializing needs the type
        assert len(list(bag.raw_messages())) == 1
        with pytest.raises(MessageDefinitionError, match='calib_rig_msgs/msg/Extra'):
            bag.messages()


@pytest.mark.parametrize('bare', [False, True], ids=['bag_folder', 'bare_mcap'])
def test_a_type_recorded_with_another_definition(tmp_path, bare):
    old = (MSG_DIR / 'ErrorState.msg').read_text() + 'float64 retired_field\n'
    store = _typestore_with({ERROR_STATE: old})
    fields = {n: np.zeros(k) for n, k in (('state', 12), ('sigma', 12), ('covariance', 144),
                                                      ('innovation', 3), ('innovation_covariance', 9))}
    msg = store.types[ERROR_STATE](header=store.types['std_msgs/msg/Header'](
        store.types['builtin_interfaces/msg/Time'](0, 0), 'imu_link'), samples_used=1, samples_rejected=0,
        information_rank=0, leg_index=0, leg_name='upright', retired_field=2.0, **fields)
    path = _bag_of(tmp_path / 'old', store, '/cell/error_state', ERROR_STATE, msg)
    target = path / 'old.mcap' if bare else path
    with pytest.raises(MessageDefinitionError) as caught:
        BagReader(target, required_topics=['error_state'])
    text = str(caught.value)
    assert '\n' not in text and str(path / 'old.mcap') in text
    assert 'another definition of calib_rig_msgs/msg/ErrorState' in text and 'definitions changed' in text


def test_info_cli_summarizes_a_bag_and_refuses_bad_input_in_one_line(good_bag, bad_inputs):
    done = subprocess.run([sys.executable, '-m', 'calib_rig.bag.info', str(good_bag)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert 'Files:             run.mcap' in out and 'Storage id:        mcap' in out
    assert 'Messages:          111' in out and 'Duration:          0.500000000s' in out
    assert 'Topic: /cell/imu/data_raw | Type: sensor_msgs/msg/Imu | Count: 100 | Serialization Format: cdr' in out
    for name in ('cut_in_bag', 'notes.txt'):
        done = subprocess.run([sys.executable, '-m', 'calib_rig.bag.info', str(bad_inputs / name)],
                              capture_output=True, text=True, timeout=60)
        assert done.returncode == 1 and len(done.stderr.strip().splitlines()) == 1
        assert str(bad_inputs / name) in done.stderr
