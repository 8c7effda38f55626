"""fayet_play as a subprocess, and fayet_node + fayet_play as two processes over DDS.

Each test runs its processes in a namespace of its own (the bag's absolute topics remapped
into it), so nothing else on the machine and domain can cross-talk.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import threading
import time
from typing import Any

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '57')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import InertiaStamped, PoseStamped, WrenchStamped  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from support import NODE_ESTIMATOR, NOISY, payload_recording  # noqa: E402
from test_node import (  # noqa: E402
    NOISY_BAG,
    NS,
    REPO,
    WAIT,
    assert_meets_bar,
    load_bag,
    new_namespace,
    offline_H,
    parameters_of,
    relative,
    ros_env,
    stamp_ns,
    status_values,
)

from fayet_ros import bag  # noqa: E402
from fayet_ros.core.estimator import Estimator  # noqa: E402
from fayet_ros.core.inertia import InertialParameters  # noqa: E402
from fayet_ros.core.sums import FayetSums  # noqa: E402
from fayet_ros.pipeline.state_file import state_meta  # noqa: E402
from fayet_ros.preprocess.preprocessor import Preprocessor, PreprocessSettings  # noqa: E402
from fayet_ros.ros.play import BagSource, Player, PlaySettings  # noqa: E402

pytestmark = pytest.mark.ros

BIG = QoSProfile(depth=100_000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(
    depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
BAG_TOPICS = ('/pose', '/wrench', '/ground_truth/inertia', '/clock')


class Listener:
    """A node of its own context in namespace ns; ``got[topic]`` = [(arrival s, msg)]."""

    def __init__(self, ns: str, topics: dict[str, tuple[type, QoSProfile]]) -> None:
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('fayet_test_listener', namespace=ns, context=self.context)
        self.got: dict[str, list[tuple[float, Any]]] = {name: [] for name in topics}
        self.subscriptions = {
            name: self.node.create_subscription(cls, name, self._append(name), qos)
            for name, (cls, qos) in topics.items()
        }
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _append(self, name: str) -> Callable[[Any], None]:
        box = self.got[name]
        return lambda msg: box.append((time.monotonic(), msg))

    def messages(self, name: str) -> list[Any]:
        return [m for _, m in self.got[name]]

    def spin_until(self, done: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not done():
            if time.monotonic() > deadline:
                pytest.fail(f'timed out after {timeout:g} s waiting for {what}')
            self.executor.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def remaps(ns: str) -> list[str]:
    """ROS arguments that move the bag's absolute topics into namespace ns."""
    out = ['--ros-args']
    for topic in BAG_TOPICS:
        out += ['-r', f'{topic}:={ns}{topic}']
    return out


def play(bag_path: Path, ns: str, *args: str, background: bool = False) -> subprocess.Popen:
    """``background``: started as a shell starts ``cmd &``, with SIGINT ignored."""
    return subprocess.Popen(
        [sys.executable, '-m', 'fayet_ros.ros.play', str(bag_path), *args, *remaps(ns)],
        env=ros_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
        preexec_fn=(lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if background else None,
    )


def finish(proc: subprocess.Popen, timeout: float, what: str) -> tuple[str, str]:
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f'{what} did not end within {timeout:g} s; stderr:\n{err}')


@pytest.fixture
def listeners() -> Iterable[list[Listener]]:
    made: list[Listener] = []
    yield made
    for listener in made:
        listener.close()


@pytest.fixture(scope='module')
def short_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    """3 s of the noisy payload; every 50th wrench message logged 200 ms late."""
    rec = payload_recording(duration=3.0, noise=NOISY, seed=4)
    wrench_log = rec.wrench_stamps.copy()
    wrench_log[::50] += 200_000_000
    path = tmp_path_factory.mktemp('play') / 'short'
    truth = rec.truth
    bag.write_bag(
        path,
        pose=bag.PoseArrays(rec.pose_stamps, rec.positions, rec.quaternions, 'world'),
        wrench=bag.WrenchArrays(rec.wrench_stamps, rec.forces, rec.torques, 'body'),
        inertia=bag.InertiaRecord(
            int(rec.pose_stamps[0]), 'body', truth.mass, truth.com, truth.inertia
        ),
        log_times=(rec.pose_stamps, wrench_log),
    )
    return path, (rec, wrench_log)


