"""A fleet on a Dask client: every bag a task (:func:`fayet_ros.cli.fleet_task.identify_one`),
the states of each payload's bags merged in bag-index order as they arrive and solved once
(:func:`identify_fleet`), a row per payload (:data:`PAYLOAD_FIELDS`)."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
import contextlib
from dataclasses import dataclass, field
import time
from typing import TYPE_CHECKING, Any
import uuid

from fayet_ros.cli.fleet_task import (
    BagJob,
    BagResult,
    as_floats,
    error_row,
    estimate_fields,
    identify_one,
    std_of,
)
from fayet_ros.core.estimator import Estimator
from fayet_ros.errors import one_line
from fayet_ros.pipeline.estimate import PARTS

if TYPE_CHECKING:  # imported when a fleet runs, not when a worker unpickles a task
    from distributed import Client

__all__ = ['PAYLOAD_FIELDS', 'FleetError', 'FleetResult', 'identify_fleet', 'payload_row']


#: Fields of a payload row (JSON), in order; ``bags``: how many were merged, ``failed``: how
#: many could not be read; ``merged``, ``left_out`` (the misfits not merged): the bags' paths;
#: ``identified``: what the merged data determine.
PAYLOAD_FIELDS = (
    'payload', 'status', 'error', 'bags', 'failed', 'merged', 'left_out', 'identified', 'mass',
    'com', 'inertia', 'pseudo_inertia', 'std', 'samples', 'duration', 'rejected',
)  # fmt: skip


# Exceptions a task raises are run again this many times (a worker's death is counted
# apart, by the scheduler's allowed-failures)
TASK_RETRIES = 1


class FleetError(Exception):
    """The cluster failed the run (not a bag): nothing is written."""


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
        **estimate_fields(p),
        pseudo_inertia=as_floats(estimator.H),
        std=std_of(u),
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
    return BagResult(job.index, error_row(job, reason), None)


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
