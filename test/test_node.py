"""fayet_node in-process (launch-free): a test client node and the node on one executor.

The client replays the bundled noisy payload bag (30 s, pose 200 Hz, wrench 1 kHz) as
PoseStamped / WrenchStamped messages in stamp order, 100 ms of data at a time, spinning
until the node has taken each batch (faster than real time, no message lost). Bars of the
issue on the last estimate: mass <= 0.2 %, COM <= 1 mm, inertia <= 2 % (Frobenius).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
import itertools
import math
import os
from pathlib import Path
import select
import signal
import subprocess
import sys
import time
from typing import Any

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '57')

from conftest import NOISY  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import InertiaStamped, PoseStamped, WrenchStamped  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402
import pytest  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from fayet_ros import bag, simulate  # noqa: E402
from fayet_ros.cli import identify_bag  # noqa: E402
from fayet_ros.estimator import Estimator  # noqa: E402
from fayet_ros.inertia import InertialParameters  # noqa: E402
from fayet_ros.kinematics import Preprocessor, PreprocessSettings  # noqa: E402
from fayet_ros.node import STATUS_NAME, FayetNode  # noqa: E402

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]
NOISY_BAG = REPO / 'bags' / 'payload_noisy'
NS = 1_000_000_000
BAR = {'mass': 0.002, 'com': 1e-3, 'inertia': 0.02}  # the bars
# Every harness and process gets its own namespace (and its own /diagnostics, remapped into
# it), so that nothing else on this machine and domain, nor a leftover node, can cross-talk.
_NAMESPACES = (f'/fayet_test_{os.getpid()}_{i}' for i in itertools.count())


def new_namespace() -> str:
    return next(_NAMESPACES)


LATCHED = QoSProfile(
    depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


# ---------------------------------------------------------------------------- helpers
# (test_play.py uses them too)


@dataclass(frozen=True)
class Recording:
    """A bag's pose and wrench arrays and its ground truth."""

    pose: bag.PoseArrays
    wrench: bag.WrenchArrays
    truth: InertialParameters

    @property
    def t0(self) -> int:
        return int(min(self.pose.stamps[0], self.wrench.stamps[0]))

    @property
    def duration(self) -> float:
        return (int(max(self.pose.stamps[-1], self.wrench.stamps[-1])) - self.t0) / NS


def load_bag(path: Path) -> Recording:
    chunks = list(bag.iter_chunks(path, pose_topic='/pose', wrench_topic='/wrench'))
    pose = bag.PoseArrays(
        np.concatenate([c.pose.stamps for c in chunks]),
        np.concatenate([c.pose.positions for c in chunks]),
        np.concatenate([c.pose.quaternions for c in chunks]),
        chunks[0].pose.frame_id,
    )
    wrench = bag.WrenchArrays(
        np.concatenate([c.wrench.stamps for c in chunks]),
        np.concatenate([c.wrench.forces for c in chunks]),
        np.concatenate([c.wrench.torques for c in chunks]),
        chunks[0].wrench.frame_id,
    )
    record = bag.read_inertia(path)
    assert record is not None, f'{path} has no ground truth'
    return Recording(pose, wrench, InertialParameters(record.mass, record.com, record.inertia))


def parameters_of(msg: InertiaStamped) -> InertialParameters:
    m = msg.inertia
    inertia = [[m.ixx, m.ixy, m.ixz], [m.ixy, m.iyy, m.iyz], [m.ixz, m.iyz, m.izz]]
    return InertialParameters(m.m, [m.com.x, m.com.y, m.com.z], inertia)


def errors(est: InertialParameters, truth: InertialParameters) -> dict[str, float]:
    """Mass [relative], COM [m], inertia [Frobenius relative] errors."""
    return {
        'mass': abs(est.mass - truth.mass) / truth.mass,
        'com': float(np.linalg.norm(est.com - truth.com)),
        'inertia': float(
            np.linalg.norm(est.inertia - truth.inertia) / np.linalg.norm(truth.inertia)
        ),
    }


