"""The fast read path of indexed MCAP bags, on the ``mcap`` library's public summary and chunk
index: the same messages as rosbags' ``Reader.messages``, in the same order, without a Python
object per record.

Per storage file, ``mcap.reader.make_reader(...).get_summary()`` gives the channels, their
schemas and the ChunkIndex records; each chunk holding a wanted channel is read as an
``mcap.records.Chunk`` and decompressed once, its MessageIndex records (where the chunk index
points) locate the wanted messages, and numpy slices their CDR bytes out of the chunk.

- :func:`probe` returns None where this path does not apply (sqlite3, per-message or per-file
  compression, no chunk index); the caller then reads through ``Reader.messages``. The probe
  decodes the first chunk and checks it against its index; that work is kept.
- :class:`IndexDamage` (from :func:`probe` or while reading) means the file is damaged where
  the index points: the caller must not fall back to ``Reader.messages`` (it ignores the
  indexes and would skip a damaged record silently) but salvages, reporting what was lost.

MCAP records read here by hand, with numpy (little-endian; the MCAP specification):
MessageIndex = op 0x07, length u64, channel_id u16, records (u32 length + (log_time u64,
offset u64)*); Message = op 0x05, length u64, channel_id u16, sequence u32, log_time u64,
publish_time u64, data.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import suppress
from pathlib import Path
from typing import IO, Any, NamedTuple
import zlib

from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, ChunkIndex
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

from fayet_ros.bag.packed import Packed

__all__ = ['Block', 'IndexDamage', 'IndexedMcap', 'probe']

# (codes of the topics, CDR bytes, log times [ns] (int64)) of consecutive messages, in bag order;
# the bytes a list, or (this path) a Packed
Block = tuple[list[int], Sequence[bytes], NDArray[np.int64]]


class IndexDamage(Exception):
    """The MCAP file is damaged where the indexed read looked (one line, with an offset)."""


def _u64_at(buf: NDArray[np.uint8], offsets: NDArray[np.int64], shift: int) -> NDArray:
    """Little-endian uint64 at offsets + shift of buf, as int64 (values < 2**63 here)."""
    if not offsets.size:
        return np.empty(0, np.int64)
    cols = sliding_window_view(buf, 8)[offsets + shift]  # rows of 8 bytes, no index array
    return cols.view('<u8')[:, 0].astype(np.int64)


class _Located(NamedTuple):
    """One decoded chunk: its records, and per located message the log time, the record's
    offset in the records, the end of its data and its channel."""

    records: bytes
    log: NDArray[np.int64]
    off: NDArray[np.int64]
    end: NDArray[np.int64]
    chan: NDArray[np.int64]


class _Storage:
    """One indexed MCAP file: its channels ((topic, msgtype) by id), its chunk index, and
    per chunk the number of messages of each channel (from the MessageIndex lengths)."""

    def __init__(self, path: Path, stream: IO[bytes], summary: Any) -> None:
        self.path, self.stream = path, stream
        schemas = {sid: s.name for sid, s in summary.schemas.items()}
        self.channels: dict[int, tuple[str, str]] = {
            cid: (c.topic, schemas.get(c.schema_id, '')) for cid, c in summary.channels.items()
        }
        self.chunks: list[ChunkIndex] = list(summary.chunk_indexes)
        self.counts = {c.chunk_start_offset: _channel_counts(c) for c in self.chunks}

    def read_chunk(self, index: ChunkIndex) -> bytes:
        """The decompressed records of the chunk at index (IndexDamage if they cannot be)."""
        at = index.chunk_start_offset
        self.stream.seek(at)
        head = self.stream.read(9)
        if len(head) != 9 or head[0] != 0x06:
            raise IndexDamage(f'damaged MCAP chunk header at offset {at}')
        try:
            chunk = Chunk.read(ReadDataStream(self.stream))
        except Exception as err:  # mcap's EndOfFile, struct.error, UnicodeDecodeError ...
            raise IndexDamage(f'truncated MCAP chunk at offset {at}: {err}') from err
        have = (chunk.message_start_time, chunk.message_end_time, chunk.uncompressed_size)
        want = (index.message_start_time, index.message_end_time, index.uncompressed_size)
        if have != want or len(chunk.data) != index.compressed_size:
            raise IndexDamage(f'damaged MCAP chunk header at offset {at}')
        try:
            records = _decompress(chunk)
        except Exception as err:  # lz4 / zstd errors
            raise IndexDamage(f'undecodable MCAP chunk at offset {at}: {err}') from err
        if len(records) != chunk.uncompressed_size:
            raise IndexDamage(f'undecodable MCAP chunk at offset {at}: size mismatch')
        if chunk.uncompressed_crc and zlib.crc32(records) != chunk.uncompressed_crc:
            raise IndexDamage(f'undecodable MCAP chunk at offset {at}: checksum mismatch')
        return records

    def message_index(self, index: ChunkIndex, cid: int) -> NDArray[np.int64]:
        """(log time, offset) of channel cid's messages in the chunk at index."""
        at = index.message_index_offsets[cid]
        self.stream.seek(at)
        head = self.stream.read(15)
        size = int.from_bytes(head[11:15], 'little')
        entries = self.stream.read(size)
        if (
            len(head) != 15
            or head[0] != 0x07
            or int.from_bytes(head[9:11], 'little') != cid
            or len(entries) != size
            or size % 16
        ):
            raise IndexDamage(f'damaged MCAP message index at offset {at}')
        return np.frombuffer(entries, '<u8').reshape(-1, 2).astype(np.int64)

    def locate(self, index: ChunkIndex, channels: list[int]) -> _Located:
        """Decompress one chunk and locate the messages of channels through its indexes,
        those inside the chunk's time range (as rosbags yields them)."""
        start = index.chunk_start_offset
        records = self.read_chunk(index)
        buf = np.frombuffer(records, np.uint8)
        counts = self.counts[start]
        found = [(cid, self.message_index(index, cid)) for cid in channels if counts.get(cid)]
        log = np.concatenate([e[:, 0] for _, e in found]) if found else np.empty(0, np.int64)
        off = np.concatenate([e[:, 1] for _, e in found]) if found else np.empty(0, np.int64)
        chan = np.concatenate([np.full(len(e), c, np.int64) for c, e in found] or [off])
        if off.size and (off.min() < 0 or off.max() + 31 > buf.size):
            raise IndexDamage(f'MCAP message index points outside the chunk at offset {start}')
        reclen = _u64_at(buf, off, 1)  # >= 2**63 turns negative and fails the checks below
        cid_at = buf[off + 9].astype(np.int64) | (buf[off + 10].astype(np.int64) << 8)
        if off.size and (
            (buf[off] != 0x05).any()
            or (reclen < 22).any()
            or (reclen > buf.size - 9 - off).any()
            or (cid_at != chan).any()
            or (_u64_at(buf, off, 15) != log).any()
        ):
            raise IndexDamage(
                f'MCAP message index does not match the records of the chunk at offset {start}'
            )
        end = off + 9 + reclen
        keep = (log >= index.message_start_time) & (log <= index.message_end_time)
        if not keep.all():
            log, off, end, chan = log[keep], off[keep], end[keep], chan[keep]
        return _Located(records, log, off, end, chan)


