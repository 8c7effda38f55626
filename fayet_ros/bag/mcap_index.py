"""The fast read path of indexed MCAP bags: the one module that uses rosbags' internals.

rosbags' public ``Reader.messages`` builds Python objects for every record of every chunk and
merges the chunks message by message. For an indexed MCAP file this module reads the same
messages with numpy instead: it decompresses each chunk once, locates the wanted messages
through the chunk's MessageIndex records and slices their CDR bytes out, in the order rosbags
yields them. To find the chunks it needs names outside rosbags' public API:
``rosbags.rosbag2.reader.DirectoryReader``, ``rosbags.rosbag2.storage_mcap.McapReader`` (its
``bio``, ``chunks``, ``connections``), the chunk index fields (``chunk_start_offset``,
``message_start_time``, ``message_end_time``, ``compression``, ``compressed_size``,
``uncompressed_size``, ``message_index_offsets``, ``channel_count``), ``storage_mcap.decompress``
and ``Reader.storage``. Nothing else in the package touches them.

Contract with its caller, :mod:`fayet_ros.bag.source` (a rosbags upgrade may cost speed,
never correctness):

- :func:`probe` returns an :class:`IndexedMcap`, or None when this path does not apply
  (not MCAP, per-message compression, no chunk index, or the internals are not as expected:
  a failed import, a missing attribute, a field of another type, a chunk header at
  ``chunk_start_offset`` that does not match the index). The caller then reads through
  ``Reader.messages``. The probe decodes the first chunk and checks it against its index;
  that work is kept and not repeated by :meth:`IndexedMcap.blocks`.
- :class:`IndexDamage` (from :func:`probe` or while reading) means the file is damaged (a
  truncated or undecodable chunk, an index that does not match the records): the caller
  must not fall back to ``Reader.messages``, which ignores the indexes and would silently
  skip a damaged record; the caller goes on with :mod:`fayet_ros.bag.salvage`, which reports
  what it lost.
- :class:`InternalsChanged` while reading means an error that only a change of rosbags can
  cause (AttributeError, TypeError, KeyError, ImportError, NameError): the caller continues
  through ``Reader.messages`` after the messages already delivered.

MCAP records used (all integers little-endian; see the MCAP specification):
Chunk = op 0x06, length u64, message_start_time u64, message_end_time u64,
uncompressed_size u64, uncompressed_crc u32, compression (u32 length + bytes),
records (u64 length + bytes); MessageIndex = op 0x07, length u64, channel_id u16,
records (u32 length + (log_time u64, offset u64)*); Message = op 0x05, length u64,
channel_id u16, sequence u32, log_time u64, publish_time u64, data.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any, NamedTuple, cast

import numpy as np
from numpy.typing import NDArray

try:  # internals: a rosbags without them disables this path, it does not break reading
    from rosbags.rosbag2.reader import DirectoryReader
    from rosbags.rosbag2.storage_mcap import McapReader
    from rosbags.rosbag2.storage_mcap import decompress as mcap_decompress
except Exception:  # ImportError, AttributeError, or anything a changed module raises
    # (the names stand for "not there": probe() then finds the path not applicable)
    DirectoryReader = McapReader = mcap_decompress = None  # type: ignore[misc,assignment]

__all__ = ['IndexDamage', 'IndexedMcap', 'InternalsChanged', 'probe']

# (codes of the topics, CDR bytes, log times [ns] (int64)) of consecutive messages, in bag order
Block = tuple[list[int], list[bytes], NDArray[np.int64]]

# What a change of rosbags' internals raises; anything else reading the file is damage.
_INTERNALS_ERRORS = (AttributeError, TypeError, KeyError, ImportError, NameError)

_CHUNK_INT_FIELDS = (
    'message_start_time',
    'message_end_time',
    'chunk_start_offset',
    'compressed_size',
    'uncompressed_size',
)


class IndexDamage(Exception):
    """The MCAP file is damaged where the indexed read looked (one line, with an offset)."""


class InternalsChanged(Exception):
    """rosbags' internals are not what this module expects (raised while reading)."""


