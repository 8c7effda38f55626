"""The pipeline's input batches: pose and wrench messages as arrays, in any chunking (made
by the bag readers and the node's decoders, taken by the pipeline's ``Identifier``)."""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

__all__ = ['PoseBatch', 'WrenchBatch', 'Poses', 'Wrenches']


class PoseBatch(NamedTuple):
    """Pose messages as arrays: stamps (n,) int ns, positions (n, 3) [m], quaternions (n, 4)
    x, y, z, w of B in W (``fayet_ros.bag.reader.PoseArrays`` has the same fields)."""

    stamps: NDArray[np.int64]
    positions: NDArray[np.float64]
    quaternions: NDArray[np.float64]


class WrenchBatch(NamedTuple):
    """Wrench messages as arrays: stamps (n,) int ns, forces (n, 3) [N], torques (n, 3)
    [N m] (``fayet_ros.bag.reader.WrenchArrays`` has the same fields)."""

    stamps: NDArray[np.int64]
    forces: NDArray[np.float64]
    torques: NDArray[np.float64]


class _Stamped(Protocol):
    @property
    def stamps(self) -> NDArray[np.int64]: ...


class Poses(_Stamped, Protocol):
    """Anything with the fields of a :class:`PoseBatch` (a bag's ``PoseArrays``)."""

    @property
    def positions(self) -> NDArray[np.float64]: ...
    @property
    def quaternions(self) -> NDArray[np.float64]: ...


class Wrenches(_Stamped, Protocol):
    """Anything with the fields of a :class:`WrenchBatch`."""

    @property
    def forces(self) -> NDArray[np.float64]: ...
    @property
    def torques(self) -> NDArray[np.float64]: ...
