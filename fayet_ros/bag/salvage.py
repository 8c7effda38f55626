"""Sequential read of damaged or unfinished rosbag2 storage files: what is intact, and a report.

A recorder that dies leaves an MCAP file without its summary and index (rosbags refuses it:
"File end magic is invalid."), a stretch of garbage leaves a chunk or an index unreadable, a
damaged disk leaves bad SQLite pages. :mod:`fayet_ros.bag.source` reads such a bag through
this module; nothing here knows PoseStamped or numpy arrays of poses.

MCAP (``McapFile``): records are read in file order with the official ``mcap`` library's
``StreamReader`` (records as typed objects; ``Chunk``, ``Schema``, ``Channel`` parsing) and its
summary reader (``make_reader(...).get_summary()``, for the Channel records of a file whose
end is intact). What the library does not do, and is written here by hand:

- check each top-level record before the stream reader takes it (a known opcode, a length
  that fits in the file, the reader ending exactly at the record's end), since the library
  skips unknown opcodes and trusts lengths, so garbage would send it anywhere;
- resynchronise after an unreadable stretch: the next offset where a Chunk record header is
  consistent (its length equals its fields' sizes, known compression, start <= end), or a
  Message record of a known channel followed by another plausible record;
- read a chunk cut short by the end of the file (the library drops it whole), decompressing
  as much as is there (zstd and lz4 streaming decompression of a prefix);
- walk the records inside a chunk checking each (the library's ``breakup_chunk`` stops at
  the first bad record and trusts lengths and time stamps); a Message is kept when its length
  fits and its log time lies in the chunk's time range, and the message
  just before a damaged stretch is dropped too (the damage may have begun inside it). Message
  headers are read with one ``struct.unpack_from`` each (the library builds a dataclass through
  a BytesIO per message, ten times slower), the same layout as ``mcap.records.Message``.

Messages come out in bag order (log time, then file order; for SQLite, then row id), as the
indexed read gives them, whatever the order of the file (chunks or pages swapped, a bag
written topic by topic, rows found on pages): each reader makes two passes. The first walks
the file and keeps each intact message as numbers only (``_Found``: log time, channel or
topic id, where its bytes are), the second sorts them and fetches their bytes a batch at a
time (an MCAP chunk decompressed again, the last few kept; SQLite rows selected again by id,
or their cells read again), so memory holds five integers a message, not the messages.
Channel and topic ids are resolved after the first pass: a Channel record that comes after
its messages in the file (chunks out of order) still names them.

SQLite (``SqliteFile``): first through apsw, read-only: the ``topics`` table, then the
``messages`` table by ranges of row ids; a range that SQLite cannot read is halved until the
unreadable rows are isolated (ranges of 16 ids at the finest). A file cut inside a page is
read twice through an apsw VFS that fills the missing part of the page with 00 and then FF
bytes: rows that differ lie across the cut and are left out (SQLite's own zero fill makes
them look whole). Where that read meets damage (SQLite cannot open the file or read its
topics, the file is cut short, a range is unreadable, row ids are missing), the table pages
are read directly as well (``_Pages``, after the documented file format, as SQLite's own
recovery does): what SQLite cannot reach behind a broken interior page, a cut or a damaged
header is found on the leaf pages, cells checked one by one, overflow chains followed. Rows
SQLite delivered are taken from SQLite; a row id found on two pages with different contents
is left out.

A bag whose metadata.yaml says ``compression_mode: message`` has each message's data
zstd-compressed on its own: :func:`unzstd` decompresses the salvaged messages.

Report (:mod:`fayet_ros.bag.damage`): :class:`Tally` counts while reading (``chunks_lost``:
MCAP chunks damaged or cut short, wholly or in part, and stretches of SQLite row ids found
by neither read; ``bytes_skipped``: file bytes passed over unread, plus the unreadable part of a
damaged chunk's records, plus for SQLite the bytes its header says are missing at the end)
and freezes into :class:`Salvage`. This module is imported only when a bag is damaged.
Errors: :class:`SalvageError`, one line, when nothing of a file can be read as a bag (not an
MCAP file, no topics in an SQLite file).
"""

from __future__ import annotations

from array import array
from collections.abc import Callable, Iterator
import contextlib
import io
from pathlib import Path
import struct
from typing import TYPE_CHECKING, Any
import zlib

import numpy as np
from numpy.typing import NDArray

from fayet_ros.bag.damage import Salvage, Tally
from fayet_ros.errors import one_line

if TYPE_CHECKING:
    import mmap

__all__ = ['McapFile', 'RawBlock', 'Salvage', 'SalvageError', 'SqliteFile', 'Tally']

MAGIC = b'\x89MCAP0\r\n'
_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_KNOWN_OPS = frozenset(range(0x01, 0x10))  # MCAP opcodes 0x01 (Header) .. 0x0F (DataEnd)
_IN_CHUNK_OPS = (_SCHEMA, _CHANNEL, _MESSAGE)
_COMPRESSIONS = (b'', b'lz4', b'zstd')
_U64 = struct.Struct('<Q')
_MSG_HEAD = struct.Struct('<HIQQ')  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct('<QQQII')  # start, end, uncompressed size, crc, compression len
_PIECE = 1 << 12  # streaming decompression feeds this many bytes at a time
_SCAN_WINDOW = 1 << 20
_BATCH = 8192  # messages fetched at a time in the second pass
_CACHED_CHUNKS = 4  # decompressed chunks kept in the second pass

# (topic, msgtype) of each message, its CDR bytes, log times [ns]: consecutive messages
RawBlock = tuple[list[tuple[str, str]], list[bytes], NDArray[np.int64]]


class SalvageError(Exception):
    """Nothing of a storage file can be read as a bag (one line)."""


# ---------------------------------------------------------------------------- bag order


