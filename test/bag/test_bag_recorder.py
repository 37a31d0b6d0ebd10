"""The recorder node as a real process: a namespace's sensor stream and a latched result into one bag."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader

from bag_helpers import SCRIPTS, Lines
from calib_rig.bag.qos import Durability, Reliability
from calib_rig.bag.reader import BagReader
from calib_rig.process import (
    apply_environment,
    claim_ros_domain,
    private_environment,
    remove_shared_memory_ports,
    stop_process,
)

NS = '/cell_test'
IMU_COUNT, IMU_RATE_HZ, SEED = 200, 200.0, 4242


def _recorder(processes, ros_env, *params):
    argv = [sys.executable, '-m', 'calib_rig.nodes.recorder', '--ros-args', '-r', f'__ns:={NS}']
    for param in params:
        argv += ['-p', param]
    return processes.start('recorder', argv, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def test_recorder_records_sensor_stream_and_latched_result_under_a_namespace(tmp_path, ros_env, processes):
    publisher = processes.start(
        'publisher', [sys.executable, str(SCRIPTS / 'publish_cell_topics.py'), str(IMU_COUNT), str(IMU_RATE_HZ),
                      str(SEED), '--ros-args', '-r', f'__ns:={NS}'],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    published = Lines(publisher.popen.stdout)
    assert published.wait_for(lambda s: s == 'latched', 20), 'the publisher did not start'

    bag = tmp_path / 'run_bag'
    recorder = _recorder(processes, ros_env, f'output_dir:={bag}', 'discovery_period_s:=0.2',
                         'chunk_size_bytes:=16384')
    log = Lines(recorder.popen.stdout)
    assert published.wait_for(lambda s: s.startswith('done'), 30), f'no samples sent; recorder said {log.drain(1)}'
    diag = published.wait_for(lambda s: s.startswith('diag') and
                              json.loads(s[5:]).get(f'count {NS}/imu/data_raw') == str(IMU_COUNT), 10)
    assert diag, f'no recorder status with all samples on /diagnostics: {published.seen[-3:]}'
    status = json.loads(diag[5:])
    assert status['topics'] == '2' and status['messages written'] == str(IMU_COUNT + 1)
    assert status['bag path'] == str(bag) and int(status['bytes']) > IMU_COUNT * 300

    assert stop_process(recorder, grace_s=10) == 0, log.drain()  # SIGINT first: a clean close
    assert any('closed' in line for line in log.drain()), log.seen

    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert set(topics) == {f'{NS}/imu/data_raw', f'{NS}/calibration_result'}  # /rosout etc. are outside
    assert topics[f'{NS}/imu/data_raw']['message_count'] == IMU_COUNT
    assert topics[f'{NS}/calibration_result']['message_count'] == 1
    (imu_qos,) = topics[f'{NS}/imu/data_raw']['topic_metadata']['offered_qos_profiles']
    (result_qos,) = topics[f'{NS}/calibration_result']['topic_metadata']['offered_qos_profiles']
    assert (imu_qos['reliability'], imu_qos['durability']) == ('best_effort', 'volatile')
    assert (result_qos['reliability'], result_qos['durability']) == ('reliable', 'transient_local')

    rng = np.random.default_rng(SEED)
    with BagReader(bag, required_topics=['imu/data_raw', 'calibration_result']) as reader:
        assert reader.topics[f'{NS}/imu/data_raw'].offered_qos[0].reliability == Reliability.BEST_EFFORT
        assert reader.topics[f'{NS}/calibration_result'].offered_qos[0].durability == Durability.TRANSIENT_LOCAL
        samples = list(reader.messages(['imu/data_raw']))
        assert [m.msg.header.stamp.sec for m in samples] == list(range(IMU_COUNT))
        for m in samples:
            a = m.msg.linear_acceleration
            assert [a.x, a.y, a.z] == list(rng.normal(0, 1, 3))
        stamps = np.array([m.timestamp_ns for m in samples])
        # Receive-time stamps: increasing, about 1/rate apart over the whole stream.
        assert np.all(np.diff(stamps) >= 0)
        assert (stamps[-1] - stamps[0]) / 1e9 == pytest.approx((IMU_COUNT - 1) / IMU_RATE_HZ, rel=0.25)
        (result,) = list(reader.messages(['calibration_result']))
        assert result.msg.run_id == 'run-recorder-test'
        assert result.timestamp_ns <= stamps[0]  # the latched result came first, from the publisher's history
    assert publisher.alive()


def test_recorder_refuses_to_overwrite_an_existing_bag(tmp_path, ros_env, processes):
    bag = tmp_path / 'existing'
    bag.mkdir()
    (bag / 'keep.txt').write_text('earlier run\n')
    recorder = _recorder(processes, ros_env, f'output_dir:={bag}')
    out, _ = recorder.popen.communicate(timeout=30)
    assert recorder.popen.returncode == 2  # a startup error
    lines = [line for line in out.decode().splitlines() if line.startswith('error: recorder:')]  # run_node's line
    assert len(lines) == 1 and str(bag) in lines[0] and 'exists already' in lines[0], out.decode()
    assert sorted(p.name for p in bag.iterdir()) == ['keep.txt']


@pytest.mark.parametrize('param, says', [('storage:=zip', 'storage'), ('bag_version:=7', 'bag_version'),
                                         ('discovery_period_s:=abc', 'discovery_period_s'),
                                         ('topics:=[bad name]', 'topics')])
def test_recorder_refuses_a_bad_parameter_in_one_line(tmp_path, ros_env, processes, param, says):
    bag = tmp_path / 'never'
    recorder = _recorder(processes, ros_env, f'output_dir:={bag}', param)
    out, _ = recorder.popen.communicate(timeout=30)
    assert recorder.popen.returncode == 2, out.decode()  # a startup error (nodes.common.run_node)
    lines = [line for line in out.decode().splitlines() if line.startswith('error: recorder:')]
    assert len(lines) == 1 and f'parameter {says}' in lines[0], out.decode()
    assert not bag.exists()


def test_recorder_records_only_the_listed_topics_and_closes_on_sigterm(tmp_path, ros_env, processes):
    publisher = processes.start(
        'publisher', [sys.executable, str(SCRIPTS / 'publish_cell_topics.py'), '20', '100', str(SEED),
                      '--ros-args', '-r', f'__ns:={NS}'],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    published = Lines(publisher.popen.stdout)
    assert published.wait_for(lambda s: s == 'latched', 20)
    bag = tmp_path / 'only_result'
    recorder = _recorder(processes, ros_env, f'output_dir:={bag}', 'discovery_period_s:=0.2', 'bag_version:=8',
                         'topics:=[calibration_result]')
    log = Lines(recorder.popen.stdout)
    # The subscription's line ('recording TOPIC [TYPE] ...'), not the start line naming the list.
    assert log.wait_for(lambda s: 'recording /cell_test/calibration_result [' in s, 20), log.seen
    time.sleep(1.0)  # the latched sample reaches a new transient-local reader within milliseconds on localhost
    os.kill(recorder.pid, signal.SIGTERM)  # what a service manager sends: a clean close too
    assert recorder.popen.wait(timeout=10) == 0, log.drain()
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 8
    with BagReader(bag) as reader:
        assert {t: i.count for t, i in reader.topics.items()} == {f'{NS}/calibration_result': 1}


TWO_STREAMS_COUNT, TWO_STREAMS_RATE_HZ = 1640, 819.2   # 2 s of the cell's fastest IMU rate, on two topics


def test_recorder_stamps_each_message_with_its_receive_time_in_order_across_topics(tmp_path, ros_env, processes):
    """The recorder reads its subscriptions in batches (every 25 ms), yet stamps each message with the time the
    DDS layer received it, not the batch's: the stamps follow the publisher's send times to within a few ms and
    are as distinct as the messages; the file holds them in stamp order across topics (chunks that do not
    overlap in time, so bag.reader's fast scan applies), and each topic's messages in the order sent."""
    publisher = processes.start(
        'publisher', [sys.executable, str(SCRIPTS / 'publish_two_streams.py'), str(TWO_STREAMS_COUNT),
                      str(TWO_STREAMS_RATE_HZ), '--ros-args', '-r', f'__ns:={NS}'],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    published = Lines(publisher.popen.stdout)
    bag = tmp_path / 'two_streams'
    recorder = _recorder(processes, ros_env, f'output_dir:={bag}', 'discovery_period_s:=0.2',
                         'chunk_size_bytes:=4096')
    log = Lines(recorder.popen.stdout)
    assert published.wait_for(lambda s: s.startswith('done'), 60), f'not all sent; recorder said {log.drain(1)}'
    time.sleep(0.5)
    assert stop_process(recorder, grace_s=10) == 0, log.drain()

    topics = [f'{NS}/imu/data_raw', f'{NS}/imu/reference']
    (mcap_file,) = bag.glob('*.mcap')
    with mcap_file.open('rb') as stream:
        reader = make_reader(stream)
        in_file = [message.log_time for _, _, message in reader.iter_messages(log_time_order=False)]
        chunks = sorted(reader.get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert in_file == sorted(in_file), 'the file is not in stamp order'
    assert len(chunks) > 20 and all(a.message_end_time <= b.message_start_time for a, b in zip(chunks, chunks[1:]))

    with BagReader(bag, required_topics=topics) as reader:
        for k, topic in enumerate(topics):
            samples = list(reader.messages([topic]))
            # Best effort on one host loses nothing in practice; a heavily loaded machine may drop a few.
            assert len(samples) >= 0.99 * TWO_STREAMS_COUNT, (topic, len(samples))
            sent = [int(m.msg.header.frame_id.split(':')[1]) for m in samples]
            assert sent == sorted(set(sent)) and all(m.msg.header.frame_id.startswith(f'{k}:') for m in samples)
            stamps = np.array([m.timestamp_ns for m in samples])
            sent_ns = np.array([m.msg.header.stamp.sec * 1_000_000_000 + m.msg.header.stamp.nanosec
                                for m in samples])
            delay_s = (stamps - sent_ns) / 1e9
            assert np.all(delay_s >= 0) and np.all(delay_s < 1.0), (delay_s.min(), delay_s.max())
            # A batch's time would put about 20 messages on one stamp and half a poll (12 ms) after sending.
            assert np.median(delay_s) < 0.005, np.median(delay_s)
            assert np.mean(np.diff(stamps) == 0) < 0.05


STALLED_COUNT, STALL_S, STALL_EVERY_S = 8192, 1.0, 2.0   # 10 s of two 819.2 Hz streams; the recorder stopped 1 s in 2


def test_recorder_stopped_for_a_second_at_a_time_on_the_private_domain_loses_nothing(tmp_path, ros_env, processes,
                                                                                     request):
    """A loaded machine leaves a process unscheduled for a while: on the cell's private domain (its Fast DDS
    profile, config/dds/private_shm.xml) the recorder, stopped by SIGSTOP for 1 s in every 2 while two 819.2 Hz
    streams come in, still records every sample of both, in order. (With Fast DDS's default shared-memory queues
    0.25 s of the recorder's input fill its port, and such stops lose about a tenth of the samples.)"""
    # A domain of its own with its old ports removed, as the runner does for each run: Fast DDS opens a
    # shared-memory port that exists as it is, and earlier tests left ports made with the builtin queues
    # (the fresh-clone CI once lost 2 x 256 samples a stop so: the recorder's port held 512).
    domain, claim = claim_ros_domain()
    request.addfinalizer(claim.close)
    remove_shared_memory_ports(domain)
    env = apply_environment(dict(ros_env, ROS_DOMAIN_ID=str(domain)), private_environment('shm'))
    bag = tmp_path / 'stalled'
    recorder = _recorder(processes, env, f'output_dir:={bag}', 'discovery_period_s:=0.2')
    log = Lines(recorder.popen.stdout)
    publisher = processes.start(
        'publisher', [sys.executable, str(SCRIPTS / 'publish_two_streams.py'), str(STALLED_COUNT),
                      str(TWO_STREAMS_RATE_HZ), '--ros-args', '-r', f'__ns:={NS}'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    published = Lines(publisher.popen.stdout)
    stops = 0
    deadline = time.monotonic() + 120
    # Stop and continue the recorder until the publisher has sent its last sample (it starts once matched).
    while not published.wait_for(lambda s: s.startswith('done'), STALL_EVERY_S - STALL_S):
        assert time.monotonic() < deadline and publisher.popen.poll() is None, \
            f'not all sent; recorder said {log.drain(1)}'
        os.kill(recorder.pid, signal.SIGSTOP)
        try:
            time.sleep(STALL_S)
        finally:
            os.kill(recorder.pid, signal.SIGCONT)
        stops += 1
    assert stops >= 4, stops
    time.sleep(1.0)   # what came during the last stop is taken at the next polls
    assert stop_process(recorder, grace_s=10) == 0, log.drain()

    topics = [f'{NS}/imu/data_raw', f'{NS}/imu/reference']
    with BagReader(bag, required_topics=topics) as reader:
        for k, topic in enumerate(topics):
            sent = [m.msg.header.frame_id for m in reader.messages([topic])]
            missing = sorted(set(range(STALLED_COUNT)) - {int(f.split(':')[1]) for f in sent})
            assert not missing, (topic, len(missing), missing[:10])
            assert sent == [f'{k}:{i}' for i in range(STALLED_COUNT)], topic
