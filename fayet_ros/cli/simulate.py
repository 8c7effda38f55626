"""``fayet_simulate``: the analytic simulator's scenarios (payload, paper, arm) written as a
rosbag2 with the true parameters. Argument parsing and checks only: the simulation is
:mod:`fayet_ros.sim`, the writing :mod:`fayet_ros.pipeline.offline`.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import replace
import sys
from typing import Any

import numpy as np

from fayet_ros import bag
from fayet_ros.cli.options import (
    EXIT_ERROR,
    EXIT_OK,
    CliError,
    Parser,
    UsageError,
    gravity_of,
    usage_error,
)
from fayet_ros.core.inertia import InertialParameters, box, check_consistency, composite
from fayet_ros.pipeline.recordings import write_arm_recording, write_recording
from fayet_ros.robot.model import RobotError

__all__ = ['simulate_main', 'simulate_parser']


#: Seconds each scenario of ``fayet_simulate`` records without ``--duration``
DURATIONS = {'payload': 30.0, 'paper': 1.0, 'arm': 40.0}


def simulate_parser() -> argparse.ArgumentParser:
    p = Parser(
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
        gravity=gravity_of(args.gravity),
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
        gravity = gravity_of(args.gravity)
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
