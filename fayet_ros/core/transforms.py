"""Rigid transforms on arrays, and the change of frame of a wrench.

Symbols (any leading shape ``...``; SI units):

- ``X`` (..., 4, 4): homogeneous transform ``X_a_b`` of frame b in frame a,
  ``[[R_a_b, p_a_b], [0, 1]]``: ``R_a_b`` (3, 3) turns b axes into a axes, ``p_a_b`` (3,) is
  the origin of b in a [m]; ``X_a_c = X_a_b X_b_c``
- ``rpy`` (..., 3): URDF roll, pitch, yaw [rad], fixed axes x, y, z:
  ``R = Rz(yaw) Ry(pitch) Rx(roll)``
- wrench ``(f, m)``: force [N] and moment [N m] about a frame's origin, in its axes

The wrench a sensor measures in its frame S, moved to a frame B rigidly attached to it
(``X_B_S`` fixed, ``R = R_B_S``, ``p = p_B_S``)::

    f_B = R f_S,    m_B = R m_S + p × f_B

Numpy only (part of the ROS-free core).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.core.rotations import matrix_to_quaternion, quaternion_to_matrix

__all__ = [
    'rpy_to_matrix',
    'homogeneous',
    'invert',
    'from_pose',
    'to_pose',
    'WrenchTransform',
]


def rpy_to_matrix(rpy: ArrayLike) -> NDArray[np.float64]:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` (..., 3, 3) of URDF ``rpy`` (..., 3) [rad]."""
    rpy = np.asarray(rpy, dtype=np.float64)
    cr, cp, cy = np.cos(rpy[..., 0]), np.cos(rpy[..., 1]), np.cos(rpy[..., 2])
    sr, sp, sy = np.sin(rpy[..., 0]), np.sin(rpy[..., 1]), np.sin(rpy[..., 2])
    R = np.empty(rpy.shape[:-1] + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def homogeneous(R: ArrayLike, p: ArrayLike) -> NDArray[np.float64]:
    """``[[R, p], [0, 1]]`` (..., 4, 4) from rotations (..., 3, 3) and positions (..., 3)."""
    R = np.asarray(R, dtype=np.float64)
    p = np.asarray(p, dtype=np.float64)
    shape = np.broadcast_shapes(R.shape[:-2], p.shape[:-1])
    X = np.zeros(shape + (4, 4))
    X[..., :3, :3] = R
    X[..., :3, 3] = p
    X[..., 3, 3] = 1.0
    return X


def invert(X: ArrayLike) -> NDArray[np.float64]:
    """``X^-1 = [[R^T, -R^T p], [0, 1]]`` of rigid transforms (..., 4, 4)."""
    X = np.asarray(X, dtype=np.float64)
    Rt = np.swapaxes(X[..., :3, :3], -1, -2)
    return homogeneous(Rt, -(Rt @ X[..., :3, 3, None])[..., 0])


def from_pose(positions: ArrayLike, quaternions: ArrayLike) -> NDArray[np.float64]:
    """Transforms (..., 4, 4) of positions (..., 3) and quaternions (..., 4) x, y, z, w."""
    return homogeneous(quaternion_to_matrix(quaternions), positions)


def to_pose(X: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Positions (..., 3) and unit quaternions (..., 4) x, y, z, w (w >= 0) of transforms."""
    X = np.asarray(X, dtype=np.float64)
    return X[..., :3, 3].copy(), matrix_to_quaternion(X[..., :3, :3])


@dataclass(frozen=True)
class WrenchTransform:
    """The fixed change of frame of a wrench from the sensor's frame S to the body frame B:
    ``X`` = ``X_B_S`` (4, 4), the pose of S in B (module docstring)."""

    X: NDArray[np.float64]

    @property
    def identity(self) -> bool:
        return bool(np.array_equal(self.X, np.eye(4)))

    def apply(
        self, forces: ArrayLike, torques: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(f_B, m_B)`` (n, 3) of wrenches ``(f_S, m_S)`` (n, 3) measured in S."""
        f = np.asarray(forces, dtype=np.float64)
        m = np.asarray(torques, dtype=np.float64)
        R, p = self.X[:3, :3], self.X[:3, 3]
        f_B = f @ R.T  # f_B = R f_S
        return f_B, m @ R.T + np.cross(p, f_B)  # m_B = R m_S + p × f_B

    def back(
        self, force: ArrayLike, torque: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The inverse: ``(f_S, m_S)`` of a wrench ``(f_B, m_B)`` (e.g. a sensor bias
        estimated in B, reported in the sensor's own axes)."""
        f = np.asarray(force, dtype=np.float64)
        m = np.asarray(torque, dtype=np.float64)
        R, p = self.X[:3, :3], self.X[:3, 3]
        # f_S = R^T f_B, m_S = R^T (m_B - p × f_B)
        return f @ R, (m - np.cross(p, f)) @ R
