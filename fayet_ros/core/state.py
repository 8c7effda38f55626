"""The estimator's state as plain arrays (to send to another process) and as an ``.npz``
file written atomically (a reader sees the old file or the new one, never half of one): the
running sums, the uncertainty's ladder of block scores, the estimate and the force weight.

Numpy only: part of the ROS-free core.
"""

from __future__ import annotations

from collections.abc import Mapping
import contextlib
import os
import tempfile

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.ladder import Blocks
from fayet_ros.core.layout import Layout
from fayet_ros.core.sums import FayetSums
from fayet_ros.core.uncertainty import ScoreSums

__all__ = ['FORMAT', 'read', 'restore', 'to_arrays', 'write']

FORMAT = 3


def to_arrays(
    sums: FayetSums,
    ladder: list[Blocks],
    *,
    unknowns: int,
    force_weight: float,
    Z: NDArray[np.float64] | None,
) -> dict[str, NDArray]:
    """The state as plain arrays: the running sums, the scores and the block being filled at
    each block length (no data is lost for the uncertainty either), the estimate (NaN before
    a solve) and the force weight."""
    arrays: dict[str, NDArray] = {**sums.to_arrays()}
    for i, level in enumerate(ladder):
        arrays.update({f'level{i}_{k}': v for k, v in level.scores.to_arrays().items()})
        arrays.update({f'level{i}_block_{k}': v for k, v in level.current.to_arrays().items()})
    arrays.update({
        'block_lengths': np.array([level.length for level in ladder]),
        'format': np.array(FORMAT),
        'unknowns': np.array(unknowns),
        'force_weight': np.array(force_weight),
        'Z': np.full((4, 4), np.nan) if Z is None else Z,
    })  # fmt: skip
    return arrays


def write(path: str | os.PathLike[str], arrays: Mapping[str, NDArray]) -> None:
    """Write ``arrays`` to ``path`` by a temporary file in the same folder, flushed to disk,
    then renamed over ``path``."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix='.fayet_state_', suffix='.npz', dir=folder)
    try:
        with os.fdopen(fd, 'wb') as f:
            np.savez(f, **arrays)  # type: ignore[arg-type]  # numpy's stub: str keys
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def read(path: str | os.PathLike[str]) -> dict[str, NDArray]:
    """The arrays of a state file; ``ValueError`` for a missing or unreadable one."""
    try:
        with np.load(os.fspath(path), allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except FileNotFoundError:
        raise ValueError(f'no state file {os.fspath(path)!r}') from None
    except Exception as err:  # zipfile.BadZipFile, EOFError, OSError, ValueError ...
        raise ValueError(f'state file {os.fspath(path)!r} is not readable: {err}') from err


def restore(
    arrays: dict[str, NDArray],
    what: str,
    meta: Mapping[str, str],
    *,
    layout: Layout,
    block_lengths: tuple[float, ...],
) -> tuple[FayetSums, list[Blocks], NDArray[np.float64] | None, float]:
    """``(sums, ladder, Z or None, force weight)`` from the arrays of :func:`to_arrays`,
    checked against the estimator's format, ``meta``, layout and block lengths (``what``
    names the source in the ``ValueError``)."""
    if int(arrays.get('format', -1)) != FORMAT:
        raise ValueError(f'{what} format {arrays.get("format")!r}, expected {FORMAT}')
    for k, v in meta.items():
        got = str(arrays.get(f'meta_{k}', ''))
        if got != str(v):
            raise ValueError(f'{what} was made with {k}={got!r}, not {v!r}')
    if int(arrays.get('unknowns', -1)) != layout.n:
        raise ValueError(f'{what} has {arrays.get("unknowns")!r} unknowns, expected {layout.n}')
    lengths = tuple(np.asarray(arrays.get('block_lengths', [])).tolist())
    # the longest lengths first; the shorter ones may have been pruned (core/ladder.py)
    if not lengths or lengths != block_lengths[: len(lengths)]:
        raise ValueError(f'{what} has blocks of {lengths} s, expected {block_lengths}')
    try:
        sums = FayetSums.from_arrays(arrays)
        ladder = []
        for i, length in enumerate(lengths):
            mine = {k[len(f'level{i}_') :]: v for k, v in arrays.items()
                    if k.startswith(f'level{i}_')}  # fmt: skip
            block = FayetSums.from_arrays(
                {k[6:]: v for k, v in mine.items() if k.startswith('block_')}
            )
            ladder.append(Blocks(length, ScoreSums.from_arrays(mine, layout), block))
        Z = np.asarray(arrays['Z'], dtype=np.float64)
        fw = float(arrays['force_weight'])
    except KeyError as err:
        raise ValueError(f'{what} lacks {err}') from None
    if Z.shape != (4, 4) or not (np.isfinite(fw) and fw > 0):
        raise ValueError(f'{what} holds an invalid estimate or force weight')
    return sums, ladder, (None if not np.all(np.isfinite(Z)) else Z), fw