def _decompress(chunk: Chunk) -> bytes:
    if chunk.compression == 'zstd':
        import zstandard

        return zstandard.ZstdDecompressor().decompress(
            chunk.data, max_output_size=chunk.uncompressed_size
        )
    if chunk.compression == 'lz4':
        import lz4.frame

        return bytes(lz4.frame.decompress(chunk.data))
    if chunk.compression == '':
        return bytes(chunk.data)
    raise ValueError(f'unsupported compression {chunk.compression!r}')


def _channel_counts(index: ChunkIndex) -> dict[int, int]:
    """Messages per channel of a chunk: each MessageIndex record's length, from the offset of
    the next one (the last ends with the chunk's message index section)."""
    by_offset = sorted((at, cid) for cid, at in index.message_index_offsets.items())
    if not by_offset:
        return {}
    ends = [at for at, _ in by_offset[1:]]
    ends.append(index.chunk_start_offset + index.chunk_length + index.message_index_length)
    counts = {}
    for (at, cid), end in zip(by_offset, ends, strict=True):
        if n := (end - at - 15) // 16:
            counts[cid] = n
    return counts


class IndexedMcap:
    """The indexed MCAP storage files of one bag, opened (see :func:`probe`)."""

    def __init__(self, storages: list[_Storage]) -> None:
        self.storages = storages
        # the probe's decoded first chunk: (storage number, chunk offset) -> located messages
        self._decoded: dict[tuple[int, int], _Located] = {}

    def close(self) -> None:
        for st in self.storages:
            with suppress(Exception):
                st.stream.close()

    def counts(self) -> dict[tuple[str, str], int]:
        """Messages per (topic, msgtype) that the chunk indexes of every file count."""
        counts: dict[tuple[str, str], int] = {}
        for st in self.storages:
            for per_channel in st.counts.values():
                for cid, n in per_channel.items():
                    if (key := st.channels.get(cid)) is not None:  # else not a message of it
                        counts[key] = counts.get(key, 0) + n
        return counts

    def channel_ids(self, wanted: dict[tuple[str, str], int]) -> list[dict[int, int]]:
        """Per storage file: channel id -> code, for the (topic, msgtype) keys of wanted."""
        return [
            {cid: wanted[key] for cid, key in st.channels.items() if key in wanted}
            for st in self.storages
        ]

    def _located(self, no: int, st: _Storage, chunk: ChunkIndex, channels: list[int]) -> _Located:
        cached = self._decoded.pop((no, chunk.chunk_start_offset), None)
        if cached is None:
            return st.locate(chunk, channels)
        keep = np.isin(cached.chan, channels)
        return _Located(
            cached.records, cached.log[keep], cached.off[keep], cached.end[keep], cached.chan[keep]
        )

    def blocks(
        self,
        wanted: dict[tuple[str, str], int],
        start: int | None = None,
        stop: int | None = None,
    ) -> Iterator[Block]:
        """Blocks of the messages of wanted ((topic, msgtype) -> code) with log times in
        [start, stop), in the order of rosbags' ``Reader.messages(connections, start, stop)``:
        file by file, in a file by (log time, chunk offset, record offset). A chunk is held
        only until every message before the next chunk's start time has been yielded, so
        memory stays O(MCAP chunk). Damage raises IndexDamage."""
        lo = -1 if start is None else start
        hi = 2**64 if stop is None else stop
        for st_no, (st, codes) in enumerate(
            zip(self.storages, self.channel_ids(wanted), strict=True)
        ):
            yield from self._file_blocks(st_no, st, codes, lo, hi)

    def _file_blocks(
        self, st_no: int, st: _Storage, codes: dict[int, int], lo: int, hi: int
    ) -> Iterator[Block]:
        channels = list(codes)
        chunks = sorted(
            (
                c
                for c in st.chunks
                if any(st.counts[c.chunk_start_offset].get(cid, 0) for cid in codes)
                and c.message_end_time >= lo
                and c.message_start_time < hi
            ),
            key=lambda c: (c.message_start_time, c.chunk_start_offset),
        )
        code_of = np.zeros(max(codes, default=0) + 1, np.int64)
        code_of[channels] = list(codes.values())
        held: dict[int, bytes] = {}
        pending = [np.empty(0, np.int64) for _ in range(6)]  # log, chunk, off, end, chan, no
        for no, chunk in enumerate(chunks):
            records, log, off, end, chan = self._located(st_no, st, chunk, channels)
            if chunk.message_start_time < lo or chunk.message_end_time >= hi:
                keep = (log >= lo) & (log < hi)
                log, off, end, chan = log[keep], off[keep], end[keep], chan[keep]
            held[no] = records
            begin = np.full(log.size, chunk.chunk_start_offset, np.int64)
            number = np.full(log.size, no, np.int64)
            fresh = (log, begin, off, end, chan, number)
            pending = [np.concatenate([a, b]) for a, b in zip(pending, fresh, strict=True)]
            order = np.lexsort((pending[2], pending[1], pending[0]))
            pending = [a[order] for a in pending]
            if no + 1 < len(chunks):
                ready = int(np.searchsorted(pending[0], chunks[no + 1].message_start_time))
            else:
                ready = pending[0].size
            if ready:
                starts = pending[2][:ready] + 31  # a message's data after its 31-byte head
                nos = pending[5][:ready]
                used = np.flatnonzero(np.bincount(nos))  # np.unique would load numpy.ma
                datas = Packed(
                    [held[n] for n in used.tolist()],
                    np.searchsorted(used, nos).astype(np.int64),
                    starts,
                    pending[3][:ready] - starts,
                )
                yield code_of[pending[4][:ready]].tolist(), datas, pending[0][:ready]
            pending = [a[ready:] for a in pending]
            for n in set(held) - set(pending[5].tolist()):
                del held[n]


