"""Read the cell's bags: a rosbag2 folder, or a bare .mcap / .db3 file; never modifies the input.

Every problem with the input is one line of :class:`BagError` that names the
file: not a bag, an empty folder, a truncated MCAP (its writer died: recover
it), a bag without the topics the caller needs, a topic whose type the
typestore does not know or knows with another definition than the bag was
recorded with.

Integrity: every MCAP chunk read is checked against its CRC-32 when it has
one (calib_rig.bag.integrity; BagWriter writes them), whichever path reads it
(``records``' own chunk scan, or rosbags for ``messages``/``raw_messages``). A
mismatch is :class:`~calib_rig.bag.errors.CorruptBagError`: one line naming
the file, the chunk's index (file order, from 0) and byte offset, and both
CRCs. A chunk written with CRC 0 (bags from before the cell wrote CRCs) reads
unverified; :meth:`BagReader.verify_crcs` checks a whole bag and says what it
could not verify.

Topic names: an absolute name matches exactly; a relative one (``imu/data_raw``)
matches the one recorded topic that ends with it, so a bag recorded under
``/cell_07`` serves callers that use the cell's relative names.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from operator import itemgetter
from pathlib import Path
from types import TracebackType
from typing import TypeAlias

from rosbags.interfaces import Connection, ConnectionExtRosbag2
from rosbags.rosbag2 import ReaderError
from rosbags.rosbag2.reader import DirectoryReader
from rosbags.rosbag2.storage_mcap import ChunkInfo, McapReader, decompress
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from calib_rig.bag.errors import (
    BagError,
    CorruptBagError,
    MessageDefinitionError,
    MissingTopicsError,
    NotABagError,
    TruncatedBagError,
)
from calib_rig.bag.integrity import CHUNK_CRC_OFFSET, MCAP_MAGIC, CrcReport, check_mcap, verify_chunk
from calib_rig.bag.qos import QosProfile
from calib_rig.bag.typestore import cell_typestore

_RECORD = struct.Struct('<BQ')       # MCAP record: opcode, body length
_MESSAGE = struct.Struct('<HIQ')     # message record: channel id, sequence, log time (then publish time, data)
_CRC = struct.Struct('<I')
_OP_MESSAGE = 0x05
SQLITE_MAGIC = b'SQLite format 3\x00'
RECOVER_HINT = 'python -m calib_rig.bag.recover'


@dataclass(frozen=True)
class TopicInfo:
    name: str
    msgtype: str
    count: int
    offered_qos: tuple[QosProfile, ...]
    type_hash: str
    msgdef: str


@dataclass(frozen=True)
class RawMessage:
    topic: str
    msgtype: str
    timestamp_ns: int
    data: bytes


@dataclass(frozen=True)
class Message:
    topic: str
    msgtype: str
    timestamp_ns: int
    msg: object


def _one_line(exc: BaseException) -> str:
    return ' '.join(str(exc).split()) or type(exc).__name__


def _mcap_files(path: Path) -> list[Path]:
    return sorted(path.glob('*.mcap')) if path.is_dir() else [path]


def _corrupt_or(path: Path, exc: BaseException, what: str) -> BagError:
    """The error for rosbags' ``exc``: the corrupt chunk, named, if a CRC fails (rosbags' "Chunk checksum
    mismatch." says not which); else ``what`` and rosbags' words. Only on this error path is the file read whole."""
    for mcap in _mcap_files(path):
        try:
            check_mcap(mcap)
        except CorruptBagError as corrupt:
            return corrupt
        except BagError:
            pass
    return BagError(f'{path}: {what} ({_one_line(exc)})')


def check_mcap_file(path: Path, *, bag: Path | None = None) -> None:
    """Raise unless ``path`` starts and ends with the MCAP magic (a writer that died leaves no footer)."""
    try:
        size = path.stat().st_size
        with path.open('rb') as stream:
            head = stream.read(8)
            stream.seek(max(0, size - 8))
            tail = stream.read(8)
    except OSError as exc:
        raise BagError(f'{path}: cannot read ({exc.strerror})') from exc
    if size == 0:
        raise TruncatedBagError(f'{path}: empty MCAP file (its writer died before writing anything)')
    if head != MCAP_MAGIC[:len(head)]:
        raise NotABagError(f'{path}: not an MCAP file (bad magic)')
    if size < 2 * len(MCAP_MAGIC) or tail != MCAP_MAGIC:
        raise TruncatedBagError(f'{path}: truncated MCAP (ends at byte {size} without footer; its writer '
                                f'was killed?): recover it with {RECOVER_HINT} {bag or path}')


_Storage: TypeAlias = DirectoryReader | McapReader | Sqlite3Reader


