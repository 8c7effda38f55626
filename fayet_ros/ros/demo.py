"""Live demo: ``fayet_node`` identifies a payload while ``fayet_play`` replays a bag.

``python -m fayet_ros.ros.demo BAG [--rate R] [--window W]`` (``make demo`` runs it on
``bags/payload_noisy``) starts the node and the player as subprocesses (DDS on localhost
only), prints one line per estimate as it converges, with its error against the bag's
ground truth (``/ground_truth/inertia``) when there is one, then a final table. A bag of a
robot stack (a ``sensor_msgs/JointState`` topic and ``/robot_description`` instead of a
PoseStamped topic; ``make demo-arm`` on ``bags/arm_noisy``) runs the node with
``pose_source:=joint_states`` and plays the joint states, the wrench and the latched URDF.

Words: window = seconds of data between estimates; t = data time of an estimate since the
first message of the bag [s]; errors: mass relative [%], centre of mass distance [mm],
inertia about the centre of mass, Frobenius norm relative [%].
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass, field
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time
from typing import IO, Any

from fayet_ros import bag
from fayet_ros.core.inertia import InertialParameters
from fayet_ros.core.stamps import NS
from fayet_ros.report import as_json, messages
from fayet_ros.report.table import format_vector

_FLUSH_AFTER = 1.0  # s of silence after which the node processes the data to their end


def _errors(estimate: InertialParameters, truth: InertialParameters) -> tuple[float, ...]:
    """Mass [%], COM [mm], inertia Frobenius [%] errors against the truth."""
    e = as_json.errors(estimate, truth)
    return 100.0 * e['mass_rel'], 1e3 * e['com_m'], 100.0 * e['inertia_rel']


_JOINT_STATE = 'sensor_msgs/msg/JointState'
_DESCRIPTION = '/robot_description'


def _topics(path: str) -> tuple[str, str, float, float, bool]:
    """The one PoseStamped (or JointState, with /robot_description) and one WrenchStamped
    topic of the bag, first and last log time [s], and whether the poses are joint states."""
    infos = bag.list_topics(path)
    poses = [t.name for t in infos if t.msgtype == bag.POSE_TYPE]
    joints = [t.name for t in infos if t.msgtype == _JOINT_STATE]
    wrenches = [t.name for t in infos if t.msgtype == bag.WRENCH_TYPE]
    robot = not poses and len(joints) == 1 and any(t.name == _DESCRIPTION for t in infos)
    if len(wrenches) != 1 or not (len(poses) == 1 or robot):
        raise bag.BagError(
            'expected one PoseStamped (or one JointState and /robot_description) and one '
            f'WrenchStamped topic, got {poses + joints} and {wrenches}'
        )
    first, last = bag.time_range(path)
    if last <= first:
        raise bag.BagError(f'no pose or wrench message in {path!r}')
    pose_topic = joints[0] if robot else poses[0]
    return pose_topic, wrenches[0], first / NS, (last - 1) / NS, robot


def _stop(proc: subprocess.Popen, timeout: float = 5.0) -> int | None:
    """SIGINT, then SIGKILL if it does not end in time; the exit status."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def _tail(log: IO[str], lines: int = 10) -> str:
    log.flush()
    log.seek(0)
    return ''.join(log.readlines()[-lines:])


@dataclass
class _Bag:
    """What the demo plays: the topics, the data's first and last stamps [s], whether the
    poses are joint states, the ground truth (None if the bag has none)."""

    path: str
    pose_topic: str
    wrench_topic: str
    t_first: float
    t_last: float
    robot: bool
    truth: InertialParameters | None


def _bag(path: str) -> _Bag:
    record = bag.read_inertia(path)
    truth = None if record is None else InertialParameters(record.mass, record.com, record.inertia)
    return _Bag(path, *_topics(path), truth)


