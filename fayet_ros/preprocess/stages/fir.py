"""The low-pass: the same causal linear-phase FIR on both sides of the equation.

Symbols: aligned samples (:class:`.records.AlignedSamples`: Psi, Gamma (n, 4, 4), weight,
t [s]); ``x`` (n, 18) the filtered channels: the 12 entries of Psi's top three rows and the
6 of Gamma's wrench ``(M, F)``; ``h`` (N,) the taps; ``y_n = Σ_k h_k x_{n-k}`` (causal,
zero initial state, carried across calls); ``rate`` the nominal sample rate [Hz], the
median over the first :data:`DESIGN_SAMPLES` samples.

Because ``Psi H - H Psi^T = Gamma`` is linear in (Psi, Gamma) for a constant H, the filtered
samples satisfy the same equation exactly, whatever the sampling, gaps included
(docs/method.md §5.3). ``edges='valid'`` keeps the outputs whose whole window of N inputs lies
in one unbroken run (no interval above :data:`BREAK_RATIO` / rate); ``'full'`` keeps every output,
windows across a break and the filter's tail at the end of the stream included (both exact;
at a break the differenced pose noise no longer cancels, so partial windows carry more
noise).

Numpy only (part of the ROS-free core).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.fayet import gamma_body
from fayet_ros.core.samples import concat
from fayet_ros.core.stats import median
from fayet_ros.preprocess.stages.records import AlignedSamples

__all__ = [
    'BREAK_RATIO',
    'CHANNELS',
    'DESIGN_SAMPLES',
    'MAX_CUTOFF_RATIO',
    'STOPBAND_DB',
    'FIR',
    'LowPass',
    'lowpass_taps',
    'taps_count',
    'smallest_cutoff',
    'SPAN_PER_HZ',
]

#: Stop-band attenuation of the taps [dB]: noise above the band is cut 1000-fold in amplitude.
#: More would lengthen the filter (N ∝ A - 8: 183 taps at 200 Hz and 4 Hz) and so lose more
#: samples at each break of a run.
STOPBAND_DB = 60.0
#: Samples seen before the rate is known and the taps designed: the median of 31 intervals
#: ignores a few missing or late ones.
DESIGN_SAMPLES = 32
#: The cutoff is lowered to this fraction of the rate if needed (below Nyquist, 0.5, with
#: room for the transition band).
MAX_CUTOFF_RATIO = 0.4
#: An interval above 1.5 nominal ones is a break in the run (one sample missing is 2).
BREAK_RATIO = 1.5
#: Filtered channels: Psi's top rows (12) and the wrench (M, F) of Gamma (6).
CHANNELS = 18
#: The wrench's channels, whose time derivative is filtered too (the clock offset's regressor)
WRENCH_CHANNELS = 6


#: Kaiser's length for A dB and a transition of Δf: N = (A - 8) / (2.285 * 2π Δf / fs), so the
#: taps span about this many seconds times 1 / cutoff [Hz] (3.6 s at 1 Hz)
SPAN_PER_HZ = (STOPBAND_DB - 8.0) / (2.285 * 2.0 * np.pi)


def taps_count(cutoff: float, rate: float) -> int:
    """The number of taps of :func:`lowpass_taps` (transition ``cutoff``): odd."""
    return int(np.ceil(SPAN_PER_HZ * rate / cutoff)) | 1


def smallest_cutoff(run: int, rate: float, outputs: int = 1) -> float:
    """The smallest cutoff [Hz], rounded up to two significant digits, whose taps leave
    ``outputs`` filtered samples of an unbroken run of ``run`` samples at ``rate`` [Hz]
    (``edges='valid'``: an output needs a whole window of taps inside the run); inf when even
    the shortest filter does not fit (``run`` below ``outputs`` + 2)."""
    longest = run - outputs + 1  # taps that still leave that many outputs
    longest -= 1 - longest % 2  # taps_count is odd
    if longest < 3:
        return float('inf')
    cutoff = SPAN_PER_HZ * rate / longest
    step = 10.0 ** (np.floor(np.log10(cutoff)) - 1)
    cutoff = float(np.ceil(cutoff / step) * step)
    while taps_count(cutoff, rate) > longest:  # rounding of the float division
        cutoff += step
    return cutoff


def lowpass_taps(cutoff: float, rate: float, *, transition: float | None = None) -> NDArray:
    """Linear-phase FIR low-pass (Kaiser-windowed sinc, about 60 dB stop-band), unit DC gain.

    ``cutoff`` is the -6 dB frequency [Hz]; ``transition`` the width of the transition band
    (default ``cutoff``). Written with numpy's sinc and kaiser window: scipy.signal would do
    the same, but importing it takes longer than an offline run.
    """
    if not (0 < cutoff < rate / 2):
        raise ValueError(f'Expected 0 < cutoff < rate/2 = {rate / 2:g} Hz, got {cutoff:g} Hz.')
    width = cutoff if transition is None else transition
    # Kaiser's formula for A = 60 dB: beta = 0.1102 (A - 8.7), N = (A - 8) / (2.285 * 2π Δf/fs)
    beta = 0.1102 * (STOPBAND_DB - 8.7)
    n = taps_count(width, rate)
    k = np.arange(n) - (n - 1) / 2
    h = np.sinc(2.0 * cutoff / rate * k) * np.kaiser(n, beta)
    return h / h.sum()


def derivative_taps(taps: NDArray[np.float64], rate: float) -> NDArray[np.float64]:
    """Taps of the time derivative of the low-passed signal, of the same length and centre
    (so the same delay): the central difference of the taps, ``h'_k = (h_{k+1} - h_{k-1}) /
    (2 dt)``; the signal is band-limited far below Nyquist, where the central difference is
    the derivative (its error at the cutoff: 1 - sinc-like, 0.7 % at 4 Hz and 200 Hz)."""
    padded = np.concatenate([[0.0], taps, [0.0]])
    return (padded[2:] - padded[:-2]) * (0.5 * rate)


class FIR:
    """Causal FIR on (n, channels) blocks with carried state (zero initial state)."""

    def __init__(self, taps: NDArray[np.float64], channels: int) -> None:
        self.taps = taps
        self._state = np.zeros((taps.size - 1, channels))
        self._spectra: dict[int, NDArray[np.complex128]] = {}  # rfft of the taps, by size

    def __call__(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        n = x.shape[0]
        if n == 0:
            return x
        xx = np.concatenate([self._state, x])
        m = xx.shape[0]
        size = 1 << int(np.ceil(np.log2(m + self.taps.size - 1)))
        # y = h * x by FFT (overlap-save); the first taps-1 outputs belong to the last block
        H = self._spectra.get(size)
        if H is None:
            H = self._spectra[size] = np.fft.rfft(self.taps, size)[:, None]
        Y = np.fft.rfft(xx, size, axis=0) * H
        y = np.fft.irfft(Y, size, axis=0)[self.taps.size - 1 : m]
        self._state = xx[m - (self.taps.size - 1) :]
        return y

    def flush(self) -> NDArray[np.float64]:
        """Outputs of the zero input that follows the end of the stream (the filter's tail)."""
        return self(np.zeros_like(self._state))


def _channels(s: AlignedSamples) -> NDArray:
    """x = [Psi top rows (12), M (3), F (3)] of Gamma = [[M×, F], [-F^T, 0]]."""
    G = s.Gamma
    wrench = np.stack(
        [G[:, 2, 1], G[:, 0, 2], G[:, 1, 0], G[:, 0, 3], G[:, 1, 3], G[:, 2, 3]], axis=1
    )
    return np.concatenate([s.Psi[:, :3, :].reshape(-1, 12), wrench], 1)


class LowPass:
    """The FIR stage: designs the taps on the first samples, filters, keeps whole windows.

    ``cutoff`` [Hz] > 0; ``edges`` ``'valid'`` or ``'full'`` (module docstring). :attr:`rate`
    is None until designed; :meth:`reset` restarts the state and the run, keeping the taps.
    :attr:`longest_run`: the longest unbroken run of input samples seen (``'valid'``).
    """

    def __init__(self, cutoff: float, edges: str) -> None:
        self.cutoff = cutoff
        self.edges = edges
        self.rate: float | None = None
        self._dt = 0.0  # 1 / rate [s], once designed
        self._fir: FIR | None = None
        self._fir_d = FIR(np.zeros(1), WRENCH_CHANNELS)  # d/dt of the filtered wrench
        self._pending: list[AlignedSamples] = []  # before the design
        self.longest_run = 0
        self.reset()

    def reset(self) -> None:
        if self._fir is not None:
            self._fir = FIR(self._fir.taps, CHANNELS)
            self._fir_d = FIR(self._fir_d.taps, WRENCH_CHANNELS)
        self._last_t = -np.inf  # time of the last sample into the filter [s]
        self._run_length = 0  # samples since the last break in the filter's input

    @property
    def taps(self) -> NDArray | None:
        return None if self._fir is None else self._fir.taps

    def __call__(self, s: AlignedSamples, flush: bool) -> AlignedSamples:
        """Filtered samples (t and weight of the input sample each output is aligned with)."""
        if self._fir is None:
            if len(s):
                self._pending.append(s)
            n = sum(len(p) for p in self._pending)
            if n < DESIGN_SAMPLES and not flush:
                return AlignedSamples.empty()
            if n < 2:
                self._pending = []
                return AlignedSamples.empty()
            s, self._pending = concat(self._pending), []
            self.rate = 1.0 / float(median(np.diff(s.t)))
            cutoff = min(self.cutoff, MAX_CUTOFF_RATIO * self.rate)
            taps = lowpass_taps(cutoff, self.rate)
            self._fir = FIR(taps, CHANNELS)
            self._fir_d = FIR(derivative_taps(taps, self.rate), WRENCH_CHANNELS)
            self._dt = 1.0 / self.rate
        x = _channels(s)
        y = self._fir(x)
        yd = self._fir_d(x[:, 12:])
        w, t = s.weight, s.t
        if self.edges == 'valid':
            # keep the outputs whose whole filter window lies in one unbroken run of samples
            prev = np.concatenate([[self._last_t], t[:-1]])
            breaks = ~(t - prev <= BREAK_RATIO * self._dt)  # an interval > 1.5 / rate
            idx = np.arange(t.size)
            last_break = np.maximum.accumulate(np.where(breaks, idx, -1))
            # run length at each sample, carried over from the previous call
            run = np.where(last_break >= 0, idx - last_break + 1, self._run_length + idx + 1)
            if t.size:
                self._last_t, self._run_length = float(t[-1]), int(run[-1])
                self.longest_run = max(self.longest_run, int(run.max()))
            valid = run >= self._fir.taps.size
            if flush:
                self._fir.flush()  # discard the tail: partial windows
                self._fir_d.flush()
                self._last_t, self._run_length = -np.inf, 0
            y, yd, w, t = y[valid], yd[valid], w[valid], t[valid]
        elif flush:
            tail = self._fir.flush()
            y = np.concatenate([y, tail])
            yd = np.concatenate([yd, self._fir_d.flush()])
            dt = self._dt
            w = np.concatenate([w, np.full(tail.shape[0], dt)])
            t = np.concatenate(
                [t, (t[-1] if t.size else 0.0) + dt * np.arange(1, tail.shape[0] + 1)]
            )
        Psi = np.zeros((y.shape[0], 4, 4))
        Psi[:, :3, :] = y[:, :12].reshape(-1, 3, 4)
        Gamma = gamma_body(y[:, 12:15], y[:, 15:18])
        dGamma = gamma_body(yd[:, 0:3], yd[:, 3:6])
        return AlignedSamples(Psi, Gamma, w, t, dGamma)
