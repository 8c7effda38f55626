"""Damaged or unfinished rosbag2 storage files read record by record: what is intact, in bag
order, and a report of what was lost.

A recorder that dies leaves an MCAP file without its summary and index (rosbags refuses it:
"File end magic is invalid."), a stretch of garbage leaves a chunk or an index unreadable, a
damaged disk leaves bad SQLite pages. :mod:`fayet_ros.bag.source` reads such a bag through
the salvage readers of :mod:`fayet_ros.bag.salvage_mcap` and
:mod:`fayet_ros.bag.salvage_sqlite`; nothing here knows PoseStamped or arrays of poses.

Messages come out in bag order (log time, then file order; for SQLite, then row id), as the
indexed read gives them, whatever the order of the file (chunks or pages swapped, a bag
written topic by topic, rows found on pages): each reader makes two passes. The first walks
the file and keeps each intact message as numbers only (:class:`Found`), the second sorts
them and fetches their bytes a batch at a time, so memory holds five integers a message, not
the messages. Channel and topic ids are resolved after the first pass: a Channel record that
comes after its messages in the file still names them.

The report is a :class:`fayet_ros.bag.damage.Tally` the readers count into: ``chunks_lost``
(MCAP chunks damaged or cut short, wholly or in part; stretches of SQLite row ids found by
no read), ``bytes_skipped`` (file bytes passed over unread, the unreadable part of a damaged
chunk's records, the bytes an SQLite header says are missing at the end). A bag whose
metadata.yaml says ``compression_mode: message`` has each message zstd-compressed on its own:
:func:`unzstd` decompresses what was salvaged. Errors: :class:`SalvageError`, one line, when
nothing of a file can be read as a bag.
"""

from __future__ import annotations

from array import array
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fayet_ros.bag.damage import Tally

__all__ = ['Found', 'RawBlock', 'SalvageError', 'unzstd']


_BATCH = 8192  # messages fetched at a time in the second pass


# (topic, msgtype) of each message, its CDR bytes, log times [ns]: consecutive messages
RawBlock = tuple[list[tuple[str, str]], list[bytes], NDArray[np.int64]]


class SalvageError(Exception):
    """Nothing of a storage file can be read as a bag (one line)."""


class Found:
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