def _u64_at(buf: NDArray[np.uint8], offsets: NDArray[np.int64], shift: int) -> NDArray:
    """Little-endian uint64 at offsets + shift of buf, as int64 (values < 2**63 here)."""
    cols = buf[offsets[:, None] + (shift + np.arange(8))]
    return cols.view('<u8')[:, 0].astype(np.int64)


class _Located(NamedTuple):
    """One decoded chunk: its records, and per located message the log time, the record's
    offset in the records, the end of its data and its channel; indexed: the number of index
    entries before the time-range filter."""

    records: bytes
    log: NDArray[np.int64]
    off: NDArray[np.int64]
    end: NDArray[np.int64]
    chan: NDArray[np.int64]
    indexed: int


def _chunk_messages(st: Any, chunk: Any, channels: list[int]) -> _Located:
    """Decompress one MCAP chunk and locate the messages of channels through its indexes
    (only those inside the chunk's time range, as rosbags yields them); damage raises
    IndexDamage."""
    bio = st.bio
    start = chunk.chunk_start_offset
    # Chunk record: op u8, len u64, start u64, end u64, size u64, crc u32, compression str,
    # records len u64, records (the same offsets rosbags' msgsrc uses).
    bio.seek(start + 9 + 24)
    crc = int.from_bytes(bio.read(4), 'little')
    bio.seek(start + 9 + 40 + len(chunk.compression))
    compressed = bio.read(chunk.compressed_size)
    if len(compressed) != chunk.compressed_size:
        raise IndexDamage(f'truncated MCAP chunk at offset {start}')
    try:
        records = mcap_decompress(compressed, chunk.compression, chunk.uncompressed_size, crc)
    except _INTERNALS_ERRORS:
        raise
    except Exception as err:  # rosbags' ReaderError (size, checksum), lz4 / zstd errors
        raise IndexDamage(f'undecodable MCAP chunk at offset {start}: {err}') from err
    if not isinstance(records, (bytes, bytearray, memoryview)):
        raise TypeError(f'decompress returned {type(records).__name__}')
    buf = np.frombuffer(records, np.uint8)
    logs, offs, chans = [], [], []
    for cid in channels:
        if not chunk.channel_count.get(cid, 0):
            continue
        # MessageIndex record: op 0x07, len u64, channel u16, records len u32, (log u64, off u64)*
        index_at = chunk.message_index_offsets[cid]
        bio.seek(index_at)
        head = bio.read(15)
        size = int.from_bytes(head[11:15], 'little')
        entries = bio.read(size)
        if (
            len(head) != 15
            or head[0] != 0x07
            or int.from_bytes(head[9:11], 'little') != cid
            or len(entries) != size
            or size % 16
        ):
            raise IndexDamage(f'damaged MCAP message index at offset {index_at}')
        index = np.frombuffer(entries, '<u8').reshape(-1, 2).astype(np.int64)
        logs.append(index[:, 0])
        offs.append(index[:, 1])
        chans.append(np.full(index.shape[0], cid, np.int64))
    log = np.concatenate(logs) if logs else np.empty(0, np.int64)
    off = np.concatenate(offs) if offs else np.empty(0, np.int64)
    chan = np.concatenate(chans) if chans else np.empty(0, np.int64)
    # Message record at off: op 0x05, len u64, channel u16, seq u32, log u64, publish u64, data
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
    indexed = int(log.size)
    # rosbags yields only messages inside the chunk's declared time range
    keep = (log >= chunk.message_start_time) & (log <= chunk.message_end_time)
    if not keep.all():
        log, off, end, chan = log[keep], off[keep], end[keep], chan[keep]
    return _Located(bytes(records), log, off, end, chan, indexed)


