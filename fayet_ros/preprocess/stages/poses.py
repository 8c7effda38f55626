"""Pose runs: sorted poses in, kinematic samples out (holes filled, split at dropouts).

Symbols: poses as :class:`.records.PoseSamples` (t [s], T [m], R); ``h`` the nominal pose
interval [s], the median of the first :data:`INTERVALS_FOR_STEP` intervals; ``s`` the stencil
half-width, ``S = s + 1``.

- hole: an interval of :data:`HOLE_MIN`·h .. :data:`HOLE_MAX`·h (one or two poses missing,
  and at most ``max_gap``): filled by the cubic through two poses on each side, the rotation
  put back on the rotation group by its polar factor (counted as ``pose_interpolated``).
- dropout: an interval longer than ``max_gap``: the run ends, no derivative across it.
- a run of at least ``2S + 1`` poses gives kinematic samples (:mod:`.derivatives`) at its
  rows S .. len-S-1; the last ``2S`` rows are kept as the history of the next push.

Numpy only (part of the ROS-free core).
"""

from __future__ import annotations

from collections import Counter

import numpy as np
from numpy.typing import ArrayLike

from fayet_ros.core.samples import concat
from fayet_ros.core.stats import median
from fayet_ros.preprocess.stages.derivatives import kinematic_samples
from fayet_ros.preprocess.stages.records import KinematicSamples, PoseSamples

__all__ = ['HOLE_MAX', 'HOLE_MIN', 'INTERVALS_FOR_STEP', 'PoseRuns', 'fill_holes']

#: Intervals whose median is the nominal interval of a stream: enough for a median that one
#: late or missing message does not move, few enough to know it after 40 ms at 200 Hz.
INTERVALS_FOR_STEP = 8


#: An interval of 1.5 h .. 3.5 h is one or two missing poses (2 h or 3 h, with jitter of up to
#: ±0.5 h); shorter is jitter, longer is a dropout.
HOLE_MIN = 1.5
HOLE_MAX = 3.5


def fill_holes(
    seg: PoseSamples, h: float, max_gap: float, flush: bool
) -> tuple[PoseSamples, PoseSamples, int]:
    """Fill one or two missing pose samples by cubic interpolation.

    Returns the filled poses, the poses held back (from a hole at the end, waiting for the
    two samples after it; none if ``flush``) and the number of poses filled in.

    The pose noise in R_dd (a second difference) mostly cancels under the low-pass filter only
    while the sample sequence is unbroken (docs/method.md §5.4). A cubic through two samples on
    each side errs by about h^4 |d4R/dt4|, far below the noise.
    """
    held = seg[:0]
    dt = np.diff(seg.t)
    ratio = dt / h
    holes = np.flatnonzero((ratio > HOLE_MIN) & (ratio < HOLE_MAX) & (dt <= max_gap))
    if holes.size == 0:
        return seg, held, 0
    if not flush and holes[-1] + 2 >= len(seg):
        # a hole at the end: wait for the two samples after it
        cut = int(holes[-1]) + 1
        held, seg = seg[cut:], seg[:cut]
        holes = holes[:-1]
    parts, start, filled = [], 0, 0
    for i in holes.tolist():
        if i < 1 or i + 2 >= len(seg):
            continue  # not two samples on each side: stays a gap
        m = int(round(ratio[i])) - 1
        tn = seg.t[i - 1 : i + 3]  # t_{i-1}, t_i, t_{i+1}, t_{i+2}
        t_new = tn[1] + (tn[2] - tn[1]) * np.arange(1, m + 1) / (m + 1)
        # Lagrange basis of the four nodes at t_new, (m, 4): L_j = Π_{k≠j} (t - t_k)/(t_j - t_k)
        L = np.ones((m, 4))
        for j in range(4):
            for k in range(4):
                if k != j:
                    L[:, j] *= (t_new - tn[k]) / (tn[j] - tn[k])
        # T(t_new) = Σ_j L_j T_j, the same for each entry of R, in one (m, 4) x (4, 13)
        # product over [t, T, R] (t rides along and is replaced by t_new: BLAS rounds
        # products of other widths differently in the last bit)
        nodes = np.concatenate(
            [tn[:, None], seg.T[i - 1 : i + 3], seg.R[i - 1 : i + 3].reshape(4, 9)], 1
        )
        new = L @ nodes
        # back onto the rotation group: the closest rotation (polar factor U V^T)
        U, _, Vt = np.linalg.svd(new[:, 4:13].reshape(-1, 3, 3))
        parts += [seg[start : i + 1], PoseSamples(t_new, new[:, 1:4], U @ Vt)]
        start = i + 1
        filled += m
    parts.append(seg[start:])
    return concat(parts), held, filled


class PoseRuns:
    """Streaming pose runs: :meth:`push` sorted poses, get the new kinematic samples.

    ``events['pose_interpolated']`` counts filled-in poses. ``step`` (the nominal interval
    [s]) is estimated once and kept across :meth:`reset`.
    """

    def __init__(self, stencil: int, max_gap: float, gravity: ArrayLike, events: Counter) -> None:
        self.stencil = stencil
        self.max_gap = max_gap
        self.gravity = gravity
        self.events = events
        self.step: float | None = None  # nominal pose interval h [s]
        self.reset()

    def reset(self) -> None:
        """Forget the run in progress (a stream that starts over)."""
        self._segment = PoseSamples.empty()  # rows of the run in progress: history
        self._held = PoseSamples.empty()  # rows after a hole, waiting for look-ahead

    def push(self, poses: PoseSamples, flush: bool) -> KinematicSamples:
        """Kinematic samples of the poses that now have their whole stencil and window."""
        S = self.stencil + 1  # rows of history (and look-ahead) a sample needs
        seg = concat([self._segment, self._held, poses])
        self._held = seg[:0]
        dt = np.diff(seg.t)
        if self.step is None and dt.size >= INTERVALS_FOR_STEP:
            self.step = float(median(dt))
        if self.step is not None:
            seg, self._held, filled = fill_holes(seg, self.step, self.max_gap, flush)
            self.events['pose_interpolated'] += filled
            dt = np.diff(seg.t)
        # split at dropouts: no derivative across an interval longer than max_gap
        cuts = (np.flatnonzero(dt > self.max_gap) + 1).tolist()
        bounds = [0, *cuts, len(seg)]
        out = [
            kinematic_samples(seg[a:b], self.stencil, self.gravity)
            for a, b in zip(bounds[:-1], bounds[1:], strict=True)
            if b - a >= 2 * S + 1
        ]
        last = seg[bounds[-2] :]
        self._segment = last[len(last) - 2 * S :] if len(last) >= 2 * S + 1 else last
        return concat(out) if out else KinematicSamples.empty()