class _Found:
    """The first pass of a salvage read: every message found, in file order, as numbers only:
    log time, the storage's id of its channel or topic, and where its bytes are (``source``,
    ``where``, ``extra``: the reader's own terms). The second pass (:meth:`blocks`) fetches
    the bytes in log-time order, a batch at a time."""

    def __init__(self) -> None:
        self.columns = tuple(array('q') for _ in range(5))  # log, topic, source, where, extra

    def __len__(self) -> int:
        return len(self.columns[0])

    def add(self, log: int, topic: int, source: int, where: int, extra: int) -> None:
        for column, value in zip(self.columns, (log, topic, source, where, extra), strict=True):
            column.append(value)

    def array(self, k: int) -> NDArray[np.int64]:
        column = self.columns[k]
        return np.frombuffer(column, np.int64).copy() if column else np.zeros(0, np.int64)

    def order(
        self, keys: dict[int, Any], tie: NDArray[np.int64] | None = None
    ) -> tuple[NDArray[np.intp], int]:
        """The messages of known topics in bag order (log time, then tie, then file order),
        and how many are of an unknown topic."""
        logs, topics = self.array(0), self.array(1)
        known = np.flatnonzero(np.isin(topics, np.fromiter(keys, np.int64, len(keys))))
        if tie is None:
            order = known[np.argsort(logs[known], kind='stable')]
        else:
            order = known[np.lexsort((tie[known], logs[known]))]
        return order, len(self) - known.size

    def blocks(
        self,
        order: NDArray[np.intp],
        keys: dict[int, tuple[str, str]],
        fetch: Callable[
            [NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]], list[bytes | None]
        ],
    ) -> Iterator[RawBlock]:
        """The messages in order, their bytes from fetch(source, where, extra) (None: no
        longer readable, left out)."""
        logs, topics = self.array(0), self.array(1)
        source, where, extra = self.array(2), self.array(3), self.array(4)
        for k in range(0, order.size, _BATCH):
            idx = order[k : k + _BATCH]
            datas = fetch(source[idx], where[idx], extra[idx])
            keep = [i for i, d in enumerate(datas) if d is not None]
            kept = [d for d in datas if d is not None]
            if not kept:
                continue
            if len(kept) < len(idx):
                idx = idx[keep]
            yield [keys[t] for t in topics[idx].tolist()], kept, logs[idx]


# ---------------------------------------------------------------------------- MCAP


def _decompress_prefix(compression: str, data: bytes, size: int) -> tuple[bytes, bool]:
    """The decompressed records of a chunk and whether they are whole: as much as a damaged
    or cut compressed stream gives before it breaks."""
    if compression == '':
        return data, len(data) == size
    if compression == 'zstd':
        import zstandard

        try:
            out = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
            return out, len(out) == size
        except (zstandard.ZstdError, ValueError):
            pass
        stream = zstandard.ZstdDecompressor().decompressobj()
        errors: tuple[type[Exception], ...] = (zstandard.ZstdError, ValueError)
    elif compression == 'lz4':
        import lz4.frame

        try:
            out = lz4.frame.decompress(data)
            return out, len(out) == size
        except (RuntimeError, ValueError):
            pass
        stream = lz4.frame.LZ4FrameDecompressor()
        errors = (RuntimeError, ValueError)
    else:
        raise SalvageError(f'unsupported MCAP chunk compression {compression!r}')
    parts: list[bytes] = []
    for k in range(0, len(data), _PIECE):
        try:
            parts.append(stream.decompress(data[k : k + _PIECE]))
        except errors:
            break
        if sum(map(len, parts)) > size:
            break
    return b''.join(parts)[:size], False