def _stream_topics() -> dict[str, tuple[type, QoSProfile]]:
    return {
        'pose': (PoseStamped, BIG),
        'wrench': (WrenchStamped, BIG),
        'ground_truth/inertia': (InertiaStamped, LATCHED),
    }


# ---------------------------------------------------------------------------- fayet_play


def test_play_publishes_the_recorded_messages(short_bag: Any, listeners: list) -> None:
    path, (rec, wrench_log) = short_bag
    ns = new_namespace()
    listener = Listener(ns, _stream_topics())
    listeners.append(listener)
    proc = play(path, ns, '--rate', '4')
    listener.spin_until(lambda: proc.poll() is not None, WAIT, 'fayet_play to end')
    out, err = finish(proc, WAIT, 'fayet_play')
    assert proc.returncode == 0, err
    listener.spin_until(
        lambda: (
            len(listener.got['wrench']) >= rec.wrench_stamps.size
            and len(listener.got['pose']) >= rec.pose_stamps.size
        ),
        WAIT,
        'every message',
    )
    poses, wrenches = listener.messages('pose'), listener.messages('wrench')
    assert len(poses) == rec.pose_stamps.size and len(wrenches) == rec.wrench_stamps.size
    # header stamps and values as recorded; each topic in log-time order
    np.testing.assert_array_equal([stamp_ns(m) for m in poses], rec.pose_stamps)
    in_log_order = rec.wrench_stamps[np.argsort(wrench_log, kind='stable')]
    np.testing.assert_array_equal([stamp_ns(m) for m in wrenches], in_log_order)
    p = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for m in poses])
    np.testing.assert_array_equal(p, rec.positions)
    assert {m.header.frame_id for m in poses} == {'world'}
    assert {m.header.frame_id for m in wrenches} == {'body'}
    # the ground truth, latched
    (truth,) = listener.messages('ground_truth/inertia')
    assert truth.inertia.m == rec.truth.mass and truth.header.frame_id == 'body'
    assert f'/pose {rec.pose_stamps.size}' in err and f'/wrench {rec.wrench_stamps.size}' in err


class _Timed:
    """A publisher that notes when each message went out (then publishes it)."""

    def __init__(self, publisher: Any, name: str, log: list[tuple[float, str]]) -> None:
        self.publisher, self.name, self.log = publisher, name, log

    def publish(self, raw: Any) -> None:
        self.log.append((time.perf_counter(), self.name))
        self.publisher.publish(raw)

    def __getattr__(self, attribute: str) -> Any:
        return getattr(self.publisher, attribute)


def test_play_paces_by_log_time(short_bag: Any) -> None:
    # Pacing puts every message at or after its deadline, first + (log time - first log
    # time) / rate, on the player's clock: a bound no load of the machine can break (a late
    # player is late, never early). The player's own publishers, timed in this process; how
    # near their deadlines messages arrive is a figure of make bench (bench/bench_play.py).
    path, (rec, wrench_log) = short_bag
    rate = 2.0
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    published: list[tuple[float, str]] = []
    try:
        node = rclpy.create_node('fayet_play_paced', namespace=new_namespace(), context=context)
        source = BagSource(str(path), topics=['/pose', '/wrench'])
        player = Player(node, source, PlaySettings(rate=rate, wait_subscribers=0))
        for name, publisher in list(player.publishers.items()):
            player.publishers[name] = _Timed(publisher, name, published)
        player.run()
        played = [(topic, log_ns) for topic, log_ns, _ in source.messages()]
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    assert [name for _, name in published] == [topic for topic, _ in played]
    assert len(published) == rec.pose_stamps.size + rec.wrench_stamps.size
    logs = np.array([log_ns for _, log_ns in played])
    assert np.all(np.diff(logs) >= 0), 'not in log-time order'
    times = np.array([t for t, _ in published])
    # (a message due within 1 ms is sent at once, play._AHEAD: sleeps are not finer)
    early = (logs - logs[0]) / NS / rate - (times - times[0])
    assert early.max() <= 1.1e-3, f'{np.sum(early > 1.1e-3)} messages before their deadline'
    # (the whole bag took at least its log span at the rate)
    span = (max(rec.pose_stamps[-1], wrench_log.max()) - rec.pose_stamps[0]) / NS
    assert times[-1] - times[0] >= span / rate - 1.1e-3


