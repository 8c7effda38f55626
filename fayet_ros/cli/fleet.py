"""``fayet_fleet``: many recordings identified in parallel on Dask, merged per payload.

Each bag is one Dask task (:func:`identify_one`, on a worker) that reads it through
:func:`fayet_ros.pipeline.offline.bag_sums` and returns the bag's own estimate and its estimator
state as plain arrays (running sums, block scores, counters; never the samples). The client
(:func:`identify_fleet`) merges the states of the bags of each payload with
:meth:`fayet_ros.core.estimator.Estimator.merge` and solves once per payload: the sums add, so ten
10 s recordings merged are as good as one of 100 s, and no process holds more than the bag it
reads.

Words used here:

- payload: a group of bags of one body (a manifest's ``payload`` column; without a manifest
  each bag is its own payload).
- bag index: the bag's place in the input (command-line paths first, folders in sorted
  order, then the manifest's rows). The bags of a payload are merged in the order of their
  index, whatever the order their tasks finish in, so a payload's estimate is bit-for-bit
  the same from run to run and with any number of workers (given the same bags' sums: on
  the same kind of machine and numpy), and equals a serial merge in one process.
- window: at most this many bags are submitted and not yet merged, so the client's memory
  does not grow with the number of bags (tasks are submitted payload by payload, and a
  payload's accumulator is solved and dropped as soon as its last bag is merged).
- misfit: a bag whose fit fails (the rigid-body model does not explain its data: a wrong
  frame, sign, gravity...; ``fayet_identify`` would exit 3). Its row says so, with the
  reason, and it stays out of its payload's merge unless ``merge_misfits``: one wrong bag
  would pull every good one of its payload off. A bag that fits but whose mass or COM is not
  identified on its own (too short, too little excitation) is merged: its sums are right,
  and adding them is how a payload gets identified.
- faults: a bag that cannot be read is an error row with a one-line reason and the rest go
  on; a worker that dies has its tasks run again elsewhere (Dask's own rescheduling, up to
  ``distributed.scheduler.allowed-failures`` times, 3 by default; then an error row); Ctrl-C
  cancels the tasks, closes the cluster and writes nothing.

The output: one row per bag and one per payload (:data:`BAG_FIELDS`, :data:`PAYLOAD_FIELDS`)
as JSON ``{"bags": [...], "payloads": [...]}``, CSV or Parquet tables (``NAME-bags`` and
``NAME-payloads``, columns :func:`flat_columns`), or a table on stdout. dask, pyarrow and
tqdm are imported here only, and only when used: nothing else in the package needs them.
"""

from __future__ import annotations

import argparse
from collections import deque
from collections.abc import Callable, Iterator, Sequence
import contextlib
import csv
from dataclasses import dataclass, field
import functools
import json
import logging
import math
import os
from pathlib import Path
import signal
import sys
import time
from typing import TYPE_CHECKING, Any
import uuid

import numpy as np
from numpy.typing import NDArray

from fayet_ros import bag
from fayet_ros.cli.identify import (
    EXIT_ERROR,
    EXIT_OK,
    CliError,
    UsageError,
    _Parser,
    add_pipeline_options,
    pipeline_settings,
    robot_input,
    usage_error,
)
from fayet_ros.core.estimator import Estimator
from fayet_ros.core.inertia import InertialParameters
from fayet_ros.core.uncertainty import Uncertainty
from fayet_ros.errors import one_line
from fayet_ros.pipeline.config import PipelineSettings
from fayet_ros.pipeline.estimate import PARTS
from fayet_ros.pipeline.identification import RecordingError
from fayet_ros.pipeline.offline import bag_sums
from fayet_ros.pipeline.robot_input import RobotInput

if TYPE_CHECKING:  # imported when a fleet runs, not when a worker unpickles a task
    from distributed import Client

__all__ = [
    'BAG_FIELDS',
    'PAYLOAD_FIELDS',
    'FleetError',
    'BagJob',
    'BagResult',
    'FleetResult',
    'find_bags',
    'read_manifest',
    'jobs_of',
    'identify_one',
    'identify_fleet',
    'local_client',
    'payload_row',
    'flat_columns',
    'flat_row',
    'write_output',
    'fleet_table',
    'fleet_parser',
    'main',
]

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
#: Fields of a payload row (JSON), in order; ``bags``: how many were merged, ``failed``: how
#: many could not be read; ``merged``, ``left_out`` (the misfits not merged): the bags' paths;
#: ``identified``: what the merged data determine.
PAYLOAD_FIELDS = (
    'payload', 'status', 'error', 'bags', 'failed', 'merged', 'left_out', 'identified', 'mass',
    'com', 'inertia', 'pseudo_inertia', 'std', 'samples', 'duration', 'rejected',
)  # fmt: skip
#: The manifest's columns: required, then optional (per-bag pipeline options).
MANIFEST_REQUIRED = ('bag', 'payload')
MANIFEST_OPTIONAL = ('pose_topic', 'wrench_topic', 'wrench_frame')
OUTPUT_SUFFIXES = ('.json', '.csv', '.parquet')
# Exceptions a task raises are run again this many times (a worker's death is counted
# apart, by the scheduler's allowed-failures)
TASK_RETRIES = 1
# Seconds to reach a tcp:// scheduler, and for its first worker to be there
CONNECT_TIMEOUT = 10.0
WORKER_TIMEOUT = 60.0


