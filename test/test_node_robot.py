"""fayet_node with poses from joint states (pose_source joint_states): real rclpy nodes over
DDS, the robot description latched as robot_state_publisher offers it.

- in-process: a client publishes robot_description, joint states and the wrench of the
  simulated arm; bad robot input (a URDF that does not parse, a frame not in it, joint
  states missing a joint) gives a diagnostics ERROR and counted rejections while the node
  keeps running, and a good description afterwards is taken at once
- two processes: fayet_node fed by fayet_play at 2x from a 40 s noisy arm recording; none of
  the messages lost, the last estimate the offline identification of the same bag (to 1e-6),
  the issue's bars on it (mass 0.2 %, COM 1 mm, inertia 2 %), >= 1 estimate per second of
  data once identified
- the diagnostics give each vector in the frame of the topic that carries it, and name it:
  with B = tool0, the bias in ft_sensor (as ~/bias and fayet_identify), the COM in tool0

(The cost of the joint-state path is a figure of `make bench`: bench/bench_node_robot.py.)
"""

from __future__ import annotations

from collections.abc import Callable
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '57')

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import InertiaStamped, WrenchStamped  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from support import (
    identify_as_cli,  # noqa: E402
    run_cli,  # noqa: E402
)
from test_node import (  # noqa: E402
    NS,
    REPO,
    WAIT,
    assert_meets_bar,
    new_namespace,
    parameters_of,
    relative,
    ros_env,
    stamp_ns,
    vector_value,
)
from test_play import Listener, finish, reliable_inputs, wait_flushed_end  # noqa: E402

from fayet_ros import sim  # noqa: E402
from fayet_ros.pipeline.recordings import write_arm_recording  # noqa: E402
from fayet_ros.ros.node import STATUS_NAME, FayetNode  # noqa: E402

pytestmark = pytest.mark.ros

LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
ESTIMATES = QoSProfile(
    depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
URDF = sim.urdf_text()


def arm(seed: int, duration: float) -> sim.ArmRecording:
    return sim.arm_experiment(
        duration=duration,
        noise=sim.ARM_NOISY,
        sensor=sim.ARM_SENSOR,
        rng=np.random.default_rng(seed),
    )


def joint_state_message(stamp: int, names, positions) -> JointState:
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp), NS)
    msg.name = list(names)
    msg.position = [float(v) for v in positions]
    return msg


def wrench_message(stamp: int, force, torque, frame: str) -> WrenchStamped:
    msg = WrenchStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp), NS)
    msg.header.frame_id = frame
    f, t = msg.wrench.force, msg.wrench.torque
    f.x, f.y, f.z = (float(v) for v in force)
    t.x, t.y, t.z = (float(v) for v in torque)
    return msg