class McapFile:
    """Every intact message of one MCAP file, in bag order (see the module docstring)."""

    def __init__(self, path: Path, tally: Tally) -> None:
        self.path = path
        self.tally = tally
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, tuple[str, str]] = {}  # id -> (topic, msgtype)
        # where messages' bytes are: (None, file offset of the records, 0, 0) for records in
        # the file as they are (0: top-level messages), else (compression, start, stop of the
        # compressed records in the file, uncompressed size) of a chunk
        self._sources: list[tuple[str | None, int, int, int]] = [(None, 0, 0, 0)]
        self._cache: dict[int, bytes] = {}

    # ------------------------------------------------------------------ records

    def _schema(self, rec: Any) -> None:
        self.schemas[int(rec.id)] = str(rec.name)

    def _channel(self, rec: Any) -> None:
        self.channels[int(rec.id)] = (str(rec.topic), self.schemas.get(int(rec.schema_id), ''))

    def _summary(self, f: io.BufferedReader) -> None:
        """Schemas and channels of an intact summary, known before any message."""
        from mcap.reader import make_reader

        try:
            summary = make_reader(f).get_summary()
        except Exception:  # no summary, or a damaged one: the records in the data will do
            return
        if summary is None:
            return
        for schema in summary.schemas.values():
            self._schema(schema)
        for channel in summary.channels.values():
            self._channel(channel)

    def blocks(self) -> Iterator[RawBlock]:
        size = self.path.stat().st_size
        with open(self.path, 'rb') as f:
            head = f.read(8)
            if head != MAGIC:
                raise SalvageError(
                    f'{self.path.name} is not an MCAP file: expected magic '
                    f'{MAGIC.hex(" ")}, got {head.hex(" ") or "an empty file"}'
                )
            if size >= 8 + 9 + 20 + 8:
                f.seek(size - 8)
                if f.read(8) == MAGIC:
                    self._summary(f)
            import mmap

            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
                found = _Found()
                for source, msgs in self._groups(f, mm, size):
                    for log, off, cid, length in msgs:
                        found.add(log, cid, source, off, length)
                order, unknown = found.order(self.channels)
                if unknown:
                    self.tally.note(f'{unknown} messages of channels with no Channel record')
                yield from found.blocks(order, self.channels, lambda *w: self._fetch(mm, *w))

    def _source(self, compression: str, start: int, length: int, usize: int) -> int:
        """A new place that messages' bytes are in (see ``_sources``); its index."""
        if compression == '':
            self._sources.append((None, start, 0, 0))
        else:
            self._sources.append((compression, start, start + length, usize))
        return len(self._sources) - 1

    def _fetch(
        self,
        mm: mmap.mmap,
        sources: NDArray[np.int64],
        offsets: NDArray[np.int64],
        sizes: NDArray[np.int64],
    ) -> list[bytes | None]:
        """The data of messages (their records' source and offset, data lengths)."""
        out: list[bytes | None] = []
        for s, o, n in zip(sources.tolist(), offsets.tolist(), sizes.tolist(), strict=True):
            compression, start, _, _ = self._sources[s]
            if compression is None:
                out.append(mm[start + o + 31 : start + o + 31 + n])
            else:
                out.append(self._records(mm, s)[o + 31 : o + 31 + n])
        return out

    def _records(self, mm: mmap.mmap, s: int) -> bytes:
        """The decompressed records of a compressed chunk, the last few kept (read in log-time
        order, a recorder's chunks are taken one or two at a time)."""
        buf = self._cache.pop(s, None)
        if buf is None:
            compression, start, stop, usize = self._sources[s]
            buf, _ = _decompress_prefix(str(compression), mm[start:stop], usize)
            while len(self._cache) >= _CACHED_CHUNKS:
                del self._cache[next(iter(self._cache))]
        self._cache[s] = buf
        return buf

    def _groups(
        self, f: io.BufferedReader, mm: mmap.mmap, size: int
    ) -> Iterator[tuple[int, list[tuple[int, int, int, int]]]]:
        """(source, [(log, record offset, channel, data length)]) of each chunk or top-level
        message, in file order (see ``_sources``)."""
        from mcap.records import Channel, Chunk, Footer, Message, Schema
        from mcap.stream_reader import StreamReader

        pos = 8
        records: Iterator[Any] | None = None
        while pos < size:
            if size - pos < 9:
                self._skip(pos, size, 'the file ends inside a record header (cut short)')
                return
            op, length = mm[pos], _U64.unpack_from(mm, pos + 1)[0]
            end = pos + 9 + length
            if op == _CHUNK and end > size and self._chunk_header(mm, pos, size) == 'partial':
                yield self._partial_chunk(mm, pos, size)
                return
            if op not in _KNOWN_OPS or end > size:
                what = (
                    f'the file ends inside the record at offset {pos} (cut short)'
                    if op in _KNOWN_OPS
                    else f'unreadable record at offset {pos}'
                )
                pos, records = self._resync(mm, pos, size, what), None
                continue
            if records is None:
                f.seek(pos)
                records = iter(
                    StreamReader(
                        f, skip_magic=True, emit_chunks=True, record_size_limit=size
                    ).records
                )
            try:
                rec = next(records)
                whole = f.tell() == end
            except Exception:  # EndOfFile, struct.error, UnicodeDecodeError, ...: damage
                whole = False
            if not whole:
                pos, records = self._resync(mm, pos, size, f'damaged record at offset {pos}'), None
                continue
            if isinstance(rec, Chunk):
                if self._chunk_header(mm, pos, size) != 'whole':
                    pos, records = (
                        self._resync(mm, pos, size, f'damaged chunk header at offset {pos}'),
                        None,
                    )
                    continue
                start = pos + 49 + len(rec.compression)
                source = self._source(rec.compression, start, len(rec.data), rec.uncompressed_size)
                yield source, self._chunk(rec, pos)
            elif isinstance(rec, Message):
                # unchunked files: taken when it leads on to another plausible record
                if not self._message_at(mm, pos, size, 0, 2**64 - 1, cut=False):
                    pos, records = (
                        self._resync(mm, pos, size, f'damaged record at offset {pos}'),
                        None,
                    )
                    continue
                yield 0, [(int(rec.log_time), pos, int(rec.channel_id), len(rec.data))]
            elif isinstance(rec, Schema):
                self._schema(rec)
            elif isinstance(rec, Channel):
                self._channel(rec)
            elif isinstance(rec, Footer):
                if end + 8 == size:
                    return
                pos, records = (
                    self._resync(mm, pos, size, f'misplaced footer at offset {pos}'),
                    None,
                )
                continue
            pos = end

    def _skip(self, start: int, stop: int, reason: str) -> None:
        self.tally.bytes_skipped += stop - start
        self.tally.note(reason)

    # ------------------------------------------------------------------ resynchronising

    def _chunk_header(self, buf: Any, q: int, size: int) -> str | None:
        """'whole' or 'partial' (cut by the end of the data) if a consistent Chunk record
        header starts at q, else None."""
        if q + 9 + 40 > size or buf[q] != _CHUNK:
            return None
        length = _U64.unpack_from(buf, q + 1)[0]
        start, stop, usize, _, clen = _CHUNK_HEAD.unpack_from(buf, q + 9)
        if clen not in (0, 3, 4) or q + 9 + 40 + clen > size:
            return None
        if bytes(buf[q + 41 : q + 41 + clen]) not in _COMPRESSIONS:
            return None
        rlen = _U64.unpack_from(buf, q + 41 + clen)[0]
        if start > stop or length != 40 + clen + rlen or usize > 64 * rlen + (1 << 20):
            return None
        return 'whole' if q + 9 + length <= size else 'partial'

    def _message_at(self, buf: Any, q: int, n: int, lo: int, hi: int, cut: bool) -> bool:
        """Whether a Message record of a known channel, with a log time in [lo, hi], starts at
        q and is followed by a plausible record (or the end of the data)."""
        if q + 9 + 22 > n or buf[q] != _MESSAGE:
            return False
        length = _U64.unpack_from(buf, q + 1)[0]
        if length < 22 or q + 9 + length > n:
            return False
        cid, _, log, _ = _MSG_HEAD.unpack_from(buf, q + 9)
        if cid not in self.channels or not lo <= log <= hi:
            return False
        nxt = q + 9 + length
        if nxt == n or (cut and nxt + 9 > n):
            return True
        if nxt + 9 > n or buf[nxt] not in _KNOWN_OPS:
            return False
        return cut or nxt + 9 + _U64.unpack_from(buf, nxt + 1)[0] <= n

    def _resync(self, mm: mmap.mmap, pos: int, size: int, reason: str) -> int:
        """The next offset after pos where a plausible top-level record starts (size if
        none); the stretch between is skipped."""
        self.tally.note(reason)
        q = _find(mm, pos + 1, size, (_CHUNK, _MESSAGE), self._top_candidate)
        self.tally.bytes_skipped += q - pos
        return q

    def _top_candidate(self, mm: Any, q: int, size: int) -> bool:
        if mm[q] == _CHUNK:
            return self._chunk_header(mm, q, size) is not None
        # a Message at top level: in an unchunked file, or one of the uncompressed records of a
        # chunk whose header was destroyed (they are read as if they were top-level)
        return self._message_at(mm, q, size, 0, 2**64 - 1, cut=False)

    # ------------------------------------------------------------------ chunks

    def _chunk(self, rec: Any, pos: int) -> list[tuple[int, int, int, int]]:
        try:
            data, whole = _decompress_prefix(rec.compression, rec.data, rec.uncompressed_size)
        except SalvageError as err:
            self.tally.note(f'chunk at offset {pos}: {err}')
            self.tally.chunks_lost += 1
            self.tally.bytes_skipped += len(rec.data)
            return []
        damaged = not whole
        lo, hi = rec.message_start_time, rec.message_end_time
        if rec.compression == '' and not whole:
            # the records are all there; the header's size (and so its times) is wrong
            self.tally.note(f'damaged chunk header at offset {pos}')
            whole, lo, hi = True, 0, 2**64 - 1
        elif not whole:
            self.tally.note(f'undecodable chunk at offset {pos} (read as far as it decodes)')
        if rec.uncompressed_crc and whole and zlib.crc32(data) != rec.uncompressed_crc:
            self.tally.note(f'checksum mismatch in the chunk at offset {pos}')
            damaged = True
        msgs, bad = self._walk(
            data, lo, hi, whole, len(data) if damaged else rec.uncompressed_size, pos
        )
        if damaged or bad:
            self.tally.chunks_lost += 1
        return msgs

    def _partial_chunk(
        self, mm: mmap.mmap, pos: int, size: int
    ) -> tuple[int, list[tuple[int, int, int, int]]]:
        """The chunk cut by the end of the file: (source, its records as far as they are
        there)."""
        from mcap.data_stream import ReadDataStream
        from mcap.records import Chunk

        self.tally.note(f'the file ends inside the chunk at offset {pos} (cut short)')
        self.tally.chunks_lost += 1
        try:  # the library's Chunk.read returns the data that is there when it is short
            rec = Chunk.read(ReadDataStream(io.BytesIO(mm[pos + 9 : size])))
            data, _ = _decompress_prefix(rec.compression, rec.data, rec.uncompressed_size)
        except Exception:
            self.tally.bytes_skipped += size - pos
            return 0, []
        start = pos + 49 + len(rec.compression)
        source = self._source(rec.compression, start, len(rec.data), rec.uncompressed_size)
        msgs, _ = self._walk(
            data, rec.message_start_time, rec.message_end_time, False, rec.uncompressed_size, pos
        )
        return source, msgs

    def _walk(
        self, buf: bytes, lo: int, hi: int, whole: bool, usize: int, pos: int
    ) -> tuple[list[tuple[int, int, int, int]], bool]:
        """Messages (log, record offset, channel, data length) of a chunk's records, checked
        one by one; Schema and Channel records are taken in. Returns them and whether any part
        was unreadable."""
        from mcap.data_stream import ReadDataStream
        from mcap.records import Channel, Schema

        out: list[tuple[int, int, int, int]] = []
        n = len(buf)
        o = 0
        bad = False
        while o < n:
            if n - o >= 9:
                op, length = buf[o], _U64.unpack_from(buf, o + 1)[0]
                end = o + 9 + length
            else:
                op, end = 0, n + 1
            if end > n and not whole:  # the records stop here: cut or undecodable beyond
                self.tally.bytes_skipped += n - o
                return out, True
            if end <= n and op == _MESSAGE and length >= 22:
                cid, _, log, _ = _MSG_HEAD.unpack_from(buf, o + 9)
                if lo <= log <= hi:
                    out.append((log, o, cid, end - o - 31))
                    o = end
                    continue
            elif end <= n and op in (_SCHEMA, _CHANNEL):
                stream = ReadDataStream(io.BytesIO(buf[o + 9 : end]))
                try:
                    rec = (Schema if op == _SCHEMA else Channel).read(stream)
                    fits = stream.count == length
                except Exception:
                    fits = False
                if fits:
                    (self._schema if op == _SCHEMA else self._channel)(rec)
                    o = end
                    continue
            # damaged at o: the message just before may hold the start of the damage
            bad = True
            self.tally.note(f'damaged records in the chunk at offset {pos}')
            if out and out[-1][1] + 31 + out[-1][3] == o:
                dropped = out.pop()
                self.tally.bytes_skipped += 31 + dropped[3]
            q = _find(
                buf,
                o + 1,
                n,
                (_MESSAGE,),
                lambda b, k, m: self._message_at(b, k, m, lo, hi, not whole),
            )
            self.tally.bytes_skipped += q - o
            o = q
        if n != usize and whole:
            bad = True
        return out, bad


