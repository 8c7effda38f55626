"""The median without numpy.median (whose first call imports numpy.ma: a cost on every
short offline run)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ['median']


def median(x: NDArray, axis: int = 0) -> NDArray:
    """numpy.median's value, by partition."""
    x = np.asarray(x)
    n = x.shape[axis]
    if n % 2:
        return np.take(np.partition(x, n // 2, axis=axis), n // 2, axis=axis)
    # one kth (two make partition several times slower): the lower middle value is the
    # largest of those before the upper one
    p = np.partition(x, n // 2, axis=axis)
    lower = np.take(p, np.arange(n // 2), axis=axis).max(axis=axis)
    return 0.5 * (lower + np.take(p, n // 2, axis=axis))
