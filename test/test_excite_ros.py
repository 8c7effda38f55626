"""fayet_excite --publish over DDS: a fake robot in this process (a real rclpy publisher of
joint states, a real subscriber of the controller's topic that plays the received trajectory
back as joint states) and fayet_excite as a subprocess, in a namespace of its own; the
published message read back against the YAML file, the tracking error reported, and the
refusal when the robot is not at the start."""

from __future__ import annotations

from collections.abc import Iterator
import os
import subprocess
import sys
import time

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '57')

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from test_node import REPO, new_namespace, ros_env  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402
import yaml  # noqa: E402

from fayet_ros import sim  # noqa: E402

pytestmark = pytest.mark.ros

START = [0.0, -1.7, 1.6, -1.5, -1.4, 0.0]
NAMES = list(sim.JOINT_NAMES)


class FakeRobot:
    """Joint states at 100 Hz at ``at``; once a trajectory comes on ``<ns>/controller``, its
    points played back (linear between them, from its arrival) plus ``offset`` (k,)."""

    def __init__(self, ns: str, at: list[float], offset: np.ndarray) -> None:
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('fake_robot', namespace=ns, context=self.context)
        self.at = np.array(at, dtype=np.float64)
        self.offset = offset
        self.received: list[JointTrajectory] = []
        self.started: float | None = None
        self.pub = self.node.create_publisher(JointState, 'joint_states', 10)
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(JointTrajectory, 'controller', self._on_trajectory, reliable)
        self.node.create_timer(0.01, self._tick)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        self.received.append(msg)
        if msg.points:
            self.started = time.monotonic()

    def _tick(self) -> None:
        q = self.at
        if self.started is not None and self.received:
            msg = self.received[-1]
            t = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec
                          for p in msg.points])  # fmt: skip
            P = np.array([p.positions for p in msg.points])
            now = time.monotonic() - self.started
            q = np.array([np.interp(now, t, P[:, j]) for j in range(P.shape[1])]) + self.offset
        js = JointState()
        js.header.stamp = self.node.get_clock().now().to_msg()
        js.name = NAMES
        js.position = q.tolist()
        self.pub.publish(js)

    def spin_while(self, proc: subprocess.Popen, timeout: float) -> tuple[str, str]:
        deadline = time.monotonic() + timeout
        while proc.poll() is None:
            if time.monotonic() > deadline:
                proc.kill()
                out, err = proc.communicate()
                pytest.fail(f'fayet_excite did not end within {timeout:g} s:\n{out}\n{err}')
            self.executor.spin_once(timeout_sec=0.005)
        for _ in range(20):  # what is still in flight
            self.executor.spin_once(timeout_sec=0.01)
        return proc.communicate()

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def robots() -> Iterator[list[FakeRobot]]:
    made: list[FakeRobot] = []
    yield made
    for r in made:
        r.close()


@pytest.fixture(scope='module')
def urdf(tmp_path_factory: pytest.TempPathFactory) -> str:
    path = tmp_path_factory.mktemp('excite_ros') / 'arm.urdf'
    path.write_text(sim.urdf_text())
    return str(path)


def excite(ns: str, urdf: str, *args: str) -> subprocess.Popen:
    cmd = [
        sys.executable, '-c',
        'import sys; from fayet_ros.cli.excite import main; sys.exit(main(sys.argv[1:]))',
        '--urdf', urdf, '--body-frame', 'ft_sensor', '--start', *map(str, START),
        '--duration', '4', '--rate', '50', '--max-velocity', *['0.2'] * 6,
        '--publish', f'{ns}/controller', '--yes', '--joint-states', f'{ns}/joint_states',
        '--wait', '60', *args,
    ]  # fmt: skip
    return subprocess.Popen(cmd, env=ros_env(), cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip


def _seconds(d: object) -> float:
    return d.sec + 1e-9 * d.nanosec  # type: ignore[attr-defined]


def test_the_published_trajectory_is_the_yaml_and_its_tracking_is_watched(robots, urdf, tmp_path):
    ns = new_namespace()
    offset = np.zeros(6)
    offset[2] = 0.05  # the elbow lags its plan by 0.05 rad while the motion runs
    robot = FakeRobot(ns, START, offset)
    robots.append(robot)
    out_file = tmp_path / 'motion.yaml'
    out, err = robot.spin_while(excite(ns, urdf, '--out', str(out_file)), 300.0)
    assert 'sent 201 points (4 s)' in out, (out, err)
    assert len(robot.received) == 1, err
    msg = robot.received[0]
    doc = yaml.safe_load(out_file.read_text())
    # the message a real subscriber got is the YAML, field by field
    assert list(msg.joint_names) == doc['joint_names'] == NAMES
    assert len(msg.points) == len(doc['points']) == 201
    for p, d in zip(msg.points, doc['points'], strict=True):
        assert list(p.positions) == d['positions']
        assert list(p.velocities) == d['velocities']
        assert list(p.accelerations) == d['accelerations']
        assert (p.time_from_start.sec, p.time_from_start.nanosec) == (
            d['time_from_start']['sec'], d['time_from_start']['nanosec'])  # fmt: skip
    assert _seconds(msg.points[-1].time_from_start) == 4.0
    np.testing.assert_allclose(msg.points[0].positions, START, atol=1e-12)
    assert list(msg.points[0].velocities) == [0.0] * 6
    # the tracking error: the elbow's 0.05 rad, give or take the delivery's delay at 0.2 rad/s
    line = [ln for ln in out.splitlines() if ln.startswith('largest tracking error')]
    assert line, out
    value = float(line[0].split()[3])
    assert 0.04 < value < 0.08 and '(elbow_joint,' in line[0], line[0]


def test_it_refuses_when_the_robot_is_not_at_the_start(robots, urdf):
    ns = new_namespace()
    away = list(START)
    away[4] += 0.2
    robot = FakeRobot(ns, away, np.zeros(6))
    robots.append(robot)
    proc = excite(ns, urdf)
    out, err = robot.spin_while(proc, 300.0)
    assert proc.returncode == 1
    words = 'error: the robot is not at the start: wrist_2_joint is +0.2000 from it'
    assert err.count('\n') == 1 and err.startswith(words), err
    assert robot.received == []  # nothing was sent


def test_it_says_when_no_robot_answers(urdf):
    ns = new_namespace()
    proc = excite(ns, urdf, '--wait', '3')
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 1
    assert err.startswith('error: no joint state of shoulder_pan_joint') and 'within 3 s' in err
