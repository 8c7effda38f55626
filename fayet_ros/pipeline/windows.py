"""The window grid: pose and wrench arrays in any chunking cut into windows of data time.

A window is ``window`` seconds of data between two estimates, measured on the header stamps
by each stream's data clock (:mod:`fayet_ros.pipeline.streams`), so that a bag replayed at
any rate, or read offline, gives the same windows; across a gap in the data there is no empty
window. When the clocks of all streams step back by more than a window plus ``jump`` (a looped
bag), the grid starts over. Without windows (offline) the arrays are only buffered.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.stamps import NS
from fayet_ros.pipeline.config import PipelineSettings
from fayet_ros.pipeline.estimate import Estimate
from fayet_ros.pipeline.streams import CLOCK_SAMPLES, Stream, as_arrays, to_ns, upper_median
from fayet_ros.preprocess.batches import Poses, Wrenches

__all__ = ['WindowGrid']

# Messages buffered beyond this many force a window (memory stays bounded even when the
# stamps never reach the window's end, e.g. a bag looped with its old stamps)
MAX_BUFFERED = 200_000
# Without windows (offline), the preprocessor is stepped every this many messages
STEP_EVERY = 20_000

# A stream and the stamps and values that are still to go into its buffer
_Pending = tuple[Stream, NDArray[np.int64], NDArray[np.float64]]


class WindowGrid:
    """The window grid's part of :class:`~fayet_ros.pipeline.identifier.Identifier` (a mixin:
    it fills the identifier's streams and processes each window that is due)."""

    if TYPE_CHECKING:  # the Identifier's, that these methods use
        settings: PipelineSettings
        _pose: Stream
        _wrench: Stream
        _anchor: int | None
        _end: int | None

        def _process(
            self, *, flush: bool, solve: bool = True, cold: bool = False
        ) -> Estimate | None: ...

    def push(self, pose: Poses | None = None, wrench: Wrenches | None = None) -> list[Estimate]:
        """Add pose and wrench messages (arrival order, any chunking); the estimates of the
        windows they complete."""
        wrench_stamps, wrench_values = as_arrays(wrench, 'wrench')
        if self.settings.time_offset and wrench_stamps.size:
            # on the pose clock: the stamps plus the offset (a late sensor: < 0)
            wrench_stamps = wrench_stamps + to_ns(self.settings.time_offset)
        streams = [
            (self._pose, *as_arrays(pose, 'pose')),
            (self._wrench, wrench_stamps, wrench_values),
        ]
        if self.settings.window is None:
            self._buffer(streams)
            return []
        return self._windows(streams)

    def _buffer(self, streams: list[_Pending]) -> None:
        """Without windows: everything buffered, the preprocessor stepped now and then."""
        for stream, stamps, values in streams:
            stream.add(stamps, values)
        if self._pose.buffered + self._wrench.buffered >= STEP_EVERY:
            self._process(flush=False, solve=False)

    def _windows(self, pending: list[_Pending]) -> list[Estimate]:
        """With windows: the streams cut at the window grid, each window processed as its
        data clock passes its end; the estimates of those windows."""
        assert self.settings.window is not None
        window_ns = max(int(round(self.settings.window * NS)), 1)
        back_ns = window_ns + int(round(self.settings.preprocess.jump * NS))
        out: list[Estimate] = []
        while any(st.size for _, st, _ in pending):
            end = self._end if self._end is not None else self._start_grid(pending, window_ns)
            pending, due, back, next_clock = self._cut(pending, end, back_ns)
            forced = self._pose.buffered + self._wrench.buffered >= MAX_BUFFERED
            if not (due or forced):
                break
            if self._pose.buffered or self._wrench.buffered:
                pending = self._window(pending, out)
            known = [c for c in next_clock if c is not None]
            if back:
                self._anchor = min(known)
                self._end = self._anchor + window_ns
            elif due:
                # the next point of the window grid after the data clock (across a gap in the
                # data there is no empty window)
                latest, anchor = max(known), self._anchor if self._anchor is not None else end
                self._end = latest + window_ns - (latest - anchor) % window_ns
        return out

    def _start_grid(self, pending: list[_Pending], window_ns: int) -> int:
        """The first data: the window grid starts with the stream; the first window's end."""
        starts = [upper_median(st[:CLOCK_SAMPLES]) for _, st, _ in pending if st.size]
        self._anchor = min(starts)
        self._end = self._anchor + window_ns
        return self._end

    def _cut(
        self, pending: list[_Pending], end: int, back_ns: int
    ) -> tuple[list[_Pending], bool, bool, list[int | None]]:
        """Each stream buffered up to where its data clock reaches the window's ``end`` (or,
        when all the streams stepped back in time, as a looped bag, up to where they did).
        The rest of each stream, whether the window is due, whether they stepped back, and
        the data clock where each rest goes on."""
        ahead, behind, clocks, jumped, have = [], [], [], [], []
        for stream, stamps, _ in pending:
            c = stream.clocks(stamps) if stamps.size else np.zeros(0, np.int64)
            up = np.flatnonzero(c >= end)
            down = np.flatnonzero(c < end - back_ns)
            ahead.append(int(up[0]) if up.size else stamps.size)
            behind.append(int(down[0]) if down.size else stamps.size)
            clocks.append(c)
            last = int(c[-1]) if c.size else stream.clock  # no new data: the clock stays
            jumped.append(last is not None and last < end - back_ns)
            have.append(last is not None)
        # the streams stepped back in time (a looped bag): what came before is processed
        # now, and a new window grid starts where they are now
        back = any(jumped) and all(j for j, h in zip(jumped, have, strict=True) if h)
        split = behind if back else ahead
        due = back or any(i < st.size for i, (_, st, _) in zip(split, pending, strict=True))
        for (stream, stamps, values), i in zip(pending, split, strict=True):
            stream.add(stamps[:i], values[:i])
        next_clock = [
            int(c[i]) if i < c.size else stream.clock
            for (stream, _, _), c, i in zip(pending, clocks, split, strict=True)
        ]
        rest = [(s, st[i:], v[i:]) for (s, st, v), i in zip(pending, split, strict=True)]
        return rest, due, back, next_clock

    def _window(self, pending: list[_Pending], out: list[Estimate]) -> list[_Pending]:
        """The buffered window processed (its estimate appended to ``out``); the rest of the
        streams, on the wrench clock the window may have learnt."""
        offset = self.settings.time_offset
        estimate = self._process(flush=False)
        if estimate is not None:
            out.append(estimate)
        if self.settings.time_offset == offset:
            return pending
        delta = to_ns(self.settings.time_offset) - to_ns(offset)
        return [(s, st + delta if s is self._wrench else st, v) for s, st, v in pending]
