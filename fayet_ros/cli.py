"""Command-line front ends: ``fayet_identify`` (offline identification of a rosbag2) and
``fayet_simulate`` (the analytic simulator). Only argument parsing, calls into the core and
the mapping of errors to one line ``error: ...`` with exit status 1.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass, field
import json
import sys
import time
from typing import NoReturn

import numpy as np

from fayet_ros import bag
from fayet_ros.estimator import Estimator, EstimatorSettings
from fayet_ros.inertia import InertialParameters, check_consistency
from fayet_ros.kinematics import Preprocessor, PreprocessSettings

__all__ = ['identify_main', 'simulate_main', 'identify_bag', 'Identification']

POSE_TYPE = 'geometry_msgs/msg/PoseStamped'
WRENCH_TYPE = 'geometry_msgs/msg/WrenchStamped'
TRUTH_TOPIC = '/ground_truth/inertia'


class CliError(Exception):
    """A user-facing error: printed as one line ``error: ...``, exit status 1."""


class _Parser(argparse.ArgumentParser):
    # argparse prints the usage and a message; keep the promise of one line on stderr
    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f'error: {message} (see {self.prog} --help)\n')
        raise SystemExit(2)


# ---------------------------------------------------------------------- identification
@dataclass
class Identification:
    """Outcome of :func:`identify_bag`."""

    parameters: InertialParameters | None
    H: np.ndarray | None
    samples: int
    rejected: dict[str, int]
    duration: float
    iterations: int
    residual_rms: float
    pose_topic: str
    wrench_topic: str
    history: list[tuple[float, InertialParameters]] = field(default_factory=list)
    messages: tuple[int, int] = (0, 0)
    truth: InertialParameters | None = None  # from /ground_truth/inertia, if the bag has it
    events: dict[str, int] = field(default_factory=dict)
    uncertainty: object | None = None  # fayet_ros.uncertainty.Uncertainty
    H_unconstrained: np.ndarray | None = None
    force_weight: float = 1.0


def _pick_topic(topics: list[bag.TopicInfo], msgtype: str, given: str | None, what: str) -> str:
    listing = ', '.join(f'{t.name} [{t.msgtype}]' for t in topics) or 'none'
    if given is not None:
        match = [t for t in topics if t.name == given]
        if not match:
            raise CliError(f'no topic {given!r} in the bag; topics: {listing}')
        if match[0].msgtype != msgtype:
            raise CliError(f'topic {given!r} has type {match[0].msgtype}, expected {msgtype}')
        return given
    candidates = [t.name for t in topics if t.msgtype == msgtype]
    if not candidates:
        raise CliError(f'no {msgtype} topic in the bag ({what} stream); topics: {listing}')
    if len(candidates) > 1:
        raise CliError(
            f'{len(candidates)} {msgtype} topics in the bag ({", ".join(candidates)}); '
            f'choose one with --{what}-topic'
        )
    return candidates[0]


def _check_frames(pose_frame: str, wrench_frame_id: str, wrench_frame: str) -> None:
    # the wrench's header frame_id says which axes it is in; a mismatch with the chosen
    # convention is the most common way to get a wrong estimate, so say it
    if wrench_frame == 'body' and wrench_frame_id and wrench_frame_id == pose_frame:
        sys.stderr.write(
            f"warning: the wrench is stamped in {wrench_frame_id!r}, the pose's parent frame; "
            'if it is expressed in world axes, use --wrench-frame world\n'
        )
    elif (
        wrench_frame == 'world'
        and wrench_frame_id
        and pose_frame
        and (wrench_frame_id != pose_frame)
    ):
        sys.stderr.write(
            f'warning: --wrench-frame world, but the wrench is stamped in {wrench_frame_id!r} '
            f'and the pose in {pose_frame!r}\n'
        )


def identify_bag(
    path: str,
    *,
    pose_topic: str | None = None,
    wrench_topic: str | None = None,
    preprocess: PreprocessSettings = PreprocessSettings(),
    estimator: EstimatorSettings = EstimatorSettings(),
    window: float | None = None,
    progress: bool = False,
) -> Identification:
    """Stream a bag through the preprocessor and the estimator and solve at the end; with
    ``window`` [s], also every ``window`` seconds of data, as the node does (the estimate
    over time, in ``history``)."""
    with bag.Bag(path) as opened:
        return _identify_open_bag(
            opened, pose_topic, wrench_topic, preprocess, estimator, window, progress
        )


def _identify_open_bag(
    opened: bag.Bag,
    pose_topic: str | None,
    wrench_topic: str | None,
    preprocess: PreprocessSettings,
    estimator: EstimatorSettings,
    window: float | None,
    progress: bool,
) -> Identification:
    topics = opened.topics
    pose_topic = _pick_topic(topics, POSE_TYPE, pose_topic, 'pose')
    wrench_topic = _pick_topic(topics, WRENCH_TYPE, wrench_topic, 'wrench')
    total = sum(t.count for t in topics if t.name in (pose_topic, wrench_topic))
    pre = Preprocessor(preprocess)
    est = Estimator(estimator)
    history: list[tuple[float, InertialParameters]] = []
    next_solve = np.inf if window is None else window
    done = 0
    t_start = time.monotonic()

    def feed(samples) -> None:
        nonlocal next_solve
        start, n = 0, len(samples)
        while start < n:
            # up to the sample where the data time reaches the next window's end
            cum = est.sums.duration + np.cumsum(samples.weights[start:])
            stop = min(start + int(np.searchsorted(cum, next_solve)) + 1, n)
            sl = slice(start, stop)
            est.update(samples.Psi[sl], samples.Gamma[sl], samples.weights[sl])
            start = stop
            if est.sums.duration >= next_solve and est.sums.count >= 20:
                est.solve()
                next_solve = est.sums.duration + window
                if est.parameters is not None:
                    history.append((est.sums.duration, est.parameters))

    frames_checked = False
    for chunk in opened.iter_chunks(pose_topic=pose_topic, wrench_topic=wrench_topic):
        p, w = chunk.pose, chunk.wrench
        if not frames_checked and len(p) and len(w):
            frames_checked = True
            _check_frames(p.frame_id, w.frame_id, preprocess.wrench_frame)
        pre.push_poses(p.stamps, p.positions, p.quaternions)
        pre.push_wrenches(w.stamps, w.forces, w.torques)
        feed(pre.step())
        done += len(p) + len(w)
        if progress and total:
            rate = done / max(time.monotonic() - t_start, 1e-9)
            sys.stderr.write(
                f'\r{100 * done / total:5.1f} % of {total} messages ({rate:,.0f} msg/s)'
            )
    feed(pre.finish())
    if progress and total:
        sys.stderr.write('\n')
    result = est.solve() if est.sums.count else None
    if est.parameters is not None and (not history or history[-1][0] < est.sums.duration):
        history.append((est.sums.duration, est.parameters))
    return Identification(
        parameters=est.parameters,
        H=est.H,
        samples=est.sums.count,
        rejected={k: v for k, v in sorted(pre.rejected.items()) if v},
        duration=est.sums.duration,
        iterations=result.iterations if result else 0,
        residual_rms=est.residual_rms,
        pose_topic=pose_topic,
        wrench_topic=wrench_topic,
        history=history,
        messages=pre.received,
        truth=_truth(opened),
        events={k: v for k, v in sorted(pre.events.items()) if v},
        uncertainty=est.uncertainty(),
        H_unconstrained=est.result.H if est.result else None,
        force_weight=est.force_weight,
    )


def _errors(est: InertialParameters, truth: InertialParameters) -> dict[str, float]:
    return {
        'mass_rel': abs(est.mass - truth.mass) / truth.mass,
        'com_m': float(np.linalg.norm(est.com - truth.com)),
        'inertia_rel': float(
            np.linalg.norm(est.inertia - truth.inertia) / np.linalg.norm(truth.inertia)
        ),
    }


def _truth(opened: bag.Bag) -> InertialParameters | None:
    rec = opened.read_inertia(topic=TRUTH_TOPIC)
    if rec is None:
        return None
    return InertialParameters(rec.mass, rec.com, rec.inertia)


def _report_json(res: Identification, truth: InertialParameters | None) -> dict:
    p = res.parameters
    consistency = check_consistency(res.H) if res.H is not None else None
    out = {
        'mass': p.mass if p else None,
        'com': p.com.tolist() if p else None,
        'inertia': p.inertia.tolist() if p else None,
        'principal_moments': p.principal_moments.tolist() if p else None,
        'pseudo_inertia': res.H.tolist() if res.H is not None else None,
        'samples': res.samples,
        'rejected': int(sum(res.rejected.values())),
        'rejected_by_cause': res.rejected,
        'physically_consistent': bool(consistency.consistent) if consistency else False,
        'duration': res.duration,
        'cg_iterations': res.iterations,
        'residual_rms': res.residual_rms,
        'pose_topic': res.pose_topic,
        'wrench_topic': res.wrench_topic,
        'messages': {'pose': res.messages[0], 'wrench': res.messages[1]},
        'events': res.events,
        'force_weight': res.force_weight,
    }
    if res.H_unconstrained is not None and res.H is not None:
        H_u = res.H_unconstrained
        out['unconstrained'] = {
            'pseudo_inertia': H_u.tolist(),
            'physically_consistent': bool(check_consistency(H_u).consistent),
            'distance': float(np.linalg.norm(res.H - H_u) / np.linalg.norm(res.H)),
        }
    u = res.uncertainty
    if u is not None:
        finite = np.isfinite(u.std_mass)
        out['std'] = {
            'mass': float(u.std_mass) if finite else None,
            'com': u.std_com.tolist() if finite else None,
            'inertia': u.std_inertia.tolist() if finite else None,
        }
        out['excitation'] = {
            'condition': u.condition,
            'unexcited': list(u.unexcited),
            'identified': {k: bool(v) for k, v in u.identified.items()},
            'blocks': u.blocks,
        }
    if truth is not None:
        out['truth'] = {
            'mass': truth.mass,
            'com': truth.com.tolist(),
            'inertia': truth.inertia.tolist(),
        }
        if p is not None:
            out['error'] = _errors(p, truth)
    return out


def _fmt_vec(v: np.ndarray, scale: float = 1.0, digits: int = 5) -> str:
    return '[' + ', '.join(f'{scale * x:+.{digits}f}' for x in v) + ']'


def _report_table(res: Identification, truth: InertialParameters | None) -> str:
    p = res.parameters
    lines = [
        f'topics        pose {res.pose_topic}, wrench {res.wrench_topic}',
        f'samples       {res.samples} used over {res.duration:.2f} s, '
        f'{sum(res.rejected.values())} rejected'
        + (
            ' (' + ', '.join(f'{k} {v}' for k, v in res.rejected.items()) + ')'
            if res.rejected
            else ''
        ),
        f'solver        {res.iterations} CG iterations, residual RMS {res.residual_rms:.4g}',
    ]
    if p is None:
        lines.append('estimate      none (no mass could be identified from these data)')
        return '\n'.join(lines)
    consistent = check_consistency(res.H).consistent
    lines.append(
        f'consistent    {"yes" if consistent else "NO"} (H positive definite, triangle inequality)'
    )
    lines.append('')
    header = f'{"":14s}{"estimate":>36s}'
    if truth is not None:
        header += f'{"truth":>36s}{"error":>14s}'
    lines.append(header)
    err = _errors(p, truth) if truth is not None else None
    u = res.uncertainty
    rows = [
        (
            'mass [kg]',
            f'{p.mass:.6f}',
            truth and f'{truth.mass:.6f}',
            err and f'{100 * err["mass_rel"]:.4f} %',
        ),
        (
            'com [mm]',
            _fmt_vec(p.com, 1e3, 3),
            truth and _fmt_vec(truth.com, 1e3, 3),
            err and f'{1e3 * err["com_m"]:.4f} mm',
        ),
        (
            'moments [kg m2]',
            _fmt_vec(p.principal_moments, 1.0, 6),
            truth and _fmt_vec(truth.principal_moments, 1.0, 6),
            err and f'{100 * err["inertia_rel"]:.4f} %',
        ),
    ]
    for name, est, tru, e in rows:
        line = f'{name:14s}{est:>36s}'
        if truth is not None:
            line += f'{tru:>36s}{e:>14s}'
        lines.append(line)
    lines.append('')
    if u is not None and np.isfinite(u.std_mass):
        lines.append(
            f'std           mass {u.std_mass:.2e} kg, com {_fmt_vec(u.std_com, 1e3, 4)} mm, '
            f'inertia (max entry) {u.std_inertia.max():.2e} kg m2'
        )
    if u is not None:
        lines.append(
            'identified    '
            + ', '.join(f'{k} {"yes" if v else "NO"}' for k, v in u.identified.items())
            + f' (condition {u.condition:.3g})'
        )
        for text in u.unexcited:
            lines.append(f'not excited   {text}')
    if res.H_unconstrained is not None and not check_consistency(res.H_unconstrained).consistent:
        dist = np.linalg.norm(res.H - res.H_unconstrained) / np.linalg.norm(res.H)
        lines.append(
            f'constrained   the least-squares H was not positive definite; the '
            f'consistent one differs by {100 * dist:.2f} %'
        )
    if res.events:
        lines.append('events        ' + ', '.join(f'{k} {v}' for k, v in res.events.items()))
    lines.append('')
    lines.append('inertia about the COM, B axes [kg m2]:')
    lines.extend('  ' + _fmt_vec(row, 1.0, 7) for row in p.inertia)
    lines.append('pseudo-inertia H (Fayet global inertia):')
    lines.extend('  ' + _fmt_vec(row, 1.0, 7) for row in res.H)
    if err is not None:
        lines.append('(inertia error: Frobenius norm of the difference, relative)')
    return '\n'.join(lines)


def _plot(res: Identification, truth: InertialParameters | None, path: str) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    if not res.history:
        raise CliError('nothing to plot: no estimate was made')
    t = np.array([h[0] for h in res.history])
    mass = np.array([h[1].mass for h in res.history])
    com = np.array([h[1].com for h in res.history]) * 1e3
    mom = np.array([h[1].principal_moments for h in res.history])
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 8))
    axes[0].plot(t, mass, label='estimate')
    axes[0].set_ylabel('mass [kg]')
    for i, name in enumerate('xyz'):
        axes[1].plot(t, com[:, i], label=f'c_{name}')
        axes[2].plot(t, mom[:, i], label=f'I_{i + 1}')
    axes[1].set_ylabel('COM [mm]')
    axes[2].set_ylabel('principal moments [kg m²]')
    axes[2].set_xlabel('data time [s]')
    if truth is not None:
        axes[0].axhline(truth.mass, color='k', ls='--', lw=0.8, label='truth')
        for i in range(3):
            axes[1].axhline(truth.com[i] * 1e3, color=f'C{i}', ls='--', lw=0.8)
            axes[2].axhline(truth.principal_moments[i], color=f'C{i}', ls='--', lw=0.8)
    for ax in axes:
        ax.legend(loc='best', fontsize='small')
        ax.grid(True, alpha=0.3)
    fig.suptitle(f'fayet_identify: estimate per window ({res.samples} samples)')
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _gravity(values: Sequence[float] | None) -> tuple[float, float, float]:
    return (0.0, 0.0, -9.81) if values is None else tuple(values)


def identify_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog='fayet_identify',
        description='Identify mass, centre of mass and inertia of a rigid body from a rosbag2 '
        'recording of its pose (geometry_msgs/PoseStamped) and the wrench on it '
        '(geometry_msgs/WrenchStamped).',
    )
    p.add_argument('bag', help='rosbag2 directory (mcap or sqlite3 storage)')
    p.add_argument('--pose-topic', help='PoseStamped topic (default: the only one in the bag)')
    p.add_argument('--wrench-topic', help='WrenchStamped topic (default: the only one)')
    p.add_argument(
        '--wrench-frame',
        choices=('body', 'world'),
        default='body',
        help='axes of the wrench: body (F/T sensor, default) or world (force plate)',
    )
    p.add_argument(
        '--reaction',
        action='store_true',
        help='the sensor reports the wrench the body applies to it (sign flipped)',
    )
    p.add_argument(
        '--gravity',
        nargs=3,
        type=float,
        metavar=('GX', 'GY', 'GZ'),
        help='gravitational acceleration in the world frame (default 0 0 -9.81)',
    )
    p.add_argument(
        '--cutoff',
        type=float,
        default=PreprocessSettings.cutoff,
        help='low-pass cutoff in Hz applied to both sides of the equation '
        f'(default {PreprocessSettings.cutoff:g}; 0 = off, for noise-free data)',
    )
    p.add_argument(
        '--window',
        type=float,
        default=1.0,
        help='with --plot: re-solve every WINDOW seconds of data (default 1)',
    )
    p.add_argument('--json', action='store_true', help='print one JSON object on stdout')
    p.add_argument('--plot', metavar='FILE.png', help='plot the estimate over time')
    p.add_argument(
        '--progress',
        choices=('auto', 'always', 'never'),
        default='auto',
        help='progress on stderr (auto: when stderr is a terminal)',
    )
    return p


def identify_main(argv: Sequence[str] | None = None) -> int:
    args = identify_parser().parse_args(argv)
    try:
        if not (args.window > 0):
            raise CliError(f'--window must be > 0 s, got {args.window}')
        try:
            settings = PreprocessSettings(
                wrench_frame=args.wrench_frame,
                wrench_sign=-1.0 if args.reaction else 1.0,
                gravity=_gravity(args.gravity),
                cutoff=args.cutoff,
            )
        except ValueError as err:
            raise CliError(str(err)) from err
        progress = args.progress == 'always' or (args.progress == 'auto' and sys.stderr.isatty())
        res = identify_bag(
            args.bag,
            pose_topic=args.pose_topic,
            wrench_topic=args.wrench_topic,
            preprocess=settings,
            window=args.window if args.plot else None,
            progress=progress,
        )
        if res.samples == 0:
            raise CliError(
                f'no usable samples: {res.messages[0]} pose and {res.messages[1]} wrench '
                'messages, none aligned (rejected: '
                + (', '.join(f'{k} {v}' for k, v in res.rejected.items()) or 'none')
                + ')'
            )
        truth = res.truth
        if args.plot:
            _plot(res, truth, args.plot)
        if args.json:
            json.dump(_report_json(res, truth), sys.stdout)
            sys.stdout.write('\n')
        else:
            print(_report_table(res, truth))
    except (CliError, bag.BagError, OSError) as err:
        sys.stderr.write(f'error: {err}\n')
        return 1
    except KeyboardInterrupt:
        sys.stderr.write('error: interrupted\n')
        return 130
    return 0


# ---------------------------------------------------------------------- simulation
def simulate_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog='fayet_simulate',
        description='Analytic simulator: writes a rosbag2 with /pose, /wrench and the true '
        'parameters on /ground_truth/inertia.',
    )
    p.add_argument('out', help='output bag directory (must not exist)')
    p.add_argument(
        '--scenario',
        choices=('payload', 'seed'),
        default='payload',
        help='payload: a 2 kg tool under sum-of-sines excitation (default); seed: '
        "the seed's parallelepiped driven by a constant force at a corner",
    )
    p.add_argument(
        '--force', type=float, default=1.0, help='seed scenario: force magnitude in N (default 1)'
    )
    p.add_argument('--duration', type=float, help='seconds (payload 30, seed 1)')
    p.add_argument('--pose-rate', type=float, help='Hz (payload 200, seed 1000)')
    p.add_argument('--wrench-rate', type=float, help='Hz (payload 1000, seed 1000)')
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
    return p


def recording_to_bag(rec, path: str, *, storage: str = 'mcap') -> None:
    """Write a :class:`fayet_ros.simulate.Recording` as a rosbag2."""
    wrench_frame_id = 'body' if rec.wrench_frame == 'body' else 'world'
    bag.write_bag(
        path,
        pose=bag.PoseArrays(rec.pose_stamps, rec.positions, rec.quaternions, 'world'),
        wrench=bag.WrenchArrays(rec.wrench_stamps, rec.forces, rec.torques, wrench_frame_id),
        inertia=bag.InertiaRecord(
            int(rec.pose_stamps[0]), 'body', rec.truth.mass, rec.truth.com, rec.truth.inertia
        ),
        storage=storage,
    )


def simulate_main(argv: Sequence[str] | None = None) -> int:
    args = simulate_parser().parse_args(argv)
    from fayet_ros import simulate

    try:
        noise = (
            simulate.Noise(1e-4, 1e-3, 0.2, 0.01)
            if args.noisy
            else simulate.Noise(
                args.noise_position, args.noise_orientation, args.noise_force, args.noise_torque
            )
        )
        for name in ('duration', 'pose_rate', 'wrench_rate'):
            value = getattr(args, name)
            if value is not None and not value > 0:
                raise CliError(f'--{name.replace("_", "-")} must be > 0, got {value}')
        if min(noise.position, noise.orientation, noise.force, noise.torque) < 0:
            raise CliError('noise levels must be >= 0')
        rng = np.random.default_rng(args.seed)
        gravity = _gravity(args.gravity)
        if args.scenario == 'seed':
            rate = args.pose_rate or 1000.0
            rec = simulate.seed_experiment(
                args.force,
                duration=args.duration or 1.0,
                rate=rate,
                gravity=gravity,
                wrench_frame=args.wrench_frame,
                noise=noise,
                rng=rng,
            )
        else:
            rec = simulate.payload_experiment(
                duration=args.duration or 30.0,
                pose_rate=args.pose_rate or 200.0,
                wrench_rate=args.wrench_rate or 1000.0,
                wrench_offset=args.wrench_offset,
                gravity=gravity,
                wrench_frame=args.wrench_frame,
                noise=noise,
                rng=rng,
            )
        recording_to_bag(rec, args.out, storage=args.storage)
    except (CliError, bag.BagError, ValueError, OSError) as err:
        sys.stderr.write(f'error: {err}\n')
        return 1
    print(
        f'wrote {args.out}: {rec.pose_stamps.size} poses, {rec.wrench_stamps.size} wrenches '
        f'({args.storage})'
    )
    return 0
