"""MCAP CRCs: BagWriter writes all three, the reader checks chunks, damage is one line naming the chunk.

Also: bags written before CRCs (CRC 0, the committed fixtures) still read and say "not verified";
recovery checks and rewrites CRCs; the evidence hash of a bag is stable and follows every byte.
"""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
import zlib
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap.records import DataEnd, Footer
from mcap.stream_reader import CRCValidationError, StreamReader

from bag_helpers import REPO, chunk_spans, copy_prefix, copy_tree, corrupt_chunk, strip_crcs, tree_hash, write_cell_bag
from calib_rig.bag import fields
from calib_rig.bag.errors import CorruptBagError
from calib_rig.bag.evidence import add_evidence, bag_evidence, pairs_in_bag
from calib_rig.bag.integrity import check_mcap
from calib_rig.bag.reader import BagReader
from calib_rig.bag.recover import recover_bag
from calib_rig.bag.typestore import cell_typestore
from calib_rig.bag.writer import BagWriter
from calib_rig.core.results import read_calibration, write_calibration

SEED = 20261215
FIXTURE = REPO / 'test' / 'data' / 'two_legs'   # a real cell bag; strip_crcs makes it one written before CRCs


@pytest.fixture(scope='module')
def crc_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('crc') / 'run'
    written = write_cell_bag(path, cell_typestore(), imu_count=300, chunk_size_bytes=4096)
    return path, written


def _damaged(tmp_path, crc_bag, topic='/cell/error_state'):
    path = shutil.copytree(crc_bag[0], tmp_path / 'run')
    return path, corrupt_chunk(path / 'run.mcap', seed=SEED, topic=topic)


def test_the_writer_writes_chunk_data_section_and_summary_crcs(crc_bag):
    path, written = crc_bag
    mcap = path / 'run.mcap'
    spans = chunk_spans(mcap)
    assert len(spans) > 5
    raw = mcap.read_bytes()
    for span in spans:   # each chunk's CRC is zlib.crc32 of its uncompressed records
        assert span.compression == '' and span.crc != 0
        assert span.crc == zlib.crc32(raw[span.records_start:span.records_start + span.records_length])
    # The mcap package (the spec's reference reader) validates all of them.
    with mcap.open('rb') as stream:
        records = list(StreamReader(stream, validate_crcs=True).records)   # chunks and the data section
    (data_end,) = [r for r in records if isinstance(r, DataEnd)]
    (footer,) = [r for r in records if isinstance(r, Footer)]
    assert data_end.data_section_crc == zlib.crc32(raw[:raw.rindex(b'\x0f\x04\x00\x00\x00\x00\x00\x00\x00')])
    assert footer.summary_crc == zlib.crc32(raw[footer.summary_start:len(raw) - 8 - 4])
    with mcap.open('rb') as stream:
        reader = make_reader(stream, validate_crcs=True)
        assert sum(1 for _ in reader.iter_messages()) == sum(len(v) for v in written.values())
    report = check_mcap(mcap)
    assert report.all_verified and report.chunks == report.verified_chunks == len(spans)
    assert report.line() == f'verified: {len(spans)} of {len(spans)} chunks, data section, summary'
    # And our reader, both paths, reads every message (each chunk checked on the way).
    with BagReader(path) as bag:
        assert len(list(bag.records())) == len(list(bag.raw_messages())) == bag.message_count == 331
        assert [r.line() for r in bag.verify_crcs()] == [report.line()]


