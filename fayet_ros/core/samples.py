"""The samples of the linear equation, as the preprocessing hands them to the core:
``Psi``, ``Gamma`` (n, 4, 4) with ``Psi H - H Psi^T = Gamma`` (:mod:`fayet_ros.core.fayet`),
their time weights and stamps; ``concat`` joins records of one kind along the sample axis."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

__all__ = ['Samples', 'concat']

_R = TypeVar('_R')


def concat(parts: list[_R]) -> _R:
    """Records of one kind joined along the sample axis, field by field (at least one)."""
    if len(parts) == 1:
        return parts[0]
    cls = type(parts[0])
    joined = {}
    for f in fields(cls):  # type: ignore[arg-type]
        values = [getattr(p, f.name) for p in parts]
        # an optional field (None in every part) stays None
        joined[f.name] = None if all(v is None for v in values) else np.concatenate(values)
    return cls(**joined)


@dataclass(frozen=True)
class Samples:
    """Filtered estimator samples: ``Psi``, ``Gamma`` (n, 4, 4), ``weights`` (n,) [s],
    ``stamps`` (n,) [ns] of the pose sample each output was produced with, and ``dGamma``
    (n, 4, 4): the time derivative of the filtered Gamma [per s] (zeros without a filter),
    the regressor of a clock offset between wrench and pose (docs/method.md §3.15)."""

    Psi: NDArray[np.float64]
    Gamma: NDArray[np.float64]
    weights: NDArray[np.float64]
    stamps: NDArray[np.int64]
    dGamma: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 4, 4)))

    def __post_init__(self) -> None:
        if self.dGamma.shape != self.Gamma.shape:  # not given (no filter): zeros
            object.__setattr__(self, 'dGamma', np.zeros_like(self.Gamma))

    @classmethod
    def empty(cls) -> Samples:
        return cls(np.zeros((0, 4, 4)), np.zeros((0, 4, 4)), np.zeros(0), np.zeros(0, np.int64))

    def __len__(self) -> int:
        return int(self.weights.shape[0])

    def __getitem__(self, i: slice | NDArray) -> Samples:
        return Samples(self.Psi[i], self.Gamma[i], self.weights[i], self.stamps[i], self.dGamma[i])
