"""fayet_node's services over DDS: ``~/save`` and ``~/reset`` called from this process on a
node in a process of its own, in the orders people call them, and every branch of ``~/save``.

The node must answer every call and stay alive: rclpy's logger binds one call site to one
severity, and a site reached at INFO and then at WARN raised in the service callback, which
ended the node.
"""

from __future__ import annotations

import ast
import json
import os
from pathlib import Path
import signal
import stat
import time
from typing import Any

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '57')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import InertiaStamped  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from support import NOISY  # noqa: E402
from test_node import (  # noqa: E402
    NOISY_BAG,
    REPO,
    BagRecording,
    Harness,
    Recording,
    assert_meets_bar,
    load_bag,
    new_namespace,
    parameters_of,
    recording_of,
    status_values,
)
from test_play import (  # noqa: E402
    LATCHED,
    Listener,
    NodeProcess,
    finish,
    play,
    reliable_inputs,
)

from fayet_ros import sim  # noqa: E402
from fayet_ros.core.inertia import InertialParameters  # noqa: E402
from fayet_ros.pipeline.recordings import write_recording  # noqa: E402

pytestmark = pytest.mark.ros

CALL_TIMEOUT = 30.0  # s for one service call: generous (a loaded machine), an outcome bound


class Client:
    """This process's side: a listener of ``inertia`` and ``diagnostics`` in namespace ns
    and the node's two Trigger services."""

    def __init__(self, ns: str, listeners: list[Listener]) -> None:
        self.listener = Listener(
            ns,
            {
                'inertia': (InertiaStamped, LATCHED),
                'diagnostics': (DiagnosticArray, QoSProfile(depth=100)),
            },
        )
        listeners.append(self.listener)
        node = self.listener.node
        self.clients = {
            name: node.create_client(Trigger, f'fayet_node/{name}') for name in ('save', 'reset')
        }

    def wait_ready(self, node: NodeProcess) -> None:
        self.listener.spin_until(
            lambda: (
                all(c.service_is_ready() for c in self.clients.values())
                or node.proc.poll() is not None
            ),
            30.0,
            "fayet_node's services",
        )
        assert node.proc.poll() is None, node.output()

    def call(self, name: str, node: NodeProcess) -> Any:
        """Call ~/name; fail if the node does not answer or is no longer running."""
        future = self.clients[name].call_async(Trigger.Request())
        try:
            self.listener.spin_until(
                lambda: future.done() or node.proc.poll() is not None,
                CALL_TIMEOUT,
                f'the answer of ~/{name}',
            )
        except pytest.fail.Exception:
            pytest.fail(f'~/{name} got no answer within {CALL_TIMEOUT:g} s:\n{node.output()}')
        if not future.done():
            node.proc.wait(timeout=5.0)
            pytest.fail(f'fayet_node ended during ~/{name}:\n{node.output()}')
        return future.result()

    def play(self, bag: Path, ns: str, *args: str) -> Any:
        """Start fayet_play: a bag's pose and wrench into the node at 3x real time."""
        return play(bag, ns, '--rate', '3', '--topics', '/pose', '/wrench',
                    '--wait-timeout', '15', *args)  # fmt: skip

    def played(self, player: Any, since: float) -> dict[str, str]:
        """Wait for the player's end, then for the node to be idle after its flush: the
        estimate of all it took."""
        self.listener.spin_until(lambda: player.poll() is not None, 120.0, 'fayet_play')
        _, err = finish(player, 5.0, 'fayet_play')
        assert player.returncode == 0, err
        self.listener.spin_until(lambda: self.quiet(since) is not None, 60.0, 'an idle node')
        values = self.quiet(since)
        assert values is not None
        return values

    def latest(self) -> dict[str, str] | None:
        """The newest diagnostics values of the node (None before any)."""
        for msg in reversed(self.listener.messages('diagnostics')):
            values = status_values(msg)
            if values is not None:
                return values
        return None

    def quiet(self, since: float, span: float = 2.5) -> dict[str, str] | None:
        """The newest diagnostics values (arrived after ``since``) once the node has taken no
        message and made no flush for ``span`` s of statuses (more than its flush_after, 1 s:
        the idle flush is done), with a flush since its last reset; else None. (Counting
        what fayet_play sent would wait for messages a loaded machine can lose.)"""
        tail: list[tuple[float, tuple[str, ...]]] = []
        last: dict[str, str] | None = None
        for arrival, msg in self.listener.got['diagnostics']:
            values = status_values(msg)
            if values is None or arrival <= since:
                continue
            key = tuple(values[k] for k in _QUIET)
            if not tail or tail[-1][1] != key:
                tail = []
            tail.append((arrival, key))
            last = values
        if last is None or int(last['flushes']) < 1 or tail[-1][0] - tail[0][0] < span:
            return None
        return last


_QUIET = ('pose messages received', 'wrench messages received', 'flushes')


