"""Make a bag whose recorder died (SIGKILL, power loss) readable again, into a NEW bag.

Such a bag has no metadata.yaml and its MCAP file no summary or footer; its
last chunk may be cut. The scanner below walks the file record by record and
trusts a record only when all of its declared length is present (the ``mcap``
package's stream reader returns short reads silently, so it would hand over a
cut last message as if whole). A chunk cut mid-way still gives up the
messages it completely holds when it is uncompressed, which is how the cell
writes them. Schemas, channels and messages go to a new bag (own folder,
metadata.yaml, offered QoS and message definitions as recorded); the input is
only ever opened for reading.

CRCs: every whole chunk is checked against its CRC-32 before its messages are
used; a chunk whose CRC does not match is left out and reported as corrupt
(index, byte offset, both CRCs), as is one that does not parse. The report
says how many chunks were verified and how many carry no CRC (0: written
before the cell wrote CRCs, not verified), and that the messages salvaged
from a cut chunk are not verified (its CRC covers the whole chunk). The new
bag is written by BagWriter, so with chunk, data-section and summary CRCs
over what it holds: they certify the copy from here on, not the input.

Usage: python -m calib_rig.bag.recover BAG_DIR_OR_MCAP [--out DIR] [--bag-version 8|9]
"""

from __future__ import annotations

import argparse
import shutil
import struct
import sys
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Message, Schema
from rosbags.rosbag2 import ReaderError
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys.store import Typestore

from calib_rig.bag.errors import BagError, BagExistsError, UnrecoverableBagError
from calib_rig.bag.integrity import MCAP_MAGIC
from calib_rig.bag.qos import QosProfile
from calib_rig.bag.reader import schema_type_hash
from calib_rig.bag.typestore import cell_typestore
from calib_rig.bag.writer import DEFAULT_CHUNK_SIZE_BYTES, BagWriter

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL = 0x01, 0x02, 0x03, 0x04
OP_MESSAGE, OP_CHUNK, OP_DATA_END = 0x05, 0x06, 0x0F
_RECORD = struct.Struct('<BQ')  # opcode, body length
_CHUNK_HEAD = struct.Struct('<QQQI')  # message_start_time, message_end_time, uncompressed_size, uncompressed_crc
_MAX_PARTIAL_BYTES = 64 * 2**20


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == 'lz4':
        import lz4.frame
        decompressed: bytes = lz4.frame.decompress(data)   # lz4 ships no type information
        return decompressed
    raise ValueError(f'unsupported chunk compression {compression!r}')


@dataclass
class LostChunk:
    """A chunk the scan could not (fully) use: cut by the end of the file or corrupt."""

    offset: int
    start_ns: int | None
    end_ns: int | None
    salvaged: int
    reason: str