class FleetError(Exception):
    """The cluster failed the run (not a bag): nothing is written."""


# ---------------------------------------------------------------------- the work of a bag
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
_WHOLE, _UPPER, _ZEROS = 'whole', 'upper', 'zeros'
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


def _floats(v: NDArray) -> Any:
    return np.asarray(v, dtype=np.float64).tolist()


def _std(u: Uncertainty | None) -> dict[str, Any] | None:
    """Standard deviations of mass, com, inertia; None without enough blocks of data."""
    if u is None or not u.known:
        return None
    return {
        'mass': float(u.std_mass),
        'com': _floats(u.std_com),
        'inertia': _floats(u.std_inertia),
    }


def _estimate_fields(p: InertialParameters | None) -> dict[str, Any]:
    if p is None:
        return {'mass': None, 'com': None, 'inertia': None}
    return {'mass': float(p.mass), 'com': _floats(p.com), 'inertia': _floats(p.inertia)}


def _error_row(job: BagJob, reason: str) -> dict[str, Any]:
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
            **_estimate_fields(p),
            'std': _std(est.uncertainty()),
            'samples': int(state['count']),
            'duration': float(state['duration']),
            'rejected': int(state['rejected']),
            'messages': int(np.sum(state['messages'])),
            'salvaged': _salvaged(state),
        }
    except (bag.BagError, RecordingError, OSError, ValueError) as err:
        return BagResult(job.index, _error_row(job, one_line(err)), None)
    except Exception as err:  # noqa: BLE001 - a bag that breaks the reader is its own row
        return BagResult(
            job.index, _error_row(job, f'{type(err).__name__}: {one_line(err)}'), None
        )
    return BagResult(job.index, row, BagResult.pack(state), [str(w) for w in state['warnings']])


# ---------------------------------------------------------------------- a payload's merge
class _Payload:
    """The running merge of one payload's bags (in bag-index order)."""

    def __init__(self, name: str, indices: Sequence[int], merge_misfits: bool) -> None:
        self.name = name
        self.todo = deque(sorted(indices))
        self.merge_misfits = merge_misfits
        self.estimator: Estimator | None = None
        self.failed = 0
        self.merged: list[str] = []
        self.left_out: list[str] = []  # the misfits not merged
        self.rejected = 0
        self.error: str | None = None

    def add(self, job: BagJob, result: BagResult) -> None:
        if result.row['status'] == 'misfit' and not self.merge_misfits:
            self.left_out.append(job.path)
            result.packed = None
            return
        state = result.state()
        if state is None:
            self.failed += 1
            return
        est = Estimator(job.settings.estimator)
        est.load_arrays(state)
        result.packed = None  # merged: the arrays are not needed any more
        if self.estimator is None:
            self.estimator = Estimator(job.settings.estimator)
        try:
            self.estimator.merge(est)
        except ValueError as err:
            self.error = self.error or f'cannot merge {job.path}: {one_line(err)}'
            return
        self.merged.append(job.path)
        self.rejected += int(result.row['rejected'])


def payload_row(
    name: str,
    estimator: Estimator | None,
    *,
    merged: Sequence[str],
    failed: int,
    left_out: Sequence[str] = (),
    rejected: int = 0,
) -> dict[str, Any]:
    """A payload's row (:data:`PAYLOAD_FIELDS`): ``estimator`` holds the merged sums of the
    bags ``merged``; it is solved here (cold: the estimate depends on the sums alone).
    ``failed``: bags not read; ``left_out``: misfits not merged. Status ``error`` when no bag
    was merged or the merged data give no estimate."""
    row: dict[str, Any] = dict.fromkeys(PAYLOAD_FIELDS)
    row.update(
        payload=name,
        status='error',
        bags=len(merged),
        failed=failed,
        merged=list(merged),
        left_out=list(left_out),
        identified=dict.fromkeys(PARTS, False),
        rejected=rejected,
    )
    if estimator is None or not merged:
        why = [f'{failed} not readable'] if failed else []
        if left_out:
            why.append(f'{len(left_out)} misfits left out (--merge-misfits merges them)')
        row['error'] = 'no bag merged: ' + ', '.join(why)
        return row
    estimator.solve()
    p = estimator.parameters
    sums = estimator.sums
    row.update(samples=int(sums.count), duration=float(sums.duration))
    if p is None or estimator.H is None:
        row['error'] = 'the merged data give no estimate with a positive mass'
        return row
    u = estimator.uncertainty()
    row.update(
        status='ok',
        identified={
            part: bool(u is not None and u.known and u.identified[part]) for part in PARTS
        },
        **_estimate_fields(p),
        pseudo_inertia=_floats(estimator.H),
        std=_std(u),
    )
    return row


