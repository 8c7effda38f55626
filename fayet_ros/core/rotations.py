"""Rotation helpers on arrays: quaternions, rotation matrices, rotation vectors.

Symbols (any leading shape ``...``):

- ``q`` (..., 4): quaternion in x, y, z, w order (scalar last, as geometry_msgs/Quaternion);
  any norm > 0 (normalised on input), q and -q are the same rotation
- ``R`` (..., 3, 3): rotation matrix, ``R v`` maps B coordinates to W coordinates
- ``v`` (..., 3): rotation vector [rad], axis times angle; ``R = exp(v×)``

Numpy only (part of the ROS-free core).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ['quaternion_to_matrix', 'matrix_to_quaternion', 'rotation_vector_to_matrix']

#: Below this angle [rad] Rodrigues' sin(a)/a and (1 - cos(a))/a^2 are taken from their Taylor
#: series to a^2: the terms left out are below 1e-33, and the division would lose digits.
SMALL_ANGLE = 1e-8


# Quaternion and rotation helpers are written out here rather than taken from
# scipy.spatial.transform: importing scipy takes longer than a whole offline run.
def quaternion_to_matrix(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) in x, y, z, w order (normalised)."""
    qa = np.asarray(q, dtype=np.float64)
    qa = qa / np.linalg.norm(qa, axis=-1, keepdims=True)
    x, y, z, w = qa[..., 0], qa[..., 1], qa[..., 2], qa[..., 3]
    R = np.empty(qa.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_to_quaternion(R: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternions (..., 4), x, y, z, w with w >= 0, of rotation matrices (..., 3, 3)."""
    M = np.asarray(R, dtype=np.float64)
    # Shepperd's method: the largest of 4 candidate squares gives a well-conditioned division.
    d = np.stack(
        [
            1 + M[..., 0, 0] - M[..., 1, 1] - M[..., 2, 2],
            1 - M[..., 0, 0] + M[..., 1, 1] - M[..., 2, 2],
            1 - M[..., 0, 0] - M[..., 1, 1] + M[..., 2, 2],
            1 + M[..., 0, 0] + M[..., 1, 1] + M[..., 2, 2],
        ],
        axis=-1,
    )
    k = np.argmax(d, axis=-1)
    s = np.sqrt(np.maximum(np.take_along_axis(d, k[..., None], -1)[..., 0], 0.0)) * 2
    a = M[..., 2, 1] - M[..., 1, 2]
    b = M[..., 0, 2] - M[..., 2, 0]
    c = M[..., 1, 0] - M[..., 0, 1]
    xy = M[..., 0, 1] + M[..., 1, 0]
    xz = M[..., 0, 2] + M[..., 2, 0]
    yz = M[..., 1, 2] + M[..., 2, 1]
    cand = np.stack(
        [
            np.stack([s / 4, xy / s, xz / s, a / s], -1),
            np.stack([xy / s, s / 4, yz / s, b / s], -1),
            np.stack([xz / s, yz / s, s / 4, c / s], -1),
            np.stack([a / s, b / s, c / s, s / 4], -1),
        ],
        axis=-2,
    )
    q = np.take_along_axis(cand, k[..., None, None], -2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:] < 0, -q, q)


def rotation_vector_to_matrix(v: ArrayLike) -> NDArray[np.float64]:
    """Rodrigues: ``exp(v×)`` for rotation vectors (..., 3) [rad]."""
    va = np.asarray(v, dtype=np.float64)
    angle = np.linalg.norm(va, axis=-1)
    small = angle < SMALL_ANGLE
    safe = np.where(small, 1.0, angle)
    # sin(a)/a and (1 - cos(a))/a^2 with their Taylor series near 0
    A = np.where(small, 1.0 - angle**2 / 6.0, np.sin(safe) / safe)
    B = np.where(small, 0.5 - angle**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    K = np.zeros(va.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -va[..., 2], va[..., 1], -va[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = va[..., 2], -va[..., 1], va[..., 0]
    return np.eye(3) + A[..., None, None] * K + B[..., None, None] * (K @ K)
