"""fayet_identify / fayet_simulate as a user runs them: accuracy on the bundled bags, the JSON
contract, and one-line errors for bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from support import BAGS, run_cli

from fayet_ros import bag, simulate
from fayet_ros.offline import write_recording

JSON_FIELDS = {
    'mass': float,
    'com': list,
    'inertia': list,
    'pseudo_inertia': list,
    'samples': int,
    'rejected': int,
    'physically_consistent': bool,
}


def identify_json(*args: str) -> dict:
    proc = run_cli('fayet_identify', *args, '--json')
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


# (bag, extra options, mass rel, com m, inertia rel): the bars
BARS = [
    ('payload_clean', (), 5e-4, 0.2e-3, 5e-3),
    ('payload_noisy', (), 1e-3, 0.5e-3, 1e-2),
    ('payload_world_noisy', ('--wrench-frame', 'world'), 1e-3, 0.5e-3, 1e-2),
]


@pytest.mark.parametrize(('name', 'options', 'mass', 'com', 'inertia'), BARS)
def test_bundled_bag_accuracy(name, options, mass, com, inertia):
    out = identify_json(str(BAGS / name), *options)
    assert set(JSON_FIELDS) <= set(out)
    for key, kind in JSON_FIELDS.items():
        assert isinstance(out[key], kind), key
    assert np.array(out['com']).shape == (3,)
    assert np.array(out['inertia']).shape == (3, 3)
    assert np.array(out['pseudo_inertia']).shape == (4, 4)
    err = out['error']
    assert err['mass_rel'] <= mass and err['com_m'] <= com and err['inertia_rel'] <= inertia
    assert out['physically_consistent'] is True
    assert out['samples'] > 5000 and out['rejected'] == 0


@pytest.mark.slow
def test_table_plot_and_frame_warning(tmp_path):
    png = tmp_path / 'estimate.png'
    proc = run_cli('fayet_identify', str(BAGS / 'payload_world_noisy'), '--plot', str(png))
    assert proc.returncode == 0
    assert 'truth' in proc.stdout and 'mass [kg]' in proc.stdout
    assert 'use --wrench-frame world' in proc.stderr  # stamped in world, read as body
    assert png.stat().st_size > 10_000


def test_simulate_then_identify_sqlite(tmp_path):
    out = tmp_path / 'sim'
    proc = run_cli(
        'fayet_simulate', str(out), '--duration', '8', '--storage', 'sqlite3', '--seed', '5'
    )
    assert proc.returncode == 0, proc.stderr
    assert {t.name for t in bag.list_topics(out)} == {'/pose', '/wrench', '/ground_truth/inertia'}
    res = identify_json(str(out))
    assert res['error']['mass_rel'] < 1e-4


def _two_pose_topics(path):
    rec = simulate.payload_experiment(
        duration=2.0, gravity=[0, 0, -9.81], rng=np.random.default_rng(0)
    )
    write_recording(rec, str(path / 'a'))
    # a bag with a second PoseStamped topic (e.g. a target pose beside the measured one)
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    with (
        Reader(path / 'a') as reader,
        Writer(path / 'b', version=9, storage_plugin=StoragePlugin.MCAP) as writer,
    ):
        conns = {}
        for c in reader.connections:
            conns[c.id] = writer.add_connection(c.topic, c.msgtype, typestore=store)
        extra = writer.add_connection(
            '/target_pose', 'geometry_msgs/msg/PoseStamped', typestore=store
        )
        for c, t, data in reader.messages():
            writer.write(conns[c.id], t, data)
            if c.topic == '/pose':
                writer.write(extra, t, data)
    return path / 'b'


def _no_wrench(path):
    rec = simulate.payload_experiment(
        duration=1.0, gravity=[0, 0, -9.81], rng=np.random.default_rng(0)
    )
    bag.write_bag(
        path / 'nw',
        pose=bag.PoseArrays(rec.pose_stamps, rec.positions, rec.quaternions, 'world'),
        wrench=bag.WrenchArrays.empty('body'),
    )
    # write_bag writes a wrench connection with no messages; drop it by rewriting
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    with (
        Reader(path / 'nw') as reader,
        Writer(path / 'nw2', version=9, storage_plugin=StoragePlugin.MCAP) as writer,
    ):
        pose = [c for c in reader.connections if c.topic == '/pose']
        out = writer.add_connection('/pose', pose[0].msgtype, typestore=store)
        for _, t, data in reader.messages(connections=pose):
            writer.write(out, t, data)
    return path / 'nw2'


def test_error_paths(tmp_path):
    not_a_bag = tmp_path / 'folder'
    not_a_bag.mkdir()
    (not_a_bag / 'notes.txt').write_text('hello')
    cases = [
        ((str(tmp_path / 'missing'),), 'does not exist'),
        ((str(not_a_bag),), 'not a rosbag2'),
        ((str(_no_wrench(tmp_path)),), 'WrenchStamped'),
        ((str(_two_pose_topics(tmp_path)),), '--pose-topic'),
        ((str(BAGS / 'payload_clean'), '--pose-topic', '/wrench'), 'expected geometry_msgs'),
        ((str(BAGS / 'payload_clean'), '--pose-topic', '/nope'), "no topic '/nope'"),
        ((str(BAGS / 'payload_clean'), '--gravity', '0', '0'), 'gravity'),
        ((str(BAGS / 'payload_clean'), '--window', '-1'), 'window'),
    ]
    for args, hint in cases:
        proc = run_cli('fayet_identify', *args)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode != 0, args
        assert len(lines) == 1 and lines[0].startswith('error: '), (args, proc.stderr)
        assert 'Traceback' not in proc.stderr
        assert hint.lower() in lines[0].lower() or hint in lines[0], (hint, lines[0])
    # the two-topic bag works once the topic is chosen
    out = identify_json(str(tmp_path / 'b'), '--pose-topic', '/target_pose')
    assert out['samples'] > 0


def test_simulate_errors(tmp_path):
    proc = run_cli('fayet_simulate', str(BAGS / 'payload_clean'))
    assert proc.returncode != 0 and proc.stderr.startswith('error: ')
    assert len(proc.stderr.strip().splitlines()) == 1
    proc = run_cli('fayet_simulate', str(tmp_path / 'x'), '--duration', '-2')
    assert proc.returncode != 0 and proc.stderr.startswith('error: ')


def test_plot_changes_no_number(tmp_path):
    # an ill-posed case (a 10 g tool under F/T noise: the least-squares H is not positive
    # definite, the barrier is active): the windows --plot asks for change no estimate
    rec = simulate.payload_experiment(
        duration=10.0,
        gravity=[0.0, 0.0, -9.81],
        noise=simulate.Noise(position=1e-4, orientation=1e-3, force=0.05, torque=0.002),
        rng=np.random.default_rng(3),
        body=simulate.light_tool_body(),
    )
    path = str(tmp_path / 'light')
    write_recording(rec, path)
    plain = identify_json(path)
    png = tmp_path / 'estimate.png'
    plotted = identify_json(path, '--plot', str(png))
    assert png.stat().st_size > 10_000
    assert plain['unconstrained']['physically_consistent'] is False  # the premise
    H, H_plot = np.array(plain['pseudo_inertia']), np.array(plotted['pseudo_inertia'])
    # physically_consistent speaks of the published H, not of the least-squares one
    assert plain['physically_consistent'] is True and np.linalg.eigvalsh(H).min() > 0
    # the same sums but for rounding (1e-16 relative: the windows cut the input elsewhere);
    # with the barrier active, the force weight's rounds (stopped at 1 %) and the barrier's
    # Newton steps (36 or 41 here) take one path or another on such a perturbation, and stop
    # within their tolerance: 1.2e-7 relative measured, against the 78 % the issue saw
    assert np.abs(H_plot - H).max() <= 1e-6 * np.abs(H).max()
    for part in ('mass', 'com', 'inertia'):
        # the standard deviations at those H (the sandwich at the barrier's solution)
        assert np.allclose(plotted['std'][part], plain['std'][part], rtol=1e-4, atol=0), part