@dataclass
class FleetResult:
    """Rows of every bag (in bag-index order) and of every payload (in order of first
    appearance); ``seconds``: wall time of :func:`identify_fleet`; ``workers``: Dask threads
    when it started; ``warnings``: lines for the user, each naming its bag."""

    bags: list[dict[str, Any]]
    payloads: list[dict[str, Any]]
    seconds: float
    workers: int
    warnings: list[str] = field(default_factory=list)

    @property
    def ok(self) -> int:
        return sum(row['status'] == 'ok' for row in self.bags)

    @property
    def misfits(self) -> int:
        return sum(row['status'] == 'misfit' for row in self.bags)

    @property
    def messages(self) -> int:
        return sum(row['messages'] or 0 for row in self.bags)


def _outcome(future: Any, job: BagJob) -> BagResult:
    """A finished future as a BagResult (a task that failed or was lost: an error row)."""
    if future.status == 'finished':
        try:
            result = future.result()
        except Exception as err:  # noqa: BLE001 - e.g. a result that does not deserialize
            result = err
        if isinstance(result, BagResult):
            return result
        reason = f'the task returned {type(result).__name__}, not a BagResult'
    elif future.status == 'error':
        exc = future.exception()
        # KilledWorker: the workers running it died allowed-failures + 1 times
        reason = f'{type(exc).__name__}: {one_line(exc)}'
    else:  # cancelled, lost: not by the bag, nor by us (we cancel only when we stop)
        raise FleetError(f'the Dask cluster lost the task of {job.path} ({future.status})')
    return BagResult(job.index, _error_row(job, reason), None)


def identify_fleet(
    jobs: Sequence[BagJob],
    client: Client,
    *,
    window: int | None = None,
    progress: Callable[[BagResult], None] | None = None,
    merge_misfits: bool = False,
) -> FleetResult:
    """Identify every bag of ``jobs`` (indices 0..n-1 in input order) as a Dask task on
    ``client``'s cluster and merge them per payload (the misfits too with ``merge_misfits``;
    without, they are left out and each says so in ``warnings``).

    Tasks are submitted payload by payload (payloads in order of first appearance); at most
    ``window`` (default: 2 per Dask thread, at least 4) are submitted and not yet merged. A
    payload's bags are merged in bag-index order, whatever the order their tasks finish in:
    the result is the same from run to run, bit for bit (given the same bags' sums), and
    equals the same states merged serially in one process. ``progress(result)`` is called
    as each task finishes. A task the cluster loses (not a bag's fault) is a
    :class:`FleetError`; on KeyboardInterrupt or any error the pending tasks are cancelled
    before it propagates."""
    from distributed import as_completed

    if sorted(j.index for j in jobs) != list(range(len(jobs))):
        raise ValueError('Expected jobs with the indices 0 .. n-1, each once.')
    started = time.perf_counter()
    threads = sum(client.nthreads().values())
    if window is None:
        window = max(2 * threads, 4)
    elif window < 1:
        raise ValueError(f'Expected window >= 1, got {window}.')
    by_index = {j.index: j for j in jobs}
    first: dict[str, int] = {}
    members: dict[str, list[int]] = {}
    for j in sorted(jobs, key=lambda j: j.index):
        first.setdefault(j.payload, len(first))
        members.setdefault(j.payload, []).append(j.index)
    queue = deque(sorted(jobs, key=lambda j: (first[j.payload], j.index)))
    groups = {name: _Payload(name, idx, merge_misfits) for name, idx in members.items()}
    bag_rows: list[dict[str, Any] | None] = [None] * len(jobs)
    payload_rows: dict[str, dict[str, Any]] = {}
    arrived: dict[int, BagResult] = {}  # finished, waiting for an earlier bag of its payload
    running: dict[Any, BagJob] = {}
    warnings: list[str] = []
    token = uuid.uuid4().hex[:12]
    unmerged = 0
    done = as_completed(loop=client.loop)

    def submit() -> None:
        nonlocal unmerged
        job = queue.popleft()
        future = client.submit(
            identify_one, job, key=f'fayet-bag-{token}-{job.index}', retries=TASK_RETRIES
        )
        running[future] = job
        done.add(future)
        unmerged += 1

    def merge_ready(name: str) -> None:
        nonlocal unmerged
        group = groups[name]
        while group.todo and group.todo[0] in arrived:
            index = group.todo.popleft()
            result = arrived.pop(index)
            bag_rows[index] = result.row
            warnings.extend(f'{result.row["bag"]}: {w}' for w in result.warnings)
            if result.row['status'] == 'misfit':
                fate = 'merged all the same' if merge_misfits else f'left out of {name}'
                warnings.append(f'{result.row["bag"]}: misfit ({fate}): {result.row["error"]}')
            group.add(by_index[index], result)
            unmerged -= 1
        if not group.todo:
            # a payload whose bags do not merge (other unknowns) has no estimate
            payload_rows[name] = payload_row(
                name,
                None if group.error else group.estimator,
                merged=group.merged,
                failed=group.failed,
                left_out=group.left_out,
                rejected=group.rejected,
            )
            if group.error:
                payload_rows[name]['error'] = group.error
            del groups[name]  # the accumulator goes: memory does not grow with the payloads

    try:
        while queue and unmerged < window:
            submit()
        for future in done:
            job = running.pop(future)
            result = _outcome(future, job)
            future.release()  # the worker may drop the result now
            arrived[job.index] = result
            if progress is not None:
                progress(result)
            merge_ready(job.payload)
            while queue and unmerged < window:
                submit()
    except BaseException:
        if running:
            with contextlib.suppress(Exception):
                client.cancel(list(running))
        raise
    missing = [i for i, row in enumerate(bag_rows) if row is None]
    if missing or groups:  # every task finished, so every payload closed: a bug otherwise
        raise RuntimeError(f'bags {missing} were never merged')
    return FleetResult(
        [row for row in bag_rows if row is not None],
        [payload_rows[name] for name in first],
        time.perf_counter() - started,
        threads,
        warnings,
    )


