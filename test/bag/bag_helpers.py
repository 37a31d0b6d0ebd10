"""Shared by the bag tests: seeded messages of the cell's types, file hashes, chunk surgery, a stdout line reader."""

from __future__ import annotations

import hashlib
import queue
import shutil
import struct
import threading
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from calib_rig.bag.qos import LATCHED, SENSOR_DATA
from calib_rig.bag.writer import BagWriter

REPO = Path(__file__).resolve().parents[2]
SCRIPTS = Path(__file__).resolve().parent / 'scripts'
MSG_DIR = REPO / 'msg_defs' / 'msg'
IMU = 'sensor_msgs/msg/Imu'
ERROR_STATE, RESULT = 'calib_rig_msgs/msg/ErrorState', 'calib_rig_msgs/msg/CalibrationResult'
NAMES = ['misalign_xy', 'misalign_xz', 'misalign_yx', 'misalign_yz', 'misalign_zx', 'misalign_zy',
         'scale_x', 'scale_y', 'scale_z', 'bias_x', 'bias_y', 'bias_z']
T0_NS = 1_700_000_000_000_000_000


def header(ts, stamp_ns: int, frame_id: str = 'imu_link'):
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    return ts.types['std_msgs/msg/Header'](ts.types['builtin_interfaces/msg/Time'](sec, nsec), frame_id)


def make_imu(ts, stamp_ns: int, rng: np.random.Generator):
    vector = ts.types['geometry_msgs/msg/Vector3']
    cov = np.diag(rng.uniform(1e-6, 1e-4, 3)).ravel()
    return ts.types[IMU](
        header=header(ts, stamp_ns), orientation=ts.types['geometry_msgs/msg/Quaternion'](0.0, 0.0, 0.0, 1.0),
        orientation_covariance=np.r_[-1.0, np.zeros(8)],  # REP-145: orientation not provided
        angular_velocity=vector(*map(float, rng.normal(0, 0.1, 3))), angular_velocity_covariance=cov.copy(),
        linear_acceleration=vector(*map(float, rng.normal([0, 0, 9.81], 0.5))), linear_acceleration_covariance=cov)


def make_error_state(ts, stamp_ns: int, rng: np.random.Generator):
    return ts.types[ERROR_STATE](
        header=header(ts, stamp_ns), state=rng.normal(0, 1e-3, 12), sigma=rng.uniform(0, 1e-3, 12),
        covariance=rng.normal(0, 1e-6, 144), innovation=rng.normal(0, 0.1, 3),
        innovation_covariance=rng.normal(0, 1e-2, 9), samples_used=int(rng.integers(0, 10**6)),
        samples_rejected=int(rng.integers(0, 100)), information_rank=9, leg_index=1, leg_name='inverted')


def make_result(ts, stamp_ns: int, rng: np.random.Generator):
    value = np.r_[np.full(6, np.nan), 1 + rng.normal(0, 1e-3, 3), rng.normal(0, 0.1, 3)]
    return ts.types[RESULT](
        header=header(ts, stamp_ns), run_id='run-42', plan_name='default', sensor_spec='adis16400',
        parameter_names=list(NAMES), value=value, sigma=np.r_[np.full(6, np.nan), np.full(6, 1e-4)],
        observable=np.r_[np.zeros(6, bool), np.ones(6, bool)],
        verdict=np.r_[np.full(6, 3), np.zeros(6)].astype(np.uint8),
        overall_verdict=3, information_rank=9, condition_number=1e3, samples_used=4321, samples_rejected=7,
        duration_s=60.0, summary='misalignments need a second mounting')


def write_cell_bag(path: Path, ts, *, seed: int = 7, imu_count: int = 300, version: int = 9,
                   chunk_size_bytes: int = 4096, storage: str = 'mcap', period_ns: int = 5_000_000):
    """A bag like a short run: Imu at 200 Hz, ErrorState every 10th sample, one latched result at the end.

    Returns {topic: [(timestamp_ns, cdr bytes, message)]} in write order.
    """
    rng = np.random.default_rng(seed)
    written = {'/cell/imu/data_raw': [], '/cell/error_state': [], '/cell/calibration_result': []}
    with BagWriter(path, version=version, storage=storage, chunk_size_bytes=chunk_size_bytes) as writer:
        writer.add_topic('/cell/imu/data_raw', IMU, offered_qos=[SENSOR_DATA])
        writer.add_topic('/cell/error_state', ERROR_STATE, offered_qos=[{'reliability': 'reliable', 'depth': 10}])
        writer.add_topic('/cell/calibration_result', RESULT, offered_qos=[LATCHED])
        for i in range(imu_count):
            t = T0_NS + i * period_ns
            for topic, make, msgtype, due in (('/cell/imu/data_raw', make_imu, IMU, True),
                                              ('/cell/error_state', make_error_state, ERROR_STATE, i % 10 == 9)):
                if due:
                    msg = make(ts, t, rng)
                    data = bytes(ts.serialize_cdr(msg, msgtype))
                    writer.write(topic, t, data)
                    written[topic].append((t, data, msg))
        t = T0_NS + imu_count * period_ns
        msg = make_result(ts, t, rng)
        data = bytes(ts.serialize_cdr(msg, RESULT))
        writer.write('/cell/calibration_result', t, data)
        written['/cell/calibration_result'].append((t, data, msg))
    return written


def tree_hash(path: Path) -> str:
    """sha256 over the names and contents of a file or of every file in a folder."""
    digest = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob('*') if p.is_file())
    for f in files:
        digest.update(str(f.relative_to(path.parent)).encode())
        digest.update(f.read_bytes())
    return digest.hexdigest()