def assert_meets_bar(est: InertialParameters, truth: InertialParameters, what: str) -> None:
    e = errors(est, truth)
    print(
        f'{what}: mass {100 * e["mass"]:.4f} %, com {1e3 * e["com"]:.4f} mm, '
        f'inertia {100 * e["inertia"]:.3f} %'
    )
    assert e['mass'] <= BAR['mass'], f'{what}: mass error {100 * e["mass"]:.3f} % > 0.2 %'
    assert e['com'] <= BAR['com'], f'{what}: COM error {1e3 * e["com"]:.3f} mm > 1 mm'
    assert e['inertia'] <= BAR['inertia'], f'{what}: inertia {100 * e["inertia"]:.3f} % > 2 %'


def stamp_ns(msg: Any) -> int:
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


def status_values(msg: DiagnosticArray) -> dict[str, str] | None:
    for status in msg.status:
        if status.name == STATUS_NAME:
            return {kv.key: kv.value for kv in status.values}
    return None


def offline_H(rec: Recording, settings: PreprocessSettings = PreprocessSettings()) -> NDArray:
    """The same core over the same arrays in one piece: push all, finish, one cold solve."""
    pre = Preprocessor(settings)
    est = Estimator()
    pre.push_poses(rec.pose.stamps, rec.pose.positions, rec.pose.quaternions)
    pre.push_wrenches(rec.wrench.stamps, rec.wrench.forces, rec.wrench.torques)
    samples = pre.finish()
    est.update(samples.Psi, samples.Gamma, samples.weights)
    est.solve()
    assert est.H is not None
    return est.H


def relative(A: NDArray, B: NDArray) -> float:
    return float(np.linalg.norm(A - B) / np.linalg.norm(B))