@dataclass
class McapScan:
    """What a tolerant pass over one MCAP file found, filled in while iterating :meth:`records`."""

    path: Path
    size: int = 0
    intact_end: int = 0  # byte offset just past the last record used
    complete: bool = False  # the data section ended properly (DataEnd or Footer seen)
    tail: str = ''  # what ended the scan early, for the report
    lost_chunks: list[LostChunk] = field(default_factory=list)
    chunks: int = 0  # chunk records met (whole or cut), in file order
    verified_chunks: int = 0  # whole chunks whose CRC matched
    unverified_chunks: int = 0  # whole chunks written with CRC 0, used unverified

    def records(self) -> Iterator[Schema | Channel | Message]:
        try:
            stream = self.path.open('rb')
        except OSError as exc:
            raise UnrecoverableBagError(f'{self.path}: cannot read ({exc.strerror})') from exc
        with stream:
            self.size = stream.seek(0, 2)
            stream.seek(0)
            magic = stream.read(len(MCAP_MAGIC))
            if self.size == 0:
                raise UnrecoverableBagError(f'{self.path}: empty file, nothing to recover')
            if magic != MCAP_MAGIC[:len(magic)] or len(magic) < len(MCAP_MAGIC):
                raise UnrecoverableBagError(f'{self.path}: not an MCAP file (bad magic), nothing to recover')
            pos = self.intact_end = len(MCAP_MAGIC)
            while True:
                head = stream.read(_RECORD.size)
                if not head:
                    self.tail = f'the file ends after byte {pos} without a footer'
                    return
                if len(head) < _RECORD.size:
                    self.tail = f'a record header cut at byte {pos}'
                    return
                opcode, length = _RECORD.unpack(head)
                available = self.size - pos - _RECORD.size
                if length > available:
                    if opcode == OP_CHUNK:  # a cut chunk is at most one chunk long; a bogus length is capped
                        yield from self._partial_chunk(pos, stream.read(min(available, _MAX_PARTIAL_BYTES)))
                    self.tail = (f'a record (opcode 0x{opcode:02x}, {length} bytes) cut at byte {self.size}, '
                                 f'{available} of its bytes present')
                    return
                body = stream.read(length)
                if opcode == OP_CHUNK:
                    yield from self._chunk(pos, body)
                elif opcode in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
                    record = self._parse(opcode, body)
                    if record is None:
                        self.tail = f'a corrupt record (opcode 0x{opcode:02x}) at byte {pos}'
                        return
                    yield record
                pos += _RECORD.size + length
                self.intact_end = pos
                if opcode in (OP_DATA_END, OP_FOOTER):  # the summary after DataEnd repeats schemas/channels
                    self.complete = True
                    return

    @staticmethod
    def _parse(opcode: int, body: bytes) -> Schema | Channel | Message | None:
        stream = ReadDataStream(BytesIO(body))
        record: Schema | Channel | Message   # mcap's read() methods are unannotated: they build these
        try:
            if opcode == OP_SCHEMA:
                record = Schema.read(stream)
            elif opcode == OP_CHANNEL:
                record = Channel.read(stream)
            else:
                record = Message.read(stream, len(body))
            return record
        except Exception:  # struct, decode and mcap's EndOfFile errors: the record is corrupt
            return None

    def _inner(self, data: bytes) -> Iterator[Schema | Channel | Message]:
        """Records inside a chunk's (decompressed) data, up to the first one not wholly present."""
        p = 0
        self._salvaged = 0
        self._last_ns = None
        while p + _RECORD.size <= len(data):
            opcode, length = _RECORD.unpack_from(data, p)
            if p + _RECORD.size + length > len(data):
                return
            if opcode in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
                record = self._parse(opcode, data[p + _RECORD.size:p + _RECORD.size + length])
                if record is None:
                    return
                if isinstance(record, Message):
                    self._salvaged += 1
                    self._last_ns = record.log_time
                yield record
            p += _RECORD.size + length

    def _chunk(self, offset: int, body: bytes) -> Iterator[Schema | Channel | Message]:
        index = self.chunks
        self.chunks += 1
        try:
            start_ns, end_ns, size, crc = _CHUNK_HEAD.unpack_from(body, 0)
            (name_len,) = struct.unpack_from('<I', body, _CHUNK_HEAD.size)
            compression = body[32:32 + name_len].decode()
            (records_len,) = struct.unpack_from('<Q', body, 32 + name_len)
            records = body[40 + name_len:40 + name_len + records_len]
            data = _decompress(records, compression, size)
            if len(data) != size:
                raise ValueError(f'{len(data)} bytes of records, the chunk says {size}')
            computed = zlib.crc32(data) if crc else 0
            if computed != crc:
                raise ValueError(f'CRC-32 of its records 0x{computed:08x}, written with 0x{crc:08x}')
        except Exception as exc:  # struct, decode, decompressor errors, a CRC mismatch: the chunk is corrupt
            first_ns, last_ns = struct.unpack_from('<QQ', body) if len(body) >= 16 else (None, None)
            self.lost_chunks.append(LostChunk(offset, first_ns, last_ns, 0, f'corrupt chunk {index} ({exc})'))
            return
        if crc:
            self.verified_chunks += 1
        else:
            self.unverified_chunks += 1
        yield from self._inner(data)

    def _partial_chunk(self, offset: int, body: bytes) -> Iterator[Schema | Channel | Message]:
        index = self.chunks
        self.chunks += 1
        start_ns, end_ns = struct.unpack_from('<QQ', body) if len(body) >= 16 else (None, None)
        lost = LostChunk(offset, start_ns, end_ns, 0, f'chunk {index} cut by the end of the file')
        self.lost_chunks.append(lost)
        if len(body) < 32:
            return
        (name_len,) = struct.unpack_from('<I', body, _CHUNK_HEAD.size)
        if name_len:
            lost.reason += ' (compressed: nothing of it salvageable)'
            return
        if len(body) < 40:
            return
        yield from self._inner(body[40 + name_len:])
        lost.salvaged = self._salvaged
        if self._salvaged:
            lost.reason += ' (what is salvaged of it is not verified: its CRC covers the whole chunk)'
        if self._last_ns is not None:
            lost.start_ns = self._last_ns


