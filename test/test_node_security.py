"""What another participant on the domain can do to fayet_node: a node in a process of its
own, this process as the other participant (parameter services, hostile publishers), and the
SROS2 policy of config/sros2 against the node's graph.
"""

from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time
from typing import Any
import xml.etree.ElementTree as ET

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '57')

from hostile import LIMIT as hostile_limit  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from rcl_interfaces.srv import GetParameters, SetParameters  # noqa: E402
from rclpy.node import NodeNameNonExistentError  # noqa: E402
from rclpy.parameter import Parameter, parameter_value_to_python  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from test_node import REPO, new_namespace, parameters_of, relative, ros_env  # noqa: E402
from test_node_services import Client  # noqa: E402
from test_play import LATCHED, Listener, NodeProcess, finish, reliable_inputs  # noqa: E402

from fayet_ros.pipeline.offline import identify_bag  # noqa: E402
from fayet_ros.pipeline.parameters import PARAMETERS, settings_from  # noqa: E402
from fayet_ros.pipeline.robot_input import RobotInput  # noqa: E402

pytestmark = pytest.mark.ros

ARM_BAG = REPO / 'bags' / 'arm_noisy'
POLICY = REPO / 'config' / 'sros2' / 'fayet_node.policy.xml'
ANSWER_TIMEOUT = 10.0  # s for one parameter request: an outcome bound, generous


@pytest.fixture
def listeners() -> Any:
    made: list[Listener] = []
    yield made
    for listener in made:
        listener.close()


class Parameters:
    """The node's parameter services, called from this process."""

    def __init__(self, client: Client) -> None:
        self.listener = client.listener
        node = self.listener.node
        self.get = node.create_client(GetParameters, 'fayet_node/get_parameters')
        self.set = node.create_client(SetParameters, 'fayet_node/set_parameters')
        self.latencies: list[float] = []
        self.listener.spin_until(
            lambda: self.get.service_is_ready() and self.set.service_is_ready(),
            30.0,
            'the parameter services',
        )

    def _call(self, client: Any, request: Any, what: str) -> Any:
        started = time.monotonic()
        future = client.call_async(request)
        self.listener.spin_until(future.done, ANSWER_TIMEOUT, what)
        self.latencies.append(time.monotonic() - started)
        return future.result()

    def value(self, name: str) -> Any:
        request = GetParameters.Request(names=[name])
        (value,) = self._call(self.get, request, f'get_parameters {name}').values
        return parameter_value_to_python(value)

    def change(self, name: str, value: Any) -> Any:
        request = SetParameters.Request(
            parameters=[Parameter(name, value=value).to_parameter_msg()]
        )
        (result,) = self._call(self.set, request, f'set_parameters {name}').results
        return result


# ---------------------------------------------------------------------------- parameters


def test_no_file_parameter_can_be_set_over_the_network(tmp_path: Path, listeners: list) -> None:
    out = tmp_path / 'out'
    (out / 'sub').mkdir(parents=True)
    (tmp_path / 'elsewhere').mkdir()
    (out / 'escape').symlink_to(tmp_path / 'elsewhere')
    ns = new_namespace()
    node = NodeProcess(ns, f'output_dir:={out}', f'save_path:={out / "payload"}')
    client = Client(ns, listeners)
    try:
        client.wait_ready(node)
        params = Parameters(client)
        outside = {
            str(tmp_path / 'elsewhere' / 'payload'): 'Expected save_path in output_dir',
            '../payload': 'Expected save_path in output_dir',
            'escape/payload': 'Expected save_path in output_dir',  # a symlink out of it
            '/etc/cron.d/fayet': 'Expected save_path in output_dir',
            'sub/': 'Expected save_path to name files',
        }
        for value, reason in outside.items():
            result = params.change('save_path', value)
            assert not result.successful and reason in result.reason, (value, result.reason)
            assert str(out) in result.reason or 'name files' in result.reason, result.reason
        fixed = {
            'output_dir': str(tmp_path / 'elsewhere'),
            'state_file': str(tmp_path / 'elsewhere' / 's.npz'),
            'shape_file': '/etc/passwd',
            'prior_file': '/etc/passwd',
            'urdf_file': '/etc/passwd',
            'max_description_size': 10**9,
            'max_message_size': 10**9,
        }
        for name, value in fixed.items():
            result = params.change(name, value)
            assert not result.successful and 'read-only' in result.reason, (name, result.reason)
        assert params.value('save_path') == str(out / 'payload')
        assert params.value('output_dir') == str(out)
        # within output_dir it is a parameter like any other
        assert params.change('save_path', 'sub/tool').successful
        assert params.value('save_path') == 'sub/tool'
        assert node.proc.poll() is None
    finally:
        code = node.stop(signal.SIGINT, 'SIGINT')
    out_text = node.output()
    assert code == 0 and 'Traceback' not in out_text, out_text
    assert sorted(p.name for p in (tmp_path / 'elsewhere').iterdir()) == []


