"""The fleet's Dask client: a new local cluster (worker processes of one thread, every socket
on 127.0.0.1, Ctrl-C left to this process) or a running scheduler at a tcp:// address."""

from __future__ import annotations

from collections.abc import Callable, Iterator
import contextlib
import logging
import os
import signal
from typing import TYPE_CHECKING

from fayet_ros.cli.options import CliError
from fayet_ros.errors import one_line

if TYPE_CHECKING:  # imported when a fleet runs, not when a worker unpickles a task
    from distributed import Client

__all__ = ['local_client']


# Seconds to reach a tcp:// scheduler, and for its first worker to be there
CONNECT_TIMEOUT = 10.0
WORKER_TIMEOUT = 60.0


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
def cluster_client(scheduler: str, jobs: int | None) -> Iterator[Client]:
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
