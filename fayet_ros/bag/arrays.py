"""Messages as arrays, as the bag readers give them and the writers take them (no rosbags).

n messages of one topic, in bag order (log-time order):

- ``PoseArrays`` (``geometry_msgs/msg/PoseStamped``; pose of the body frame B in the frame
  ``frame_id``, normally the world W): ``stamps`` (n,) int64, header stamp in ns since the
  epoch (sec * 10**9 + nanosec); ``positions`` (n, 3) float64, T = position of A (origin of
  B) in W, m; ``quaternions`` (n, 4) float64, R (B to W) as x, y, z, w (scalar last, as in
  the message); ``frame_id`` str, header.frame_id of the first message ('' when none).
- ``WrenchArrays`` (``geometry_msgs/msg/WrenchStamped``; expressed in ``frame_id``):
  ``stamps`` (n,) int64 ns; ``forces`` (n, 3) float64, N; ``torques`` (n, 3) float64, N m.
- ``InertiaRecord`` (``geometry_msgs/msg/InertiaStamped``): ``stamp`` int ns, ``frame_id``,
  ``mass`` kg, ``com`` (3,) m, ``inertia`` (3, 3) kg m^2, the symmetric tensor
  [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]] with the message's ixx..izz
  (URDF convention, ixy = -integral of x y dm); written from its upper triangle.
- a robot stack's: ``JointStates`` (to write), ``JointStateMessages`` (read: positions in
  groups of one name list), ``TfTransforms`` (one row per transform of /tf or /tf_static).

A read yields them a stretch of the bag at a time: :class:`Chunk` (poses and wrenches) or
:class:`RobotChunk` (wrenches, joint states, transforms).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fayet_ros.bag.cdr import JointStateGroup
from fayet_ros.bag.errors import BagError

__all__ = [
    'Chunk',
    'InertiaRecord',
    'JointStateMessages',
    'JointStates',
    'PoseArrays',
    'RobotChunk',
    'TfTransforms',
    'WrenchArrays',
    'as_stamps',
]


def _as_array(value: Any, dtype: Any, shape: tuple[int | None, ...], what: str) -> NDArray:
    """Return value as a C-contiguous array of dtype; None in shape matches any length."""
    try:
        arr = np.ascontiguousarray(value, dtype=dtype)
    except (TypeError, ValueError) as err:
        raise BagError(f'expected {what} as an array of {np.dtype(dtype)}, got {err}') from None
    if arr.ndim != len(shape) or any(
        s is not None and s != a for s, a in zip(shape, arr.shape, strict=True)
    ):
        want = '(' + ', '.join('n' if s is None else str(s) for s in shape)
        want += ',)' if len(shape) == 1 else ')'
        raise BagError(f'expected {what} of shape {want}, got {arr.shape}')
    return arr


def as_stamps(value: Any, what: str, n: int | None = None) -> NDArray[np.int64]:
    """Integer nanosecond stamps as int64 (floats are refused: they lose nanoseconds)."""
    arr = np.asarray(value)
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        raise BagError(f'expected {what} as integer nanoseconds, got dtype {arr.dtype}')
    return _as_array(arr, np.int64, (n,), what)


@dataclass(frozen=True, eq=False)
class PoseArrays:
    """PoseStamped messages as arrays (see the module docstring for units and frames)."""

    stamps: NDArray[np.int64]
    positions: NDArray[np.float64]
    quaternions: NDArray[np.float64]
    frame_id: str = ''

    def __post_init__(self) -> None:
        stamps = as_stamps(self.stamps, 'pose stamps')
        n = stamps.shape[0]
        object.__setattr__(self, 'stamps', stamps)
        object.__setattr__(
            self, 'positions', _as_array(self.positions, np.float64, (n, 3), 'pose positions')
        )
        object.__setattr__(
            self,
            'quaternions',
            _as_array(self.quaternions, np.float64, (n, 4), 'pose quaternions (x, y, z, w)'),
        )
        if not isinstance(self.frame_id, str):
            raise BagError(f'expected pose frame_id as str, got {type(self.frame_id).__name__}')

    @classmethod
    def empty(cls, frame_id: str = '') -> PoseArrays:
        """No messages: arrays of shape (0,), (0, 3), (0, 4)."""
        return cls(np.empty(0, np.int64), np.empty((0, 3)), np.empty((0, 4)), frame_id)

    def __len__(self) -> int:
        return int(self.stamps.shape[0])


@dataclass(frozen=True, eq=False)
class WrenchArrays:
    """WrenchStamped messages as arrays (see the module docstring for units and frames)."""

    stamps: NDArray[np.int64]
    forces: NDArray[np.float64]
    torques: NDArray[np.float64]
    frame_id: str = ''

    def __post_init__(self) -> None:
        stamps = as_stamps(self.stamps, 'wrench stamps')
        n = stamps.shape[0]
        object.__setattr__(self, 'stamps', stamps)
        object.__setattr__(
            self, 'forces', _as_array(self.forces, np.float64, (n, 3), 'wrench forces')
        )
        object.__setattr__(
            self, 'torques', _as_array(self.torques, np.float64, (n, 3), 'wrench torques')
        )
        if not isinstance(self.frame_id, str):
            raise BagError(f'expected wrench frame_id as str, got {type(self.frame_id).__name__}')

    @classmethod
    def empty(cls, frame_id: str = '') -> WrenchArrays:
        """No messages: arrays of shape (0,), (0, 3), (0, 3)."""
        return cls(np.empty(0, np.int64), np.empty((0, 3)), np.empty((0, 3)), frame_id)

    def __len__(self) -> int:
        return int(self.stamps.shape[0])


@dataclass(frozen=True, eq=False)
class InertiaRecord:
    """One InertiaStamped message: mass, centre of mass and inertia tensor."""

    stamp: int
    frame_id: str
    mass: float
    com: NDArray[np.float64]
    inertia: NDArray[np.float64]

    def __post_init__(self) -> None:
        if isinstance(self.stamp, bool) or not isinstance(self.stamp, (int, np.integer)):
            raise BagError(f'expected inertia stamp as int ns, got {type(self.stamp).__name__}')
        object.__setattr__(self, 'stamp', int(self.stamp))
        object.__setattr__(self, 'mass', float(self.mass))
        object.__setattr__(self, 'com', _as_array(self.com, np.float64, (3,), 'inertia com'))
        inertia = _as_array(self.inertia, np.float64, (3, 3), 'inertia tensor')
        scale = float(np.max(np.abs(inertia), initial=0.0))
        if not np.allclose(inertia, inertia.T, rtol=0.0, atol=1e-12 * scale):
            raise BagError(f'expected a symmetric inertia tensor, got {inertia.tolist()}')
        object.__setattr__(self, 'inertia', inertia)


@dataclass(frozen=True, eq=False)
class Chunk:
    """The pose and wrench messages of one stretch of a bag, each in bag order.

    ``frame_id`` of each part is that of its first message in this chunk.
    """

    pose: PoseArrays
    wrench: WrenchArrays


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
class JointStateMessages:
    """Joint-state messages of a stretch of a bag: ``stamps`` (n,) int ns and ``groups`` of
    one name list each (``rows`` into the stamps, ``names``, ``positions``); ``undecodable``
    counts messages that were no JointState, or had fewer positions than names."""

    stamps: NDArray[np.int64]
    groups: list[JointStateGroup]
    undecodable: int = 0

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


@dataclass(frozen=True, eq=False)
class RobotChunk:
    """The next messages of a robot stack's bag, each kind in bag order: the wrench, the
    joint states, the transforms on /tf and on /tf_static; ``frames``: header.frame_id of
    the first wrench and joint state of the chunk."""

    wrench: WrenchArrays
    joint_states: JointStateMessages
    tf: TfTransforms
    tf_static: TfTransforms
    frames: dict[str, str] = field(default_factory=dict)