def probe(
    paths: list[Path],
    counts: dict[tuple[str, str], int],
    wanted: dict[tuple[str, str], int] | None = None,
) -> IndexedMcap | None:
    """The indexed MCAP files of a bag, opened, or None when this path does not apply;
    IndexDamage if the first chunk is damaged.

    paths: the bag's storage files, taken only when their chunk indexes count the messages
    per (topic, msgtype) of ``counts`` (what the caller's reader will read; else they are
    not the same files). wanted ((topic, msgtype) -> code) narrows the check of the first
    chunk to the channels that will be read (all of them when none is in it).
    """
    if not paths or any(p.suffix != '.mcap' for p in paths):
        return None
    fast = IndexedMcap([])
    try:
        for path in paths:
            stream = path.open('rb')
            try:
                summary = make_reader(stream).get_summary()
            except Exception:  # a summary mcap does not read: rosbags' own read decides
                stream.close()
                fast.close()
                return None
            if summary is None or not summary.chunk_indexes:
                stream.close()
                fast.close()
                return None  # unindexed MCAP: rosbags scans it record by record
            fast.storages.append(_Storage(path, stream, summary))
        if fast.counts() != counts:
            fast.close()
            return None
        st = fast.storages[0]
        first = min(st.chunks, key=lambda c: c.chunk_start_offset)
        in_first = st.counts[first.chunk_start_offset]
        channels = [cid for cid in fast.channel_ids(wanted or {})[0] if in_first.get(cid, 0)]
        located = st.locate(first, channels or sorted(in_first))
    except BaseException:
        fast.close()
        raise
    fast._decoded[(0, first.chunk_start_offset)] = located
    return fast
