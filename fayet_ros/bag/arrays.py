"""Decoded messages of a robot stack as arrays (no rosbags): joint states and TF transforms,
as the bag readers and the robot's pose sources pass them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ['JointStates', 'TfTransforms']


@dataclass(frozen=True, eq=False)
class JointStates:
    """Joint-state messages as arrays, all with the same names: ``stamps`` (n,) int ns,
    ``names`` (k,), ``positions`` (n, k) [rad or m] in the order of ``names``."""

    stamps: NDArray[np.int64]
    names: tuple[str, ...]
    positions: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.stamps.shape[0])


@dataclass(frozen=True, eq=False)
class TfTransforms:
    """Transforms of TF messages, one row each: ``stamps`` (n,) int ns, ``parents`` and
    ``children`` (n,) frame names, ``translations`` (n, 3) [m], ``rotations`` (n, 4)."""

    stamps: NDArray[np.int64]
    parents: list[str]
    children: list[str]
    translations: NDArray[np.float64]
    rotations: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.stamps.shape[0])

    @classmethod
    def empty(cls) -> TfTransforms:
        return cls(np.zeros(0, np.int64), [], [], np.zeros((0, 3)), np.zeros((0, 4)))