def test_a_corrupted_chunk_is_one_reader_error_naming_file_chunk_offset_and_both_crcs(tmp_path, crc_bag):
    path, damage = _damaged(tmp_path, crc_bag)
    mcap = path / 'run.mcap'
    want = (f'{mcap}: chunk {damage.chunk.index} at byte {damage.chunk.offset} is corrupt: its records have '
            f'CRC-32 0x{damage.computed_crc:08x}, the chunk was written with 0x{damage.chunk.crc:08x}')
    with BagReader(path) as bag:   # opening reads the summary only: still fine
        for read in (lambda: list(bag.records()), lambda: list(bag.raw_messages()),
                     lambda: list(bag.messages(['/cell/error_state'])), bag.verify_crcs):
            with pytest.raises(CorruptBagError) as caught:
                read()
            text = str(caught.value)
            assert '\n' not in text and text.startswith(want), text
    # The mcap package agrees that the chunk is damaged.
    with mcap.open('rb') as stream, pytest.raises(CRCValidationError):
        list(make_reader(stream, validate_crcs=True).iter_messages())
    done = subprocess.run([sys.executable, '-m', 'calib_rig.bag.info', str(path)], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 1 and not done.stdout
    (line,) = done.stderr.strip().splitlines()
    assert line == f'info: {want} (the file changed after it was written; its messages cannot be trusted)'


def test_a_damaged_summary_or_data_section_is_found_by_the_whole_file_check(tmp_path, crc_bag):
    path = shutil.copytree(crc_bag[0], tmp_path / 'run')
    mcap = path / 'run.mcap'
    raw = bytearray(mcap.read_bytes())
    summary_start = int.from_bytes(raw[-8 - 20:-8 - 12], 'little')
    raw[summary_start + 20] ^= 0x01   # one bit of the first summary record
    mcap.write_bytes(bytes(raw))
    with pytest.raises(CorruptBagError, match=rf'{mcap}: the summary \(from byte {summary_start}\) is corrupt'):
        check_mcap(mcap)


def test_a_bag_written_without_crcs_still_reads_and_says_not_verified(tmp_path):
    bag = copy_tree(FIXTURE / 'bag', tmp_path / 'old')
    strip_crcs(bag / 'bag.mcap')
    assert all(span.crc == 0 for span in chunk_spans(bag / 'bag.mcap'))
    with BagReader(bag) as reader:
        assert len(list(reader.records())) == len(list(reader.raw_messages())) == reader.message_count
        (report,) = reader.verify_crcs()
    assert report.verified_chunks == 0 and not report.data_section and not report.summary
    done = subprocess.run([sys.executable, '-m', 'calib_rig.bag.info', str(bag)], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    assert (f'CRC-32:            not verified (written without CRCs: 0 in all {report.chunks} chunks, DataEnd and '
            'Footer)') in done.stdout


def test_recovery_checks_the_crcs_and_writes_them(tmp_path, crc_bag):
    path, written = crc_bag
    spans = chunk_spans(path / 'run.mcap')
    # A bag cut inside a chunk, as a killed recorder leaves it, with another chunk damaged before the cut.
    whole = shutil.copy(path / 'run.mcap', tmp_path / 'run.mcap')
    damage = corrupt_chunk(whole, seed=SEED, topic='/cell/imu/data_raw', chunks=range(len(spans) - 3))
    cut = copy_prefix(whole, tmp_path / 'killed' / 'run.mcap', spans[-3].offset + 500)
    before = tree_hash(cut.parent)
    report = recover_bag(cut.parent, tmp_path / 'out')
    assert tree_hash(cut.parent) == before
    (corrupt,) = [c for c in report.scan.lost_chunks if c.reason.startswith('corrupt')]
    assert corrupt.offset == damage.chunk.offset and f'chunk {damage.chunk.index} ' in corrupt.reason
    assert f'0x{damage.computed_crc:08x}, written with 0x{damage.chunk.crc:08x}' in corrupt.reason
    whole = len(spans) - 3   # chunks before the cut one
    assert report.scan.verified_chunks == whole - 1 and report.scan.unverified_chunks == 0
    lines = '\n'.join(report.lines())
    assert f'CRC-32 checked: {whole - 1} of {whole + 1} chunks verified' in lines
    assert 'not verified: its CRC covers the whole chunk' in lines   # the cut chunk's salvage
    # What the damaged chunk held is left out, the rest is there, and the new bag has its CRCs.
    with BagReader(tmp_path / 'out') as out:
        got = {(m.topic, m.timestamp_ns) for m in out.raw_messages()}
        (check,) = out.verify_crcs()
    assert check.all_verified and check.chunks > 0
    lost = {(topic, t) for topic, items in written.items() for t, _, _ in items
            if corrupt.start_ns <= t <= corrupt.end_ns}
    assert lost and not got & lost and len(got) == report.message_count


def test_recovering_a_bag_written_without_crcs_says_its_chunks_were_not_verified(tmp_path):
    mcap = copy_tree(FIXTURE / 'bag', tmp_path / 'whole') / 'bag.mcap'
    strip_crcs(mcap)
    cut = copy_prefix(mcap, tmp_path / 'old' / 'bag.mcap', mcap.stat().st_size // 2)
    report = recover_bag(cut.parent, tmp_path / 'out')
    assert report.scan.verified_chunks == 0 and report.scan.unverified_chunks > 0
    assert f'{report.scan.unverified_chunks} written without a CRC (0) used unverified' in '\n'.join(report.lines())
    with BagReader(tmp_path / 'out') as out:
        assert out.verify_crcs()[0].all_verified   # the copy carries CRCs from here on


def test_the_evidence_hash_is_stable_and_follows_every_byte(tmp_path, crc_bag):
    path, _ = crc_bag
    first, again = bag_evidence(path), bag_evidence(path)
    assert first == again
    assert first['content_sha256'] == hashlib.sha256((path / 'run.mcap').read_bytes()).hexdigest()
    assert first['files'] == ['run.mcap'] and first['messages'] == 331 and first['bag'] == str(path.resolve())
    assert first['crc'].startswith('verified: ')
    # Copied under another name: the same content, the same hash (names and metadata.yaml are not hashed).
    copy = shutil.copytree(path, tmp_path / 'copy')
    (copy / 'metadata.yaml').write_text((copy / 'metadata.yaml').read_text() + '# edited\n')
    assert bag_evidence(copy)['content_sha256'] == first['content_sha256']
    # One byte changed anywhere in the data file: another hash (and, with the CRC check, an error).
    mcap = copy / 'run.mcap'
    raw = bytearray(mcap.read_bytes())
    at = chunk_spans(mcap)[3].records_start + 100
    raw[at] ^= 0x01
    mcap.write_bytes(bytes(raw))
    assert bag_evidence(copy, verify=False)['content_sha256'] != first['content_sha256']
    with pytest.raises(CorruptBagError, match='chunk 3 at byte'):
        bag_evidence(copy)


def test_add_evidence_writes_the_section_into_calibration_yaml_and_keeps_the_rest(tmp_path, crc_bag):
    run = tmp_path / 'run'
    shutil.copytree(crc_bag[0], run / 'bag')
    target = run / 'calibration.yaml'
    # A calibration.yaml as the estimator node writes it (its live one, rewritten by the current code).
    write_calibration(read_calibration(FIXTURE / 'live_calibration.yaml'), target)
    before = target.read_text()
    assert 'evidence' not in yaml.safe_load(before)
    evidence = add_evidence(target, run / 'bag')
    after = target.read_text()
    assert after.startswith(before)   # the rest of the file exactly as it was; the section at its end
    document = yaml.safe_load(after)
    # Relative: the run's. This synthetic bag has no references, so none of the live result's pairs is in it.
    assert document['evidence'] == evidence == {**bag_evidence(run / 'bag'), 'bag': 'bag', 'pairs_in_bag': 0,
                                                'pairs_missing_from_bag': 2252}
    assert read_calibration(target).evidence == evidence
    assert add_evidence(target, run / 'bag') == evidence and target.read_text() == after   # again: replaced
    # A damaged bag gets no evidence and the file stays as it was.
    corrupt_chunk(run / 'bag' / 'run.mcap', seed=SEED, topic='/cell/imu/data_raw')
    with pytest.raises(CorruptBagError):
        add_evidence(target, run / 'bag')
    assert target.read_text() == after


def _live_made(calibration_yaml: Path) -> int:
    estimator = read_calibration(calibration_yaml).estimator   # written before the leg-end guard: none left out
    return estimator['n_pairs'] + estimator['rejected'].get('leg_end_guard', 0)


def test_a_live_result_says_how_many_of_its_pairs_the_bag_lacks(tmp_path):
    """add_evidence counts the pairs a replay of the bag can make against those the estimator made."""
    made = _live_made(FIXTURE / 'live_calibration.yaml')
    with BagReader(FIXTURE / 'bag') as bag:
        assert pairs_in_bag(bag) == made            # a complete recording: every pair is in it
        imu_topic = bag.resolve('imu/data_raw')
        references = sorted(stamp for stamp, _ in
                            ((fields.imu_fields(m.data)[0], m) for m in bag.raw_messages(['imu/reference'])))
    # The same bag with the IMU samples of five references dropped, as a best-effort recorder under load would.
    lost = set(references[100:105])
    copy = tmp_path / 'run' / 'bag'
    with BagReader(FIXTURE / 'bag') as bag, BagWriter(copy) as writer:
        for topic, info in bag.topics.items():
            writer.add_topic(topic, info.msgtype, offered_qos=info.offered_qos, msgdef=info.msgdef,
                             type_hash=info.type_hash)
        for topic, stamp, data in bag.records():
            if not (topic == imu_topic and fields.imu_fields(data)[0] in lost):
                writer.write(topic, stamp, data)
    target = tmp_path / 'run' / 'calibration.yaml'
    write_calibration(read_calibration(FIXTURE / 'live_calibration.yaml'), target)
    evidence = add_evidence(target, copy)
    assert (evidence['pairs_in_bag'], evidence['pairs_missing_from_bag']) == (made - 5, 5)
    # The complete bag: no such key.
    complete = tmp_path / 'complete'
    shutil.copytree(FIXTURE / 'bag', complete / 'bag')
    write_calibration(read_calibration(FIXTURE / 'live_calibration.yaml'), complete / 'calibration.yaml')
    evidence = add_evidence(complete / 'calibration.yaml', complete / 'bag')
    assert evidence['pairs_in_bag'] == made and 'pairs_missing_from_bag' not in evidence
