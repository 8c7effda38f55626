"""``fayet_fleet``: many recordings identified in parallel on Dask, merged per payload. This
module is the command line; the parts are :mod:`.fleet_input` (the bags and the manifest as
jobs), :mod:`.fleet_task` (the work of a bag, on a worker), :mod:`.fleet_merge` (the tasks on
a Dask client and the merge per payload), :mod:`.fleet_client` (the cluster) and
:mod:`.fleet_output` (JSON, CSV, Parquet, the table).

Each bag is one Dask task that reads it through :func:`fayet_ros.pipeline.offline.bag_sums`
and returns the bag's own estimate and its estimator state as plain arrays (running sums,
block scores, counters; never the samples). The client merges the states of the bags of each
payload with :meth:`fayet_ros.core.estimator.Estimator.merge` and solves once per payload:
the sums add, so ten 10 s recordings merged are as good as one of 100 s, and no process
holds more than the bag it reads.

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

The output: one row per bag and one per payload (``BAG_FIELDS``, ``PAYLOAD_FIELDS``) as
JSON ``{"bags": [...], "payloads": [...]}``, CSV or Parquet tables (``NAME-bags`` and
``NAME-payloads``), or a table on stdout. dask, pyarrow and tqdm are imported in the fleet's
modules only, and only when used: nothing else in the package needs them.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import logging
import os
import sys

from fayet_ros.cli.fleet_client import cluster_client
from fayet_ros.cli.fleet_input import jobs_of
from fayet_ros.cli.fleet_merge import FleetError, identify_fleet
from fayet_ros.cli.fleet_output import OUTPUT_SUFFIXES, fleet_table, write_output
from fayet_ros.cli.fleet_task import BagResult
from fayet_ros.cli.options import (
    EXIT_ERROR,
    EXIT_OK,
    CliError,
    Parser,
    UsageError,
    add_pipeline_options,
    usage_error,
)
from fayet_ros.errors import one_line

__all__ = ['fleet_parser', 'main']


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
    p = Parser(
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
        with cluster_client(args.scheduler, args.jobs) as client:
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