# ---------------------------------------------------------------------- input
def _is_bag(path: Path) -> bool:
    if path.is_dir():
        # a rosbag2 folder; a folder of storage files without metadata is a (damaged) bag too
        return (path / 'metadata.yaml').is_file() or any(
            p.suffix in ('.mcap', '.db3') for p in path.iterdir() if p.is_file()
        )
    return path.suffix in ('.mcap', '.db3')


def find_bags(path: str) -> list[str]:
    """The bags at ``path``: the bag itself (a rosbag2 folder, a bare .mcap or .db3 file),
    or those found below a folder (sorted, recursively; a bag's own folder is not searched).
    Raises CliError when there is no such path or no bag below it."""
    root = Path(path)
    if not root.exists():
        raise CliError(f'no such bag or folder: {path!r}')
    if _is_bag(root):
        return [path]
    if not root.is_dir():
        raise CliError(f'{path!r} is not a bag (a rosbag2 folder, .mcap or .db3) nor a folder')
    found: list[str] = []

    def walk(folder: Path) -> None:
        for child in sorted(folder.iterdir()):
            if _is_bag(child):
                found.append(str(child))
            elif child.is_dir():
                walk(child)

    walk(root)
    if not found:
        raise CliError(f'no bags in {path!r} (rosbag2 folders, .mcap or .db3 files)')
    return found


@dataclass(frozen=True)
class ManifestRow:
    """One row of a manifest: the bag (relative paths from the manifest's folder), its
    payload and the optional per-bag options ('' = the command line's)."""

    bag: str
    payload: str
    line: int
    pose_topic: str = ''
    wrench_topic: str = ''
    wrench_frame: str = ''


def read_manifest(path: str) -> list[ManifestRow]:
    """The rows of a manifest CSV with the columns ``bag,payload`` and optionally
    ``pose_topic``, ``wrench_topic``, ``wrench_frame`` (body|world). Raises CliError (with
    the line) for a missing file, a wrong header, an empty bag or payload, a bad frame."""
    try:
        with open(path, newline='', encoding='utf-8-sig') as f:
            reader = csv.DictReader(f)
            header = [h.strip() for h in reader.fieldnames or []]
            missing = [c for c in MANIFEST_REQUIRED if c not in header]
            unknown = [c for c in header if c not in MANIFEST_REQUIRED + MANIFEST_OPTIONAL]
            if missing or unknown:
                raise CliError(
                    f'manifest {path}: expected the columns bag,payload (and optionally '
                    f'{",".join(MANIFEST_OPTIONAL)}), got {",".join(header) or "no header"}'
                )
            reader.fieldnames = header
            records = [(reader.line_num, rec) for rec in reader]
    except OSError as err:
        raise CliError(f'cannot read manifest {path}: {err.strerror or err}') from None
    except (csv.Error, UnicodeDecodeError) as err:
        raise CliError(f'manifest {path} is not a readable CSV: {one_line(err)}') from None
    folder = Path(path).resolve().parent
    rows = []
    for line, rec in records:
        values = {k: (v or '').strip() for k, v in rec.items() if k is not None}
        if None in rec:
            raise CliError(f'manifest {path}, line {line}: more fields than columns')
        if not any(values.values()):
            continue  # a blank line
        for column in MANIFEST_REQUIRED:
            if not values.get(column):
                raise CliError(f'manifest {path}, line {line}: empty {column}')
        frame = values.get('wrench_frame', '')
        if frame not in ('', 'body', 'world'):
            raise CliError(
                f'manifest {path}, line {line}: wrench_frame must be body or world, got {frame!r}'
            )
        bag_path = Path(values['bag'])
        rows.append(
            ManifestRow(
                str(bag_path if bag_path.is_absolute() else folder / bag_path),
                values['payload'],
                line,
                values.get('pose_topic', ''),
                values.get('wrench_topic', ''),
                frame,
            )
        )
    if not rows:
        raise CliError(f'manifest {path} lists no bags')
    return rows


