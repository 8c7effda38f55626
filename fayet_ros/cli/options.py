"""What the command-line front ends share: the parser that says a usage error in one line,
the exit statuses and errors, and the pipeline's options (``fayet_identify``, ``fayet_fleet``)
read back into :class:`~fayet_ros.pipeline.identifier.PipelineSettings`.

Exit statuses: 0 an estimate that fits, with its mass and COM identified; 1 an error (one line
``error: ...``); 2 a usage error (what the command line alone shows wrong: argparse's own, a
value out of its range, options that exclude each other; one line ``error: ... (see PROG
--help)``); 3 (``fayet_identify``) an estimate printed whose fit fails or whose mass or COM is
not identified.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
import contextlib
from dataclasses import replace
import math
from math import inf
import sys
from typing import TYPE_CHECKING, Any, NoReturn

from fayet_ros.pipeline.settings_table import SETTINGS, Option, Setting, time_offset_of

if TYPE_CHECKING:
    from fayet_ros.core.priors import Prior
    from fayet_ros.pipeline.config import PipelineSettings
    from fayet_ros.pipeline.robot_input import RobotInput

__all__ = [
    'EXIT_OK',
    'EXIT_ERROR',
    'EXIT_USAGE',
    'EXIT_NOT_TRUSTED',
    'Parser',
    'usage_error',
    'gravity_of',
    'add_pipeline_options',
    'pipeline_settings',
    'robot_input',
    'prior_of',
    'CliError',
    'UsageError',
]


DEFAULT_GRAVITY = (0.0, 0.0, -9.81)
EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_NOT_TRUSTED = 0, 1, 2, 3


class CliError(Exception):
    """A user-facing error: printed as one line ``error: ...``, exit status 1."""


class UsageError(CliError):
    """The command line alone is wrong (a value out of range, options that exclude each
    other): one line ``error: ... (see PROG --help)``, exit status 2, as argparse's own."""


def usage_error(prog: str, message: object) -> int:
    """Print a usage error as argparse's are printed here; returns :data:`EXIT_USAGE`."""
    sys.stderr.write(f'error: {message} (see {prog} --help)\n')
    return EXIT_USAGE


class Parser(argparse.ArgumentParser):
    # argparse prints the usage and a message; keep the promise of one line on stderr
    def error(self, message: str) -> NoReturn:
        raise SystemExit(usage_error(self.prog, message))


def _cutoff(text: str) -> float:
    """--cutoff: a finite frequency >= 0 Hz (0 = off)."""
    try:
        value = float(text)
    except ValueError:
        value = float('nan')
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(
            f'expected a finite frequency > 0 Hz (or 0: no filter), got {text!r}'
        )
    return value


def gravity_of(values: Sequence[float] | None) -> tuple[float, float, float]:
    if values is None:
        return DEFAULT_GRAVITY
    gx, gy, gz = values
    return (gx, gy, gz)


_GROUPS = {
    'body': ('what is known of the body (body frame, metres; docs/method.md §3.14)', None),
    'robot': (
        'poses from a robot stack (instead of a PoseStamped topic)',
        'The body pose from forward kinematics of sensor_msgs/JointState, or from the '
        "recorded /tf and /tf_static; the wrench is moved from its frame (the sensor's) "
        'into the body frame when they differ.',
    ),
}


