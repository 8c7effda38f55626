"""Streams -> windows -> estimates: the one implementation that the command line, the node
and the fleet all call.

An :class:`Identifier` takes pose and wrench arrays in any chunking (a bag's chunks, the
messages a node took from its subscriptions), cuts them into windows of data time, pushes
each window through one :class:`~fayet_ros.preprocess.preprocessor.Preprocessor` into one
:class:`~fayet_ros.core.estimator.Estimator`, re-solves by warm-started conjugate gradients and
returns an :class:`Estimate` per window. It also keeps the counters of rejected samples and
repairs across streams, and the state file.

Words used here:

- window: ``window`` seconds of data between two estimates, measured on the header stamps,
  so that a bag replayed at any rate, or read offline, gives the same windows. None: no
  windows, one estimate at the end of the stream (offline).
- data clock: the median stamp of the newest 9 messages of a stream (in arrival order); the
  window grid follows it, so that a lone far-off stamp (garbage, a clock glitch) neither
  ends a window early nor moves the grid (the preprocessor itself rejects such a stamp as
  ``*_stamp_outlier``, and tells a real jump back in time, a looped bag, from it). When the
  clocks of all streams step back by more than a window plus ``jump``, the grid starts over.
- stream: what comes between two flushes. :meth:`Identifier.flush` processes the stream to
  its last sample (as at the end of a recording, or when a live input falls silent) and the
  next data start a new stream; the sums are kept.
- gap: an interval of a stream's header stamps longer than 2.5 nominal intervals
  (:mod:`fayet_ros.preprocess.stages.gaps`); its missing messages are counted as ``pose_gap`` /
  ``wrench_gap`` in :attr:`Identifier.rejected`, once, across windows, chunks and streams
  (the stamps decide: a live input that falls silent and goes on where its stamps left off
  has no gap); more than 1 % of a stream missing is worth a warning (:attr:`Gaps.warn`).
- state file: with ``state_file`` set, the running sums are saved atomically
  (:meth:`fayet_ros.core.estimator.Estimator.save`) every ``state_period`` seconds of data (0:
  every window) and at each flush, together with the settings the sums depend on; a file
  made with the same settings is resumed by :meth:`Identifier.restore`; a corrupt or
  incompatible one is never trusted (moved aside to ``<state_file>.rejected``). A kill -9
  loses at most ``state_period`` plus ``latency`` seconds of data. :meth:`Identifier.reset`
  and a change of a setting that restarts the sums delete it.
- withheld: the parts of an estimate (mass, com, inertia) that are not identified
  (:class:`fayet_ros.core.uncertainty.Uncertainty`); a consumer that loads the estimate as a
  payload model should get it only when nothing is withheld.

Numpy only (no ROS, no rosbags): the adapters convert their messages to arrays.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, replace
import math
import os
import time

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.barrier import ConstrainedResult
from fayet_ros.core.estimator import Estimator, EstimatorSettings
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
from fayet_ros.core.posterior import PriorResult
from fayet_ros.core.samples import concat
from fayet_ros.core.screening import MAX_RUN, ResidualMonitor, Screened
from fayet_ros.core.solvers import CGResult
from fayet_ros.core.stamps import NS
from fayet_ros.core.uncertainty import Uncertainty, uncertainty
from fayet_ros.preprocess.batches import Poses, Wrenches
from fayet_ros.preprocess.noise import NoiseMeter, predicted_noise
from fayet_ros.preprocess.preprocessor import Preprocessor, PreprocessSettings, Samples
from fayet_ros.preprocess.stages.fir import MAX_CUTOFF_RATIO
from fayet_ros.preprocess.stages.gaps import Gaps, stream_gaps

__all__ = [
    'PARTS',
    'PipelineSettings',
    'Estimate',
    'Segment',
    'WindowInfo',
    'ON_CHANGE',
    'Identifier',
    'state_meta',
    'BIAS_MODES',
    'SettingsError',
    'estimate_bias',
]

#: The parts of an estimate that are identified (or not) each on their own.
PARTS = ('mass', 'com', 'inertia')
# The data clock of a stream is the median stamp of its newest this many messages: a lone
# far-off stamp (fewer than half of them) never becomes the clock
CLOCK_SAMPLES = 9
# Messages buffered beyond this many force a window (memory stays bounded even when the
# stamps never reach the window's end, e.g. a bag looped with its old stamps)
MAX_BUFFERED = 200_000
# Without windows (offline), the preprocessor is stepped every this many messages
STEP_EVERY = 20_000
# Fewest samples in the sums for a solve
MIN_SAMPLES = 20
# Live, a clock offset estimated above this [s] is put on the wrench stamps and the sums
# restarted (the estimate is first-order in the offset: 1 ms costs about 0.005 % of the mass)
LIVE_LAG = 1e-3
# Without a window's solve (offline), the estimate the residuals are screened at is renewed
# every this many seconds of data
REFERENCE_PERIOD = 2.0
#: ``on_change`` settings: start a new estimate at a payload change, only say it, or do not
#: test for one
ON_CHANGE = ('reset', 'warn', 'off')


class SettingsError(ValueError):
    """The settings do not fit the data (e.g. a cutoff above the pose stream's Nyquist
    frequency); the message says what to change."""


@dataclass(frozen=True)
class PipelineSettings:
    """Everything the pipeline is configured by.

    - ``preprocess``, ``estimator``: the core's settings
    - ``window`` [s of data]: between two estimates; None = one estimate at each flush
    - ``min_duration`` [s of data]: in the sums before the first estimate
    - ``state_file``: path of the saved running sums; '' = none
    - ``state_period`` [s of data]: between two saves of the state file; 0 = every window
    - ``time_offset`` [s]: added to the wrench stamps to put them on the pose clock (a sensor
      whose stamps are 4 ms late: -0.004); with ``estimator.lag`` the rest is estimated
    - ``auto_sign``: the wrench's sign is decided from the data (on top of
      ``preprocess.wrench_sign``): a negative least-squares mass is impossible, so a sensor
      that reports the reaction (the sign of most F/T sensors) is recognised and flipped
    - ``screen``: samples whose residual at an estimate that fits is far above the noise
      for a sustained time (a contact) are kept out of the sums (:mod:`fayet_ros.core.fit`)
    - ``on_change``: at a payload change (the residual jumps and a new body explains it),
      ``reset`` closes the segment and starts a new estimate, ``warn`` says so and goes on,
      ``off`` does not test for one
    """

    preprocess: PreprocessSettings = PreprocessSettings()
    estimator: EstimatorSettings = EstimatorSettings()
    window: float | None = 1.0
    min_duration: float = 3.0
    state_file: str = ''
    state_period: float = 0.0
    auto_sign: bool = True
    time_offset: float = 0.0
    screen: bool = True
    on_change: str = 'reset'

    def __post_init__(self) -> None:
        if self.on_change not in ON_CHANGE:
            raise ValueError(
                f"Expected on_change 'reset', 'warn' or 'off', got {self.on_change!r}."
            )
        if self.window is not None and not (self.window > 0 and math.isfinite(self.window)):
            raise ValueError(f'Expected window > 0 s, got {self.window}.')
        if not (self.min_duration >= 0 and math.isfinite(self.min_duration)):
            raise ValueError(f'Expected min_duration >= 0 s, got {self.min_duration}.')
        if not (self.state_period >= 0 and math.isfinite(self.state_period)):
            raise ValueError(f'Expected state_period >= 0 s, got {self.state_period}.')
        half_life = self.estimator.half_life
        # with forgetting the sums hold at most half_life / ln 2 seconds of data
        if half_life > 0 and self.min_duration >= half_life / math.log(2):
            raise ValueError(
                f'Expected min_duration < half_life / ln 2 = {half_life / math.log(2):g} s '
                f'(the most data the forgetting keeps), got min_duration '
                f'{self.min_duration:g} s and half_life {half_life:g} s.'
            )

    @property
    def save_every(self) -> float:
        """Seconds of data between two saves of the state file."""
        if self.state_period > 0:
            return self.state_period
        return self.window if self.window is not None else math.inf

    def restarts(self, other: PipelineSettings) -> bool:
        """Whether changing from these settings to ``other`` restarts the sums (the model of
        the samples or the unknowns change)."""
        return (
            self.preprocess != other.preprocess
            or self.estimator.layout != other.estimator.layout
            or self.auto_sign != other.auto_sign
            or self.time_offset != other.time_offset
            or self.estimator.lag != other.estimator.lag
        )


#: ``bias`` settings: estimate the sensor's offset, assume none, or decide by the frame
BIAS_MODES = ('auto', 'estimate', 'zero')


def estimate_bias(mode: str, wrench_frame: str) -> bool:
    """Whether the sensor's bias is estimated: ``auto`` estimates it for body-frame wrenches
    (an F/T sensor) and not for world-frame ones (docs/method.md §3.12: a world-axis offset
    cannot be told from a constant applied force). ValueError for a mode that cannot be."""
    if mode not in BIAS_MODES:
        raise ValueError(f"Expected bias 'auto', 'estimate' or 'zero', got {mode!r}.")
    if mode == 'estimate' and wrench_frame == 'world':
        raise ValueError(
            'Expected bias zero or auto with world-frame wrenches: an offset in world axes '
            'cannot be told from a constant applied force (docs/method.md §3.12).'
        )
    return mode == 'estimate' or (mode == 'auto' and wrench_frame == 'body')


def state_meta(pre: PreprocessSettings) -> dict[str, str]:
    """The settings the running sums depend on, as strings pinned in the state file (a file
    made with other values is refused)."""
    return {
        'wrench_frame': pre.wrench_frame,
        'wrench_sign': f'{pre.wrench_sign:+g}',
        'gravity': ' '.join(repr(float(g)) for g in pre.gravity),
        'cutoff': repr(float(pre.cutoff)),
        'stencil': str(int(pre.stencil)),
    }


@dataclass(frozen=True)
class Estimate:
    """One solve of the pipeline.

    ``stamp``: header stamp [ns] of the newest sample in the sums; ``Z``: the unknowns
    (``H`` its symmetric part); ``parameters``: (m, c, I_G), None if the mass is not > 0;
    ``bias``: (force [N], torque [N m]) in the recorded wrench's own axes and sign (before
    ``wrench_sign``), None when not estimated; ``uncertainty``; ``result``: the CG of the
    unconstrained problem; ``constrained``: the H ≻ 0 solve (None when not configured);
    ``samples``, ``duration`` [s]: in the sums; ``solve_seconds``: wall time of the solve;
    ``wrench_sign``: +1 when the recorded wrench is what acts on the body, -1 when the sensor
    reports the reaction (as set, or as decided from the data); ``time_offset`` [s]: what
    puts the wrench stamps on the pose clock (as set plus as estimated); with a prior
    (``EstimatorSettings.prior``): ``prior`` (:class:`~fayet_ros.core.posterior.PriorResult`),
    ``Z_data`` the data-only estimate beside it and ``data_only_uncertainty`` its
    uncertainty (``uncertainty`` is then the posterior one, docs/method.md (M44)).
    """

    stamp: int
    Z: NDArray[np.float64]
    parameters: InertialParameters | None
    bias: tuple[NDArray[np.float64], NDArray[np.float64]] | None
    uncertainty: Uncertainty | None
    result: CGResult
    constrained: ConstrainedResult | None
    residual_rms: float
    force_weight: float
    samples: int
    duration: float
    solve_seconds: float
    wrench_sign: float = 1.0
    time_offset: float | None = None
    prior: PriorResult | None = None
    Z_data: NDArray[np.float64] | None = None
    data_only_uncertainty: Uncertainty | None = None
    fit: Fit | None = None

    @property
    def H(self) -> NDArray[np.float64]:
        return 0.5 * (self.Z + self.Z.T)

    @property
    def H_data(self) -> NDArray[np.float64]:
        """H of the data-only estimate (the estimate itself without a prior)."""
        Z = self.Z if self.Z_data is None else self.Z_data
        return 0.5 * (Z + Z.T)

    @property
    def identified(self) -> dict[str, bool]:
        """Per part: the data determine it and the model fits (``fit.ok``)."""
        u = self.uncertainty
        fits = self.fit is None or self.fit.ok
        if u is None or self.parameters is None:
            return dict.fromkeys(PARTS, False)
        return {part: bool(u.identified[part]) and fits for part in PARTS}

    @property
    def withheld(self) -> tuple[str, ...]:
        """Parts not identified (all of them without an uncertainty or a positive mass, or
        when the model does not fit)."""
        return tuple(part for part, known in self.identified.items() if not known)


@dataclass(frozen=True)
class Segment:
    """The estimate of one payload between two changes: ``start``, ``end`` [ns]: header
    stamps of its first and last samples (a change's stamp ends one and starts the next)."""

    start: int
    end: int
    estimate: Estimate


@dataclass
class WindowInfo:
    """What happened in the last processed window (for diagnostics)."""

    pose_rate: float = float('nan')
    wrench_rate: float = float('nan')
    new_samples: int = 0
    processing_ms: float = float('nan')
    solve_ms: float = float('nan')


def _rate(stamps: NDArray[np.int64]) -> float:
    """Messages per second of header-stamp time [Hz]."""
    if stamps.size < 2:
        return float('nan')
    span = float(stamps.max() - stamps.min()) / NS
    return (stamps.size - 1) / span if span > 0 else float('nan')


def _ns(seconds: float) -> int:
    return int(round(seconds * NS))


def _upper_median(x: NDArray[np.int64]) -> int:
    return int(np.sort(x)[x.size // 2])


class _Stream:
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
            out[i] = _upper_median(both[: hist.size + i + 1])
        if stamps.size > start:
            windows = np.lib.stride_tricks.sliding_window_view(both, k)
            out[start:] = np.partition(windows, k // 2, axis=1)[-(stamps.size - start) :, k // 2]
        return out

    @property
    def clock(self) -> int | None:
        return _upper_median(self.recent) if self.recent.size else None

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


# Filtered samples kept for contact_wrench() [s]: the node's window and the filter delay
RECENT = 3.0


def _as_arrays(batch: Poses | Wrenches | None, kind: str) -> tuple[NDArray, NDArray]:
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


Log = Callable[[str, str], None]  # (level 'info' | 'warning', message)


class Identifier:
    """Streams -> windows -> estimates (see the module docstring).

    State in the open: ``settings``, ``preprocessor``, ``estimator``, ``estimate`` (the
    last :class:`Estimate`, None before one), ``window_info``, ``windows`` and
    ``flushes`` (since the last reset); ``rejected``, ``events``, ``received`` count input
    samples across streams since the last reset, ``gaps`` the gaps of each stream's stamps.
    ``log(level, message)`` receives what is worth telling a user (state file events).
    """

    def __init__(self, settings: PipelineSettings = PipelineSettings(), *, log: Log | None = None):
        self.settings = settings
        self._log = log or (lambda level, message: None)
        self._gaps = stream_gaps()  # across preprocessors, until a reset
        self.preprocessor = Preprocessor(settings.preprocess, gaps=self._gaps)
        self.estimator = Estimator(settings.estimator)
        self._pose, self._wrench = _Stream(7), _Stream(6)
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

    # ------------------------------------------------------------------ input
    def push(self, pose: Poses | None = None, wrench: Wrenches | None = None) -> list[Estimate]:
        """Add pose and wrench messages (arrival order, any chunking); the estimates of the
        windows they complete."""
        wrench_stamps, wrench_values = _as_arrays(wrench, 'wrench')
        if self.settings.time_offset and wrench_stamps.size:
            # on the pose clock: the stamps plus the offset (a late sensor: < 0)
            wrench_stamps = wrench_stamps + _ns(self.settings.time_offset)
        streams = (
            (self._pose, *_as_arrays(pose, 'pose')),
            (self._wrench, wrench_stamps, wrench_values),
        )
        window = self.settings.window
        out: list[Estimate] = []
        if window is None:
            for stream, stamps, values in streams:
                stream.add(stamps, values)
            if self._pose.buffered + self._wrench.buffered >= STEP_EVERY:
                self._process(flush=False, solve=False)
            return out
        window_ns = max(int(round(window * NS)), 1)
        back_ns = window_ns + int(round(self.settings.preprocess.jump * NS))
        pending = list(streams)
        while any(st.size for _, st, _ in pending):
            if self._end is None:
                # the first data: the window grid starts with the stream
                starts = [_upper_median(st[:CLOCK_SAMPLES]) for _, st, _ in pending if st.size]
                self._anchor = min(starts)
                self._end = self._anchor + window_ns
            end = self._end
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
            # the data clock where the rest of each stream goes on
            next_clock = [
                int(c[i]) if i < c.size else stream.clock
                for (stream, _, _), c, i in zip(pending, clocks, split, strict=True)
            ]
            pending = [(s, st[i:], v[i:]) for (s, st, v), i in zip(pending, split, strict=True)]
            forced = self._pose.buffered + self._wrench.buffered >= MAX_BUFFERED
            if not (due or forced):
                break
            if self._pose.buffered or self._wrench.buffered:
                offset = self.settings.time_offset
                estimate = self._process(flush=False)
                if estimate is not None:
                    out.append(estimate)
                if self.settings.time_offset != offset:  # learned: the rest goes on its clock
                    delta = _ns(self.settings.time_offset) - _ns(offset)
                    pending = [
                        (s, st + delta if s is self._wrench else st, v) for s, st, v in pending
                    ]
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
        info = WindowInfo(_rate(pose_stamps), _rate(wrench_stamps), len(samples))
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
            # without windows, the reference is renewed every REFERENCE_PERIOD s of stamps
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
                self._refresh_reference()
                if self._sign != sign:  # flipped: the rest of the batch too
                    samples = replace(samples, Gamma=-samples.Gamma, dGamma=-samples.dGamma)
        if flush:
            self.count_rejected('contact', self.monitor.end_run())
            self._accepted.append(self.monitor.release())
        self._commit_accepted()

    def _reference_due(self) -> int | None:
        """Offline: the stamp [ns] at which the screening's reference is renewed (every
        REFERENCE_PERIOD s of screened stamps, from the segment's start); None with windows
        (each window's solve renews it)."""
        if self.settings.window is not None or self.segment_start is None:
            return None
        base = self._reference_ns if self._reference_ns is not None else self.segment_start
        return base + int(REFERENCE_PERIOD * NS)

    def _refresh_reference(self) -> None:
        """Offline (no window's solve to take it from): the estimate the residuals are
        screened at, the plain least squares of the data so far by the same CG (warm from the
        last one; no force weighting, barrier or prior: a screen, not the estimate),
        trusted when it fits and its mass, COM and inertia are identified."""
        est = self.estimator
        self._reference_ns = self._screened_ns
        if est.sums.count < MIN_SAMPLES:
            return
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
        decided: under a wrong gravity it decides wrongly) (:class:`~fayet_ros.core.fit.
        ForceMean`); None before a wrench met a pose."""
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

    def _solve(self, *, cold: bool = False) -> Estimate:
        est = self.estimator
        if cold:
            est.Z = est.Z_data = None
            est.prior_result = None
            est.force_weight = (
                1.0 if est.settings.force_weight is None else float(est.settings.force_weight)
            )
        started = time.perf_counter()
        result = self._decide_sign(est.solve())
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
            self._set_reference(self.estimate.fit, self._trusted(u))
        return self.estimate

    def _decide_sign(self, result: CGResult) -> CGResult:
        """With ``auto_sign``, until settled: a negative least-squares mass means that the
        sensor reports the reaction (method.md §3.13): every sample so far is flipped and
        the estimate solved again; settled once the mass is identified. The solve's result."""
        est = self.estimator
        if self.settings.auto_sign and not self._sign_settled and result.H[3, 3] < 0:
            self._flip_sign()
            result = est.solve()
        if self.settings.auto_sign and not self._sign_settled:
            u = est.uncertainty()
            if u is not None and u.identified['mass']:
                self._sign_settled = True
        return result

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
        self._reference_ns = self._reference_Z = None
        self._identified = False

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
        delta = _ns(offset) - _ns(self.settings.time_offset)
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
        delta = _ns(settings.time_offset) - _ns(self.settings.time_offset)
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

    # ------------------------------------------------------------------ state file
    def restore(self) -> Estimate | None:
        """Resume the sums from the state file if it is there and trusted (module
        docstring); otherwise start empty and say why. The resumed estimate, if there is
        enough data for one."""
        path = self.state_path
        if not path:
            return None
        if not os.path.exists(path):
            self.state_note = 'none at start: started empty'
            self._log(
                'info',
                f'no state file {path} yet: starting empty, saving every '
                f'{self.settings.save_every:g} s of data',
            )
            return None
        try:
            self.estimator.load(path, **state_meta(self.settings.preprocess))
        except Exception as err:  # noqa: BLE001 - whatever fails, the file is not trusted
            reason = str(err) if isinstance(err, ValueError) else f'{type(err).__name__}: {err}'
            aside = f'{path}.rejected'
            try:
                os.replace(path, aside)
                reason += f' (moved to {aside})'
            except OSError as move_error:
                reason += f' (could not move it aside: {move_error.strerror})'
            self.state_problem = self.state_note = f'ignored at start: {reason}'
            self._log('warning', f'state file not trusted, starting empty: {reason}')
            return None
        sums = self.estimator.sums
        self.resumed = f'{sums.count} samples ({sums.duration:.3f} s of data)'
        self.state_note = f'resumed {self.resumed}'
        self._sample_ns = _saved_stamp(path)
        self._sign, self._sign_settled = _saved_sign(path)
        self._log(
            'info', f'resumed {sums.count} samples / {sums.duration:.1f} s of data from {path}'
        )
        if sums.count >= MIN_SAMPLES and sums.duration >= self.settings.min_duration:
            return self._solve()
        return None

    def _save_state(self) -> None:
        sums = self.estimator.sums
        try:
            self.estimator.save(
                self.state_path,
                **state_meta(self.settings.preprocess),
                last_sample=str(self._sample_ns or 0),
                data_sign=f'{self._sign:+g} {int(self._sign_settled)}',
            )
        except (OSError, ValueError) as err:
            problem = f'not saved: {err}'
            if problem != self.state_problem:  # once per new problem, not every window
                self._log('warning', f'state file {self.state_path} {problem}')
            self.state_problem = self.state_note = problem
            return
        self.unsaved = 0.0
        self.saves += 1
        self.state_problem = ''
        self.state_note = f'saved {sums.count} samples ({sums.duration:.3f} s of data)'

    def _forget_state(self) -> None:
        """Delete the state file (a reset, or new settings: its sums no longer apply)."""
        self.unsaved = 0.0
        if not self.state_path:
            return
        try:
            os.unlink(self.state_path)
        except FileNotFoundError:
            pass
        except OSError as err:
            self.state_problem = self.state_note = f'not deleted: {err}'
            self._log('warning', f'state file {self.state_path} {self.state_problem}')
            return
        self.state_problem = ''
        self.state_note = 'deleted (sums restarted)'

    def save_on_exit(self) -> tuple[bool, str] | None:
        """A clean shutdown: the buffered input goes into the sums (the stream ends, as at a
        flush, without a solve) and the state file is saved. Returns (saved, a line for the
        log), or None when there was nothing to save."""
        if not self.state_path:
            return None
        saves = self.saves
        if self.needs_flush:
            self._process(flush=True, solve=False)  # saves the state file, as every flush
        if self.unsaved > 0:
            self._save_state()
        if self.saves == saves and not self.state_problem:
            return None  # nothing new since the last save
        if self.state_problem:
            return False, f'state file {self.state_path} {self.state_problem}'
        sums = self.estimator.sums
        return True, (
            f'state saved to {self.state_path}: {sums.count} samples / '
            f'{sums.duration:.1f} s of data'
        )


def _saved_sign(path: str) -> tuple[float, bool]:
    """The sign the sums' samples were taken with (auto_sign) and whether it was settled:
    the meta ``data_sign`` of the state file (+1, not settled, when there is none)."""
    try:
        with np.load(path, allow_pickle=False) as f:
            sign, settled = str(f['meta_data_sign']).split()
        return (-1.0 if float(sign) < 0 else 1.0), settled == '1'
    except Exception:  # noqa: BLE001 - a file without it
        return 1.0, False


def _saved_stamp(path: str) -> int | None:
    """Stamp [ns] of the last sample in a state file: saved beside the sums as the meta
    ``last_sample`` (``Estimator.save`` stores meta ``k`` as the array ``meta_k``)."""
    try:
        with np.load(path, allow_pickle=False) as f:
            return int(str(f['meta_last_sample'])) or None
    except Exception:  # noqa: BLE001 - a file without it: the stamp is unknown
        return None