def _find(buf: Any, start: int, stop: int, ops: tuple[int, ...], check: Any) -> int:
    """The first offset in [start, stop) holding one of ops where check(buf, q, stop) holds;
    stop if none. Searched with numpy a window at a time."""
    q0 = start
    while q0 < stop:
        q1 = min(q0 + _SCAN_WINDOW, stop)
        window = np.frombuffer(buf, np.uint8, q1 - q0, q0)
        hits = (
            np.flatnonzero(np.isin(window, ops))
            if len(ops) > 1
            else np.flatnonzero(window == ops[0])
        )
        for k in hits.tolist():
            if check(buf, q0 + k, stop):
                return q0 + k
        q0 = q1
    return stop


# ---------------------------------------------------------------------------- SQLite

_SQLITE_MAGIC = b'SQLite format 3\x00'
_TABLE_INTERIOR, _TABLE_LEAF = 0x05, 0x0D
_BTREE_KINDS = frozenset((0x02, 0x05, 0x0A, 0x0D))  # index/table interior, index/table leaf
_PAGE_SIZES = (512, 1024, 2048, 4096, 8192, 16384, 32768, 65536)
_FIXED_SIZES = {0: 0, 1: 1, 2: 2, 3: 3, 4: 4, 5: 6, 6: 8, 7: 8, 8: 0, 9: 0}  # serial type: bytes
_INT_TYPES = frozenset((1, 2, 3, 4, 5, 6, 8, 9))


def _filled_vfs(name: str, size: int, fill: bytes) -> Any:
    """An apsw VFS that reads a file as it is and the part of a read past its end as fill
    (SQLite's own VFS zero-fills it, and a row in a page cut by the end then comes out with
    a zeroed tail that looks like data)."""
    import apsw

    class File(apsw.VFSFile):
        def xRead(self, amount: int, offset: int) -> bytes:  # noqa: N802 (apsw's name)
            have = max(0, min(amount, size - offset))
            data = super().xRead(have, offset) if have else b''
            return data + fill * (amount - len(data))

    class Vfs(apsw.VFS):
        def __init__(self) -> None:
            super().__init__(name, '')

        def xOpen(self, filename: Any, flags: Any) -> File:  # noqa: N802 (apsw's name)
            return File('', filename, flags)

    return Vfs()