def _in_range(setting: Setting) -> Callable[[str], float]:
    """The argparse type of a number setting: its type, within its range."""
    kind = int if setting.type == 'int' else float
    lo, hi = setting.int_range[:2] if setting.int_range else setting.float_range or (-inf, inf)

    def parse(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            value = math.nan
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(
                f'expected {"a whole number" if kind is int else "a number"} from {lo:g} to '
                f'{hi:g}, got {text!r}'
            )
        return value

    return parse


def _help(setting: Setting, option: Option) -> str:
    if option.help:
        return option.help
    if setting.type in ('int', 'float'):
        text = setting.help.rstrip('.')
        return f'{text[0].lower()}{text[1:]} (default {setting.default:g})'
    return setting.help


def add_pipeline_options(p: argparse.ArgumentParser) -> None:
    """The options that configure the pipeline (the model of the data), shared by
    ``fayet_identify`` and ``fayet_fleet``: the offline settings of
    :data:`fayet_ros.pipeline.settings_table.SETTINGS`; :func:`pipeline_settings` reads them
    back."""
    groups: dict[str, Any] = {'': p}
    for name, (title, description) in _GROUPS.items():
        groups[name] = p.add_argument_group(title, description)
    for setting in SETTINGS:
        option = setting.option
        if option is None:
            continue
        to = groups[option.group]
        if option.flag_only:
            to.add_argument(option.flag, action='store_true', help=_help(setting, option))
            continue
        kwargs: dict[str, Any] = {'default': option.default_of(setting)}
        if setting.type.startswith('float['):
            kwargs.update(nargs=int(setting.type[6:-1]), type=float)
        elif setting.name == 'cutoff':
            kwargs['type'] = _cutoff
        elif setting.type in ('int', 'float'):
            kwargs['type'] = _in_range(setting)
        if option.choices is not None:
            kwargs['choices'] = option.choices
        if option.metavar is not None:
            kwargs['metavar'] = option.metavar
        to.add_argument(option.flag, help=_help(setting, option), **kwargs)


def pipeline_settings(
    args: argparse.Namespace, *, window: float | None = None
) -> PipelineSettings:
    """The pipeline's settings from the options of :func:`add_pipeline_options` (offline:
    one estimate at the end, or one per ``window`` seconds of data)."""
    # the pipeline (numpy) once the command line is parsed: --help needs none of it
    from fayet_ros.pipeline.config import PipelineSettings, estimate_bias
    from fayet_ros.pipeline.offline import OFFLINE
    from fayet_ros.preprocess.preprocessor import PreprocessSettings

    sign = 'reaction' if args.reaction else args.wrench_sign
    if args.reaction and args.wrench_sign == 'body':
        raise UsageError('--reaction and --wrench-sign body contradict each other')
    auto_offset, offset = _time_offset(args.time_offset)
    try:  # what the command line alone says
        pre = PreprocessSettings(
            wrench_frame=args.wrench_frame,
            wrench_sign=-1.0 if sign == 'reaction' else 1.0,
            gravity=gravity_of(args.gravity),
            cutoff=args.cutoff,
            stencil=args.stencil,
            max_gap=args.max_gap,
            spike_gate=args.spike_gate,
        )
        bias = estimate_bias(args.bias, pre.wrench_frame)
    except ValueError as err:
        raise UsageError(str(err)) from err
    try:  # and the files it names
        estimator = replace(OFFLINE.estimator, bias=bias, lag=auto_offset, prior=prior_of(args))
        return PipelineSettings(
            time_offset=offset,
            auto_sign=sign == 'auto',
            on_change='reset' if getattr(args, 'segments', False) else 'warn',
            preprocess=pre,
            estimator=estimator,
            window=window,
            min_duration=OFFLINE.min_duration,
        )
    except ValueError as err:
        raise CliError(str(err)) from err


def _time_offset(text: str) -> tuple[bool, float]:
    """(estimated, the offset to apply [s]) of --time-offset S|auto."""
    value: str | float = text
    with contextlib.suppress(ValueError):
        value = float(text)
    try:
        return time_offset_of(value)
    except ValueError as err:
        raise UsageError(f'--time-offset: {err}') from None


def prior_of(args: argparse.Namespace) -> Prior | None:
    """The :class:`~fayet_ros.core.priors.Prior` of the options (None when none is given):
    UsageError for what the command line alone shows wrong (the bounds' numbers, the weight
    and what it goes with), PriorError (a ValueError) for the files."""
    given = (args.bounding_box, args.bounding_ellipsoid, args.shape, args.prior)
    if all(v is None for v in given) and args.prior_weight == 'auto':
        return None  # the priors' modules (meshes, URDF) stay unloaded
    from fayet_ros.pipeline import prior_files

    try:
        prior_files.build_prior(
            bounding_box=args.bounding_box, bounding_ellipsoid=args.bounding_ellipsoid
        )
        weight = prior_files.parse_prior_weight(args.prior_weight)
    except ValueError as err:
        raise UsageError(str(err)) from err
    if weight is not None and not args.prior:
        raise UsageError('--prior-weight needs a prior body (--prior FILE), got a weight alone')
    return prior_files.build_prior(
        bounding_box=args.bounding_box,
        bounding_ellipsoid=args.bounding_ellipsoid,
        shape_file=args.shape or '',
        prior_file=args.prior or '',
        prior_weight=args.prior_weight,
    )


def robot_input(args: argparse.Namespace) -> RobotInput | None:
    """The robot pose source of the options of :func:`add_pipeline_options` (None: the
    poses are a PoseStamped topic)."""
    joint_states, tf = args.joint_states, args.tf
    if joint_states is None and not tf:
        for name in ('urdf', 'base_frame', 'body_frame'):
            if getattr(args, name) is not None:
                option = '--' + name.replace('_', '-')
                raise UsageError(f'{option} needs the poses from a robot: --joint-states or --tf')
        return None
    if joint_states is not None and tf:
        raise UsageError('--joint-states and --tf exclude each other: choose one pose source')
    if args.pose_topic is not None:
        option = '--tf' if tf else '--joint-states'
        raise UsageError(f'--pose-topic and {option} exclude each other: choose one pose source')
    if args.urdf is not None and tf:
        raise UsageError('--urdf goes with --joint-states (--tf reads the transforms recorded)')
    from fayet_ros.pipeline.robot_input import RobotInput

    return RobotInput(
        joint_states=joint_states,
        urdf=args.urdf,
        tf=tf,
        base_frame=args.base_frame,
        body_frame=args.body_frame,
    )
