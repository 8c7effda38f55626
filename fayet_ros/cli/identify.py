"""``fayet_identify``: offline identification of a rosbag2. Argument parsing and output only:
the work is done by :mod:`fayet_ros.pipeline.offline`, the output formats by
:mod:`fayet_ros.report`, the options it shares with ``fayet_fleet`` and the exit
statuses are :mod:`fayet_ros.cli.options`'.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import importlib.util
import json
import math
import os
import sys
import time
from typing import TYPE_CHECKING

from fayet_ros.cli.options import (
    EXIT_ERROR,
    EXIT_NOT_TRUSTED,
    EXIT_OK,
    CliError,
    Parser,
    UsageError,
    add_pipeline_options,
    pipeline_settings,
    robot_input,
    usage_error,
)

if TYPE_CHECKING:
    from fayet_ros.pipeline.identification import Identification

__all__ = ['exit_status', 'identify_main', 'identify_parser']


def _seconds(text: str) -> float:
    """A finite duration > 0 s."""
    try:
        value = float(text)
    except ValueError:
        value = float('nan')
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'expected a finite duration > 0 s, got {text!r}')
    return value


def identify_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog='fayet_identify',
        description='Identify mass, centre of mass and inertia of a rigid body from a rosbag2 '
        'recording of its pose (geometry_msgs/PoseStamped) and the wrench on it '
        '(geometry_msgs/WrenchStamped).',
    )
    p.add_argument(
        'bag',
        help='a rosbag2 directory (mcap or sqlite3 storage), or one .mcap or .db3 file of one',
    )
    add_pipeline_options(p)
    p.add_argument(
        '--window',
        type=_seconds,
        default=1.0,
        help='with --plot: an estimate every WINDOW seconds of data (default 1)',
    )
    p.add_argument(
        '--format',
        choices=('table', 'json', 'urdf', 'yaml'),
        default=None,
        help='table (default); json: one object; urdf: a <link> with the <inertial>; yaml: the '
        "parameters of ros2_control's GravityCompensation filter and the sensor's offset",
    )
    p.add_argument('--json', action='store_true', help='the same as --format json')
    p.add_argument('--link-name', default='payload', help='--format urdf: the link (payload)')
    p.add_argument(
        '--world-frame',
        default='world',
        help='--format yaml: the frame gravity is given in (default world)',
    )
    p.add_argument(
        '--segments',
        action='store_true',
        help='a payload change (grasp, release, tool change) starts a new estimate: JSON '
        '"segments" lists each payload with its start and end; the top-level estimate is the '
        "last one's (without it, a change is only warned about)",
    )
    p.add_argument('--plot', metavar='FILE.png', help='plot the estimate over time')
    p.add_argument(
        '--progress',
        choices=('auto', 'always', 'never'),
        default='auto',
        help='progress on stderr (auto: when stderr is a terminal)',
    )
    p.epilog = (
        'exit status: 0 an estimate that fits, with its mass and COM identified (the inertia '
        'may not be, after static poses); 1 an error; 2 a usage error; 3 an estimate printed '
        'whose fit fails or whose mass or COM is not identified'
    )
    return p


def _format(args: argparse.Namespace) -> str:
    if args.json and args.format not in (None, 'json'):
        raise UsageError(f'--json and --format {args.format} contradict each other')
    return 'json' if args.json else (args.format or 'table')


def exit_status(res: Identification) -> int:
    """:data:`EXIT_OK` when the estimate fits and its mass and COM are identified (the
    inertia need not be: static poses identify the rest), else :data:`EXIT_NOT_TRUSTED`."""
    est = res.estimate
    if est is None or est.fit is None or not est.fit.ok:
        return EXIT_NOT_TRUSTED
    identified = est.identified
    return EXIT_OK if identified['mass'] and identified['com'] else EXIT_NOT_TRUSTED


class _Progress:
    """``\\r 42.0 % of 36000 messages (120,000 msg/s)`` on stderr."""

    def __init__(self) -> None:
        self.started = time.monotonic()
        self.shown = False

    def __call__(self, done: int, total: int) -> None:
        if total:
            rate = done / max(time.monotonic() - self.started, 1e-9)
            share = 100 * done / total
            sys.stderr.write(f'\r{share:5.1f} % of {total} messages ({rate:,.0f} msg/s)')
            self.shown = True

    def end(self) -> None:
        if self.shown:
            sys.stderr.write('\n')


def identify_main(argv: Sequence[str] | None = None) -> int:
    args = identify_parser().parse_args(argv)
    try:
        # the work (numpy, the pipeline) once the command line is parsed: --help needs none
        from fayet_ros.pipeline.offline import identify_bag, no_samples_error

        if args.plot and importlib.util.find_spec('matplotlib') is None:
            # said before the bag is read, not after
            raise CliError("--plot needs matplotlib: pip install 'fayet_ros[plot]'")
        fmt = _format(args)
        settings = pipeline_settings(args, window=args.window if args.plot else None)
        robot = robot_input(args)
        show = args.progress == 'always' or (args.progress == 'auto' and sys.stderr.isatty())
        progress = _Progress() if show else None
        res = identify_bag(
            args.bag,
            settings,
            pose_topic=args.pose_topic,
            wrench_topic=args.wrench_topic,
            robot=robot,
            progress=progress,
        )
        if progress is not None:
            progress.end()
        fit = res.estimate.fit if res.estimate is not None else None
        for warning in [*res.warnings, *(fit.warnings if fit is not None else ())]:
            sys.stderr.write(f'warning: {warning}\n')
        if fit is not None and not fit.ok and not fit.warnings:
            sys.stderr.write(
                f'warning: the fit is {fit.residual_ratio:.1f}x the noise: the rigid-body model '
                'does not explain these data, and no usual cause does (the estimate is '
                'withheld: identified false)\n'
            )
        if res.salvaged is not None:
            sys.stderr.write(f'warning: {res.salvaged.warning()}\n')
        if res.samples == 0:
            raise no_samples_error(res)
        if args.plot:
            from fayet_ros.report.plot import plot

            plot(res, args.plot)
        status = exit_status(res)
        if status != EXIT_OK and (fit is None or fit.ok):
            sys.stderr.write(f'warning: {_not_trusted(res)}: exit status {status}\n')
        print(_formatted(res, fmt, args))
    except BrokenPipeError:
        return _closed_pipe()
    except UsageError as err:
        return usage_error('fayet_identify', err)
    except _one_line_errors() as err:
        sys.stderr.write(f'error: {err}\n')
        return EXIT_ERROR
    except MemoryError as err:
        sys.stderr.write(f'error: {out_of_memory(err)}\n')
        return EXIT_ERROR
    except KeyboardInterrupt:
        sys.stderr.write('error: interrupted\n')
        return 130
    return status


# the layers' own errors, said in one line like CliError's
_LAYER_ERRORS = (
    ('fayet_ros.bag.errors', 'BagError'),
    ('fayet_ros.pipeline.identification', 'RecordingError'),
    ('fayet_ros.robot.model', 'RobotError'),
    ('fayet_ros.robot.tf', 'TfError'),
)


def _loaded_errors() -> tuple[type[Exception], ...]:
    """The errors of :data:`_LAYER_ERRORS` whose modules are loaded: a module that was never
    imported has raised none of its own (robot/ stays unloaded without a robot input)."""
    found = [getattr(sys.modules.get(module), name, None) for module, name in _LAYER_ERRORS]
    return tuple(e for e in found if isinstance(e, type) and issubclass(e, Exception))


def _one_line_errors() -> tuple[type[Exception], ...]:
    """What ``fayet_identify`` says as one line ``error: ...`` with exit status 1."""
    return (CliError, OSError, ValueError, *_loaded_errors())


def _not_trusted(res: Identification) -> str:
    """Why an estimate that fits (or could not be judged) is not trusted, for a warning."""
    est = res.estimate
    if est is None:
        return f'no estimate from {res.samples} samples'
    if est.fit is None:
        return 'the fit could not be judged (no noise measured in the data)'
    missing = [name for name in ('mass', 'com') if not est.identified[name]]
    u = est.uncertainty
    why = (
        'too little data for an uncertainty'
        if u is None or not u.known
        else 'too little excitation: see excitation.unexcited and std'
    )
    return f'{" and ".join(missing)} not identified ({why})'


def out_of_memory(err: MemoryError) -> str:
    """The error line for an input too large for the memory here (a bag, a mesh)."""
    detail = ' '.join(str(err).split()) or 'no detail'
    return f'out of memory: the input is too large to process here ({detail})'


def _formatted(res: Identification, fmt: str, args: argparse.Namespace) -> str:
    if fmt == 'json':
        from fayet_ros.report.as_json import identification_json

        return json.dumps(identification_json(res))
    if fmt == 'table':
        from fayet_ros.report.table import identification_table

        return identification_table(res)
    from fayet_ros.report.export import gravity_compensation_yaml, urdf_link

    p, est = res.parameters, res.estimate
    if p is None or est is None:
        raise CliError('no estimate with a positive mass to write')
    if fmt == 'urdf':
        return urdf_link(p, args.link_name)
    return gravity_compensation_yaml(
        est,
        sensor_frame=res.wrench_frame_id or 'ft_sensor',
        world_frame=args.world_frame,
        gravity=res.settings.preprocess.gravity,
        sensor_in_body=(
            res.source.wrench_transform.X if res.source.wrench_transform is not None else None
        ),
    )


def _closed_pipe() -> int:
    """The reader of stdout has quit (``fayet_identify BAG | head``): not an error. Python
    would complain when it flushes stdout at exit; point stdout at /dev/null first."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    return EXIT_OK
