"""The noise the data show, and what it leaves in the residual of the filtered samples
(docs/method.md §3.16): the fit check's yardstick (:mod:`fayet_ros.core.fit`).

- :class:`NoiseMeter`: from the raw streams, per channel, the fourth differences
  ``d = x_{n-2} - 4 x_{n-1} + 6 x_n - 4 x_{n+1} + x_{n+2}``: for white noise of σ,
  ``var d = 70 σ^2``, while the motion's share is ``x'''' dt^4``: ``σ = 1.4826 MAD(d) / √70``
  (the MAD ignores spikes and jumps).
- :func:`predicted_noise`: the wrench's noise averaged over each pose interval and
  low-passed (gain ``Σ h_k^2``), the pose noise twice differentiated and low-passed
  (``Σ k2_k^2``, ``k2`` the stencil, the interval mean and the FIR in one kernel) times the
  body's mass, COM and inertia, and the orientation noise's tilt of gravity (``Σ k0_k^2``);
  ``pose_share``: the poses' part of the predicted residual power.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.fit import ResidualNoise
from fayet_ros.core.inertia import InertialParameters
from fayet_ros.core.stats import median
from fayet_ros.preprocess.stages.derivatives import stencil_offsets, stencil_weights

__all__ = ['NoiseMeter', 'NoiseLevels', 'predicted_noise']

#: Orientation noise [rad] below which it is not measured (float rounding of unit quaternions).
_MIN_SIGMA = 1e-9

# Fourth differences: Σ c^2 of (1, -4, 6, -4, 1); the MAD of a normal variable is 0.6745 σ
_D4 = np.array([1.0, -4.0, 6.0, -4.0, 1.0])

_D4_GAIN = math.sqrt(70.0)

_MAD = 1.482602218505602


def _mad_sigma(x: NDArray[np.float64]) -> tuple[NDArray[np.float64], int]:
    """Per column of x (n, k): σ of its white noise from the fourth differences; and n - 4."""
    if x.shape[0] < 9:
        return np.zeros(x.shape[1]), 0
    d4 = x[:-4] - 4 * x[1:-3] + 6 * x[2:-2] - 4 * x[3:-1] + x[4:]
    med = median(d4, axis=0)
    return _MAD * median(np.abs(d4 - med), axis=0) / _D4_GAIN, d4.shape[0]


@dataclass(frozen=True)
class NoiseLevels:
    """White-noise σ of the raw streams, per axis: ``position`` [m], ``orientation`` [rad],
    ``force`` [N], ``torque`` [N m]; and their rates [Hz] (nan while unknown)."""

    position: float = 0.0
    orientation: float = 0.0
    force: float = 0.0
    torque: float = 0.0
    pose_rate: float = float('nan')
    wrench_rate: float = float('nan')


class NoiseMeter:
    """The noise of the raw pose and wrench streams, from their fourth differences
    (module docstring), averaged over every chunk it was given (variance weighted by the
    differences each gave). Chunks are sorted by stamp; a chunk of fewer than 9 samples
    says nothing."""

    def __init__(self) -> None:
        self._var = np.zeros(4)  # Σ n σ^2: position, orientation, force, torque
        self._n = np.zeros(4)
        # per stream: Σ (median step [s] x steps) and Σ steps over the chunks
        self._rate_steps = {'pose': [0.0, 0], 'wrench': [0.0, 0]}

    def _ordered(
        self, kind: str, stamps: NDArray[np.int64], values: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """The finite rows of a chunk in stamp order; the stream's rate counted."""
        if np.any(stamps[1:] < stamps[:-1]):  # (in order, the common case: as they are)
            order = np.argsort(stamps, kind='stable')
            stamps, values = stamps[order], values[order]
        ok = np.all(np.isfinite(values), axis=1)
        steps = np.diff(stamps[ok])
        steps = steps[steps > 0]
        if steps.size:
            acc = self._rate_steps[kind]
            acc[0] += float(median(steps)) * steps.size * 1e-9
            acc[1] += int(steps.size)
        return values[ok]

    def add_poses(self, stamps: NDArray[np.int64], values: NDArray[np.float64]) -> None:
        """Poses (n,) int ns and (n, 7) positions and quaternions x, y, z, w."""
        if stamps.size < 9:
            return
        values = self._ordered('pose', stamps, values)
        q = values[:, 3:7]
        norms = np.linalg.norm(q, axis=1, keepdims=True)
        q = q / np.where(norms > 0, norms, 1.0)
        # one hemisphere: each quaternion the sign nearer its predecessor
        flips = np.concatenate([[1.0], np.sign(np.einsum('ij,ij->i', q[1:], q[:-1]))])
        flips[flips == 0] = 1.0
        q = q * np.cumprod(flips)[:, None]
        sp, n = _mad_sigma(values[:, :3])
        sq, _ = _mad_sigma(q)
        # q -> q (1, δφ/2): |δq|^2 = |δφ|^2 / 4, so 3 σ_θ^2 / 4 = Σ_i σ_qi^2
        self._add(0, float(np.mean(sp**2)), n)
        self._add(1, 4.0 / 3.0 * float(np.sum(sq**2)), n)

    def add_wrenches(self, stamps: NDArray[np.int64], values: NDArray[np.float64]) -> None:
        """Wrenches (n,) int ns and (n, 6) forces and torques."""
        if stamps.size < 9:
            return
        s, n = _mad_sigma(self._ordered('wrench', stamps, values))
        self._add(2, float(np.mean(s[:3] ** 2)), n)
        self._add(3, float(np.mean(s[3:] ** 2)), n)

    def _add(self, i: int, var: float, n: int) -> None:
        if n > 0 and math.isfinite(var):
            self._var[i] += n * var
            self._n[i] += n

    @property
    def measured(self) -> bool:
        """Whether both streams have given their noise (the fit can be judged)."""
        return bool(np.all(self._n > 0))

    @property
    def levels(self) -> NoiseLevels:
        s = np.sqrt(np.divide(self._var, self._n, out=np.zeros(4), where=self._n > 0))

        def rate(kind: str) -> float:
            total, count = self._rate_steps[kind]
            return count / total if total > 0 else float('nan')

        return NoiseLevels(
            float(s[0]), float(s[1]), float(s[2]), float(s[3]), rate('pose'), rate('wrench')
        )