@dataclass
class TopicRecovery:
    topic: str
    msgtype: str
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None


@dataclass
class RecoveryReport:
    source: Path
    output: Path
    topics: dict[str, TopicRecovery]
    scan: McapScan
    skipped: list[str]

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    @property
    def start_ns(self) -> int | None:
        firsts = [t.first_ns for t in self.topics.values() if t.first_ns is not None]
        return min(firsts) if firsts else None

    @property
    def end_ns(self) -> int | None:
        lasts = [t.last_ns for t in self.topics.values() if t.last_ns is not None]
        return max(lasts) if lasts else None

    @property
    def lost_bytes(self) -> int:
        return self.scan.size - self.scan.intact_end

    def lines(self) -> list[str]:
        def s(ns: int | None) -> str:
            return '?' if ns is None else f'{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}'
        out = [f'recovered {self.message_count} messages on {len(self.topics)} topics from {self.scan.path} '
               f'into {self.output}',
               f'time span: {s(self.start_ns)} .. {s(self.end_ns)} s '
               f'({((self.end_ns or 0) - (self.start_ns or 0)) / 1e9:.3f} s)']
        for t in self.topics.values():
            out.append(f'  {t.topic}  {t.msgtype}  {t.count} messages  {s(t.first_ns)} .. {s(t.last_ns)} s')
        scan = self.scan
        crcs = f'CRC-32 checked: {scan.verified_chunks} of {scan.chunks} chunks verified'
        if scan.unverified_chunks:
            crcs += f', {scan.unverified_chunks} written without a CRC (0) used unverified'
        out.append(crcs + '; the new bag is written with chunk, data-section and summary CRCs')
        if self.scan.complete:
            out.append('lost: nothing (the data section of the file is complete)' if not self.scan.lost_chunks
                       else 'lost at the tail: nothing (the data section of the file is complete); inside it:')
        else:
            out.append(f'lost at the tail: {self.lost_bytes} bytes after byte {self.scan.intact_end}: {self.scan.tail}')
        for chunk in self.scan.lost_chunks:
            span = (f'its messages after {s(chunk.start_ns)} up to {s(chunk.end_ns)} s lost' if chunk.salvaged
                    else f'its messages {s(chunk.start_ns)} .. {s(chunk.end_ns)} s lost')
            out.append(f'  {chunk.reason} at byte {chunk.offset}: {chunk.salvaged} of them salvaged, {span}')
        if not self.scan.complete:
            out.append('  plus whatever the writer still held in memory (its open chunk: at most chunk_size_bytes '
                       'or flush_period_s of data), which never reached the file')
        out += [f'skipped: {reason}' for reason in self.skipped]
        return out


def find_mcap(source: Path) -> Path:
    if not source.exists():
        raise UnrecoverableBagError(f'{source}: no such file or folder')
    if source.is_file():
        return source
    mcaps = sorted(source.glob('*.mcap'))
    if not mcaps:
        what = 'empty folder' if not any(source.iterdir()) else 'no .mcap file in it'
        raise UnrecoverableBagError(f'{source}: {what}, nothing to recover')
    if len(mcaps) > 1:
        raise UnrecoverableBagError(f'{source}: several .mcap files; give the one to recover')
    return mcaps[0]


def default_output(source: Path) -> Path:
    base = source if source.is_dir() else source.with_suffix('')
    return base.with_name(base.name + '_recovered')