def test_play_clock_and_start(short_bag: Any, listeners: list) -> None:
    path, (rec, _) = short_bag
    ns = new_namespace()
    topics = {'pose': (PoseStamped, BIG), 'clock': (Clock, BIG)}
    listener = Listener(ns, topics)
    listeners.append(listener)
    proc = play(path, ns, '--rate', '2', '--start', '1.0', '--clock', '50', '--topics', '/pose',
                '--quiet')  # fmt: skip
    listener.spin_until(lambda: proc.poll() is not None, WAIT, 'fayet_play to end')
    _, err = finish(proc, WAIT, 'fayet_play')
    assert proc.returncode == 0 and err == '', err
    listener.spin_until(lambda: len(listener.got['pose']) >= 401, WAIT, 'the poses from 1 s on')
    t0 = int(rec.pose_stamps[0])
    stamps = np.array([stamp_ns(m) for m in listener.messages('pose')])
    np.testing.assert_array_equal(stamps, rec.pose_stamps[rec.pose_stamps >= t0 + NS])
    # /clock: the playback position, from --start on, never back (how many per second is
    # the machine's: a figure, not a check)
    listener.spin_until(lambda: len(listener.got['clock']) >= 2, WAIT, '/clock')
    clock = np.array([m.clock.sec * NS + m.clock.nanosec for m in listener.messages('clock')])
    assert np.all(np.diff(clock) >= 0), '/clock went back'
    assert clock[0] >= t0 + NS - 1 and clock[-1] <= int(rec.pose_stamps[-1])
    assert clock[-1] > clock[0]


@pytest.mark.parametrize(
    'make, word',
    [
        (lambda tmp: tmp / 'missing', 'no such bag'),
        (lambda tmp: tmp, 'not a rosbag2'),
    ],
    ids=['missing', 'not-a-bag'],
)
def test_play_refuses_a_bad_bag(tmp_path: Path, make: Callable, word: str) -> None:
    proc = subprocess.run(
        [sys.executable, '-m', 'fayet_ros.ros.play', str(make(tmp_path))],
        env=ros_env(),
        capture_output=True,
        text=True,
        timeout=WAIT,
        cwd=REPO,
    )
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('error: ') and word in lines[0], proc.stderr


def test_play_refuses_an_unknown_topic(short_bag: Any) -> None:
    path, _ = short_bag
    proc = subprocess.run(
        [sys.executable, '-m', 'fayet_ros.ros.play', str(path), '--topics', '/nope'],
        env=ros_env(),
        capture_output=True,
        text=True,
        timeout=WAIT,
        cwd=REPO,
    )
    assert proc.returncode == 1
    assert proc.stderr.startswith('error: ') and '/nope' in proc.stderr, proc.stderr


@pytest.mark.parametrize(
    ('sig', 'background'),
    [(signal.SIGINT, False), (signal.SIGTERM, False), (signal.SIGINT, True)],
    ids=['SIGINT', 'SIGTERM', 'SIGINT, started in the background'],
)
def test_play_stops_cleanly(
    short_bag: Any, listeners: list, sig: signal.Signals, background: bool
) -> None:
    path, _ = short_bag
    ns = new_namespace()
    listener = Listener(ns, {'pose': (PoseStamped, BIG)})
    listeners.append(listener)
    proc = play(path, ns, '--loop', '--topics', '/pose', background=background)
    listener.spin_until(lambda: len(listener.got['pose']) > 10, WAIT, 'poses from fayet_play')
    proc.send_signal(sig)
    _, err = finish(proc, WAIT, f'fayet_play after {sig.name}')
    assert proc.returncode == 0, err
    assert 'Traceback' not in err, err


# ---------------------------------------------------------------------------- two processes


