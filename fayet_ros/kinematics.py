"""From raw pose and wrench streams to the filtered samples ``(Psi, Gamma_B, w)`` of the estimator.

One streaming implementation serves the offline replay and the live node: push arrays of
samples in any chunking, call :meth:`Preprocessor.step`, feed what comes out to
:class:`fayet_ros.estimator.FayetSums`. Memory is bounded by the reorder latency and the
filter length, never by the recording length.

Symbols (SI units; stamps are integer nanoseconds at the boundary, seconds inside):

- pose sample: stamp ``t_n``, position ``T_n`` (3,) of A in W, quaternion ``q_n`` (x, y, z, w)
  of B in W, any sign, any norm > 0 (it is normalised)
- wrench sample: stamp ``tau_j``, force ``F_j`` and torque ``M_j`` (3,) each, about A, in B or
  W axes
- ``R_dd``, ``T_dd``: second derivatives by a finite-difference stencil on the stamps
  ``t_{n-s} .. t_{n+s}`` that leaves out ``t_n`` itself (offsets ±1..±s, order 2s-2 in the
  step). Leaving the centre out matters: in ``Psi_n = R_n^T R_dd_n`` the central weight of an
  ordinary stencil multiplies the noise of ``R_n`` by itself, which biases Psi by about
  ``4 σ_rot^2 / h^2`` (0.16 rad/s^2 at 1 mrad and 200 Hz); without it the noise products have
  zero mean.
- wrench at ``t_n``: mean of the piecewise-linear wrench over the half-way window
  ``((t_{n-1}+t_n)/2, (t_n+t_{n+1})/2]`` (averages the faster wrench stream, works for any rate
  ratio); Psi is averaged over the same window from its quadratic interpolant, so the box
  filter is the same on both sides (without it, the box's droop of ``(π f h)^2 / 6`` on the
  wrench alone biases a payload's inertia by about 0.1 %)
- ``w_n = (t_{n+1} - t_{n-1}) / 2``: trapezoidal time weight [s]
- filter: the same causal linear-phase FIR low-pass applied to every entry of Psi and of
  Gamma_B (DESIGN.md section 4). Because ``Psi H - H Psi^T = Gamma`` is linear in
  (Psi, Gamma) for a constant H, the filtered samples satisfy the same equation exactly,
  whatever the sampling, gaps included.

Numpy only: this module is part of the ROS-free core.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.fayet import DEFAULT_GRAVITY, gamma_body, psi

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


# Quaternion and rotation helpers are written out here rather than taken from
# scipy.spatial.transform: importing scipy costs 0.6-1.4 s, more than a whole offline run.
def quaternion_to_matrix(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) in x, y, z, w order (normalised)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_to_quaternion(R: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternions (..., 4), x, y, z, w with w >= 0, of rotation matrices (..., 3, 3)."""
    R = np.asarray(R, dtype=np.float64)
    # Shepperd's method: the largest of 4 candidate squares gives a well-conditioned division.
    d = np.stack(
        [
            1 + R[..., 0, 0] - R[..., 1, 1] - R[..., 2, 2],
            1 - R[..., 0, 0] + R[..., 1, 1] - R[..., 2, 2],
            1 - R[..., 0, 0] - R[..., 1, 1] + R[..., 2, 2],
            1 + R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2],
        ],
        axis=-1,
    )
    k = np.argmax(d, axis=-1)
    s = np.sqrt(np.maximum(np.take_along_axis(d, k[..., None], -1)[..., 0], 0.0)) * 2
    a = R[..., 2, 1] - R[..., 1, 2]
    b = R[..., 0, 2] - R[..., 2, 0]
    c = R[..., 1, 0] - R[..., 0, 1]
    xy = R[..., 0, 1] + R[..., 1, 0]
    xz = R[..., 0, 2] + R[..., 2, 0]
    yz = R[..., 1, 2] + R[..., 2, 1]
    cand = np.stack(
        [
            np.stack([s / 4, xy / s, xz / s, a / s], -1),
            np.stack([xy / s, s / 4, yz / s, b / s], -1),
            np.stack([xz / s, yz / s, s / 4, c / s], -1),
            np.stack([a / s, b / s, c / s, s / 4], -1),
        ],
        axis=-2,
    )
    q = np.take_along_axis(cand, k[..., None, None], -2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:] < 0, -q, q)


