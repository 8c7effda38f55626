"""The work of one bag in a fleet, on a Dask worker: :func:`identify_one` reads it through
:func:`fayet_ros.pipeline.offline.bag_sums` and returns its row (:data:`BAG_FIELDS`, what
``fayet_identify`` says of it alone) and its estimator state packed in one buffer
(:class:`BagResult`); a bag that cannot be read is an error row, nothing raises."""

from __future__ import annotations

from dataclasses import dataclass, field
import functools
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fayet_ros import bag
from fayet_ros.core.estimator import Estimator
from fayet_ros.core.inertia import InertialParameters
from fayet_ros.core.uncertainty import Uncertainty
from fayet_ros.errors import one_line
from fayet_ros.pipeline.config import PipelineSettings
from fayet_ros.pipeline.estimate import PARTS
from fayet_ros.pipeline.identification import RecordingError
from fayet_ros.pipeline.offline import bag_sums
from fayet_ros.pipeline.robot_input import RobotInput

__all__ = ['BAG_FIELDS', 'SALVAGED_FIELDS', 'BagJob', 'BagResult', 'identify_one', 'error_row']


#: Fields of a bag row (JSON), in order; ``status`` ok, misfit (its fit fails) or error (not
#: read), ``error`` the reason of either; ``fit_ok`` (None: not judged) and ``identified``
#: {mass, com, inertia}: what ``fayet_identify`` says of the bag alone.
BAG_FIELDS = (
    'bag', 'payload', 'status', 'error', 'fit_ok', 'identified', 'mass', 'com', 'inertia',
    'std', 'samples', 'duration', 'rejected', 'messages', 'salvaged',
)  # fmt: skip


#: What a salvaged bag's row says (``fayet_identify --json``'s ``salvaged``), flat columns
#: ``salvaged_reason`` etc.
SALVAGED_FIELDS = ('reason', 'messages', 'bytes_skipped', 'chunks_lost')


@dataclass(frozen=True)
class BagJob:
    """One bag to identify: its ``index`` in the input, path, payload and pipeline settings
    (with the manifest's per-bag topics and wrench frame), and the robot pose source of the
    command line (``--joint-states``, ``--tf``; None: a PoseStamped topic)."""

    index: int
    path: str
    payload: str
    settings: PipelineSettings
    pose_topic: str | None = None
    wrench_topic: str | None = None
    robot: RobotInput | None = None


@functools.lru_cache(maxsize=8)
def _upper(n: int) -> NDArray[np.intp]:
    """Flat indices of the upper triangle (diagonal included) of an n x n matrix."""
    i, j = np.triu_indices(n)
    return i * n + j


# How an array travels in a packed state: whole, as its upper triangle (a symmetric square
# matrix: the folded score products), or not at all (zeros: the folded lag-1 products)
_WHOLE = 'whole'
_UPPER = 'upper'
_ZEROS = 'zeros'
_UPPER_MIN = 16  # smaller symmetric matrices travel whole


Packed = tuple[list[tuple[str, str, tuple[int, ...], str]], bytes]


@dataclass
class BagResult:
    """What a task returns: the bag's row (:data:`BAG_FIELDS`) and, for a bag that was
    read, its estimator state (:func:`fayet_ros.pipeline.offline.bag_sums`) packed in one buffer
    (:meth:`pack`, :meth:`state`; None after an error), and the bag's warnings."""

    index: int
    row: dict[str, Any]
    packed: Packed | None
    warnings: list[str] = field(default_factory=list)

    @staticmethod
    def pack(state: dict[str, NDArray]) -> Packed:
        """The numeric arrays as (key, dtype, shape, how) and their bytes end to end: one
        frame for Dask to send instead of dozens (2 ms less of the client's time per bag),
        symmetric matrices by their upper triangle and zero arrays by nothing (14 MB of
        a 10 s bag's state in 3.6 MB). Exact: :meth:`state` gives the same arrays back."""
        layout, parts = [], []
        for key, value in state.items():
            if value.dtype.kind not in 'fiu':
                continue  # the warnings travel apart
            v = np.asarray(value, order='C')
            if v.size > 1 and not v.any():
                how = _ZEROS
            elif v.ndim == 2 and v.shape[0] == v.shape[1] > _UPPER_MIN and np.array_equal(v, v.T):
                how = _UPPER
                parts.append(v.reshape(-1)[_upper(v.shape[0])].tobytes())
            else:
                how = _WHOLE
                parts.append(v.tobytes())
            layout.append((key, v.dtype.str, v.shape, how))
        return layout, b''.join(parts)

    def state(self) -> dict[str, NDArray] | None:
        """The estimator state the task packed (new, writable arrays)."""
        if self.packed is None:
            return None
        layout, buffer = self.packed
        out: dict[str, NDArray] = {}
        at = 0
        for key, dtype, shape, how in layout:
            if how == _ZEROS:
                out[key] = np.zeros(shape, dtype)
                continue
            if how == _UPPER:
                n = shape[0]
                count = n * (n + 1) // 2
                flat = np.zeros(n * n, dtype)
                flat[_upper(n)] = np.frombuffer(buffer, dtype, count, at)
                full = flat.reshape(shape)
                out[key] = full + np.triu(full, 1).T  # the lower triangle mirrors it
            else:
                count = int(np.prod(shape, dtype=np.int64))
                out[key] = np.frombuffer(buffer, dtype, count, at).reshape(shape).copy()
            at += count * np.dtype(dtype).itemsize
        return out