class RobotHarness:
    """FayetNode (pose_source joint_states) and a client node on one executor."""

    def __init__(self, **parameters: Any) -> None:
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        overrides = [Parameter('pose_source', value='joint_states')]
        overrides += [Parameter(k, value=v) for k, v in parameters.items()]
        ns = new_namespace()
        self.node = FayetNode(
            context=self.context,
            namespace=ns,
            parameter_overrides=overrides,
            cli_args=['--ros-args', '-r', '/diagnostics:=diagnostics'],
        )
        c = self.client = rclpy.create_node('robot_client', namespace=ns, context=self.context)
        qos = QoSProfile(depth=10_000, reliability=ReliabilityPolicy.RELIABLE)
        self.js_pub = c.create_publisher(JointState, 'joint_states', qos)
        self.wrench_pub = c.create_publisher(WrenchStamped, 'wrench', qos)
        self.description_pub = c.create_publisher(String, 'robot_description', LATCHED)
        self.diagnostics: list[DiagnosticArray] = []
        self.estimates: list[InertiaStamped] = []
        c.create_subscription(DiagnosticArray, 'diagnostics', self.diagnostics.append, 100)
        c.create_subscription(
            InertiaStamped,
            'inertia',
            self.estimates.append,
            ESTIMATES,
        )
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(c)
        self.spin_until(
            lambda: (
                self.js_pub.get_subscription_count() >= 1
                and self.wrench_pub.get_subscription_count() >= 1
            ),
            WAIT,
            'discovery',
        )

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.client.destroy_node()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)

    def spin_until(self, done: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not done():
            if time.monotonic() > deadline:
                pytest.fail(f'timed out after {timeout:g} s waiting for {what}')
            self.executor.spin_once(timeout_sec=0.01)

    def describe(self, text: str) -> None:
        self.description_pub.publish(String(data=text))

    def feed(
        self, rec: sim.ArmRecording, seconds: float, *, names=None, start: float = 0.0
    ) -> None:
        """Publish [start, start + seconds) s of the recording, 0.1 s of data at a time,
        spinning until the node has taken each batch."""
        js = rec.joint_states
        cols = [js.names.index(n) for n in (names or js.names)]
        t0 = int(js.stamps[0])
        for k in range(int(round(seconds * 10))):
            lo, hi = t0 + int((start + 0.1 * k) * NS), t0 + int((start + 0.1 * (k + 1)) * NS)
            sel = np.flatnonzero((js.stamps >= lo) & (js.stamps < hi))
            wsel = np.flatnonzero((rec.wrench_stamps >= lo) & (rec.wrench_stamps < hi))
            for i in sel:
                self.js_pub.publish(
                    joint_state_message(js.stamps[i], names or js.names, js.positions[i, cols])
                )
            for i in wsel:
                self.wrench_pub.publish(
                    wrench_message(rec.wrench_stamps[i], rec.forces[i], rec.torques[i],
                                   rec.wrench_frame)
                )  # fmt: skip
            want = (self.node.received[0] + sel.size, self.node.received[1] + wsel.size)
            self.spin_until(lambda w=want: tuple(self.node.received) >= w, WAIT, 'the batch')

    def status(self) -> DiagnosticStatus:
        return self.node.status()


@pytest.fixture
def harness_factory():
    made: list[RobotHarness] = []

    def make(**parameters: Any) -> RobotHarness:
        h = RobotHarness(**parameters)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


def _values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def test_bad_then_good_robot_description(harness_factory):
    rec = arm(2, 6.0)
    h = harness_factory(window=0.5, min_duration=1.0)
    h.describe(URDF.replace('</robot>', ''))  # cut short: not XML
    h.spin_until(lambda: h.node.robot.model_error != '', WAIT, 'the bad description')
    h.feed(rec, 1.0)
    status = h.status()
    assert status.level == DiagnosticStatus.ERROR
    assert 'robot_description is not a valid URDF' in status.message, status.message
    values = _values(status)
    assert int(values['rejected: joint_state_no_robot_model']) == 500
    assert values['samples used'] == '0'
    # the node goes on: a good description is taken at once
    h.describe(URDF)
    h.spin_until(lambda: h.node.robot.ready, WAIT, 'the good description')
    h.feed(rec, 3.0, start=1.0)
    status = h.status()
    assert status.level != DiagnosticStatus.ERROR, status.message
    values = _values(status)
    assert int(values['samples used']) > 0 and values['body frame'] == 'ft_sensor'
    assert values['chain joints'] == ', '.join(sim.JOINT_NAMES)
    # the published diagnostics said so too
    levels = [s.level for d in h.diagnostics for s in d.status if s.name == STATUS_NAME]
    assert DiagnosticStatus.ERROR in levels


def test_a_frame_not_in_the_urdf(harness_factory, tmp_path):
    path = tmp_path / 'arm.urdf'
    path.write_text(URDF)
    h = harness_factory(urdf_file=str(path), base_frame='map')
    h.feed(sim.arm_experiment(duration=1.0, rng=np.random.default_rng(1)), 0.5)
    status = h.status()
    assert status.level == DiagnosticStatus.ERROR
    assert "base frame 'map' is not a link of robot 'ur5e_ft'" in status.message
    assert int(_values(status)['rejected: joint_state_no_chain']) == 250
    # a parameter change mends it, and the node restarts its sums on the new chain
    result = h.node.set_parameters([Parameter('base_frame', value='base_link')])
    assert result[0].successful
    h.feed(sim.arm_experiment(duration=1.0, rng=np.random.default_rng(1)), 0.5)
    assert h.status().level != DiagnosticStatus.ERROR
    assert _values(h.status())['base frame'] == 'base_link'


def test_a_missing_urdf_file_and_a_missing_joint(harness_factory, tmp_path):
    h = harness_factory(urdf_file=str(tmp_path / 'none.urdf'))
    status = h.status()
    assert status.level == DiagnosticStatus.ERROR and 'cannot read URDF file' in status.message
    path = tmp_path / 'arm.urdf'
    path.write_text(URDF)
    h = harness_factory(urdf_file=str(path))
    rec = sim.arm_experiment(duration=1.0, rng=np.random.default_rng(1))
    h.feed(rec, 0.5, names=sim.JOINT_NAMES[:5])
    status = h.status()
    assert status.level == DiagnosticStatus.ERROR
    assert 'joint state lacks joint(s) wrist_3_joint of the chain world -> ft_sensor' in (
        status.message
    )
    assert int(_values(status)['rejected: joint_state_missing_joint']) == 250
    h.feed(rec, 0.5, start=0.5)  # whole messages again: the error clears
    assert h.status().level != DiagnosticStatus.ERROR


@pytest.mark.slow
def test_diagnostics_give_each_vector_in_the_frame_of_its_topic(harness_factory, tmp_path):
    # B = tool0 while the sensor's frame is ft_sensor (38 mm and a turn away): the node
    # estimates in tool0; the bias is the sensor's, on ~/bias in ft_sensor; the COM is the
    # payload's in B, as on `inertia`
    rec = arm(1, 20.0)
    write_arm_recording(rec, str(tmp_path / 'arm'))
    h = harness_factory(body_frame='tool0', flush_after=0.3)
    bias: list[WrenchStamped] = []
    h.client.create_subscription(WrenchStamped, 'fayet_node/bias', bias.append, ESTIMATES)
    h.describe(URDF)
    h.spin_until(lambda: h.node.robot.ready, 10.0, 'the robot description')
    h.feed(rec, 20.0)
    h.spin_until(lambda: h.node.identifier.flushes >= 1, 10.0, 'the idle flush')
    estimate = h.node.identifier.estimate
    assert estimate is not None and estimate.withheld == ()
    h.spin_until(
        lambda: bool(bias) and stamp_ns(bias[-1]) == estimate.stamp, 5.0, 'the final ~/bias'
    )
    values = _values(h.status())
    force, frame_f = vector_value(values['bias force (N)'])
    torque, frame_t = vector_value(values['bias torque (N m)'])
    assert frame_f == frame_t == sim.SENSOR == bias[-1].header.frame_id
    f, t = bias[-1].wrench.force, bias[-1].wrench.torque
    # the diagnostics print 6 digits
    np.testing.assert_allclose(force, [f.x, f.y, f.z], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(torque, [t.x, t.y, t.z], rtol=1e-5, atol=1e-6)
    # the sensor's own offset, as simulated (the noise aside)
    np.testing.assert_allclose(force, sim.ARM_SENSOR.bias_force, atol=0.05)
    np.testing.assert_allclose(torque, sim.ARM_SENSOR.bias_torque, atol=0.005)
    out = run_cli(
        'fayet_identify', str(tmp_path / 'arm'), '--joint-states', '/joint_states',
        '--body-frame', 'tool0', '--json',
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    offline = json.loads(out.stdout)
    # the node's windows and warm solves against one cold solve (test_node.py: 1e-6 in H)
    np.testing.assert_allclose(force, offline['bias']['force'], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(torque, offline['bias']['torque'], rtol=1e-5, atol=1e-6)
    # every vector names its frame: the COM and its spread in B, as `inertia`
    com, frame = vector_value(values['com (m)'])
    assert frame == 'tool0' and vector_value(values['com std (m)'])[1] == 'tool0'
    np.testing.assert_allclose(com, offline['com'], rtol=1e-5, atol=1e-6)
    for key in ('bias force std (N)', 'bias torque std (N m)'):
        assert vector_value(values[key])[1] == sim.SENSOR, key
    assert 'm in tool0 from' in h.status().message


@pytest.mark.slow
def test_node_fed_by_fayet_play_from_joint_states(tmp_path: Path, listeners: list) -> None:
    rec = arm(1, 40.0)
    path = tmp_path / 'arm'
    write_arm_recording(rec, str(path))
    ns = new_namespace()
    node = subprocess.Popen(
        [
            sys.executable, '-m', 'fayet_ros.ros.node', '--ros-args', '-r', f'__ns:={ns}',
            '-r', '/diagnostics:=diagnostics', '-p', 'flush_after:=1.0',
            '-p', 'pose_source:=joint_states',
            *(x for p in reliable_inputs(ns, ('joint_states', 'wrench')) for x in ('-p', p)),
        ],
        env=ros_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO,
    )  # fmt: skip
    try:
        listener = Listener(
            ns,
            {
                'inertia': (InertiaStamped, ESTIMATES),
                'diagnostics': (DiagnosticArray, QoSProfile(depth=100)),
            },
        )  # fmt: skip
        listeners.append(listener)
        listener.spin_until(
            lambda: (
                listener.subscriptions['inertia'].get_publisher_count() >= 1
                or node.poll() is not None
            ),
            WAIT,
            'fayet_node to come up',
        )
        assert node.poll() is None, 'fayet_node ended early'
        remap = ['--ros-args']
        for topic in ('/joint_states', '/wrench', '/robot_description', '/ground_truth/inertia'):
            remap += ['-r', f'{topic}:={ns}{topic}']
        player = subprocess.Popen(
            [sys.executable, '-m', 'fayet_ros.ros.play', str(path), '--rate', '2',
             '--wait-timeout', '60', *remap],
            env=ros_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
        )  # fmt: skip
        listener.spin_until(lambda: player.poll() is not None, 2 * WAIT, 'fayet_play to end')
        _, play_err = finish(player, WAIT, 'fayet_play')
        assert player.returncode == 0, play_err

        values = wait_flushed_end(listener, (len(rec.joint_states), int(rec.wrench_stamps.size)))
        assert values is not None
        published = int(values['estimates published'])
        listener.spin_until(lambda: len(listener.got['inertia']) >= published, WAIT, 'estimates')
    finally:
        node.send_signal(signal.SIGINT)
        node_out, _ = finish(node, WAIT, 'fayet_node after SIGINT')
    assert node.returncode == 0 and 'Traceback' not in node_out, node_out
    assert int(values['pose messages received']) == len(rec.joint_states)
    assert int(values['wrench messages received']) == rec.wrench_stamps.size
    assert values['robot description'] == 'robot_description'
    estimates = listener.messages('inertia')
    stamps = np.array([stamp_ns(m) for m in estimates]) / NS
    assert len(estimates) >= 20
    assert len(estimates) / (stamps[-1] - stamps[0]) >= 1.0  # once identified
    assert estimates[-1].header.frame_id == sim.SENSOR
    assert int(values['rejected']) == 0
    final = parameters_of(estimates[-1])
    assert_meets_bar(final, rec.truth, 'live from joint states')
    # the same bag offline (fayet_identify --joint-states): the same estimate, as on the pose
    # path (test_node.py's test_final_estimate_matches_offline: summation order and where
    # CG stops)
    offline = identify_as_cli(path, '--joint-states', '/joint_states').estimate
    assert offline is not None
    assert relative(final.pseudo_inertia, offline.H) <= 1e-6


@pytest.fixture
def listeners():
    made: list[Listener] = []
    yield made
    for listener in made:
        listener.close()


def test_the_causal_contact_wrench_from_joint_states_is_the_push_in_the_sensors_axes(
    harness_factory,
):
    """Robot stack, B = tool0 apart from the sensor's frame: each input wrench gets one
    ~/contact_wrench as the node takes it (poses by forward kinematics of the joint states
    taken with it), in the sensor's frame and axes, and it is the injected push there."""
    contacts = sim.pushes(20.0, np.random.default_rng([5, 1]))
    rec = sim.arm_experiment(
        duration=20.0, noise=sim.ARM_NOISY, sensor=sim.ARM_SENSOR,
        rng=np.random.default_rng(5), contacts=contacts,
    )  # fmt: skip
    h = harness_factory(body_frame='tool0', flush_after=0.3)
    got: list[WrenchStamped] = []
    h.client.create_subscription(
        WrenchStamped, 'fayet_node/contact_wrench', got.append,
        QoSProfile(depth=30_000, reliability=ReliabilityPolicy.RELIABLE),
    )  # fmt: skip
    h.spin_until(
        lambda: h.node.outputs.contact.get_subscription_count() >= 1, WAIT, 'contact subscriber'
    )
    h.describe(URDF)
    h.spin_until(lambda: h.node.robot.ready, 10.0, 'the robot description')
    for k in range(40):  # 0.5 s at a time, each time until the subscriber has caught up
        h.feed(rec, 0.5, start=0.5 * k)
        h.spin_until(lambda: len(got) >= h.node.contacts_published, WAIT, 'contact wrenches')
    assert h.node.contacts_published > 0, 'no estimate that fits in 20 s'
    stamps = np.array([stamp_ns(c) for c in got])
    assert np.all(np.diff(stamps) > 0)
    assert set(stamps) <= set(rec.wrench_stamps.tolist())  # stamped like their inputs
    assert {c.header.frame_id for c in got} == {rec.wrench_frame}
    force = np.array([[c.wrench.force.x, c.wrench.force.y, c.wrench.force.z] for c in got])
    push, _ = sim.contact_wrench_at(contacts, (stamps - rec.wrench_stamps[0]) / NS)
    sign = -1.0 if sim.ARM_SENSOR.reaction else 1.0  # in the recorded stream's sign
    pushing = np.linalg.norm(push, axis=1) > 2.0
    assert pushing.sum() > 500, pushing.sum()
    err = force - sign * push
    rms = float(np.sqrt(np.mean(np.sum(err[pushing] ** 2, axis=1))))
    size = float(np.sqrt(np.mean(np.sum(push[pushing] ** 2, axis=1))))
    # a frame or sign taken wrongly leaves errors of the push's size (and the 18 N payload)
    assert rms < 0.25 * size, (rms, size)
