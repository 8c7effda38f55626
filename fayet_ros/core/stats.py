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
    p = np.partition(x, (n // 2 - 1, n // 2), axis=axis)
    return 0.5 * (np.take(p, n // 2 - 1, axis=axis) + np.take(p, n // 2, axis=axis))