def copy_prefix(src: Path, dst: Path, size: int) -> Path:
    dst.parent.mkdir(parents=True, exist_ok=True)
    with src.open('rb') as fin, dst.open('wb') as fout:
        fout.write(fin.read(size))
    return dst


def copy_tree(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


@dataclass(frozen=True)
class ChunkSpan:
    """Where one chunk of an MCAP file is: its index in file order, record offset, records and their CRC."""

    index: int
    offset: int            # the chunk record's first byte (its opcode)
    records_start: int     # the first byte of its (uncompressed) records field
    records_length: int
    crc: int               # uncompressed_crc as written
    compression: str


def chunk_spans(mcap: Path) -> list[ChunkSpan]:
    """Every chunk of ``mcap`` (from its summary), in file order."""
    with mcap.open('rb') as stream:
        indexes = sorted(make_reader(stream).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
        spans = []
        for k, c in enumerate(indexes):
            stream.seek(c.chunk_start_offset + 9 + 24)
            (crc,) = struct.unpack('<I', stream.read(4))
            start = c.chunk_start_offset + 9 + 28 + 4 + len(c.compression) + 8
            spans.append(ChunkSpan(k, c.chunk_start_offset, start, c.compressed_size, crc, c.compression))
    return spans


def message_spans(mcap: Path, span: ChunkSpan, channel_id: int) -> list[tuple[int, int]]:
    """(file offset, length) of the data of each message of ``channel_id`` in an uncompressed chunk."""
    assert span.compression == '', 'only uncompressed chunks (what BagWriter writes)'
    with mcap.open('rb') as stream:
        stream.seek(span.records_start)
        records = stream.read(span.records_length)
    out, pos = [], 0
    while pos < len(records):
        opcode, length = struct.unpack_from('<BQ', records, pos)
        if opcode == 0x05 and struct.unpack_from('<H', records, pos + 9)[0] == channel_id:
            out.append((span.records_start + pos + 31, length - 22))
        pos += 9 + length
    return out


def channel_id(mcap: Path, topic: str) -> int:
    with mcap.open('rb') as stream:
        (found,) = [c.id for c in make_reader(stream).get_summary().channels.values() if c.topic == topic]
    return found


@dataclass(frozen=True)
class Corruption:
    chunk: ChunkSpan
    at: int                # file offset of the first overwritten byte
    computed_crc: int      # CRC-32 of the chunk's records after the damage


def corrupt_chunk(mcap: Path, *, seed: int, topic: str, n_bytes: int = 64, chunks: range | None = None) -> Corruption:
    """Overwrite ``n_bytes`` random bytes (seeded) inside the data of one message of ``topic``, in place.

    The chunk (among ``chunks``, indices in file order; default all) and the message are picked at
    random among those holding ``topic``; the record framing stays intact, so a reader that does
    not check CRCs reads the damaged bytes as data. ``mcap`` must be whole (its summary is read).
    """
    rng = np.random.default_rng(seed)
    cid = channel_id(mcap, topic)
    candidates = [(span, m) for span in chunk_spans(mcap) if chunks is None or span.index in chunks
                  for m in message_spans(mcap, span, cid) if m[1] >= n_bytes]
    span, (start, length) = candidates[int(rng.integers(len(candidates)))]
    at = start + int(rng.integers(length - n_bytes + 1))
    damage = rng.bytes(n_bytes)
    with mcap.open('r+b') as stream:
        stream.seek(at)
        assert stream.read(n_bytes) != damage
        stream.seek(at)
        stream.write(damage)
        stream.seek(span.records_start)
        computed = zlib.crc32(stream.read(span.records_length))
    return Corruption(span, at, computed)


class Lines:
    """Lines of a child's stdout, read on a thread so a test can wait with a timeout."""

    def __init__(self, stream):
        self._queue: queue.Queue[str | None] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._pump, args=(stream,), daemon=True).start()

    def _pump(self, stream):
        for raw in iter(stream.readline, b''):
            self._queue.put(raw.decode(errors='replace').rstrip('\n'))
        self._queue.put(None)

    def wait_for(self, predicate, timeout_s: float) -> str | None:
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self._queue.get(timeout=left)
            except queue.Empty:
                return None
            if line is None:
                return None
            self.seen.append(line)
            if predicate(line):
                return line
        return None

    def drain(self, timeout_s: float = 2.0) -> list[str]:
        """Everything still to come, up to end of stream (the child has exited)."""
        self.wait_for(lambda _: False, timeout_s)
        return self.seen


def strip_crcs(mcap: Path) -> None:
    """Zero every CRC of ``mcap`` in place (chunks, DataEnd, Footer): a bag as writers before the CRCs wrote it."""
    spans = chunk_spans(mcap)
    with mcap.open('r+b') as stream:
        for span in spans:
            stream.seek(span.offset + 9 + 24)
            stream.write(b'\0\0\0\0')
        size = stream.seek(0, 2)
        footer = size - 8 - (9 + 20)            # Footer record (opcode 0x02, 20 bytes), then the magic
        stream.seek(footer)
        opcode, _, summary_start = struct.unpack('<BQQ', stream.read(17))
        assert opcode == 0x02
        stream.seek(footer + 9 + 16)            # summary_crc
        stream.write(b'\0\0\0\0')
        if summary_start:
            data_end = summary_start - (9 + 4)  # DataEnd (opcode 0x0F, 4 bytes) ends the data section
            stream.seek(data_end)
            assert stream.read(1) == b'\x0f'
            stream.seek(data_end + 9)
            stream.write(b'\0\0\0\0')
