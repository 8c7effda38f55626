"""Input validation: which samples of one push are usable, and why the others are not.

Symbols: stamps (n,) int [ns]; positions (n, 3) [m]; quaternions (n, 4) x, y, z, w;
forces (n, 3) [N]; torques (n, 3) [N m].

Rejections (counted in the caller's ``rejected``, by cause): ``<stream>_zero_stamp`` (a
stamp <= 0: never set), ``<stream>_nonfinite`` (NaN or infinite value),
``pose_zero_quaternion`` (norm below :data:`MIN_QUATERNION_NORM`). Quaternions of another
norm are normalised and counted as a ``pose_quaternion_normalised`` event when the norm
was off by more than :data:`NORM_TOLERANCE`.

Numpy only (part of the ROS-free core).
"""

from __future__ import annotations

from collections import Counter

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ['MIN_QUATERNION_NORM', 'NORM_TOLERANCE', 'checked', 'valid_poses', 'valid_wrenches']

#: A quaternion shorter than this has no direction to normalise to (an unset message is all
#: zeros); real ones are unit to ~1e-9 or off by a scale factor.
MIN_QUATERNION_NORM = 1e-6
#: |‖q‖ - 1| above this counts a normalisation event: float32 round trips stay below it.
NORM_TOLERANCE = 1e-6


def checked(
    name: str, stamps: ArrayLike, rejected: Counter, **columns: tuple[ArrayLike, int]
) -> tuple[NDArray[np.int64], list[NDArray[np.float64]], NDArray[np.bool_]]:
    """Arrays of one push (``columns``: name -> (array, width)), and which samples have a
    stamp and finite values (the others counted as ``<name>_zero_stamp``,
    ``<name>_nonfinite``)."""
    stamps = np.asarray(stamps, dtype=np.int64).reshape(-1)
    arrays = [np.asarray(a, dtype=np.float64).reshape(-1, w) for a, w in columns.values()]
    if any(a.shape[0] != stamps.shape[0] for a in arrays):
        raise ValueError(
            f'Expected stamps, {", ".join(columns)} of equal length, got '
            f'{", ".join(str(x.shape[0]) for x in [stamps, *arrays])}.'
        )
    ok = stamps > 0
    rejected[f'{name}_zero_stamp'] += int((~ok).sum())
    finite = np.all([np.isfinite(a).all(axis=1) for a in arrays], axis=0)
    rejected[f'{name}_nonfinite'] += int((ok & ~finite).sum())
    return stamps, arrays, ok & finite


def valid_poses(
    stamps: ArrayLike,
    positions: ArrayLike,
    quaternions: ArrayLike,
    rejected: Counter,
    events: Counter,
) -> tuple[int, NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """Samples received, and the usable ones: stamps, positions, unit quaternions."""
    stamps, (positions, quaternions), ok = checked(
        'pose', stamps, rejected, positions=(positions, 3), quaternions=(quaternions, 4)
    )
    norm = np.linalg.norm(np.where(np.isfinite(quaternions), quaternions, 0.0), axis=1)
    bad = norm < MIN_QUATERNION_NORM
    rejected['pose_zero_quaternion'] += int((bad & ok).sum())
    ok &= ~bad
    if ok.all():  # the common case: copies without a mask (the caller may reuse its arrays)
        events['pose_quaternion_normalised'] += int((np.abs(norm - 1.0) > NORM_TOLERANCE).sum())
        return stamps.size, stamps.copy(), positions.copy(), quaternions / norm[:, None]
    events['pose_quaternion_normalised'] += int((np.abs(norm[ok] - 1.0) > NORM_TOLERANCE).sum())
    q = quaternions[ok] / norm[ok, None]
    return stamps.size, stamps[ok], positions[ok], q


def valid_wrenches(
    stamps: ArrayLike, forces: ArrayLike, torques: ArrayLike, rejected: Counter
) -> tuple[int, NDArray[np.int64], NDArray[np.float64]]:
    """Samples received, and the usable ones: stamps, wrenches (n, 6) = [F, M]."""
    stamps, (forces, torques), ok = checked(
        'wrench', stamps, rejected, forces=(forces, 3), torques=(torques, 3)
    )
    if ok.all():  # the common case: copies without a mask (the caller may reuse its arrays)
        return stamps.size, stamps.copy(), np.concatenate([forces, torques], 1)
    return stamps.size, stamps[ok], np.concatenate([forces[ok], torques[ok]], 1)