def _check_chunk_info(chunk: Any) -> None:
    """TypeError unless chunk has the fields of rosbags 0.11's ChunkInfo with their types."""
    for name in _CHUNK_INT_FIELDS:
        value = getattr(chunk, name)
        if not isinstance(value, int) or isinstance(value, bool):
            raise TypeError(f'chunk.{name} is {type(value).__name__}')
    if not isinstance(chunk.compression, str):
        raise TypeError(f'chunk.compression is {type(chunk.compression).__name__}')
    for name in ('message_index_offsets', 'channel_count'):
        value = getattr(chunk, name)
        if not isinstance(value, dict) or not all(
            isinstance(k, int) and isinstance(v, int) for k, v in value.items()
        ):
            raise TypeError(f'chunk.{name} is not a dict of int')


def _header_matches(st: Any, chunk: Any) -> bool:
    """Whether the Chunk record at chunk.chunk_start_offset carries chunk's times and size."""
    st.bio.seek(chunk.chunk_start_offset)
    head = st.bio.read(9 + 24)
    want = (chunk.message_start_time, chunk.message_end_time, chunk.uncompressed_size)
    return (
        len(head) == 33
        and head[0] == 0x06
        and tuple(int.from_bytes(head[9 + 8 * k : 17 + 8 * k], 'little') for k in range(3)) == want
    )