def _sql_errors() -> tuple[type[Exception], ...]:
    """What reading a damaged SQLite file raises: SQLite's errors, and text that does not
    decode (a damaged record can turn a blob into text)."""
    import apsw

    return (apsw.Error, UnicodeDecodeError, ValueError, OverflowError)


def _varint(buf: Any, k: int, end: int) -> tuple[int, int]:
    """SQLite's variable-length integer at k (1 to 9 bytes, big-endian: 7 bits a byte while
    the high bit is set, all 8 of a ninth): (value, offset after it), (-1, end) if it does not
    end before end."""
    value = 0
    for i in range(min(9, end - k)):
        b = buf[k + i]
        if i == 8:
            return (value << 8) | b, k + 9
        value = (value << 7) | (b & 0x7F)
        if b < 0x80:
            return value, k + i + 1
    return -1, end


def _serial_size(t: int) -> int:
    """Bytes of a record column of serial type t; -1 for the types SQLite never writes."""
    if t >= 12:
        return (t - 12) // 2
    return _FIXED_SIZES.get(t, -1)


def _int_column(buf: bytes, k: int, t: int) -> int:
    """The integer column of serial type t (1-6, 8, 9) at k."""
    if t >= 8:
        return t - 8
    return int.from_bytes(buf[k : k + _FIXED_SIZES[t]], 'big', signed=True)


# a cell's place: (rowid, payload size, file offset of the payload, bytes of it on the page,
# first overflow page or 0)
_Cell = tuple[int, int, int, int, int]


