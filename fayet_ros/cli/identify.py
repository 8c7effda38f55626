"""Command-line front ends: ``fayet_identify`` (offline identification of a rosbag2) and
``fayet_simulate`` (the analytic simulator). Argument parsing and output only: the work is
done by :mod:`fayet_ros.pipeline.offline` (through :mod:`fayet_ros.pipeline.identifier`), the
output formats by :mod:`fayet_ros.report.report`.

Exit statuses (:data:`EXIT_OK` ...): 0 an estimate that fits, with its mass and COM
identified; 1 an error (one line ``error: ...``); 2 a usage error (what the command line alone
shows wrong: argparse's own, a value out of its range, options that exclude each other; one
line ``error: ... (see PROG --help)``); 3 (``fayet_identify``) an estimate printed whose fit
fails or whose mass or COM is not identified.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import replace
import importlib.util
import json
import math
import os
import sys
import time
from typing import Any, NoReturn

import numpy as np

from fayet_ros import bag
from fayet_ros.core.inertia import InertialParameters, box, check_consistency, composite
from fayet_ros.core.priors import Prior
from fayet_ros.pipeline import prior_files
from fayet_ros.pipeline.config import BIAS_MODES, PipelineSettings, estimate_bias
from fayet_ros.pipeline.identification import Identification, RecordingError
from fayet_ros.pipeline.offline import OFFLINE, identify_bag, no_samples_error
from fayet_ros.pipeline.recordings import write_arm_recording, write_recording
from fayet_ros.pipeline.robot_input import RobotInput
from fayet_ros.preprocess.preprocessor import PreprocessSettings
from fayet_ros.preprocess.stages.fir import MAX_CUTOFF_RATIO, SPAN_PER_HZ
from fayet_ros.report import report
from fayet_ros.robot.model import RobotError
from fayet_ros.robot.tf import TfError

__all__ = [
    'EXIT_OK',
    'EXIT_ERROR',
    'EXIT_USAGE',
    'EXIT_NOT_TRUSTED',
    'exit_status',
    'identify_main',
    'simulate_main',
    'identify_parser',
    'simulate_parser',
    'add_pipeline_options',
    'pipeline_settings',
    'robot_input',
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


class _Parser(argparse.ArgumentParser):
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


def _seconds(text: str) -> float:
    """A finite duration > 0 s."""
    try:
        value = float(text)
    except ValueError:
        value = float('nan')
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'expected a finite duration > 0 s, got {text!r}')
    return value


def _gravity(values: Sequence[float] | None) -> tuple[float, float, float]:
    if values is None:
        return DEFAULT_GRAVITY
    gx, gy, gz = values
    return (gx, gy, gz)


# ---------------------------------------------------------------------- identification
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
            gravity=_gravity(args.gravity),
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


def identify_parser() -> argparse.ArgumentParser:
    p = _Parser(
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
            report.plot(res, args.plot)
        status = exit_status(res)
        if status != EXIT_OK and (fit is None or fit.ok):
            sys.stderr.write(f'warning: {_not_trusted(res)}: exit status {status}\n')
        print(_formatted(res, fmt, args))
    except BrokenPipeError:
        return _closed_pipe()
    except UsageError as err:
        return usage_error('fayet_identify', err)
    except (
        CliError,
        RecordingError,
        RobotError,
        TfError,
        bag.BagError,
        OSError,
        ValueError,
    ) as err:
        sys.stderr.write(f'error: {err}\n')
        return EXIT_ERROR
    except MemoryError as err:
        sys.stderr.write(f'error: {out_of_memory(err)}\n')
        return EXIT_ERROR
    except KeyboardInterrupt:
        sys.stderr.write('error: interrupted\n')
        return 130
    return status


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
        return json.dumps(report.identification_json(res))
    if fmt == 'table':
        return report.identification_table(res)
    p, est = res.parameters, res.estimate
    if p is None or est is None:
        raise CliError('no estimate with a positive mass to write')
    if fmt == 'urdf':
        return report.urdf_link(p, args.link_name)
    return report.gravity_compensation_yaml(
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


# ---------------------------------------------------------------------- simulation
#: Seconds each scenario of ``fayet_simulate`` records without ``--duration``
DURATIONS = {'payload': 30.0, 'paper': 1.0, 'arm': 40.0}


def simulate_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog='fayet_simulate',
        description='Analytic simulator: writes a rosbag2 with /pose, /wrench and the true '
        'parameters on /ground_truth/inertia.',
    )
    p.add_argument('out', help='output bag directory (must not exist)')
    d = {name: f'{seconds:g} s' for name, seconds in DURATIONS.items()}
    p.add_argument(
        '--scenario',
        choices=tuple(DURATIONS),
        default='payload',
        help=f'payload: a 2 kg tool under sum-of-sines excitation, {d["payload"]} (default); '
        "paper: the paper's parallelepiped driven by a constant force at a corner (its "
        f'section 5), {d["paper"]}; arm: a UR5e with an F/T sensor and a 1.8 kg payload on '
        'its flange under a Fourier joint excitation, recorded as a robot stack records it '
        f'(/joint_states, /robot_description, /wrench; or /tf and /tf_static with --tf), '
        f'{d["arm"]}',
    )
    p.add_argument(
        '--force', type=float, default=1.0, help='paper scenario: force magnitude in N (default 1)'
    )
    p.add_argument(
        '--duration',
        type=float,
        help='seconds (default: ' + ', '.join(f'{k} {v}' for k, v in d.items()) + ')',
    )
    p.add_argument('--pose-rate', type=float, help='Hz (payload 200, paper 1000)')
    p.add_argument('--wrench-rate', type=float, help='Hz (payload 1000, paper 1000)')
    p.add_argument(
        '--wrench-offset',
        type=float,
        default=0.00037,
        help='offset of the wrench sampling grid from the pose grid, s',
    )
    p.add_argument('--wrench-frame', choices=('body', 'world'), default='body')
    p.add_argument(
        '--gravity', nargs=3, type=float, metavar=('GX', 'GY', 'GZ'), help='default 0 0 -9.81'
    )
    p.add_argument('--noise-position', type=float, default=0.0, help='σ in m')
    p.add_argument('--noise-orientation', type=float, default=0.0, help='σ in rad per axis')
    p.add_argument('--noise-force', type=float, default=0.0, help='σ in N per axis')
    p.add_argument('--noise-torque', type=float, default=0.0, help='σ in N m per axis')
    p.add_argument(
        '--noisy', action='store_true', help='noise preset: 0.1 mm, 1 mrad, 0.2 N, 0.01 N m'
    )
    p.add_argument('--seed', type=int, default=1, help='random seed (motion phases, noise)')
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap')
    body = p.add_argument_group('the payload (default: the 2 kg tool of the bundled bags)')
    body.add_argument('--payload-mass', type=float, metavar='KG')
    body.add_argument('--payload-com', type=float, nargs=3, metavar=('X', 'Y', 'Z'), help='m')
    body.add_argument(
        '--payload-inertia',
        type=float,
        nargs=6,
        metavar=('IXX', 'IYY', 'IZZ', 'IXY', 'IXZ', 'IYZ'),
        help='about the COM, B axes, kg m2 (URDF convention)',
    )
    body.add_argument(
        '--box',
        type=float,
        nargs=7,
        action='append',
        metavar=('KG', 'SX', 'SY', 'SZ', 'CX', 'CY', 'CZ'),
        help='a homogeneous box of edges S centred at C (m), axes along B; repeat for a '
        'composite body',
    )
    sensor = p.add_argument_group('the sensor (default: a zeroed, ideal one)')
    sensor.add_argument('--bias-force', type=float, nargs=3, metavar=('FX', 'FY', 'FZ'))
    sensor.add_argument('--bias-torque', type=float, nargs=3, metavar=('MX', 'MY', 'MZ'))
    sensor.add_argument(
        '--drift-force', type=float, nargs=3, metavar=('FX', 'FY', 'FZ'), help='N/s'
    )
    sensor.add_argument(
        '--drift-torque', type=float, nargs=3, metavar=('MX', 'MY', 'MZ'), help='N m/s'
    )
    sensor.add_argument(
        '--sensor-reaction',
        action='store_true',
        help='the sensor reports the load on itself (the sign of most F/T sensors)',
    )
    sensor.add_argument(
        '--stamp-offset', type=float, default=0.0, help='s added to the wrench stamps (late: > 0)'
    )
    events = p.add_argument_group(
        'disturbances (--scenario payload; --contact and --pushes also arm)',
        'contacts add an external wrench to the true wrench (before the sensor options), in '
        "the recorded wrench's axes, times from the first wrench sample",
    )
    events.add_argument(
        '--contact',
        type=float,
        nargs=5,
        action='append',
        metavar=('START', 'DURATION', 'FX', 'FY', 'FZ'),
        help='a push of force F (N, no torque) from START for DURATION s, raised-cosine '
        'ramps of 0.1 s; repeat for several',
    )
    events.add_argument(
        '--pushes',
        type=int,
        metavar='N',
        help='N random pushes of 1.5 s, 5-15 N, none in the first 20%% (seeded by --seed)',
    )
    events.add_argument(
        '--switch-at',
        type=float,
        metavar='T',
        help='a payload switch at T s: from then on the payload carries a grasped 0.06 x '
        '0.06 x 0.04 m box (the ground truth stays the body before)',
    )
    events.add_argument(
        '--switch-mass', type=float, metavar='KG', help='the grasped box in kg (default 0.5)'
    )
    arm = p.add_argument_group(
        'the arm scenario (also: --duration, --wrench-rate, --noisy, --noise-force/torque, the '
        'payload and the sensor options)'
    )
    arm.add_argument('--joint-rate', type=float, help='joint states in Hz (default 500)')
    arm.add_argument('--noise-joint', type=float, default=0.0, help='σ in rad per joint')
    arm.add_argument(
        '--tf',
        action='store_true',
        help='record /tf and /tf_static (as robot_state_publisher makes them) instead of '
        '/joint_states',
    )
    arm.add_argument(
        '--trajectory',
        metavar='FILE.csv',
        help="the joints' motion from a trajectory file (fayet_excite --out FILE.csv: a "
        'header t then the joint names, positions in rad), interpolated by a cubic spline at '
        'rest at both ends, instead of the Fourier excitation; the recording lasts as long '
        'as the file (or --duration, if shorter)',
    )
    return p


def _trajectory(path: str, duration: float | None) -> tuple[Any, float]:
    """The arm's motion from a trajectory file (--trajectory) and the recording's length."""
    from fayet_ros import sim
    from fayet_ros.excite.trajectory import TrajectoryError, read_csv

    try:
        t, names, q = read_csv(path)
    except TrajectoryError as err:
        raise CliError(str(err)) from None
    missing = [n for n in sim.JOINT_NAMES if n not in names]
    if missing or len(names) != len(sim.JOINT_NAMES):
        raise CliError(
            f"{path}: expected the columns {', '.join(sim.JOINT_NAMES)} (the arm's "
            f'joints), got {", ".join(names)}'
        )
    order = [names.index(n) for n in sim.JOINT_NAMES]
    length = float(t[-1])
    if duration is not None and duration > length:
        raise CliError(f'--duration {duration:g} s is longer than {path} ({length:g} s)')
    return sim.SplineTrajectory(t, q[:, order]), length if duration is None else duration


def _payload(args: argparse.Namespace) -> InertialParameters | None:
    """The body given by --box or --payload-*, None for the default tool."""
    given = [args.payload_mass, args.payload_com, args.payload_inertia]
    if args.box and any(v is not None for v in given):
        raise UsageError('give the payload either as --box ... or as --payload-*, not both')
    if args.box:
        return composite(*(box(b[0], b[1:4], center=b[4:7]) for b in args.box))
    if all(v is None for v in given):
        return None
    if any(v is None for v in given):
        raise UsageError('--payload-mass, --payload-com and --payload-inertia go together')
    xx, yy, zz, xy, xz, yz = args.payload_inertia
    inertia = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    body = InertialParameters(args.payload_mass, np.array(args.payload_com), inertia)
    if not check_consistency(body.pseudo_inertia).consistent:
        raise UsageError(
            'the payload is not physically consistent (mass > 0, triangle inequality)'
        )
    return body


#: --pushes draws from its own stream of --seed (the motion and the noise stay those of the seed)
_PUSHES_STREAM = 1


def _contacts(args: argparse.Namespace, duration: float) -> tuple[Any, ...]:
    """The contacts of --contact or --pushes (``sim.Contact``), checked."""
    from fayet_ros import sim

    if args.contact and args.pushes is not None:
        raise UsageError('give --contact or --pushes, not both')
    if args.pushes is not None:
        if args.pushes < 1:
            raise UsageError(f'--pushes must be >= 1, got {args.pushes}')
        rng = np.random.default_rng([args.seed, _PUSHES_STREAM])
        try:
            return sim.pushes(duration, rng, args.pushes)
        except ValueError as err:  # more pushes than the recording holds
            raise UsageError(str(err)) from err
    contacts = []
    for start, length, *force in args.contact or ():
        if not length > 0:
            raise UsageError(f'--contact: the duration must be > 0 s, got {length}')
        if not 0.0 <= start < duration:
            raise UsageError(f'--contact: the start must be in [0, {duration}) s, got {start}')
        if not np.all(np.isfinite(force)):
            raise UsageError(f'--contact: the force must be finite, got {force}')
        contacts.append(sim.Contact(start, length, (force[0], force[1], force[2])))
    return tuple(contacts)


def _switch(
    args: argparse.Namespace, duration: float, body: InertialParameters | None
) -> tuple[float, InertialParameters] | None:
    """The payload switch of --switch-at / --switch-mass: (time, the body after), or None."""
    from fayet_ros import sim

    if args.switch_at is None:
        if args.switch_mass is not None:
            raise UsageError('--switch-mass goes with --switch-at')
        return None
    if not 0.0 < args.switch_at < duration:
        raise UsageError(f'--switch-at must be in (0, {duration}) s, got {args.switch_at}')
    extra = 0.5 if args.switch_mass is None else args.switch_mass
    if not extra > 0:
        raise UsageError(f'--switch-mass must be > 0, got {extra}')
    return args.switch_at, sim.payload_body_plus(extra, body)


def _disturbances(contacts: Sequence[Any], switch: tuple[float, Any] | None) -> str:
    """The summary line's words for the contacts and the switch ('' for none)."""
    words = [f'{len(contacts)} contact' + ('s' if len(contacts) != 1 else '')] if contacts else []
    if switch is not None:
        words.append(f'payload switch at {switch[0]:g} s')
    return ''.join(f', {w}' for w in words)


