"""The MCAP spec's CRC-32s, checked: each chunk's, the data section's and the summary's.

The spec (mcap.dev/spec) has three, each 0 when its writer did not compute it:

- Chunk ``uncompressed_crc``: zlib.crc32 of the chunk's uncompressed
  ``records`` field;
- DataEnd ``data_section_crc``: of every byte of the file before the DataEnd
  record (the magic included);
- Footer ``summary_crc``: of every byte from the start of the summary section
  through the Footer's ``summary_offset_start`` field (from the Footer itself
  when there is no summary).

BagWriter writes all three (writer.py). BagReader checks every chunk it reads
with :func:`verify_chunk`; :func:`check_mcap` checks a whole file, all three
kinds, in one pass (``python -m calib_rig.bag.info`` shows its result).
A mismatch is :class:`CorruptBagError`, one line naming the file, the chunk
(its index in file order, 0-based, and the byte offset of its record) and
both CRCs; a 0 is "not verified", never an error: bags written before the
cell wrote CRCs still read.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

from rosbags.rosbag2 import ReaderError
from rosbags.rosbag2.storage_mcap import decompress

from calib_rig.bag.errors import BagError, CorruptBagError, NotABagError, TruncatedBagError

MCAP_MAGIC = b'\x89MCAP0\r\n'
OP_FOOTER, OP_CHUNK, OP_DATA_END = 0x02, 0x06, 0x0F
RECORD = struct.Struct('<BQ')                 # opcode, body length
CHUNK_HEAD = struct.Struct('<QQQI')           # message_start_time, message_end_time, uncompressed_size, crc
FOOTER = struct.Struct('<BQQQI')              # opcode, length, summary_start, summary_offset_start, summary_crc
CHUNK_CRC_OFFSET = RECORD.size + 24           # from a chunk record's first byte to its uncompressed_crc
_FOOTER_AT = FOOTER.size + len(MCAP_MAGIC)    # from the end of the file back to the Footer record


def chunk_crc_error(file: Path, index: int, offset: int, recorded: int, computed: int) -> CorruptBagError:
    return CorruptBagError(
        f'{file}: chunk {index} at byte {offset} is corrupt: its records have CRC-32 0x{computed:08x}, '
        f'the chunk was written with 0x{recorded:08x} (the file changed after it was written; '
        'its messages cannot be trusted)')


def verify_chunk(file: Path, index: int, offset: int, recorded: int, records: bytes) -> bool:
    """True if the chunk's CRC matches, False if it has none (0: not verified); a mismatch raises."""
    if not recorded:
        return False
    computed = zlib.crc32(records)
    if computed != recorded:
        raise chunk_crc_error(file, index, offset, recorded, computed)
    return True


@dataclass(frozen=True)
class CrcReport:
    """What :func:`check_mcap` verified of one MCAP file."""

    file: Path
    chunks: int
    verified_chunks: int          # chunks whose non-zero CRC matched; the others carry 0
    data_section: bool            # DataEnd's CRC matched (False: it is 0, not verified)
    summary: bool                 # the Footer's CRC matched (False: it is 0, not verified)

    @property
    def unverified_chunks(self) -> int:
        return self.chunks - self.verified_chunks

    @property
    def all_verified(self) -> bool:
        return self.verified_chunks == self.chunks and self.data_section and self.summary

    def line(self) -> str:
        """E.g. ``verified: 40 of 40 chunks, data section, summary``, or what was not verified."""
        if self.chunks and not self.verified_chunks and not self.data_section and not self.summary:
            return f'not verified (written without CRCs: 0 in all {self.chunks} chunks, DataEnd and Footer)'
        parts = [f'{self.verified_chunks} of {self.chunks} chunks']
        if self.unverified_chunks:
            parts[0] += f' ({self.unverified_chunks} written without a CRC: not verified)'
        parts.append('data section' if self.data_section else 'data section not verified (CRC 0)')
        parts.append('summary' if self.summary else 'summary not verified (CRC 0)')
        return 'verified: ' + ', '.join(parts)


