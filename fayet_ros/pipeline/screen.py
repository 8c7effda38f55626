"""The samples' way into the sums: screened at a reference estimate, and judged by the fit.

A sample whose residual at an estimate that fits stays far above the noise for a sustained
time (a contact) is kept out of the sums; a residual that jumps to what a new body explains
is a payload change, which (``on_change``) closes the segment or is only said
(:mod:`fayet_ros.core.screening`, :mod:`fayet_ros.core.fit`). With windows each solve renews
the reference. Offline the screened samples go into the sums every ``REFERENCE_PERIOD``
seconds of data, and the reference is renewed there once the data in the sums have grown by
``REFERENCE_GROWTH`` since the last one (a longer recording moves it less).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.estimator import Estimator
from fayet_ros.core.fit import (
    Fit,
    ResidualNoise,
    check_fit,
    least_squares,
    reference_fit,
    sample_residuals,
)
from fayet_ros.core.gravity import ForceMean
from fayet_ros.core.inertia import InertialParameters
from fayet_ros.core.samples import concat
from fayet_ros.core.screening import MAX_RUN, ResidualMonitor, Screened
from fayet_ros.core.stamps import NS
from fayet_ros.core.uncertainty import Uncertainty, uncertainty
from fayet_ros.pipeline.config import PipelineSettings
from fayet_ros.pipeline.estimate import MIN_SAMPLES, PARTS, Estimate, Segment
from fayet_ros.preprocess.noise import NoiseMeter, predicted_noise
from fayet_ros.preprocess.preprocessor import Samples

__all__ = ['Screening']

# Without a window's solve (offline), the screened samples go into the sums every this many
# seconds of data ...
REFERENCE_PERIOD = 2.0
# ... where the estimate the residuals are screened at is renewed once the data in the sums
# have grown by this fraction since it was (every period on the first 20 s)
REFERENCE_GROWTH = 0.1
# Filtered samples kept for contact_wrench() [s]: the node's window and the filter delay
RECENT = 3.0


class Screening:
    """The screening's part of :class:`~fayet_ros.pipeline.identifier.Identifier` (a mixin:
    it feeds the identifier's sums and reads its estimate)."""

    if TYPE_CHECKING:  # the Identifier's, that these methods use
        settings: PipelineSettings
        estimator: Estimator
        estimate: Estimate | None
        monitor: ResidualMonitor
        noise: NoiseMeter
        force_mean: ForceMean
        segment_start: int | None
        segments: list[Segment]
        changes: list[int]
        keep_recent: bool
        unsaved: float
        _filter: tuple[NDArray[np.float64], float] | None
        _sign: float
        _sign_settled: bool
        _recent: Samples | None
        _accepted: list[Samples]
        _reference_ns: int | None
        _reference_data: float | None
        _reference_Z: NDArray[np.float64] | None
        _identified: bool
        _screened_ns: int | None
        _sample_ns: int | None
        _retired_events: Counter
        _log: Callable[[str, str], None]

        def _solve(self, *, cold: bool = False) -> Estimate: ...
        def _flip_sign(self) -> None: ...
        def _forget_state(self) -> None: ...
        def invalidate(self, reason: str) -> None: ...
        def count_rejected(self, cause: str, n: int = 1) -> None: ...
        @property
        def rejected(self) -> Counter: ...

    def _add(self, samples: Samples, *, flush: bool = False) -> None:
        """New samples, in the sign the sums are taken with, through the residual screening
        (contacts, payload changes) into the sums."""
        if self._sign < 0 and len(samples):
            samples = replace(samples, Gamma=-samples.Gamma, dGamma=-samples.dGamma)
        if len(samples) and self.segment_start is None:
            self.segment_start = int(samples.stamps[0])
        if len(samples) and self.keep_recent:
            recent = samples if self._recent is None else concat([self._recent, samples])
            keep = recent.stamps >= recent.stamps[-1] - int(RECENT * NS)
            self._recent = recent[int(np.argmax(keep)) :]
        if not self.settings.screen:
            self._commit(samples)
            return
        start, n = 0, len(samples)
        while start < n:
            # without windows, a commit (and maybe a new reference) every REFERENCE_PERIOD s
            stop = n
            due = self._reference_due()
            if due is not None:
                stop = max(int(np.searchsorted(samples.stamps, due, 'left')), start + 1)
            piece = samples if (start, stop) == (0, n) else samples[start:stop]
            self._screened(self.monitor.screen(piece))
            self._screened_ns = int(samples.stamps[stop - 1])
            start = stop
            if due is not None and self._screened_ns >= due:
                self._commit_accepted()
                sign = self._sign
                self._reference_ns = self._screened_ns
                if self._reference_grown():
                    self._refresh_reference()
                if self._sign != sign:  # flipped: the rest of the batch too
                    samples = replace(samples, Gamma=-samples.Gamma, dGamma=-samples.dGamma)
        if flush:
            self.count_rejected('contact', self.monitor.end_run())
            self._accepted.append(self.monitor.release())
        self._commit_accepted()

    def _reference_due(self) -> int | None:
        """Offline: the stamp [ns] of the next commit, where the screening's reference may
        be renewed (every REFERENCE_PERIOD s of screened stamps, from the segment's start);
        None with windows (each window's solve renews it)."""
        if self.settings.window is not None or self.segment_start is None:
            return None
        base = self._reference_ns if self._reference_ns is not None else self.segment_start
        return base + int(REFERENCE_PERIOD * NS)

    def _reference_grown(self) -> bool:
        """Offline: whether the data in the sums have grown by ``REFERENCE_GROWTH`` since the
        reference was renewed (always before the first one of a segment)."""
        last = self._reference_data
        return last is None or self.estimator.sums.duration >= (1.0 + REFERENCE_GROWTH) * last

    def _refresh_reference(self) -> None:
        """Offline (no window's solve to take it from): the estimate the residuals are
        screened at, the plain least squares of the data so far by the same CG (warm from the
        last one; no force weighting, barrier or prior: a screen, not the estimate),
        trusted when it fits and its mass, COM and inertia are identified."""
        est = self.estimator
        if est.sums.count < MIN_SAMPLES:
            return
        self._reference_data = est.sums.duration
        Z = least_squares(est.data, est.layout, self._reference_Z)
        if self.settings.auto_sign and not self._sign_settled and Z[3, 3] < 0:
            self._flip_sign()
            Z = -Z
        self._reference_Z = Z
        if not (self.noise.measured and Z[3, 3] > 0):
            self.monitor.set_reference(None, 0.0, None)
            return
        if not self._identified:
            # once identified in this segment, more data keep it so: not computed again
            u = uncertainty(est.sums, est.scores, Z, lag=est.lag)
            if u.known and u.identified['mass']:
                self._sign_settled = True
            self._identified = self._trusted(u)
        body = InertialParameters.from_pseudo_inertia(0.5 * (Z + Z.T))
        ok, sigma = reference_fit(est.data, Z, self._predicted(body))
        self.monitor.set_reference(Z if ok and self._identified else None, est.lag, sigma)
        self._set_span()

    @staticmethod
    def _trusted(u: Uncertainty | None) -> bool:
        """Whether an estimate that fits may screen the samples that follow: mass, COM and
        inertia identified (an inertia the data have not pinned down would make new motion
        look like a contact, or a new body)."""
        return u is not None and u.known and all(bool(u.identified[p]) for p in PARTS)

    def _predicted(self, body: InertialParameters | None) -> ResidualNoise:
        pre = self.settings.preprocess
        return predicted_noise(
            self.noise.levels,
            None if self._filter is None else self._filter[0],
            pre.stencil,
            body,
            float(np.linalg.norm(pre.gravity)),
        )

    def _set_span(self) -> None:
        if self._filter is not None:
            taps, rate = self._filter
            self.monitor.span = (taps.size + 2 * self.settings.preprocess.stencil + 3) / rate

    def _set_reference(self, fit: Fit | None, identified: bool) -> None:
        est = self.estimator
        ok = fit is not None and fit.ok and identified and est.Z is not None
        noise = fit.noise if ok and fit is not None else None
        self.monitor.set_reference(est.Z if ok else None, est.lag, noise)
        self._reference_Z = est.Z
        self._set_span()

    def _fit(self) -> Fit | None:
        est = self.estimator
        if est.Z is None or not self.noise.measured:
            return None  # e.g. resumed from a state file: judged once new data come
        pre = self.settings.preprocess
        fit = check_fit(
            est,
            self._predicted(est.parameters),
            gravity=pre.gravity,
            cutoff=pre.cutoff,
            auto_sign=self.settings.auto_sign,
            wrench_sign=pre.wrench_sign,
            measured_gravity=self.measured_gravity(),
            sign_reversed=self._sign < 0,
        )
        if not fit.ok and self.changes and self.settings.on_change == 'warn':
            at = ', '.join(f'{t * 1e-9:.2f}' for t in self.changes)
            fit = fit.with_warning(
                'change',
                f'the payload changed at {at} s (header stamps): the estimate mixes two '
                'bodies; identify them apart (--segments / on_change: reset)',
            )
        contacts = self.rejected.get('contact', 0)
        if not fit.ok and contacts:
            fit = fit.with_warning('contact', f'{contacts} samples were screened out as contacts')
        return fit

    def measured_gravity(self) -> NDArray[np.float64] | None:
        """The gravity (of the magnitude set) that the mean measured force points against,
        with the wrench's sign as set (``preprocess.wrench_sign``, whatever ``auto_sign``
        decided: under a wrong gravity it decides wrongly)
        (:class:`~fayet_ros.core.gravity.ForceMean`); None before a wrench met a pose."""
        pre = self.settings.preprocess
        return self.force_mean.gravity(float(np.linalg.norm(pre.gravity)), pre.wrench_sign)

    def _commit_accepted(self) -> None:
        """The screened samples into the sums, in one update (fewer, larger pieces)."""
        parts = [p for p in self._accepted if len(p)]
        self._accepted = []
        if parts:
            self._commit(concat(parts))

    def _screened(self, out: Screened) -> None:
        self._accepted.append(out.accept)
        self.count_rejected('contact', out.contact)
        self.count_rejected('payload_change_transition', out.transition)
        if out.gave_up:
            self._retired_events['screening_stopped'] += 1
            self._log(
                'warning',
                f'the residual stayed above the noise for more than {MAX_RUN:g} s and no '
                'body explains it: contact screening stops until the estimate fits again',
            )
        if out.change is None:
            return
        self._commit_accepted()  # the segment so far, complete before it is closed
        stamp = out.change
        self.changes.append(stamp)
        self._retired_events['payload_change'] += 1
        if self.settings.on_change == 'warn':
            self._log('warning', f'the payload changed at {stamp * 1e-9:.3f} s (header stamp)')
            if out.after is not None:
                self._commit(out.after)
            return
        # reset: the segment so far is closed with its own estimate, a new one starts
        if self.estimator.sums.count >= MIN_SAMPLES:
            closed = self._solve(cold=True)
            self.segments.append(Segment(self.segment_start or stamp, stamp, closed))
        self._log(
            'info',
            f'the payload changed at {stamp * 1e-9:.3f} s (header stamp): a new estimate starts',
        )
        self.estimator.reset()
        self.estimator.break_chain()
        self._restart_screening(keep_held=True)  # the closing solve set the old body
        self.estimate = None
        self.segment_start = stamp
        self._forget_state()
        self.invalidate(f'payload change at {stamp * 1e-9:.3f} s: a new estimate starts')
        if out.after is not None:
            self._commit(out.after)

    def _commit(self, samples: Samples) -> None:
        """Samples (already in the sums' sign) into the sums."""
        if not len(samples):
            return
        self.estimator.update(samples.Psi, samples.Gamma, samples.weights, samples.dGamma)
        self._sample_ns = int(samples.stamps[-1])
        self.unsaved += float(samples.weights.sum())

    def contact_wrench(self, stamps: NDArray[np.int64]) -> NDArray[np.float64] | None:
        """The external (contact) wrench (n, 6: force, torque) at wrench ``stamps`` [ns], in
        the recorded stream's axes and sign: the low-passed recorded wrench minus the bias
        and what the current estimate explains (docs/method.md §3.16). The filtered samples
        describe the signal a filter delay before their stamps, so rows within that delay of
        the newest sample are nan (not known yet). None without an estimate that fits, or
        with world-frame wrenches."""
        est, Z = self.estimate, self.estimator.Z
        recent = self._recent
        if (
            est is None
            or Z is None
            or est.fit is None
            or not est.fit.ok
            or self.settings.preprocess.wrench_frame != 'body'
            or recent is None
            or len(recent) < 2
        ):
            return None
        delay = 0
        if self._filter is not None:
            taps, rate = self._filter
            delay = int(round((taps.size - 1) / 2 / rate * NS))
        offset = int(round(self.settings.time_offset * NS))
        # the filtered sample at stamp t is the signal at t - delay, on the pose clock
        t = (recent.stamps - delay - offset).astype(np.float64)
        M, F = sample_residuals(recent.Psi, recent.Gamma, Z, recent.dGamma, self.estimator.lag)
        w = np.concatenate([F, M], axis=1)
        q = stamps.astype(np.float64)
        out = np.full((stamps.size, 6), np.nan)
        inside = (q >= t[0]) & (q <= t[-1])
        for i in range(6):
            out[inside, i] = np.interp(q[inside], t, w[:, i])
        # residual = model - measured: the contact is its opposite, in the recorded sign
        return -self._sign * self.settings.preprocess.wrench_sign * out

    def _restart_screening(self, *, keep_held: bool = False) -> None:
        """The sums start again (a reset, a restart, a payload change): no reference body,
        nothing in the screening's delay line (``keep_held``: the samples it holds go on, as
        after a payload change, where they are the new body's), a new segment."""
        if keep_held:
            self.monitor.set_reference(None, 0.0, None)
        else:
            self.monitor = ResidualMonitor(detect_change=self.settings.on_change != 'off')
            self._accepted = []
            self._recent = None
            self.segment_start = None
        self._reference_ns = self._reference_Z = self._reference_data = None
        self._identified = False