def _assert_refused(response: Any, *words: str) -> None:
    assert not response.success, response.message
    assert all(w in response.message for w in words), response.message


def _assert_saved(response: Any, prefix: Path) -> dict[str, Any]:
    assert response.success, response.message
    assert str(prefix) in response.message, response.message
    for suffix in ('.urdf', '.yaml', '.json'):
        assert prefix.with_suffix(suffix).is_file(), response.message
    return json.loads(prefix.with_suffix('.json').read_text())


@pytest.fixture
def listeners() -> Any:
    made: list[Listener] = []
    yield made
    for listener in made:
        listener.close()


@pytest.fixture(scope='module')
def switch_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, InertialParameters]:
    """32 s of the noisy payload, +0.5 kg grasped at 14 s (the simulator's switch)."""
    second = sim.payload_body_plus()
    rec = sim.payload_experiment(
        duration=32.0, gravity=[0.0, 0.0, -9.81], noise=NOISY,
        rng=np.random.default_rng(8), switch=(14.0, second),
    )  # fmt: skip
    path = tmp_path_factory.mktemp('switch') / 'switch'
    write_recording(rec, str(path))
    return path, second


@pytest.mark.slow
def test_every_service_in_every_order(
    tmp_path: Path, listeners: list, switch_bag: tuple[Path, InertialParameters]
) -> None:
    """save refused then accepted, save/save/reset/save, reset twice (with and without data),
    save over and over while the payload changes: every call answered, the node alive."""
    noisy = load_bag(NOISY_BAG)
    prefix = tmp_path / 'payload'
    ns = new_namespace()
    node = NodeProcess(ns, f'save_path:={prefix}', 'flush_after:=1.0', *reliable_inputs(ns))
    client = Client(ns, listeners)
    try:
        client.wait_ready(node)
        _assert_refused(client.call('save', node), 'no estimate')
        for _ in range(2):  # reset twice, before any data
            assert client.call('reset', node).success
        _assert_refused(client.call('save', node), 'no estimate')
        client.played(client.play(NOISY_BAG, ns, '--duration', '16'), time.monotonic())
        saved = _assert_saved(client.call('save', node), prefix)  # refused, then accepted
        assert_meets_bar(InertialParameters.from_pseudo_inertia(np.array(
            saved['pseudo_inertia'])), noisy.truth, 'saved')  # fmt: skip
        _assert_saved(client.call('save', node), prefix)  # save, save
        assert client.call('reset', node).success  # reset
        _assert_refused(client.call('save', node), 'no estimate')  # save
        for _ in range(2):  # reset twice, after data
            assert client.call('reset', node).success
        # save again and again while the payload changes under the node
        bag, second = switch_bag
        since = time.monotonic()
        player = client.play(bag, ns)
        answers = []
        while player.poll() is None or len(answers) < 3:
            answers.append(client.call('save', node))
            client.listener.executor.spin_once(timeout_sec=0.25)
        client.played(player, since)
        for r in answers:
            assert r.success or 'no estimate' in r.message or 'not identified' in r.message, (
                r.message
            )
        saved = _assert_saved(client.call('save', node), prefix)
        assert_meets_bar(InertialParameters.from_pseudo_inertia(np.array(
            saved['pseudo_inertia'])), second, 'saved after the change')  # fmt: skip
        assert node.proc.poll() is None, node.output()
    finally:
        code = node.stop(signal.SIGINT, 'SIGINT')
    out = node.output()
    assert code == 0 and 'Traceback' not in out, out