# ---------------------------------------------------------------------------- hostile input


def _lines(proc: subprocess.Popen, into: list[str]) -> None:
    assert proc.stdout is not None
    for line in proc.stdout:
        into.append(line.strip())


def _play_arm(ns: str) -> subprocess.Popen:
    """fayet_play of the bundled arm recording at real time into namespace ns."""
    remap = ['--ros-args']
    for topic in ('/joint_states', '/wrench', '/robot_description', '/ground_truth/inertia'):
        remap += ['-r', f'{topic}:={ns}{topic}']
    return subprocess.Popen(
        [sys.executable, '-m', 'fayet_ros.ros.play', str(ARM_BAG), '--rate', '1',
         '--wait-timeout', '15', *remap],
        env=ros_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
    )  # fmt: skip


def _node_settings() -> Any:
    values = {name: default for name, (default, _) in PARAMETERS.items()}
    return settings_from({**values, 'pose_source': 'joint_states'})[0]


@pytest.mark.slow
def test_hostile_input_while_identifying(listeners: list) -> None:
    """The bundled arm recording played into the node at real time; meanwhile another
    participant (test/hostile.py, a process of its own) sends two oversized robot
    descriptions, three JointStates of 10^6 names, three wrenches with a 1 MB frame_id and a
    flood of eight valid 1 MB descriptions (the same chain in a robot of 1 500 more links),
    and this process requests a parameter over and over.
    Every request is answered, each oversized description is refused in one log line, the
    absurd messages are counted, and the estimate is the one without the hostile input."""
    ns = new_namespace()
    node = NodeProcess(
        ns, 'pose_source:=joint_states', 'flush_after:=5.0', 'queue_depth:=100000',
        *reliable_inputs(ns, ('joint_states', 'wrench')),
    )  # fmt: skip
    client = Client(ns, listeners)
    try:
        client.wait_ready(node)
        params = Parameters(client)
        matrices: list[Float64MultiArray] = []
        client.listener.node.create_subscription(
            Float64MultiArray, 'fayet_node/pseudo_inertia', matrices.append, LATCHED
        )
        hostile = subprocess.Popen(
            [sys.executable, str(REPO / 'test' / 'hostile.py'), ns], env=ros_env(),
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=REPO,
        )  # fmt: skip
        said: list[str] = []
        threading.Thread(target=_lines, args=(hostile, said), daemon=True).start()
        client.listener.spin_until(
            lambda: 'matched' in said or hostile.poll() is not None, 60.0, 'the other participant'
        )
        player = _play_arm(ns)
        since = time.monotonic()
        # once the real description is in use and samples come, the other participant starts
        client.listener.spin_until(
            lambda: int((client.latest() or {}).get('samples used', 0)) > 0,
            60.0,
            'samples from the real input',
        )
        requests = 0
        phases: list[str] = []

        def meanwhile(done: Any, what: str) -> None:
            """Request a parameter over and over until done()."""
            nonlocal requests
            deadline = time.monotonic() + 120.0
            while not done():
                assert time.monotonic() < deadline, f'timed out waiting for {what}'
                assert params.value('window') == 1.0
                requests += 1
                phases.append(what)

        def ask(command: str, done: Any = lambda: True) -> None:
            assert hostile.stdin is not None
            hostile.stdin.write(command + '\n')
            hostile.stdin.flush()
            meanwhile(lambda: any(command in x for x in said) or hostile.poll() is not None,
                      command)  # fmt: skip
            assert f'sent {command}' in said, said
            meanwhile(done, f'the node to take {command}')

        def count(key: str) -> int:
            return int((client.latest() or {}).get(key, 0))

        # a flood first (parsed while the samples come), then, since the topic keeps one
        # description, each oversized one once the node has taken the one before
        ask('flood')
        ask('oversized0', lambda: count('robot descriptions too large') == 1)
        ask('oversized1', lambda: count('robot descriptions too large') == 2)
        ask('absurd', lambda: (count('rejected: joint_state_too_large') == 3
                               and count('rejected: wrench_too_large') == 3))  # fmt: skip
        assert player.poll() is None, 'the hostile input came after the recording'
        meanwhile(lambda: player.poll() is not None, 'the player')
        hostile.stdin.close()  # type: ignore[union-attr]
        hostile.wait(timeout=30.0)
        _, err = finish(player, 5.0, 'fayet_play')
        assert player.returncode == 0, err
        client.listener.spin_until(lambda: client.quiet(since, 6.5) is not None, 60.0, 'the end')
        # the flood is parsed to its newest (off the executor: the requests went on)
        client.listener.spin_until(
            lambda: (client.latest() or {}).get('robot description parsing') == 'False',
            120.0,
            'the flood parsed',
        )
        values = client.quiet(since, 6.5)
        assert values is not None
        assert node.proc.poll() is None, node.output()
    finally:
        code = node.stop(signal.SIGINT, 'SIGINT')
    out = node.output()
    # (figures for the report, not asserted: a loaded machine makes them what it will)
    during = np.array(params.latencies[-len(phases) :])
    worst = int(np.argmax(during))
    print(
        f'\n{requests} parameter requests answered during the hostile input: median '
        f'{1e3 * np.median(during):.1f} ms, max {1e3 * during[worst]:.1f} ms (during '
        f'{phases[worst]})'
    )
    assert requests >= 20, requests
    assert code == 0 and 'Traceback' not in out, out
    assert PARAMETERS['max_description_size'][0] == hostile_limit
    # one log line per refusal, each saying why
    refused = [line for line in out.splitlines() if 'robot description refused' in line]
    assert len(refused) == 2, refused
    assert all('above max_description_size (2000000 bytes)' in line for line in refused)
    assert values['robot descriptions too large'] == '2'
    assert int(values['rejected: joint_state_too_large']) == 3
    assert int(values['rejected: wrench_too_large']) == 3
    # the newest description of the flood is the one in use; the others were dropped
    got = {k: int(values[f'robot descriptions {k}']) for k in
           ('received', 'too large', 'unchanged', 'used', 'superseded')}  # fmt: skip
    assert got['received'] == got['too large'] + got['unchanged'] + got['used'] + got['superseded']
    assert "robot description 'hostile_7'" in out, out
    # every real message taken, the estimate as without the hostile input
    assert int(values['pose messages received']) == 10001 + 3
    assert int(values['wrench messages received']) == 20000 + 3
    offline = identify_bag(
        str(ARM_BAG), _node_settings(), robot=RobotInput(joint_states='/joint_states')
    ).estimate
    assert offline is not None
    # (one stream: a stall of the player longer than flush_after would have split it)
    assert values['flushes'] == '1', values['flushes']
    H = np.array(matrices[-1].data).reshape(4, 4)
    assert relative(H, offline.H) <= 1e-6
    last = parameters_of(client.listener.messages('inertia')[-1])
    assert relative(last.pseudo_inertia, H) < 1e-12  # the final estimate, published