class _Printer:
    """Prints the banner, then a line per estimate as it arrives (with its errors against
    the truth); keeps the estimates and the flushes the node's diagnostics count."""

    def __init__(self, b: _Bag, out: IO[str]) -> None:
        self.bag, self.out = b, out
        self.estimates: list[Any] = []
        self.flushes = 0

    def banner(self, rate: float, window: float) -> None:
        b, out = self.bag, self.out
        print(
            f'fayet_ros live demo: {b.path} ({b.t_last - b.t_first:.1f} s of data) played at '
            f'{rate:g}x real time, one estimate per {window:g} s of data'
            + (', poses from the joint states and the URDF' if b.robot else ''),
            file=out,
        )
        header = f'{"t [s]":>7}  {"mass [kg]":>10}  {"com [mm]":<24}  {"moments [g m^2]":<26}'
        if b.truth is not None:
            com = format_vector(b.truth.com, '.2f', scale=1e3, sep=' ')
            moments = format_vector(b.truth.principal_moments, '.4f', scale=1e3, sep=' ')
            print(
                f'truth: m {b.truth.mass:.5f} kg, com {com} mm, principal moments {moments} g m^2',
                file=out,
            )
            header += f'  {"mass %":>7}  {"com mm":>7}  {"I %":>6}'
        print(header, file=out)

    def on_estimate(self, msg: Any) -> None:
        self.estimates.append(msg)
        p = messages.parameters_of_inertia(msg.inertia)
        t = msg.header.stamp.sec + msg.header.stamp.nanosec / NS - self.bag.t_first
        com = format_vector(p.com, '.2f', scale=1e3, sep=' ')
        moments = format_vector(p.principal_moments, '.4f', scale=1e3, sep=' ')
        line = f'{t:7.2f}  {p.mass:10.5f}  {com:<24}  {moments:<26}'
        if self.bag.truth is not None:
            e = _errors(p, self.bag.truth)
            line += f'  {e[0]:7.4f}  {e[1]:7.3f}  {e[2]:6.3f}'
        print(line, file=self.out, flush=True)

    def on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            if status.name == 'fayet_node: identification':
                values = {kv.key: kv.value for kv in status.values}
                self.flushes = max(self.flushes, int(values.get('flushes', '0')))


def _node_command(ns: str, window: float, robot: bool) -> list[str]:
    return [
        sys.executable, '-m', 'fayet_ros.ros.node', '--ros-args', '-r', f'__ns:={ns}',
        '-r', '/diagnostics:=diagnostics',
        '-p', f'window:={window}', '-p', f'flush_after:={_FLUSH_AFTER}',
        *(['-p', 'pose_source:=joint_states'] if robot else []),
    ]  # fmt: skip


def _play_command(b: _Bag, ns: str, rate: float) -> list[str]:
    pose_name = 'joint_states' if b.robot else 'pose'
    return [
        sys.executable, '-m', 'fayet_ros.ros.play', b.path, '--rate', str(rate),
        '--topics', b.pose_topic, b.wrench_topic, *([_DESCRIPTION] if b.robot else []),
        '--wait-timeout', '10', '--quiet',
        '--ros-args', '-r', f'{b.pose_topic}:={ns}/{pose_name}',
        '-r', f'{b.wrench_topic}:={ns}/wrench',
        *(['-r', f'{_DESCRIPTION}:={ns}/robot_description'] if b.robot else []),
    ]  # fmt: skip


def _spin_until(
    listener: Any, done: Callable[[], bool], deadline: float, node: subprocess.Popen
) -> None:
    """Spin the listener until ``done()``, the deadline (monotonic) or the node's end."""
    import rclpy

    while not done() and time.monotonic() < deadline and node.poll() is None:
        rclpy.spin_once(listener, timeout_sec=0.05)


@dataclass
class _Logs:
    """The node's and the player's output, and their exit statuses once stopped."""

    node: IO[str] = field(default_factory=lambda: tempfile.TemporaryFile('w+'))
    play: IO[str] = field(default_factory=lambda: tempfile.TemporaryFile('w+'))
    codes: list[int | None] = field(default_factory=list)