def _open_storage(path: Path) -> tuple[Path, _Storage]:
    """The rosbags storage reader for a bag folder or file, after our own checks of the input."""
    if not path.exists():
        raise NotABagError(f'{path}: no such file or folder')
    if path.is_dir():
        entries = sorted(path.iterdir())
        if not entries:
            raise NotABagError(f'{path}: empty folder, not a bag')
        mcaps = [p for p in entries if p.suffix == '.mcap']
        for mcap in mcaps:
            check_mcap_file(mcap, bag=path)
        if (path / 'metadata.yaml').is_file():
            return path, DirectoryReader(path)
        if len(mcaps) == 1:  # metadata.yaml lost but the MCAP is whole: it is self-describing
            return mcaps[0], McapReader(mcaps[0])
        if mcaps:
            raise NotABagError(f'{path}: not a bag (several .mcap files and no metadata.yaml)')
        raise NotABagError(f'{path}: not a bag (no metadata.yaml and no .mcap file)')
    try:
        with path.open('rb') as stream:
            head = stream.read(16)
    except OSError as exc:
        raise BagError(f'{path}: cannot read ({exc.strerror})') from exc
    if not head:
        raise NotABagError(f'{path}: empty file, not a bag')
    if head.startswith(MCAP_MAGIC[:min(8, len(head))]):
        check_mcap_file(path)
        return path, McapReader(path)
    if head == SQLITE_MAGIC:
        return path, Sqlite3Reader(path)
    raise NotABagError(f'{path}: not a bag (neither a rosbag2 folder nor an MCAP or sqlite3 file)')


def _storage_file(storage: object) -> Path:
    """The file of one storage of a DirectoryReader (rosbags' ReaderProtocol does not declare ``path``)."""
    assert isinstance(storage, (McapReader, Sqlite3Reader)) and isinstance(storage.path, Path), storage
    return storage.path


def schema_type_hash(msgdef: str, msgtype: str) -> str | None:
    """RIHS01 of the definition embedded in the bag, or None if it does not parse."""
    try:
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(msgdef, msgtype))
        return store.hash_rihs01(msgtype)
    except Exception:  # rosbags raises several parser errors; an unparsable schema is just unverifiable
        return None


