"""Write the cell's bags: rosbag2 layout (metadata.yaml + one MCAP file), every MCAP CRC written.

Who writes what
---------------
rosbags' ``Writer`` keeps the rosbag2 side: the folder, the connections, the
offered QoS as rosbag2 serializes them, metadata.yaml (version 8 or 9). Its
MCAP storage (``rosbags.rosbag2.storage_mcap.McapWriter``, rosbags 0.11)
writes 0 into every CRC field the MCAP spec has: each Chunk's
``uncompressed_crc``, DataEnd's ``data_section_crc`` and the Footer's
``summary_crc`` ("0: not computed"), and it has no option to compute them.
So a bag damaged after it was written (a bad disk block, a copy over a flaky
network share) read back as good data.

Patching rosbags' output (seeking back into each written chunk, or
subclassing its ``close_chunk``/``close`` and copying their bodies) would
tie us to its internals. Instead this module plugs its own MCAP storage,
:class:`McapStorage`, into rosbags' ``Writer`` through the table rosbags
itself chooses storages from (``Writer.STORAGE_PLUGINS``), and that storage
writes the file with the reference implementation's writer, the ``mcap``
package's ``mcap.writer.Writer`` (``enable_crcs``, ``enable_data_crcs``):

- every Chunk carries the CRC-32 (zlib.crc32) of its uncompressed records,
- DataEnd carries the CRC-32 of every byte of the file before it (the magic,
  the header, the chunks and their message indexes, the metadata record),
- the Footer carries the CRC-32 of the summary section and the Footer's own
  fields up to ``summary_offset_start``.

The file is the one rosbags wrote otherwise: profile ``ros2``, schemas
``ros2msg`` with the definitions as given, channels with
``offered_qos_profiles`` in their metadata, uncompressed chunks, the
``rosbag2`` metadata record (``serialized_metadata``), and a summary with
schemas, channels, chunk indexes, statistics and summary offsets; rosbags,
the ``mcap`` package and ``ros2 bag`` read it. Our reader (reader.py) checks
every non-zero chunk CRC it reads; ``python -m calib_rig.bag.info`` checks
all three and says "not verified" for a bag written before (CRC 0).
sqlite3 storage stays rosbags' own (no CRCs in that format). The price: the
``mcap`` writer takes ~16 µs a message where rosbags' took ~10 µs (one core,
Imu messages): at the cell's ~3000 messages/s (819 Hz) about 2 % more of a
core for the recorder.

What a crash can lose
---------------------
The open chunk is in memory until it is closed, so a recorder killed by
SIGKILL or a power cut loses exactly the open chunk. This writer closes it,
whichever comes first, when

- ``chunk_size_bytes``: the open chunk holds that many bytes (MCAP records:
  payload + 31 bytes of record header per message), and
- ``flush_period_s``: the chunk's first message is that old (monotonic clock,
  checked on every write and by :meth:`BagWriter.flush_if_due`, which the
  recorder calls from a timer so an idle topic is bounded too),

then hands the chunk to the OS (``flush``) and, with ``fsync=True``, to the
disk (``os.fsync``), so a power cut keeps it as well as a kill does. A chunk
reaches the file with its CRC, so what a crash keeps is checkable too (the
recovery checks it).

Bound: lost data ≤ min(chunk_size_bytes / R, flush_period_s) seconds (plus
one sample interval, as the check runs on a write), R the recorded byte rate;
when the data stops, the recorder's timer (every flush_period_s / 2) flushes
the tail within 1.5 flush_period_s. The cell at the IMU's 819 Hz: imu/data_raw (Imu, 324 B
CDR + 31 B record) + the reference acceleration (Imu, 355 B) + the encoder's
TableState (68 + 31 B) ≈ 809 B per sample ≈ 0.66 MB/s, plus ErrorState (1504 +
31 B) and MotorState (105 + 31 B) at their own rates. With the defaults
(256 KiB, 1 s): 262144 / 0.66e6 ≈ 0.4 s at 819 Hz; at 200 Hz (≈ 0.16 MB/s)
the size alone would allow 1.6 s, so the 1 s period bounds it. If the
estimator publishes ErrorState at the IMU rate (+1.26 MB/s) the bound drops
to ≈ 0.14 s. A chunk never exceeds 1 MiB (``MAX_CHUNK_SIZE_BYTES``, the limit
rosbags had, kept so recovery's bound on a cut chunk holds), so
``chunk_size_bytes`` is capped there. With sqlite3 storage the same two
settings bound an uncommitted transaction instead (``flush`` commits).

A bag whose writer died has no metadata.yaml and no MCAP summary:
``python -m calib_rig.bag.recover`` rebuilds a readable bag from what reached
the file.

Thread safety: every public method takes one lock, so executor callbacks on
several threads may call :meth:`write` concurrently with :meth:`flush_if_due`.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from importlib.metadata import version as package_version
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Literal, Protocol, cast

from mcap.writer import CompressionType, Writer as McapFileWriter
from rosbags.interfaces import Connection, ConnectionExtRosbag2, MessageDefinitionFormat
from rosbags.rosbag2 import CompressionMode, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer
from rosbags.typesys.store import Typestore

from calib_rig.bag.errors import BagError, BagExistsError, MessageDefinitionError
from calib_rig.bag.qos import QosLike, as_profile
from calib_rig.bag.typestore import cell_message_definitions, cell_typestore

if TYPE_CHECKING:
    from rosbags.rosbag2.writer import StorageWriter

DEFAULT_CHUNK_SIZE_BYTES = 256 * 1024
MIN_CHUNK_SIZE_BYTES = 1024
MAX_CHUNK_SIZE_BYTES = 2**20  # the MCAP storage closes a chunk by itself beyond this
DEFAULT_FLUSH_PERIOD_S = 1.0
STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
VERSIONS = (8, 9)
_SEPARATOR = '=' * 80 + '\n'


def message_definition(typestore: Typestore, msgtype: str, originals: Mapping[str, str]) -> str:
    """The ros2msg schema text of a type: its .msg text, then each dependency after a separator.

    rosbags generates a normalized text (comments dropped); for the types we
    own the .msg file itself goes in, as rosbag2 does, so another MCAP reader
    shows the documented definition and its text equals msg_defs/msg/*.msg.
    """
    generated, _ = typestore.generate_msgdef(msgtype, ros_version=2)
    sections = generated.split(_SEPARATOR)
    out = [originals.get(msgtype, sections[0])]
    for section in sections[1:]:
        header, _, body = section.partition('\n')
        pkg, _, name = header.removeprefix('MSG: ').partition('/')
        out.append(f'{header}\n{originals.get(f"{pkg}/msg/{name}", body)}')
    return _SEPARATOR.join(text if text.endswith('\n') else text + '\n' for text in out)


class _McapFile(Protocol):
    """The part of ``mcap.writer.Writer`` used here, typed (the package leaves these methods unannotated)."""

    def start(self, profile: str = '', library: str = '') -> None: ...
    def register_schema(self, name: str, encoding: str, data: bytes) -> int: ...
    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str]) -> int: ...
    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None: ...
    def add_metadata(self, name: str, data: dict[str, str]) -> None: ...
    def flush(self) -> None: ...
    def finish(self) -> None: ...


def _str_bytes(text: str) -> int:
    """Bytes of an MCAP string field: u32 length + UTF-8."""
    return 4 + len(text.encode())


class McapStorage:
    """rosbags' storage-writer protocol (``rosbags.rosbag2.writer.StorageWriter``) on the ``mcap`` package's writer.

    The module docstring says why. rosbags' ``Writer`` calls ``add_msgtype``
    once per type, ``add_connection`` per topic, ``write`` per message and
    ``close`` (with the rosbag2 metadata text) or ``abort``; BagWriter calls
    :meth:`flush_chunk` and reads :attr:`pending_bytes` to bound a crash's loss.
    """

    def __init__(self, path: Path, compression: CompressionMode) -> None:
        if compression != CompressionMode.NONE:
            raise WriterError(f'{path}: compressed MCAP chunks are not supported (the cell writes them plain, '
                              'so a chunk cut by a crash can still be salvaged)')
        self.path = path / f'{path.name}.mcap'
        self.bio = self.path.open('xb')
        self._mcap = cast(_McapFile, McapFileWriter(
            self.bio, chunk_size=MAX_CHUNK_SIZE_BYTES, compression=CompressionType.NONE, enable_crcs=True,
            enable_data_crcs=True))
        self._mcap.start(profile='ros2', library=f'calib_rig (mcap {package_version("mcap")}, '
                                                 f'rosbags {package_version("rosbags")})')
        self._schemas: dict[str, int] = {}
        self._channels: dict[int, int] = {}   # rosbags connection id → MCAP channel id
        self.pending_bytes = 0       # records in the open chunk (what a crash now would lose)
        self.pending_messages = 0

    def add_msgtype(self, connection: Connection) -> None:
        encoding = 'ros2msg' if connection.msgdef.format == MessageDefinitionFormat.MSG else 'ros2idl'
        data = connection.msgdef.data.encode()
        self._schemas[connection.msgtype] = self._mcap.register_schema(
            name=connection.msgtype, encoding=encoding, data=data)
        self.pending_bytes += 9 + 2 + _str_bytes(connection.msgtype) + _str_bytes(encoding) + 4 + len(data)

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        ext = connection.ext
        assert isinstance(ext, ConnectionExtRosbag2), 'a rosbag2 Writer makes rosbag2 connections'
        metadata = {'offered_qos_profiles': offered_qos_profiles}
        self._channels[connection.id] = self._mcap.register_channel(
            topic=connection.topic, message_encoding=ext.serialization_format,
            schema_id=self._schemas[connection.msgtype], metadata=metadata)
        self.pending_bytes += (9 + 2 + 2 + _str_bytes(connection.topic) + _str_bytes(ext.serialization_format)
                               + 4 + sum(_str_bytes(k) + _str_bytes(v) for k, v in metadata.items()))

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        self._mcap.add_message(channel_id=self._channels[connection.id], log_time=timestamp, data=bytes(data),
                               publish_time=timestamp, sequence=0)
        self.pending_bytes += 31 + len(data)
        self.pending_messages += 1

    def flush_chunk(self) -> None:
        """Close the open chunk (with its CRC) and hand it to the OS; a chunk without messages stays open."""
        self._mcap.flush()
        if self.pending_messages:
            self.pending_bytes = self.pending_messages = 0

    def close(self, version: int, metadata: str) -> None:
        """The last chunk, the ``rosbag2`` metadata record, DataEnd (with its CRC), the summary, the footer."""
        self._mcap.flush()
        self._mcap.add_metadata('rosbag2', {'serialized_metadata': metadata})
        self._mcap.finish()
        self.bio.close()

    def abort(self) -> None:
        self.bio.close()


class _Rosbag2Writer(Writer):
    """rosbags' rosbag2 writer with :class:`McapStorage` as its MCAP storage."""

    STORAGE_PLUGINS: Mapping[StoragePlugin, type[StorageWriter]] = {
        StoragePlugin.SQLITE3: Sqlite3Writer, StoragePlugin.MCAP: McapStorage}


class BagWriter:
    """A new bag folder ``path`` with one storage file; topics added, then CDR bytes written.

    ``version`` 9 is Jazzy's metadata layout; 8 is for consumers on older ROS 2
    (Iron), which read offered_qos_profiles as one YAML string.
    """

    def __init__(self, path: Path | str, *, version: int = 9, storage: str = 'mcap',
                 typestore: Typestore | None = None, message_definitions: Mapping[str, str] | None = None,
                 chunk_size_bytes: int = DEFAULT_CHUNK_SIZE_BYTES,
                 flush_period_s: float = DEFAULT_FLUSH_PERIOD_S, fsync: bool = True,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.path = Path(path)
        if version not in VERSIONS:
            raise BagError(f'{self.path}: rosbag2 metadata version {version} not supported (8 or 9)')
        if storage not in STORAGES:
            raise BagError(f'{self.path}: storage {storage!r} not supported ({" or ".join(STORAGES)})')
        if not MIN_CHUNK_SIZE_BYTES <= chunk_size_bytes <= MAX_CHUNK_SIZE_BYTES:
            raise BagError(f'{self.path}: chunk_size_bytes {chunk_size_bytes} outside '
                           f'{MIN_CHUNK_SIZE_BYTES}..{MAX_CHUNK_SIZE_BYTES}')
        if not flush_period_s > 0:
            raise BagError(f'{self.path}: flush_period_s must be > 0, not {flush_period_s}')
        if self.path.exists():
            raise BagExistsError(f'{self.path}: exists already; a bag is never overwritten '
                                 '(choose a new output folder)')
        if typestore is None:
            typestore = cell_typestore()
            message_definitions = cell_message_definitions() if message_definitions is None else message_definitions
        self.typestore = typestore
        self.version = version
        self.storage = storage
        self.chunk_size_bytes = int(chunk_size_bytes)
        self.flush_period_s = float(flush_period_s)
        self._fsync = fsync
        self._clock = clock
        self._originals = dict(message_definitions or {})
        self._lock = threading.Lock()
        self._connections: dict[str, Connection] = {}
        self._counts: dict[str, int] = {}
        self._bytes = 0
        self._on_disk = 0
        self._pending = 0
        self._pending_since: float | None = None
        rosbag2_version: Literal[8, 9] = 8 if version == 8 else 9   # version is in VERSIONS (checked above)
        self._writer = _Rosbag2Writer(self.path, version=rosbag2_version, storage_plugin=STORAGES[storage])
        try:
            self._writer.open()
        except (WriterError, OSError) as exc:
            raise BagError(f'{self.path}: cannot create the bag ({exc})') from exc
        self._sync()  # the MCAP header reaches the file at once: a crashed bag is recognisably MCAP
        assert self._writer.storage is not None, 'an open rosbags Writer has its storage'
        self.storage_path = Path(self._writer.storage.path)

    # -- topics ----------------------------------------------------------------
    def add_topic(self, topic: str, msgtype: str, *, offered_qos: Iterable[QosLike] = (),
                  msgdef: str | None = None, type_hash: str | None = None) -> None:
        """Declare a topic before writing to it.

        ``offered_qos``: the publishers' offered profiles, written to
        metadata.yaml (``offered_qos_profiles``) and the MCAP channel.
        ``msgdef``/``type_hash`` override the typestore (recovery keeps a bag's
        own definitions this way).
        """
        profiles = [as_profile(q).to_rosbags() for q in offered_qos]
        with self._lock:
            self._check_open()
            if topic in self._connections:
                known = self._connections[topic].msgtype
                if known != msgtype:
                    raise BagError(f'{self.path}: topic {topic} already recorded as {known}, not {msgtype}')
                return
            if msgdef is None or type_hash is None:
                if msgtype not in self.typestore.fielddefs:
                    raise MessageDefinitionError(
                        f'{self.path}: type {msgtype} of topic {topic} is unknown to the typestore: '
                        'its message definition is missing (not in msg_defs/msg nor ROS 2 Jazzy)')
                msgdef = message_definition(self.typestore, msgtype, self._originals) if msgdef is None else msgdef
                type_hash = self.typestore.hash_rihs01(msgtype) if type_hash is None else type_hash
            try:
                self._connections[topic] = self._writer.add_connection(
                    topic, msgtype, msgdef=msgdef, rihs01=type_hash, offered_qos_profiles=profiles)
            except WriterError as exc:
                raise BagError(f'{self.path}: cannot add topic {topic} ({exc})') from exc
            self._counts[topic] = 0

    def has_topic(self, topic: str) -> bool:
        with self._lock:
            return topic in self._connections

    # -- messages --------------------------------------------------------------
    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Append one serialized (CDR) message stamped ``timestamp_ns``."""
        with self._lock:
            self._check_open()
            connection = self._connections.get(topic)
            if connection is None:
                raise BagError(f'{self.path}: topic {topic} was not added before writing')
            self._writer.write(connection, int(timestamp_ns), data)
            self._counts[topic] += 1
            self._bytes += len(data)
            self._pending += 1
            now = self._clock()
            if self._pending_since is None:
                self._pending_since = now
            if self._pending_bytes() >= self.chunk_size_bytes or now - self._pending_since >= self.flush_period_s:
                self._flush_locked()

    def flush(self) -> None:
        """Put every written message into the file now (closes the open chunk)."""
        with self._lock:
            if self._writer.storage is not None:
                self._flush_locked()

    def flush_if_due(self) -> bool:
        """Flush if the open chunk's first message is ``flush_period_s`` old; True if it flushed."""
        with self._lock:
            if (self._writer.storage is None or self._pending_since is None
                    or self._clock() - self._pending_since < self.flush_period_s):
                return False
            self._flush_locked()
            return True

    # -- state -----------------------------------------------------------------
    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        with self._lock:
            return dict(self._counts)

    @property
    def message_count(self) -> int:
        with self._lock:
            return sum(self._counts.values())

    @property
    def messages_on_disk(self) -> int:
        """Messages already handed to the file (what a crash now would keep)."""
        with self._lock:
            return self._on_disk

    @property
    def bytes_written(self) -> int:
        """Serialized message bytes written (payload, without MCAP framing)."""
        with self._lock:
            return self._bytes

    @property
    def closed(self) -> bool:
        return self._writer.storage is None

    def close(self) -> None:
        """Write the last chunk, the MCAP summary and metadata.yaml. Idempotent."""
        with self._lock:
            if self._writer.storage is None:
                return
            try:
                self._writer.close()
            except (WriterError, OSError) as exc:
                raise BagError(f'{self.path}: closing the bag failed ({exc})') from exc
            self._on_disk += self._pending
            self._pending = 0
            self._pending_since = None

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        # Close even on an error: what was written is good data, and a bag with metadata reads.
        self.close()

    # -- internals -------------------------------------------------------------
    def _check_open(self) -> None:
        if self._writer.storage is None:
            raise BagError(f'{self.path}: the bag is closed')

    def _pending_bytes(self) -> int:
        storage = self._writer.storage
        return storage.pending_bytes if isinstance(storage, McapStorage) else 0

    def _flush_locked(self) -> None:
        storage = self._writer.storage
        if isinstance(storage, McapStorage):
            storage.flush_chunk()
        elif isinstance(storage, Sqlite3Writer):
            storage.conn.commit()
        self._sync()
        self._on_disk += self._pending
        self._pending = 0
        self._pending_since = None

    def _sync(self) -> None:
        storage = self._writer.storage
        if isinstance(storage, McapStorage):
            storage.bio.flush()
            if self._fsync:
                os.fsync(storage.bio.fileno())