def jobs_of(args: argparse.Namespace) -> list[BagJob]:
    """The bags of the command line (each its own payload), then the manifest's rows."""
    settings: dict[str, PipelineSettings] = {}

    def settings_for(frame: str, where: str) -> PipelineSettings:
        # the options of fayet_identify, with the manifest's wrench frame for this bag
        chosen = frame or args.wrench_frame
        if chosen not in settings:
            try:
                settings[chosen] = pipeline_settings(
                    argparse.Namespace(**{**vars(args), 'wrench_frame': chosen})
                )
            except UsageError as err:
                if not frame:
                    raise
                # the manifest's frame against the options: the manifest's content is wrong
                raise CliError(f'{where}: wrench_frame {frame}: {err}') from None
        return settings[chosen]

    jobs: list[BagJob] = []
    seen: dict[str, str] = {}
    robot = robot_input(args)

    def add(path: str, payload: str, where: str, row: ManifestRow | None = None) -> None:
        real = os.path.realpath(path)
        if real in seen:
            raise CliError(f'bag {path} is listed twice ({seen[real]} and {where})')
        seen[real] = where
        if robot is not None and row is not None and row.pose_topic:
            raise CliError(f'{where}: a pose_topic, and --joint-states or --tf: choose one')
        jobs.append(
            BagJob(
                len(jobs),
                path,
                payload,
                settings_for(row.wrench_frame if row else '', where),
                (row.pose_topic if row else '') or args.pose_topic,
                (row.wrench_topic if row else '') or args.wrench_topic,
                robot,
            )
        )

    for given in args.bags:
        for path in find_bags(given):
            add(path, path, f'argument {given}')
    if args.manifest:
        for row in read_manifest(args.manifest):
            add(row.bag, row.payload, f'{args.manifest} line {row.line}', row)
    return jobs


# ---------------------------------------------------------------------- output
_AXES = 'xyz'
_IU3 = [(i, j) for i in range(3) for j in range(i, 3)]
_IU4 = [(i, j) for i in range(4) for j in range(i, 4)]


def flat_columns(kind: str) -> list[tuple[str, str]]:
    """(name, type) of the columns of the CSV and Parquet tables of ``kind`` 'bags' or
    'payloads': vectors and matrices in one column per entry (``com_x``, ``ixy`` for the
    inertia about the COM, ``h14`` for the pseudo-inertia H, upper triangles), ``std_*``
    and ``identified_*`` likewise; types 'str', 'float', 'int', 'bool' and 'list' (of bag
    paths: a list of strings in Parquet, a JSON list in CSV)."""
    fields_ = BAG_FIELDS if kind == 'bags' else PAYLOAD_FIELDS
    types = {
        'samples': 'int', 'rejected': 'int', 'messages': 'int', 'bags': 'int', 'failed': 'int',
        'bag': 'str', 'payload': 'str', 'status': 'str', 'error': 'str', 'fit_ok': 'bool',
        'merged': 'list', 'left_out': 'list',
    }  # fmt: skip
    cols: list[tuple[str, str]] = []
    for name in fields_:
        if name == 'identified':
            cols += [(f'identified_{part}', 'bool') for part in PARTS]
        elif name == 'com':
            cols += [(f'com_{a}', 'float') for a in _AXES]
        elif name == 'inertia':
            cols += [(f'i{_AXES[i]}{_AXES[j]}', 'float') for i, j in _IU3]
        elif name == 'pseudo_inertia':
            cols += [(f'h{i + 1}{j + 1}', 'float') for i, j in _IU4]
        elif name == 'salvaged':
            cols += [(f'salvaged_{k}', 'str' if k == 'reason' else 'int') for k in SALVAGED_FIELDS]
        elif name == 'std':
            cols += [('std_mass', 'float')]
            cols += [(f'std_com_{a}', 'float') for a in _AXES]
            cols += [(f'std_i{_AXES[i]}{_AXES[j]}', 'float') for i, j in _IU3]
        else:
            cols.append((name, types.get(name, 'float')))
    return cols