class BagReader:
    """An open bag. ``required_topics`` (absolute or relative names) must be in it, with known types."""

    def __init__(self, path: Path | str, *, typestore: Typestore | None = None,
                 required_topics: Iterable[str] = ()) -> None:
        self.path = Path(path)
        self.typestore = cell_typestore() if typestore is None else typestore
        self.file, self._storage = _open_storage(self.path)
        try:
            self._storage.open()
        except (ReaderError, OSError, KeyError, ValueError, TypeError) as exc:
            raise _corrupt_or(self.file, exc, 'cannot read the bag') from exc
        self._open = True
        self._checked: set[str] = set()
        try:
            self._connections: dict[str, list[Connection]] = {}
            for conn in self._storage.connections:
                self._connections.setdefault(conn.topic, []).append(conn)
            self.topics = {name: self._topic_info(name, conns) for name, conns in sorted(self._connections.items())}
            required = list(required_topics)
            missing = [t for t in required if self._match(t) is None]
            if missing:
                raise MissingTopicsError(f'{self.path}: lacks the topics {", ".join(missing)} '
                                         f'(it has: {", ".join(self.topics) or "none"})')
            self.check_types([self.resolve(t) for t in required])
        except BaseException:
            self.close()
            raise

    # -- metadata --------------------------------------------------------------
    @staticmethod
    def _topic_info(name: str, conns: list[Connection]) -> TopicInfo:
        first = conns[0]
        qos = tuple(QosProfile.from_rosbags(q) for c in conns if isinstance(c.ext, ConnectionExtRosbag2)
                    for q in c.ext.offered_qos_profiles)
        return TopicInfo(name=name, msgtype=first.msgtype, count=sum(c.msgcount for c in conns),
                         offered_qos=qos, type_hash=first.digest, msgdef=first.msgdef.data)

    @property
    def message_count(self) -> int:
        return self._storage.metadata.message_count

    @property
    def start_ns(self) -> int:
        """Timestamp of the first message (0 for an empty bag)."""
        return self._storage.metadata.start_time if self.message_count else 0

    @property
    def end_ns(self) -> int:
        """Timestamp of the last message (0 for an empty bag)."""
        return self._storage.metadata.end_time - 1 if self.message_count else 0

    @property
    def duration_ns(self) -> int:
        return self.end_ns - self.start_ns

    @property
    def storage_id(self) -> str:
        files = self.storage_files()
        sqlite = isinstance(self._storage, Sqlite3Reader) or (files and files[0].suffix == '.db3')
        return 'sqlite3' if sqlite else 'mcap'

    @property
    def ros_distro(self) -> str | None:
        return self._storage.metadata.ros_distro

    @property
    def _where(self) -> Path:
        """The file to name in an error: the storage file when there is one."""
        files = self.storage_files()
        return files[0] if len(files) == 1 else self.path

    @property
    def where(self) -> Path:
        """The file to name in a message about this bag (read-only): the storage file when there is one."""
        return self._where

    def storage_files(self) -> list[Path]:
        if isinstance(self._storage, DirectoryReader):
            return [_storage_file(s) for s in self._storage.storages]
        return [self.file]

    def _match(self, name: str) -> str | None:
        if name in self.topics:
            return name
        if name.startswith('/'):
            return None
        found = [t for t in self.topics if t.endswith('/' + name)]
        if len(found) > 1:
            raise BagError(f'{self.path}: topic name {name} is ambiguous ({", ".join(found)}): give it absolute')
        return found[0] if found else None

    def resolve(self, name: str) -> str:
        """The recorded (absolute) topic name for ``name``."""
        found = self._match(name)
        if found is None:
            raise MissingTopicsError(f'{self.path}: has no topic {name} (it has: {", ".join(self.topics) or "none"})')
        return found

    def check_types(self, topics: Iterable[str]) -> None:
        """Raise unless the typestore can deserialize these topics as they were recorded."""
        for topic in topics:
            if topic in self._checked:
                continue
            info = self.topics[topic]
            if info.msgtype not in self.typestore.fielddefs:
                raise MessageDefinitionError(
                    f'{self._where}: topic {topic} has type {info.msgtype}, unknown to the typestore: '
                    'the message definitions (msg_defs/msg) changed or are missing')
            recorded = info.type_hash or (schema_type_hash(info.msgdef, info.msgtype) if info.msgdef else None)
            current = self.typestore.hash_rihs01(info.msgtype)
            if recorded and recorded != current:
                raise MessageDefinitionError(
                    f'{self._where}: topic {topic} was recorded with another definition of {info.msgtype} '
                    f'({recorded} vs {current} now): the message definitions changed since')
            self._checked.add(topic)

    # -- messages --------------------------------------------------------------
    def _selected(self, topics: Iterable[str] | None) -> list[str]:
        if topics is None:
            return list(self.topics)
        if isinstance(topics, str):
            topics = [topics]
        return [self.resolve(t) for t in topics]

    def raw_messages(self, topics: Iterable[str] | None = None, *, start_ns: int | None = None,
                     stop_ns: int | None = None) -> Iterator[RawMessage]:
        """(topic, msgtype, timestamp_ns, CDR bytes) in time order; ``stop_ns`` exclusive.

        Unknown topic names raise here, not on the first ``next()``.
        """
        connections = [c for t in self._selected(topics) for c in self._connections[t]]
        return self._raw(connections, start_ns, stop_ns)

    def _raw(self, connections: list[Connection], start_ns: int | None, stop_ns: int | None) -> Iterator[RawMessage]:
        if not connections:
            return
        try:
            for conn, timestamp, data in self._storage.messages(connections, start_ns, stop_ns):
                yield RawMessage(conn.topic, conn.msgtype, timestamp, bytes(data))
        except (ReaderError, OSError, ValueError) as exc:
            raise _corrupt_or(self._where, exc, 'cannot read messages') from exc

    def verify_crcs(self) -> list[CrcReport]:
        """Check every CRC of the bag's MCAP files (reads them whole); a mismatch raises CorruptBagError.

        Empty for sqlite3 storage, which has no CRCs.
        """
        return [check_mcap(f) for f in self.storage_files()] if self.storage_id == 'mcap' else []

    def records(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, bytes]]:
        """(topic, timestamp_ns, CDR bytes) of every message of ``topics``, in the order raw_messages gives.

        The same sequence as raw_messages, as plain tuples, for a long replay: where the
        bag is one indexed MCAP file whose chunks do not overlap in time (what BagWriter
        writes), its chunks (found by rosbags' index) are scanned here, without rosbags'
        per-message objects and heap merge, ~3x faster; any other bag goes through rosbags.
        Within a chunk messages go by log time, ties in file order, as rosbags sorts them.
        """
        connections = [c for t in self._selected(topics) for c in self._connections[t]]
        if not connections:
            return iter(())
        scan = self._chunk_scan(connections)
        if scan is None:
            return ((raw.topic, raw.timestamp_ns, raw.data) for raw in self._raw(connections, None, None))
        return scan

    def _chunk_scan(self, connections: list[Connection]) -> Iterator[tuple[str, int, bytes]] | None:
        storage: object = self._storage   # the bag's reader, then the one file's inside a folder's
        if isinstance(storage, DirectoryReader):
            if len(storage.storages) != 1 or storage.metadata.compression_mode == 'message':
                return None
            storage = storage.storages[0]
        if not isinstance(storage, McapReader) or not storage.chunks or storage.bio is None:
            return None
        chunks = storage.chunks
        if any(a.message_end_time > b.message_start_time or a.chunk_start_offset >= b.chunk_start_offset
               for a, b in zip(chunks, chunks[1:])):
            return None   # overlapping chunks need rosbags' merge
        wanted = {(c.topic, c.msgtype) for c in connections}
        channels = {c.id: c.topic for c in storage.connections if (c.topic, c.msgtype) in wanted}
        return self._scan_chunks(storage, [k for k in chunks if any(k.channel_count.get(i) for i in channels)],
                                 channels)

    def _scan_chunks(self, storage: McapReader, chunks: list[ChunkInfo],
                     channels: dict[int, str]) -> Iterator[tuple[str, int, bytes]]:
        bio = storage.bio
        assert bio is not None, 'an open McapReader (_chunk_scan checked)'
        file = _storage_file(storage)
        index = {offset: k for k, offset in enumerate(sorted(c.chunk_start_offset for c in storage.chunks))}
        record, message, by_time = _RECORD.unpack_from, _MESSAGE.unpack_from, itemgetter(1)
        try:
            for chunk in chunks:
                # Chunk record body: start, end, uncompressed size (3 x u64), crc (u32), compression, records.
                bio.seek(chunk.chunk_start_offset + CHUNK_CRC_OFFSET)
                (crc,) = _CRC.unpack(bio.read(4))
                bio.seek(chunk.chunk_start_offset + 9 + 40 + len(chunk.compression))
                data = decompress(bio.read(chunk.compressed_size), chunk.compression, chunk.uncompressed_size, 0)
                verify_chunk(file, index[chunk.chunk_start_offset], chunk.chunk_start_offset, crc, data)
                found, pos, end = [], 0, len(data)
                while pos < end:
                    opcode, length = record(data, pos)
                    if opcode == _OP_MESSAGE:
                        channel, _, log_time = message(data, pos + 9)
                        topic = channels.get(channel)
                        if topic is not None:
                            found.append((topic, log_time, data[pos + 31:pos + 9 + length]))
                    pos += 9 + length
                found.sort(key=by_time)   # stable: ties keep the file's order, as rosbags' sort does
                yield from found
        except (ReaderError, OSError, ValueError, struct.error) as exc:
            raise BagError(f'{self._where}: cannot read messages ({_one_line(exc)})') from exc

    def messages(self, topics: Iterable[str] | None = None, *, start_ns: int | None = None,
                 stop_ns: int | None = None) -> Iterator[Message]:
        """Deserialized messages (rosbags dataclasses) in time order; type problems raise here."""
        selected = self._selected(topics)
        self.check_types(selected)
        return self._deserialized(self.raw_messages(selected, start_ns=start_ns, stop_ns=stop_ns))

    def _deserialized(self, raws: Iterator[RawMessage]) -> Iterator[Message]:
        deserialize = self.typestore.deserialize_cdr
        for raw in raws:
            try:
                msg = deserialize(raw.data, raw.msgtype)
            except Exception as exc:  # rosbags' deserializer raises plain struct/index errors
                raise BagError(f'{self._where}: message of {raw.topic} at {raw.timestamp_ns} ns does not '
                               f'deserialize as {raw.msgtype} ({_one_line(exc)})') from exc
            yield Message(raw.topic, raw.msgtype, raw.timestamp_ns, msg)

    # -- lifetime --------------------------------------------------------------
    def close(self) -> None:
        if getattr(self, '_open', False):
            self._open = False
            try:
                self._storage.close()
            except Exception:  # closing a half-opened rosbags storage can trip its asserts
                pass

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def open_bag(path: Path | str, *, typestore: Typestore | None = None,
             required_topics: Sequence[str] = ()) -> BagReader:
    return BagReader(path, typestore=typestore, required_topics=required_topics)


def read_messages(path: Path | str, topics: Iterable[str] | None = None, *,
                  typestore: Typestore | None = None) -> Iterator[Message]:
    """Deserialized messages of ``topics`` (all if None), time-ordered; the topics are required."""
    topics = None if topics is None else [topics] if isinstance(topics, str) else list(topics)
    with BagReader(path, typestore=typestore, required_topics=topics or ()) as bag:
        yield from bag.messages(topics)


def read_raw_messages(path: Path | str, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
    topics = None if topics is None else [topics] if isinstance(topics, str) else list(topics)
    with BagReader(path, required_topics=()) as bag:
        yield from bag.raw_messages(topics)