def kernels(
    taps: NDArray[np.float64] | None, stencil: int, rate: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(k0, k2)``: the kernels from a pose sample to the filtered samples, of the value
    (the interval mean then the FIR) and of the second derivative (the stencil without
    its centre, the interval mean, the FIR) [per s^2], on the uniform grid of ``rate``."""
    h = np.ones(1) if taps is None else np.asarray(taps, dtype=np.float64)
    box = np.array([1.0, 22.0, 1.0]) / 24.0
    offsets = stencil_offsets(stencil)
    weights = stencil_weights(offsets / rate)
    st = np.zeros(2 * stencil + 1)
    st[offsets + stencil] = weights
    k0 = np.convolve(box, h)
    return k0, np.convolve(np.convolve(st, box), h)


def predicted_noise(
    levels: NoiseLevels,
    taps: NDArray[np.float64] | None,
    stencil: int,
    body: InertialParameters | None,
    gravity: float,
) -> ResidualNoise:
    """The residual's noise per axis under the model (module docstring), for a body of
    these parameters (None: the wrench's noise alone) under ``gravity`` [m/s^2]."""
    fs, fw = levels.pose_rate, levels.wrench_rate
    if not (math.isfinite(fs) and fs > 0):
        return ResidualNoise(0.0, 0.0, 0.0)
    k0, k2 = kernels(taps, stencil, fs)
    h = np.ones(1) if taps is None else np.asarray(taps)
    # the wrench: each pose interval averages fw / fs samples; then the FIR
    per_interval = min(1.0, fs / fw) if math.isfinite(fw) and fw > 0 else 1.0
    gain = float(h @ h) * per_interval
    wF, wM = levels.force**2 * gain, levels.torque**2 * gain
    pF = pM = 0.0
    if body is not None:
        m, c = body.mass, np.asarray(body.com)
        c2 = float(c @ c)
        I_A = np.asarray(body.inertia) + m * (c2 * np.eye(3) - np.outer(c, c))
        a2 = levels.position**2 * float(k2 @ k2)  # linear acceleration, per axis
        al2 = levels.orientation**2 * float(k2 @ k2)  # angular acceleration, per axis
        tilt2 = levels.orientation**2 * float(k0 @ k0)  # gravity's direction, per axis
        # F = m (a - g_B) + m (α × c + ...): per axis, a cross product with an isotropic
        # noise keeps 2/3 of |v|^2 σ^2
        pF = m * m * (a2 + 2 / 3 * gravity**2 * tilt2 + 2 / 3 * c2 * al2)
        # M = I_A α + m c × (a - g_B)
        pM = float(np.sum(I_A**2)) / 3 * al2 + m * m * c2 * 2 / 3 * (a2 + gravity**2 * tilt2)
    total = wF + pF + wM + pM
    share = (pF + pM) / total if total > 0 else 0.0
    return ResidualNoise(
        math.sqrt(wF + pF), math.sqrt(wM + pM), share, math.sqrt(pF), math.sqrt(pM)
    )