def crc_line(reports: list[CrcReport]) -> str:
    """What the CRC check of a bag's files verified, one line."""
    if not reports:
        return 'none (sqlite3 storage has no CRCs)'
    if len(reports) == 1:
        return reports[0].line()
    return '; '.join(f'{r.file.name}: {r.line()}' for r in reports)


def _chunk_records(file: Path, offset: int, body: bytes) -> tuple[int, bytes]:
    """(recorded CRC, uncompressed records) of a chunk record's body."""
    try:
        _, _, size, crc = CHUNK_HEAD.unpack_from(body, 0)
        (name_len,) = struct.unpack_from('<I', body, CHUNK_HEAD.size)
        compression = body[32:32 + name_len].decode()
        (length,) = struct.unpack_from('<Q', body, 32 + name_len)
        start = 40 + name_len
        if start + length > len(body):
            raise ValueError('its records run past the end of the record')
        return crc, decompress(body[start:start + length], compression, size, 0)
    except (struct.error, UnicodeDecodeError, ValueError, ReaderError) as exc:
        raise CorruptBagError(f'{file}: chunk at byte {offset} is corrupt: it does not parse ({exc})') from exc


def check_mcap(path: Path | str) -> CrcReport:
    """Check every CRC of one MCAP file, reading it once from start to end (module doc)."""
    path = Path(path)
    try:
        stream = path.open('rb')
    except OSError as exc:
        raise BagError(f'{path}: cannot read ({exc.strerror})') from exc
    with stream:
        size = stream.seek(0, 2)
        stream.seek(0)
        magic = stream.read(len(MCAP_MAGIC))
        if magic != MCAP_MAGIC:
            raise NotABagError(f'{path}: not an MCAP file (bad magic)')
        crc, pos, index, verified, data_section = zlib.crc32(magic), len(MCAP_MAGIC), 0, 0, False
        while True:
            head = stream.read(RECORD.size)
            if len(head) < RECORD.size:
                raise TruncatedBagError(f'{path}: ends at byte {size} inside its data section (no DataEnd)')
            opcode, length = RECORD.unpack(head)
            if pos + RECORD.size + length > size:
                raise TruncatedBagError(f'{path}: the record at byte {pos} runs past the end of the file')
            body = stream.read(length)
            if opcode == OP_DATA_END:
                (recorded,) = struct.unpack_from('<I', body) if len(body) >= 4 else (0,)
                if recorded and recorded != crc:
                    raise CorruptBagError(f'{path}: the data section is corrupt: its bytes have CRC-32 0x{crc:08x}, '
                                          f'DataEnd (at byte {pos}) says 0x{recorded:08x}')
                data_section = bool(recorded)
                break
            if opcode == OP_FOOTER:   # a file without DataEnd: nothing to check the data section against
                break
            crc = zlib.crc32(body, zlib.crc32(head, crc))
            if opcode == OP_CHUNK:
                recorded, records = _chunk_records(path, pos, body)
                if verify_chunk(path, index, pos, recorded, records):
                    verified += 1
                index += 1
            pos += RECORD.size + length
        if size < _FOOTER_AT + pos:
            raise TruncatedBagError(f'{path}: no footer after its data section')
        stream.seek(size - _FOOTER_AT)
        opcode, _, summary_start, _, summary_crc = FOOTER.unpack(stream.read(FOOTER.size))
        if opcode != OP_FOOTER or stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise TruncatedBagError(f'{path}: no footer at its end (its writer died?)')
        if summary_crc:
            start = summary_start or size - _FOOTER_AT
            stream.seek(start)
            computed = zlib.crc32(stream.read(size - _FOOTER_AT + FOOTER.size - 4 - start))
            if computed != summary_crc:
                raise CorruptBagError(f'{path}: the summary (from byte {start}) is corrupt: its bytes have CRC-32 '
                                      f'0x{computed:08x}, the footer says 0x{summary_crc:08x}')
    return CrcReport(file=path, chunks=index, verified_chunks=verified, data_section=data_section,
                     summary=bool(summary_crc))
