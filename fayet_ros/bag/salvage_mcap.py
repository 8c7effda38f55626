"""A damaged or unfinished MCAP file read record by record (:class:`McapFile`).

Records are read in file order with the ``mcap`` library's ``StreamReader`` (``Chunk``,
``Schema``, ``Channel`` parsing) and its summary reader (``make_reader(...).get_summary()``,
for the channels of a file whose end is intact). What the library does not do is written
here:

- check each top-level record before the stream reader takes it (a known opcode, a length
  that fits in the file, the reader ending exactly at the record's end): the library skips
  unknown opcodes and trusts lengths, so garbage would send it anywhere;
- resynchronise after an unreadable stretch: the next offset where a Chunk record header is
  consistent (its length equals its fields' sizes, known compression, start <= end), or a
  Message record of a known channel followed by another plausible record;
- read a chunk cut short by the end of the file (the library drops it whole), decompressing
  as much as is there (zstd and lz4 streaming decompression of a prefix);
- walk the records inside a chunk checking each (the library's ``breakup_chunk`` stops at
  the first bad record and trusts lengths and times): a Message is kept when its length fits
  and its log time lies in the chunk's time range; the message just before a damaged
  stretch is dropped too (the damage may have begun inside it). Message headers are read
  with ``struct`` after the layout of ``mcap.records.Message``, not as a record object each.

The second pass (:mod:`fayet_ros.bag.salvage`) decompresses a chunk again to fetch its
messages' bytes, the last few kept.
"""

from __future__ import annotations

from collections.abc import Iterator
import io
from pathlib import Path
import struct
from typing import TYPE_CHECKING, Any
import zlib

import numpy as np
from numpy.typing import NDArray

from fayet_ros.bag.damage import Tally
from fayet_ros.bag.salvage import Found, RawBlock, SalvageError

if TYPE_CHECKING:
    import mmap

__all__ = ['MAGIC', 'McapFile']


MAGIC = b'\x89MCAP0\r\n'
_SCHEMA, _CHANNEL, _MESSAGE, _CHUNK = 0x03, 0x04, 0x05, 0x06
_KNOWN_OPS = frozenset(range(0x01, 0x10))  # MCAP opcodes 0x01 (Header) .. 0x0F (DataEnd)
_COMPRESSIONS = (b'', b'lz4', b'zstd')
_U64 = struct.Struct('<Q')
_MSG_HEAD = struct.Struct('<HIQQ')  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct('<QQQII')  # start, end, uncompressed size, crc, compression len
_PIECE = 1 << 12  # streaming decompression feeds this many bytes at a time
_SCAN_WINDOW = 1 << 20
_CACHED_CHUNKS = 4  # decompressed chunks kept in the second pass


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
                found = Found()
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