def ros_env() -> dict[str, str]:
    """Environment of a subprocess that starts rclpy: DDS on localhost, this domain."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('ROS_DOMAIN_ID', '57')
    env['PYTHONPATH'] = os.pathsep.join(
        [str(REPO), *([env['PYTHONPATH']] if env.get('PYTHONPATH') else [])]
    )
    env['PYTHONUNBUFFERED'] = '1'
    return env


def pose_message(stamp: int, position: Iterable[float], quaternion: Iterable[float]) -> Any:
    msg = PoseStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp), NS)
    msg.header.frame_id = 'world'
    p, q = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z = (float(v) for v in position)
    q.x, q.y, q.z, q.w = (float(v) for v in quaternion)
    return msg


def wrench_message(stamp: int, force: Iterable[float], torque: Iterable[float]) -> Any:
    msg = WrenchStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp), NS)
    msg.header.frame_id = 'body'
    f, t = msg.wrench.force, msg.wrench.torque
    f.x, f.y, f.z = (float(v) for v in force)
    t.x, t.y, t.z = (float(v) for v in torque)
    return msg


# ---------------------------------------------------------------------------- harness


class Harness:
    """FayetNode and a client node (publishers, subscribers, service clients), one executor.

    ``estimates``, ``matrices``, ``diagnostics``: messages received by the client.
    """

    def __init__(self, **parameters: Any) -> None:
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        overrides = [Parameter(k, value=v) for k, v in parameters.items()]
        ns = self.namespace = new_namespace()
        self.node = FayetNode(
            context=self.context,
            namespace=ns,
            parameter_overrides=overrides,
            cli_args=['--ros-args', '-r', '/diagnostics:=diagnostics', '-r', '/clock:=clock'],
        )
        self.client = rclpy.create_node('fayet_test_client', namespace=ns, context=self.context)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.pose_pub = self.client.create_publisher(PoseStamped, 'pose', qos)
        self.wrench_pub = self.client.create_publisher(WrenchStamped, 'wrench', qos)
        self.estimates: list[InertiaStamped] = []
        self.matrices: list[Float64MultiArray] = []
        self.diagnostics: list[DiagnosticArray] = []
        c = self.client
        subs = [
            c.create_subscription(InertiaStamped, 'inertia', self.estimates.append, LATCHED),
            c.create_subscription(
                Float64MultiArray, 'fayet_node/pseudo_inertia', self.matrices.append, LATCHED
            ),
            c.create_subscription(DiagnosticArray, 'diagnostics', self.diagnostics.append, 100),
        ]
        self.reset_client = c.create_client(Trigger, 'fayet_node/reset')
        self.parameter_client = c.create_client(SetParameters, 'fayet_node/set_parameters')
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.client)
        self.sent = [0, 0]
        self.spin_until(
            lambda: (
                all(p.get_subscription_count() >= 1 for p in (self.pose_pub, self.wrench_pub))
                and all(s.get_publisher_count() >= 1 for s in subs)
                and self.reset_client.service_is_ready()
                and self.parameter_client.service_is_ready()
            ),
            10.0,
            'discovery between the test client and fayet_node',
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

    def publish(self, pose: list[Any], wrench: list[Any]) -> None:
        """Publish, then spin until the node has taken every message sent so far."""
        for msg in pose:
            self.pose_pub.publish(msg)
        for msg in wrench:
            self.wrench_pub.publish(msg)
        self.sent[0] += len(pose)
        self.sent[1] += len(wrench)
        self.spin_until(
            lambda: tuple(self.node.received) == tuple(self.sent),
            10.0,
            f'fayet_node to take {self.sent} messages (it has {self.node.received})',
        )

    def feed(
        self,
        rec: Recording,
        *,
        start: float = 0.0,
        stop: float = math.inf,
        inject: dict[float, tuple[str, Any]] | None = None,
        step: float = 0.1,
    ) -> None:
        """Publish the messages with stamps in [start, stop) s of the recording, in stamp
        order, ``step`` s of data at a time; ``inject``: {time s: ('pose' | 'wrench',
        message or bytes)} published with the batch that reaches that time."""
        pose, wrench = rec.pose, rec.wrench
        t0 = rec.t0
        lo = t0 + int(start * NS)
        hi = t0 + int(min(stop, rec.duration + 1.0) * NS)
        pending = sorted((inject or {}).items())
        ip = int(np.searchsorted(pose.stamps, lo))
        iw = int(np.searchsorted(wrench.stamps, lo))
        edge = lo
        while edge < hi:
            edge = min(edge + int(step * NS), hi)
            jp = int(np.searchsorted(pose.stamps, edge))
            jw = int(np.searchsorted(wrench.stamps, edge))
            poses = [
                pose_message(pose.stamps[i], pose.positions[i], pose.quaternions[i])
                for i in range(ip, jp)
            ]
            wrenches = [
                wrench_message(wrench.stamps[i], wrench.forces[i], wrench.torques[i])
                for i in range(iw, jw)
            ]
            while pending and t0 + int(pending[0][0] * NS) < edge:
                _, (kind, msg) = pending.pop(0)
                (poses if kind == 'pose' else wrenches).append(msg)
            self.publish(poses, wrenches)
            ip, iw = jp, jw

    def wait_for_flush(self, flushes: int = 1, timeout: float = 10.0) -> dict[str, str]:
        """Spin until the node has flushed the stream end (``flushes`` times) and its
        estimates have all arrived; the diagnostics values of then."""
        self.spin_until(
            lambda: (
                bool(self.diagnostics)
                and int((status_values(self.diagnostics[-1]) or {}).get('flushes', 0)) >= flushes
            ),
            timeout,
            f'fayet_node to flush the end of the stream ({flushes})',
        )
        values = status_values(self.diagnostics[-1])
        assert values is not None
        published = int(values['estimates published'])
        self.spin_until(
            lambda: len(self.estimates) >= published and len(self.matrices) >= published,
            5.0,
            f'the {published} estimates published',
        )
        return values

    def call(self, client: Any, request: Any, what: str) -> Any:
        future = client.call_async(request)
        self.spin_until(future.done, 10.0, what)
        return future.result()

    def set_parameters(self, **values: Any) -> list[Any]:
        request = SetParameters.Request()
        request.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        return self.call(self.parameter_client, request, f'set_parameters {values}').results

    def last_status(self) -> DiagnosticStatus:
        for msg in reversed(self.diagnostics):
            for status in msg.status:
                if status.name == STATUS_NAME:
                    return status
        pytest.fail('no diagnostics status from fayet_node')


@pytest.fixture(scope='module')
def noisy() -> Recording:
    return load_bag(NOISY_BAG)


@pytest.fixture
def harness() -> Iterable[Harness]:
    h = Harness(flush_after=0.3)
    yield h
    h.close()


@dataclass
class Replay:
    """Everything a whole-bag replay produced (one replay serves several tests)."""

    estimates: list[InertiaStamped]
    matrices: list[Float64MultiArray]
    status: DiagnosticStatus
    values: dict[str, str]
    H: NDArray
    sent: list[int]
    seconds: float


@pytest.fixture(scope='module')
def replay(noisy: Recording) -> Iterable[Replay]:
    h = Harness(flush_after=0.3)
    try:
        started = time.monotonic()
        h.feed(noisy)
        values = h.wait_for_flush()
        assert h.node.estimator.H is not None
        yield Replay(
            list(h.estimates),
            list(h.matrices),
            h.last_status(),
            values,
            h.node.estimator.H.copy(),
            list(h.sent),
            time.monotonic() - started,
        )
    finally:
        h.close()


# ---------------------------------------------------------------------------- tests


def test_converges_on_the_noisy_bag(replay: Replay, noisy: Recording) -> None:
    print(f'replayed {noisy.duration:.1f} s of data in {replay.seconds:.1f} s')
    assert replay.estimates, 'no estimate published'
    assert_meets_bar(parameters_of(replay.estimates[-1]), noisy.truth, 'last estimate')
    # the estimate is in the body frame, stamped with the data
    last = replay.estimates[-1]
    assert last.header.frame_id == 'body'
    assert abs(stamp_ns(last) - int(noisy.pose.stamps[-1])) < 1 * NS


def test_one_estimate_per_window_of_data(replay: Replay, noisy: Recording) -> None:
    stamps = np.array([stamp_ns(m) for m in replay.estimates]) / NS - noisy.t0 / NS
    gaps = np.diff(stamps)
    print(
        f'{stamps.size} estimates from t = {stamps[0]:.2f} s to {stamps[-1]:.2f} s '
        f'of data; gaps {gaps.min():.3f} .. {gaps.max():.3f} s'
    )
    # first after min_duration (3 s) of filtered data plus the latency (0.5 s) and the
    # filter's delay; then one per window (1 s) of data; the last one, at the flushed end
    # of the stream, also has the data the latency held back (0.5 s)
    assert stamps[0] <= 3.0 + 0.5 + 1.5, f'first estimate only at t = {stamps[0]:.2f} s'
    assert np.all(gaps > 0), 'estimate stamps must increase'
    assert gaps[:-1].max() <= 1.0 + 1e-3, f'{gaps[:-1].max():.3f} s of data between estimates'
    assert gaps[-1] <= 1.0 + 0.5 + 1e-3, f'{gaps[-1]:.3f} s of data before the flushed end'
    per_second = stamps.size / (stamps[-1] - stamps[0])
    assert per_second >= 1.0, f'{per_second:.2f} estimates per second of data'


def test_pseudo_inertia_is_published_as_a_4x4(replay: Replay, noisy: Recording) -> None:
    msg = replay.matrices[-1]
    assert [(d.size, d.stride) for d in msg.layout.dim] == [(4, 16), (4, 4)]
    H = np.array(msg.data).reshape(4, 4)
    np.testing.assert_allclose(H, H.T, rtol=0, atol=1e-15)
    # H = [[K0, m c], [m c^T, m]] of the same estimate as the InertiaStamped
    p = parameters_of(replay.estimates[-1])
    np.testing.assert_allclose(H, p.pseudo_inertia, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(H, replay.H, rtol=0, atol=0)


def test_diagnostics_report_the_identification(replay: Replay) -> None:
    v, status = replay.values, replay.status
    assert status.level == DiagnosticStatus.OK, status.message
    assert int(v['pose messages received']) == replay.sent[0] == 6001
    assert int(v['wrench messages received']) == replay.sent[1] == 30000
    assert int(v['rejected']) == 0, {k: n for k, n in v.items() if k.startswith('rejected')}
    assert int(v['samples used']) > 5500
    assert abs(float(v['pose rate (Hz)']) - 200.0) < 1.0
    assert abs(float(v['wrench rate (Hz)']) - 1000.0) < 5.0
    assert v['physically consistent'] == 'True'
    assert v['CG converged'] == 'True'
    assert 1 <= int(v['CG iterations']) <= 60
    assert 1.0 <= float(v['condition number']) < 1e3
    assert 0 < float(v['residual RMS']) < 0.1
    assert 0 < float(v['solve time (ms)']) < 1000


def test_final_estimate_matches_offline(replay: Replay, noisy: Recording) -> None:
    # The node's windows, warm-started solves and the flush at the idle stream end feed the
    # same core with the same samples as one offline pass (the core's output does not
    # depend on how the input is chunked); what differs is floating-point summation order
    # and where each CG stops (|gradient| <= 1e-9 |B|, warm vs cold start): measured
    # 1e-10 .. 1e-8 relative in H, asserted 1e-6.
    H_offline = offline_H(noisy)
    H_cli = identify_bag(NOISY_BAG).H
    d_offline, d_cli = relative(replay.H, H_offline), relative(replay.H, H_cli)
    print(f'node vs offline: |dH|/|H| = {d_offline:.2e}; vs fayet_identify {d_cli:.2e}')
    assert d_offline <= 1e-6
    assert d_cli <= 1e-6


def test_reset_empties_the_state(harness: Harness, noisy: Recording) -> None:
    harness.feed(noisy, stop=6.0)
    harness.spin_until(lambda: len(harness.estimates) >= 1, 5.0, 'a first estimate')
    assert harness.node.estimator.sums.count > 0
    response = harness.call(harness.reset_client, Trigger.Request(), '~/reset')
    assert response.success, response.message
    assert 'cleared' in response.message
    node = harness.node
    assert node.estimator.sums.count == 0 and node.estimator.sums.duration == 0
    assert node.estimator.H is None and node.estimator.parameters is None
    values = status_values(harness.diagnostics[-1])
    assert values is not None and values['samples used'] == '0' and values['rejected'] == '0'
    # a new payload: estimates come again, only after min_duration of new data
    before = len(harness.estimates)
    harness.feed(noisy, start=6.0, stop=9.0)
    assert len(harness.estimates) == before, 'an estimate from less than min_duration of data'
    harness.feed(noisy, start=9.0, stop=12.0)
    assert len(harness.estimates) > before, 'no estimate after the reset'
    assert harness.node.estimator.sums.duration < 6.5


def test_bad_parameters_are_rejected_and_the_node_keeps_running(
    harness: Harness, noisy: Recording
) -> None:
    harness.feed(noisy, stop=5.0)
    count = harness.node.estimator.sums.count
    cases = {
        'window': (-1.0, 'window'),
        'wrench_frame': ('sideways', 'sideways'),
        'gravity': ([0.0, 9.81], 'gravity'),
        'half_life': (2.0, 'half_life'),  # keeps less data than min_duration (3 s)
        'wrench_sign': (0, 'wrench_sign'),
        'queue_depth': (10, 'read-only'),
        'cutoff': ('fast', 'type'),
    }
    for name, (value, word) in cases.items():
        before = harness.node.get_parameter(name).value
        (result,) = harness.set_parameters(**{name: value})
        print(f'{name} = {value!r}: {result.reason}')
        assert not result.successful, f'{name} = {value!r} was accepted'
        assert word.lower() in result.reason.lower(), result.reason
        assert harness.node.get_parameter(name).value == before
    assert harness.node.estimator.sums.count == count, 'a rejected change touched the sums'
    before = len(harness.estimates)
    harness.feed(noisy, start=5.0, stop=8.0)
    assert len(harness.estimates) >= before + 2, 'the node stopped publishing'


def test_accepted_parameters_apply(harness: Harness, noisy: Recording) -> None:
    harness.feed(noisy, stop=8.0)
    count = harness.node.estimator.sums.count
    # window and half_life apply live, the sums stay
    (r1, r2) = harness.set_parameters(window=0.5, half_life=60.0)
    assert r1.successful and r2.successful, (r1.reason, r2.reason)
    assert harness.node.estimator.settings.half_life == 60.0
    assert harness.node.estimator.sums.count == count
    n = len(harness.estimates)
    harness.feed(noisy, start=8.0, stop=11.0)
    stamps = [stamp_ns(m) / NS for m in harness.estimates[n:]]
    assert len(stamps) >= 5 and max(np.diff(stamps)) <= 0.5 + 1e-3, stamps
    # the model changes: the sums start again
    (r3,) = harness.set_parameters(cutoff=6.0)
    assert r3.successful, r3.reason
    assert harness.node.preprocessor.settings.cutoff == 6.0
    assert harness.node.estimator.sums.count == 0
    harness.feed(noisy, start=11.0, stop=16.0)
    assert 0 < harness.node.estimator.sums.duration < 5.0
    assert harness.node.estimator.parameters is not None


def test_windows_follow_the_data_not_the_node_clock(noisy: Recording) -> None:
    # use_sim_time with no /clock at all: the node clock stands at 0, and the windows,
    # which count header-stamp time, go on
    h = Harness(use_sim_time=True, flush_after=0.3)
    try:
        h.feed(noisy, stop=7.0)
        h.spin_until(lambda: len(h.estimates) >= 3, 5.0, 'estimates under use_sim_time')
        assert h.node.get_clock().now().nanoseconds == 0
        assert stamp_ns(h.diagnostics[-1]) == 0  # diagnostics are stamped by the node clock
        stamps = [stamp_ns(m) for m in h.estimates]
        assert stamps[-1] - stamps[0] >= 2 * NS  # estimates are stamped by the data
    finally:
        h.close()


def test_poor_excitation_warns(harness: Harness) -> None:
    # almost no rotation (2 mrad) and little translation: the inertia is not observable
    motion = simulate.SumOfSines.robot_excitation(
        np.random.default_rng(3), angle_amplitude=0.002, position_amplitude=0.01
    )
    rec = simulate.record(
        simulate.payload_body(),
        motion.sample,
        duration=6.0,
        pose_rate=200.0,
        wrench_rate=1000.0,
        gravity=[0.0, 0.0, -9.81],
        noise=NOISY,
        rng=np.random.default_rng(4),
    )
    weak = Recording(
        bag.PoseArrays(rec.pose_stamps, rec.positions, rec.quaternions),
        bag.WrenchArrays(rec.wrench_stamps, rec.forces, rec.torques),
        rec.truth,
    )
    harness.feed(weak)
    harness.wait_for_flush()
    status = harness.last_status()
    values = {kv.key: kv.value for kv in status.values}
    print(status.message, values['condition number'])
    assert status.level == DiagnosticStatus.WARN
    assert float(values['condition number']) > 1e3 and 'poor excitation' in status.message


def test_a_replayed_stream_goes_on(harness: Harness, noisy: Recording) -> None:
    # the same 6 s twice, as from a looped bag: the stamps jump back by 6 s; the core starts
    # its alignment over and keeps the sums, so the second pass adds to the first
    harness.feed(noisy, stop=6.0)
    first = harness.node.estimator.sums.duration
    n = len(harness.estimates)
    harness.feed(noisy, stop=6.0)
    values = harness.wait_for_flush()
    print({k: v for k, v in values.items() if k.startswith(('event', 'rejected'))})
    assert int(values['event: time_jump_back']) >= 1
    assert harness.node.estimator.sums.duration > first + 4.0
    assert len(harness.estimates) >= n + 4, 'no estimates in the second pass'
    assert_meets_bar(parameters_of(harness.estimates[-1]), noisy.truth, 'after the replay')


def test_garbage_is_counted_and_dropped(harness: Harness, noisy: Recording) -> None:
    p, w, t0 = noisy.pose, noisy.wrench, noisy.t0
    k = 2000  # pose index at 10 s
    nan = [math.nan, 0.0, 0.0]
    inject = {
        10.0: ('pose', pose_message(p.stamps[k] + NS // 1000, nan, p.quaternions[k])),
        12.0: ('pose', pose_message(p.stamps[k + 400] + NS // 1000, p.positions[k], [0] * 4)),
        # a stamp from the past: 3 s before the stream
        14.0: ('pose', pose_message(p.stamps[k + 200], p.positions[k], p.quaternions[k])),
        16.0: ('wrench', wrench_message(t0 + 16 * NS + 123, nan, [0, 0, 0])),
        # a stamp from tomorrow
        18.0: ('wrench', wrench_message(t0 + 86400 * NS, w.forces[0], w.torques[0])),
        # bytes that are no PoseStamped
        20.0: ('pose', b'\x00\x01\x00\x00not a pose'),
    }
    harness.feed(noisy, inject=inject)
    values = harness.wait_for_flush()
    rejected = {k: int(v) for k, v in values.items() if k.startswith('rejected')}
    print(rejected)
    expected = {
        'rejected: pose_nonfinite': 1,
        'rejected: pose_zero_quaternion': 1,
        'rejected: pose_out_of_order': 1,
        'rejected: wrench_nonfinite': 1,
        'rejected: wrench_stamp_outlier': 1,
        'rejected: pose_undecodable': 1,
    }
    for key, n in expected.items():
        assert rejected.get(key) == n, f'{key}: {rejected.get(key)}'
    assert rejected['rejected'] == sum(expected.values())
    assert int(values['pose messages received']) == 6001 + 4
    assert int(values['wrench messages received']) == 30000 + 2
    # estimates went on after the garbage, and the last one still meets the bar
    after = [m for m in harness.estimates if stamp_ns(m) > t0 + 21 * NS]
    assert len(after) >= 8
    assert_meets_bar(parameters_of(harness.estimates[-1]), noisy.truth, 'with garbage')


# ---------------------------------------------------------------------------- process


def _start_node(*ros_args: str) -> subprocess.Popen:
    ns = new_namespace()
    return subprocess.Popen(
        [sys.executable, '-m', 'fayet_ros.node', '--ros-args', '-r', f'__ns:={ns}', *ros_args],
        env=ros_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=REPO,
    )


def _wait_for_line(proc: subprocess.Popen, word: str, timeout: float = 20.0) -> str:
    """The first output line containing word (the process stays running)."""
    deadline = time.monotonic() + timeout
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    seen = b''
    while time.monotonic() < deadline and proc.poll() is None:
        ready, _, _ = select.select([fd], [], [], 0.1)
        if ready:
            seen += os.read(fd, 65536)
            for line in seen.decode(errors='replace').splitlines():
                if word in line:
                    return line
    proc.kill()
    proc.wait()
    pytest.fail(f'no line with {word!r} from fayet_node within {timeout} s; output:\n{seen!r}')


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_process_remaps_and_stops_cleanly(sig: signal.Signals) -> None:
    proc = _start_node('-r', 'pose:=/robot/pose', '-p', 'window:=0.5')
    try:
        line = _wait_for_line(proc, 'identifying from')
        assert '/robot/pose' in line and '/wrench' in line and 'window 0.5 s' in line, line
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        pytest.fail(f'fayet_node did not stop within 10 s of {sig.name}')
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, out
    assert 'Traceback' not in out, out


def test_process_refuses_a_bad_parameter() -> None:
    proc = subprocess.run(
        [sys.executable, '-m', 'fayet_ros.node', '--ros-args', '-p', 'wrench_frame:=sideways'],
        env=ros_env(),
        capture_output=True,
        text=True,
        timeout=30,
        cwd=REPO,
    )
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines()[-1].startswith('error: '), proc.stderr
    assert 'sideways' in proc.stderr and 'Traceback' not in proc.stderr
