"""Time frames of the pose and wrench streams: jumps back in time, far outliers, epochs.

Symbols: stamps (n,) int [ns]; ``jump_ns`` the largest step [ns] within one time frame;
each sample carries value arrays (rows moved with its stamp); an *epoch* is a stretch of
both streams in one time frame, numbered from 0.

A sample within ``jump_ns`` of its stream's newest stamp belongs to the stream's current
frame. Samples further away are held as candidates of a new frame until
:data:`CONFIRM_SAMPLES` of them agree (each within ``jump_ns`` of the one before): then they
are a jump (back in time: the stream's next epoch; forward: a gap in the same epoch).
Candidates that do not reach that number before the stream comes back (or that disagree)
are outliers, counted as ``<stream>_stamp_outlier``: a lone old or far-future stamp neither
stops nor restarts a stream.

The epoch being processed is :attr:`TimeFrames.epoch`. Samples of a later epoch are queued
until both streams have reached it, or until the other stream went on for ``jump_ns`` of
its own time without jumping (then it is not going to); :meth:`TimeFrames.must_advance`
says when, :meth:`TimeFrames.advance` moves on and hands over the queued samples.

Numpy only (part of the ROS-free core).
"""

from __future__ import annotations

from collections import Counter

import numpy as np
from numpy.typing import NDArray

__all__ = ['CONFIRM_SAMPLES', 'TimeFrames', 'Batch']

#: Candidates of a new time frame needed to confirm a jump: at 100 Hz and more, 10 agreeing
#: stamps are 0.1 s or less of data, while ten independent bad stamps that agree with each
#: other to within ``jump`` do not happen by chance.
CONFIRM_SAMPLES = 10

#: stamps (n,) int [ns] and the value arrays that go with them
Batch = tuple[NDArray[np.int64], tuple[NDArray[np.float64], ...]]


class TimeFrames:
    """Per-stream time frames and the epoch being processed (see the module docstring).

    ``streams`` maps each stream name to the trailing shapes of its value arrays.
    Outliers are counted in ``rejected`` (shared with the caller).
    """

    def __init__(
        self, streams: dict[str, tuple[tuple[int, ...], ...]], jump_ns: int, rejected: Counter
    ) -> None:
        self._jump = jump_ns
        self._rejected = rejected
        self._widths = streams
        self.epoch = 0  # the epoch being processed
        self._stream_epoch = dict.fromkeys(streams, 0)  # each stream's newest epoch
        self._newest: dict[str, int | None] = dict.fromkeys(streams)  # newest stamp [ns]
        self._queued: dict[str, list[tuple[int, Batch]]] = {name: [] for name in streams}
        self._jump_mark: dict[str, int | None] = {}  # the other stream's newest at a jump
        self._candidates: dict[str, Batch] = {name: self._no_batch(name) for name in streams}

    def _no_batch(self, name: str) -> Batch:
        return np.zeros(0, np.int64), tuple(np.zeros((0, *w)) for w in self._widths[name])

    def admit(self, name: str, stamps: NDArray[np.int64], *values: NDArray) -> list[Batch]:
        """Samples of one stream in arrival order; returns those of the epoch being processed,
        in order, as batches (later epochs are queued, candidates held)."""
        out: list[Batch] = []
        newest = self._newest[name]
        held_s, held_v = self._candidates[name]
        jump = self._jump
        # the common case, vectorised: nothing held, no step of more than `jump` either way
        if held_s.size == 0 and stamps.size:
            ref = int(stamps[0]) if newest is None else newest
            steps = np.diff(np.concatenate([[ref], stamps]))
            ahead = np.maximum.accumulate(np.concatenate([[ref], stamps]))[:-1]
            if np.all(np.abs(steps) <= jump) and np.all(stamps >= ahead - jump):
                self._route(name, self._stream_epoch[name], (stamps, values), out)
                self._newest[name] = max(ref, int(stamps.max()))
                return out
        accepted: list[int] = []

        def take(idx: list[int]) -> None:
            i = np.array(idx)
            self._route(
                name, self._stream_epoch[name], (stamps[i], tuple(v[i] for v in values)), out
            )

        for i, t in enumerate(stamps.tolist()):
            if newest is None or newest - jump <= t <= newest + jump:
                accepted.append(i)
                newest = t if newest is None else max(newest, t)
                if held_s.size:  # the stream came back: the candidates were outliers
                    self._rejected[f'{name}_stamp_outlier'] += int(held_s.size)
                    held_s, held_v = self._no_batch(name)
                continue
            if held_s.size and abs(t - int(held_s[-1])) > jump:
                # not with the other candidates either: those were outliers
                self._rejected[f'{name}_stamp_outlier'] += int(held_s.size)
                held_s, held_v = self._no_batch(name)
            held_s = np.append(held_s, t)
            held_v = tuple(
                np.concatenate([h, v[i : i + 1]]) for h, v in zip(held_v, values, strict=True)
            )
            if held_s.size >= CONFIRM_SAMPLES:  # confirmed: a new time frame
                if accepted:
                    take(accepted)
                    accepted = []
                if int(held_s[0]) < newest:
                    self._stream_epoch[name] += 1  # back in time: a new epoch
                self._route(name, self._stream_epoch[name], (held_s, held_v), out)
                newest = int(held_s.max())
                held_s, held_v = self._no_batch(name)
        if accepted:
            take(accepted)
        self._newest[name] = newest
        self._candidates[name] = (held_s, held_v)
        return out

    def _route(self, name: str, epoch: int, batch: Batch, out: list[Batch]) -> None:
        if epoch == self.epoch:
            out.append(batch)
        else:
            self._queued[name].append((epoch, batch))

    def must_advance(self, flush: bool) -> bool:
        """Whether to start the next epoch now: both streams have samples queued for it, or
        one has and the other went on for ``jump_ns`` since without jumping (or ``flush``)."""
        waiting = {name: bool(q) for name, q in self._queued.items()}
        if not any(waiting.values()):
            return False
        if all(waiting.values()) or flush:
            return True
        other = next(name for name, w in waiting.items() if not w)
        mark = self._jump_mark.setdefault(other, self._newest[other])
        now = self._newest[other]
        # now - mark > jump: the other stream went on in the old frame (it is not jumping)
        return not (mark is None or now is None or now - mark <= self._jump)

    def advance(self) -> dict[str, list[Batch]]:
        """Start the next epoch; returns each stream's queued batches that belong to it."""
        self.epoch += 1
        self._jump_mark = {}
        out: dict[str, list[Batch]] = {}
        for name, queue in self._queued.items():
            if self._stream_epoch[name] < self.epoch:  # this stream never jumped
                self._stream_epoch[name] = self.epoch
                self._newest[name] = None
            out[name] = [b for e, b in queue if e == self.epoch]
            self._queued[name] = [(e, b) for e, b in queue if e != self.epoch]
        return out

    def drop_candidates(self) -> None:
        """End of the streams: candidates never confirmed are outliers."""
        for name, (held, _) in self._candidates.items():
            self._rejected[f'{name}_stamp_outlier'] += int(held.size)
            self._candidates[name] = self._no_batch(name)
