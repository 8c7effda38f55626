"""Wrench spike gate: an isolated sample that departs from both sides of its neighbourhood.

Symbols (per channel: the six wrench channels F [N], M [N m] are judged alike):

- ``v_i`` the sample to judge; ``k`` = :data:`HALF_WINDOW` = 3
- ``b_i = median(v_{i-3}, v_{i-2}, v_{i-1})``, ``a_i = median(v_{i+1}, v_{i+2}, v_{i+3})``: the
  medians of the samples before and after (not ``v_i`` itself, which would pull them)
- ``d_i = v_i - (b_i + a_i) / 2``: the departure from the neighbourhood. A linear trend gives
  0 (``b`` lags by two samples, ``a`` leads by two), one spike among the 3 samples on a side
  does not move that side's median.
- threshold ``T = max(gate · sigma, SPREAD_FLOOR · spread, ABS_FLOOR)`` with

  - ``sigma = 1.4826 · median|d|``: the robust standard deviation of ``d`` (about 1.1 times
    the noise's for white noise)
  - ``spread = 1.4826 · median|m - median(m)|`` of the running median
    ``m_i = median(v_{i-1}, v_i, v_{i+1})`` over the samples whose reading differs from the
    one before: repeated readings (a noise-free or quantised sensor at rest) carry no
    information about the signal's range and would collapse the spread to 0, and the running
    median keeps the values of isolated spikes out

- ``q``: the signal's resolution, the smallest nonzero step seen so far between consecutive
  readings that the gate keeps (a quantised sensor's least significant bit; ~0 for float
  data); until a channel has moved, the finest of its converter's group
  (:data:`WRENCH_GROUPS`: a sensor's forces, its torques). A batch is judged, ``q`` learnt
  from the readings kept (a spike's own steps would pass for it), and the samples flagged
  judged again where ``q`` grew (a larger tolerance can only clear them); a smaller ``q``
  later applies from the next batch on. A noise-free signal that only moves in steps cannot
  be told from one quantised that coarsely, and gets that step as its resolution.
- a side *explains* ``v_i`` if its median or its linear extrapolation predicts it to within
  ``VETO · T + QUANTA · q``: ``e_b = min(|v_i - b_i|, |v_i - (2 v_{i-1} - v_{i-2})|)``, and
  ``e_a = min(|v_i - a_i|, |v_i - (2 v_{i+1} - v_{i+2})|)``. At an abrupt change of
  acceleration (a step in the wrench, as a trapezoidal velocity profile makes) the samples
  before the step are explained by the side before, those after by the side after; a spike
  is explained by neither. (The extrapolation covers a trend that leads into a step: the
  median then lags by the trend.)
- without a scale (noise-free readings, exactly constant at rest: MAD 0, and a first move
  before the signal has been seen to move, so that ``T`` is the absolute floor) the two
  tests that need none, both relative:

  - a *step that persists*: one side predicts ``v_i`` :data:`STEP_RATIO` times better than
    the other (``min(e_b, e_a) <= STEP_RATIO · max(e_b, e_a)``). A spike departs from both
    sides alike (in white noise the two misses differ by a few sigma, against a spike > T: a
    ratio near 1), a step from one side only.
  - the *signal's own curve*: the cubic through the four neighbours,
    ``c_i = (4 (v_{i-1} + v_{i+1}) - v_{i-2} - v_{i+2}) / 6``, predicts ``v_i``
    :data:`SMOOTH_RATIO` times better than the medians do (``|v_i - c_i| <= SMOOTH_RATIO ·
    |d_i|``). On ``A cos(w t)`` sampled every h it misses by ``(w h)^4 / 6 A`` where ``d`` is
    ``2 (w h)^2 A``: a ratio of ``(w h)^2 / 12``, below 0.1 for every frequency under 0.17 of
    the sampling rate; it misses a spike as the medians do (ratio ~1), one of a pair by 1/3.

- ``v_i`` is a spike if, in any channel, ``|d_i| > T``, ``v_i`` lies beyond both medians
  (``(v_i - b_i)(v_i - a_i) > 0``: a sample between them is on its way from one level to the
  other, as where a sensor's filter smears a step over a few samples) and neither side
  explains it, and it is neither on a step that persists nor on the signal's own curve.

``sigma`` and ``spread`` are long-run estimates over :data:`MIN_BATCH` values or more,
pooled across calls (so that a stream fed a few samples at a time gets the same as one fed
whole): ``sigma`` estimated on the first :data:`MIN_BATCH` samples (the first samples of a
stream wait for them), ``spread`` on the first :data:`MIN_BATCH` changed readings (0 until
then), each later pool of as many blended in with weight :data:`BLEND`; ``q`` is a running
minimum. The first and the last sample of a stream have one side only: they are judged by
that side. The gate holds ``k`` samples of look-ahead and ``k`` of history between calls.

Numpy only (part of the ROS-free core).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.stats import median

__all__ = [
    'ABS_FLOOR',
    'BLEND',
    'HALF_WINDOW',
    'MAD_TO_SIGMA',
    'MIN_BATCH',
    'QUANTA',
    'SMOOTH_RATIO',
    'SPREAD_FLOOR',
    'STEP_RATIO',
    'VETO',
    'WRENCH_GROUPS',
    'SpikeGate',
    'median_of_three',
]

#: Neighbours on each side of a sample: 3 before and 3 after (6 ms at 1 kHz) are short against
#: the excitation (< 3 Hz), and a median of 3 ignores one other spike on that side (the
#: medians of three in SpikeGate are written for it).
HALF_WINDOW = 3
#: sigma = 1.4826 · MAD for Gaussian data (1 / Φ^-1(3/4)).
MAD_TO_SIGMA = 1.4826
#: Values per estimate of the scales (pooled across calls): a median of a few is noise.
MIN_BATCH = 50
#: Weight of a new pool's estimate in the running one (an exponential average over ~5 pools).
BLEND = 0.2
#: A side explains a sample it predicts to within 2 resolution steps more: rounding moves a
#: reading by up to half a step and the readings of the prediction by as much the other way
#: (one step; 1.5 for the extrapolation), and a reading may flicker by one step at a turning
#: point of the signal.
QUANTA = 2.0
#: The threshold never goes below this fraction of the channel's spread, so that a noise-free
#: channel (sigma 0)
#: is not gated on its own curvature: at a turning point of A sin(w t) sampled every h,
#: d = 2 (w h)^2 A, 5 % of A for 2.6 Hz at 100 Hz, half this floor (a sine's spread is 1.05 A).
SPREAD_FLOOR = 0.1
#: ... nor below this [N or N m], for a channel that is constant (spread 0).
ABS_FLOOR = 1e-12
#: A sample that one side predicts 4 times better than the other is on a step that persists:
#: a spike above the threshold is missed by both sides alike (module docstring).
STEP_RATIO = 0.25
#: A sample that the cubic through its four neighbours predicts 10 times better than the
#: sides' medians is on the signal's own curve (a spike: ratio ~1, one of a pair 1/3).
SMOOTH_RATIO = 0.1
#: A side explains a sample that it predicts to within this fraction of the threshold (plus
#: the resolution). For white noise, the prediction's own error is about 1.1 sigma (median of
#: 3) or 2.2 sigma (extrapolation): inside T / 2 = 4 sigma for the sample after a step, while
#: a spike of size > T gets inside only if that error is more than 4 sigma towards it.
VETO = 0.5


#: The wrench's channels by converter: a sensor's three forces share a resolution, so do its
#: three torques.
WRENCH_GROUPS = ((0, 1, 2), (3, 4, 5))


def median_of_three(a: NDArray, b: NDArray, c: NDArray) -> NDArray:
    """Element-wise median of three arrays of finite values:
    ``max(min(a, b), min(max(a, b), c))``."""
    # fmin / fmax: the same on finite values as minimum / maximum, and twice as fast (no NaN
    # propagation); the validation stage rejects non-finite wrenches before the gate
    lo, hi = np.fmin(a, b), np.fmax(a, b)
    np.fmin(hi, c, out=hi)
    return np.fmax(lo, hi, out=lo)


class SpikeGate:
    """Streaming spike gate on (n, channels) wrench samples (see the module docstring).

    ``gate`` is the threshold in robust standard deviations (0 = off); ``groups``: the
    channels read by one converter, which share a resolution (:data:`WRENCH_GROUPS`).
    """

    def __init__(
        self, gate: float, channels: int, *, groups: Sequence[Sequence[int]] = ()
    ) -> None:
        self.gate = gate
        self._groups = [list(g) for g in groups]
        self._t = np.zeros(0)
        self._v = np.zeros((0, channels))
        self._ready = 0  # samples of _t/_v already judged (the history part)
        self._scale = np.zeros(channels)  # sigma of d, per channel
        self._scale_known = False
        self._spread = np.zeros(channels)  # spread of m where the reading changed (0: unknown)
        self._spread_known = np.zeros(channels, bool)
        self._quantum = np.full(channels, np.inf)  # smallest nonzero step q, per channel
        self._last_kept: NDArray | None = None  # the last reading kept, for the next step
        self._last_judged: NDArray | None = None  # the last reading judged, for the next one
        # the values not yet in an estimate: |d| rows, and per channel the m3 of changed readings
        self._pool_d: list[NDArray] = []
        self._pool_m3: list[list[NDArray]] = [[] for _ in range(channels)]

    @property
    def resolution(self) -> NDArray:
        """``q`` per channel: the smallest nonzero step between consecutive kept readings;
        until one is seen, the finest of its group's (0 without)."""
        q = self._quantum.copy()
        for g in self._groups:
            q[g] = np.where(np.isfinite(q[g]), q[g], q[g].min())
        return np.where(np.isfinite(q), q, 0.0)

    @property
    def threshold(self) -> NDArray:
        """``T`` per channel (from the floors alone before the first batch)."""
        return np.maximum(self.gate * self._scale, SPREAD_FLOOR * self._spread + ABS_FLOOR)

    def __call__(self, t: NDArray, v: NDArray, flush: bool) -> tuple[NDArray, NDArray, int]:
        """Judged samples (t, v) that passed, and how many were rejected."""
        if self.gate == 0:
            return t, v, 0
        self._t = np.concatenate([self._t, t])
        self._v = np.concatenate([self._v, v])
        k = HALF_WINDOW
        n = self._t.size
        end = n if flush else n - k  # judge samples with a full look-ahead
        start = self._ready
        if end <= start or (not flush and not self._scale_known and end - start < MIN_BATCH):
            return t[:0], v[:0], 0  # (the first samples wait for enough of them for a scale)
        lo = max(start - k, 0)
        hi = min(end + k, n)
        # at the ends of the stream, repeat the first / last sample for the missing neighbours
        pad = (k - (start - lo), k - (hi - end))
        xp = np.pad(self._v[lo:hi], (pad, (0, 0)), mode='edge')
        m = end - start
        x = xp[k : k + m]
        before = median_of_three(xp[0:m], xp[1 : 1 + m], xp[2 : 2 + m])  # b_i
        after = median_of_three(xp[k + 1 : k + 1 + m], xp[k + 2 : k + 2 + m], xp[k + 3 :][:m])
        d = x - 0.5 * (before + after)  # d_i = v_i - (b_i + a_i) / 2
        if start == 0:  # the first sample of the stream has no side before: d = v_0 - a_0
            d[0] = x[0] - after[0]
        if flush:  # the last one none after
            d[-1] = x[-1] - before[-1]
        self._update_scale(d)
        # the spread of the running median of three (an isolated spike's value is not in it)
        # where the reading changed
        m3 = median_of_three(xp[k - 1 : k - 1 + m], x, xp[k + 1 : k + 1 + m])
        changed = np.empty(x.shape, bool)  # the reading differs from the one judged before
        changed[1:] = x[1:] != x[:-1]
        changed[0] = True if self._last_judged is None else x[0] != self._last_judged
        self._last_judged = x[-1].copy()
        self._update_spread(m3, changed)
        sides = _Sides(xp, k, before, after, first=start == 0, last=flush)
        bad = self._judge(d, sides)
        # the resolution is learnt from the steps between the readings kept (a spike's own
        # steps would pass for it); where it grew (was unknown), the batch is judged again
        # with it (a higher floor: only flagged samples can change)
        known = self.resolution
        self._learn_resolution(x, bad)
        if bad.any() and (self.resolution > known).any():
            bad[bad] = self._judge(d[bad], sides.rows(np.flatnonzero(bad)))
        out_t, out_v = self._t[start:end][~bad], x[~bad]
        keep = max(end - k, 0)
        self._t, self._v = self._t[keep:], self._v[keep:]
        self._ready = end - keep
        if flush:
            self._t, self._v, self._ready = self._t[:0], self._v[:0], 0
        return out_t, out_v, int(bad.sum())

    def _judge(self, d: NDArray, sides: _Sides | _Rows) -> NDArray:
        """Rows that are spikes: |d| > T, beyond both medians, explained by neither side."""
        T = self.threshold
        bad = np.zeros(d.shape[0], bool)
        cand = np.abs(d) > T  # candidates first: rare, and the sides are judged for them only
        rows = np.flatnonzero(cand.any(axis=1))
        if rows.size == 0:
            return bad
        s = sides.rows(rows)
        # a side explains v_i: |v_i - b_i| or |v_i - (2 v_{i-1} - v_{i-2})| <= tol, the same
        # after; tol = VETO T + QUANTA q (the readings in the prediction are rounded too)
        tol = VETO * T + QUANTA * self.resolution
        x = s.x
        miss_before = np.minimum(np.abs(x - s.before), np.abs(x - s.ahead))
        miss_after = np.minimum(np.abs(x - s.after), np.abs(x - s.back))
        by_before = (miss_before <= tol) & ~s.first[:, None]
        by_after = (miss_after <= tol) & ~s.last[:, None]
        # a step that persists: one side predicts v_i far better than the other does
        step = np.minimum(miss_before, miss_after) <= STEP_RATIO * np.maximum(
            miss_before, miss_after
        )
        # on the signal's own curve: the cubic through the four neighbours predicts v_i far
        # better than the sides' medians do
        curve = np.abs(x - s.curve) <= SMOOTH_RATIO * np.abs(d[rows])
        step = (step | curve) & ~(s.first | s.last)[:, None]
        # not between the two sides' medians (signs: a product of two differences overflows)
        beyond = np.sign(x - s.before) * np.sign(x - s.after) > 0
        beyond[s.first] = beyond[s.last] = True  # (one side only)
        bad[rows] = (cand[rows] & beyond & ~by_before & ~by_after & ~step).any(axis=1)
        return bad

    def _update_scale(self, d: NDArray) -> None:
        # sigma = 1.4826 median|d| over MIN_BATCH values or more, pooled across calls (the
        # first such pool as is, later ones blended in)
        self._pool_d.append(np.abs(d))
        if sum(len(a) for a in self._pool_d) < MIN_BATCH:
            return
        pooled = np.concatenate(self._pool_d)
        self._pool_d = []
        scale = MAD_TO_SIGMA * median(pooled, axis=0)
        self._scale = (1 - BLEND) * self._scale + BLEND * scale if self._scale_known else scale
        self._scale_known = True

    def _learn_resolution(self, x: NDArray, bad: NDArray) -> None:
        """q = min |v_{j+1} - v_j| over the nonzero steps between kept readings, across
        calls."""
        kept = x[~bad] if bad.any() else x
        if kept.shape[0] == 0:
            return
        run = kept if self._last_kept is None else np.concatenate([self._last_kept, kept])
        self._last_kept = kept[-1:]
        steps = np.abs(np.diff(run, axis=0))
        if steps.shape[0]:
            smallest = np.where(steps > 0, steps, np.inf).min(axis=0)
            self._quantum = np.minimum(self._quantum, smallest)

    def _update_spread(self, m3: NDArray, changed: NDArray) -> None:
        # the spread of m3 where the reading differs from the one before (changed (m, ch)),
        # channel by channel, over MIN_BATCH such values or more pooled across calls: the
        # first pool as is, later ones blended in
        spread, enough = np.zeros(m3.shape[1]), np.zeros(m3.shape[1], bool)
        for c in range(m3.shape[1]):
            pool = self._pool_m3[c]
            pool.append(m3[changed[:, c], c])
            if sum(len(a) for a in pool) >= MIN_BATCH:
                u = np.concatenate(pool)
                pool.clear()
                spread[c] = MAD_TO_SIGMA * float(median(np.abs(u - median(u))))
                enough[c] = True
        if enough.any():
            self._blend_spread(spread, enough)

    def _blend_spread(self, spread: NDArray, enough: NDArray) -> None:
        # where known, spread = (1 - BLEND) spread + BLEND new; where not, the new one
        new = np.where(self._spread_known, (1 - BLEND) * self._spread + BLEND * spread, spread)
        self._spread = np.where(enough, new, self._spread)
        self._spread_known |= enough

    def reset(self) -> None:
        """Forget the held samples (a stream that starts over); the scales are kept."""
        self._t, self._v, self._ready = self._t[:0], self._v[:0], 0
        self._last_kept = self._last_judged = None


