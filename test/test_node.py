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
import json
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
from support import (  # noqa: E402
    BIAS,
    NODE_ESTIMATOR,
    NOISY,
    NS,
    REPO,
    BagRecording,
    errors,
    identify_as_cli,
    load_bag,
    recording_of,
    static_poses,
)

from fayet_ros import sim  # noqa: E402
from fayet_ros.core.estimator import Estimator, EstimatorSettings  # noqa: E402
from fayet_ros.core.inertia import InertialParameters  # noqa: E402
from fayet_ros.core.screening import MARGIN  # noqa: E402
from fayet_ros.pipeline.offline import identify_bag  # noqa: E402
from fayet_ros.pipeline.state_file import state_meta  # noqa: E402
from fayet_ros.preprocess.preprocessor import Preprocessor, PreprocessSettings  # noqa: E402
from fayet_ros.report.messages import parameters_of_inertia  # noqa: E402
from fayet_ros.ros.node import STATUS_NAME, FayetNode  # noqa: E402

pytestmark = pytest.mark.ros

NOISY_BAG = REPO / 'bags' / 'payload_noisy'
BAR = {'mass': 0.002, 'com': 1e-3, 'inertia': 0.02}  # the bars
# Every wait is for an event (a message, a count, a reply); on a loaded machine it can take
# long, and only a failure pays the whole of it
WAIT = 60.0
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


Recording = BagRecording


def parameters_of(msg: InertiaStamped) -> InertialParameters:
    return parameters_of_inertia(msg.inertia)


def assert_meets_bar(est: InertialParameters, truth: InertialParameters, what: str) -> None:
    e = errors(est, truth)
    assert e['mass'] <= BAR['mass'], f'{what}: mass error {100 * e["mass"]:.3f} % > 0.2 %'
    assert e['com'] <= BAR['com'], f'{what}: COM error {1e3 * e["com"]:.3f} mm > 1 mm'
    assert e['inertia'] <= BAR['inertia'], f'{what}: inertia {100 * e["inertia"]:.3f} % > 2 %'


def stamp_ns(msg: Any) -> int:
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


def vector_value(value: str) -> tuple[NDArray[np.float64], str]:
    """A vector of the diagnostics, ``[x, y, z] in FRAME``: (the vector, the frame)."""
    numbers, found, frame = value.partition('] in ')
    assert found and numbers.startswith('['), f'not a vector with its frame: {value!r}'
    return np.array([float(x) for x in numbers[1:].split(',')]), frame


def status_values(msg: DiagnosticArray) -> dict[str, str] | None:
    for status in msg.status:
        if status.name == STATUS_NAME:
            return {kv.key: kv.value for kv in status.values}
    return None


