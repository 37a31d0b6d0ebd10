"""Recovery of bags whose writer died: a real process killed with SIGKILL, and MCAP files cut short."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader

from bag_helpers import IMU, SCRIPTS, T0_NS, Lines, copy_prefix, tree_hash, write_cell_bag
from calib_rig.bag.errors import BagError, BagExistsError, TruncatedBagError
from calib_rig.bag.qos import SENSOR_DATA
from calib_rig.bag.reader import BagReader
from calib_rig.bag.recover import recover_bag
from calib_rig.bag.typestore import cell_typestore

RATE_HZ = 500
SEED = 20261213


def _recover_cli(*args):
    return subprocess.run([sys.executable, '-m', 'calib_rig.bag.recover', *map(str, args)],
                          capture_output=True, text=True, timeout=60)


def test_recover_a_bag_whose_writer_process_was_killed_mid_write(tmp_path, processes):
    bag = tmp_path / 'killed'
    writer = processes.start('writer', [sys.executable, str(SCRIPTS / 'write_at_rate.py'), str(bag), str(RATE_HZ),
                                        str(SEED), '4096', '0.2'],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    lines = Lines(writer.popen.stdout)
    line = lines.wait_for(lambda s: s.startswith('on_disk') and int(s.split()[1]) >= 150, timeout_s=20)
    assert line, f'the writer reported nothing on disk: {lines.seen} {writer.popen.stderr.read1().decode()}'
    os.kill(writer.pid, signal.SIGKILL)  # by its pid: no chance to close the bag
    writer.popen.wait(timeout=10)
    on_disk = max(int(s.split()[1]) for s in lines.drain() if s.startswith('on_disk'))
    assert not (bag / 'metadata.yaml').exists()
    with pytest.raises(TruncatedBagError, match=rf'{re.escape(str(bag))}.*truncated MCAP.*calib_rig.bag.recover'):
        BagReader(bag)

    before = tree_hash(bag)
    done = _recover_cli(bag, '--out', tmp_path / 'recovered')
    assert done.returncode == 0, done.stderr
    assert tree_hash(bag) == before  # the input is never modified
    recovered = int(re.search(r'recovered (\d+) messages on 1 topics', done.stdout).group(1))
    # Everything the writer had handed to the file, maybe one more chunk flushed just before the kill.
    assert recovered >= on_disk
    period_ns = round(1e9 / RATE_HZ)
    last_ns = T0_NS + (recovered - 1) * period_ns
    assert f'time span: {T0_NS // 10**9}.{0:09d} .. {last_ns // 10**9}.{last_ns % 10**9:09d} s' in done.stdout
    assert '/cell_test/imu/data_raw  sensor_msgs/msg/Imu' in done.stdout
    assert 'lost at the tail' in done.stdout

    info = yaml.safe_load((tmp_path / 'recovered' / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['message_count'] == recovered
    ts = cell_typestore()
    rng = np.random.default_rng(SEED)
    with BagReader(tmp_path / 'recovered', required_topics=['imu/data_raw']) as out:
        assert out.topics['/cell_test/imu/data_raw'].offered_qos == (SENSOR_DATA,)
        got = list(out.messages(['imu/data_raw']))
        assert [m.timestamp_ns for m in got] == [T0_NS + i * period_ns for i in range(recovered)]  # a gapless prefix
        for i, m in enumerate(got):
            expected = rng.normal(0, 1, 3)
            a = m.msg.linear_acceleration
            assert m.msg.header.stamp.sec == i and [a.x, a.y, a.z] == list(expected)
    assert ts.hash_rihs01(IMU) == out.topics['/cell_test/imu/data_raw'].type_hash


@pytest.fixture(scope='module')
def whole_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('whole') / 'run'
    written = write_cell_bag(path, cell_typestore(), imu_count=300, chunk_size_bytes=4096)
    mcap = path / 'run.mcap'
    with mcap.open('rb') as stream:
        summary = make_reader(stream).get_summary()
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    order = sorted((t, topic) for topic, items in written.items() for t, _, _ in items)
    return mcap, written, chunks, order


def _cuts(mcap, chunks):
    rng = np.random.default_rng(SEED)
    third = chunks[2]
    return {
        'after_first_chunk_and_index': chunks[1].chunk_start_offset,
        'three_quarters_into_a_chunk': third.chunk_start_offset + 3 * third.chunk_length // 4,
        'random_1': int(rng.integers(chunks[0].chunk_start_offset + chunks[0].chunk_length, mcap.stat().st_size)),
        'random_2': int(rng.integers(chunks[0].chunk_start_offset + chunks[0].chunk_length, mcap.stat().st_size)),
        'in_the_summary': mcap.stat().st_size - 40,
    }


@pytest.mark.parametrize('cut', ['after_first_chunk_and_index', 'three_quarters_into_a_chunk', 'random_1',
                                 'random_2', 'in_the_summary'])
def test_recover_an_mcap_cut_at_an_offset(tmp_path, whole_bag, cut):
    mcap, written, chunks, order = whole_bag
    offset = _cuts(mcap, chunks)[cut]
    cut_file = copy_prefix(mcap, tmp_path / 'cut' / 'cut.mcap', offset)
    before = tree_hash(cut_file.parent)
    report = recover_bag(cut_file.parent, tmp_path / 'out')
    assert tree_hash(cut_file.parent) == before

    cut_chunks = [c for c in chunks if c.chunk_start_offset + c.chunk_length > offset]
    with BagReader(tmp_path / 'out') as out:
        got = [(m.timestamp_ns, m.topic, m.data) for m in out.raw_messages()]
    # What comes back is exactly the written messages of the intact part: a time-ordered prefix per topic.
    for topic, items in written.items():
        mine = [(t, d) for t, tp, d in got if tp == topic]
        assert mine == [(t, d) for t, d, _ in items[:len(mine)]], topic
    # Messages stamped before the first chunk the cut reaches are certainly in whole chunks.
    n_whole = sum(1 for t, _ in order if not cut_chunks or t < cut_chunks[0].message_start_time)
    assert report.message_count >= n_whole
    assert report.message_count == len(got)
    if cut == 'in_the_summary':
        assert report.message_count == len(order) and report.scan.complete
        assert 'lost: nothing' in '\n'.join(report.lines())
    else:
        assert report.message_count < len(order)
        lines = report.lines()
        assert any(line.startswith('lost at the tail') for line in lines)
    if cut == 'three_quarters_into_a_chunk':
        # The cut chunk is uncompressed: the messages it wholly holds are salvaged.
        (lost,) = report.scan.lost_chunks
        assert lost.salvaged > 0 and report.message_count > n_whole
        assert lost.end_ns == chunks[2].message_end_time


def test_recover_refuses_inputs_it_cannot_use_with_one_line(tmp_path, whole_bag):
    mcap, *_ = whole_bag
    (tmp_path / 'empty').mkdir()
    (tmp_path / 'notes.txt').write_text('not a bag\n')
    copy_prefix(mcap, tmp_path / 'headless' / 'headless.mcap', 30)  # cut inside the first record
    cases = {tmp_path / 'empty': 'empty folder', tmp_path / 'notes.txt': 'not an MCAP file',
             tmp_path / 'headless': 'no intact message', tmp_path / 'missing': 'no such file'}
    for path, problem in cases.items():
        done = _recover_cli(path)
        assert done.returncode != 0
        assert len(done.stderr.strip().splitlines()) == 1, done.stderr
        assert str(path) in done.stderr and problem in done.stderr, done.stderr
        assert not path.with_name(path.name + '_recovered').exists()
    with pytest.raises(BagExistsError):
        recover_bag(mcap, tmp_path / 'empty')
    with pytest.raises(BagError, match='inside the input'):
        recover_bag(mcap.parent, mcap.parent / 'sub')