class IndexedMcap:
    """The indexed MCAP storage files behind one open rosbags Reader (see :func:`probe`)."""

    def __init__(self, storages: list[Any]) -> None:
        self.storages = storages
        # the probe's decoded first chunk: (storage number, chunk offset) -> located messages
        self._decoded: dict[tuple[int, int], _Located] = {}

    def channel_ids(self, wanted: dict[tuple[str, str], int]) -> list[dict[int, int]]:
        """Per storage file: channel id -> code, for the (topic, msgtype) keys of wanted."""
        return [
            {
                c.id: wanted[(c.topic, c.msgtype)]
                for c in st.connections
                if (c.topic, c.msgtype) in wanted
            }
            for st in self.storages
        ]

    def blocks(
        self,
        wanted: dict[tuple[str, str], int],
        start: int | None = None,
        stop: int | None = None,
    ) -> Iterator[Block]:
        """Blocks of the messages of wanted ((topic, msgtype) -> code) with log times in
        [start, stop), in the order of rosbags' ``Reader.messages(connections, start, stop)``;
        raises IndexDamage or InternalsChanged."""
        lo = -1 if start is None else start
        hi = 2**64 if stop is None else stop
        try:
            yield from self._blocks(wanted, lo, hi)
        except IndexDamage:
            raise
        except _INTERNALS_ERRORS as err:
            raise InternalsChanged(f'{type(err).__name__}: {err}') from err

    def _located(self, no: int, st: Any, chunk: Any, channels: list[int]) -> _Located:
        cached = self._decoded.pop((no, chunk.chunk_start_offset), None)
        if cached is None:
            return _chunk_messages(st, chunk, channels)
        keep = np.isin(cached.chan, channels)
        return _Located(
            cached.records,
            cached.log[keep],
            cached.off[keep],
            cached.end[keep],
            cached.chan[keep],
            cached.indexed,
        )

    def _blocks(self, wanted: dict[tuple[str, str], int], lo: int, hi: int) -> Iterator[Block]:
        """rosbags' Reader.messages merges the chunks of one storage file by
        (log time, chunk offset, record order), building Python objects for every record;
        this yields the same messages in the same order. A chunk is held only until every
        message before the next chunk's start time has been yielded, so memory stays
        O(MCAP chunk)."""
        for st_no, (st, codes) in enumerate(
            zip(self.storages, self.channel_ids(wanted), strict=True)
        ):
            channels = list(codes)
            chunks = sorted(
                (
                    c
                    for c in st.chunks
                    if any(c.channel_count.get(cid, 0) for cid in codes)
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
                records, log, off, end, chan, _ = self._located(st_no, st, chunk, channels)
                if chunk.message_start_time < lo or chunk.message_end_time >= hi:
                    keep = (log >= lo) & (log < hi)
                    log, off, end, chan = log[keep], off[keep], end[keep], chan[keep]
                held[no] = records
                start = np.full(log.size, chunk.chunk_start_offset, np.int64)
                number = np.full(log.size, no, np.int64)
                fresh = (log, start, off, end, chan, number)
                pending = [np.concatenate([a, b]) for a, b in zip(pending, fresh, strict=True)]
                # bag order: (log time, chunk offset, record offset)
                order = np.lexsort((pending[2], pending[1], pending[0]))
                pending = [a[order] for a in pending]
                if no + 1 < len(chunks):
                    ready = int(np.searchsorted(pending[0], chunks[no + 1].message_start_time))
                else:
                    ready = pending[0].size
                if ready:
                    offs, ends = pending[2][:ready].tolist(), pending[3][:ready].tolist()
                    if len(held) == 1:
                        datas = [records[o + 31 : e] for o, e in zip(offs, ends, strict=True)]
                    else:
                        nos = pending[5][:ready].tolist()
                        datas = [
                            held[n][o + 31 : e] for o, e, n in zip(offs, ends, nos, strict=True)
                        ]
                    yield code_of[pending[4][:ready]].tolist(), datas, pending[0][:ready]
                pending = [a[ready:] for a in pending]
                for n in set(held) - set(pending[5].tolist()):
                    del held[n]


def probe(reader: Any, wanted: dict[tuple[str, str], int] | None = None) -> IndexedMcap | None:
    """The indexed MCAP storages behind an open rosbags Reader, or None when this path does
    not apply (then read through ``reader.messages``); IndexDamage if the file is damaged.

    wanted ((topic, msgtype) -> code, as for :meth:`IndexedMcap.blocks`) narrows the check of
    the first chunk to the channels that will be read (all of them when none is in it).
    """
    try:
        return _probe(reader, wanted or {})
    except IndexDamage:
        raise
    except Exception:  # internals not as expected: never an error, only the slower path
        return None


def _probe(reader: Any, wanted: dict[tuple[str, str], int]) -> IndexedMcap | None:
    if McapReader is None or DirectoryReader is None or mcap_decompress is None:
        return None
    storage = reader.storage
    if isinstance(storage, McapReader):
        storages = [storage]
    elif isinstance(storage, DirectoryReader):
        if storage.metadata.compression_mode == 'message':
            return None  # each message's data is compressed on its own
        storages = cast('list[McapReader]', list(storage.storages))
    else:
        return None  # sqlite3
    if not storages:
        return None
    for st in storages:
        if not isinstance(st, McapReader) or st.bio is None:
            return None
        if not (callable(st.bio.seek) and callable(st.bio.read)):
            return None
        if not isinstance(st.chunks, list) or not st.chunks:
            return None  # unindexed MCAP: rosbags scans it record by record
        for conn in st.connections:
            if not (
                isinstance(conn.id, int)
                and isinstance(conn.topic, str)
                and isinstance(conn.msgtype, str)
            ):
                return None
        for chunk in st.chunks:
            _check_chunk_info(chunk)
    fast = IndexedMcap(storages)
    # the first chunk of the first file: its header where the index says, then its messages
    st = storages[0]
    first = min(st.chunks, key=lambda c: c.chunk_start_offset)
    if not _header_matches(st, first):
        if not any(_header_matches(s, c) for s in storages for c in s.chunks):
            return None  # no chunk where the index puts it: the fields mean something else
        raise IndexDamage(f'damaged MCAP chunk header at offset {first.chunk_start_offset}')
    channels = [cid for cid in fast.channel_ids(wanted)[0] if first.channel_count.get(cid, 0)]
    channels = channels or sorted(first.channel_count)
    located = _chunk_messages(st, first, channels)
    if located.indexed != sum(first.channel_count.get(cid, 0) for cid in channels):
        return None  # channel_count no longer counts the index entries
    fast._decoded[(0, first.chunk_start_offset)] = located
    return fast
