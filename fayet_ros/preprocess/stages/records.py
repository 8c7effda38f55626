"""The arrays passed between the preprocessing stages: one frozen dataclass per kind of sample.

Symbols (SI units; ``n`` samples; ``t`` [s] relative to the recording's first stamp):

- :class:`PoseSamples` — ``t`` (n,), ``T`` (n, 3) position of A in W [m], ``R`` (n, 3, 3)
  rotation B to W
- :class:`WrenchSamples` — ``t`` (n,), ``wrench`` (n, 6) = ``[F, M]``: force [N] and torque
  about A [N m], in the recorded axes and sign (``force``, ``torque`` name the halves)
- :class:`KinematicSamples` — one per pose that has its stencil: ``t`` (n,) the pose's
  time, ``lo``, ``hi`` (n,) its window ``(lo, hi]`` = half-way to the neighbouring poses,
  ``weight`` (n,) = ``hi - lo`` [s], ``Psi`` (n, 3, 4) the top three rows of ``Psi``
  averaged over the window (the fourth row of ``Psi`` is zero), ``R`` (n, 3, 3) the pose's
  rotation
- :class:`AlignedSamples` — ``Psi``, ``Gamma`` (n, 4, 4) (``Gamma`` in B axes, sign applied),
  ``weight`` (n,) [s], ``t`` (n,)
- the Preprocessor's output, :class:`fayet_ros.core.samples.Samples`, and ``concat`` (which
  joins records of one kind along the sample axis) are the core's

``empty`` makes a record of no samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ['PoseSamples', 'WrenchSamples', 'KinematicSamples', 'AlignedSamples']


@dataclass(frozen=True)
class PoseSamples:
    """Poses of B in W at times ``t`` [s]: ``T`` (n, 3) [m], ``R`` (n, 3, 3)."""

    t: NDArray[np.float64]
    T: NDArray[np.float64]
    R: NDArray[np.float64]

    @classmethod
    def empty(cls) -> PoseSamples:
        return cls(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 3)))

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def __getitem__(self, i: slice | NDArray) -> PoseSamples:
        return PoseSamples(self.t[i], self.T[i], self.R[i])


@dataclass(frozen=True)
class WrenchSamples:
    """Wrench samples at times ``t`` [s]: ``wrench`` (n, 6) = ``[F (N), M (N m) about A]``.

    The six channels stay one array because every wrench stage (spike gate, window averages)
    treats them alike; ``force`` and ``torque`` are its halves.
    """

    t: NDArray[np.float64]
    wrench: NDArray[np.float64]

    @classmethod
    def empty(cls) -> WrenchSamples:
        return cls(np.zeros(0), np.zeros((0, 6)))

    @property
    def force(self) -> NDArray[np.float64]:
        return self.wrench[:, 0:3]

    @property
    def torque(self) -> NDArray[np.float64]:
        return self.wrench[:, 3:6]

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True)
class KinematicSamples:
    """``Psi`` (n, 3, 4) averaged over each pose's window ``(lo, hi]``, waiting for the wrench.

    ``t`` (n,) pose time, ``lo``, ``hi`` (n,) window bounds, ``weight`` (n,) = ``hi - lo``
    [s], ``R`` (n, 3, 3) the pose's rotation (to turn a world-axis wrench into B axes).
    """

    t: NDArray[np.float64]
    lo: NDArray[np.float64]
    hi: NDArray[np.float64]
    weight: NDArray[np.float64]
    Psi: NDArray[np.float64]
    R: NDArray[np.float64]

    @classmethod
    def empty(cls) -> KinematicSamples:
        z = np.zeros(0)
        return cls(z, z, z, z, np.zeros((0, 3, 4)), np.zeros((0, 3, 3)))

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def __getitem__(self, i: slice | NDArray) -> KinematicSamples:
        return KinematicSamples(
            self.t[i], self.lo[i], self.hi[i], self.weight[i], self.Psi[i], self.R[i]
        )


@dataclass(frozen=True)
class AlignedSamples:
    """Both sides of ``Psi H - H Psi^T = Gamma`` per pose sample: ``Psi``, ``Gamma`` (n, 4, 4),
    ``weight`` (n,) [s], ``t`` (n,) [s]; after the low-pass also ``dGamma`` (n, 4, 4), the
    time derivative of the filtered Gamma [per s] (None before it, or without a filter)."""

    Psi: NDArray[np.float64]
    Gamma: NDArray[np.float64]
    weight: NDArray[np.float64]
    t: NDArray[np.float64]
    dGamma: NDArray[np.float64] | None = None

    @classmethod
    def empty(cls) -> AlignedSamples:
        return cls(np.zeros((0, 4, 4)), np.zeros((0, 4, 4)), np.zeros(0), np.zeros(0))

    def __len__(self) -> int:
        return int(self.t.shape[0])