def flat_row(row: dict[str, Any]) -> dict[str, Any]:
    """A row with one value per column of :func:`flat_columns` (None where unknown)."""
    out: dict[str, Any] = {}
    for name, value in row.items():
        if name == 'identified':
            out.update({f'identified_{part}': (value or {}).get(part) for part in PARTS})
        elif name == 'com':
            out.update({f'com_{a}': value and value[k] for k, a in enumerate(_AXES)})
        elif name == 'inertia':
            out.update({f'i{_AXES[i]}{_AXES[j]}': value and value[i][j] for i, j in _IU3})
        elif name == 'pseudo_inertia':
            out.update({f'h{i + 1}{j + 1}': value and value[i][j] for i, j in _IU4})
        elif name == 'salvaged':
            out.update({f'salvaged_{k}': (value or {}).get(k) for k in SALVAGED_FIELDS})
        elif name == 'std':
            std = value or {}
            com, inertia = std.get('com'), std.get('inertia')
            out['std_mass'] = std.get('mass')
            out.update({f'std_com_{a}': com and com[k] for k, a in enumerate(_AXES)})
            out.update({f'std_i{_AXES[i]}{_AXES[j]}': inertia and inertia[i][j] for i, j in _IU3})
        else:
            out[name] = value
    return out


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    return value


def output_paths(out: str) -> list[str]:
    """The files ``--out`` writes: itself for .json, ``NAME-bags`` and ``NAME-payloads``
    with its suffix for .csv and .parquet."""
    stem, suffix = os.path.splitext(out)
    if suffix == '.json':
        return [out]
    return [f'{stem}-bags{suffix}', f'{stem}-payloads{suffix}']


def _write_csv(path: str, kind: str, rows: list[dict[str, Any]]) -> None:
    names = [name for name, _ in flat_columns(kind)]
    with open(path, 'w', newline='', encoding='utf-8') as f:
        writer = csv.DictWriter(f, fieldnames=names)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _csv_cell(v) for k, v in flat_row(row).items()})


def _csv_cell(value: Any) -> Any:
    if value is None:
        return ''
    return json.dumps(value) if isinstance(value, list) else value


def _write_parquet(path: str, kind: str, rows: list[dict[str, Any]]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrow = {
        'str': pa.string(), 'float': pa.float64(), 'int': pa.int64(), 'bool': pa.bool_(),
        'list': pa.list_(pa.string()),
    }  # fmt: skip
    schema = pa.schema([(name, arrow[t]) for name, t in flat_columns(kind)])
    flat = [flat_row(row) for row in rows]
    table = pa.Table.from_pylist(flat, schema=schema)
    pq.write_table(table, path)


def write_output(out: str, result: FleetResult) -> list[str]:
    """Write the rows to ``out`` (.json, .csv or .parquet; :func:`output_paths`) whole or not
    at all: each file is written beside its place and renamed over it once all are written.
    Returns the paths written."""
    suffix = os.path.splitext(out)[1]
    if suffix not in OUTPUT_SUFFIXES:
        raise CliError(f'--out must end in {", ".join(OUTPUT_SUFFIXES)}, got {out!r}')
    paths = output_paths(out)
    temps = [f'{os.path.dirname(os.path.abspath(p))}/.{os.path.basename(p)}.part' for p in paths]
    try:
        if suffix == '.json':
            doc = _json_safe({'bags': result.bags, 'payloads': result.payloads})
            with open(temps[0], 'w', encoding='utf-8') as f:
                json.dump(doc, f, indent=1, allow_nan=False)
                f.write('\n')
        else:
            write = _write_csv if suffix == '.csv' else _write_parquet
            write(temps[0], 'bags', result.bags)
            write(temps[1], 'payloads', result.payloads)
        for tmp, path in zip(temps, paths, strict=True):
            os.replace(tmp, path)
    finally:
        for tmp in temps:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
    return paths


def _cell(value: Any, fmt: str) -> str:
    return '-'.rjust(len(format(0, fmt))) if value is None else format(value, fmt)


def _vec(v: Sequence[float] | None, scale: float, digits: int) -> str:
    return '-' if v is None else '[' + ', '.join(f'{scale * x:+.{digits}f}' for x in v) + ']'


def _moments(inertia: list[list[float]] | None) -> list[float] | None:
    return None if inertia is None else np.linalg.eigvalsh(np.array(inertia)).tolist()


def _salvage_note(row: dict[str, Any]) -> str:
    s = row.get('salvaged')
    return f'salvaged ({s["reason"]}): {s["messages"]} messages read' if s else ''


def fleet_table(result: FleetResult) -> str:
    """The table ``fayet_fleet`` prints without ``--out``: payloads, then bags."""
    n_err = len(result.bags) - result.ok - result.misfits
    lines = [
        f'{len(result.bags)} bags ({result.ok} ok, {result.misfits} misfits, {n_err} errors), '
        f'{len(result.payloads)} payloads',
        '',
        f'{"payload":24s} {"bags":>5s} {"samples":>8s} {"mass [kg]":>10s} {"± std":>9s} '
        f'{"com [mm]":>28s} {"principal moments [kg m2]":>32s}',
    ]
    for row in result.payloads:
        std = row['std'] or {}
        lines.append(
            f'{row["payload"]:24s} {row["bags"]:5d} {_cell(row["samples"], "8d")} '
            f'{_cell(row["mass"], "10.5f")} {_cell(std.get("mass"), "9.1e")} '
            f'{_vec(row["com"], 1e3, 3):>28s} {_vec(_moments(row["inertia"]), 1.0, 6):>32s}'
            + (f'  {row["status"]}: {row["error"]}' if row['error'] else '')
            + (f'  left out: {", ".join(row["left_out"])}' if row['left_out'] else '')
        )
    lines += [
        '',
        f'{"bag":40s} {"status":6s} {"mass [kg]":>10s} {"samples":>8s} {"duration [s]":>12s} '
        f'{"rejected":>8s}  error',
    ]
    for row in result.bags:
        lines.append(
            f'{row["bag"]:40s} {row["status"]:6s} {_cell(row["mass"], "10.5f")} '
            f'{_cell(row["samples"], "8d")} {_cell(row["duration"], "12.2f")} '
            f'{_cell(row["rejected"], "8d")}  {row["error"] or _salvage_note(row)}'.rstrip()
        )
    return '\n'.join(lines)


# ---------------------------------------------------------------------- command line
def _scheduler(value: str) -> str:
    if value == 'local':
        return value
    host, _, port = value.removeprefix('tcp://').rpartition(':')
    if not value.startswith('tcp://') or not host or not port.isdigit():
        raise argparse.ArgumentTypeError(f"expected 'local' or tcp://HOST:PORT, got {value!r}")
    return value


def _positive(value: str) -> int:
    try:
        n = int(value)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f'expected a whole number >= 1, got {value!r}')
    return n