def _simulate_arm(args: argparse.Namespace, rng: np.random.Generator, sensor: Any) -> str:
    """The arm scenario (--scenario arm): write the bag, return the summary line."""
    from dataclasses import replace

    from fayet_ros import sim

    if args.pose_rate is not None or args.wrench_frame != 'body':
        raise UsageError('--pose-rate and --wrench-frame do not apply to --scenario arm')
    if args.noise_position or args.noise_orientation:
        raise UsageError('the arm has joint noise (--noise-joint), not pose noise')
    noise = sim.ARM_NOISY if args.noisy else sim.ArmNoise()
    if args.noise_joint or args.noise_force or args.noise_torque:
        noise = replace(
            noise,
            joint=args.noise_joint or noise.joint,
            force=args.noise_force or noise.force,
            torque=args.noise_torque or noise.torque,
        )
    if min(noise.joint, noise.force, noise.torque) < 0:
        raise UsageError('noise levels must be >= 0')
    if args.switch_at is not None or args.switch_mass is not None:
        raise UsageError('--switch-at and --switch-mass are options of --scenario payload')
    trajectory = None
    if args.trajectory is not None:
        trajectory, duration = _trajectory(args.trajectory, args.duration)
    else:
        duration = args.duration or DURATIONS['arm']
    contacts = _contacts(args, duration)
    rec = sim.arm_experiment(
        duration=duration,
        joint_rate=args.joint_rate or 500.0,
        wrench_rate=args.wrench_rate or 1000.0,
        wrench_offset=args.wrench_offset,
        gravity=_gravity(args.gravity),
        noise=noise,
        sensor=sensor,
        rng=rng,
        body=_payload(args),
        trajectory=trajectory,
        contacts=contacts,
    )
    write_arm_recording(rec, args.out, tf=args.tf, storage=args.storage)
    poses = f'{len(rec.joint_states)} ' + ('TF messages' if args.tf else 'joint states')
    return (
        f'wrote {args.out}: {poses}, {rec.wrench_stamps.size} wrenches ({args.storage})'
        f'{_disturbances(contacts, None)}'
    )


