"""The node's ROS-free guards: where ~/save may write (fayet_ros.pipeline.saving), file parameters
fixed at start-up (fayet_ros.pipeline.parameters), robot descriptions parsed off the caller's
thread, newest first (fayet_ros.robot.live), and a deep kinematic tree checked in linear time
(fayet_ros.robot.model)."""

from __future__ import annotations

import os
from pathlib import Path
import stat
import threading
import time

import numpy as np
import pytest

from fayet_ros import sim
from fayet_ros.pipeline import saving
from fayet_ros.pipeline.parameters import PARAMETERS, settings_from
from fayet_ros.robot.live import LiveJointStates
from fayet_ros.robot.model import Joint, RobotError, RobotModel
from fayet_ros.robot.urdf import parse_urdf

URDF = sim.urdf_text()


# ---------------------------------------------------------------------------- output_dir


def test_output_dir_defaults_under_ros_home(tmp_path: Path) -> None:
    env = {'ROS_HOME': str(tmp_path / 'home')}
    assert saving.resolve_output_dir('', environ=env) == str(tmp_path / 'home' / 'fayet_ros')
    home = os.path.expanduser('~')
    assert saving.resolve_output_dir('', environ={}) == os.path.realpath(
        os.path.join(home, '.ros', 'fayet_ros')
    )
    # the folder of a save_path or state file given at start-up; an explicit one wins
    given = {'save_path': str(tmp_path / 'a' / 't'), 'state_file': str(tmp_path / 'b' / 's.npz')}
    assert saving.resolve_output_dir('', **given, environ=env) == str(tmp_path / 'a')
    assert saving.resolve_output_dir('', state_file=given['state_file']) == str(tmp_path / 'b')
    assert saving.resolve_output_dir(str(tmp_path / 'c'), **given) == str(tmp_path / 'c')
    # a relative save_path is in output_dir: it does not choose one
    assert saving.resolve_output_dir('', save_path='tool', environ=env) == str(
        tmp_path / 'home' / 'fayet_ros'
    )


def test_a_save_path_outside_output_dir_is_refused(tmp_path: Path) -> None:
    out = tmp_path / 'out'
    (out / 'sub').mkdir(parents=True)
    (tmp_path / 'elsewhere').mkdir()
    (out / 'link').symlink_to(tmp_path / 'elsewhere')
    (out / 'inside').symlink_to(out / 'sub')
    root = str(out)
    assert saving.confine('tool', root) == str(out / 'tool')
    assert saving.confine('sub/tool', root) == str(out / 'sub' / 'tool')
    assert saving.confine(str(out / 'tool'), root) == str(out / 'tool')
    assert saving.confine('inside/tool', root) == str(out / 'sub' / 'tool')  # a link within
    for bad in ['/etc/cron.d/x', '../tool', 'sub/../../tool', 'link/tool', str(tmp_path / 'x')]:
        with pytest.raises(saving.SaveError, match='Expected save_path in output_dir'):
            saving.confine(bad, root)
    for bad in ['sub/', '.', '..', 'a\0b']:
        with pytest.raises(saving.SaveError, match='Expected save_path'):
            saving.confine(bad, root)


def test_the_default_prefix_is_named_after_the_state_file_or_the_node(tmp_path: Path) -> None:
    root = str(tmp_path)
    name = saving.save_prefix('', output_dir=root, state_file='', node_name='arm_fayet_node')
    assert name == str(tmp_path / 'arm_fayet_node')
    state = saving.save_prefix(
        '', output_dir=root, state_file=str(tmp_path / 'payload.npz'), node_name='x'
    )
    assert state == str(tmp_path / 'payload')
    given = saving.save_prefix('tool', output_dir=root, state_file='s.npz', node_name='x')
    assert given == str(tmp_path / 'tool')


