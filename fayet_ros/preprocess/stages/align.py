"""Alignment: the wrench averaged over each pose's window, and ``Gamma`` beside ``Psi``.

Symbols: wrench samples ``(tau_j, v_j)`` (:class:`.records.WrenchSamples`, v = [F, M]);
``v(t)`` their piecewise-linear interpolant; a kinematic sample's window ``(lo, hi]``
(:class:`.records.KinematicSamples`); ``sign`` +1 for the wrench on the body, -1 for a
sensor that reports the reaction; ``Gamma = [[M×, F], [-F^T, 0]]`` in B axes
(:func:`fayet_ros.core.fayet.gamma_body`; a world-axis wrench is turned by the pose's R).

The wrench of a pose is ``mean_(lo, hi] v(t) = (C(hi) - C(lo)) / (hi - lo)`` with
``C(x) = ∫_{tau_0}^{x} v(t) dt`` integrated exactly (trapezoids up to the last sample before
x, then the linear piece). This averages a faster wrench stream and interpolates a slower
one, for any rate ratio. A window needs a wrench sample at or before ``lo`` and at or after
``hi`` with no wrench interval longer than ``max_gap`` between them; poses without that are
rejected as ``pose_no_wrench``. Windows wait until the wrench stream has passed ``hi``.

Numpy only (part of the ROS-free core).
"""

from __future__ import annotations

from collections import Counter

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.fayet import gamma_body
from fayet_ros.core.samples import concat
from fayet_ros.preprocess.stages.records import AlignedSamples, KinematicSamples, WrenchSamples

__all__ = ['WrenchWindows', 'cumulative_integral', 'integral_at']


def cumulative_integral(t: NDArray, v: NDArray) -> NDArray:
    """``C_j = ∫_{t_0}^{t_j}`` of the piecewise-linear interpolant of ``v`` (trapezoids)."""
    C = np.zeros_like(v)
    C[1:] = np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t)[:, None], axis=0)
    return C


def integral_at(t: NDArray, v: NDArray, C: NDArray, x: NDArray, j: NDArray) -> NDArray:
    """``∫_{t_0}^{x}`` for each x in ``[t_j, t_{j+1}]``."""
    # C_j + (x - t_j) v_j + (x - t_j)^2 / 2 * slope_j
    j = np.clip(j, 0, t.size - 2)
    dx = (x - t[j])[:, None]
    slope = (v[j + 1] - v[j]) / (t[j + 1] - t[j])[:, None]
    return C[j] + dx * v[j] + 0.5 * dx**2 * slope


class WrenchWindows:
    """Kinematic samples wait here for the wrench over their window (module docstring).

    :meth:`add_wrench` and :meth:`add_kinematics` in any order, :meth:`release` for the
    samples whose window the wrench has passed; :meth:`close` at the end of the wrench
    stream. Rejections are counted in ``rejected`` (shared with the caller).
    """

    def __init__(self, max_gap: float, wrench_sign: float, world: bool, rejected: Counter) -> None:
        self.max_gap = max_gap
        self.sign = wrench_sign
        self.world = world
        self._rejected = rejected
        self.reset()

    def reset(self) -> None:
        """Forget the waiting samples and the wrench (a stream that starts over)."""
        self._waiting = KinematicSamples.empty()
        self._wrench = WrenchSamples.empty()
        self._done_until = -np.inf  # the wrench stream is complete up to this time [s]

    def add_wrench(self, w: WrenchSamples) -> None:
        """Wrench samples after (in time) those added before."""
        self._wrench = concat([self._wrench, w])
        self._done_until = float(w.t[-1])

    def add_kinematics(self, k: KinematicSamples) -> None:
        if len(k):
            self._waiting = concat([self._waiting, k])

    def close(self) -> None:
        """No more wrench: every waiting window can be decided."""
        self._done_until = np.inf

    def release(self) -> AlignedSamples:
        """Psi and Gamma of the waiting samples whose window the wrench has passed."""
        ks = self._waiting
        if len(ks) == 0:
            return AlignedSamples.empty()
        ready = ks.hi <= self._done_until
        n = int(np.argmin(ready)) if not ready.all() else len(ks)
        ks, self._waiting = ks[:n], ks[n:]
        tw, vw = self._wrench.t, self._wrench.wrench
        if n == 0:
            return AlignedSamples.empty()
        a, b = ks.lo, ks.hi
        ok = np.zeros(n, bool)
        mean = np.zeros((n, 6))
        if tw.size >= 2:
            ia = np.searchsorted(tw, a, 'right') - 1  # sample at or before a
            ib = np.searchsorted(tw, b, 'left')  # sample at or after b
            inside = (ia >= 0) & (ib < tw.size)
            # dropout index of each wrench sample: no window may span a long interval
            big = np.concatenate([[0], np.cumsum(np.diff(tw) > self.max_gap)])
            ia_c, ib_c = np.clip(ia, 0, tw.size - 1), np.clip(ib, 0, tw.size - 1)
            ok = inside & (big[ib_c] == big[ia_c])
            C = cumulative_integral(tw, vw)
            # mean = (C(b) - C(a)) / (b - a), for every window (those not ok are dropped)
            mean = (integral_at(tw, vw, C, b, ib_c - 1) - integral_at(tw, vw, C, a, ia_c)) / (
                b - a
            )[:, None]
        self._rejected['pose_no_wrench'] += int((~ok).sum())
        # keep the wrench samples still needed by later windows
        first = self._waiting.lo[0] if len(self._waiting) else b[-1]
        keep_from = max(int(np.searchsorted(tw, first, 'right')) - 2, 0)
        self._wrench = WrenchSamples(tw[keep_from:], vw[keep_from:])
        if not ok.all():
            ks, mean = ks[ok], mean[ok]
        Psi = np.zeros((len(ks), 4, 4))
        Psi[:, :3, :] = ks.Psi
        sign = self.sign
        Gamma = gamma_body(sign * mean[:, 3:6], sign * mean[:, 0:3], ks.R if self.world else None)
        return AlignedSamples(Psi, Gamma, ks.weight, ks.t)
