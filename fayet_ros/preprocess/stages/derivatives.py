"""Second derivatives of the pose by a stencil without its centre, and Psi over each window.

Symbols (SI units; rows ``n`` of one gap-free run of poses, see :mod:`.records`):

- ``s``: stencil half-width; ``S = s + 1`` rows of history (and look-ahead) a sample needs
- ``R_dd``, ``T_dd``: second derivatives at ``t_n`` from the samples at ``t_{n-s} ..
  t_{n-1}, t_{n+1} .. t_{n+s}`` (offsets ±1..±s, not ``t_n`` itself): exact for polynomials
  of degree < 2s, error O(h^{2s-2}). Leaving the centre out matters: in
  ``Psi_n = R_n^T R_dd_n`` the central weight of an ordinary stencil multiplies the noise of
  ``R_n`` by itself, which biases Psi by about ``4 σ_rot^2 / h^2`` (0.16 rad/s^2 at 1 mrad
  and 200 Hz); without it the noise products have zero mean.
- ``Psi_n = [[R_n^T R_dd_n, R_n^T (T_dd_n - gravity)], [0, 0]]`` (:func:`fayet_ros.core.fayet.psi`)
- window of pose n: ``(lo_n, hi_n] = ((t_{n-1} + t_n) / 2, (t_n + t_{n+1}) / 2]``, weight
  ``w_n = hi_n - lo_n = (t_{n+1} - t_{n-1}) / 2`` [s] (trapezoidal time weight)
- ``Psi`` of a kinematic sample: the mean over the window of the quadratic through
  ``Psi_{n-1}, Psi_n, Psi_{n+1}``. The wrench is averaged over the same window
  (:mod:`.align`), so the box filter is the same on both sides; without it, the box's droop of
  ``(π f h)^2 / 6`` on the wrench alone biases a payload's inertia by about 0.1 %.

Numpy only (part of the ROS-free core).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.core.fayet import psi
from fayet_ros.core.stats import median
from fayet_ros.preprocess.stages.records import KinematicSamples, PoseSamples

__all__ = ['UNIFORM_RTOL', 'stencil_offsets', 'stencil_weights', 'kinematic_samples']

#: Stencils whose offsets are within this fraction of the step from the uniform grid share
#: the uniform weights (one solve for all): the weights' error is then of the same relative
#: order, 1e-6, far below the pose noise; jittered stamps get their own solve.
UNIFORM_RTOL = 1e-6


def stencil_offsets(s: int) -> NDArray[np.int64]:
    """Sample offsets -s .. -1, 1 .. s of a stencil of half-width s (the centre left out)."""
    return np.concatenate([np.arange(-s, 0), np.arange(1, s + 1)])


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


def _second_derivatives(t: NDArray, X: NDArray, s: int, rows: slice) -> NDArray:
    """``X_dd`` (m, k) at ``rows`` of samples ``X`` (N, k) at times ``t`` (N,): the stencil of
    half-width s without the centre, ``X_dd_n = Σ_j W_nj X_{n+o_j}`` (o = ±1..±s)."""
    offs = stencil_offsets(s)
    d = np.arange(rows.start, rows.stop)
    tau = t[d[:, None] + offs] - t[d, None]  # (m, 2s) offsets of each stencil [s]
    h = float(median(tau[:, s]))  # tau[:, s] = t_{n+1} - t_n, the step
    # uniform sampling (the common case) shares one solve and sums shifted slices
    w = stencil_weights(h * offs)
    out = np.zeros((d.size, X.shape[1]))
    for o, wj in zip(offs.tolist(), w.tolist(), strict=True):
        out += wj * X[rows.start + o : rows.stop + o]
    # jittered stamps get their own solve
    jittered = np.flatnonzero(np.abs(tau - h * offs).max(axis=1) > UNIFORM_RTOL * h)
    if jittered.size:
        W = stencil_weights(tau[jittered])
        out[jittered] = np.einsum('nj,njk->nk', W, X[d[jittered, None] + offs])
    return out


def _window_means(h1: NDArray, h2: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Weights (c0, c1, c2) of Psi_{n-1}, Psi_n, Psi_{n+1} for the mean over the window
    ``(-h1/2, h2/2]`` of the quadratic through x = (-h1, 0, h2); (1, 22, 1) / 24 if uniform."""
    # Σ_j c_j x_j^k = moment k of the window: 1, M1 = (a + b) / 2, M2 = (a^2 + ab + b^2) / 3
    a, b = -0.5 * h1, 0.5 * h2
    M1 = 0.5 * (a + b)
    M2 = (a * a + a * b + b * b) / 3.0
    # solved: c0 = (M2 - M1 h2) / (h1 (h1 + h2)), c2 = (M2 + M1 h1) / (h2 (h1 + h2))
    c0 = (M2 - M1 * h2) / (h1 * (h1 + h2))
    c2 = (M2 + M1 * h1) / (h2 * (h1 + h2))
    return c0, 1.0 - c0 - c2, c2


def kinematic_samples(poses: PoseSamples, stencil: int, gravity: ArrayLike) -> KinematicSamples:
    """Psi averaged over each window, for rows S .. len-S-1 of a gap-free run of poses."""
    s = stencil
    S = s + 1
    n = len(poses) - 2 * S
    t = poses.t
    # stencil derivatives at rows S-1 .. len-S (one more on each side for the average)
    rows = slice(S - 1, S + n + 1)
    T_dd = _second_derivatives(t, poses.T, s, rows)
    R_dd = _second_derivatives(t, poses.R.reshape(-1, 9), s, rows).reshape(-1, 3, 3)
    Psi = psi(poses.R[rows], R_dd, T_dd, gravity)[:, :3, :].reshape(-1, 12)
    tc = t[S : S + n]
    h1, h2 = tc - t[S - 1 : S - 1 + n], t[S + 1 : S + 1 + n] - tc
    # the mean over the window of the quadratic through Psi_{n-1}, Psi_n, Psi_{n+1}
    c0, c1, c2 = _window_means(h1, h2)
    Psi_box = c0[:, None] * Psi[:-2] + c1[:, None] * Psi[1:-1] + c2[:, None] * Psi[2:]
    return KinematicSamples(
        t=tc,
        lo=tc - 0.5 * h1,
        hi=tc + 0.5 * h2,
        weight=0.5 * (h1 + h2),
        Psi=Psi_box.reshape(-1, 3, 4),
        R=poses.R[S : S + n],
    )
