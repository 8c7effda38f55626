"""Gaps in a stream's header stamps: the messages that never came.

Symbols: stamps (n,) int [ns], sorted and in one time frame (as :mod:`.reorder` releases
them); ``h`` the stream's nominal interval [ns], the median of the intervals of the first
release that has at least :data:`INTERVALS_FOR_STEP` of them (the rule of :mod:`.poses`, so
that both see the same ``h`` on the pose stream); ``dt`` an interval between consecutive
stamps.

- gap: ``dt > GAP_PERIODS * h``; ``round(dt / h) - 1`` messages are missing in it and
  ``dt - h`` seconds carry no data. One missing message (``dt = 2 h``) is no gap: an
  interval's jitter below ``h / 2`` neither makes a gap of it nor hides one of two messages.
- messages that came but were rejected for their values (non-finite, a zero quaternion) are
  not missing: their stamps are given to :meth:`GapCounter.present` and fill their slots.
- a step back in time (a new epoch, or a stream that starts over below the last stamp seen)
  restarts the count at the new stamps: a jump back is no gap. ``h`` is kept.
- ``expected`` = the stamps seen + the messages missing; ``fraction`` = missing / expected.

The counter outlives one :class:`~fayet_ros.preprocess.preprocessor.Preprocessor`: a gap across a
window, a chunk or a flushed stream end is counted once, where the stamps show it.

Numpy only (part of the ROS-free core).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.stats import median
from fayet_ros.preprocess.stages.poses import INTERVALS_FOR_STEP

__all__ = ['GAP_PERIODS', 'GAP_WARN_FRACTION', 'GapCounter', 'Gaps', 'stream_gaps']

#: An interval longer than this many nominal intervals is a gap (two or more messages missing).
GAP_PERIODS = 2.5
#: More than this share of a stream's expected messages missing is worth a warning.
GAP_WARN_FRACTION = 0.01
# Stamps of rejected messages kept for slots not released yet (more are garbage)
_MAX_PRESENT = 4096


@dataclass(frozen=True)
class Gaps:
    """What a :class:`GapCounter` found: ``count`` gaps, ``missing`` messages in them,
    ``seconds`` without data, ``fraction`` of the expected messages missing, ``interval``
    the nominal interval [s] (None until known), ``expected`` messages."""

    count: int = 0
    missing: int = 0
    seconds: float = 0.0
    fraction: float = 0.0
    interval: float | None = None
    expected: int = 0

    @property
    def warn(self) -> bool:
        """Whether more than :data:`GAP_WARN_FRACTION` of the expected messages are missing."""
        return self.fraction > GAP_WARN_FRACTION

    def describe(self, stream: str) -> str:
        """One line for the user: how much of ``stream`` is missing."""
        interval = '?' if self.interval is None else f'{1e3 * self.interval:.3g} ms'
        return (
            f'{self.missing} of {self.expected} {stream} messages missing '
            f'({100 * self.fraction:.1f} %) in {self.count} gap{"s" * (self.count != 1)} of the '
            f'header stamps (longer than {GAP_PERIODS:g} x {interval}), {self.seconds:.3f} s '
            'without data'
        )


class GapCounter:
    """Counts the gaps of one stream (module docstring): :meth:`add` its sorted stamps as
    they are released, :meth:`present` the stamps of its rejected messages,
    :meth:`restart` at a step back in time, :meth:`shift` when its stamps are moved."""

    def __init__(self) -> None:
        self.interval: float | None = None  # h [ns]
        self.count = 0
        self.missing = 0
        self.missing_ns = 0
        self.seen = 0
        self._last: int | None = None  # newest stamp seen [ns]
        self._early = np.zeros(0, np.int64)  # stamps held until h is known
        self._present = np.zeros(0, np.int64)  # rejected messages' stamps, sorted

    def add(self, stamps: NDArray[np.int64]) -> None:
        """Released stamps of the stream (sorted, strictly increasing)."""
        if stamps.size == 0:
            return
        if self.interval is None:
            early = np.concatenate([self._early, stamps])
            if early.size <= INTERVALS_FOR_STEP:
                self._early = early
                return
            self._early = self._early[:0]
            self.interval = float(median(np.diff(early)))
            stamps = early
        if self._last is not None and stamps[0] <= self._last:
            self._last = None  # a step back (a stream that starts over): no gap
            self._present = self._present[:0]
        if self._present.size:
            # the rejected messages' slots up to the newest stamp are filled
            n = int(np.searchsorted(self._present, stamps[-1], 'right'))
            if n:
                stamps = np.union1d(stamps, self._present[:n])
                self._present = self._present[n:]
        self.seen += int(stamps.size)
        if self._last is not None:
            stamps = np.concatenate([[self._last], stamps])
        self._last = int(stamps[-1])
        dt = np.diff(stamps)
        h = self.interval
        gaps = dt[dt > GAP_PERIODS * h].astype(np.float64)
        if gaps.size:
            self.count += int(gaps.size)
            self.missing += int((np.rint(gaps / h) - 1).sum())
            self.missing_ns += int(round(float((gaps - h).sum())))

    def present(self, stamps: NDArray[np.int64]) -> None:
        """Stamps of messages that came but were rejected for their values."""
        if self._last is not None:
            stamps = stamps[stamps > self._last]
        if stamps.size:
            self._present = np.union1d(self._present, stamps)[:_MAX_PRESENT]

    def restart(self) -> None:
        """A new time frame (a jump back): the next stamps do not follow the last ones."""
        if self.interval is None:
            self.seen += int(self._early.size)
            self._early = self._early[:0]
        self._last = None
        self._present = self._present[:0]

    def shift(self, delta_ns: int) -> None:
        """The stream's stamps are moved by ``delta_ns`` from now on (a clock offset)."""
        if self._last is not None:
            self._last += int(delta_ns)
        self._early = self._early + int(delta_ns)
        self._present = self._present + int(delta_ns)

    @property
    def gaps(self) -> Gaps:
        """What was found so far."""
        expected = self.seen + int(self._early.size) + self.missing
        return Gaps(
            self.count,
            self.missing,
            self.missing_ns / 1e9,
            self.missing / expected if expected else 0.0,
            None if self.interval is None else self.interval / 1e9,
            expected,
        )


def stream_gaps() -> dict[str, GapCounter]:
    """A counter for each stream of the preprocessor: ``pose`` and ``wrench``."""
    return {'pose': GapCounter(), 'wrench': GapCounter()}