def fleet_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog='fayet_fleet',
        description='Identify many rosbag2 recordings in parallel on a Dask cluster and merge '
        'the recordings of each payload (their running sums add): one row per bag and one '
        'per payload.',
    )
    p.add_argument('bags', nargs='*', metavar='BAG_OR_DIR', help='bags, or folders of bags')
    p.add_argument(
        '--manifest',
        metavar='FILE.csv',
        help='CSV with columns bag,payload (optional: pose_topic, wrench_topic, wrench_frame); '
        'without one each bag is its own payload',
    )
    p.add_argument(
        '--scheduler',
        type=_scheduler,
        default='local',
        help='local (default): a local cluster of --jobs worker processes on 127.0.0.1; or '
        'tcp://HOST:PORT of a running scheduler (dask scheduler / dask worker)',
    )
    p.add_argument(
        '--jobs',
        type=_positive,
        help='worker processes of the local cluster (default: the cores)',
    )
    p.add_argument(
        '--out',
        metavar='FILE',
        help='FILE.json, or FILE.csv / FILE.parquet (two tables: FILE-bags, FILE-payloads); '
        'default: a table on stdout',
    )
    p.add_argument(
        '--progress',
        choices=('auto', 'always', 'never'),
        default='auto',
        help='progress bar over bags on stderr (auto: when stderr is a terminal)',
    )
    p.add_argument(
        '--merge-misfits',
        action='store_true',
        help='merge the bags whose fit fails (status misfit) into their payloads too (by '
        'default they are left out: one wrong bag pulls the good ones off)',
    )
    add_pipeline_options(p)
    p.epilog = (
        'bag status: ok; misfit (its fit fails: left out of its payload unless '
        '--merge-misfits); error (not read). exit status: 0 while a bag is merged; 1 an '
        'error, or no bag to merge; 2 a usage error'
    )
    return p


def _ignore_sigint_in_children() -> Callable[[], None]:
    """SIGINT ignored until the returned function is called: the processes started meanwhile
    (the local workers) ignore it for good, since an ignored signal stays ignored across
    exec. A Ctrl-C reaches the whole process group; only this process should act on it (by
    closing the cluster), not the workers (each would print a KeyboardInterrupt traceback).
    The price: a Ctrl-C pressed while the workers start (about a second) is lost. (A worker
    that its nanny restarts after a crash starts later, without this: a Ctrl-C interrupts
    it too, with a traceback; the result is the same, nothing is written.)"""
    handler = signal.signal(signal.SIGINT, signal.SIG_IGN)

    def restore() -> None:
        signal.signal(signal.SIGINT, handler)

    return restore


