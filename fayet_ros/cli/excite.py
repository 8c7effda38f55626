"""``fayet_excite``: design the motion that identifies a payload on a robot, predict its
accuracy, write it as CSV or a trajectory_msgs/JointTrajectory YAML, and (``--publish``)
send it to a joint_trajectory_controller. Argument parsing and output only: the design is
:mod:`fayet_ros.excite.design` and :mod:`fayet_ros.excite.static`, the files
:mod:`fayet_ros.excite.trajectory`, ROS :mod:`fayet_ros.ros.excite` (imported only with
``--publish``). Errors: one line ``error: ...``, exit status 1 (2 for bad options).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import json
import sys
from typing import Any

import numpy as np

from fayet_ros.bag.errors import BagError
from fayet_ros.cli.options import CliError, Parser
from fayet_ros.core.uncertainty import IDENTIFIED_COM, IDENTIFIED_INERTIA, IDENTIFIED_MASS
from fayet_ros.excite import trajectory
from fayet_ros.excite.design import DesignSettings, design_motion, example_motion, prediction_of
from fayet_ros.excite.information import GRAVITY, DesignError, WrenchNoise, payload_guess
from fayet_ros.excite.limits import Limits, check_limits
from fayet_ros.excite.static import static_motion, static_poses
from fayet_ros.excite.trajectory import TrajectoryError
from fayet_ros.robot.model import Chain, RobotError, RobotModel

__all__ = ['main', 'parser', 'DEFAULT_RANGE', 'ACCELERATION_PER_VELOCITY']

#: --range default [rad]: the motion stays this close to the start unless told otherwise
DEFAULT_RANGE = 1.0
#: --max-acceleration default per joint: this times the speed limit used [1/s] (the speed
#: limit is reached from rest in no less than 0.5 s; URDF has no acceleration limits)
ACCELERATION_PER_VELOCITY = 2.0


def parser() -> argparse.ArgumentParser:
    p = Parser(
        prog='fayet_excite',
        description='Design the motion that identifies the payload on a robot best in a given '
        'time, under its limits, predict the accuracy it gives, and write it as a CSV or a '
        'trajectory_msgs/JointTrajectory (YAML), or send it to a joint_trajectory_controller.',
    )
    robot = p.add_argument_group('the robot')
    robot.add_argument('--urdf', metavar='FILE', help='the robot description (URDF)')
    robot.add_argument(
        '--robot-description',
        metavar='BAG',
        help="the URDF from a recording's latched /robot_description (std_msgs/String)",
    )
    robot.add_argument(
        '--base-frame', metavar='F', help="the fixed frame W, z up (default: the URDF's root)"
    )
    robot.add_argument(
        '--body-frame', metavar='F', help="the sensor's link B, as in fayet_identify"
    )
    robot.add_argument(
        '--list-joints',
        action='store_true',
        help="print the chain's joints base to tip with their limits, and stop",
    )
    robot.add_argument(
        '--start',
        type=float,
        nargs='+',
        metavar='Q',
        help="joint positions (rad, m) in the chain's order, base to tip: where the motion "
        'starts and ends, at rest',
    )
    motion = p.add_argument_group('the motion')
    motion.add_argument('--duration', type=float, metavar='S', help='seconds (default 30)')
    motion.add_argument(
        '--rate',
        type=float,
        default=100.0,
        metavar='HZ',
        help='output samples per second (default 100)',
    )
    motion.add_argument(
        '--static',
        type=int,
        metavar='N',
        help='N static poses instead (mass, COM and offset only), spreading gravity over the '
        "sensor's sphere, joined by smooth moves; the duration follows from N and --dwell",
    )
    motion.add_argument(
        '--dwell',
        type=float,
        default=3.0,
        metavar='S',
        help='seconds at each static pose (default 3)',
    )
    limits = p.add_argument_group('limits (held at every instant, not only at the samples)')
    limits.add_argument(
        '--range',
        type=float,
        nargs='+',
        metavar='RAD',
        help=f'largest excursion from the start, one value or one per joint (default '
        f"{DEFAULT_RANGE:g}); the URDF's position limits hold too",
    )
    limits.add_argument(
        '--max-velocity', type=float, nargs='+', metavar='V', help='per joint, rad/s or m/s'
    )
    limits.add_argument(
        '--velocity-scale',
        type=float,
        default=0.5,
        metavar='S',
        help="the URDF's velocity limits times this, where --max-velocity is not given "
        '(default 0.5)',
    )
    limits.add_argument(
        '--max-acceleration',
        type=float,
        nargs='+',
        metavar='A',
        help=f'per joint, rad/s^2 or m/s^2 (default {ACCELERATION_PER_VELOCITY:g}/s times the '
        'speed limit: full speed from rest in 0.5 s; a URDF has no acceleration limits)',
    )
    limits.add_argument(
        '--min-height',
        type=float,
        metavar='M',
        help="the body frame's origin stays this high above the base frame's z = 0 (m)",
    )
    model = p.add_argument_group('the identification it is designed for')
    model.add_argument(
        '--noise',
        type=float,
        nargs=2,
        metavar=('F', 'T'),
        default=(0.2, 0.01),
        help="the F/T sensor's noise per axis, N and N m (default 0.2 0.01)",
    )
    model.add_argument(
        '--wrench-rate',
        type=float,
        default=1000.0,
        metavar='HZ',
        help='wrench samples per second (default 1000)',
    )
    model.add_argument(
        '--payload',
        type=float,
        nargs=4,
        metavar=('MASS', 'CX', 'CY', 'CZ'),
        default=(1.0, 0.0, 0.0, 0.0),
        help='a guess of the payload: kg, its COM in the body frame, m (default 1 kg at the '
        "body frame's origin)",
    )
    model.add_argument(
        '--gravity', type=float, nargs=3, metavar=('GX', 'GY', 'GZ'), help='default 0 0 -9.81'
    )
    out = p.add_argument_group('output')
    out.add_argument(
        '--out',
        action='append',
        metavar='FILE',
        help='FILE.csv (t, then one column per joint) or FILE.yaml (a '
        'trajectory_msgs/JointTrajectory); may be given twice',
    )
    out.add_argument('--json', action='store_true', help='print one JSON object on stdout')
    ros = p.add_argument_group('execution on a ROS 2 robot')
    ros.add_argument(
        '--publish',
        metavar='TOPIC',
        help="send the trajectory to a joint_trajectory_controller's topic (e.g. "
        '/joint_trajectory_controller/joint_trajectory); only with --yes, and only when '
        '/joint_states are at the start',
    )
    ros.add_argument('--yes', action='store_true', help='the robot may move')
    ros.add_argument(
        '--joint-states',
        default='/joint_states',
        metavar='TOPIC',
        help='where the robot reports its joints (default /joint_states)',
    )
    ros.add_argument(
        '--tolerance',
        type=float,
        default=0.01,
        metavar='RAD',
        help='how far from the start the robot may be (rad or m, default 0.01)',
    )
    ros.add_argument(
        '--wait',
        type=float,
        default=10.0,
        metavar='S',
        help='seconds to wait for the robot and the controller (default 10)',
    )
    return p


def _model(args: argparse.Namespace) -> tuple[RobotModel, str]:
    from fayet_ros.robot.urdf import load_urdf, parse_urdf

    if (args.urdf is None) == (args.robot_description is None):
        raise CliError('give the robot as --urdf FILE or as --robot-description BAG')
    if args.urdf is not None:
        return load_urdf(args.urdf), args.urdf
    from fayet_ros.bag.messages import ROBOT_DESCRIPTION
    from fayet_ros.bag.robot_messages import read_string

    text = read_string(args.robot_description, ROBOT_DESCRIPTION)
    if text is None:
        raise CliError(f'no {ROBOT_DESCRIPTION} (std_msgs/String) in {args.robot_description}')
    return parse_urdf(text, source=f"{args.robot_description}'s {ROBOT_DESCRIPTION}"), (
        f'{args.robot_description}:{ROBOT_DESCRIPTION}'
    )


def _chain(model: RobotModel, args: argparse.Namespace) -> Chain:
    if args.body_frame is None:
        raise CliError("give --body-frame (the sensor's link)")
    return model.chain(args.base_frame or model.root, args.body_frame)


def _per_joint(values: Sequence[float] | None, chain: Chain, option: str) -> np.ndarray | None:
    if values is None:
        return None
    k = len(chain.actuated)
    v = np.asarray(values, dtype=np.float64)
    if v.size == 1 and option == '--range':
        v = np.full(k, v[0])
    if v.size != k:
        raise CliError(
            f'{option}: expected {k} values ({", ".join(chain.actuated)}), got {v.size}'
        )
    if not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise CliError(f'{option}: expected values > 0, got {list(values)}')
    return v


def _joint_limits(chain: Chain) -> dict[str, Any]:
    """Per actuated joint: its URDF type and limits (a mimic's leader gives its own)."""
    out: dict[str, Any] = {}
    for joint in chain.joints:
        if joint.moving and joint.mimic is None:
            out[joint.name] = joint
    return out


def limits_of(chain: Chain, start: np.ndarray, args: argparse.Namespace) -> Limits:
    """The limits of the options and the URDF (option help texts)."""
    joints = _joint_limits(chain)
    rng = _per_joint(args.range, chain, '--range')
    rng = np.full(len(start), DEFAULT_RANGE) if rng is None else rng
    vmax = _per_joint(args.max_velocity, chain, '--max-velocity')
    amax = _per_joint(args.max_acceleration, chain, '--max-acceleration')
    if not args.velocity_scale > 0:
        raise CliError(f'--velocity-scale must be > 0, got {args.velocity_scale}')
    lower, upper, velocity = start - rng, start + rng, np.zeros(len(start))
    for i, name in enumerate(chain.actuated):
        lim = joints[name].limit
        bounded = joints[name].type != 'continuous' and lim is not None
        if bounded and lim.lower is not None and lim.upper is not None:
            lower[i], upper[i] = max(lower[i], lim.lower), min(upper[i], lim.upper)
        if vmax is not None:
            velocity[i] = vmax[i]
        elif lim is not None and lim.velocity is not None and lim.velocity > 0:
            velocity[i] = lim.velocity * args.velocity_scale
        else:
            raise CliError(f'joint {name} has no velocity limit in the URDF: give --max-velocity')
    accel = ACCELERATION_PER_VELOCITY * velocity if amax is None else amax
    if args.min_height is not None and not np.isfinite(args.min_height):
        raise CliError(f'--min-height must be finite, got {args.min_height}')
    outside = [n for n, s, lo, hi in zip(chain.actuated, start, lower, upper, strict=True)
               if not lo <= s <= hi]  # fmt: skip
    if outside:
        raise CliError(f"--start is outside the URDF's position limits of {', '.join(outside)}")
    return Limits(lower, upper, velocity, accel, args.min_height)


def _list_joints(chain: Chain) -> str:
    def num(x: float | None) -> str:
        return '-' if x is None else f'{x:g}'

    lines = [f'joints from {chain.base} to {chain.tip} (the order of --start):']
    for i, (name, joint) in enumerate(_joint_limits(chain).items()):
        lim = joint.limit
        lo, hi, v = (None, None, None) if lim is None else (lim.lower, lim.upper, lim.velocity)
        if joint.type == 'continuous':
            lo = hi = None
        lines.append(
            f'  {i + 1}. {name} ({joint.type}): position {num(lo)} .. {num(hi)}, velocity {num(v)}'
        )
    return '\n'.join(lines)


def _identified(p: Any, body: Any) -> dict[str, bool]:
    """What the prediction says the data will identify, by the thresholds of
    :mod:`fayet_ros.core.uncertainty` at the payload guess."""
    r_g = float(np.sqrt(np.trace(body.inertia) / (2 * body.mass)))
    return {
        'mass': bool(p.mass < IDENTIFIED_MASS * body.mass),
        'com': bool(np.linalg.norm(p.com) < IDENTIFIED_COM * r_g),
        'inertia': bool(
            np.linalg.norm(p.inertia) < IDENTIFIED_INERTIA * np.linalg.norm(body.inertia)
        ),  # fmt: skip
    }


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        return _run(args)
    except (CliError, DesignError, TrajectoryError, RobotError, BagError) as err:
        sys.stderr.write(f'error: {err}\n')
        return 1


def _run(args: argparse.Namespace) -> int:
    model, source = _model(args)
    chain = _chain(model, args)
    if args.list_joints:
        print(_list_joints(chain))
        return 0
    k = len(chain.actuated)
    if k == 0:
        raise CliError(f'no moving joint between {chain.base} and {chain.tip}')
    if args.start is None or len(args.start) != k:
        got = 'none' if args.start is None else len(args.start)
        raise CliError(f'--start: expected {k} positions ({", ".join(chain.actuated)}), got {got}')
    start = np.asarray(args.start, dtype=np.float64)
    if args.publish is not None and not args.yes:
        raise CliError(
            '--publish moves the robot: add --yes once the motion is checked (simulate it '
            'first: --out FILE.csv, then fayet_simulate --scenario arm --trajectory FILE.csv '
            'for the bundled arm)'
        )
    for option, value in (('--rate', args.rate), ('--tolerance', args.tolerance),
                          ('--wait', args.wait)):  # fmt: skip
        if not value > 0:
            raise CliError(f'{option} must be > 0, got {value}')
    limits = limits_of(chain, start, args)
    gravity = GRAVITY if args.gravity is None else tuple(args.gravity)
    noise = WrenchNoise(args.noise[0], args.noise[1], args.wrench_rate)
    body = payload_guess(args.payload[0], args.payload[1:])
    if args.static is not None:
        if args.duration is not None:
            raise CliError('--duration does not apply to --static (it follows from N, --dwell)')
        poses = static_poses(chain, start, limits, args.static, noise=noise, gravity=gravity)
        motion: Any = static_motion(chain, start, poses, limits, dwell=args.dwell)
        # whole samples at the output rate: the last dwell is stretched to fill the last one
        check = check_limits(chain, motion, limits, derivative_bounds=motion.derivative_bounds())
        prediction = prediction_of(chain, motion, body, noise, gravity=gravity)
        design: dict[str, Any] = {'kind': 'static', 'poses': int(args.static),
                                  'dwell': args.dwell}  # fmt: skip
        duration = motion.duration
    else:
        duration = 30.0 if args.duration is None else args.duration
        if not duration > 0:
            raise CliError(f'--duration must be > 0, got {duration}')
        duration = round(duration * args.rate) / args.rate
        settings = DesignSettings(duration=duration)
        result = design_motion(
            chain, start, limits, settings=settings, noise=noise, body=body, gravity=gravity
        )
        motion, check, prediction = result.motion, result.check, result.prediction
        design = {
            'kind': 'fourier',
            'criterion': settings.criterion,
            'harmonics_hz': [settings.min_frequency, settings.max_frequency],
            'seconds': result.seconds,
            'iterations': result.iterations,
        }
    if not check.ok:
        raise DesignError('the motion breaks a limit: ' + '; '.join(check.violations))
    example = example_motion(start, limits)
    example_check = check_limits(chain, example, limits)
    example_prediction = prediction_of(chain, example, body, noise, duration=duration,
                                       gravity=gravity)  # fmt: skip
    samples = trajectory.sample(_Padded(motion, args.rate), chain.actuated, args.rate)
    written = [(path, trajectory.write(samples, path)) for path in args.out or []]
    report = {
        'robot': source,
        'base_frame': chain.base,
        'body_frame': chain.tip,
        'joints': list(chain.actuated),
        'start': start.tolist(),
        'duration': float(samples.t[-1]),
        'rate': args.rate,
        'samples': int(samples.t.size),
        'limits': trajectory.limits_json(limits),
        **trajectory.check_json(check),
        'payload': {'mass': body.mass, 'com': body.com.tolist()},
        'noise': {'force': noise.force, 'torque': noise.torque, 'rate': noise.rate},
        'predicted_std': trajectory.prediction_json(prediction),
        'identified': _identified(prediction, body),
        'design': design,
        'example': {
            'motion': 'README: Fourier series, 5 harmonics of 0.1 Hz, scaled into the limits',
            **trajectory.check_json(example_check),
            'predicted_std': trajectory.prediction_json(example_prediction),
        },
        'out': [{'file': path, 'format': kind} for path, kind in written],
    }
    if args.json:
        print(json.dumps(report))
    else:
        print(_summary(report))
    if args.publish is not None:
        from fayet_ros.ros import excite as publish  # rclpy: only here

        return publish.run(
            samples,
            topic=args.publish,
            joint_states=args.joint_states,
            tolerance=args.tolerance,
            wait=args.wait,
        )
    return 0


class _Padded:
    """A motion lengthened at rest to a whole number of samples at ``rate``."""

    def __init__(self, motion: Any, rate: float) -> None:
        self.motion = motion
        self.duration = float(np.ceil(motion.duration * rate - 1e-6) / rate)

    def sample(self, t: Any, order: int = 2) -> list[np.ndarray]:
        t = np.asarray(t, dtype=np.float64)
        out = self.motion.sample(np.minimum(t, self.motion.duration), order)
        after = t > self.motion.duration
        for d in range(1, len(out)):
            out[d][after] = 0.0
        return out


def _summary(r: dict[str, Any]) -> str:
    p, e = r['predicted_std'], r['example']['predicted_std']

    def pair(key: str, scale: float, unit: str) -> str:
        a, b = p[key], e[key]
        if a is None:
            return f'not identified (example: {"-" if b is None else f"{scale * b:.3g} {unit}"})'
        tail = '' if b is None else f', the README example {scale * b:.3g} {unit}'
        return f'{scale * a:.3g} {unit}{tail}'

    lines = [
        f'{r["design"]["kind"]} motion of {r["duration"]:g} s for {", ".join(r["joints"])} '
        f'({r["samples"]} samples at {r["rate"]:g} Hz)',
        f'  peak speed    {" ".join(f"{v:.3g}" for v in r["peak_velocity"])} (limits '
        f'{" ".join(f"{v:.3g}" for v in r["limits"]["velocity"])})',
        f'  peak accel.   {" ".join(f"{v:.3g}" for v in r["peak_acceleration"])} (limits '
        f'{" ".join(f"{v:.3g}" for v in r["limits"]["acceleration"])})',
        f"  lowest {r['body_frame']} {r['lowest_height']:.3f} m above {r['base_frame']}'s z = 0",
        f'  predicted std: mass {pair("mass", 1e3, "g")}',
        f'                 COM {pair("com_rms", 1e3, "mm")}',
        f'                 inertia {pair("inertia_relative", 100, "%")}',
    ]
    if 'seconds' in r['design']:
        lines.append(f'  designed in {r["design"]["seconds"]:.1f} s')
    lines += [f'wrote {o["file"]} ({o["format"]})' for o in r['out']]
    return '\n'.join(lines)
