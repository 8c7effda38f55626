"""Reorder buffer: holds a stream's samples for ``latency``, then releases them sorted.

Symbols: stamps (n,) int [ns]; each sample carries the rows of one or more value arrays
(``(n, ...)`` each, e.g. positions and quaternions), moved with its stamp.

A sample is released once the newest stamp is more than ``latency_ns`` after it (or at a
flush). A sample whose stamp is at or before the last one released comes too late to be
put in order: it is rejected as ``<prefix>_out_of_order``. Of samples with equal stamps the
first pushed is kept, the others are rejected as ``<prefix>_duplicate``.

Numpy only (part of the ROS-free core).
"""

from __future__ import annotations

from collections import Counter

import numpy as np
from numpy.typing import NDArray

__all__ = ['ReorderBuffer']


class ReorderBuffer:
    """Holds samples until ``latency_ns`` has passed (in stamp time), releases them sorted.

    ``widths`` gives the trailing shape of each value array, e.g. ``((3,), (4,))``.
    Rejections are counted in ``rejected`` (shared with the caller).
    """

    def __init__(
        self,
        widths: tuple[tuple[int, ...], ...],
        latency_ns: int,
        rejected: Counter,
        prefix: str,
    ) -> None:
        self._latency = latency_ns
        self._stamps = np.zeros(0, np.int64)
        self._values = tuple(np.zeros((0, *w)) for w in widths)
        self._released_until: int | None = None  # newest stamp released [ns]
        self._rejected = rejected
        self._prefix = prefix

    def push(self, stamps: NDArray[np.int64], *values: NDArray[np.float64]) -> None:
        """Samples in any order; ``values`` one array per width, each with len(stamps) rows."""
        if stamps.size == 0:
            return
        if self._released_until is not None:
            late = stamps <= self._released_until
            self._rejected[f'{self._prefix}_out_of_order'] += int(late.sum())
            stamps, values = stamps[~late], tuple(v[~late] for v in values)
        if (
            stamps.size
            and np.all(np.diff(stamps) > 0)
            and (self._stamps.size == 0 or stamps[0] > self._stamps[-1])
        ):  # in order and after the held ones (the common case): nothing to sort or drop
            self._stamps = np.concatenate([self._stamps, stamps])
            pairs = zip(self._values, values, strict=True)
            self._values = tuple(np.concatenate([held, new]) for held, new in pairs)
            return
        all_stamps = np.concatenate([self._stamps, stamps])
        order = np.argsort(all_stamps, kind='stable')  # stable: the first pushed stays first
        all_stamps = all_stamps[order]
        dup = np.zeros(all_stamps.size, bool)
        dup[1:] = all_stamps[1:] == all_stamps[:-1]
        self._rejected[f'{self._prefix}_duplicate'] += int(dup.sum())
        keep = order[~dup]
        self._stamps = all_stamps[~dup]
        pairs = zip(self._values, values, strict=True)
        self._values = tuple(np.concatenate([held, new])[keep] for held, new in pairs)

    def release(self, flush: bool) -> tuple[NDArray[np.int64], tuple[NDArray[np.float64], ...]]:
        """Sorted samples older than the newest by more than the latency (all if ``flush``)."""
        if flush:
            n = self._stamps.size
        else:
            # held stamps s with s <= newest - latency
            n = (
                int(np.searchsorted(self._stamps, self._stamps[-1] - self._latency, 'right'))
                if self._stamps.size
                else 0
            )
        out_s, self._stamps = self._stamps[:n], self._stamps[n:]
        out_v = tuple(v[:n] for v in self._values)
        self._values = tuple(v[n:] for v in self._values)
        if n:
            self._released_until = int(out_s[-1])
        return out_s, out_v

    def __len__(self) -> int:
        return int(self._stamps.size)

    @property
    def stamps(self) -> NDArray[np.int64]:
        """The held stamps, sorted (not released yet)."""
        return self._stamps

    def reset(self) -> None:
        """Forget held samples and the release frontier (a stream that starts over)."""
        self._stamps = self._stamps[:0]
        self._values = tuple(v[:0] for v in self._values)
        self._released_until = None