# ---------------------------------------------------------------------------- SROS2 policy


def _policy() -> dict[str, set[str]]:
    """Permissions of the policy's fayet_node profile: {'publish', 'subscribe', 'reply',
    'request'}: names (relative to the profile's namespace, ~ = the node's)."""
    root = ET.parse(POLICY).getroot()
    assert root.tag == 'policy' and root.get('version') == '0.2.0'
    (enclave,) = [e for e in root.iter('enclave') if e.get('path') == '/fayet_ros/fayet_node']
    (profile,) = enclave.iter('profile')
    assert (profile.get('ns'), profile.get('node')) == ('/', 'fayet_node')
    out: dict[str, set[str]] = {k: set() for k in ('publish', 'subscribe', 'reply', 'request')}
    for group in profile:
        assert group.tag in ('topics', 'services'), group.tag
        names = {x.text or '' for x in group}
        assert {x.tag for x in group} == {group.tag[:-1]}
        for rule in ('publish', 'subscribe', 'reply', 'request'):
            if group.get(rule) is not None:
                assert group.get(rule) == 'ALLOW'
                out[rule] |= names
    return out


def _relative(name: str, ns: str) -> str:
    """A graph name as the policy writes it in the profile's namespace '/': '~/x' for the
    node's private names, 'x' for the others of its namespace, '/x' for absolute ones."""
    if name.startswith(f'{ns}/fayet_node/'):
        return '~/' + name[len(f'{ns}/fayet_node/') :]
    if name.startswith(f'{ns}/'):
        return name[len(f'{ns}/') :]
    return name