def offline_H(rec: Recording, settings: PreprocessSettings = PreprocessSettings()) -> NDArray:
    """The same core over the same arrays in one piece: push all, finish, one cold solve."""
    pre = Preprocessor(settings)
    est = Estimator(NODE_ESTIMATOR)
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
    env['PYTHONFAULTHANDLER'] = '1'  # a crash of a node prints its Python stack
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
        # the idle flush (flush_after s of wall time without a message) is held while this
        # client publishes (a stall of this process is no end of the stream) and comes back
        # in wait_for_flush
        self.flush_after = parameters.get('flush_after')
        self._flush_held = False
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
            WAIT,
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

    def _hold_flush(self, hold: bool) -> None:
        if self.flush_after is None or self.flush_after == 0 or hold == self._flush_held:
            return
        value = 0.0 if hold else float(self.flush_after)
        (result,) = self.node.set_parameters([Parameter('flush_after', value=value)])
        assert result.successful, result.reason
        self._flush_held = hold

    def publish(self, pose: list[Any], wrench: list[Any]) -> None:
        """Publish, then spin until the node has taken every message sent so far."""
        self._hold_flush(True)
        for msg in pose:
            self.pose_pub.publish(msg)
        for msg in wrench:
            self.wrench_pub.publish(msg)
        self.sent[0] += len(pose)
        self.sent[1] += len(wrench)
        self.spin_until(
            lambda: tuple(self.node.received) == tuple(self.sent),
            WAIT,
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

    def flushed_end(self) -> dict[str, str] | None:
        """Diagnostics values of the node's idle flush after it took every message sent, or
        None while it has not come: the newest status that counts them all and more flushes
        than the last status that did not (on a loaded machine this process can stall for
        longer than flush_after between two batches, and a flush then is not the end)."""
        before, end = 0, None
        for msg in self.diagnostics:
            values = status_values(msg)
            if values is None:
                continue
            got = [int(values[f'{k} messages received']) for k in ('pose', 'wrench')]
            if got != self.sent:
                before, end = int(values['flushes']), None
            elif int(values['flushes']) > before:
                end = values
        return end

    def wait_for_flush(self, timeout: float = WAIT) -> dict[str, str]:
        """Spin until the node has flushed the end of the stream (:meth:`flushed_end`) and
        its estimates have all arrived; the diagnostics values of then."""
        self._hold_flush(False)
        self.spin_until(
            lambda: self.flushed_end() is not None,
            timeout,
            f'fayet_node to flush the end of the stream ({self.sent} messages sent)',
        )
        values = self.flushed_end()
        assert values is not None
        published = int(values['estimates published'])
        self.spin_until(
            lambda: len(self.estimates) >= published and len(self.matrices) >= published,
            WAIT,
            f'the {published} estimates published',
        )
        return values

    def call(self, client: Any, request: Any, what: str) -> Any:
        future = client.call_async(request)
        self.spin_until(future.done, WAIT, what)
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
    """Everything a whole-bag replay produced (one replay serves several tests), and what
    ``~/save`` wrote after it (``save_dir``: tool.urdf, tool.yaml, tool.json)."""

    estimates: list[InertiaStamped]
    matrices: list[Float64MultiArray]
    status: DiagnosticStatus
    values: dict[str, str]
    H: NDArray
    sent: list[int]
    estimator: Estimator
    saved: Any
    saved_parameters: InertialParameters
    save_dir: Path


@pytest.fixture(scope='module')
def replay(noisy: Recording, tmp_path_factory: pytest.TempPathFactory) -> Iterable[Replay]:
    save_dir = tmp_path_factory.mktemp('save')
    h = Harness(flush_after=0.3, save_path=str(save_dir / 'tool'))
    try:
        h.feed(noisy)
        values = h.wait_for_flush()
        status = h.last_status()
        est = h.node.identifier.estimator
        assert est.H is not None
        # the node's estimator as it stands (its sums, weights, last solve), for the oracles
        copy = Estimator(est.settings)
        copy.load_arrays(est.to_arrays())
        copy.result = est.result
        H = est.H.copy()
        save = h.node.create_client(Trigger, 'fayet_node/save')
        h.spin_until(save.service_is_ready, WAIT, 'the ~/save service')
        saved = h.call(save, Trigger.Request(), '~/save')
        estimate = h.node.identifier.estimate
        assert estimate is not None and estimate.parameters is not None
        yield Replay(
            list(h.estimates), list(h.matrices), status, values, H, list(h.sent), copy,
            saved, estimate.parameters, save_dir,
        )  # fmt: skip
    finally:
        h.close()


# ---------------------------------------------------------------------------- tests


def test_converges_on_the_noisy_bag(replay: Replay, noisy: Recording) -> None:
    assert replay.estimates, 'no estimate published'
    assert_meets_bar(parameters_of(replay.estimates[-1]), noisy.truth, 'last estimate')
    # the estimate is in the body frame, stamped with the data
    last = replay.estimates[-1]
    assert last.header.frame_id == 'body'
    assert abs(stamp_ns(last) - int(noisy.pose.stamps[-1])) < 1 * NS


def test_one_estimate_per_window_of_data(replay: Replay, noisy: Recording) -> None:
    stamps = np.array([stamp_ns(m) for m in replay.estimates]) / NS - noisy.t0 / NS
    gaps = np.diff(stamps)
    # ~/pseudo_inertia: every window (1 s) after min_duration (3 s) of filtered data, the
    # latency (0.5 s) and the filter's start (0.9 s), and at the flushed end
    assert len(replay.matrices) >= 30 - 5 - 1, f'{len(replay.matrices)} pseudo-inertias'
    # inertia: once mass, com and inertia are identified, which needs 12 blocks (1 s) of
    # data for an uncertainty, plus the latency, the filter's start and a window; then one
    # per window of data; the last one, at the flushed end of the stream, also has the data
    # the latency held back (0.5 s) and the contact screening's delay line (MARGIN: the
    # newest samples wait that long before they go into the sums)
    assert stamps[0] <= 12.0 + 0.5 + 1.0 + 1.0, f'first estimate only at t = {stamps[0]:.2f} s'
    assert np.all(gaps > 0), 'estimate stamps must increase'
    assert gaps[:-1].max() <= 1.0 + 1e-3, f'{gaps[:-1].max():.3f} s of data between estimates'
    assert gaps[-1] <= 1.0 + 0.5 + MARGIN + 1e-3, f'{gaps[-1]:.3f} s before the flushed end'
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


@pytest.fixture(scope='module')
def offline() -> Any:
    """fayet_identify's identification of the bag (the defaults of the command line)."""
    return identify_as_cli(NOISY_BAG).estimate


def test_diagnostics_report_the_identification(replay: Replay, offline: Any) -> None:
    v, status = replay.values, replay.status
    assert status.level == DiagnosticStatus.OK, status.message
    assert int(v['pose messages received']) == replay.sent[0] == 6001
    assert int(v['wrench messages received']) == replay.sent[1] == 30000
    assert int(v['rejected']) == 0, {k: n for k, n in v.items() if k.startswith('rejected')}
    assert int(v['samples used']) == offline.samples
    assert abs(float(v['pose rate (Hz)']) - 200.0) < 1.0
    assert abs(float(v['wrench rate (Hz)']) - 1000.0) < 5.0
    assert v['physically consistent'] == 'True'
    # the solve behind the published estimate: converged, within the exact termination of
    # CG (n iterations for n unknowns; two solves with the clock offset, M53)
    est = replay.estimator
    assert v['CG converged'] == 'True'
    assert int(v['CG iterations']) == est.result.iterations
    n_unknowns = est.layout.n
    bound = (2 if est.settings.lag else 1) * n_unknowns
    cold = Estimator(est.settings)
    cold.sums = est.sums.copy()
    cold.solve()
    assert cold.result is not None and cold.result.iterations <= bound
    assert 1 <= est.result.iterations <= bound, (est.result.iterations, bound)
    # the force weight the node ended at is the one a cold solve of the same sums finds
    # (each stops within 1 % of the fixed point, _WEIGHT_TOLERANCE)
    weight = float(v['force weight (m)'])
    assert abs(math.log(weight / cold.force_weight)) <= 0.02, (weight, cold.force_weight)
    # solve time: reported (its figure is make bench's, bench/bench_node.py)
    assert math.isfinite(float(v['solve time (ms)'])) and float(v['solve time (ms)']) > 0
    # the fit, the excitation and the standard deviations are the offline identification's
    # (the same samples, H to 1e-6: test_final_estimate_matches_offline), to the digits shown
    u = offline.uncertainty
    assert float(v['residual RMS']) == pytest.approx(offline.residual_rms, rel=1e-4)
    assert float(v['condition number']) == pytest.approx(u.condition, rel=1e-3)
    assert int(v['uncertainty blocks']) == u.blocks
    assert float(v['mass std (kg)']) == pytest.approx(u.std_mass, rel=1e-2)
    np.testing.assert_allclose(vector_value(v['com std (m)'])[0], u.std_com, rtol=1e-2)
    assert float(v['inertia std max (kg m^2)']) == pytest.approx(u.std_inertia.max(), rel=1e-2)
    # identification: everything identified, nothing withheld
    assert status.message.startswith('m 2') and 'not identified' not in status.message
    assert v['withheld'] == 'none'
    assert all(v[f'identified: {part}'] == 'True' for part in ('mass', 'com', 'inertia'))
    assert v['unexcited directions'] == 'none'
    assert vector_value(v['com std (m)'])[1] == 'body'
    assert vector_value(v['com (m)'])[1] == 'body' and 'm in body from' in status.message
    assert v['constraint H > 0 active'] == 'False'
    assert float(v['unconstrained distance (relative)']) == 0.0
    assert {'event: time_jump_back', 'event: pose_interpolated'} <= set(v)
    assert v['state file'] == 'off'


def test_save_writes_the_estimate_a_controller_loads(replay: Replay, noisy: Recording) -> None:
    import xml.etree.ElementTree as ET

    import yaml

    # (~/save called after the replay's flushed end: the estimate the node publishes)
    assert replay.saved.success, replay.saved.message
    p, folder = replay.saved_parameters, replay.save_dir
    link = ET.parse(folder / 'tool.urdf').getroot()
    assert link.tag == 'link' and link.get('name') == 'payload'
    inertial = link.find('inertial')
    assert inertial is not None
    xyz = [float(v) for v in inertial.find('origin').get('xyz').split()]
    np.testing.assert_allclose(xyz, p.com, rtol=1e-12)
    assert float(inertial.find('mass').get('value')) == pytest.approx(p.mass, rel=1e-12)
    tensor = inertial.find('inertia').attrib
    assert float(tensor['ixy']) == pytest.approx(p.inertia[0, 1], rel=1e-12)
    doc = yaml.safe_load((folder / 'tool.yaml').read_text())
    tool = doc['gravity_compensation']['params']['tool']
    assert tool['mass'] == pytest.approx(p.mass, rel=1e-12)
    np.testing.assert_allclose(tool['CoG'], p.com, rtol=1e-12)
    saved = json.loads((folder / 'tool.json').read_text())
    assert saved['mass'] == pytest.approx(p.mass, rel=1e-12) and saved['bias']['estimated']
    assert_meets_bar(p, noisy.truth, 'saved')
    # what was saved is what was published last
    published = parameters_of(replay.estimates[-1]).pseudo_inertia
    np.testing.assert_allclose(p.pseudo_inertia, published, rtol=1e-9, atol=1e-12)


def test_final_estimate_matches_offline(replay: Replay, noisy: Recording, offline: Any) -> None:
    # The node's windows, warm-started solves and the flush at the idle stream end feed the
    # same core with the same samples as one offline pass (the core's output does not
    # depend on how the input is chunked); what differs is floating-point summation order
    # and where each CG stops (|gradient| <= 1e-9 |B|, warm vs cold start): measured
    # 1e-10 .. 1e-8 relative in H, asserted 1e-6.
    H_offline = offline_H(noisy)
    H_cli = offline.H
    d_offline, d_cli = relative(replay.H, H_offline), relative(replay.H, H_cli)
    assert d_offline <= 1e-6
    assert d_cli <= 1e-6


def test_the_inputs_never_wake_the_executor_and_batches_change_no_estimate(
    noisy: Recording, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the node's timer takes the input subscriptions (the executor never waits on them: a
    # message does not wake it) and pushes what it took every _PUSH_PERIOD of wall time;
    # pushed at every take instead, the same samples make the same windows and estimates
    from fayet_ros.ros import node as node_module

    runs = []
    for period in (0.0, node_module._PUSH_PERIOD):
        monkeypatch.setattr(node_module, '_PUSH_PERIOD', period)
        h = Harness(flush_after=0.3)
        try:
            inputs = [
                s for s in h.node.subscriptions if s.topic_name.endswith(('/pose', '/wrench'))
            ]
            assert len(inputs) == 2
            assert not any(h.executor.can_execute(s) for s in inputs)
            published: list[NDArray] = []
            outputs = h.node.outputs
            publish = outputs.estimate

            def record(
                estimate: Any, publish: Any = publish, out: list = published, **kwargs: Any
            ) -> None:
                out.append(estimate.H.copy())
                publish(estimate, **kwargs)

            monkeypatch.setattr(outputs, 'estimate', record)
            h.feed(noisy, stop=10.0, step=0.25)  # bursts of 250 wrenches and 50 poses
            values = h.wait_for_flush()
            assert [int(values[f'{k} messages received']) for k in ('pose', 'wrench')] == h.sent
            runs.append(published)
        finally:
            h.close()
    unbatched, batched = runs
    assert len(batched) == len(unbatched) >= 5
    for a, b in zip(unbatched, batched, strict=True):
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-15)


def test_reset_empties_the_state(harness: Harness, noisy: Recording) -> None:
    harness.feed(noisy, stop=12.0)
    harness.spin_until(lambda: len(harness.estimates) >= 1, WAIT, 'a first published estimate')
    assert harness.estimates[-1].inertia.m > 1.9
    assert harness.node.identifier.estimator.sums.count > 0
    response = harness.call(harness.reset_client, Trigger.Request(), '~/reset')
    assert response.success, response.message
    assert 'cleared' in response.message
    node = harness.node
    assert (
        node.identifier.estimator.sums.count == 0 and node.identifier.estimator.sums.duration == 0
    )
    assert node.identifier.estimator.H is None and node.identifier.estimator.parameters is None
    values = status_values(harness.diagnostics[-1])
    assert values is not None and values['samples used'] == '0' and values['rejected'] == '0'
    # the latched `inertia` no longer carries the old payload: a subscriber that joins now
    # gets m = 0, "no estimate"
    late: list[InertiaStamped] = []
    harness.client.create_subscription(InertiaStamped, 'inertia', late.append, LATCHED)
    harness.spin_until(lambda: bool(late), WAIT, 'the latched inertia for a late subscriber')
    assert len(late) == 1 and late[0].inertia.m == 0.0, [m.inertia.m for m in late]
    assert values['estimate'] == 'none: reset: a new payload'
    # a new payload: estimates come again, only after min_duration of new data
    before = len(harness.matrices)
    harness.feed(noisy, start=12.0, stop=15.0)
    assert len(harness.matrices) == before, 'an estimate from less than min_duration of data'
    harness.feed(noisy, start=15.0, stop=18.0)
    harness.spin_until(lambda: len(harness.matrices) > before, WAIT, 'an estimate after reset')
    assert harness.node.identifier.estimator.sums.duration < 6.5


def test_bad_parameters_are_rejected_and_the_node_keeps_running(
    harness: Harness, noisy: Recording
) -> None:
    harness.feed(noisy, stop=5.0)
    count = harness.node.identifier.estimator.sums.count
    cases = {
        'window': (-1.0, 'window'),
        'wrench_frame': ('sideways', 'sideways'),
        'gravity': ([0.0, 9.81], 'gravity'),
        'half_life': (2.0, 'half_life'),  # keeps less data than min_duration (3 s)
        'wrench_sign': (0, 'wrench_sign'),
        'queue_depth': (10, 'read-only'),
        'state_file': ('/tmp/elsewhere.npz', 'read-only'),
        'state_period': (-1.0, 'state_period'),
        'cutoff': ('fast', 'type'),
    }
    for name, (value, word) in cases.items():
        before = harness.node.get_parameter(name).value
        (result,) = harness.set_parameters(**{name: value})
        assert not result.successful, f'{name} = {value!r} was accepted'
        assert word.lower() in result.reason.lower(), result.reason
        assert harness.node.get_parameter(name).value == before
    assert harness.node.identifier.estimator.sums.count == count, (
        'a rejected change touched the sums'
    )
    before = len(harness.matrices)
    harness.feed(noisy, start=5.0, stop=8.0)
    harness.spin_until(
        lambda: len(harness.matrices) >= before + 2, WAIT, 'estimates after the rejections'
    )


def test_accepted_parameters_apply(harness: Harness, noisy: Recording) -> None:
    harness.feed(noisy, stop=15.0)  # identified (and published) from about 13.6 s on
    count = harness.node.identifier.estimator.sums.count
    # window and half_life apply live, the sums stay
    (r1, r2) = harness.set_parameters(window=0.5, half_life=60.0)
    assert r1.successful and r2.successful, (r1.reason, r2.reason)
    assert harness.node.identifier.estimator.settings.half_life == 60.0
    assert harness.node.identifier.estimator.sums.count == count
    n = len(harness.estimates)
    harness.feed(noisy, start=15.0, stop=18.0)
    stamps = [stamp_ns(m) / NS for m in harness.estimates[n:]]
    assert len(stamps) >= 5 and max(np.diff(stamps)) <= 0.5 + 1e-3, stamps
    # the model changes: the sums start again
    (r3,) = harness.set_parameters(cutoff=6.0)
    assert r3.successful, r3.reason
    assert harness.node.identifier.preprocessor.settings.cutoff == 6.0
    assert harness.node.identifier.estimator.sums.count == 0
    harness.feed(noisy, start=18.0, stop=23.0)
    assert 0 < harness.node.identifier.estimator.sums.duration < 5.0
    assert harness.node.identifier.estimator.parameters is not None


@pytest.mark.slow
def test_a_wrong_gravity_is_named_live(harness: Harness, noisy: Recording) -> None:
    # the node keeps no samples to try candidates on: the mean measured force names the
    # suspect (a z-down base frame, then a robot on a wall)
    for gravity, start in (([0.0, 0.0, 9.81], 0.0), ([9.81, 0.0, 0.0], 8.0)):
        (result,) = harness.set_parameters(gravity=gravity)
        assert result.successful, result.reason
        harness.feed(noisy, start=start, stop=start + 8.0)
        status = harness.node.status()
        v = {kv.key: kv.value for kv in status.values}
        assert v['fit'] == 'FAILS' and status.level == DiagnosticStatus.WARN
        assert 'does not fit' in status.message and ': gravity)' in status.message
        # either reading: the force points away from the gravity set, or it agrees only
        # with the wrench's sign reversed (auto_sign, misled by the wrong gravity)
        line = v['fit warnings']
        set_ = ' '.join(f'{g:g}' for g in gravity)
        assert '; gravity: ' in line and f'the {set_} set' in line, line
        assert 'gravity 0 0 -9.81' in line, line
        assert harness.estimates == [] or all(m.inertia.m == 0 for m in harness.estimates)
    # the right one: no suspect
    (result,) = harness.set_parameters(gravity=[0.0, 0.0, -9.81])
    assert result.successful, result.reason
    harness.feed(noisy, start=16.0, stop=30.0)
    v = {kv.key: kv.value for kv in harness.node.status().values}
    assert v['fit'] == 'ok' and v['fit warnings'] == 'none', v['fit warnings']


def test_windows_follow_the_data_not_the_node_clock(noisy: Recording) -> None:
    # use_sim_time with no /clock at all: the node clock stands at 0, and the windows,
    # which count header-stamp time, go on
    h = Harness(use_sim_time=True, flush_after=0.3)
    try:
        h.feed(noisy, stop=17.0)  # identified (and published) from about 13.6 s on
        h.spin_until(lambda: len(h.estimates) >= 3, WAIT, 'estimates under use_sim_time')
        assert h.node.get_clock().now().nanoseconds == 0
        assert stamp_ns(h.diagnostics[-1]) == 0  # diagnostics are stamped by the node clock
        stamps = [stamp_ns(m) for m in h.estimates]
        assert stamps[-1] - stamps[0] >= 2 * NS  # estimates are stamped by the data
    finally:
        h.close()


def test_poor_excitation_warns(harness: Harness) -> None:
    # almost no rotation (2 mrad) and little translation: the inertia is not observable
    motion = sim.SumOfSines.robot_excitation(
        np.random.default_rng(3), angle_amplitude=0.002, position_amplitude=0.01
    )
    rec = recording_of(motion, duration=6.0, seed=4)
    weak = BagRecording.of(rec)
    harness.feed(weak)
    harness.wait_for_flush()
    status = harness.last_status()
    values = {kv.key: kv.value for kv in status.values}
    assert status.level == DiagnosticStatus.WARN
    assert float(values['condition number']) > 1e3 and 'poor excitation' in status.message


def test_slow_motion_withholds_the_inertia(harness: Harness) -> None:
    # slow, gravity-dominated motion (test_uncertainty.py): orientation changes, but hardly
    # any angular acceleration; mass and centre of mass are identified, the inertia is not
    slow = sim.SumOfSines.robot_excitation(
        np.random.default_rng(4), base_frequency=0.004, position_amplitude=0.01
    )
    rec = recording_of(slow, duration=20.0, seed=5)
    weak = BagRecording.of(rec)
    harness.feed(weak)
    v = harness.wait_for_flush()
    status = harness.last_status()
    # the estimate was made (every window), but not published as one on `inertia`
    assert int(v['pseudo_inertia published']) >= 10 and len(harness.matrices) >= 10
    assert harness.estimates == [] and v['estimates published'] == '0', 'inertia published'
    # ... and the diagnostics say what is withheld and why
    assert status.level == DiagnosticStatus.WARN
    assert v['identified: mass'] == 'True' and v['identified: com'] == 'True'
    assert v['identified: inertia'] == 'False'
    assert v['withheld'] == 'inertia'
    assert 'not identified: inertia' in status.message and 'withheld' in status.message
    assert 'angular acceleration' in status.message
    # what is identified is there to read, with its standard deviation
    mass, std = float(v['mass (kg)']), float(v['mass std (kg)'])
    assert abs(mass - rec.truth.mass) <= max(4 * std, 1e-4 * rec.truth.mass), (mass, std)
    com, frame = vector_value(v['com (m)'])
    assert frame == 'body'
    assert np.linalg.norm(com - rec.truth.com) <= 1e-3
    assert float(v['inertia std max (kg m^2)']) > 1e-4  # the reason: large
    # the published pseudo-inertia is physically consistent (H > 0) nonetheless
    H = np.array(harness.matrices[-1].data).reshape(4, 4)
    assert np.linalg.eigvalsh(H).min() > 0


def test_a_replayed_stream_goes_on(harness: Harness, noisy: Recording) -> None:
    # the same 6 s twice, as from a looped bag: the stamps jump back by 6 s; the core starts
    # its alignment over and keeps the sums, so the second pass adds to the first
    harness.feed(noisy, stop=6.0)
    first = harness.node.identifier.estimator.sums.duration
    n = len(harness.matrices)
    harness.feed(noisy, stop=6.0)
    values = harness.wait_for_flush()
    assert int(values['event: time_jump_back']) >= 1
    assert harness.node.identifier.estimator.sums.duration > first + 4.0
    # (10 s of data: too few for an uncertainty, so on ~/pseudo_inertia only)
    assert len(harness.matrices) >= n + 4, 'no estimates in the second pass'
    H = np.array(harness.matrices[-1].data).reshape(4, 4)
    p = InertialParameters.from_pseudo_inertia(H)
    assert_meets_bar(p, noisy.truth, 'after the replay')


def test_garbage_is_counted_and_dropped(noisy: Recording, replay: Replay) -> None:
    # jump 3 s (default 1 s): room for a stamp that is late beyond the reorder latency
    # (0.5 s) and still within `jump` of the stream (out of order, not an outlier)
    harness = Harness(flush_after=0.3, jump=3.0)
    try:
        values = _garbage(harness, noisy)
    finally:
        harness.close()
    # the window grid follows the data clock: no far-off stamp ended a window early
    assert values['windows'] == replay.values['windows'], 'garbage changed the windows'


def _garbage(harness: Harness, noisy: Recording) -> dict[str, str]:
    p, w, t0 = noisy.pose, noisy.wrench, noisy.t0
    k = 2000  # pose index at 10 s
    nan = [math.nan, 0.0, 0.0]
    late = k + 340  # 11.7 s, sent at 14 s
    inject = {
        10.0: ('pose', pose_message(p.stamps[k] + NS // 1000, nan, p.quaternions[k])),
        12.0: ('pose', pose_message(p.stamps[k + 400] + NS // 1000, p.positions[k], [0] * 4)),
        # 2.3 s late: within `jump` (3 s) of the stream, but its slot went to the core long
        # ago (the latency is 0.5 s, a window 1 s): out of order
        14.0: ('pose', pose_message(p.stamps[late] + NS // 1000, p.positions[late],
                                    p.quaternions[late])),
        # an hour old: far from the stream's time, and alone: an outlier, not a jump back
        15.0: ('pose', pose_message(p.stamps[k] - 3600 * NS, p.positions[k], p.quaternions[k])),
        16.0: ('wrench', wrench_message(t0 + 16 * NS + 123, nan, [0, 0, 0])),
        # a stamp from tomorrow: an outlier, not a gap
        18.0: ('wrench', wrench_message(t0 + 86400 * NS, w.forces[0], w.torques[0])),
        # bytes that are no PoseStamped
        20.0: ('pose', b'\x00\x01\x00\x00not a pose'),
    }  # fmt: skip
    harness.feed(noisy, inject=inject)
    values = harness.wait_for_flush()
    rejected = {k: int(v) for k, v in values.items() if k.startswith('rejected')}
    expected = {
        'rejected: pose_nonfinite': 1,
        'rejected: pose_zero_quaternion': 1,
        'rejected: pose_out_of_order': 1,
        'rejected: pose_stamp_outlier': 1,
        'rejected: wrench_nonfinite': 1,
        'rejected: wrench_stamp_outlier': 1,
        'rejected: pose_undecodable': 1,
    }
    for key, n in expected.items():
        assert rejected.get(key) == n, f'{key}: {rejected.get(key)} (all: {rejected})'
    assert rejected['rejected'] == sum(expected.values())
    assert int(values['event: time_jump_back']) == 0, 'a lone old stamp taken for a jump'
    assert int(values['pose messages received']) == 6001 + 5
    assert int(values['wrench messages received']) == 30000 + 2
    # nothing else was lost: as many samples as without the garbage (edges of the 30 s only)
    assert int(values['samples used']) > 5700, values['samples used']
    # estimates went on after the garbage, one per window (the last at the flushed end, with
    # the latency's data too), and the last one meets the bar
    after = [stamp_ns(m) for m in harness.estimates if stamp_ns(m) > t0 + 21 * NS]
    gaps = np.diff(after) / NS
    assert len(after) >= 8 and gaps[:-1].max() <= 1.0 + 1e-3, gaps
    assert_meets_bar(parameters_of(harness.estimates[-1]), noisy.truth, 'with garbage')
    return values


@pytest.mark.slow
def test_the_damaged_stream_live(harness: Harness) -> None:
    # bags/payload_damaged as it arrives (scripts/make_bags.py: the noisy payload, seed 1,
    # damaged by sim.damage with seed 5), published in arrival order, 0.1 s at a time
    rec = sim.payload_experiment(
        gravity=[0.0, 0.0, -9.81], noise=NOISY, rng=np.random.default_rng(1)
    )
    d = sim.damage(rec, np.random.default_rng(5))
    start = int(min(d.pose_log.min(), d.wrench_log.min()))
    end = int(max(d.pose_log.max(), d.wrench_log.max())) + 1
    ip = iw = 0
    for edge in range(start + NS // 10, end + NS // 10, NS // 10):
        jp = int(np.searchsorted(d.pose_log, edge))
        jw = int(np.searchsorted(d.wrench_log, edge))
        poses = [
            pose_message(d.pose_stamps[i], d.positions[i], d.quaternions[i]) for i in range(ip, jp)
        ]
        wrenches = [
            wrench_message(d.wrench_stamps[i], d.forces[i], d.torques[i]) for i in range(iw, jw)
        ]
        harness.publish(poses, wrenches)
        ip, iw = jp, jw
    values = harness.wait_for_flush()
    rejected = {k.split(': ')[1]: int(v) for k, v in values.items() if k.startswith('rejected:')}
    events = {k.split(': ')[1]: int(v) for k, v in values.items() if k.startswith('event:')}
    assert int(values['pose messages received']) == d.pose_stamps.size
    assert int(values['wrench messages received']) == d.wrench_stamps.size
    # every defect counted by its cause, as offline (test_damaged.py)
    for cause, n in [
        ('pose_nonfinite', 20), ('pose_zero_quaternion', 10), ('pose_zero_stamp', 10),
        ('wrench_zero_stamp', 30), ('pose_duplicate', 30), ('wrench_duplicate', 100),
        ('wrench_nonfinite', 50), ('pose_out_of_order', 0), ('wrench_out_of_order', 0),
        ('pose_stamp_outlier', 0), ('wrench_stamp_outlier', 0),
    ]:  # fmt: skip
        assert rejected.get(cause) == n, f'{cause}: {rejected.get(cause)}, injected {n}'
    # 40 injected, one on a NaN sample: 39 reach the spike gate (as offline)
    assert rejected['wrench_spike'] == 39
    assert 55 <= rejected['pose_no_wrench'] <= 65  # poses inside the 0.3 s wrench dropout
    assert int(values['rejected']) == sum(rejected.values())
    assert events['time_jump_back'] == 1  # the looped first 3 s
    assert events['pose_interpolated'] == 40 and events['pose_quaternion_normalised'] >= 95
    # it kept publishing: one estimate a window once identified, through both dropouts, and
    # after the jump back (the last ones are stamped in the replayed first 3 s)
    stamps = (np.array([stamp_ns(m) for m in harness.estimates]) - rec.pose_stamps[0]) / NS
    k = int(np.argmax(stamps)) + 1  # estimates of the first pass, then of the loop
    first, loop = stamps[:k], stamps[k:]
    assert first.size >= 30 - 15 - 2, f'{first.size} estimates in the first pass'
    # (at most a window, plus the 0.3 s wrench dropout and the filter's restart after it)
    assert np.diff(first).max() <= 1.0 + 0.3 + 1.0, f'a pause: {np.diff(first)}'
    assert loop.size >= 1 and np.all(loop < 3.0), 'no estimate after the jump back'
    final = parameters_of(harness.estimates[-1])
    assert_meets_bar(final, rec.truth, 'damaged stream, live')
    # the same data offline, in one piece: the same estimate (up to the solve's path, see
    # test_play.py's test_node_resumes_after_kill_9: about 1e-6)
    H_offline = identify_bag(REPO / 'bags' / 'payload_damaged').estimate.H
    difference = relative(final.pseudo_inertia, H_offline)
    assert difference <= 3e-6


# ---------------------------------------------------------------------------- state file


def _state_status(h: Harness) -> tuple[DiagnosticStatus, dict[str, str]]:
    h.spin_until(lambda: bool(h.diagnostics), WAIT, 'diagnostics')
    status = h.last_status()
    return status, {kv.key: kv.value for kv in status.values}


@pytest.mark.parametrize('damage', ['corrupt', 'incompatible', 'not a state'])
def test_an_untrusted_state_file_is_ignored_with_a_reason(
    tmp_path: Path, damage: str, capfd: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / 'state.npz'
    if damage == 'corrupt':  # e.g. a disk that lost the end of the file
        Estimator(NODE_ESTIMATOR).save(path, **state_meta(PreprocessSettings()))
        path.write_bytes(path.read_bytes()[:1000])
        word = 'not readable'
    elif damage == 'incompatible':  # sums made for another gravity
        Estimator(NODE_ESTIMATOR).save(
            path, **state_meta(PreprocessSettings(gravity=(0.0, 0.0, -9.80)))
        )
        word = 'gravity'
    else:  # an npz of the right format and settings, but with sums missing
        meta = {f'meta_{k}': np.array(v) for k, v in state_meta(PreprocessSettings()).items()}
        np.savez(
            path,
            format=np.array(Estimator.STATE_FORMAT),
            unknowns=np.array(Estimator(NODE_ESTIMATOR).layout.n),
            block_lengths=np.array(EstimatorSettings().block_lengths),
            P=np.eye(4),
            **meta,
        )
        word = '`Q`'
    h = Harness(state_file=str(path))
    try:
        status, v = _state_status(h)
        assert (
            h.node.identifier.estimator.sums.count == 0 and h.node.identifier.estimator.H is None
        )
        assert v['state file status'].startswith('ignored at start: '), v['state file status']
        assert word in v['state file status']
        assert status.level == DiagnosticStatus.WARN and 'state file ignored' in status.message
        assert v['state resumed at start'] == 'no'
        # never trusted, never lost: moved aside, and a new state is written in its place
        assert not path.exists() and (tmp_path / 'state.npz.rejected').exists()
        # and said in the log (rcutils writes to stderr)
        log = capfd.readouterr().err
        assert 'state file not trusted, starting empty' in log and word in log, log
    finally:
        h.close()


def test_state_is_saved_every_window_resumed_and_deleted_by_reset(
    tmp_path: Path, noisy: Recording
) -> None:
    path = tmp_path / 'state.npz'
    first = Harness(state_file=str(path), state_period=2.0)
    try:
        first.feed(noisy, stop=16.0)
        _, v = _state_status(first)
        saved = first.node.identifier.estimator.sums.copy()
        unsaved = float(v['state unsaved data (s)'])
        # every 2 s of data, to the nearest window (1 s): about 12.6 / 2 saves
        saves, duration = int(v['state saves']), first.node.identifier.estimator.sums.duration
        assert abs(saves - duration / 2.0) <= 1.5, f'{saves} saves of {duration:.1f} s'
        assert 0.0 <= unsaved < 2.0 + 0.5 + 1e-6
        assert path.exists() and v['state file status'].startswith('saved ')
        assert first.estimates, 'no estimate from 16 s of data'
    finally:
        first.close()  # no clean shutdown: as after a kill, the last save is what is left
    second = Harness(state_file=str(path))
    try:
        node = second.node
        # resumed at start, the estimate published at once (before any new data)
        second.spin_until(lambda: len(second.estimates) >= 1, WAIT, 'the resumed estimate')
        status, v = _state_status(second)
        assert abs(saved.duration - unsaved - node.identifier.estimator.sums.duration) < 1e-9
        assert v['state resumed at start'].startswith(
            f'{node.identifier.estimator.sums.count} samples'
        )
        assert status.level == DiagnosticStatus.OK, status.message
        # the resumed sums go on with new data (a new stream: 5 s, less the latency, the
        # filter's start and the last window's half)
        second.feed(noisy, start=16.0, stop=21.0)
        assert node.identifier.estimator.sums.duration > saved.duration - unsaved + 2.0
        assert path.exists()
        response = second.call(second.reset_client, Trigger.Request(), '~/reset')
        assert response.success and 'state file deleted' in response.message, response.message
        assert not path.exists()
    finally:
        second.close()
    # reset: a restart starts empty
    third = Harness(state_file=str(path))
    try:
        _, v = _state_status(third)
        assert third.node.identifier.estimator.sums.count == 0
        assert v['state file status'] == 'none at start: started empty'
    finally:
        third.close()


def test_a_clean_shutdown_saves_the_buffered_end(tmp_path: Path, noisy: Recording) -> None:
    path = tmp_path / 'state.npz'
    h = Harness(state_file=str(path), state_period=100.0, flush_after=0.0)
    try:
        h.feed(noisy, stop=5.0)
        node = h.node
        assert not path.exists(), 'saved before 100 s of data'
        before = node.identifier.estimator.sums.count
        saved = node.save_state_on_exit()  # what main() does after Ctrl-C or SIGTERM
        assert saved is not None and saved[0] and 'state saved' in saved[1], saved
        saved = Estimator(NODE_ESTIMATOR)
        saved.load(path, **state_meta(PreprocessSettings()))
        # the buffered end (the last window, the latency) went into the sums first: the
        # state holds every sample of the 5 s, as offline
        pre = Preprocessor()
        p, w = noisy.pose, noisy.wrench
        i, j = p.stamps < noisy.t0 + 5 * NS, w.stamps < noisy.t0 + 5 * NS
        pre.push_poses(p.stamps[i], p.positions[i], p.quaternions[i])
        pre.push_wrenches(w.stamps[j], w.forces[j], w.torques[j])
        expected = len(pre.finish())
        assert saved.sums.count == node.identifier.estimator.sums.count == expected > before
    finally:
        h.close()


# ---------------------------------------------------------------------------- process


def _start_node(*ros_args: str) -> subprocess.Popen:
    ns = new_namespace()
    return subprocess.Popen(
        [sys.executable, '-m', 'fayet_ros.ros.node', '--ros-args', '-r', f'__ns:={ns}', *ros_args],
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


@pytest.mark.parametrize(
    'parameter, word',
    [('wrench_frame:=sideways', 'sideways'), ('state_file:=/no/such/dir/s.npz', '/no/such/dir')],
    ids=['wrench_frame', 'state_file'],
)
def test_process_refuses_a_bad_parameter(parameter: str, word: str) -> None:
    proc = subprocess.run(
        [sys.executable, '-m', 'fayet_ros.ros.node', '--ros-args', '-p', parameter],
        env=ros_env(),
        capture_output=True,
        text=True,
        timeout=30,
        cwd=REPO,
    )
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines()[-1].startswith('error: '), proc.stderr
    assert word in proc.stderr and 'Traceback' not in proc.stderr


# ---------------------------------------------------------------------------- configuration


def test_the_example_parameter_file_lists_every_parameter_at_its_default() -> None:
    import yaml

    from fayet_ros.pipeline.parameters import PARAMETERS

    config = yaml.safe_load((REPO / 'config' / 'fayet_node.yaml').read_text())
    values = config['/**/fayet_node']['ros__parameters']
    # (python scripts/settings_table.py writes it)
    assert set(values) == set(PARAMETERS)
    for name, (default, _) in PARAMETERS.items():
        assert values[name] == default, name


def test_a_parameter_file_with_integers_for_floats_starts_the_node(tmp_path: Path) -> None:
    # what people write: `window: 2`, `cutoff: 3` (integers where floats are expected)
    params = tmp_path / 'params.yaml'
    params.write_text("'/**/fayet_node':\n  ros__parameters:\n    window: 2\n    cutoff: 3\n")
    proc = _start_node('--params-file', str(params))
    try:
        line = _wait_for_line(proc, 'identifying from')
        assert 'window 2 s' in line, line
        assert 'pose ' in line and '(geometry_msgs/PoseStamped)' in line, line
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0 and 'Traceback' not in out, out


def test_a_cutoff_above_the_pose_nyquist_is_refused(harness: Harness, noisy: Recording) -> None:
    harness.feed(noisy, stop=2.0)  # the pose rate is known: 200 Hz
    (result,) = harness.set_parameters(cutoff=600.0)
    assert not result.successful and '80 Hz' in result.reason, result.reason
    assert harness.node.get_parameter('cutoff').value == 4.0


def test_a_cutoff_too_high_from_the_start_is_an_error_with_the_reason(noisy: Recording) -> None:
    h = Harness(flush_after=0.3, cutoff=600.0)
    try:
        h.feed(noisy, stop=2.0)
        h.spin_until(
            lambda: h.last_status().level == DiagnosticStatus.ERROR, WAIT, 'an ERROR status'
        )
        status = h.last_status()
        assert 'cutoff 600 Hz' in status.message and '80 Hz' in status.message, status.message
        values = {kv.key: kv.value for kv in status.values}
        # the first window's poses (1 s of 200 Hz), dropped and counted
        assert int(values['rejected: pose_cutoff_too_high']) > 150
        assert h.node.identifier.estimator.sums.count == 0
    finally:
        h.close()


def test_a_cutoff_too_high_found_by_the_idle_flush_is_an_error_not_a_crash(
    noisy: Recording,
) -> None:
    # less data than a window: the first processing is the idle flush's, where the pose rate
    # becomes known and the cutoff is refused (it raised out of the executor's timer)
    h = Harness(flush_after=0.3, cutoff=600.0, window=10.0)
    try:
        h.feed(noisy, stop=2.0)
        h._hold_flush(False)  # (held while the harness publishes)
        h.spin_until(
            lambda: h.last_status().level == DiagnosticStatus.ERROR, 5.0, 'an ERROR status'
        )
        assert 'cutoff 600 Hz' in h.last_status().message, h.last_status().message
        assert h.node.identifier.estimator.sums.count == 0
    finally:
        h.close()


@pytest.mark.slow
def test_static_poses_identify_mass_com_and_offset_and_withhold_the_inertia(
    harness: Harness,
) -> None:
    rec = static_poses(seed=3)  # 12 orientations, 3 s each, slow moves between them
    bias: list[WrenchStamped] = []
    harness.client.create_subscription(WrenchStamped, 'fayet_node/bias', bias.append, LATCHED)
    harness.feed(BagRecording.of(rec))
    v = harness.wait_for_flush()
    assert harness.estimates == [] or all(m.inertia.m == 0 for m in harness.estimates)
    assert v['identified: mass'] == 'True' and v['identified: com'] == 'True'
    assert v['identified: inertia'] == 'False' and v['withheld'] == 'inertia'
    assert abs(float(v['mass (kg)']) - rec.truth.mass) <= 2e-3 * rec.truth.mass
    harness.spin_until(lambda: bool(bias), WAIT, 'the offset on ~/bias')
    f = bias[-1].wrench.force
    np.testing.assert_allclose([f.x, f.y, f.z], BIAS.bias_force, rtol=0, atol=0.05)


def test_the_causal_contact_wrench_is_one_per_input_wrench_at_once(noisy: Recording) -> None:
    """``contact_filter: causal`` (the default): once the estimate fits, every input wrench
    gets its ~/contact_wrench in the callback that took it (when the node has taken a
    batch, its contact wrenches are published: none waits for a window), exactly one, with
    the input's stamp and frame; the gravity and the payload taken out (no contact here)."""
    h = Harness(flush_after=0.3)
    try:
        contacts: list[WrenchStamped] = []
        h.client.create_subscription(
            WrenchStamped, 'fayet_node/contact_wrench', contacts.append,
            QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE),
        )  # fmt: skip
        h.spin_until(
            lambda: h.node.outputs.contact.get_subscription_count() >= 1,
            WAIT,
            'contact subscriber',
        )
        h.feed(noisy, stop=6.0, step=0.05)
        first = h.node.contacts_published
        assert first > 0, 'no estimate that fits after 6 s'
        n = h.sent[1]
        h.feed(noisy, start=6.0, stop=9.0, step=0.05)
        # each batch's wrenches went out as the node took them
        assert h.node.contacts_published - first == h.sent[1] - n
        h.spin_until(
            lambda: len(contacts) >= h.node.contacts_published, WAIT, 'the contact wrenches'
        )
        got = np.array([stamp_ns(c) for c in contacts])
        stamps = noisy.wrench.stamps
        hi = noisy.t0 + int(9.0 * NS)
        expected = stamps[(stamps >= got[0]) & (stamps < hi)]
        np.testing.assert_array_equal(got, expected)  # one each, in order, stamped like it
        assert {c.header.frame_id for c in contacts} == {'body'}
        force = np.array(
            [[c.wrench.force.x, c.wrench.force.y, c.wrench.force.z] for c in contacts]
        )
        # without a contact: what is left is noise and the lag of the accelerations (a few
        # N on this motion, bench/bench_contact.py), not the payload's 20 N of gravity
        assert np.sqrt(np.mean(force**2)) < 4.0, np.sqrt(np.mean(force**2))
    finally:
        h.close()


def test_a_payload_change_live_and_the_contact_wrench(tmp_path: Path) -> None:
    """+0.5 kg grasped at 20 s of 40: m = 0 on the latched inertia at the change, the new
    payload meets the live bar within 10 s of data after it; ~/contact_wrench
    (``contact_filter: smoothed``) is published per input wrench while someone subscribes,
    near the sensor's noise without a contact."""
    from fayet_ros import sim
    from fayet_ros.pipeline.recordings import write_recording

    second = sim.payload_body_plus()
    rec = sim.payload_experiment(
        duration=40.0, gravity=[0.0, 0.0, -9.81], noise=sim.NOISY,
        rng=np.random.default_rng(8), switch=(20.0, second),
    )  # fmt: skip
    write_recording(rec, str(tmp_path / 'switch'))
    bag = load_bag(tmp_path / 'switch')
    h = Harness(flush_after=0.3, contact_filter='smoothed')
    try:
        contacts: list[WrenchStamped] = []
        h.client.create_subscription(
            WrenchStamped, 'fayet_node/contact_wrench', contacts.append, 1000
        )
        h.spin_until(
            lambda: h.node.outputs.contact.get_subscription_count() >= 1,
            WAIT,
            'contact subscriber',
        )
        h.feed(bag, stop=19.5)
        before = [m for m in h.estimates if m.inertia.m > 0]
        assert before, 'no estimate of the first payload'
        assert_meets_bar(parameters_of(before[-1]), rec.truth, 'first payload')
        # one per input wrench once the estimate fits (the first seconds have none)
        assert h.node.contacts_published > 15 * 1000, h.node.contacts_published
        h.spin_until(lambda: len(contacts) >= 50, WAIT, 'contact wrenches on the topic')
        force = np.array(
            [[c.wrench.force.x, c.wrench.force.y, c.wrench.force.z] for c in contacts]
        )
        assert np.sqrt(np.mean(force**2)) < 2 * sim.NOISY.force
        assert contacts[-1].header.frame_id == 'body'
        # stamped like the input wrench it belongs to, to the nanosecond
        sent = set(bag.wrench.stamps.tolist())
        got = [c.header.stamp.sec * 10**9 + c.header.stamp.nanosec for c in contacts]
        assert set(got) <= sent, sorted(set(got) - sent)[:3]
        n = len(h.estimates)
        h.feed(bag, start=19.5, stop=30.0)
        after = h.estimates[n:]
        zero = [i for i, m in enumerate(after) if m.inertia.m == 0.0]
        assert zero, 'the old payload was not withdrawn at the change'
        new = [m for m in after[zero[0] :] if m.inertia.m > 0]
        assert new, 'no estimate of the new payload within 10 s of data'
        assert_meets_bar(parameters_of(new[-1]), second, 'new payload')
        values = status_values(h.diagnostics[-1])
        assert values is not None and values['event: payload_change'] == '1'
        assert values['fit'] == 'ok'
    finally:
        h.close()