@pytest.mark.slow
def test_node_and_play_over_dds(listeners: list) -> None:
    """The issue's outside client: the 30 s noisy bag (wrench 1 kHz, pose 200 Hz) at 2x
    real time into fayet_node over DDS; estimates subscribed by this test."""
    rec = load_bag(NOISY_BAG)
    ns = new_namespace()
    node = subprocess.Popen(
        [
            sys.executable, '-m', 'fayet_ros.ros.node', '--ros-args',
            '-r', f'__ns:={ns}', '-r', '/diagnostics:=diagnostics', '-p', 'flush_after:=1.0',
            *(x for p in reliable_inputs(ns) for x in ('-p', p)),
        ],
        env=ros_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=REPO,
    )  # fmt: skip
    try:
        listener = Listener(
            ns,
            {
                'inertia': (InertiaStamped, LATCHED),
                'diagnostics': (DiagnosticArray, QoSProfile(depth=100)),
            },
        )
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
        # the QoS override took: the node's wrench subscription is reliable
        listener.spin_until(
            lambda: bool(listener.node.get_subscriptions_info_by_topic(f'{ns}/wrench')),
            WAIT,
            "the node's wrench subscription",
        )
        (info,) = listener.node.get_subscriptions_info_by_topic(f'{ns}/wrench')
        assert info.qos_profile.reliability == ReliabilityPolicy.RELIABLE
        player = play(NOISY_BAG, ns, '--rate', '2', '--wait-timeout', '60')
        listener.spin_until(lambda: player.poll() is not None, 2 * WAIT, 'fayet_play to end')
        _, play_err = finish(player, WAIT, 'fayet_play')
        assert player.returncode == 0, play_err

        values = wait_flushed_end(listener, sent_counts(play_err))
        published = int(values['estimates published'])
        listener.spin_until(
            lambda: len(listener.got['inertia']) >= published, WAIT, 'every estimate'
        )
    finally:
        node.send_signal(signal.SIGINT)
        node_out, _ = finish(node, WAIT, 'fayet_node after SIGINT')
    assert node.returncode == 0 and 'Traceback' not in node_out, node_out
    # none lost: the node took every message fayet_play sent
    sent = {name: int(n) for name, n in (w.rsplit(' ', 1) for w in _per_topic(play_err))}
    assert int(values['pose messages received']) == sent['/pose'] == 6001
    assert int(values['wrench messages received']) == sent['/wrench'] == 30000
    assert int(values['rejected']) == 0
    estimates = listener.messages('inertia')
    stamps = np.array([stamp_ns(m) for m in estimates]) / NS
    per_second = len(estimates) / (stamps[-1] - stamps[0])
    assert per_second >= 1.0
    assert_meets_bar(parameters_of(estimates[-1]), rec.truth, 'two processes, last estimate')
    # the same data offline: the last estimate agrees (see test_node: summation order and
    # where CG stops; with no message lost nothing else differs)
    H = parameters_of(estimates[-1]).pseudo_inertia
    difference = relative(H, offline_H(rec))
    assert difference <= 1e-6


def _per_topic(stderr: str) -> list[str]:
    """'topic count' items of fayet_play's summary line."""
    line = next(x for x in stderr.splitlines() if 'published' in x)
    return line[line.index('(') + 1 : line.rindex(')')].split(', ')


def reliable_inputs(ns: str, topics: Iterable[str] = ('pose', 'wrench')) -> list[str]:
    """fayet_node parameters that make its input subscriptions reliable (standard ROS 2 QoS
    overrides). The tests that count every message use them: a best-effort subscription
    (the default) may drop messages at the transport when the machine is loaded (seen:
    2 pose + 9 wrench messages of 36000 in one run of the suite), a reliable one has them
    resent."""
    return [f'qos_overrides.{ns}/{t}.subscription.reliability:=reliable' for t in topics]


class NodeProcess:
    """fayet_node as a subprocess in namespace ns; its output lines collected as they come."""

    def __init__(self, ns: str, *parameters: str) -> None:
        args = [x for p in parameters for x in ('-p', p)]
        self.proc = subprocess.Popen(
            [
                sys.executable, '-m', 'fayet_ros.ros.node', '--ros-args',
                '-r', f'__ns:={ns}', '-r', '/diagnostics:=diagnostics', *args,
            ],
            env=ros_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            cwd=REPO,
        )  # fmt: skip
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())

    def line(self, word: str) -> str | None:
        return next((x for x in self.lines if word in x), None)

    def output(self) -> str:
        self._reader.join(timeout=5.0)
        return '\n'.join(self.lines)

    def stop(self, sig: signal.Signals, what: str) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=WAIT)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            pytest.fail(f'fayet_node did not end within {WAIT:g} s of {what}:\n{self.output()}')


