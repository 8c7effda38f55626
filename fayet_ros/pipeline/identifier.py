"""Streams -> windows -> estimates: the one implementation that the command line, the node
and the fleet all call.

An :class:`Identifier` takes pose and wrench arrays in any chunking (a bag's chunks, the
messages a node took from its subscriptions), cuts them into windows of data time, pushes
each window through one :class:`~fayet_ros.preprocess.preprocessor.Preprocessor` into one
:class:`~fayet_ros.core.estimator.Estimator`, re-solves by warm-started conjugate gradients and
returns an :class:`~fayet_ros.pipeline.estimate.Estimate` per window. It also keeps the
counters of rejected samples and repairs across streams.

Words used here:

- window: ``window`` seconds of data between two estimates, measured on the header stamps
  by each stream's data clock (:mod:`fayet_ros.pipeline.windows`). None: no windows, one
  estimate at the end of the stream (offline).
- stream: what comes between two flushes. :meth:`Identifier.flush` processes the stream to
  its last sample (as at the end of a recording, or when a live input falls silent) and the
  next data start a new stream; the sums are kept.
- gap: an interval of a stream's header stamps longer than 2.5 nominal intervals
  (:mod:`fayet_ros.preprocess.stages.gaps`); its missing messages are counted as ``pose_gap`` /
  ``wrench_gap`` in :attr:`Identifier.rejected`, once, across windows, chunks and streams
  (the stamps decide: a live input that falls silent and goes on where its stamps left off
  has no gap); more than 1 % of a stream missing is worth a warning (:attr:`Gaps.warn`).
- state file: the running sums saved and resumed (:mod:`fayet_ros.pipeline.state_file`).
- screening: contacts and payload changes kept out of the sums
  (:mod:`fayet_ros.pipeline.screen`).

Numpy only (no ROS, no rosbags): the adapters convert their messages to arrays.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import replace
import os
import time

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.estimator import Estimator
from fayet_ros.core.gravity import ForceMean
from fayet_ros.core.screening import ResidualMonitor
from fayet_ros.core.solvers import CGResult
from fayet_ros.core.stamps import NS
from fayet_ros.core.uncertainty import Uncertainty
from fayet_ros.pipeline.config import PipelineSettings, SettingsError
from fayet_ros.pipeline.estimate import MIN_SAMPLES, Estimate, Segment, WindowInfo
from fayet_ros.pipeline.screen import Screening
from fayet_ros.pipeline.state_file import StateFile
from fayet_ros.pipeline.streams import CLOCK_SAMPLES, Stream, stamp_rate, to_ns
from fayet_ros.pipeline.windows import WindowGrid
from fayet_ros.preprocess.noise import NoiseMeter
from fayet_ros.preprocess.preprocessor import Preprocessor, Samples
from fayet_ros.preprocess.stages.fir import MAX_CUTOFF_RATIO
from fayet_ros.preprocess.stages.gaps import Gaps, stream_gaps

__all__ = ['Identifier']


# Live, a clock offset estimated above this [s] is put on the wrench stamps and the sums
# restarted (the estimate is first-order in the offset)
LIVE_LAG = 1e-3


Log = Callable[[str, str], None]  # (level 'info' | 'warning', message)


class Identifier(WindowGrid, Screening, StateFile):
    """Streams -> windows -> estimates (see the module docstring).

    State in the open: ``settings``, ``preprocessor``, ``estimator``, ``estimate`` (the
    last :class:`Estimate`, None before one), ``window_info``, ``windows`` and
    ``flushes`` (since the last reset); ``rejected``, ``events``, ``received`` count input
    samples across streams since the last reset, ``gaps`` the gaps of each stream's stamps.
    ``log(level, message)`` receives what is worth telling a user (state file events). The
    window grid, the screening and the state file are its parts in their own modules.
    """

    def __init__(self, settings: PipelineSettings = PipelineSettings(), *, log: Log | None = None):
        self.settings = settings
        self._log = log or (lambda level, message: None)
        self._gaps = stream_gaps()  # across preprocessors, until a reset
        self.preprocessor = Preprocessor(settings.preprocess, gaps=self._gaps)
        self.estimator = Estimator(settings.estimator)
        self._pose, self._wrench = Stream(7), Stream(6)
        self._retired_rejected: Counter = Counter()
        self._retired_events: Counter = Counter()
        self._retired_received = [0, 0]
        self._adapter_rejected: Counter = Counter()
        self.estimate: Estimate | None = None
        self.pose_rate: float | None = None  # of the input [Hz], once known
        self.window_info = WindowInfo()
        self.windows = 0
        self.flushes = 0
        self._anchor: int | None = None  # window grid origin [ns, data clock]
        self._end: int | None = None  # end of the current window [ns]
        self._sample_ns: int | None = None  # stamp of the newest sample in the sums
        self._pushed = False  # data pushed since the last flush
        # the sign the samples are taken with, on top of the preprocessor's (auto_sign): +1
        # or -1, and whether it is settled (once the mass is identified it no longer flips)
        self._sign = 1.0
        self._sign_settled = False
        # why the last estimate no longer holds (a reset, a restart), until an adapter took it
        self._invalidated: str | None = None
        self._offset_learned = False  # the clock offset put on the stamps (live)
        self._last_invalidation = ''
        # the fit, contacts and payload changes (fayet_ros.core.fit)
        self.noise = NoiseMeter()
        self.force_mean = ForceMean()  # where gravity points, by the measured force
        self.monitor = ResidualMonitor(detect_change=settings.on_change != 'off')
        self._reference_ns: int | None = None  # stamp of the newest sample at the reference
        self._reference_data: float | None = None  # the sums' duration [s] at it (offline)
        self.segments: list[Segment] = []  # closed by payload changes
        self.segment_start: int | None = None  # stamp of the current segment's first sample
        self.changes: list[int] = []  # stamps [ns] of the payload changes found
        self._recent: Samples | None = None  # the newest filtered samples (contact_wrench)
        self.keep_recent = False  # set by an adapter that calls contact_wrench()
        self._reference_Z: NDArray[np.float64] | None = None  # warm start of the reference
        self._identified = False  # the reference identified in this segment (offline)
        self._screened_ns: int | None = None  # stamp of the newest screened sample
        self._accepted: list[Samples] = []  # screened, for the sums at the end of _add
        # the low-pass of the samples in the sums: taps and rate [Hz], once designed
        self._filter: tuple[NDArray[np.float64], float] | None = None
        self.longest_run = 0  # samples: the longest unbroken run into the low-pass, any stream
        # the state file
        self.state_path = settings.state_file
        self.unsaved = 0.0  # s of data in the sums not saved yet
        self.saves = 0
        self.resumed = 'no'
        self.state_note = 'not saved yet' if self.state_path else 'off'
        self.state_problem = ''  # why the state file is not to be relied on ('' = none)
        if self.state_path:
            folder = os.path.dirname(os.path.abspath(self.state_path))
            if os.path.isdir(self.state_path) or not os.path.isdir(folder):
                what = 'a folder' if os.path.isdir(self.state_path) else f'no folder {folder}'
                raise ValueError(
                    'Expected state_file to be a file path in an existing folder, got '
                    f'{self.state_path!r} ({what}).'
                )

    # ------------------------------------------------------------------ counters
    @property
    def rejected(self) -> Counter:
        """Rejected input samples by cause since the last reset (core and adapter causes);
        ``pose_gap``, ``wrench_gap``: the messages missing in the gaps of the stamps."""
        total: Counter = Counter()
        total.update(self._retired_rejected)
        total.update(self.preprocessor.rejected)
        total.update(self._adapter_rejected)
        for name, counter in self._gaps.items():
            if counter.missing:
                total[f'{name}_gap'] += counter.missing
        return total

    @property
    def gaps(self) -> dict[str, Gaps]:
        """The gaps of the ``pose`` and ``wrench`` streams' stamps since the last reset."""
        return {name: counter.gaps for name, counter in self._gaps.items()}

    @property
    def events(self) -> Counter:
        """Repairs of the input since the last reset (interpolated poses, jumps back...)."""
        total: Counter = Counter()
        total.update(self._retired_events)
        total.update(self.preprocessor.events)
        return total

    @property
    def received(self) -> tuple[int, int]:
        """Pose and wrench samples pushed since the last reset."""
        p, w = self.preprocessor.received
        return (
            self._retired_received[0] + p + self._pose.buffered,
            self._retired_received[1] + w + self._wrench.buffered,
        )

    @property
    def lowpass(self) -> tuple[NDArray[np.float64], float] | None:
        """The low-pass of the samples in the sums: (taps, rate [Hz]), once designed."""
        return self._filter

    def count_rejected(self, cause: str, n: int = 1) -> None:
        """Count input that an adapter dropped before it became arrays (e.g. a message that
        does not decode), beside the core's causes."""
        if n:
            self._adapter_rejected[cause] += int(n)

    @property
    def needs_flush(self) -> bool:
        """Whether data came since the last flush (a flush would process something)."""
        return self._pushed or bool(self._pose.buffered or self._wrench.buffered)

    def flush(self, *, cold: bool = False) -> Estimate | None:
        """The stream has ended: process it to its last sample (the filter's tail and what
        the latency held), solve, and start a new stream (the sums are kept). ``cold``:
        solve from scratch rather than from the last estimate, so that the answer does not
        depend on the windows solved before (offline)."""
        return self._process(flush=True, cold=cold)

    # ------------------------------------------------------------------ processing
    def _process(self, *, flush: bool, solve: bool = True, cold: bool = False) -> Estimate | None:
        """One window: buffered arrays -> preprocessor -> sums -> solve; the state file
        saved when ``state_period`` of data has come since the last save."""
        started = time.perf_counter()
        pose_stamps, pose_values = self._pose.take()
        wrench_stamps, wrench_values = self._wrench.take()
        self._check_rate(pose_stamps, wrench_stamps.size)
        self.noise.add_poses(pose_stamps, pose_values)
        self.noise.add_wrenches(wrench_stamps, wrench_values)
        self.force_mean.add(
            pose_stamps, pose_values, wrench_stamps, wrench_values,
            world=self.settings.preprocess.wrench_frame == 'world',
        )  # fmt: skip
        pre = self.preprocessor
        pre.push_poses(pose_stamps, pose_values[:, :3], pose_values[:, 3:])
        pre.push_wrenches(wrench_stamps, wrench_values[:, :3], wrench_values[:, 3:])
        if pose_stamps.size or wrench_stamps.size:
            self._pushed = True
        samples = pre.finish() if flush else pre.step()
        if pre.taps is not None and pre.rate:
            self._filter = (pre.taps, pre.rate)
        self.longest_run = max(self.longest_run, pre.longest_run)
        self._add(samples, flush=flush)
        self.windows += 1
        if flush:
            self.flushes += 1
            self._new_stream()
        info = WindowInfo(stamp_rate(pose_stamps), stamp_rate(wrench_stamps), len(samples))
        estimate = None
        sums = self.estimator.sums
        if (
            solve
            and (len(samples) or cold)
            and sums.count >= MIN_SAMPLES
            and sums.duration >= self.settings.min_duration
        ):
            estimate = self._solve(cold=cold)
            info.solve_ms = estimate.solve_seconds * 1e3
            if self._learn_offset(estimate):
                estimate = None  # the sums start again on the corrected stamps
        # saved at the window that brings state_period of data (to the nearest window),
        # and at the end of a stream
        window = self.settings.window or 0.0
        due = self.unsaved >= self.settings.save_every - 0.5 * window
        if self.state_path and self.unsaved > 0 and (due or flush):
            self._save_state()
        info.processing_ms = (time.perf_counter() - started) * 1e3
        self.window_info = info
        return estimate

    def _check_rate(self, stamps: NDArray[np.int64], wrenches: int) -> None:
        """The low-pass cutoff must lie below the pose stream's Nyquist frequency (with room
        for the filter's transition band): refuse it, with the numbers, once the rate is known
        (the window's data are dropped and counted as ``cutoff_too_high``)."""
        if self.pose_rate is None and stamps.size > CLOCK_SAMPLES:
            steps = np.diff(np.sort(stamps))
            steps = steps[steps > 0]
            if steps.size:
                self.pose_rate = NS / float(np.median(steps))
        cutoff, rate = self.settings.preprocess.cutoff, self.pose_rate
        if rate is not None and cutoff > MAX_CUTOFF_RATIO * rate:
            self.count_rejected('pose_cutoff_too_high', stamps.size)
            self.count_rejected('wrench_cutoff_too_high', wrenches)
            raise SettingsError(
                f'the cutoff {cutoff:g} Hz is above what {rate:.0f} Hz poses allow '
                f'({MAX_CUTOFF_RATIO:g} x the pose rate: {MAX_CUTOFF_RATIO * rate:.0f} Hz); '
                'use a lower cutoff (default 4 Hz)'
            )

    def _solve(self, *, cold: bool = False) -> Estimate:
        est = self.estimator
        if cold:
            est.Z = est.Z_data = None
            est.prior_result = None
            est.force_weight = (
                1.0 if est.settings.force_weight is None else float(est.settings.force_weight)
            )
        started = time.perf_counter()
        result, u = self._decide_sign(est.solve())
        if u is None:
            u = est.uncertainty()
        elapsed = time.perf_counter() - started
        assert est.Z is not None  # solve() made one
        sign = self.settings.preprocess.wrench_sign * self._sign
        bias = est.bias
        if bias is not None:  # back to the recorded stream's sign
            bias = (sign * bias[0], sign * bias[1])
        self.estimate = Estimate(
            stamp=self._sample_ns or 0,
            Z=est.Z.copy(),
            parameters=est.parameters,
            bias=bias,
            uncertainty=u,
            result=result,
            constrained=est.constrained,
            residual_rms=est.residual_rms,
            force_weight=est.force_weight,
            samples=est.sums.count,
            duration=est.sums.duration,
            solve_seconds=elapsed,
            wrench_sign=sign,
            time_offset=self.settings.time_offset - est.lag,
            prior=est.prior_result,
            Z_data=None if est.Z_data is None else est.Z_data.copy(),
            data_only_uncertainty=(
                est.data_only_uncertainty() if est.prior_result is not None else None
            ),
            fit=self._fit(),
        )
        if self.settings.screen:
            self._reference_ns = self._sample_ns
            self._reference_data = est.sums.duration
            self._set_reference(self.estimate.fit, self._trusted(u))
        return self.estimate

    def _decide_sign(self, result: CGResult) -> tuple[CGResult, Uncertainty | None]:
        """With ``auto_sign``, until settled: a negative least-squares mass means that the
        sensor reports the reaction (method.md §3.13): every sample so far is flipped and
        the estimate solved again; settled once the mass is identified. The solve's result,
        and the estimate's uncertainty if it was computed to decide (None: not computed)."""
        est = self.estimator
        if self.settings.auto_sign and not self._sign_settled and result.H[3, 3] < 0:
            self._flip_sign()
            result = est.solve()
        if self.settings.auto_sign and not self._sign_settled:
            u = est.uncertainty()
            if u is not None and u.identified['mass']:
                self._sign_settled = True
            return result, u
        return result, None

    def _flip_sign(self) -> None:
        """Every sample so far taken with the wrench's sign flipped (exact: the sums')."""
        self.estimator.negate_wrench()
        self.monitor.negate()
        self._recent = None
        self._reference_Z = None
        self._sign = -self._sign

    def _learn_offset(self, estimate: Estimate) -> bool:
        """Live (with windows): once the clock offset is estimated from identified data and
        above ``LIVE_LAG``, put it on the stamps and start the sums again (the estimate is
        first-order in the offset; exact once it is small). Before a first publication, so
        nothing published is withdrawn. Whether the sums restarted."""
        est = self.estimator
        if self.settings.window is None or not est.settings.lag or self._offset_learned:
            return False
        if estimate.withheld != () or abs(est.lag) < LIVE_LAG:
            if estimate.withheld == ():
                self._offset_learned = True  # identified and small: nothing to do
            return False
        offset = self.settings.time_offset - est.lag
        self._log(
            'info',
            f'the wrench stamps are {1e3 * est.lag:.2f} ms late: from now on {1e3 * offset:+.2f} '
            'ms are added to them, and the sums start again',
        )
        delta = to_ns(offset) - to_ns(self.settings.time_offset)
        self.settings = replace(self.settings, time_offset=offset)
        self._new_stream()
        self._gaps['wrench'].shift(delta)  # the wrench stamps move by it from now on
        self.estimator.reset()
        self._restart_screening()
        self.estimate = None
        self._sign, self._sign_settled = 1.0, False
        self._offset_learned = True
        self._retired_events['clock_offset_applied'] += 1
        return True

    def _new_stream(self) -> None:
        """A new stream: a new preprocessor (its predecessor's counts are kept)."""
        pre = self.preprocessor
        pre.retire()
        self._retired_rejected.update(pre.rejected)
        self._retired_events.update(pre.events)
        self._retired_received[0] += pre.received[0]
        self._retired_received[1] += pre.received[1]
        self.preprocessor = Preprocessor(self.settings.preprocess, gaps=self._gaps)
        # the next block of the uncertainty does not follow the last one (no lag-1 term)
        self.estimator.break_chain()
        self._pushed = False
        self._anchor = self._end = None
        self._pose.reset_clock()
        self._wrench.reset_clock()

    # ------------------------------------------------------------------ control
    def configure(self, settings: PipelineSettings) -> bool:
        """Apply new settings; returns whether the sums were restarted (a change of the
        preprocessing or of the unknowns restarts them, and deletes the state file; the
        window, forgetting and the rest apply live)."""
        restart = self.settings.restarts(settings)
        if settings.state_file != self.settings.state_file:
            raise ValueError('Expected the same state_file: it cannot change while running.')
        delta = to_ns(settings.time_offset) - to_ns(self.settings.time_offset)
        self.settings = settings
        self.monitor.detect_change = settings.on_change != 'off'
        if restart:
            self._new_stream()
            # what is buffered and counted from now on is on the new clock
            self._wrench.shift(delta)
            self._gaps['wrench'].shift(delta)
            self.estimator = Estimator(settings.estimator)
            self.force_mean = ForceMean()
            self._restart_screening()
            self.estimate = None
            self._sample_ns = None
            self._sign, self._sign_settled = 1.0, False
            self._offset_learned = False
            self._forget_state()
            self.invalidate('the settings changed: the sums restarted')
        else:
            self.estimator.settings = settings.estimator
        return restart

    def reset(self) -> str:
        """Forget all data, the estimate, the counters and the state file (a new payload);
        what was cleared, as a line for the user."""
        sums = self.estimator.sums
        message = f'cleared {sums.count} samples ({sums.duration:.1f} s of data) and the estimate'
        self._pose.clear()
        self._wrench.clear()
        self._gaps = stream_gaps()
        self._new_stream()
        self.estimator.reset()
        self.force_mean = ForceMean()
        self._restart_screening()
        self.segments, self.changes = [], []
        self.estimate = None
        self._sample_ns = None
        self._sign, self._sign_settled = 1.0, False
        self._forget_state()
        self.invalidate('reset: a new payload')
        self._retired_rejected.clear()
        self._retired_events.clear()
        self._retired_received = [0, 0]
        self._adapter_rejected.clear()
        self.windows = self.flushes = 0
        self.window_info = WindowInfo()
        if self.state_path:
            message += f'; state file {self.state_note}'
        return message

    def invalidate(self, reason: str) -> None:
        """The estimate so far no longer describes the payload (a reset, a restart, a payload
        change): adapters that published it must withdraw it (:meth:`take_invalidation`)."""
        self.estimate = None
        self._invalidated = self._last_invalidation = reason

    def take_invalidation(self) -> str | None:
        """Why the published estimate no longer holds, once (None when it still does)."""
        reason, self._invalidated = self._invalidated, None
        return reason

    @property
    def no_estimate(self) -> str:
        """Why there is no estimate now ('' while there is one)."""
        if self.estimate is not None:
            return ''
        return self._last_invalidation or 'no estimate yet'