def rotation_vector_to_matrix(v: ArrayLike) -> NDArray[np.float64]:
    """Rodrigues: ``exp(v×)`` for rotation vectors (..., 3) [rad]."""
    v = np.asarray(v, dtype=np.float64)
    angle = np.linalg.norm(v, axis=-1)
    small = angle < 1e-8
    safe = np.where(small, 1.0, angle)
    # sin(a)/a and (1 - cos(a))/a^2 with their Taylor series near 0
    A = np.where(small, 1.0 - angle**2 / 6.0, np.sin(safe) / safe)
    B = np.where(small, 0.5 - angle**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    K = np.zeros(v.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return np.eye(3) + A[..., None, None] * K + B[..., None, None] * (K @ K)


def stencil_weights(offsets: ArrayLike) -> NDArray[np.float64]:
    """Second-derivative weights for samples at ``offsets`` (..., m) from the evaluation point.

    ``f''(0) ≈ Σ_j w_j f(offsets_j)``, exact for polynomials of degree < m.
    """
    tau = np.asarray(offsets, dtype=np.float64)
    m = tau.shape[-1]
    k = np.arange(m)
    fact = np.cumprod(np.concatenate([[1.0], np.arange(1, m)]))
    # Vandermonde system Σ_j w_j tau_j^k / k! = [k == 2], scaled by the step for conditioning
    scale = np.abs(tau).max(axis=-1, keepdims=True)
    u = tau / scale
    V = u[..., None, :] ** k[:, None] / fact[:, None]
    rhs = np.zeros(tau.shape[:-1] + (m,))
    rhs[..., 2] = 1.0
    w = np.linalg.solve(V, rhs[..., None])[..., 0]
    return w / scale**2


def lowpass_taps(cutoff: float, rate: float, *, transition: float | None = None) -> NDArray:
    """Linear-phase FIR low-pass (Kaiser-windowed sinc, about 60 dB stop-band), unit DC gain.

    ``cutoff`` is the -6 dB frequency [Hz]; ``transition`` the width of the transition band
    (default ``cutoff``). Written with numpy's sinc and kaiser window: scipy.signal would do
    the same, but importing it costs 1.4 s, longer than an offline run.
    """
    if not (0 < cutoff < rate / 2):
        raise ValueError(f'Expected 0 < cutoff < rate/2 = {rate / 2:g} Hz, got {cutoff:g} Hz.')
    width = cutoff if transition is None else transition
    # Kaiser's formula for A = 60 dB: beta = 0.1102 (A - 8.7), N = (A - 8) / (2.285 * 2π Δf/fs)
    beta = 0.1102 * (60.0 - 8.7)
    n = int(np.ceil((60.0 - 8.0) / (2.285 * 2.0 * np.pi * width / rate))) | 1
    k = np.arange(n) - (n - 1) / 2
    h = np.sinc(2.0 * cutoff / rate * k) * np.kaiser(n, beta)
    return h / h.sum()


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
      the sums are kept (counted as a ``time_jump_back`` event). A lone old stamp is
      rejected as out of order instead.
    - ``spike_gate``: a wrench sample further than this many robust standard deviations from
      the median of its 11 neighbours (in any component) is rejected as a spike; 0 = off.
      The gate never goes below 10 % of the component's spread, so clean data pass.
    - ``edges``: ``'valid'`` keeps only filter outputs whose window lies in one unbroken run
      of samples; ``'full'`` also keeps the partial windows at the start and end of each run
      (both are exact; at a break the differenced pose noise no longer cancels, so partial
      windows carry more noise)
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
            raise ValueError(f'Expected cutoff >= 0 Hz, got {self.cutoff}.')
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


@dataclass(frozen=True)
class Samples:
    """Filtered estimator samples: ``Psi``, ``Gamma`` (n, 4, 4), ``weights`` (n,) [s],
    ``stamps`` (n,) [ns] of the pose sample each output was produced with."""

    Psi: NDArray[np.float64]
    Gamma: NDArray[np.float64]
    weights: NDArray[np.float64]
    stamps: NDArray[np.int64]

    @classmethod
    def empty(cls) -> Samples:
        return cls(np.zeros((0, 4, 4)), np.zeros((0, 4, 4)), np.zeros(0), np.zeros(0, np.int64))

    def __len__(self) -> int:
        return int(self.weights.shape[0])


class _ReorderBuffer:
    """Holds samples until ``latency`` has passed (in stamp time), releases them sorted.

    Rejects (and counts) samples that come after their slot was released, and duplicates.
    """

    def __init__(self, width: int, latency_ns: int, rejected: Counter, prefix: str) -> None:
        self._latency = latency_ns
        self._stamps = np.zeros(0, np.int64)
        self._values = np.zeros((0, width))
        self._released_until: int | None = None
        self._rejected = rejected
        self._prefix = prefix

    def push(self, stamps: NDArray[np.int64], values: NDArray[np.float64]) -> None:
        if stamps.size == 0:
            return
        keep = np.ones(stamps.size, bool)
        if self._released_until is not None:
            late = stamps <= self._released_until
            self._rejected[f'{self._prefix}_out_of_order'] += int(late.sum())
            keep &= ~late
        stamps, values = stamps[keep], values[keep]
        all_stamps = np.concatenate([self._stamps, stamps])
        all_values = np.concatenate([self._values, values])
        order = np.argsort(all_stamps, kind='stable')
        all_stamps, all_values = all_stamps[order], all_values[order]
        dup = np.zeros(all_stamps.size, bool)
        dup[1:] = all_stamps[1:] == all_stamps[:-1]
        self._rejected[f'{self._prefix}_duplicate'] += int(dup.sum())
        self._stamps, self._values = all_stamps[~dup], all_values[~dup]

    def release(self, flush: bool) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        if self._stamps.size == 0:
            return self._stamps, self._values
        if flush:
            n = self._stamps.size
        else:
            n = int(np.searchsorted(self._stamps, self._stamps[-1] - self._latency, 'right'))
        out_s, out_v = self._stamps[:n], self._values[:n]
        self._stamps, self._values = self._stamps[n:], self._values[n:]
        if n:
            self._released_until = int(out_s[-1])
        return out_s, out_v

    def __len__(self) -> int:
        return int(self._stamps.size)

    def reset(self) -> None:
        """Forget held samples and the release frontier (a stream that starts over)."""
        self._stamps = self._stamps[:0]
        self._values = self._values[:0]
        self._released_until = None


class _SpikeGate:
    """Streaming Hampel filter on (n, channels) wrench samples: rejects samples far from the
    median of their neighbours. Holds ``half`` samples of look-ahead and of history.

    The robust scale is 1.4826 × the median absolute deviation from the neighbours' median,
    per channel, blended over batches. (Written out: scipy has no streaming Hampel filter.)
    """

    def __init__(self, gate: float, channels: int, half: int = 3) -> None:
        self.gate = gate
        self.half = half
        self._t = np.zeros(0)
        self._v = np.zeros((0, channels))
        self._ready = 0  # samples of _t/_v already judged (the history part)
        self._scale: NDArray | None = None  # robust σ of the deviations, per channel
        self._spread: NDArray | None = None  # robust spread of the signal, per channel

    def __call__(self, t: NDArray, v: NDArray, flush: bool) -> tuple[NDArray, NDArray, int]:
        """Judged samples (t, v) that passed, and how many were rejected."""
        if self.gate == 0:
            return t, v, 0
        self._t = np.concatenate([self._t, t])
        self._v = np.concatenate([self._v, v])
        k = self.half
        n = self._t.size
        end = n if flush else n - k  # judge samples with a full look-ahead
        start = self._ready
        if end <= start:
            return t[:0], v[:0], 0
        lo = max(start - k, 0)
        hi = min(end + k, n)
        x = self._v[lo:hi]
        pad = ((start - lo < k) * (k - (start - lo)), (hi - end < k) * (k - (hi - end)))
        xp = np.pad(x, ((pad[0], pad[1]), (0, 0)), mode='edge')
        # median of the 2k neighbours, without the sample itself (which would pull it and
        # shrink the deviation of exactly the samples to judge)
        med = _median_of_neighbours(xp, k)  # (len(xp) - 2k, ch)
        centre = self._v[start:end]
        med = med[start - lo - (k - pad[0]) :][: end - start]
        dev = np.abs(centre - med)
        if end - start >= 50 or self._scale is None:
            scale = 1.4826 * _median(dev, axis=0)
            spread = 1.4826 * _median(np.abs(centre - _median(centre, axis=0)), axis=0)
            # the first estimate is used as is, later ones are blended in
            self._scale = scale if self._scale is None else 0.8 * self._scale + 0.2 * scale
            self._spread = spread if self._spread is None else 0.8 * self._spread + 0.2 * spread
        threshold = np.maximum(self.gate * self._scale, 0.1 * self._spread + 1e-12)
        bad = (dev > threshold).any(axis=1)
        out_t, out_v = self._t[start:end][~bad], centre[~bad]
        keep = max(end - k, 0)
        self._t, self._v = self._t[keep:], self._v[keep:]
        self._ready = end - keep
        if flush:
            self._t, self._v, self._ready = self._t[:0], self._v[:0], 0
        return out_t, out_v, int(bad.sum())

    def reset(self) -> None:
        self._t, self._v, self._ready = self._t[:0], self._v[:0], 0


def _median(x: NDArray, axis: int = 0) -> NDArray:
    """numpy.median by partition: the same values, without numpy.median's first call, which
    imports numpy.ma (13 ms, a tenth of an offline run)."""
    x = np.asarray(x)
    n = x.shape[axis]
    if n % 2:
        return np.take(np.partition(x, n // 2, axis=axis), n // 2, axis=axis)
    p = np.partition(x, (n // 2 - 1, n // 2), axis=axis)
    return 0.5 * (np.take(p, n // 2 - 1, axis=axis) + np.take(p, n // 2, axis=axis))


# Sorting network for 6 values (12 compare-exchanges): the median of the 6 neighbours of
# every sample with element-wise minimum/maximum, 5x faster than numpy.median on windows.
_NETWORK_6 = (
    (0, 5),
    (1, 3),
    (2, 4),
    (1, 2),
    (3, 4),
    (0, 3),
    (2, 5),
    (0, 1),
    (2, 3),
    (4, 5),
    (1, 2),
    (3, 4),
)


def _median_of_neighbours(x: NDArray, k: int) -> NDArray:
    """For rows k .. len-k-1 of x (n, ch): the median of the k rows before and k after."""
    n = x.shape[0] - 2 * k
    cols = [x[o : o + n] for o in range(2 * k + 1) if o != k]
    if k != 3:
        return _median(np.stack(cols, axis=-1), axis=-1)
    for i, j in _NETWORK_6:
        cols[i], cols[j] = np.minimum(cols[i], cols[j]), np.maximum(cols[i], cols[j])
    return 0.5 * (cols[2] + cols[3])


class _FIR:
    """Causal FIR on (n, channels) blocks with carried state (zero initial state)."""

    def __init__(self, taps: NDArray[np.float64], channels: int) -> None:
        self.taps = taps
        self._state = np.zeros((taps.size - 1, channels))

    def __call__(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        n = x.shape[0]
        if n == 0:
            return x
        xx = np.concatenate([self._state, x])
        m = xx.shape[0]
        size = 1 << int(np.ceil(np.log2(m + self.taps.size - 1)))
        # y = h * x by FFT (overlap-save); the first taps-1 outputs belong to the last block
        Y = np.fft.rfft(xx, size, axis=0) * np.fft.rfft(self.taps, size)[:, None]
        y = np.fft.irfft(Y, size, axis=0)[self.taps.size - 1 : m]
        self._state = xx[m - (self.taps.size - 1) :]
        return y

    def flush(self) -> NDArray[np.float64]:
        """Outputs of the zero input that follows the end of the stream (the filter's tail)."""
        return self(np.zeros_like(self._state))


# Pose buffer columns: t [s], T (3), R (9); wrench: F (3), M (3)
_POSE_W = 13
_WRENCH_W = 6


@dataclass
class _Counts:
    poses: int = 0
    wrenches: int = 0
    rejected: Counter = field(default_factory=Counter)


class Preprocessor:
    """Streaming conversion of pose and wrench arrays to filtered estimator samples.

    Call :meth:`push_poses` and :meth:`push_wrenches` with arrays in any chunking, then
    :meth:`step` to get the :class:`Samples` that are ready; :meth:`finish` at the end of a
    recording flushes everything. ``rejected`` counts dropped input samples by cause.
    """

    def __init__(self, settings: PreprocessSettings = PreprocessSettings()) -> None:
        self.settings = settings
        self._counts = _Counts()
        self.events: Counter = Counter()
        latency_ns = int(round(settings.latency * 1e9))
        self._jump_ns = int(round(settings.jump * 1e9))
        self._pose_in = _ReorderBuffer(7, latency_ns, self._counts.rejected, 'pose')
        self._wrench_in = _ReorderBuffer(_WRENCH_W, latency_ns, self._counts.rejected, 'wrench')
        self._gate = _SpikeGate(settings.spike_gate, _WRENCH_W)
        self._t0_ns: int | None = None
        self._pose_dt: float | None = None  # nominal pose interval [s]
        self._fir: _FIR | None = None
        self._rate: float | None = None
        self._pending_for_design: list[tuple[NDArray, ...]] = []
        self._flushed: list[Samples] = []  # output of streams that started over
        # epochs: a stream that steps back in time starts a new epoch for both streams
        self._epoch = 0
        self._stream_epoch = {'pose': 0, 'wrench': 0}
        self._newest: dict[str, int | None] = {'pose': None, 'wrench': None}
        self._queued: dict[str, list[tuple[int, NDArray, NDArray]]] = {'pose': [], 'wrench': []}
        self._jump_mark: dict[str, int | None] = {}  # the other stream's newest at a jump
        # samples far from a stream's time frame, until 10 agree (a jump) or not (outliers)
        self._candidates: dict[str, tuple[NDArray, NDArray]] = {
            'pose': (np.zeros(0, np.int64), np.zeros((0, 7))),
            'wrench': (np.zeros(0, np.int64), np.zeros((0, _WRENCH_W))),
        }
        self._reset_stream()

    def _reset_stream(self) -> None:
        self._pose_in.reset()
        self._wrench_in.reset()
        self._gate.reset()
        # current pose segment: rows of [t, T, R]; rows [0, S) are history
        self._segment = np.zeros((0, _POSE_W))
        self._held = np.zeros((0, _POSE_W))  # rows after a hole, waiting for look-ahead
        # samples waiting for wrench coverage: t, a, b, w, Psi rows 0-2 (12), R (9)
        self._waiting = np.zeros((0, 25))
        self._wrench_t = np.zeros(0)
        self._wrench_v = np.zeros((0, _WRENCH_W))
        self._wrench_done_until = -np.inf  # wrench released up to this time [s]
        if self._fir is not None:
            self._fir = _FIR(self._fir.taps, 18)
        self._last_t = -np.inf  # time of the last sample into the filter [s]
        self._run_length = 0  # samples since the last break in the filter's input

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
        return self._rate

    def push_poses(self, stamps: ArrayLike, positions: ArrayLike, quaternions: ArrayLike) -> None:
        """Pose samples: stamps (n,) int ns, positions (n, 3) [m], quaternions (n, 4) x,y,z,w."""
        stamps, (positions, quaternions), ok = self._checked(
            'pose', stamps, positions=(positions, 3), quaternions=(quaternions, 4)
        )
        self._counts.poses += stamps.size
        norm = np.linalg.norm(np.where(np.isfinite(quaternions), quaternions, 0.0), axis=1)
        bad = norm < 1e-6
        self._counts.rejected['pose_zero_quaternion'] += int((bad & ok).sum())
        ok &= ~bad
        self.events['pose_quaternion_normalised'] += int((np.abs(norm[ok] - 1.0) > 1e-6).sum())
        q = quaternions[ok] / norm[ok, None]
        self._admit('pose', stamps[ok], np.concatenate([positions[ok], q], 1))

    def push_wrenches(self, stamps: ArrayLike, forces: ArrayLike, torques: ArrayLike) -> None:
        """Wrench samples: stamps (n,) int ns, forces (n, 3) [N], torques (n, 3) [N m] about A."""
        stamps, (forces, torques), ok = self._checked(
            'wrench', stamps, forces=(forces, 3), torques=(torques, 3)
        )
        self._counts.wrenches += stamps.size
        self._admit('wrench', stamps[ok], np.concatenate([forces[ok], torques[ok]], 1))

    def _checked(
        self, name: str, stamps: ArrayLike, **columns: tuple[ArrayLike, int]
    ) -> tuple[NDArray[np.int64], list[NDArray[np.float64]], NDArray[np.bool_]]:
        """Arrays of one push, and which samples have a stamp and finite values (the others
        counted as ``<name>_zero_stamp``, ``<name>_nonfinite``)."""
        stamps = np.asarray(stamps, dtype=np.int64).reshape(-1)
        arrays = [np.asarray(a, dtype=np.float64).reshape(-1, w) for a, w in columns.values()]
        if any(a.shape[0] != stamps.shape[0] for a in arrays):
            raise ValueError(
                f'Expected stamps, {", ".join(columns)} of equal length, got '
                f'{", ".join(str(x.shape[0]) for x in [stamps, *arrays])}.'
            )
        rej = self._counts.rejected
        ok = stamps > 0
        rej[f'{name}_zero_stamp'] += int((~ok).sum())
        finite = np.all([np.isfinite(a).all(axis=1) for a in arrays], axis=0)
        rej[f'{name}_nonfinite'] += int((ok & ~finite).sum())
        return stamps, arrays, ok & finite

    def _admit(self, name: str, stamps: NDArray[np.int64], values: NDArray) -> None:
        """Into the reorder buffer, following the stream's time frame (see ``jump``).

        A sample within ``jump`` of the stream's newest stamp belongs to its current frame
        (the reorder buffer sorts it, or rejects it as out of order). Samples further away
        are held as candidates of a new frame until 10 of them agree: then they are a jump
        (back: a new epoch; forward: a gap). Candidates that never reach 10 are outliers
        (``*_stamp_outlier``): a lone old or far-future stamp neither stops nor restarts
        the stream. Each stream counts its own epochs; samples of a later epoch than the one
        being processed wait until both streams have reached it (or the other went on for
        ``jump`` seconds of its own time without jumping).
        """
        newest = self._newest[name]
        held_s, held_v = self._candidates[name]
        jump = self._jump_ns
        # the common case, vectorised: nothing held, no step of more than `jump` either way
        if held_s.size == 0 and stamps.size:
            ref = int(stamps[0]) if newest is None else newest
            steps = np.diff(np.concatenate([[ref], stamps]))
            ahead = np.maximum.accumulate(np.concatenate([[ref], stamps]))[:-1]
            if np.all(np.abs(steps) <= jump) and np.all(stamps >= ahead - jump):
                self._route(name, self._stream_epoch[name], stamps, values)
                self._newest[name] = max(ref, int(stamps.max()))
                self._maybe_advance(flush=False)
                return
        accepted: list[int] = []
        for i, t in enumerate(stamps.tolist()):
            if newest is None or newest - jump <= t <= newest + jump:
                accepted.append(i)
                newest = t if newest is None else max(newest, t)
                if held_s.size:  # the candidates were outliers
                    self._counts.rejected[f'{name}_stamp_outlier'] += int(held_s.size)
                    held_s, held_v = held_s[:0], held_v[:0]
                continue
            if held_s.size and abs(t - int(held_s[-1])) > jump:
                # not with the other candidates either: those were outliers
                self._counts.rejected[f'{name}_stamp_outlier'] += int(held_s.size)
                held_s, held_v = held_s[:0], held_v[:0]
            held_s = np.append(held_s, t)
            held_v = np.concatenate([held_v, values[i : i + 1]])
            if held_s.size >= 10:  # confirmed: a new time frame
                if accepted:
                    idx = np.array(accepted)
                    self._route(name, self._stream_epoch[name], stamps[idx], values[idx])
                    accepted = []
                if int(held_s[0]) < newest:
                    self._stream_epoch[name] += 1  # back in time: a new epoch
                self._route(name, self._stream_epoch[name], held_s, held_v)
                newest = int(held_s.max())
                held_s, held_v = held_s[:0], held_v[:0]
        if accepted:
            idx = np.array(accepted)
            self._route(name, self._stream_epoch[name], stamps[idx], values[idx])
        self._newest[name] = newest
        self._candidates[name] = (held_s, held_v)
        self._maybe_advance(flush=False)

    def _route(self, name: str, epoch: int, stamps: NDArray, values: NDArray) -> None:
        if epoch == self._epoch:
            (self._pose_in if name == 'pose' else self._wrench_in).push(stamps, values)
        else:
            self._queued[name].append((epoch, stamps, values))

    def _maybe_advance(self, flush: bool) -> None:
        """Start over (a new epoch) once the streams have moved on to it."""
        while True:
            waiting = {name: bool(q) for name, q in self._queued.items()}
            if not any(waiting.values()):
                return
            if not (all(waiting.values()) or flush):
                # one stream jumped: wait for the other, unless that one went on for `jump`
                # seconds in the old time frame since (then it is not going to jump)
                other = 'wrench' if waiting['pose'] else 'pose'
                mark = self._jump_mark.setdefault(other, self._newest[other])
                now = self._newest[other]
                if mark is None or now is None or now - mark <= self._jump_ns:
                    return
            self._start_over()

    def _start_over(self) -> None:
        """A stream stepped back in time: flush what came before, restart the alignment."""
        self._flushed.append(self._run(flush=True))
        self.events['time_jump_back'] += 1
        self._epoch += 1
        self._reset_stream()
        self._jump_mark = {}
        for name, queue in self._queued.items():
            if self._stream_epoch[name] < self._epoch:  # this stream never jumped
                self._stream_epoch[name] = self._epoch
                self._newest[name] = None
            now = [b for b in queue if b[0] == self._epoch]
            self._queued[name] = [b for b in queue if b[0] != self._epoch]
            for _, stamps, values in now:
                self._route(name, self._epoch, stamps, values)

    # ------------------------------------------------------------------ processing
    def _seconds(self, stamps: NDArray[np.int64]) -> NDArray[np.float64]:
        # stamps are converted once, relative to the first one, to keep float64 resolution
        if self._t0_ns is None:
            self._t0_ns = int(stamps[0])
        return (stamps - self._t0_ns).astype(np.float64) * 1e-9

    def step(self) -> Samples:
        """Process what is ready; returns the new filtered samples (possibly none)."""
        return self._with_flushed(self._run(flush=False))

    def finish(self) -> Samples:
        """End of the streams: process and flush everything, including the filter's tail."""
        for name, (held, _) in self._candidates.items():  # never confirmed: outliers
            self._counts.rejected[f'{name}_stamp_outlier'] += int(held.size)
            self._candidates[name] = (held[:0], self._candidates[name][1][:0])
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
        )

    def _run(self, flush: bool) -> Samples:
        w_stamps, w_values = self._wrench_in.release(flush)
        p_stamps, p_values = self._pose_in.release(flush)
        if self._t0_ns is None:
            first = [s[0] for s in (p_stamps, w_stamps) if s.size]
            if not first:
                return Samples.empty()
            self._t0_ns = int(min(first))
        if w_stamps.size or flush:
            t_w, v_w, spikes = self._gate(self._seconds(w_stamps), w_values, flush)
            self._counts.rejected['wrench_spike'] += spikes
            if t_w.size:
                self._append_wrench(t_w, v_w)
        if p_stamps.size:
            t = self._seconds(p_stamps)
            R = _rotations(p_values[:, 3:7])
            rows = np.concatenate([t[:, None], p_values[:, :3], R.reshape(-1, 9)], 1)
            self._append_poses(rows, flush)
        if flush:
            self._wrench_done_until = np.inf
        Psi, Gamma, w, t = self._align()
        return self._filter(Psi, Gamma, w, t, flush)

    def _append_wrench(self, t: NDArray, v: NDArray) -> None:
        self._wrench_t = np.concatenate([self._wrench_t, t])
        self._wrench_v = np.concatenate([self._wrench_v, v])
        self._wrench_done_until = float(t[-1])

    def _append_poses(self, rows: NDArray, flush: bool) -> None:
        S = self.settings.stencil + 1  # rows of history (and look-ahead) a sample needs
        seg = np.concatenate([self._segment, self._held, rows])
        self._held = seg[:0]
        dt = np.diff(seg[:, 0])
        if self._pose_dt is None and dt.size >= 8:
            self._pose_dt = float(_median(dt))
        if self._pose_dt is not None:
            seg = self._fill_holes(seg, flush)
            dt = np.diff(seg[:, 0])
        # split at dropouts: no derivative across an interval longer than max_gap
        gaps = np.flatnonzero(dt > self.settings.max_gap) + 1
        pieces = np.split(seg, gaps)
        for piece in pieces:
            if piece.shape[0] >= 2 * S + 1:
                self._kinematics(piece)
        last = pieces[-1]
        self._segment = last[last.shape[0] - 2 * S :] if last.shape[0] >= 2 * S + 1 else last

    def _fill_holes(self, seg: NDArray, flush: bool) -> NDArray:
        """Fill one or two missing pose samples by cubic interpolation.

        The pose noise in R_dd (a second difference) mostly cancels under the low-pass
        filter only while the sample sequence is unbroken: measured, 40 isolated missing
        poses in 6 000 noisy ones took the inertia error from 0.42 % to 0.72 % when bridged
        by uneven stencils and to 0.94 % when split into segments. A cubic through two
        samples on each side errs by about h^4 |d4R/dt4|, far below the noise.
        """
        dt = np.diff(seg[:, 0])
        ratio = dt / self._pose_dt
        holes = np.flatnonzero((ratio > 1.5) & (ratio < 3.5) & (dt <= self.settings.max_gap))
        if holes.size == 0:
            return seg
        if not flush and holes[-1] + 2 >= seg.shape[0]:
            # a hole at the end: wait for the two samples after it
            cut = int(holes[-1]) + 1
            self._held = seg[cut:]
            seg = seg[:cut]
            holes = holes[:-1]
        parts, start = [], 0
        for i in holes.tolist():
            if i < 1 or i + 2 >= seg.shape[0]:
                continue  # not two samples on each side: stays a gap
            m = int(round(ratio[i])) - 1
            nodes = seg[i - 1 : i + 3]  # t_{i-1}, t_i, t_{i+1}, t_{i+2}
            tn = nodes[:, 0]
            t_new = tn[1] + (tn[2] - tn[1]) * np.arange(1, m + 1) / (m + 1)
            # Lagrange basis of the four nodes at t_new, (m, 4)
            L = np.ones((m, 4))
            for j in range(4):
                for k in range(4):
                    if k != j:
                        L[:, j] *= (t_new - tn[k]) / (tn[j] - tn[k])
            new = L @ nodes
            new[:, 0] = t_new
            # back onto the rotation group: the closest rotation (polar factor)
            U, _, Vt = np.linalg.svd(new[:, 4:13].reshape(-1, 3, 3))
            new[:, 4:13] = (U @ Vt).reshape(-1, 9)
            parts += [seg[start : i + 1], new]
            start = i + 1
            self.events['pose_interpolated'] += m
        parts.append(seg[start:])
        return np.concatenate(parts)

    def _kinematics(self, seg: NDArray) -> None:
        """Psi averaged over each sample's window, at rows S .. len-S-1 of a gap-free piece."""
        s = self.settings.stencil
        S = s + 1
        n = seg.shape[0] - 2 * S
        t = seg[:, 0]
        # stencil derivatives at rows S-1 .. len-S (one more on each side for the average)
        offs = np.concatenate([np.arange(-s, 0), np.arange(1, s + 1)])
        d = np.arange(S - 1, S + n + 1)
        idx = d[:, None] + offs[None]  # (n + 2, 2s)
        W = self._weights(t[idx] - t[d, None])
        T_dd = np.einsum('nj,njk->nk', W, seg[idx, 1:4])
        R_dd = np.einsum('nj,njk->nk', W, seg[idx, 4:13]).reshape(-1, 3, 3)
        R = seg[d, 4:13].reshape(-1, 3, 3)
        Psi = psi(R, R_dd, T_dd, self.settings.gravity)[:, :3, :].reshape(-1, 12)
        tc = t[S : S + n]
        h1, h2 = tc - t[S - 1 : S - 1 + n], t[S + 1 : S + 1 + n] - tc
        a, b = -0.5 * h1, 0.5 * h2
        # The wrench is averaged over the window (a, b] around t_n (see _align); average Psi
        # over the same window, integrating its quadratic interpolant through n-1, n, n+1,
        # so that both sides of the equation see the same (box) filter. Uniform sampling
        # gives the weights (1, 22, 1) / 24.
        x = np.stack([-h1, np.zeros(n), h2], axis=1)
        V = x[:, None, :] ** np.arange(3)[None, :, None]  # V[k, j] = x_j^k
        moments = np.stack(
            [np.ones(n), (b**2 - a**2) / (2 * (b - a)), (b**3 - a**3) / (3 * (b - a))], axis=1
        )
        c = np.linalg.solve(V, moments[..., None])[..., 0]  # (n, 3)
        Psi_box = c[:, 0:1] * Psi[:-2] + c[:, 1:2] * Psi[1:-1] + c[:, 2:3] * Psi[2:]
        rows = np.concatenate(
            [
                tc[:, None],
                (tc + a)[:, None],
                (tc + b)[:, None],
                (b - a)[:, None],
                Psi_box,
                seg[S : S + n, 4:13],
            ],
            axis=1,
        )
        self._waiting = np.concatenate([self._waiting, rows])

    def _weights(self, tau: NDArray) -> NDArray:
        # uniform sampling (the common case) shares one solve; jittered stamps get their own
        s = self.settings.stencil
        offs = np.concatenate([np.arange(-s, 0), np.arange(1, s + 1)])
        h = float(_median(tau[:, s]))
        uniform = np.abs(tau - h * offs).max(axis=1) <= 1e-6 * h
        W = np.empty_like(tau)
        W[uniform] = stencil_weights(h * offs)
        if not uniform.all():
            W[~uniform] = stencil_weights(tau[~uniform])
        return W

    def _align(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Wrench window averages for waiting kinematic samples whose window is covered."""
        rows = self._waiting
        if rows.shape[0] == 0:
            return _empty4(), _empty4(), np.zeros(0), np.zeros(0)
        ready = rows[:, 2] <= self._wrench_done_until
        n = int(np.argmin(ready)) if not ready.all() else rows.shape[0]
        rows, self._waiting = rows[:n], rows[n:]
        tw, vw = self._wrench_t, self._wrench_v
        if n == 0:
            return _empty4(), _empty4(), np.zeros(0), np.zeros(0)
        a, b = rows[:, 1], rows[:, 2]
        ok = np.zeros(n, bool)
        mean = np.zeros((n, _WRENCH_W))
        if tw.size >= 2:
            ia = np.searchsorted(tw, a, 'right') - 1  # sample at or before a
            ib = np.searchsorted(tw, b, 'left')  # sample at or after b
            inside = (ia >= 0) & (ib < tw.size)
            big = np.concatenate([[0], np.cumsum(np.diff(tw) > self.settings.max_gap)])
            ia_c, ib_c = np.clip(ia, 0, tw.size - 1), np.clip(ib, 0, tw.size - 1)
            ok = inside & (big[ib_c] == big[ia_c])
            C = _cumulative_integral(tw, vw)
            mean[ok] = (
                _integral_at(tw, vw, C, b[ok], ib_c[ok] - 1)
                - _integral_at(tw, vw, C, a[ok], ia_c[ok])
            ) / (b[ok] - a[ok])[:, None]
        self._counts.rejected['pose_no_wrench'] += int((~ok).sum())
        # keep the wrench samples still needed by later windows
        if self._waiting.shape[0]:
            keep_from = max(int(np.searchsorted(tw, self._waiting[0, 1], 'right')) - 2, 0)
        else:
            keep_from = max(int(np.searchsorted(tw, b[-1], 'right')) - 2, 0)
        self._wrench_t, self._wrench_v = tw[keep_from:], vw[keep_from:]
        rows, mean = rows[ok], mean[ok]
        Psi = np.zeros((rows.shape[0], 4, 4))
        Psi[:, :3, :] = rows[:, 4:16].reshape(-1, 3, 4)
        R = rows[:, 16:25].reshape(-1, 3, 3)
        sign = self.settings.wrench_sign
        Rw = R if self.settings.wrench_frame == 'world' else None
        Gamma = gamma_body(sign * mean[:, 3:6], sign * mean[:, 0:3], Rw)
        return Psi, Gamma, rows[:, 3], rows[:, 0]

    def _filter(
        self, Psi: NDArray, Gamma: NDArray, w: NDArray, t: NDArray, flush: bool
    ) -> Samples:
        if self.settings.cutoff == 0:
            return Samples(Psi, Gamma, w, self._stamps_ns(t))
        if self._fir is None:
            if Psi.shape[0]:
                self._pending_for_design.append((Psi, Gamma, w, t))
            ts = (
                np.concatenate([p[3] for p in self._pending_for_design])
                if self._pending_for_design
                else np.zeros(0)
            )
            if ts.size < 32 and not flush:
                return Samples.empty()
            if ts.size < 2:
                self._pending_for_design = []
                return Samples.empty()
            self._rate = 1.0 / float(_median(np.diff(ts)))
            cutoff = min(self.settings.cutoff, 0.4 * self._rate)
            self._fir = _FIR(lowpass_taps(cutoff, self._rate), 18)
            parts = self._pending_for_design
            self._pending_for_design = []
            Psi = np.concatenate([p[0] for p in parts])
            Gamma = np.concatenate([p[1] for p in parts])
            w = np.concatenate([p[2] for p in parts])
            t = ts
        x = np.concatenate([Psi[:, :3, :].reshape(-1, 12), _gamma_vec(Gamma)], 1)
        y = self._fir(x)
        if self.settings.edges == 'valid':
            # keep the outputs whose whole filter window lies in one unbroken run of samples
            dt_nominal = 1.0 / self._rate
            prev = np.concatenate([[self._last_t], t[:-1]])
            breaks = ~(t - prev <= 1.5 * dt_nominal)
            idx = np.arange(t.size)
            last_break = np.maximum.accumulate(np.where(breaks, idx, -1))
            run = np.where(last_break >= 0, idx - last_break + 1, self._run_length + idx + 1)
            if t.size:
                self._last_t, self._run_length = float(t[-1]), int(run[-1])
            valid = run >= self._fir.taps.size
            if flush:
                self._fir.flush()  # discard the tail: partial windows
                self._last_t, self._run_length = -np.inf, 0
            y, w, t = y[valid], w[valid], t[valid]
        elif flush:
            tail = self._fir.flush()
            y = np.concatenate([y, tail])
            dt = 1.0 / self._rate
            w = np.concatenate([w, np.full(tail.shape[0], dt)])
            t = np.concatenate(
                [t, (t[-1] if t.size else 0.0) + dt * np.arange(1, tail.shape[0] + 1)]
            )
        Psi_f = np.zeros((y.shape[0], 4, 4))
        Psi_f[:, :3, :] = y[:, :12].reshape(-1, 3, 4)
        Gamma_f = gamma_body(y[:, 12:15], y[:, 15:18])
        return Samples(Psi_f, Gamma_f, w, self._stamps_ns(t))

    def _stamps_ns(self, t: NDArray) -> NDArray[np.int64]:
        return (self._t0_ns or 0) + np.round(t * 1e9).astype(np.int64)


def _empty4() -> NDArray:
    return np.zeros((0, 4, 4))


def _gamma_vec(Gamma: NDArray) -> NDArray:
    # (M, F) of [[M×, F], [-F^T, 0]]
    return np.stack(
        [
            Gamma[:, 2, 1],
            Gamma[:, 0, 2],
            Gamma[:, 1, 0],
            Gamma[:, 0, 3],
            Gamma[:, 1, 3],
            Gamma[:, 2, 3],
        ],
        axis=1,
    )


def _rotations(q: NDArray) -> NDArray:
    return quaternion_to_matrix(q)


def _cumulative_integral(t: NDArray, v: NDArray) -> NDArray:
    # C_j = ∫_{t_0}^{t_j} of the piecewise-linear interpolant (trapezoids)
    C = np.zeros_like(v)
    C[1:] = np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t)[:, None], axis=0)
    return C


def _integral_at(t: NDArray, v: NDArray, C: NDArray, x: NDArray, j: NDArray) -> NDArray:
    # ∫_{t_0}^{x} for x in [t_j, t_{j+1}]: C_j + (x - t_j) v_j + (x - t_j)^2 / 2 * slope_j
    j = np.clip(j, 0, t.size - 2)
    dx = (x - t[j])[:, None]
    slope = (v[j + 1] - v[j]) / (t[j + 1] - t[j])[:, None]
    return C[j] + dx * v[j] + 0.5 * dx**2 * slope