def _last_values(listener: Listener, since: float = 0.0) -> dict[str, str] | None:
    """Diagnostics values of the newest status that arrived after ``since`` (monotonic)."""
    for arrival, msg in reversed(listener.got['diagnostics']):
        values = status_values(msg)
        if values is not None and arrival > since:
            return values
    return None


def flushed_end(
    listener: Listener, sent: tuple[int, int], since: float = 0.0, flushed: bool = True
) -> dict[str, str] | None:
    """Diagnostics values of the node's idle flush after it took every message sent (pose,
    wrench), or None while it has not come: the newest status (after ``since``, monotonic)
    that counts them all and more flushes than the last status that did not. On a loaded
    machine the player can stall for longer than flush_after, and a flush that came before
    the last messages is not the end of the bag. ``flushed`` False: the newest status that
    counts them all, flushed or not."""
    before, end = 0, None
    for arrival, msg in listener.got['diagnostics']:
        values = status_values(msg)
        if values is None or arrival <= since:
            continue
        got = (int(values['pose messages received']), int(values['wrench messages received']))
        if got != sent:
            before, end = int(values['flushes']), None
        elif int(values['flushes']) > before or not flushed:
            end = values
    return end


def wait_flushed_end(
    listener: Listener,
    sent: tuple[int, int],
    since: float = 0.0,
    timeout: float = WAIT,
    flushed: bool = True,
) -> dict[str, str]:
    """Spin until :func:`flushed_end` comes; fail saying what the node last counted."""
    try:
        listener.spin_until(
            lambda: flushed_end(listener, sent, since, flushed) is not None, timeout, 'the end'
        )
    except pytest.fail.Exception:
        last = _last_values(listener, since) or {}
        got = [last.get(f'{k} messages received') for k in ('pose', 'wrench')]
        pytest.fail(
            f'no status{" of an idle flush" if flushed else ""} after every message within '
            f'{timeout:g} s: the node counts {got} (pose, wrench) of {list(sent)} sent, '
            f'flushes {last.get("flushes")}'
        )
    values = flushed_end(listener, sent, since, flushed)
    assert values is not None
    return values


def sent_counts(stderr: str, pose: str = '/pose', wrench: str = '/wrench') -> tuple[int, int]:
    """(pose, wrench) messages fayet_play says it published."""
    sent = {name: int(n) for name, n in (w.rsplit(' ', 1) for w in _per_topic(stderr))}
    return sent[pose], sent[wrench]


def _samples(rec: Any, lo: int, hi: int) -> Any:
    """The core's samples of the recording's messages with stamps in [lo, hi) ns, as one
    stream (pushed whole, finished)."""
    pre = Preprocessor(PreprocessSettings())
    p = (rec.pose.stamps >= lo) & (rec.pose.stamps < hi)
    w = (rec.wrench.stamps >= lo) & (rec.wrench.stamps < hi)
    pre.push_poses(rec.pose.stamps[p], rec.pose.positions[p], rec.pose.quaternions[p])
    pre.push_wrenches(rec.wrench.stamps[w], rec.wrench.forces[w], rec.wrench.torques[w])
    return pre.finish()