class _Pages:
    """The table b-tree pages of an SQLite database file read directly, as the file format
    describes them (https://www.sqlite.org/fileformat.html): the rows SQLite itself cannot
    reach (a file cut short, a broken interior page, a damaged header page).

    A page belongs to the table whose b-tree reaches it from the root page sqlite_master
    (page 1) gives, where that can be read; any other table leaf page (0x0D) is taken by the
    shape of its records: [NULL (the rowid), int, int, blob] is a row of ``messages``, [NULL,
    text, text, ...] with a topic name and a type name one of ``topics``. A cell is taken when
    all of it fits: its pointer and its bytes inside the page and the file, serial types that
    SQLite writes, a record as long as the payload, and for a payload larger than a page its
    chain of overflow pages in the file and ending where the payload ends."""

    def __init__(self, mm: Any, size: int, page_size: int, reserved: int) -> None:
        self.mm, self.size, self.page_size = mm, size, page_size
        self.usable = page_size - reserved
        self.pages = -(-size // page_size)
        self.overflow_lost = 0  # rows whose overflow chain is broken or cut

    def _header(self, page: int) -> int:
        """File offset of a page's b-tree header (page 1 starts with the file header)."""
        return (page - 1) * self.page_size + (100 if page == 1 else 0)

    def kind(self, page: int) -> int:
        h = self._header(page)
        return int(self.mm[h]) if h < self.size else -1

    def cells(self, page: int) -> list[int]:
        """File offsets of the cells of a table b-tree page whose header and cell pointer
        array lie in the file (else none); pointers outside the page's cell area are left
        out."""
        h = self._header(page)
        base = (page - 1) * self.page_size
        head = 8 if self.kind(page) == _TABLE_LEAF else 12
        if h + head > self.size:
            return []
        n = int.from_bytes(self.mm[h + 3 : h + 5], 'big')
        stop = h + head + 2 * n
        if stop > min(base + self.usable, self.size):
            return []
        offsets = struct.unpack_from(f'>{n}H', self.mm, h + head)
        return [base + o for o in offsets if stop - base <= o < self.usable]

    def tree(self, root: int) -> set[int]:
        """The pages the table b-tree at root reaches."""
        seen: set[int] = set()
        todo = [root]
        while todo:
            page = todo.pop()
            if page in seen or not 1 <= page <= self.pages:
                continue
            seen.add(page)
            if self.kind(page) == _TABLE_INTERIOR:
                h = self._header(page)
                todo += [int.from_bytes(self.mm[c : c + 4], 'big') for c in self.cells(page)]
                todo.append(int.from_bytes(self.mm[h + 8 : h + 12], 'big'))
        return seen

    def cell(self, c: int) -> _Cell | None:
        """The table leaf cell at c, if its header and its bytes on the page are there."""
        base = c - c % self.page_size
        limit = min(base + self.usable, self.size)
        payload, k = _varint(self.mm, c, limit)
        rowid, k = _varint(self.mm, k, limit)
        if payload < 0 or not 0 < rowid < 2**63:
            return None
        u = self.usable
        local, first = payload, 0
        if payload > u - 35:  # the rest in overflow pages (section 1.6 of the file format)
            least = (u - 12) * 32 // 255 - 23
            most = least + (payload - least) % (u - 4)
            local = most if most <= u - 35 else least
            if k + local + 4 > limit:
                return None
            first = int.from_bytes(self.mm[k + local : k + local + 4], 'big')
        if k + local > limit:
            return None
        return rowid, payload, k, local, first

    def payload(self, cell: _Cell, start: int, length: int) -> bytes | None:
        """Bytes [start, start + length) of a cell's payload, through its overflow pages;
        None where the chain leaves the file."""
        _, size, k, local, page = cell
        stop = start + length
        if stop <= local:
            return self.mm[k + start : k + stop]
        parts = [self.mm[k + start : k + local]] if start < local else []
        at = local  # the payload offset of the next overflow page's bytes
        while at < stop:
            if not 2 <= page <= self.pages:
                return None
            off = (page - 1) * self.page_size
            take = min(self.usable - 4, size - at)
            if off + 4 + take > self.size:
                return None
            lo, hi = max(start, at), min(stop, at + take)
            if lo < hi:
                parts.append(self.mm[off + 4 + lo - at : off + 4 + hi - at])
            at += take
            page = int.from_bytes(self.mm[off : off + 4], 'big')
        return b''.join(parts)

    def chained(self, cell: _Cell) -> bool:
        """Whether a cell's overflow pages are all in the file and the chain ends with the
        payload."""
        _, size, _, at, page = cell
        while at < size:
            if not 2 <= page <= self.pages:
                return False
            off = (page - 1) * self.page_size
            take = min(self.usable - 4, size - at)
            if off + 4 + take > self.size:
                return False
            at += take
            page = int.from_bytes(self.mm[off : off + 4], 'big')
        return page == 0

    def record(self, cell: _Cell) -> tuple[list[int], int] | None:
        """The serial types of a cell's record and its header size, if the record's size is
        the payload's."""
        head = self.payload(cell, 0, min(cell[1], 64))
        if head is None:
            return None
        end, j = _varint(head, 0, len(head))
        if not j <= end <= len(head):
            return None
        types = []
        while j < end:
            t, j = _varint(head, j, end)
            types.append(t)
        sizes = [_serial_size(t) for t in types]
        if j != end or min(sizes, default=-1) < 0 or end + sum(sizes) != cell[1]:
            return None
        return types, end

    def message(self, c: int) -> tuple[int, int, int, _Cell, int, int] | None:
        """(rowid, topic id, timestamp, cell, payload offset and length of the data) of a
        messages row at c: record [NULL, int, int, blob] (written out here, not through
        :meth:`record`: it runs for every cell of a damaged bag)."""
        cell = self.cell(c)
        if cell is None:
            return None
        size = cell[1]
        head = self.payload(cell, 0, min(size, 64))  # the header and the two integers
        if not head or not 5 <= head[0] < 0x80 or head[0] > len(head):
            return None
        end, j = head[0], 1
        types: list[int] = []
        while j < end and len(types) < 5:
            t = 0
            while j < end:
                b = head[j]
                j += 1
                t = (t << 7) | (b & 0x7F)
                if b < 0x80:
                    break
            types.append(t)
        if len(types) != 4 or j != end:
            return None
        t0, t1, t2, t3 = types
        if t0 != 0 or t1 not in _INT_TYPES or t2 not in _INT_TYPES or t3 < 12 or t3 % 2:
            return None
        s1, s2 = _FIXED_SIZES[t1], _FIXED_SIZES[t2]
        if end + s1 + s2 + (t3 - 12) // 2 != size or end + s1 + s2 > len(head):
            return None
        tid, stamp = _int_column(head, end, t1), _int_column(head, end + s1, t2)
        return cell[0], tid, stamp, cell, end + s1 + s2, (t3 - 12) // 2

    def data(self, c: int) -> bytes | None:
        """The data blob of the messages row at c."""
        row = self.message(c)
        return None if row is None else self.payload(row[3], row[4], row[5])

    def texts(self, c: int, count: int) -> tuple[int, list[int], list[str]] | None:
        """(rowid, serial types, the first count columns after the rowid as text) of a row
        [NULL, text or int ...] at c."""
        cell = self.cell(c)
        rec = self.record(cell) if cell is not None else None
        if cell is None or rec is None or len(rec[0]) <= count or rec[0][0] != 0:
            return None
        types, end = rec
        sizes = [_serial_size(t) for t in types]
        raw = self.payload(cell, end, sum(sizes[1 : count + 1]))
        if raw is None:
            return None
        out, k = [], 0
        for t, n in zip(types[1 : count + 1], sizes[1 : count + 1], strict=True):
            try:
                out.append(raw[k : k + n].decode() if t >= 13 and t % 2 else '')
            except UnicodeDecodeError:
                return None
            k += n
        return cell[0], types, out

    def topic(self, c: int) -> tuple[int, str, str] | None:
        """(id, name, type) of a topics row at c."""
        row = self.texts(c, 2)
        if row is None:
            return None
        rowid, types, (name, msgtype) = row
        texts = all(t >= 13 and t % 2 for t in types[1:])
        if not (4 <= len(types) <= 6 and texts and name.startswith('/') and '/' in msgtype):
            return None
        return rowid, name, msgtype

    def owners(self) -> dict[int, str]:
        """Table name of each page the b-trees of sqlite_master reach (none if page 1 cannot
        be read)."""
        master = self.tree(1) if self.kind(1) in (_TABLE_LEAF, _TABLE_INTERIOR) else set()
        roots: dict[str, int] = {}
        for page in sorted(master):
            if self.kind(page) != _TABLE_LEAF:
                continue
            for c in self.cells(page):
                row = self.texts(c, 3)  # type, name, tbl_name; then rootpage
                cell = self.cell(c)
                if row is None or cell is None or row[2][0] != 'table' or len(row[1]) != 5:
                    continue
                types = row[1]
                if types[3] not in _INT_TYPES:
                    continue
                at = sum(_serial_size(t) for t in types[:3])
                rec = self.record(cell)
                raw = self.payload(cell, rec[1] + at, _serial_size(types[3])) if rec else None
                if raw is not None:
                    roots.setdefault(row[2][1], _int_column(raw, 0, types[3]))
        owner = dict.fromkeys(master, 'sqlite_master')
        for name, root in roots.items():
            for page in self.tree(root):
                owner.setdefault(page, name)
        return owner

    def scan(
        self, known: set[int], topics_read: bool
    ) -> tuple[dict[int, tuple[str, str]], list[tuple[int, int, int, int]]]:
        """The topics ({id: (name, type)}) and the messages rows ([(rowid, topic id,
        timestamp, cell offset)], in file order) that can be read from the pages, less the
        rows of known ids (in the pages of topics too unless topics_read: ids of both
        tables start at 1)."""
        owner = self.owners()
        topics: dict[int, tuple[str, str]] = {}
        rows: list[tuple[int, int, int, int]] = []
        for page in range(1, self.pages + 1):
            table = owner.get(page)
            if self.kind(page) != _TABLE_LEAF or table not in (None, 'messages', 'topics'):
                continue
            skip = known if table == 'messages' or (table is None and topics_read) else set()
            for c in self.cells(page):
                if skip and (self.cell(c) or (0,))[0] in skip:
                    continue
                row = self.message(c) if table != 'topics' else None
                if row is not None:
                    if self.chained(row[3]):
                        rows.append((row[0], row[1], row[2], c))
                    else:
                        self.overflow_lost += 1
                    continue
                topic = self.topic(c) if table != 'messages' else None
                if topic is not None:
                    topics.setdefault(topic[0], topic[1:])
        return topics, rows


def _geometry(mm: Any, head: bytes, size: int) -> tuple[int, int]:
    """(page size, reserved bytes a page) of an SQLite file: from its header, or where the
    header is damaged, the page size at which the most pages start like b-tree pages."""
    if head.startswith(_SQLITE_MAGIC):
        page = int.from_bytes(head[16:18], 'big')
        page = 65536 if page == 1 else page
        if page in _PAGE_SIZES and head[20] < page // 2:
            return page, head[20]
    share = {}
    for page in _PAGE_SIZES:
        starts = range(page, min(size, 256 * page), page)
        share[page] = sum(mm[k] in _BTREE_KINDS for k in starts) / max(len(starts), 1)
    best = max(share.values())
    return min(p for p, s in share.items() if s >= 0.9 * best), 0


class SqliteFile:
    """Every readable message of one rosbag2 SQLite file (see the module docstring)."""

    _FINEST = 16  # row ids: an unreadable range is halved down to this
    _BLOCK = 4096

    def __init__(self, path: Path, tally: Tally) -> None:
        self.path = path
        self.tally = tally
        self.channels: dict[int, tuple[str, str]] = {}
        self.bad_rows = 0
        self.damaged = False  # the read through SQLite met damage: the pages are read too
        self._cons: list[Any] = []

    def blocks(self) -> Iterator[RawBlock]:
        import mmap

        size = self.path.stat().st_size
        with open(self.path, 'rb') as f:
            head = f.read(100)
            refused = None
            if not head.startswith(_SQLITE_MAGIC):
                refused = SalvageError(
                    f'{self.path.name} is not an SQLite database: expected the header '
                    f"'SQLite format 3', got {head[:16]!r}"
                )
                if len(head) < 100:
                    raise refused
            found = _Found()
            vfses: list[Any] = []
            try:
                if refused is None:
                    try:
                        vfses = self._open(head, size)
                    except SalvageError as err:
                        refused = err
                if self._cons:
                    self._sql_rows(found, size)
                with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
                    pages = None
                    if self.damaged or refused is not None:
                        pages = _Pages(mm, size, *_geometry(mm, head, size))
                        self._scan(pages, found)
                    if not self.channels and refused is not None:
                        raise refused
                    if refused is not None:  # but the pages hold topics
                        damaged = f'the header of {self.path.name} is damaged'
                        sqlite = head.startswith(_SQLITE_MAGIC)
                        self.tally.note(str(refused) if sqlite else damaged)
                    yield from self._ordered(found, pages)
            finally:
                for con in self._cons:
                    con.close()
                self._cons = []
                for vfs in vfses:
                    vfs.unregister()

    def _open(self, head: bytes, size: int) -> list[Any]:
        """Connections to the file through the VFSes of _filled_vfs, and its topics; the
        VFSes (to unregister). SalvageError if SQLite cannot open it (topics it cannot read
        are noted: the pages may hold them)."""
        import apsw

        # a file cut inside a page is read twice, the missing part of that page as 00 and as
        # FF bytes: a row that differs between the two reads lies across the cut
        fills = [b'\x00', b'\xff'] if self._missing_tail(head, size) else [b'\x00']
        names = [f'fayet-salvage-{id(self)}-{k}' for k in range(len(fills))]
        vfses = [_filled_vfs(name, size, fill) for name, fill in zip(names, fills, strict=True)]
        try:
            for name in names:
                con = apsw.Connection(str(self.path), flags=apsw.SQLITE_OPEN_READONLY, vfs=name)
                self._cons.append(con)
                # SQLite refuses a file shorter than its header says (a cut) unless the
                # schema may be "written"; the connection is read-only all the same
                con.execute('PRAGMA writable_schema=ON')
        except _sql_errors() as err:
            self.damaged = True
            for con in self._cons:
                con.close()
            self._cons = []
            for vfs in vfses:
                vfs.unregister()
            raise SalvageError(f'cannot open {self.path.name}: {one_line(err)}') from err
        try:
            rows = self._cons[0].execute('SELECT id, name, type FROM topics').fetchall()
        except _sql_errors() as err:
            self.damaged = True
            self.tally.note(f'no readable topics table in {self.path.name}: {one_line(err)}')
            return vfses
        self.channels = {
            i: (name, kind)
            for i, name, kind in rows
            if isinstance(i, int) and isinstance(name, str) and isinstance(kind, str)
        }
        return vfses

    def _missing_tail(self, head: bytes, size: int) -> bool:
        """Note the bytes the header says the database has beyond the end of the file (a cut);
        whether the cut is inside a page."""
        if len(head) < 32:
            return False
        page = int.from_bytes(head[16:18], 'big')
        page = 65536 if page == 1 else page
        pages = int.from_bytes(head[28:32], 'big')
        missing = page * pages - size
        if not (pages and missing > 0):
            return False
        self.damaged = True
        self.tally.bytes_skipped += missing
        self.tally.note(f'{self.path.name} ends {missing} bytes short of its size (cut short)')
        return size % page != 0

    def _rows(self, a: int, b: int) -> list[tuple[int, int, int, bytes]]:
        """Rows with a <= id < b (the same in every read); unreadable sub-ranges are left out."""

        query = 'SELECT id, topic_id, timestamp, data FROM messages WHERE id >= ? AND id < ?'
        try:
            reads = [con.execute(query, (a, b)).fetchall() for con in self._cons]
        except _sql_errors() as err:
            self.damaged = True
            if b - a <= self._FINEST:
                self.tally.note(f'unreadable rows in {self.path.name}: {one_line(err)}')
                return []
            mid = (a + b) // 2
            return self._rows(a, mid) + self._rows(mid, b)
        if len(reads) == 1:
            return reads[0]
        same = set(reads[1])
        kept = [r for r in reads[0] if r in same]
        self.bad_rows += len(reads[0]) - len(kept)
        return kept

    def _sql_rows(self, found: _Found, size: int) -> None:
        """The first pass through SQLite: the messages rows it reads, in found (source 0,
        where and extra: the row id); their data is read again in the second pass."""
        try:
            lo, hi = self._cons[0].execute('SELECT min(id), max(id) FROM messages').fetchone()
        except _sql_errors():
            lo, hi = None, None
            self.damaged = True
        # rosbag2 numbers rows from 1; ids from a damaged page, or none, are not believed
        a = lo if isinstance(lo, int) and -self._BLOCK <= lo <= 1 else 1
        if not (isinstance(hi, int) and a <= hi <= a + size):
            hi = None  # then as far as the rows seen so far say the file can hold
        seen, seen_bytes = 0, 0
        start = a
        empty = 0  # blocks in a row without a readable row
        while a <= (
            hi if hi is not None else start + 2 * size // (16 + seen_bytes // max(seen, 1))
        ):
            rows = self._rows(a, a + self._BLOCK)
            a += self._BLOCK
            empty = 0 if rows else empty + 1
            if hi is None and empty > 2:
                break  # SQLite reaches no more rows: what is left is read from the pages
            for rid, tid, stamp, data in rows:
                if (
                    isinstance(rid, int)
                    and a - self._BLOCK <= rid < a
                    and isinstance(tid, int)
                    and isinstance(stamp, int)
                    and isinstance(data, bytes)
                ):
                    found.add(stamp, tid, 0, rid, rid)
                    seen += 1
                    seen_bytes += len(data)
                else:
                    self.bad_rows += 1
        ids = found.array(4)
        if self.bad_rows or (ids.size and (ids[0] != 1 or ids[-1] != ids.size)):
            self.damaged = True  # rows SQLite does not reach, or rows that are not messages

    def _scan(self, pages: _Pages, found: _Found) -> None:
        """The rows of the table pages that SQLite did not deliver, in found (source 1, where:
        the cell's file offset, extra: the row id); topics it did not read."""
        have = set(found.array(4).tolist())
        topics, rows = pages.scan(have, topics_read=bool(self.channels))
        for tid, key in topics.items():
            self.channels.setdefault(tid, key)
        first: dict[int, tuple[int, int, int, int]] = {}
        conflicts: set[int] = set()
        for row in rows:
            rid = row[0]
            if rid in have:
                continue
            twin = first.setdefault(rid, row)
            if twin is not row and (
                twin[1:3] != row[1:3] or pages.data(twin[3]) != pages.data(row[3])
            ):
                conflicts.add(rid)  # a page written over another, or damage: neither is sure
        for rid, (_, tid, stamp, c) in first.items():
            if rid not in conflicts:
                found.add(stamp, tid, 1, c, rid)
        name = self.path.name
        if pages.overflow_lost:
            self.tally.note(f'{pages.overflow_lost} rows of {name} lost with overflow pages')
        if conflicts:
            self.tally.note(f'{len(conflicts)} row ids of {name} found twice, left out')
        if len(first) > len(conflicts):
            self.tally.note(
                f'{len(first) - len(conflicts)} rows of {name} read from its pages directly '
                '(SQLite does not reach them)'
            )

    def _ordered(self, found: _Found, pages: _Pages | None) -> Iterator[RawBlock]:
        """The second pass: the rows in bag order (timestamp, then row id), data read a batch
        at a time; a stretch of row ids found in neither pass counts as a chunk lost."""
        ids = np.unique(found.array(4))
        if ids.size:
            self.tally.chunks_lost += int(np.count_nonzero(np.diff(ids) > 1)) + int(ids[0] > 1)
        order, unknown = found.order(self.channels, tie=found.array(4))
        self.bad_rows += unknown
        if self.bad_rows:
            self.tally.note(f'{self.bad_rows} rows of {self.path.name} are not messages')
        lost = [0]

        def fetch(
            source: NDArray[np.int64], where: NDArray[np.int64], _: NDArray[np.int64]
        ) -> list[bytes | None]:
            out: list[bytes | None] = [None] * source.size
            sql = np.flatnonzero(source == 0)
            got = self._select(where[sql]) if sql.size else {}
            for i, rid in zip(sql.tolist(), where[sql].tolist(), strict=True):
                out[i] = got.get(rid)
            if pages is not None:
                for i in np.flatnonzero(source == 1).tolist():
                    out[i] = pages.data(int(where[i]))
            lost[0] += out.count(None)
            return out

        yield from found.blocks(order, self.channels, fetch)
        if lost[0]:
            self.tally.note(f'{lost[0]} rows of {self.path.name} could not be read again')

    def _select(self, ids: NDArray[np.int64]) -> dict[int, bytes]:
        """The data of the rows of these ids (all read in the first pass), by runs of
        consecutive ids; a run that SQLite no longer reads is read row by row."""
        ids = np.unique(ids)
        got: dict[int, bytes] = {}
        con = self._cons[0]
        for run in np.split(ids, np.flatnonzero(np.diff(ids) != 1) + 1):
            lo, hi = int(run[0]), int(run[-1])
            try:
                rows = con.execute(
                    'SELECT id, data FROM messages WHERE id >= ? AND id <= ?', (lo, hi)
                ).fetchall()
            except _sql_errors():
                rows = []
                for rid in run.tolist():
                    with contextlib.suppress(*_sql_errors()):
                        rows += con.execute(
                            'SELECT id, data FROM messages WHERE id = ?', (rid,)
                        ).fetchall()
            got.update((r, d) for r, d in rows if isinstance(d, bytes))
        return got


def unzstd(blocks: Iterator[RawBlock], tally: Tally) -> Iterator[RawBlock]:
    """The blocks of a bag whose messages are zstd-compressed one by one (compression_mode
    message), decompressed; a message that does not decompress is left out."""
    import zstandard

    lost = 0
    for keys, datas, logs in blocks:
        out: list[bytes] = []
        keep: list[int] = []
        for i, data in enumerate(datas):
            try:  # a streaming decompressor: frames need not state their size
                out.append(zstandard.ZstdDecompressor().decompressobj().decompress(data))
                keep.append(i)
            except (zstandard.ZstdError, ValueError):
                lost += 1
        if keep:
            yield [keys[i] for i in keep], out, logs[keep]
    if lost:
        tally.note(f'{lost} messages do not decompress')


def storage_reader(path: Path, tally: Tally) -> McapFile | SqliteFile:
    """The salvage reader for a storage file, by its suffix."""
    if path.suffix == '.mcap':
        return McapFile(path, tally)
    if path.suffix == '.db3':
        return SqliteFile(path, tally)
    raise SalvageError(f'cannot salvage {path.name}: expected a .mcap or .db3 file')