def simulate_main(argv: Sequence[str] | None = None) -> int:
    args = simulate_parser().parse_args(argv)
    from fayet_ros import sim

    try:
        noise = (
            sim.NOISY
            if args.noisy
            else sim.Noise(
                args.noise_position, args.noise_orientation, args.noise_force, args.noise_torque
            )
        )
        for name in ('duration', 'pose_rate', 'wrench_rate', 'joint_rate'):
            value = getattr(args, name)
            if value is not None and not value > 0:
                raise UsageError(f'--{name.replace("_", "-")} must be > 0, got {value}')
        if min(noise.position, noise.orientation, noise.force, noise.torque) < 0:
            raise UsageError('noise levels must be >= 0')
        rng = np.random.default_rng(args.seed)
        gravity = _gravity(args.gravity)
        arm_only = (args.joint_rate is not None, args.noise_joint, args.tf, args.trajectory)
        if args.scenario != 'arm' and any(arm_only):
            raise UsageError(
                '--joint-rate, --noise-joint, --tf and --trajectory are options of --scenario arm'
            )
        zero = (0.0, 0.0, 0.0)
        sensor = sim.Sensor(
            bias_force=tuple(args.bias_force or zero),
            bias_torque=tuple(args.bias_torque or zero),
            drift_force=tuple(args.drift_force or zero),
            drift_torque=tuple(args.drift_torque or zero),
            reaction=args.sensor_reaction,
            stamp_offset=args.stamp_offset,
        )
        if args.scenario == 'arm':
            print(_simulate_arm(args, rng, sensor))
            return EXIT_OK
        contacts: tuple[Any, ...] = ()
        switch = None
        if args.scenario == 'paper':
            events = (args.contact, args.pushes, args.switch_at, args.switch_mass)
            if any(v is not None for v in events):
                raise UsageError(
                    '--contact, --pushes, --switch-at and --switch-mass do not apply to '
                    '--scenario paper'
                )
            rate = args.pose_rate or 1000.0
            rec = sim.paper_experiment(
                args.force,
                duration=args.duration or DURATIONS['paper'],
                rate=rate,
                gravity=gravity,
                wrench_frame=args.wrench_frame,
                noise=noise,
                rng=rng,
            )
        else:
            body, duration = _payload(args), args.duration or DURATIONS['payload']
            contacts, switch = _contacts(args, duration), _switch(args, duration, body)
            rec = sim.payload_experiment(
                body=body,
                duration=duration,
                pose_rate=args.pose_rate or 200.0,
                wrench_rate=args.wrench_rate or 1000.0,
                wrench_offset=args.wrench_offset,
                gravity=gravity,
                wrench_frame=args.wrench_frame,
                noise=noise,
                rng=rng,
                switch=switch,
            )
        if contacts:
            rec = sim.with_contacts(rec, contacts)  # the true wrench, before the sensor
        if sensor != sim.Sensor():
            rec = sim.measured(rec, sensor)
        write_recording(rec, args.out, storage=args.storage)
    except UsageError as err:
        return usage_error('fayet_simulate', err)
    except (CliError, bag.BagError, RobotError, ValueError, OSError) as err:
        sys.stderr.write(f'error: {err}\n')
        return EXIT_ERROR
    print(
        f'wrote {args.out}: {rec.pose_stamps.size} poses, {rec.wrench_stamps.size} wrenches '
        f'({args.storage}){_disturbances(contacts, switch)}'
    )
    return EXIT_OK