@pytest.mark.slow
def test_node_resumes_after_kill_9(tmp_path: Path, listeners: list) -> None:
    """fayet_play plays the first 15.5 s of the noisy bag into fayet_node (state file on,
    saved every window, 1 s); the node is killed with SIGKILL with the last half window and
    the reorder latency not yet in its sums; a new node resumes from the state file and
    fayet_play plays the rest of the bag (--start 15.5: the restarted node sees only what is
    sent after it is up, nothing is counted twice). The uninterrupted run is the offline
    identification of the whole bag, which a node run matches to 1e-6 (see
    test_node_and_play_over_dds)."""
    rec = load_bag(NOISY_BAG)
    split = 15.5  # s of data played before the kill: half a window after a save
    state = tmp_path / 'state.npz'
    ns = new_namespace()
    listener = Listener(
        ns,
        {
            'inertia': (InertiaStamped, LATCHED),
            'diagnostics': (DiagnosticArray, QoSProfile(depth=100)),
        },
    )
    listeners.append(listener)
    rate = '3'
    # the first node: no idle flush, so that the end of the first part stays unprocessed
    first = NodeProcess(ns, f'state_file:={state}', 'flush_after:=0.0', *reliable_inputs(ns))
    second: NodeProcess | None = None
    try:
        listener.spin_until(
            lambda: (
                listener.subscriptions['inertia'].get_publisher_count() >= 1
                or first.proc.poll() is not None
            ),
            WAIT,
            'the first fayet_node to come up',
        )
        listener.spin_until(
            lambda: first.line('no state file') is not None or first.proc.poll() is not None,
            WAIT,
            'the first fayet_node to say it starts empty',
        )
        assert first.proc.poll() is None, first.output()
        player = play(
            NOISY_BAG, ns, '--rate', rate, '--duration', str(split),
            '--topics', '/pose', '/wrench', '--wait-timeout', '60',
        )  # fmt: skip
        listener.spin_until(lambda: player.poll() is not None, 2 * WAIT, 'the first part played')
        _, err = finish(player, WAIT, 'fayet_play (first part)')
        assert player.returncode == 0, err
        # the kill comes once the node has taken every message sent (on a loaded machine its
        # callbacks may trail the player): what it loses is then the policy's, not the load's
        before_kill = wait_flushed_end(listener, sent_counts(err), flushed=False)
        assert before_kill is not None and int(before_kill['state saves']) >= 10, before_kill
        killed_at = time.monotonic()
        first.stop(signal.SIGKILL, 'SIGKILL')
        assert first.proc.returncode == -signal.SIGKILL
        assert state.exists(), 'no state file after 15 s of data'

        second = NodeProcess(ns, f'state_file:={state}', 'flush_after:=1.0', *reliable_inputs(ns))
        listener.spin_until(
            lambda: second.line('resumed') is not None or second.proc.poll() is not None,
            WAIT,
            'the second fayet_node to resume',
        )
        resumed = second.line('resumed')
        assert resumed is not None, second.output()
        match = re.search(r'resumed (\d+) samples / ([0-9.]+) s of data', resumed)
        assert match is not None, resumed
        restored_count = int(match.group(1))
        # the resumed estimate is published at once (15 s of data: identified)
        listener.spin_until(
            lambda: any(t > killed_at for t, _ in listener.got['inertia']),
            WAIT,
            'the resumed estimate',
        )
        up_at = time.monotonic()
        player = play(
            NOISY_BAG, ns, '--rate', rate, '--start', str(split),
            '--topics', '/pose', '/wrench', '--wait-timeout', '60',
        )  # fmt: skip
        listener.spin_until(lambda: player.poll() is not None, 2 * WAIT, 'the rest played')
        _, play_err = finish(player, WAIT, 'fayet_play (the rest)')
        assert player.returncode == 0, play_err

        values = wait_flushed_end(listener, sent_counts(play_err), up_at)
        assert values is not None
        listener.spin_until(
            lambda: (
                sum(t > killed_at for t, _ in listener.got['inertia'])
                >= int(values['estimates published'])
            ),
            WAIT,
            'every estimate of the second node',
        )
    finally:
        codes = [n.stop(signal.SIGINT, 'SIGINT') for n in (first, second) if n is not None]
    assert 'Traceback' not in first.output() + second.output()
    assert codes[1] == 0, second.output()
    # what the restarted node took: every message of the rest, nothing from before
    sent = {name: int(n) for name, n in (w.rsplit(' ', 1) for w in _per_topic(play_err))}
    lo = rec.t0 + int(round(split * NS))
    assert int(values['pose messages received']) == sent['/pose'] == (rec.pose.stamps >= lo).sum()
    assert int(values['wrench messages received']) == sent['/wrench']
    assert int(values['rejected']) == 0

    # 1. a kill -9 loses at most one window (state_period) and the reorder latency: the
    # restored sums against the samples an uninterrupted run has from the same 15.5 s
    part1 = _samples(rec, rec.t0, lo)
    at_kill = float(part1.weights.sum())
    restored = float(match.group(2))
    lost = at_kill - restored
    assert restored >= at_kill - 1.0 - 0.5 - 0.1, f'{lost:.3f} s of data lost by the kill'
    # 2. nothing counted twice: the final sums are the restored ones plus the rest
    part2 = _samples(rec, lo, rec.t0 + 100 * NS)
    assert int(values['samples used']) == restored_count + len(part2), values['samples used']
    # ... and the estimate is theirs: the first part's samples up to the last save, then the
    # rest (the core's output does not depend on chunking). What differs is the solve's
    # path: the force weight, re-estimated while it moves by more than 10 %, and where CG
    # stops; solving these same sums from other starts differs by 0.4-1.0e-6.
    sums = FayetSums()
    sums.add(
        part1.Psi[:restored_count], part1.Gamma[:restored_count], part1.weights[:restored_count]
    )
    sums.add(part2.Psi, part2.Gamma, part2.weights)
    oracle = Estimator(NODE_ESTIMATOR)
    oracle.sums = sums
    oracle.solve()
    final = parameters_of(listener.messages('inertia')[-1])
    H = final.pseudo_inertia
    assert relative(H, oracle.H) <= 3e-6
    # 3. the final estimate meets the bar, and is as close to the uninterrupted run's
    assert_meets_bar(final, rec.truth, 'after kill -9 and resume')
    uninterrupted = InertialParameters.from_pseudo_inertia(offline_H(rec))
    assert_meets_bar(uninterrupted, rec.truth, 'uninterrupted')
    d_mass = abs(final.mass - uninterrupted.mass) / uninterrupted.mass
    d_com = float(np.linalg.norm(final.com - uninterrupted.com))
    d_inertia = relative(final.inertia, uninterrupted.inertia)
    assert d_mass <= 0.002 and d_com <= 1e-3 and d_inertia <= 0.02
    # 4. the state file holds the end too (saved at the idle flush), and is trusted again
    final_state = Estimator(NODE_ESTIMATOR)
    final_state.load(state, **state_meta(PreprocessSettings()))
    assert final_state.sums.count == int(values['samples used'])