@contextlib.contextmanager
def local_client(workers: int) -> Iterator[Client]:
    """A Dask client of a new local cluster: ``workers`` processes of one thread each, every
    socket on 127.0.0.1 (free ports), no dashboard; closed on exit."""
    import dask
    from distributed import Client, LocalCluster

    restore = _ignore_sigint_in_children()
    try:
        # Dask starts its workers with MALLOC_TRIM_THRESHOLD_=65536, which makes glibc hand
        # back every freed block of the score products (2.4 MB each) to the system: 85
        # instead of 55 ms per 10 s bag here. The fleet's tasks hold little memory.
        with dask.config.set({'distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_': None}):
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host='127.0.0.1',
                dashboard_address=None,
                # its HTTP server (health, metrics) on a free port of 127.0.0.1, not 8787
                scheduler_kwargs={'dashboard_address': '127.0.0.1:0'},
                silence_logs=logging.ERROR,
            )
    except BaseException:
        restore()
        raise
    with cluster:
        restore()
        with Client(cluster, set_as_default=False, direct_to_workers=True) as client:
            yield client


@contextlib.contextmanager
def _client(scheduler: str, jobs: int | None) -> Iterator[Client]:
    """A Dask client: of a new local cluster (:func:`local_client`, ``jobs`` workers,
    default the cores), or of the scheduler at a tcp:// address with at least one worker."""
    if scheduler == 'local':
        with local_client(jobs or os.cpu_count() or 1) as client:
            yield client
        return
    from distributed import Client

    try:
        client = Client(scheduler, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except (OSError, TimeoutError) as err:
        raise CliError(
            f'cannot reach the Dask scheduler at {scheduler}: {one_line(err)}'
        ) from None
    with client:
        try:
            client.wait_for_workers(1, timeout=WORKER_TIMEOUT)
        except TimeoutError:
            raise CliError(f'no Dask worker at {scheduler} after {WORKER_TIMEOUT:g} s') from None
        yield client


class _Bar:
    """tqdm over bags on stderr, or nothing."""

    def __init__(self, total: int, show: bool) -> None:
        self.bar = None
        if show:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit='bag', desc='bags', file=sys.stderr)

    def __call__(self, result: BagResult) -> None:
        if self.bar is not None:
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def main(argv: Sequence[str] | None = None) -> int:
    parser = fleet_parser()
    args = parser.parse_args(argv)
    if not args.bags and not args.manifest:
        parser.error('expected bags, folders of bags, or --manifest FILE.csv')
    if args.out and os.path.splitext(args.out)[1] not in OUTPUT_SUFFIXES:
        parser.error(f'--out must end in {", ".join(OUTPUT_SUFFIXES)}, got {args.out!r}')
    bar: _Bar | None = None
    try:
        if args.out:
            folder = os.path.dirname(os.path.abspath(args.out))
            if not os.path.isdir(folder):
                raise CliError(f'no folder {folder} for --out')
        if args.out and args.out.endswith('.parquet'):
            import pyarrow  # noqa: F401 - missing: said now (fayet_ros.console), not after the run
        jobs = jobs_of(args)
        if args.jobs and args.scheduler != 'local':
            sys.stderr.write('warning: --jobs applies to the local cluster; ignored\n')
        show = args.progress == 'always' or (args.progress == 'auto' and sys.stderr.isatty())
        logging.getLogger('distributed').setLevel(logging.ERROR)  # errors: our rows say them
        with _client(args.scheduler, args.jobs) as client:
            bar = _Bar(len(jobs), show)
            result = identify_fleet(jobs, client, progress=bar, merge_misfits=args.merge_misfits)
            bar.close()
        for warning in result.warnings:
            sys.stderr.write(f'warning: {warning}\n')
        if show:
            sys.stderr.write(
                f'{len(result.bags)} bags ({result.ok} ok, {result.misfits} misfits), '
                f'{len(result.payloads)} payloads in '
                f'{result.seconds:.1f} s: {len(result.bags) / result.seconds:.2f} bags/s, '
                f'{result.messages / result.seconds:,.0f} messages/s on {result.workers} '
                'workers\n'
            )
        if args.out:
            write_output(args.out, result)
        else:
            print(fleet_table(result))
        if result.ok == 0 and not (args.merge_misfits and result.misfits):
            first = result.bags[0]['error'] if result.bags else ''
            if result.misfits:
                raise CliError(
                    f'no bag fits the rigid-body model ({result.misfits} misfits, none merged: '
                    f'--merge-misfits merges them; first: {first})'
                )
            raise CliError(f'no bag could be identified (first error: {first})')
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
        sys.stderr.write('error: interrupted (nothing written)\n')
        return 130
    except UsageError as err:
        return usage_error(parser.prog, one_line(err))
    except (CliError, FleetError, OSError, ValueError) as err:
        sys.stderr.write(f'error: {one_line(err)}\n')
        return EXIT_ERROR
    return EXIT_OK