def _graph(graph: Any, ns: str) -> dict[str, set[str]]:
    """What node ``ns``/fayet_node publishes, subscribes and answers, as the policy names it
    (empty while it is not discovered)."""
    try:
        found = {
            'publish': graph.get_publisher_names_and_types_by_node('fayet_node', ns),
            'subscribe': graph.get_subscriber_names_and_types_by_node('fayet_node', ns),
            'reply': graph.get_service_names_and_types_by_node('fayet_node', ns),
        }
    except NodeNameNonExistentError:
        return {'publish': set(), 'subscribe': set(), 'reply': set()}
    # (NodeProcess remaps /diagnostics into the namespace; the node's own name is absolute)
    return {
        rule: {'/diagnostics' if n == f'{ns}/diagnostics' else _relative(n, ns) for n, _ in names}
        for rule, names in found.items()
    }


def test_the_sros2_policy_lists_what_the_node_uses(listeners: list) -> None:
    """Both pose sources, one with use_sim_time (/clock): every topic and service of the
    nodes' graphs is in the policy, and the policy lists nothing else."""
    policy = _policy()
    modes = {
        new_namespace(): ('pose_source:=pose', 'use_sim_time:=true'),
        new_namespace(): ('pose_source:=joint_states',),
    }
    nodes = {ns: NodeProcess(ns, *args) for ns, args in modes.items()}
    used: dict[str, dict[str, set[str]]] = {}
    try:
        for ns, node in nodes.items():
            client = Client(ns, listeners)
            client.wait_ready(node)
            graph = client.listener.node
            subscribed = 'joint_states' if 'joint_states' in modes[ns][0] else 'pose'
            client.listener.spin_until(
                lambda g=graph, n=ns, s=subscribed: (
                    '~/set_parameters' in _graph(g, n)['reply']
                    and {s, 'wrench'} <= _graph(g, n)['subscribe']
                    and '/diagnostics' in _graph(g, n)['publish']
                ),
                30.0,
                "the node's graph",
            )
            used[ns] = _graph(graph, ns)
    finally:
        for node in nodes.values():
            node.stop(signal.SIGINT, 'SIGINT')
    for ns, graph in used.items():
        for rule, names in graph.items():
            missing = names - policy[rule]
            assert not missing, f'{modes[ns]}: {rule}: the policy lacks {sorted(missing)}'
    assert policy['request'] == set()  # the node calls no service
    union = {rule: set().union(*(g[rule] for g in used.values())) for rule in used[ns]}
    assert union == {r: policy[r] for r in union}, {r: sorted(policy[r] - union[r]) for r in union}
    assert {'~/reset', '~/save', '~/set_parameters'} <= union['reply']
    assert {'pose', 'joint_states', 'robot_description', '/clock'} <= union['subscribe']
