"""One input stream of the :class:`~fayet_ros.pipeline.identifier.Identifier`: its buffered
arrays and its data clock.

The data clock is the median stamp of the stream's newest ``CLOCK_SAMPLES`` messages (in
arrival order), so that a lone far-off stamp (garbage, a clock glitch) neither ends a window
early nor moves the window grid (the preprocessor itself rejects such a stamp as
``*_stamp_outlier``, and tells a real jump back in time, a looped bag, from it).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.stamps import NS
from fayet_ros.preprocess.batches import Poses, Wrenches

__all__ = ['CLOCK_SAMPLES', 'Stream', 'as_arrays', 'to_ns', 'stamp_rate', 'upper_median']


# The data clock of a stream is the median stamp of its newest this many messages: a lone
# far-off stamp (fewer than half of them) never becomes the clock
CLOCK_SAMPLES = 9


def stamp_rate(stamps: NDArray[np.int64]) -> float:
    """Messages per second of header-stamp time [Hz]."""
    if stamps.size < 2:
        return float('nan')
    span = float(stamps.max() - stamps.min()) / NS
    return (stamps.size - 1) / span if span > 0 else float('nan')


def to_ns(seconds: float) -> int:
    return int(round(seconds * NS))


def upper_median(x: NDArray[np.int64]) -> int:
    return int(np.sort(x)[x.size // 2])


class Stream:
    """Buffered arrays of one input stream and its data clock."""

    def __init__(self, width: int) -> None:
        self.width = width
        self._stamps: list[NDArray[np.int64]] = []
        self._values: list[NDArray[np.float64]] = []
        self.buffered = 0
        self.recent = np.zeros(0, np.int64)  # newest stamps, arrival order (the clock)

    def clocks(self, stamps: NDArray[np.int64]) -> NDArray[np.int64]:
        """The data clock after each of ``stamps`` (arrival order), following ``recent``."""
        k = CLOCK_SAMPLES
        hist = self.recent[-(k - 1) :]
        both = np.concatenate([hist, stamps])
        out = np.empty(stamps.size, np.int64)
        # the first ones, while fewer than k stamps are known: the upper median of them all
        start = max(k - 1 - hist.size, 0)
        for i in range(min(start, stamps.size)):
            out[i] = upper_median(both[: hist.size + i + 1])
        if stamps.size > start:
            windows = np.lib.stride_tricks.sliding_window_view(both, k)
            out[start:] = np.partition(windows, k // 2, axis=1)[-(stamps.size - start) :, k // 2]
        return out

    @property
    def clock(self) -> int | None:
        return upper_median(self.recent) if self.recent.size else None

    def add(self, stamps: NDArray[np.int64], values: NDArray[np.float64]) -> None:
        if stamps.size == 0:
            return
        self._stamps.append(stamps)
        self._values.append(values)
        self.buffered += stamps.size
        self.recent = np.concatenate([self.recent, stamps])[-CLOCK_SAMPLES:]

    def take(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Everything buffered (emptied)."""
        if not self._stamps:
            return np.zeros(0, np.int64), np.zeros((0, self.width))
        stamps, values = np.concatenate(self._stamps), np.concatenate(self._values)
        self._stamps, self._values, self.buffered = [], [], 0
        return stamps, values

    def reset_clock(self) -> None:
        self.recent = self.recent[:0]

    def shift(self, delta_ns: int) -> None:
        """The buffered stamps moved by ``delta_ns`` (a new clock offset)."""
        self._stamps = [s + delta_ns for s in self._stamps]
        self.recent = self.recent + delta_ns

    def clear(self) -> None:
        self._stamps, self._values, self.buffered = [], [], 0
        self.reset_clock()


def as_arrays(batch: Poses | Wrenches | None, kind: str) -> tuple[NDArray, NDArray]:
    if batch is None:
        return np.zeros(0, np.int64), np.zeros((0, 7 if kind == 'pose' else 6))
    stamps = np.asarray(batch.stamps, dtype=np.int64).reshape(-1)
    if kind == 'pose':
        parts = [batch.positions, batch.quaternions]  # type: ignore[union-attr]
    else:
        parts = [batch.forces, batch.torques]  # type: ignore[union-attr]
    values = np.concatenate(
        [np.asarray(p, dtype=np.float64).reshape(-1, p.shape[-1]) for p in map(np.asarray, parts)],
        axis=1,
    )
    if values.shape[0] != stamps.shape[0]:
        raise ValueError(
            f'Expected as many {kind} stamps as values, got {stamps.shape[0]} and '
            f'{values.shape[0]}.'
        )
    return stamps, values