def test_node_saves_its_state_on_sigterm(tmp_path: Path, listeners: list) -> None:
    """A clean stop (SIGTERM) puts the buffered end of the stream into the sums and saves
    them: nothing of what the node took is lost."""
    rec = load_bag(NOISY_BAG)
    state = tmp_path / 'state.npz'
    ns = new_namespace()
    listener = Listener(ns, {'diagnostics': (DiagnosticArray, QoSProfile(depth=100))})
    listeners.append(listener)
    # no idle flush, no periodic save (100 s): only the stop can save these 5 s; reliable
    # inputs, so that the count below is the policy's, not the load's
    node = NodeProcess(
        ns, f'state_file:={state}', 'flush_after:=0.0', 'state_period:=100.0',
        *reliable_inputs(ns),
    )  # fmt: skip
    try:
        listener.spin_until(
            lambda: (
                listener.subscriptions['diagnostics'].get_publisher_count() >= 1
                or node.proc.poll() is not None
            ),
            WAIT,
            'fayet_node to come up',
        )
        assert node.proc.poll() is None, node.output()
        player = play(
            NOISY_BAG, ns, '--rate', '4', '--duration', '5', '--topics', '/pose', '/wrench',
            '--wait-timeout', '60',
        )  # fmt: skip
        listener.spin_until(lambda: player.poll() is not None, 2 * WAIT, 'fayet_play to end')
        _, err = finish(player, WAIT, 'fayet_play')
        assert player.returncode == 0, err
        # the stop comes once the node has taken every message sent
        taken = wait_flushed_end(listener, sent_counts(err), flushed=False)
        assert int(taken['rejected']) == 0, taken
        assert not state.exists(), 'saved before the stop'
    finally:
        code = node.stop(signal.SIGTERM, 'SIGTERM')
    out = node.output()
    assert code == 0 and 'Traceback' not in out, out
    line = node.line('state saved')
    assert line is not None, out
    saved = Estimator(NODE_ESTIMATOR)
    saved.load(state, **state_meta(PreprocessSettings()))
    expected = len(_samples(rec, rec.t0, rec.t0 + 5 * NS))
    assert f'{saved.sums.count} samples' in line and saved.sums.count == expected
