"""``fayet_excite --publish TOPIC --yes``: send a designed motion to a
joint_trajectory_controller and watch it run (the only module of :mod:`fayet_ros.excite`
that imports rclpy; :mod:`fayet_ros.cli.excite` imports it only for ``--publish``).

In order: wait for a ``sensor_msgs/JointState`` on ``joint_states`` that has every joint of
the chain; refuse (exit status 1, one ``error:`` line that says which joint is how far) unless
each is within ``tolerance`` of the trajectory's first point; wait for the controller's
subscription on ``topic``; publish one ``trajectory_msgs/JointTrajectory`` (stamp zero:
start on receipt); then take the joint states until the motion's end plus ``_SETTLE`` and
report the largest tracking error ``|q_measured(t) - q_planned(t - t_sent)|`` (t the joint
state's header stamp, or its arrival when the stamp is zero). Ctrl-C while it runs sends an
empty trajectory, which a joint_trajectory_controller takes as "stop and hold".
"""

from __future__ import annotations

import sys
import time

from builtin_interfaces.msg import Duration
import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from fayet_ros.core.stamps import NS
from fayet_ros.excite.trajectory import Samples

__all__ = ['message', 'run']

# after the motion's last point, joint states are watched this long [s] (the controller's
# own delay and settling)
_SETTLE = 1.0


def message(s: Samples) -> JointTrajectory:
    """The trajectory_msgs/JointTrajectory of the samples (stamp zero: start on receipt)."""
    msg = JointTrajectory()
    msg.joint_names = list(s.names)
    points = []
    for i in range(s.t.shape[0]):
        p = JointTrajectoryPoint()
        p.positions = s.positions[i].tolist()
        p.velocities = s.velocities[i].tolist()
        p.accelerations = s.accelerations[i].tolist()
        ns = int(round(float(s.t[i]) * NS))
        p.time_from_start = Duration(sec=ns // NS, nanosec=ns % NS)
        points.append(p)
    msg.points = points
    return msg


class _Watcher:
    """The joint states of the chain's joints as (time [s], positions (k,))."""

    def __init__(self, node: Node, topic: str, names: tuple[str, ...]) -> None:
        self.node, self.names = node, names
        self.rows: list[tuple[float, np.ndarray]] = []
        self.other = 0  # messages without every joint of the chain
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=200, reliability=ReliabilityPolicy.BEST_EFFORT
        )  # best effort: takes reliable publishers too
        node.create_subscription(JointState, topic, self._on, qos)

    def _on(self, msg: JointState) -> None:
        index = {n: i for i, n in enumerate(msg.name)}
        if any(n not in index for n in self.names) or len(msg.position) < len(msg.name):
            self.other += 1
            return
        q = np.array([msg.position[index[n]] for n in self.names], dtype=np.float64)
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        t = stamp if stamp > 0 else self.node.get_clock().now().nanoseconds * 1e-9
        self.rows.append((t, q))


def _spin_until(node: Node, done: object, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if done():  # type: ignore[operator]
            return True
        rclpy.spin_once(node, timeout_sec=0.02)
    return bool(done())  # type: ignore[operator]


def run(samples: Samples, *, topic: str, joint_states: str, tolerance: float, wait: float) -> int:
    """Publish ``samples`` on ``topic`` (module docstring); the exit status."""
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('fayet_excite')
    try:
        return _run(node, samples, topic, joint_states, tolerance, wait)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _run(
    node: Node, s: Samples, topic: str, joint_states: str, tolerance: float, wait: float
) -> int:
    names = s.names
    watcher = _Watcher(node, joint_states, names)
    if not _spin_until(node, lambda: bool(watcher.rows), wait):
        what = f'{watcher.other} without all of its joints' if watcher.other else 'none at all'
        sys.stderr.write(
            f'error: no joint state of {", ".join(names)} on {joint_states} within {wait:g} s '
            f'({what}): is the robot driver running?\n'
        )
        return 1
    q = watcher.rows[-1][1]
    off = q - s.positions[0]
    worst = int(np.argmax(np.abs(off)))
    if abs(off[worst]) > tolerance:
        sys.stderr.write(
            f'error: the robot is not at the start: {names[worst]} is {off[worst]:+.4f} from '
            f'it (at {q[worst]:.4f}, the start {s.positions[0, worst]:.4f}; tolerance '
            f'{tolerance:g}); move it to --start first\n'
        )
        return 1
    reliable = QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE
    )
    pub = node.create_publisher(JointTrajectory, topic, reliable)
    if not _spin_until(node, lambda: pub.get_subscription_count() > 0, wait):
        sys.stderr.write(
            f'error: nothing subscribes {topic} within {wait:g} s: is the '
            'joint_trajectory_controller active (and is this its topic)?\n'
        )
        return 1
    watcher.rows.clear()
    sent = node.get_clock().now().nanoseconds * 1e-9
    pub.publish(message(s))
    print(f'sent {s.t.size} points ({s.t[-1]:g} s) to {topic}', flush=True)
    try:
        _spin_until(node, lambda: False, float(s.t[-1]) + _SETTLE)
    except KeyboardInterrupt:
        stop = JointTrajectory()
        stop.joint_names = list(names)
        pub.publish(stop)  # empty: the controller stops and holds
        _spin_until(node, lambda: False, 0.2)
        sys.stderr.write('error: interrupted: an empty trajectory was sent (stop and hold)\n')
        return 1
    rows = [(t - sent, q) for t, q in watcher.rows if t >= sent]
    if not rows:
        sys.stderr.write(f'error: no joint state on {joint_states} while the motion ran\n')
        return 1
    t = np.array([r[0] for r in rows])
    measured = np.array([r[1] for r in rows])
    tc = np.clip(t, s.t[0], s.t[-1])
    planned = np.column_stack([np.interp(tc, s.t, s.positions[:, j]) for j in range(len(names))])
    err = np.abs(measured - planned)
    i, j = np.unravel_index(int(np.argmax(err)), err.shape)
    print(
        f'largest tracking error {err[i, j]:.4f} ({names[j]}, {t[i]:.2f} s after sending; '
        f'{len(rows)} joint states watched); per joint: '
        + ', '.join(f'{n} {e:.4f}' for n, e in zip(names, err.max(axis=0), strict=True))
    )
    return 0
