"""The median for the preprocessing stages, without numpy.median, and how many intervals
make a stream's nominal one.

- ``median(x, axis)``: numpy.median's value, by partition (numpy.median's first call imports
  numpy.ma, 13 ms, a tenth of an offline run)
- :data:`INTERVALS_FOR_STEP`: the nominal interval of a stream is the median of the
  intervals of its first batch that has at least this many (:mod:`.poses`, :mod:`.gaps`)

Numpy only (part of the ROS-free core).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ['INTERVALS_FOR_STEP', 'median']

#: Intervals whose median is the nominal interval of a stream: enough for a median that one
#: late or missing message does not move, few enough to know it after 40 ms at 200 Hz.
INTERVALS_FOR_STEP = 8


def median(x: NDArray, axis: int = 0) -> NDArray:
    """numpy.median by partition: the same values, without numpy.median's first call, which
    imports numpy.ma (13 ms, a tenth of an offline run)."""
    x = np.asarray(x)
    n = x.shape[axis]
    if n % 2:
        return np.take(np.partition(x, n // 2, axis=axis), n // 2, axis=axis)
    p = np.partition(x, (n // 2 - 1, n // 2), axis=axis)
    return 0.5 * (np.take(p, n // 2 - 1, axis=axis) + np.take(p, n // 2, axis=axis))
