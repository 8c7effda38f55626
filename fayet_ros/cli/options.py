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
from collections.abc import Sequence
from dataclasses import replace
import math
import sys
from typing import NoReturn

from fayet_ros.core.priors import Prior
from fayet_ros.pipeline import prior_files
from fayet_ros.pipeline.config import BIAS_MODES, PipelineSettings, estimate_bias
from fayet_ros.pipeline.offline import OFFLINE
from fayet_ros.pipeline.robot_input import RobotInput
from fayet_ros.preprocess.preprocessor import PreprocessSettings
from fayet_ros.preprocess.stages.fir import MAX_CUTOFF_RATIO, SPAN_PER_HZ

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


def add_pipeline_options(p: argparse.ArgumentParser) -> None:
    """The options that configure the pipeline (the model of the data), shared by
    ``fayet_identify`` and ``fayet_fleet``; :func:`pipeline_settings` reads them back."""
    p.add_argument('--pose-topic', help='PoseStamped topic (default: the only one in the bag)')
    p.add_argument('--wrench-topic', help='WrenchStamped topic (default: the only one)')
    p.add_argument(
        '--wrench-frame',
        choices=('body', 'world'),
        default='body',
        help='axes of the wrench: body (F/T sensor, default) or world (force plate)',
    )
    p.add_argument(
        '--wrench-sign',
        choices=('auto', 'body', 'reaction'),
        default='auto',
        help='body: the wrench is what acts on the body; reaction: the sensor reports the load '
        'on itself (most F/T sensors); auto (default): decided from the data (a negative mass '
        'is impossible)',
    )
    p.add_argument(
        '--reaction',
        action='store_true',
        help='the same as --wrench-sign reaction',
    )
    p.add_argument(
        '--bias',
        choices=BIAS_MODES,
        default='auto',
        help="the sensor's constant offset: estimate it jointly with the inertia, or zero "
        '(default auto: estimate for body-frame wrenches, zero for world-frame ones)',
    )
    p.add_argument(
        '--gravity',
        nargs=3,
        type=float,
        metavar=('GX', 'GY', 'GZ'),
        help='gravitational acceleration in the world frame (default 0 0 -9.81)',
    )
    p.add_argument(
        '--time-offset',
        default='auto',
        metavar='S|auto',
        help='seconds added to the wrench stamps to put them on the pose clock (a sensor whose '
        'stamps are 4 ms late: -0.004); auto (default): estimated from the data',
    )
    p.add_argument(
        '--cutoff',
        type=_cutoff,
        default=PreprocessSettings.cutoff,
        metavar='HZ',
        help='low-pass cutoff in Hz applied to both sides of the equation '
        f'(default {PreprocessSettings.cutoff:g}; 0 = off, for noise-free data); finite, at '
        f'most {MAX_CUTOFF_RATIO:g} x the pose rate ({MAX_CUTOFF_RATIO * 200:g} Hz for 200 Hz '
        f'poses); the filter spans about {SPAN_PER_HZ:.1f} / HZ s of poses, which an unbroken '
        'run of the recording must exceed',
    )
    g = p.add_argument_group(
        'what is known of the body (body frame, metres; docs/method.md §3.14)'
    )
    g.add_argument(
        '--bounding-box',
        nargs=6,
        type=float,
        metavar=('XMIN', 'YMIN', 'ZMIN', 'XMAX', 'YMAX', 'ZMAX'),
        help='the mass lies in this box',
    )
    g.add_argument(
        '--bounding-ellipsoid',
        nargs=6,
        type=float,
        metavar=('CX', 'CY', 'CZ', 'AX', 'AY', 'AZ'),
        help='the mass lies in this axis-aligned ellipsoid (centre, semi-axes)',
    )
    g.add_argument(
        '--shape',
        metavar='FILE',
        help='the mass lies in this mesh or point cloud (PLY/STL/OBJ): in its minimum bounding '
        'ellipsoid and its bounding box',
    )
    g.add_argument(
        '--prior',
        metavar='FILE',
        help='a prior body: a closed mesh (PLY/STL/OBJ) at uniform density, scaled to the '
        'identified mass; a URDF <inertial> (FILE.urdf or FILE.urdf#LINK); or the JSON of an '
        'earlier run',
    )
    g.add_argument(
        '--prior-weight',
        default='auto',
        metavar='W|auto',
        help="the prior body's weight relative to the data's noise (W > 0; auto, default: "
        'chosen from the data by the evidence)',
    )
    robot = p.add_argument_group(
        'poses from a robot stack (instead of a PoseStamped topic)',
        'The body pose from forward kinematics of sensor_msgs/JointState, or from the '
        "recorded /tf and /tf_static; the wrench is moved from its frame (the sensor's) "
        'into the body frame when they differ.',
    )
    robot.add_argument(
        '--joint-states',
        metavar='TOPIC',
        help='JointState topic: the pose by forward kinematics of the URDF',
    )
    robot.add_argument(
        '--urdf',
        metavar='FILE',
        help="with --joint-states: the robot's URDF (default: the bag's /robot_description)",
    )
    robot.add_argument(
        '--tf', action='store_true', help="the pose from the bag's /tf and /tf_static"
    )
    robot.add_argument(
        '--base-frame',
        metavar='F',
        help='world frame W (default: the URDF root link / the root of the TF tree)',
    )
    robot.add_argument(
        '--body-frame',
        metavar='F',
        help="body frame B (default: the wrench messages' header.frame_id)",
    )


def pipeline_settings(
    args: argparse.Namespace, *, window: float | None = None
) -> PipelineSettings:
    """The pipeline's settings from the options of :func:`add_pipeline_options` (offline:
    one estimate at the end, or one per ``window`` seconds of data)."""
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
    if text == 'auto':
        return True, 0.0
    try:
        value = float(text)
    except ValueError:
        raise UsageError(f"--time-offset takes seconds or 'auto', got {text!r}") from None
    if not abs(value) < 1.0:
        raise UsageError(f'--time-offset must be below 1 s in size, got {value:g} s')
    return False, value


def prior_of(args: argparse.Namespace) -> Prior | None:
    """The :class:`~fayet_ros.core.priors.Prior` of the options (None when none is given):
    UsageError for what the command line alone shows wrong (the bounds' numbers, the weight
    and what it goes with), PriorError (a ValueError) for the files."""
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
    return RobotInput(
        joint_states=joint_states,
        urdf=args.urdf,
        tf=tf,
        base_frame=args.base_frame,
        body_frame=args.body_frame,
    )