def as_floats(v: NDArray) -> Any:
    return np.asarray(v, dtype=np.float64).tolist()


def std_of(u: Uncertainty | None) -> dict[str, Any] | None:
    """Standard deviations of mass, com, inertia; None without enough blocks of data."""
    if u is None or not u.known:
        return None
    return {
        'mass': float(u.std_mass),
        'com': as_floats(u.std_com),
        'inertia': as_floats(u.std_inertia),
    }


def estimate_fields(p: InertialParameters | None) -> dict[str, Any]:
    if p is None:
        return {'mass': None, 'com': None, 'inertia': None}
    return {'mass': float(p.mass), 'com': as_floats(p.com), 'inertia': as_floats(p.inertia)}


def error_row(job: BagJob, reason: str) -> dict[str, Any]:
    row: dict[str, Any] = dict.fromkeys(BAG_FIELDS)
    row.update(bag=job.path, payload=job.payload, status='error', error=reason)
    return row


def _salvaged(state: dict[str, NDArray]) -> dict[str, Any] | None:
    values = state.get('salvaged')
    if values is None or not values.size:
        return None
    reason, *counts = (str(v) for v in values)
    return {
        'reason': reason,
        **{k: int(v) for k, v in zip(SALVAGED_FIELDS[1:], counts, strict=True)},
    }


def _misfit_reason(state: dict[str, NDArray]) -> str:
    """A misfit's one line: the fit against the noise and the causes it names."""
    ratio = float(state['fit_ratio'][0])
    causes = '; '.join(str(w) for w in state['fit_warnings'])
    return f'the fit is {ratio:.1f}x the noise: ' + (
        causes or 'the rigid-body model does not explain these data, and no usual cause does'
    )


def identify_one(job: BagJob) -> BagResult:
    """The Dask task of one bag (runs on a worker): the bag identified on its own (the same
    estimate and standard deviations as ``fayet_identify``) and its estimator state. A bag
    that cannot be read or identified is an error row with the reason; nothing raises."""
    try:
        state = bag_sums(
            job.path,
            job.settings,
            pose_topic=job.pose_topic,
            wrench_topic=job.wrench_topic,
            robot=job.robot,
        )
        est = Estimator(job.settings.estimator)
        est.load_arrays(state)
        p = est.parameters
        fit_ok = bool(state['fit_ok'][0]) if state['fit_ok'].size else None
        row: dict[str, Any] = {
            'bag': job.path,
            'payload': job.payload,
            'status': 'misfit' if fit_ok is False else 'ok',
            'error': _misfit_reason(state) if fit_ok is False else None,
            'fit_ok': fit_ok,
            'identified': {
                part: bool(v) for part, v in zip(PARTS, state['identified'], strict=True)
            },
            **estimate_fields(p),
            'std': std_of(est.uncertainty()),
            'samples': int(state['count']),
            'duration': float(state['duration']),
            'rejected': int(state['rejected']),
            'messages': int(np.sum(state['messages'])),
            'salvaged': _salvaged(state),
        }
    except (bag.BagError, RecordingError, OSError, ValueError) as err:
        return BagResult(job.index, error_row(job, one_line(err)), None)
    except Exception as err:  # noqa: BLE001 - a bag that breaks the reader is its own row
        return BagResult(job.index, error_row(job, f'{type(err).__name__}: {one_line(err)}'), None)
    return BagResult(job.index, row, BagResult.pack(state), [str(w) for w in state['warnings']])