def _two_severity_sites(source: str) -> list[int]:
    """Lines of logger calls whose severity is chosen at run time: a call of a conditional
    expression (``(log.info if ok else log.warning)(...)``), of a lookup (``levels[x](...)``),
    of ``getattr(logger, name)``, or ``.log(message, severity)`` with a computed severity."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        chosen = isinstance(f, (ast.IfExp, ast.BoolOp, ast.Subscript))
        chosen |= (
            isinstance(f, ast.Call)
            and isinstance(f.func, ast.Name)
            and f.func.id == 'getattr'
            and not isinstance(f.args[1], ast.Constant)
        )
        chosen |= (
            isinstance(f, ast.Attribute)
            and f.attr == 'log'
            and len(node.args) > 1
            and not isinstance(node.args[1], ast.Attribute)
        )
        if chosen and 'log' in ast.unparse(f).lower():
            lines.append(node.lineno)
    return lines


def test_no_logger_call_site_takes_two_severities() -> None:
    # the guard of the crash above for every rclpy process of the package
    for path in sorted((REPO / 'fayet_ros' / 'ros').glob('*.py')):
        assert _two_severity_sites(path.read_text()) == [], path
    # (what it finds)
    assert _two_severity_sites('(log.info if ok else log.warning)(m)\n') == [1]


# ---------------------------------------------------------------------------- ~/save branches


def _save(h: Harness) -> Any:
    client = h.client.create_client(Trigger, 'fayet_node/save')
    h.spin_until(client.service_is_ready, 10.0, '~/save')
    return h.call(client, Trigger.Request(), '~/save')


@pytest.fixture(scope='module')
def noisy() -> Recording:
    return load_bag(NOISY_BAG)


def test_save_with_no_path_writes_under_ros_home(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, noisy: Recording
) -> None:
    monkeypatch.setenv('ROS_HOME', str(tmp_path / 'ros_home'))
    h = Harness(flush_after=0.3)
    try:
        h.feed(noisy, stop=16.0)
        h.wait_for_flush()
        response = _save(h)
        estimate = h.node.identifier.estimate
        assert estimate is not None and estimate.parameters is not None
    finally:
        h.close()
    # named after the node (its namespace and name), in output_dir's default
    name = h.namespace.strip('/').replace('/', '_') + '_fayet_node'
    prefix = tmp_path / 'ros_home' / 'fayet_ros' / name
    saved = _assert_saved(response, prefix)
    assert saved['mass'] == pytest.approx(estimate.parameters.mass, rel=1e-12)
    for suffix in ('.urdf', '.yaml', '.json'):
        mode = stat.S_IMODE(prefix.with_suffix(suffix).stat().st_mode)
        assert mode == 0o644 & ~_umask(), f'{suffix}: mode {mode:o}'
    assert not [p for p in prefix.parent.iterdir() if p.name.startswith('.')], 'a temp file left'
    assert_meets_bar(parameters_of(h.estimates[-1]), noisy.truth, 'saved')


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob('*')) if folder.exists() else []


@pytest.fixture(scope='module')
def fit_fails(noisy: Recording) -> Recording:
    """The noisy payload bag: identified with gravity upside down, it fails the fit."""
    return noisy


@pytest.fixture(scope='module')
def slow_motion() -> Recording:
    """Slow, gravity-dominated motion (test_node.py): mass and COM identified, not inertia."""
    slow = sim.SumOfSines.robot_excitation(
        np.random.default_rng(4), base_frequency=0.004, position_amplitude=0.01
    )
    return BagRecording.of(recording_of(slow, duration=20.0, seed=5))


@pytest.mark.parametrize(
    'case, parameters, stop, withheld',
    [
        ('fit_fails', {'gravity': [0.0, 0.0, 9.81]}, 16.0, 'mass, com, inertia'),
        ('slow_motion', {}, 30.0, 'inertia'),
    ],
)
def test_save_refuses_what_is_withheld_and_inertia_is_not_published(
    request: pytest.FixtureRequest,
    tmp_path: Path,
    case: str,
    parameters: dict[str, Any],
    stop: float,
    withheld: str,
) -> None:
    rec = request.getfixturevalue(case)
    h = Harness(flush_after=0.3, output_dir=str(tmp_path), **parameters)
    try:
        h.feed(rec, stop=stop)
        values = h.wait_for_flush()
        response = _save(h)
        assert len(h.matrices) >= 5, 'no estimates at all'
    finally:
        h.close()
    # the estimate is made every window, but `inertia` never carries it
    assert all(m.inertia.m == 0.0 for m in h.estimates), [m.inertia.m for m in h.estimates]
    assert values['estimates published'] == '0' and values['withheld'] == withheld
    if case == 'fit_fails':
        assert values['fit'] != 'ok', values['fit']
    _assert_refused(response, f'not identified yet ({withheld}): nothing saved')
    assert _files(tmp_path) == []


def test_a_write_error_is_a_clear_failure_and_the_node_goes_on(
    tmp_path: Path, noisy: Recording
) -> None:
    blocker = tmp_path / 'not_a_folder'
    blocker.write_text('a file where output_dir should be')
    h = Harness(flush_after=0.3, output_dir=str(blocker))
    try:
        h.feed(noisy, stop=16.0)
        h.wait_for_flush()
        for _ in range(2):  # the same failure twice: answered both times
            _assert_refused(_save(h), 'cannot write', str(blocker), 'not a folder')
    finally:
        h.close()
    assert blocker.read_text() == 'a file where output_dir should be'
    # a prefix whose file is a folder: the rename fails, nothing is left behind
    (tmp_path / 'out' / 'payload.urdf').mkdir(parents=True)
    h = Harness(flush_after=0.3, output_dir=str(tmp_path / 'out'), save_path='payload')
    try:
        h.feed(noisy, stop=16.0)
        h.wait_for_flush()
        _assert_refused(_save(h), 'cannot write', 'payload')
        assert _files(tmp_path / 'out') == ['payload.urdf'], 'a temporary file left'
        # the node goes on: more data, and a save elsewhere in output_dir works
        assert h.set_parameters(save_path='tool')[0].successful
        h.feed(noisy, start=16.0, stop=20.0)
        _assert_saved(_save(h), tmp_path / 'out' / 'tool')
    finally:
        h.close()