def _play(b: _Bag, printer: _Printer, *, rate: float, window: float, logs: _Logs) -> None:
    """Start the node, wait for its publisher, play the bag into it, wait for the flush at
    the end; the processes are stopped and their exit statuses in ``logs.codes``."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import InertiaStamped
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    procs: list[subprocess.Popen] = []
    rclpy.init(args=['fayet_demo'])
    try:
        # everything in a namespace of its own: another demo or test on this machine and
        # domain cannot cross-talk
        ns = f'/fayet_demo_{os.getpid()}'
        listener = rclpy.create_node('fayet_demo', namespace=ns)
        latched = QoSProfile(
            depth=100,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        estimates = listener.create_subscription(
            InertiaStamped, 'inertia', printer.on_estimate, latched
        )
        listener.create_subscription(DiagnosticArray, 'diagnostics', printer.on_diagnostics, 10)
        env = dict(os.environ)
        node = subprocess.Popen(
            _node_command(ns, window, b.robot), env=env, stdout=logs.node, stderr=logs.node
        )
        procs.append(node)
        # play only once the node's estimates reach us, so that none is missed
        _spin_until(
            listener, lambda: estimates.get_publisher_count() >= 1, time.monotonic() + 15.0, node
        )
        play = subprocess.Popen(
            _play_command(b, ns, rate), env=env, stdout=logs.play, stderr=logs.play
        )
        procs.append(play)
        deadline = time.monotonic() + 20.0 + 1.5 * (b.t_last - b.t_first) / rate
        _spin_until(listener, lambda: play.poll() is not None, deadline, node)
        # the node processes the data to their end once the stream has been quiet a while
        settle = min(time.monotonic() + _FLUSH_AFTER + 5.0, deadline + 5.0)
        _spin_until(listener, lambda: printer.flushes >= 1, settle, node)
        for _ in range(5):
            rclpy.spin_once(listener, timeout_sec=0.02)
        listener.destroy_node()
    finally:
        logs.codes = [_stop(p) for p in reversed(procs)][::-1]  # the player first
        rclpy.try_shutdown()


def run(path: str, *, rate: float, window: float, out: IO[str] = sys.stdout) -> int:
    """The demo; returns the exit status."""
    try:
        b = _bag(path)
    except bag.BagError as err:
        print(f'error: {err}', file=sys.stderr)
        return 1
    # before DDS starts (rclpy is imported by _play, the processes inherit it)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_DOMAIN_ID', '42')
    printer = _Printer(b, out)
    printer.banner(rate, window)
    logs = _Logs()
    try:
        _play(b, printer, rate=rate, window=window, logs=logs)
    except KeyboardInterrupt:
        print('interrupted', file=sys.stderr)
        return 130
    node_code, play_code = logs.codes if len(logs.codes) == 2 else (None, None)
    if play_code not in (0, None):
        print(f'error: fayet_play failed ({play_code}):\n{_tail(logs.play)}', file=sys.stderr)
        return 1
    if not printer.estimates:
        print(
            f'error: no estimate arrived from fayet_node (exit status {node_code}; it '
            f'publishes once mass, COM and inertia are identified, after 12 s of data or '
            f'more):\n{_tail(logs.node)}',
            file=sys.stderr,
        )
        return 1
    _final_table(printer.estimates[-1], b.truth, out)
    return 0


def _final_table(msg: Any, truth: InertialParameters | None, out: IO[str]) -> None:
    p = messages.parameters_of_inertia(msg.inertia)
    rows: list[tuple[str, float, float | None]] = [
        ('mass [kg]', p.mass, truth.mass if truth else None)
    ]
    for i, axis in enumerate('xyz'):
        rows.append((f'com {axis} [mm]', 1e3 * p.com[i], 1e3 * truth.com[i] if truth else None))
    for name, (i, j) in (
        ('ixx', (0, 0)), ('iyy', (1, 1)), ('izz', (2, 2)),
        ('ixy', (0, 1)), ('ixz', (0, 2)), ('iyz', (1, 2)),
    ):  # fmt: skip
        rows.append(
            (
                f'{name} [g m^2]',
                1e3 * p.inertia[i, j],
                1e3 * truth.inertia[i, j] if truth else None,
            )
        )
    print('\nfinal estimate', file=out)
    print(f'{"":14}  {"estimate":>12}  {"truth":>12}', file=out)
    for name, value, true in rows:
        true_text = f'{true:12.5f}' if true is not None else f'{"-":>12}'
        print(f'{name:14}  {value:12.5f}  {true_text}', file=out)
    if truth is not None:
        e = _errors(p, truth)
        print(
            f'errors: mass {e[0]:.4f} %, centre of mass {e[1]:.3f} mm, '
            f'inertia {e[2]:.3f} % (Frobenius)',
            file=out,
        )


def main(args: list[str] | None = None) -> int:
    """``python -m fayet_ros.ros.demo BAG``; exit status 0, or 1 with ``error: ...``."""
    p = argparse.ArgumentParser(
        prog='python -m fayet_ros.ros.demo',
        description='Live identification demo: fayet_node fed by fayet_play.',
    )
    p.add_argument('bag', nargs='?', default=str(Path('bags') / 'payload_noisy'))
    p.add_argument('--rate', type=float, default=4.0, help='playback speed (default 4)')
    p.add_argument('--window', type=float, default=1.0, help='seconds of data per estimate')
    ns = p.parse_args(args)
    if not (ns.rate > 0 and ns.window > 0):
        print(
            f'error: expected --rate > 0 and --window > 0, got {ns.rate}, {ns.window}',
            file=sys.stderr,
        )
        return 1
    try:
        import rclpy  # noqa: F401  (the node and the player are started as processes)
    except ImportError as err:
        from fayet_ros.errors import missing_dependency

        print(f'error: the demo needs {missing_dependency(err) or err}', file=sys.stderr)
        return 1
    try:
        return run(ns.bag, rate=ns.rate, window=ns.window)
    except BrokenPipeError:  # the output was piped into e.g. head, which has quit
        return 0


if __name__ == '__main__':
    sys.exit(main())