def test_files_are_written_atomically_0644_and_never_through_a_symlink(tmp_path: Path) -> None:
    out = tmp_path / 'out'
    victim = tmp_path / 'victim'
    victim.write_text('keep')
    texts = {'.urdf': '<link/>\n', '.yaml': 'a: 1\n', '.json': '{}\n'}
    written = saving.write_files(str(out / 'tool'), texts, output_dir=str(out))  # made
    assert written == [str(out / f'tool{s}') for s in texts]
    mask = os.umask(0)
    os.umask(mask)
    for path, text in zip(written, texts.values(), strict=True):
        assert Path(path).read_text() == text
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o644 & ~mask
    # a symlink in a file's place (pointing out of output_dir) is replaced, not followed
    os.unlink(out / 'tool.json')
    (out / 'tool.json').symlink_to(victim)
    saving.write_files(str(out / 'tool'), {'.json': '{"new": 1}\n'}, output_dir=str(out))
    assert victim.read_text() == 'keep' and not (out / 'tool.json').is_symlink()
    # a folder swapped for a symlink out of output_dir after the parameter was set
    (out / 'sub').symlink_to(tmp_path)
    with pytest.raises(saving.SaveError):
        saving.write_files(str(out / 'sub' / 'tool'), texts, output_dir=str(out))
    assert not (tmp_path / 'tool.urdf').exists()
    assert sorted(p.name for p in out.iterdir()) == [
        'sub', 'tool.json', 'tool.urdf', 'tool.yaml'
    ], 'a temporary file left'  # fmt: skip


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    (tmp_path / 'tool.urdf').write_text('old')
    (tmp_path / 'tool.yaml').mkdir()  # a folder where a file goes: the rename fails
    with pytest.raises(OSError):
        saving.write_files(
            str(tmp_path / 'tool'), {'.urdf': 'new', '.yaml': 'x'}, output_dir=str(tmp_path)
        )
    assert (tmp_path / 'tool.urdf').read_text() == 'new'  # each file whole: old or new
    assert sorted(p.name for p in tmp_path.iterdir()) == ['tool.urdf', 'tool.yaml']


# ---------------------------------------------------------------------------- parameters


def _values(**changes: object) -> dict[str, object]:
    values = {name: default for name, (default, _) in PARAMETERS.items()}
    values.update(changes)
    return values


def test_every_parameter_that_names_a_file_is_read_only_or_confined(tmp_path: Path) -> None:
    files = {'state_file', 'urdf_file', 'shape_file', 'prior_file', 'output_dir', 'save_path'}
    assert files <= set(PARAMETERS)
    for name in files - {'save_path'}:
        assert PARAMETERS[name][1].read_only, name
    # save_path, settable at run time, stays in the output_dir fixed at start-up
    _, node = settings_from(_values(save_path=str(tmp_path / 'tool')))
    assert node.output_dir == str(tmp_path)
    _, moved = settings_from(_values(save_path='other'), output_dir=node.output_dir)
    assert moved.output_dir == str(tmp_path)
    with pytest.raises(saving.SaveError, match='output_dir'):
        settings_from(_values(save_path='/etc/cron.d/fayet'), output_dir=node.output_dir)
    # at start-up too, against an output_dir given with it
    with pytest.raises(saving.SaveError, match='output_dir'):
        settings_from(_values(output_dir=str(tmp_path / 'a'), save_path=str(tmp_path / 'b')))
    # the limits on the network's input are fixed at start-up
    for name in ('max_description_size', 'max_message_size', 'queue_depth'):
        assert PARAMETERS[name][1].read_only, name


# ---------------------------------------------------------------------------- descriptions


def _decode(raw: bytes) -> str:
    return raw.decode('utf-8')


