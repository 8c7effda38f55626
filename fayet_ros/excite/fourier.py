"""Finite Fourier series per joint (Swevers et al. 1997), at rest at the start and the end.

Symbols (per joint i of k; L harmonics; SI units, rad for revolute joints):

- period = duration ``D``, base frequency ``ω_f = 2π / D``, ``ω_l = l ω_f`` for the L
  harmonic numbers l of the motion (``ells``, distinct integers >= 1; default 1..L)
- coefficients ``a_il``, ``b_il`` [rad/s]::

      q_i(t) = q0_i + Σ_l (a_il / ω_l) sin(ω_l t) - (b_il / ω_l) cos(ω_l t)

  with the offset ``q0_i = start_i + Σ_l b_il / ω_l``, so that ``q_i(0) = q_i(D) = start_i``::

      q_i(t) - start_i = Σ_l (a_il sin(ω_l t) + b_il (1 - cos(ω_l t))) / ω_l
      qd_i(0) = Σ_l a_il,    qdd_i(0) = Σ_l ω_l b_il

  at rest at both ends (the series is D-periodic) when ``Σ_l a_il = 0`` and
  ``Σ_l l b_il = 0``: :class:`RestToRest` maps 2L - 2 free numbers per joint onto the
  coefficients that satisfy both (an orthonormal basis of each constraint's null space)
- bounds from the coefficients, ``c_il = sqrt(a_il^2 + b_il^2)`` (every harmonic at its peak
  at once; they hold at every instant)::

      |q_i - start_i| <= Σ_l c_il / ω_l + |Σ_l b_il / ω_l|
      |qd_i| <= Σ_l c_il,  |qdd_i| <= Σ_l ω_l c_il,  |qddd_i| <= Σ_l ω_l^2 c_il,
      |q''''_i| <= Σ_l ω_l^3 c_il

Numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ['FourierMotion', 'FourierBounds', 'RestToRest', 'basis']


def basis(t: ArrayLike, omega: NDArray[np.float64], order: int) -> NDArray[np.float64]:
    """``Φ^(d)`` (n, 2L): the d-th derivative (``order`` d = 0..4) of ``q - start`` at times
    ``t`` (n,) is ``Φ^(d) [a; b]`` (module docstring)."""
    t = np.asarray(t, dtype=np.float64)
    arg = t[:, None] * omega[None, :]
    s, c = np.sin(arg), np.cos(arg)
    # d/dt of (sin, 1 - cos) / ω: (cos, sin), (-ω sin, ω cos), (-ω^2 cos, -ω^2 sin), ...
    if order == 0:
        A, B = s / omega, (1.0 - c) / omega
    elif order == 1:
        A, B = c, s
    elif order == 2:
        A, B = -s * omega, c * omega
    elif order == 3:
        A, B = -c * omega**2, -s * omega**2
    elif order == 4:
        A, B = s * omega**3, -c * omega**3
    else:
        raise ValueError(f'Expected a derivative order 0..4, got {order}.')
    return np.concatenate([A, B], axis=1)


@dataclass(frozen=True)
class FourierBounds:
    """Bounds (k,) that hold at every instant (module docstring): ``position`` of
    ``|q - start|``, ``velocity``, ``acceleration``, ``jerk``, ``snap`` (fourth derivative)."""

    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]
    jerk: NDArray[np.float64]
    snap: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class FourierMotion:
    """The joints' motion (module docstring): ``start`` (k,), ``a``, ``b`` (k, L) [rad/s],
    over ``duration`` [s] (one period), harmonic numbers ``ells`` (L,) (None: 1..L)."""

    start: NDArray[np.float64]
    a: NDArray[np.float64]
    b: NDArray[np.float64]
    duration: float
    ells: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        start = np.asarray(self.start, dtype=np.float64)
        a, b = np.asarray(self.a, dtype=np.float64), np.asarray(self.b, dtype=np.float64)
        if start.ndim != 1 or a.shape != b.shape or a.shape[:1] != start.shape or a.ndim != 2:
            raise ValueError(
                f'Expected start (k,) and coefficients (k, L), got {start.shape}, {a.shape}, '
                f'{b.shape}.'
            )
        if not self.duration > 0:
            raise ValueError(f'Expected a duration > 0, got {self.duration}.')
        ells = (
            np.arange(1.0, a.shape[1] + 1) if self.ells is None else np.asarray(self.ells, float)
        )
        if ells.shape != (a.shape[1],) or np.any(ells < 1) or np.any(ells != np.round(ells)):
            raise ValueError(f'Expected {a.shape[1]} harmonic numbers >= 1, got {self.ells}.')
        object.__setattr__(self, 'start', start)
        object.__setattr__(self, 'a', a)
        object.__setattr__(self, 'b', b)
        object.__setattr__(self, 'ells', ells)

    @property
    def omega(self) -> NDArray[np.float64]:
        """``ω_l`` (L,) [rad/s]."""
        return 2 * np.pi / self.duration * np.asarray(self.ells)

    @property
    def q0(self) -> NDArray[np.float64]:
        """The series' offset (k,): ``start + Σ b / ω``."""
        return self.start + (self.b / self.omega).sum(axis=1)

    def sample(self, t: ArrayLike, order: int = 2) -> list[NDArray[np.float64]]:
        """``[q, qd, ...]`` up to the ``order``-th derivative, each (n, k), at times ``t``."""
        coef = np.concatenate([self.a, self.b], axis=1).T  # (2L, k)
        out = []
        for d in range(order + 1):
            y = basis(t, self.omega, d) @ coef
            out.append(y + self.start if d == 0 else y)
        return out

    def bounds(self) -> FourierBounds:
        w = self.omega
        c = np.hypot(self.a, self.b)
        return FourierBounds(
            position=(c / w).sum(axis=1) + np.abs((self.b / w).sum(axis=1)),
            velocity=c.sum(axis=1),
            acceleration=(c * w).sum(axis=1),
            jerk=(c * w**2).sum(axis=1),
            snap=(c * w**3).sum(axis=1),
        )

    def scaled(self, factors: ArrayLike) -> FourierMotion:
        """The motion with each joint's excursion from the start times ``factors`` (k,)."""
        f = np.asarray(factors, dtype=np.float64)[:, None]
        return FourierMotion(self.start, self.a * f, self.b * f, self.duration, self.ells)


