"""From raw pose and wrench streams to the filtered samples ``(Psi, Gamma_B, w)`` of the estimator.

One streaming implementation serves the offline replay and the live node: push arrays of
samples in any chunking, call :meth:`Preprocessor.step`, feed what comes out to
:class:`fayet_ros.core.sums.FayetSums`. Memory is bounded by the reorder latency and the
filter length, never by the recording length.

Symbols (SI units; stamps are integer nanoseconds at the boundary, seconds inside):

- pose sample: stamp ``t_n``, position ``T_n`` (3,) of A in W, quaternion ``q_n`` (x, y, z, w)
  of B in W, any sign, any norm > 0 (it is normalised)
- wrench sample: stamp ``tau_j``, force ``F_j`` and torque ``M_j`` (3,) each, about A, in B or
  W axes
- output: ``Psi``, ``Gamma`` (n, 4, 4) with ``Psi H - H Psi^T = Gamma``
  (:mod:`fayet_ros.core.fayet`, ``Gamma`` in B axes), ``w`` (n,) [s] the time weight of each pose
  sample, and its stamp

The :class:`Preprocessor` composes the stages of :mod:`fayet_ros.preprocess.stages`, each defined
and tested in its own module:

1. validation (:mod:`~fayet_ros.preprocess.stages.validate`): zero stamps, non-finite values, zero
   quaternions rejected, quaternions normalised
2. epochs (:mod:`~fayet_ros.preprocess.stages.epochs`): a stream that jumps back in time starts
   over; lone far stamps are outliers
3. reordering (:mod:`~fayet_ros.preprocess.stages.reorder`): samples held for ``latency``, sorted,
   late ones and duplicates rejected; the gaps of each stream's stamps counted as they are
   released (:mod:`~fayet_ros.preprocess.stages.gaps`: messages that never came)
4. the wrench spike gate (:mod:`~fayet_ros.preprocess.stages.spikes`)
5. pose runs (:mod:`~fayet_ros.preprocess.stages.poses`): one or two missing poses filled, split at
   dropouts; second derivatives ``R_dd``, ``T_dd`` by a stencil that leaves out the centre
   sample, ``Psi`` averaged over each pose's window ``((t_{n-1}+t_n)/2, (t_n+t_{n+1})/2]``
   (:mod:`~fayet_ros.preprocess.stages.derivatives`); ``w_n = (t_{n+1} - t_{n-1}) / 2``
6. alignment (:mod:`~fayet_ros.preprocess.stages.align`): the piecewise-linear wrench averaged
   over the same window (any rate ratio), ``Gamma``
7. filter (:mod:`~fayet_ros.preprocess.stages.fir`): the same causal linear-phase FIR low-pass
   applied to every entry of Psi and of Gamma_B (docs/method.md §5.3). Because ``Psi H - H Psi^T =
   Gamma`` is linear in (Psi, Gamma) for a constant H, the filtered samples satisfy the same
   equation exactly, whatever the sampling, gaps included.

The quaternion helpers (:mod:`fayet_ros.core.rotations`), :func:`stencil_weights` and
:func:`lowpass_taps` are re-exported here.

Numpy only: this module is part of the ROS-free core.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.core.fayet import DEFAULT_GRAVITY
from fayet_ros.core.rotations import (
    matrix_to_quaternion,
    quaternion_to_matrix,
    rotation_vector_to_matrix,
)
from fayet_ros.core.samples import Samples
from fayet_ros.preprocess.stages.align import WrenchWindows
from fayet_ros.preprocess.stages.derivatives import stencil_weights
from fayet_ros.preprocess.stages.epochs import TimeFrames
from fayet_ros.preprocess.stages.fir import LowPass, lowpass_taps
from fayet_ros.preprocess.stages.gaps import GapCounter, stream_gaps
from fayet_ros.preprocess.stages.poses import PoseRuns
from fayet_ros.preprocess.stages.records import AlignedSamples, PoseSamples, WrenchSamples
from fayet_ros.preprocess.stages.reorder import ReorderBuffer
from fayet_ros.preprocess.stages.spikes import WRENCH_GROUPS, SpikeGate
from fayet_ros.preprocess.stages.validate import valid_poses, valid_wrenches

__all__ = [
    'quaternion_to_matrix',
    'matrix_to_quaternion',
    'rotation_vector_to_matrix',
    'stencil_weights',
    'lowpass_taps',
    'PreprocessSettings',
    'Samples',
    'Preprocessor',
]

# value arrays carried with each stream's stamps: positions (3,) and quaternions (4,) of a
# pose; the wrench [F, M] (6,)
_POSE_VALUES = ((3,), (4,))
_WRENCH_VALUES = ((6,),)


@dataclass(frozen=True)
class PreprocessSettings:
    """How raw streams become estimator samples.

    - ``wrench_frame``: axes of the wrench, ``'body'`` (B, a body-mounted F/T sensor) or
      ``'world'`` (W, e.g. a force plate transferred to A)
    - ``wrench_sign``: +1 if the wrench is what acts ON the body, -1 if the sensor reports the
      reaction (what the body applies to it)
    - ``gravity``: gravitational acceleration in W [m/s^2]
    - ``cutoff``: FIR low-pass -6 dB frequency [Hz]; 0 disables filtering (noise-free data)
    - ``stencil``: half-width s of the derivative stencil (s >= 2)
    - ``max_gap``: a pose or wrench interval longer than this [s] is a dropout: no derivative
      or wrench average across it. One or two missing poses in a row are filled by cubic
      interpolation instead (counted as ``pose_interpolated`` events).
    - ``latency``: how long [s] a sample is held to let late messages fall into order
    - ``jump``: a stream whose stamps step back by more than this [s] (and stay back: a
      looped bag, a restarted simulation clock) starts over: what came before is processed
      and flushed, and alignment restarts on the new stamps once both streams have jumped;
      the sums are kept (counted as a ``time_jump_back`` event). A jump is confirmed by 10
      agreeing stamps (:mod:`fayet_ros.preprocess.stages.epochs`); a lone old stamp is rejected
      instead (``*_stamp_outlier``), and one within ``jump`` but behind the released ones as
      ``*_out_of_order``.
    - ``spike_gate``: a wrench sample further than this many robust standard deviations from
      the medians of its 3 neighbours before and its 3 after (in any component), and
      predicted by neither side, is rejected as a spike; 0 = off. A step (an abrupt change of
      acceleration) is predicted by one side and kept, so is a sample on the signal's own
      curve. The tolerance never goes below 2 resolution steps of the readings nor the
      threshold below 10 % of the component's spread, so noise-free and quantised data pass
      (:mod:`fayet_ros.preprocess.stages.spikes`).
    - ``edges``: ``'valid'`` keeps only filter outputs whose window lies in one unbroken run
      of samples; ``'full'`` keeps every output, windows across a break or the start and the
      filter's tail at the end of the stream included (both are exact; at a break the
      differenced pose noise no longer cancels, so partial windows carry more noise)
    """

    wrench_frame: str = 'body'
    wrench_sign: float = 1.0
    gravity: tuple[float, float, float] = tuple(DEFAULT_GRAVITY)
    cutoff: float = 4.0
    stencil: int = 3
    max_gap: float = 0.05
    latency: float = 0.5
    jump: float = 1.0
    spike_gate: float = 8.0
    edges: str = 'valid'

    def __post_init__(self) -> None:
        if self.wrench_frame not in ('body', 'world'):
            raise ValueError(
                f"Expected wrench_frame 'body' or 'world', got {self.wrench_frame!r}."
            )
        if self.wrench_sign not in (1.0, -1.0):
            raise ValueError(f'Expected wrench_sign +1 or -1, got {self.wrench_sign}.')
        g = tuple(float(x) for x in self.gravity)
        if len(g) != 3 or not all(np.isfinite(g)):
            raise ValueError(f'Expected gravity as 3 finite numbers, got {self.gravity!r}.')
        object.__setattr__(self, 'gravity', g)
        if not (self.cutoff >= 0 and np.isfinite(self.cutoff)):
            raise ValueError(
                f'Expected a finite cutoff >= 0 Hz (0: no filter), got {self.cutoff}.'
            )
        if not (2 <= self.stencil <= 5):
            raise ValueError(f'Expected stencil half-width in 2..5, got {self.stencil}.')
        if not (self.max_gap > 0 and self.latency >= 0):
            raise ValueError(
                f'Expected max_gap > 0 and latency >= 0 s, got {self.max_gap}, {self.latency}.'
            )
        if not (self.jump > self.latency and np.isfinite(self.jump)):
            raise ValueError(f'Expected jump > latency ({self.latency} s), got {self.jump} s.')
        if self.edges not in ('valid', 'full'):
            raise ValueError(f"Expected edges 'valid' or 'full', got {self.edges!r}.")
        if not (self.spike_gate == 0 or self.spike_gate >= 3):
            raise ValueError(f'Expected spike_gate 0 (off) or >= 3, got {self.spike_gate}.')


@dataclass
class _Counts:
    poses: int = 0
    wrenches: int = 0
    rejected: Counter = field(default_factory=Counter)


class Preprocessor:
    """Streaming conversion of pose and wrench arrays to filtered estimator samples.

    Call :meth:`push_poses` and :meth:`push_wrenches` with arrays in any chunking, then
    :meth:`step` to get the :class:`Samples` that are ready; :meth:`finish` at the end of a
    recording flushes everything. ``rejected`` counts dropped input samples by cause,
    ``events`` the repairs (``pose_quaternion_normalised``, ``pose_interpolated``,
    ``time_jump_back``), ``gaps`` (``pose``, ``wrench``) the messages missing in each
    stream's stamps; pass the counters of the stream before (``gaps``) to go on counting
    across preprocessors.
    """

    def __init__(
        self,
        settings: PreprocessSettings = PreprocessSettings(),
        *,
        gaps: dict[str, GapCounter] | None = None,
    ) -> None:
        self.settings = settings
        self._counts = _Counts()
        self.events: Counter = Counter()
        self.gaps = stream_gaps() if gaps is None else gaps
        rejected = self._counts.rejected
        latency_ns = int(round(settings.latency * 1e9))
        self._frames = TimeFrames(
            {'pose': _POSE_VALUES, 'wrench': _WRENCH_VALUES},
            int(round(settings.jump * 1e9)),
            rejected,
        )
        self._inbox = {
            'pose': ReorderBuffer(_POSE_VALUES, latency_ns, rejected, 'pose'),
            'wrench': ReorderBuffer(_WRENCH_VALUES, latency_ns, rejected, 'wrench'),
        }
        self._gate = SpikeGate(settings.spike_gate, 6, groups=WRENCH_GROUPS)
        self._poses = PoseRuns(settings.stencil, settings.max_gap, settings.gravity, self.events)
        self._windows = WrenchWindows(
            settings.max_gap, settings.wrench_sign, settings.wrench_frame == 'world', rejected
        )
        self._lowpass = LowPass(settings.cutoff, settings.edges) if settings.cutoff else None
        self._t0_ns: int | None = None  # stamp of t = 0 [ns]
        self._flushed: list[Samples] = []  # output of streams that started over

    def _reset_stream(self) -> None:
        for inbox in self._inbox.values():
            inbox.reset()
        for counter in self.gaps.values():
            counter.restart()  # a jump back is no gap
        self._gate.reset()
        self._poses.reset()
        self._windows.reset()
        if self._lowpass is not None:
            self._lowpass.reset()

    # ------------------------------------------------------------------ input
    @property
    def rejected(self) -> Counter:
        """Rejected input samples by cause (``pose_nonfinite``, ``wrench_duplicate``, ...)."""
        return self._counts.rejected

    @property
    def received(self) -> tuple[int, int]:
        """Pose and wrench samples pushed so far."""
        return self._counts.poses, self._counts.wrenches

    @property
    def rate(self) -> float | None:
        """Nominal pose rate [Hz] the filter was designed for (None until known)."""
        return None if self._lowpass is None else self._lowpass.rate

    @property
    def taps(self) -> NDArray[np.float64] | None:
        """The low-pass filter's taps once designed (None before, or without a filter)."""
        return None if self._lowpass is None else self._lowpass.taps

    @property
    def longest_run(self) -> int:
        """Samples of the longest unbroken run into the low-pass (0 without a filter)."""
        return 0 if self._lowpass is None else self._lowpass.longest_run

    def push_poses(self, stamps: ArrayLike, positions: ArrayLike, quaternions: ArrayLike) -> None:
        """Pose samples: stamps (n,) int ns, positions (n, 3) [m], quaternions (n, 4) x,y,z,w."""
        given = stamps
        n, stamps, positions, quaternions = valid_poses(
            given, positions, quaternions, self._counts.rejected, self.events
        )
        self._counts.poses += n
        self._present('pose', given, stamps)
        self._admit('pose', stamps, positions, quaternions)

    def push_wrenches(self, stamps: ArrayLike, forces: ArrayLike, torques: ArrayLike) -> None:
        """Wrench samples: stamps (n,) int ns, forces (n, 3) [N], torques (n, 3) [N m] about A."""
        given = stamps
        n, stamps, wrench = valid_wrenches(given, forces, torques, self._counts.rejected)
        self._counts.wrenches += n
        self._present('wrench', given, stamps)
        self._admit('wrench', stamps, wrench)

    def _present(self, name: str, given: ArrayLike, kept: NDArray[np.int64]) -> None:
        """The stamps of messages rejected for their values fill their slots: not a gap."""
        stamps = np.asarray(given, dtype=np.int64).reshape(-1)
        stamps = stamps[stamps > 0]  # a zero stamp says nothing of its slot
        if stamps.size > kept.size:
            self.gaps[name].present(np.setdiff1d(stamps, kept))

    def retire(self) -> None:
        """The stream is dropped before its end (a restart of the sums): the held samples
        were received all the same (their stamps go to the gap counters)."""
        for name, inbox in self._inbox.items():
            self.gaps[name].add(inbox.stamps)

    def _admit(self, name: str, stamps: NDArray[np.int64], *values: NDArray) -> None:
        """Into the stream's reorder buffer, following its time frame (see ``jump``)."""
        for s, v in self._frames.admit(name, stamps, *values):
            self._inbox[name].push(s, *v)
        self._maybe_advance(flush=False)

    def _maybe_advance(self, flush: bool) -> None:
        """Start over (a new epoch) once the streams have moved on to it."""
        while self._frames.must_advance(flush):
            # a stream stepped back in time: flush what came before, restart the alignment
            self._flushed.append(self._run(flush=True))
            self.events['time_jump_back'] += 1
            self._reset_stream()
            for name, batches in self._frames.advance().items():
                for s, v in batches:
                    self._inbox[name].push(s, *v)

    # ------------------------------------------------------------------ processing
    def _seconds(self, stamps: NDArray[np.int64]) -> NDArray[np.float64]:
        # stamps are converted once, relative to the first one, to keep float64 resolution
        return (stamps - (self._t0_ns or 0)).astype(np.float64) * 1e-9

    def _stamps_ns(self, t: NDArray) -> NDArray[np.int64]:
        return (self._t0_ns or 0) + np.round(t * 1e9).astype(np.int64)

    def step(self) -> Samples:
        """Process what is ready; returns the new filtered samples (possibly none)."""
        return self._with_flushed(self._run(flush=False))

    def finish(self) -> Samples:
        """End of the streams: process and flush everything, including the filter's tail."""
        self._frames.drop_candidates()  # never confirmed: outliers
        self._maybe_advance(flush=True)
        return self._with_flushed(self._run(flush=True))

    def _with_flushed(self, out: Samples) -> Samples:
        if not self._flushed:
            return out
        parts, self._flushed = [*self._flushed, out], []
        return Samples(
            np.concatenate([p.Psi for p in parts]),
            np.concatenate([p.Gamma for p in parts]),
            np.concatenate([p.weights for p in parts]),
            np.concatenate([p.stamps for p in parts]),
            np.concatenate([p.dGamma for p in parts]),
        )

    def _run(self, flush: bool) -> Samples:
        """Released samples through the gate, the pose runs, the windows and the filter."""
        w_stamps, (wrench,) = self._inbox['wrench'].release(flush)
        p_stamps, (positions, quaternions) = self._inbox['pose'].release(flush)
        self.gaps['wrench'].add(w_stamps)
        self.gaps['pose'].add(p_stamps)
        if self._t0_ns is None:
            first = [s[0] for s in (p_stamps, w_stamps) if s.size]
            if not first:
                return Samples.empty()
            self._t0_ns = int(min(first))
        if w_stamps.size or flush:
            t_w, v_w, spikes = self._gate(self._seconds(w_stamps), wrench, flush)
            self._counts.rejected['wrench_spike'] += spikes
            if t_w.size:
                self._windows.add_wrench(WrenchSamples(t_w, v_w))
        if p_stamps.size:
            poses = PoseSamples(
                self._seconds(p_stamps), positions, quaternion_to_matrix(quaternions)
            )
            self._windows.add_kinematics(self._poses.push(poses, flush))
        if flush:
            self._windows.close()
        return self._filter(self._windows.release(), flush)

    def _filter(self, s: AlignedSamples, flush: bool) -> Samples:
        if self._lowpass is not None:
            s = self._lowpass(s, flush)
        dGamma = s.dGamma if s.dGamma is not None else np.zeros_like(s.Gamma)
        return Samples(s.Psi, s.Gamma, s.weight, self._stamps_ns(s.t), dGamma)