def _wait(done: object, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not done():  # type: ignore[operator]
        assert time.monotonic() < deadline, 'timed out'
        time.sleep(0.01)


def big_urdf(links: int, *, deep: bool = False) -> str:
    """The bundled arm with ``links`` more links hanging from its base (``deep``: in one
    chain), each with an inertial, a visual and a collision mesh as CAD exports have."""
    extra = ''.join(
        f'<link name="extra_{i}"><inertial><origin xyz="0.01 0.02 0.03" rpy="0 0 0"/>'
        f'<mass value="0.5"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" '
        f'izz="0.001"/></inertial><visual><geometry><mesh filename="package://robot/meshes/'
        f'visual/link_{i}.dae"/></geometry></visual><collision><geometry><mesh filename='
        f'"package://robot/meshes/collision/link_{i}.stl"/></geometry></collision></link>'
        f'<joint name="extra_joint_{i}" type="revolute"><parent link="'
        f'{f"extra_{i - 1}" if deep and i else "world"}"/><child link="extra_{i}"/>'
        f'<origin xyz="0.1 0 0" rpy="0 0 1.5708"/><axis xyz="0 0 1"/><limit lower="-3.14" '
        f'upper="3.14" effort="100" velocity="3"/></joint>\n'
        for i in range(links)
    )
    return URDF.replace('</robot>', extra + '</robot>')


def test_descriptions_are_parsed_off_the_callers_thread_newest_first() -> None:
    woken = threading.Event()
    live = LiveJointStates(
        hold=100, description_limit=10_000_000, decode=_decode, notify=woken.set
    )
    assert live.receive_description(big_urdf(2000).encode()) is None
    assert live.model is None  # handed over, not parsed here
    parser = live.parser
    assert parser is not None
    _wait(lambda: parser.busy)
    # a flood while it is parsed: only the newest is kept
    for i in range(20):
        live.receive_description(URDF.replace('ur5e_ft', f'flood_{i}').encode())
    _wait(lambda: woken.is_set() and not parser.working)
    line = live.take_parsed()
    assert line is not None and "'flood_19'" in line, line
    assert live.model is not None and live.model.name == 'flood_19'
    assert parser.superseded == 20  # each but the newest: dropped waiting, parsed, or untaken
    assert live.take_parsed() is None
    values = dict(live.values())
    assert values['robot descriptions received'] == '21'
    assert values['robot descriptions superseded'] == '20'
    assert values['robot description parsing'] == 'False'
    live.close()


def test_a_description_above_the_limit_is_refused_unread() -> None:
    woken = threading.Event()
    live = LiveJointStates(hold=100, description_limit=100_000, decode=_decode, notify=woken.set)
    live.receive_description(URDF.encode())
    _wait(woken.is_set)
    assert live.take_parsed() is not None and live.model is not None
    huge = big_urdf(200).encode()
    woken.clear()
    line = live.receive_description(huge)
    limit = 'above max_description_size (100000 bytes)'
    assert line == f'robot description refused: {len(huge)} bytes, {limit}'

    assert live.model is not None and live.model.name == 'ur5e_ft' and live.model_error == ''
    # the same description again is not parsed again
    assert live.receive_description(URDF.encode()) is None
    values = dict(live.values())
    assert values['robot descriptions too large'] == '1'
    assert values['robot descriptions unchanged'] == '1'
    assert values['robot description refused'].startswith(f'{len(huge)} bytes')
    assert not woken.is_set() and live.take_parsed() is None
    # not a String: a refusal from the parser's thread, the model kept
    live.receive_description(b'\xff\xfe')
    _wait(woken.is_set)
    line = live.take_parsed()
    assert line is not None and 'not a std_msgs/String' in line
    assert live.model is not None and live.model.name == 'ur5e_ft'
    live.close()


def _tree(edges: list[tuple[str, str]]) -> RobotModel:
    joints = {
        f'{a}_{b}': Joint(f'{a}_{b}', 'fixed', a, b, np.eye(4), np.zeros(3)) for a, b in edges
    }
    links = tuple(dict.fromkeys(x for e in edges for x in e))
    return RobotModel('tree', joints, links)


def test_a_deep_tree_is_checked_link_by_link() -> None:
    # 20 000 links in one chain (walked once each; the check was quadratic)
    n = 20_000
    deep = _tree([(f'l{i}', f'l{i + 1}') for i in range(n)])
    assert deep.root == 'l0' and deep.chain('l0', f'l{n}').fixed
    # a loop beside the root, and a link hanging off it, are found
    for edges in ([('r', 'a'), ('b', 'c'), ('c', 'b')], [('r', 'a'), ('b', 'c'), ('c', 'b'),
                                                         ('c', 'd')]):  # fmt: skip
        with pytest.raises(RobotError, match='the joints form a loop at'):
            _tree(edges)


def test_the_largest_descriptions(capsys: pytest.CaptureFixture[str]) -> None:
    """The sizes the README states: the bundled arm's URDF, and a big realistic one (500
    links with inertials and meshes, as a cell of several robots), under the default
    max_description_size."""
    limit = PARAMETERS['max_description_size'][0]
    arm, big = len(URDF.encode()), len(big_urdf(500).encode())
    started = time.perf_counter()
    assert parse_urdf(big_urdf(500)).links[-1] == 'extra_499'
    seconds = time.perf_counter() - started
    assert arm < big < limit / 2
    with capsys.disabled():
        print(
            f'\nbundled arm URDF {arm} bytes; 500 more links {big} bytes, parsed in '
            f'{seconds:.2f} s; limit {limit} bytes'
        )
