"""Serialized messages left where a read found them: :class:`Packed`, a sequence of bytes
whose items are (buffer, start, length) triples, so that a read does not cut out and join
again each message's bytes on its way to the vectorised decoders (numpy only).

A ``Packed`` is what the indexed MCAP path yields for a block's CDR bytes (the buffers are its
decompressed chunks); everything that takes a list of bytes takes it (indexing and iteration
give bytes), and :func:`fayet_ros.bag.cdr.decode_stamped` reads messages of one length as
rows of a 2-D array without a copy per message (:meth:`Packed.rows`).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import overload

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

__all__ = ['Packed', 'lengths_of', 'concat']


class Packed(Sequence[bytes]):
    """Message i is ``bufs[which[i]][starts[i] : starts[i] + lengths[i]]``."""

    __slots__ = ('bufs', 'which', 'starts', 'lengths')

    def __init__(
        self,
        bufs: list[bytes],
        which: NDArray[np.int64],
        starts: NDArray[np.int64],
        lengths: NDArray[np.int64],
    ) -> None:
        self.bufs, self.which, self.starts, self.lengths = bufs, which, starts, lengths

    def __len__(self) -> int:
        return int(self.starts.size)

    @overload
    def __getitem__(self, i: int) -> bytes: ...

    @overload
    def __getitem__(self, i: slice) -> Packed: ...

    def __getitem__(self, i: int | slice) -> bytes | Packed:
        if isinstance(i, slice):
            return Packed(self.bufs, self.which[i], self.starts[i], self.lengths[i])
        s = int(self.starts[i])
        return self.bufs[int(self.which[i])][s : s + int(self.lengths[i])]

    def __iter__(self) -> Iterator[bytes]:
        bufs = self.bufs
        for b, s, n in zip(
            self.which.tolist(), self.starts.tolist(), self.lengths.tolist(), strict=True
        ):
            yield bufs[b][s : s + n]

    def take(self, rows: NDArray[np.intp]) -> Packed:
        """The messages at rows."""
        return Packed(self.bufs, self.which[rows], self.starts[rows], self.lengths[rows])

    def rows(self, rows: NDArray[np.intp], length: int) -> NDArray[np.uint8]:
        """The messages at rows, all of this length, as a (len(rows), length) uint8 array
        (read-only)."""
        which, starts = self.which[rows], self.starts[rows]
        if not rows.size:
            return np.empty((0, length), np.uint8)
        cuts = (np.flatnonzero(which[1:] != which[:-1]) + 1).tolist()
        if not cuts:
            return _gather(self.bufs[int(which[0])], starts, length)
        out = np.empty((rows.size, length), np.uint8)
        for a, b in zip([0, *cuts], [*cuts, rows.size], strict=True):  # runs of one buffer
            out[a:b] = _gather(self.bufs[int(which[a])], starts[a:b], length)
        return out


def _gather(buf: bytes, starts: NDArray[np.int64], length: int) -> NDArray[np.uint8]:
    flat = np.frombuffer(buf, np.uint8)
    first = int(starts[0])
    if starts.size == 1 or (starts[1:] - starts[:-1] == length).all():  # back to back: a view
        return flat[first : first + starts.size * length].reshape(starts.size, length)
    return sliding_window_view(flat, length)[starts]


def lengths_of(raws: Sequence[bytes]) -> NDArray[np.int64]:
    """The byte length of each message."""
    if isinstance(raws, Packed):
        return raws.lengths
    return np.fromiter(map(len, raws), dtype=np.int64, count=len(raws))


def concat(parts: list[Packed]) -> Packed:
    """The messages of parts one after the other (holding only the buffers they are in)."""
    if len(parts) == 1:
        return parts[0]
    bufs: list[bytes] = []
    index: dict[int, int] = {}  # id of a buffer -> its number in bufs
    which = []
    for p in parts:
        for b in p.bufs:
            if id(b) not in index:
                index[id(b)] = len(bufs)
                bufs.append(b)
        lut = np.array([index[id(b)] for b in p.bufs], np.int64)
        which.append(lut[p.which] if p.which.size else p.which)
    number = np.concatenate(which)
    used = np.flatnonzero(np.bincount(number))  # np.unique would load numpy.ma
    if used.size < len(bufs):  # a slice's rest may keep buffers none of its messages is in
        bufs = [bufs[i] for i in used.tolist()]
        number = np.searchsorted(used, number).astype(np.int64)
    return Packed(
        bufs,
        number,
        np.concatenate([p.starts for p in parts]),
        np.concatenate([p.lengths for p in parts]),
    )