class _Sides:
    """What the two sides predict for each sample to judge, computed for the rows asked.

    ``xp`` holds the samples with ``k`` neighbours on each side (row ``k + i`` is sample i).
    """

    def __init__(
        self, xp: NDArray, k: int, before: NDArray, after: NDArray, first: bool, last: bool
    ) -> None:
        self._xp, self._k = xp, k
        self._before, self._after = before, after
        self._first, self._last = first, last

    def rows(self, i: NDArray) -> _Rows:
        xp, j = self._xp, i + self._k
        n = self._before.shape[0]
        return _Rows(
            x=xp[j],
            before=self._before[i],  # b_i
            after=self._after[i],  # a_i
            ahead=2 * xp[j - 1] - xp[j - 2],  # extrapolated from before
            back=2 * xp[j + 1] - xp[j + 2],  # extrapolated from after
            curve=(4 * (xp[j - 1] + xp[j + 1]) - xp[j - 2] - xp[j + 2]) / 6,  # cubic, both sides
            first=(i == 0) & self._first,  # the first sample of the stream: no side before
            last=(i == n - 1) & self._last,  # the last: no side after
        )


@dataclass(frozen=True)
class _Rows:
    """The sides' predictions (rows, channels) for some samples to judge."""

    x: NDArray
    before: NDArray
    after: NDArray
    ahead: NDArray
    back: NDArray
    curve: NDArray
    first: NDArray  # (rows,) bool
    last: NDArray  # (rows,) bool

    def rows(self, i: NDArray) -> _Rows:
        return _Rows(
            self.x[i],
            self.before[i],
            self.after[i],
            self.ahead[i],
            self.back[i],
            self.curve[i],
            self.first[i],
            self.last[i],
        )