class RestToRest:
    """The coefficients at rest at both ends: ``a = Na α``, ``b = Nb β`` per joint, with
    ``Na``, ``Nb`` (L, L - 1) orthonormal bases of ``{a: Σ a_l = 0}`` and
    ``{b: Σ l b_l = 0}``; ``θ = [α; β]`` (2L - 2,) per joint; ``ells`` the harmonic
    numbers (L,)."""

    def __init__(self, ells: ArrayLike) -> None:
        ell = np.asarray(ells, dtype=np.float64)
        if ell.ndim != 1 or ell.size < 2 or np.any(ell < 1) or np.unique(ell).size != ell.size:
            raise ValueError(
                f'Expected at least 2 distinct harmonic numbers >= 1, got {ell.tolist()}.'
            )
        self.ells = ell
        self.harmonics = harmonics = ell.size
        self.Na = _null_space(np.ones(harmonics))
        self.Nb = _null_space(ell)
        L = harmonics
        #: ``[a; b] = M θ`` (2L, 2L - 2)
        self.M = np.zeros((2 * L, 2 * L - 2))
        self.M[:L, : L - 1] = self.Na
        self.M[L:, L - 1 :] = self.Nb

    @property
    def size(self) -> int:
        """Free numbers per joint, 2L - 2."""
        return 2 * self.harmonics - 2

    def motion(self, start: ArrayLike, theta: ArrayLike, duration: float) -> FourierMotion:
        """The motion of ``θ`` (k, 2L - 2)."""
        coef = np.asarray(theta, dtype=np.float64) @ self.M.T  # (k, 2L)
        L = self.harmonics
        return FourierMotion(np.asarray(start, dtype=np.float64), coef[:, :L], coef[:, L:],
                             duration, self.ells)  # fmt: skip

    def theta(self, motion: FourierMotion) -> NDArray[np.float64]:
        """The free numbers (k, 2L - 2) of a motion at rest at both ends (projected)."""
        coef = np.concatenate([motion.a, motion.b], axis=1)
        return coef @ self.M  # M has orthonormal columns


def _null_space(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """An orthonormal basis (L, L - 1) of the vectors orthogonal to ``v``."""
    _, _, Vt = np.linalg.svd(v[None, :])
    return Vt[1:].T.copy()
