"""BagWriter → BagReader round trips, rosbag2 metadata v9/v8, and a second reader (the mcap package)."""

from __future__ import annotations

import json
import math
import threading

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from bag_helpers import ERROR_STATE, IMU, MSG_DIR, REPO, RESULT, T0_NS, make_imu, write_cell_bag
from calib_rig.bag.errors import BagError, BagExistsError, MessageDefinitionError
from calib_rig.bag.qos import LATCHED, SENSOR_DATA, Durability, QosProfile, Reliability, adapt_request_to_offers
from calib_rig.bag.reader import BagReader, read_messages
from calib_rig.bag.recover import McapScan
from calib_rig.bag.typestore import cell_typestore
from calib_rig.bag.writer import BagWriter

TOPICS = ('/cell/imu/data_raw', '/cell/error_state', '/cell/calibration_result')
INFINITE = {'sec': 9223372036, 'nsec': 854775807}


@pytest.fixture(scope='module')
def ts():
    return cell_typestore()


@pytest.fixture(scope='module')
def cell_bag(tmp_path_factory, ts):
    path = tmp_path_factory.mktemp('bags') / 'run'
    return path, write_cell_bag(path, ts)


def _same(a, b):
    """Field-by-field equality of two rosbags messages, NaN equal to NaN."""
    if hasattr(a, '__dataclass_fields__'):
        return all(_same(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__ if not f.isupper()
                   and f != '__msgtype__')
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b, equal_nan=a.dtype.kind == 'f')
    if isinstance(a, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b


def test_round_trip_of_imu_error_state_and_result(cell_bag, ts):
    path, written = cell_bag
    with BagReader(path, required_topics=['imu/data_raw', 'error_state', 'calibration_result']) as bag:
        assert {t: i.count for t, i in bag.topics.items()} == {t: len(v) for t, v in written.items()}
        assert {t: i.msgtype for t, i in bag.topics.items()} == {
            '/cell/imu/data_raw': IMU, '/cell/error_state': ERROR_STATE, '/cell/calibration_result': RESULT}
        assert bag.start_ns == T0_NS and bag.end_ns == written['/cell/calibration_result'][0][0]
        assert bag.message_count == 300 + 30 + 1
        for topic in TOPICS:
            got = list(bag.messages([topic]))
            assert [m.timestamp_ns for m in got] == [t for t, _, _ in written[topic]]
            assert all(_same(m.msg, w) for m, (_, _, w) in zip(got, written[topic], strict=True))
            raw = list(bag.raw_messages([topic]))
            assert [r.data for r in raw] == [d for _, d, _ in written[topic]]
        result = next(bag.messages(['calibration_result'])).msg
        assert all(math.isnan(v) for v in result.value[:6]) and list(result.observable) == [False] * 6 + [True] * 6
    assert ([m.timestamp_ns for m in read_messages(path, 'error_state')]
            == [t for t, _, _ in written['/cell/error_state']])


def test_messages_come_time_ordered_across_topics_and_chunks(tmp_path, ts):
    rng = np.random.default_rng(3)
    stamps = T0_NS + np.cumsum(rng.integers(1, 5_000_000, 400))
    jittered = stamps + rng.integers(-20_000_000, 20_000_000, 400)  # arrive out of order, chunks overlap
    with BagWriter(tmp_path / 'b', chunk_size_bytes=2048) as writer:
        for topic in ('/a', '/b'):
            writer.add_topic(topic, IMU)
        for k, t in enumerate(jittered):
            writer.write('/a' if k % 2 else '/b', int(t), bytes(ts.serialize_cdr(make_imu(ts, int(t), rng), IMU)))
    with BagReader(tmp_path / 'b') as bag:
        got = [m.timestamp_ns for m in bag.raw_messages()]
        assert got == sorted(int(t) for t in jittered)
        assert [m.timestamp_ns for m in bag.raw_messages('/a')] == sorted(int(t) for t in jittered[1::2])
        window = list(bag.raw_messages(start_ns=int(stamps[100]), stop_ns=int(stamps[200])))
        assert all(int(stamps[100]) <= m.timestamp_ns < int(stamps[200]) for m in window)


def test_metadata_is_rosbag2_version_9_with_offered_qos_as_a_list(cell_bag):
    path, _ = cell_bag
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == [f'{path.name}.mcap'] and (path / f'{path.name}.mcap').is_file()
    assert info['message_count'] == 331
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    imu = topics['/cell/imu/data_raw']['topic_metadata']
    assert imu['serialization_format'] == 'cdr' and imu['type'] == IMU
    assert imu['offered_qos_profiles'] == [{
        'history': 'keep_last', 'depth': 5, 'reliability': 'best_effort', 'durability': 'volatile',
        'deadline': INFINITE, 'lifespan': INFINITE, 'liveliness': 'automatic',
        'liveliness_lease_duration': INFINITE, 'avoid_ros_namespace_conventions': False}]
    latched = topics['/cell/calibration_result']['topic_metadata']['offered_qos_profiles'][0]
    assert (latched['reliability'], latched['durability'], latched['depth']) == ('reliable', 'transient_local', 1)
    # The type hashes are the ones ROS 2's own generator wrote for msg_defs/ (one source of truth).
    for name, msgtype in (('/cell/error_state', 'ErrorState'), ('/cell/calibration_result', 'CalibrationResult')):
        generated = json.loads((REPO / '.install/share/calib_rig_msgs/msg' / f'{msgtype}.json').read_text())
        assert topics[name]['topic_metadata']['type_description_hash'] == generated['type_hashes'][0]['hash_string']


def test_metadata_version_8_holds_offered_qos_as_one_yaml_string_with_integer_enums(tmp_path, ts):
    path = tmp_path / 'v8'
    write_cell_bag(path, ts, imu_count=20, version=8)
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 8
    topics = {t['topic_metadata']['name']: t['topic_metadata'] for t in info['topics_with_message_count']}
    text = topics['/cell/imu/data_raw']['offered_qos_profiles']
    assert isinstance(text, str)
    (imu,) = yaml.safe_load(text)
    assert (imu['history'], imu['reliability'], imu['durability'], imu['liveliness']) == (1, 2, 2, 1)
    (latched,) = yaml.safe_load(topics['/cell/calibration_result']['offered_qos_profiles'])
    assert (latched['reliability'], latched['durability']) == (1, 1)
    with BagReader(path) as bag:
        assert bag.topics['/cell/imu/data_raw'].offered_qos == (SENSOR_DATA,)
        assert bag.topics['/cell/calibration_result'].offered_qos == (LATCHED,)
        assert len(list(bag.messages(['imu/data_raw']))) == 20


def test_the_mcap_package_reads_the_bag_and_its_embedded_definitions(cell_bag):
    path, written = cell_bag
    fresh = get_typestore(Stores.ROS2_JAZZY)  # knows nothing of calib_rig_msgs: must learn from the file
    got = {topic: [] for topic in written}
    with (path / f'{path.name}.mcap').open('rb') as stream:
        reader = make_reader(stream)
        for schema, channel, message in reader.iter_messages():
            assert schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
            if schema.name.startswith('calib_rig_msgs/'):
                first = schema.data.decode().split('=' * 80 + '\n')[0]
                assert first == (MSG_DIR / f'{schema.name.rsplit("/", 1)[1]}.msg').read_text()
                if schema.name not in fresh.fielddefs:
                    fresh.register(get_types_from_msg(schema.data.decode(), schema.name))
            assert 'offered_qos_profiles' in channel.metadata
            got[channel.topic].append((message.log_time, message.data,
                                       fresh.deserialize_cdr(message.data, schema.name)))
        assert reader.get_summary().statistics.message_count == 331
    for topic, items in written.items():
        assert [(t, d) for t, d, _ in got[topic]] == [(t, d) for t, d, _ in items]
        assert all(_same(a, b) for (_, _, a), (_, _, b) in zip(got[topic], items, strict=True))
    es = got['/cell/error_state'][0][2]
    assert es.leg_name == 'inverted' and es.covariance.shape == (144,)


def test_sqlite3_storage_round_trip(tmp_path, ts):
    written = write_cell_bag(tmp_path / 'db', ts, imu_count=30, storage='sqlite3')
    assert (tmp_path / 'db' / 'db.db3').is_file()
    with BagReader(tmp_path / 'db') as bag:
        assert bag.storage_id == 'sqlite3'
        assert ([r.data for r in bag.raw_messages(['/cell/imu/data_raw'])]
                == [d for _, d, _ in written['/cell/imu/data_raw']])


def test_chunk_size_and_flush_period_bound_what_is_not_yet_on_disk(tmp_path, ts):
    now = [0.0]
    rng = np.random.default_rng(5)
    writer = BagWriter(tmp_path / 'b', chunk_size_bytes=4096, flush_period_s=0.5, clock=lambda: now[0])
    writer.add_topic('/imu', IMU, offered_qos=[SENSOR_DATA])
    per_message = len(ts.serialize_cdr(make_imu(ts, 0, rng), IMU)) + 31  # MCAP message record framing
    for i in range(100):
        writer.write('/imu', T0_NS + i, bytes(ts.serialize_cdr(make_imu(ts, T0_NS + i, rng), IMU)))
        # On disk (what a SIGKILL now would keep) lags by less than one chunk:
        assert i + 1 - writer.messages_on_disk <= 4096 // per_message + 1
    scan = McapScan(writer.storage_path)
    assert sum(1 for r in scan.records() if type(r).__name__ == 'Message') == writer.messages_on_disk
    now[0] += 0.49
    writer.write('/imu', T0_NS + 100, bytes(ts.serialize_cdr(make_imu(ts, 0, rng), IMU)))
    assert not writer.flush_if_due() and writer.messages_on_disk < 101
    now[0] += 0.5  # the open chunk's first message is now older than the period: a timer flushes it
    assert writer.flush_if_due() and writer.messages_on_disk == 101
    scan = McapScan(writer.storage_path)
    assert sum(1 for r in scan.records() if type(r).__name__ == 'Message') == 101
    writer.close()
    assert BagReader(tmp_path / 'b').message_count == 101


def test_concurrent_writers_from_several_threads(tmp_path, ts):
    writer = BagWriter(tmp_path / 'b', chunk_size_bytes=1024)
    rng = np.random.default_rng(11)
    data = bytes(ts.serialize_cdr(make_imu(ts, 0, rng), IMU))
    for k in range(4):
        writer.add_topic(f'/t{k}', IMU)

    def work(k):
        for i in range(250):
            writer.write(f'/t{k}', T0_NS + i * 4 + k, data)
            if i % 50 == 0:
                writer.flush_if_due()

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    writer.close()
    with BagReader(tmp_path / 'b') as bag:
        assert {t: i.count for t, i in bag.topics.items()} == {f'/t{k}': 250 for k in range(4)}
        stamps = [m.timestamp_ns for m in bag.raw_messages()]
        assert stamps == sorted(T0_NS + i * 4 + k for i in range(250) for k in range(4))


def test_a_topic_added_late_without_messages_still_reads_everywhere(tmp_path, ts):
    with BagWriter(tmp_path / 'b') as writer:
        writer.add_topic('/imu', IMU)
        writer.write('/imu', T0_NS, bytes(ts.serialize_cdr(make_imu(ts, T0_NS, np.random.default_rng(1)), IMU)))
        writer.flush()
        writer.add_topic('/late', RESULT, offered_qos=[LATCHED])
    with BagReader(tmp_path / 'b') as bag:
        assert bag.topics['/late'].count == 0 and bag.topics['/imu'].count == 1
    with (tmp_path / 'b' / 'b.mcap').open('rb') as stream:
        assert len(list(make_reader(stream).iter_messages())) == 1


def test_writer_refuses_what_it_cannot_do(tmp_path, ts):
    (tmp_path / 'exists').mkdir()
    with pytest.raises(BagExistsError, match='exists already'):
        BagWriter(tmp_path / 'exists')
    for kwargs, match in (({'version': 7}, 'version 7'), ({'storage': 'rosbag1'}, 'storage'),
                          ({'chunk_size_bytes': 2**21}, 'chunk_size_bytes'), ({'flush_period_s': 0}, 'flush_period_s')):
        with pytest.raises(BagError, match=match):
            BagWriter(tmp_path / 'new', **kwargs)
        assert not (tmp_path / 'new').exists()
    with BagWriter(tmp_path / 'b') as writer:
        with pytest.raises(MessageDefinitionError, match='calib_rig_msgs/msg/Nope.*unknown to the typestore'):
            writer.add_topic('/x', 'calib_rig_msgs/msg/Nope')
        with pytest.raises(BagError, match='/y was not added'):
            writer.write('/y', 0, b'')
        writer.add_topic('/x', IMU)
        with pytest.raises(BagError, match='already recorded as'):
            writer.add_topic('/x', RESULT)
    with pytest.raises(BagError, match='closed'):
        writer.write('/x', 0, b'')


def test_qos_profiles_adapt_like_rosbag2_and_parse_both_metadata_forms():
    assert adapt_request_to_offers([SENSOR_DATA]).reliability == Reliability.BEST_EFFORT
    assert adapt_request_to_offers([LATCHED]).durability == Durability.TRANSIENT_LOCAL
    assert adapt_request_to_offers([LATCHED]).reliability == Reliability.RELIABLE
    mixed = adapt_request_to_offers([LATCHED, SENSOR_DATA])
    assert (mixed.reliability, mixed.durability) == (Reliability.BEST_EFFORT, Durability.VOLATILE)
    assert QosProfile.from_dict(SENSOR_DATA.to_dict()) == SENSOR_DATA
    assert QosProfile.from_dict({'reliability': 2, 'durability': 1, 'depth': 5}) == QosProfile(
        reliability=Reliability.BEST_EFFORT, durability=Durability.TRANSIENT_LOCAL, depth=5)