def recover_bag(source: Path | str, out: Path | str | None = None, *, version: int = 9,
                typestore: Typestore | None = None, chunk_size_bytes: int | None = None) -> RecoveryReport:
    """Rebuild ``source`` (a bag folder or an .mcap file) into the new bag folder ``out``."""
    source = Path(source)
    mcap = find_mcap(source)
    out = default_output(source) if out is None else Path(out)
    if out.exists():
        raise BagExistsError(f'{out}: exists already; give a new output folder (--out)')
    if source.is_dir() and source.resolve() in (out.resolve(), *out.resolve().parents):
        raise BagError(f'{out}: the output must not be inside the input bag {source} (it stays untouched)')
    typestore = cell_typestore() if typestore is None else typestore
    scan = McapScan(mcap)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    topics: dict[str, TopicRecovery] = {}
    skipped: list[str] = []
    writer: BagWriter | None = None
    chunk_size = DEFAULT_CHUNK_SIZE_BYTES if chunk_size_bytes is None else chunk_size_bytes

    def add(writer: BagWriter, channel: Channel) -> bool:
        schema = schemas.get(channel.schema_id)
        if schema is None:
            skipped.append(f'{channel.topic}: its schema (id {channel.schema_id}) is not in the file')
            return False
        msgtype, msgdef = schema.name, schema.data.decode(errors='replace')
        type_hash = schema_type_hash(msgdef, msgtype) or (
            typestore.hash_rihs01(msgtype) if msgtype in typestore.fielddefs else None)
        if type_hash is None:
            skipped.append(f'{channel.topic}: its definition of {msgtype} does not parse')
            return False
        try:
            qos = [QosProfile.from_rosbags(q) for q in parse_qos(channel.metadata.get('offered_qos_profiles', ''))]
        except ReaderError:
            qos = []
        writer.add_topic(channel.topic, msgtype, offered_qos=qos, msgdef=msgdef, type_hash=type_hash)
        topics.setdefault(channel.topic, TopicRecovery(channel.topic, msgtype))
        return True

    usable: set[int] = set()
    orphans = 0
    try:
        for record in scan.records():
            if isinstance(record, Schema):
                schemas.setdefault(record.id, record)
            elif isinstance(record, Channel):
                if record.id not in channels:
                    channels[record.id] = record
                    if writer is not None and add(writer, record):
                        usable.add(record.id)
            elif isinstance(record, Message):
                if writer is None:
                    # The output exists only once there is something to put in it.
                    writer = BagWriter(out, version=version, typestore=typestore, chunk_size_bytes=chunk_size)
                    usable = {cid for cid, ch in channels.items() if add(writer, ch)}
                if record.channel_id not in usable:
                    orphans += 1
                    continue
                topic = channels[record.channel_id].topic
                writer.write(topic, record.log_time, record.data)
                t = topics[topic]
                t.count += 1
                t.first_ns = record.log_time if t.first_ns is None else min(t.first_ns, record.log_time)
                t.last_ns = record.log_time if t.last_ns is None else max(t.last_ns, record.log_time)
    finally:
        if writer is not None:
            writer.close()
    if orphans:
        skipped.append(f'{orphans} messages of channels without a usable channel/schema record')
    if writer is None or not any(t.count for t in topics.values()):
        if writer is not None:
            shutil.rmtree(out)  # the empty bag this call created, nothing of the input
        detail = scan.tail or 'no message records'
        raise UnrecoverableBagError(f'{mcap}: no intact message in it ({detail}), nothing to recover')
    return RecoveryReport(source=source, output=out, topics=topics, scan=scan, skipped=skipped)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='python -m calib_rig.bag.recover', description=__doc__.split('\n')[0])
    parser.add_argument('bag', type=Path, help='bag folder or .mcap file whose writer died')
    parser.add_argument('--out', type=Path, default=None, help='new bag folder (default: BAG_recovered)')
    parser.add_argument('--bag-version', type=int, choices=(8, 9), default=9, help='rosbag2 metadata version')
    args = parser.parse_args(argv)
    try:
        report = recover_bag(args.bag, args.out, version=args.bag_version)
    except BagError as exc:
        print(f'recover: {exc}', file=sys.stderr)
        return 1
    print('\n'.join(report.lines()))
    return 0


if __name__ == '__main__':
    sys.exit(main())
