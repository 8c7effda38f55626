"""fayet_identify / fayet_simulate as a user runs them: accuracy on the bundled bags, the JSON
contract, and one-line errors for bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from support import BAGS, run_cli, static_poses

from fayet_ros import bag, sim
from fayet_ros.pipeline.recordings import write_recording

JSON_FIELDS = {
    'mass': float,
    'com': list,
    'inertia': list,
    'pseudo_inertia': list,
    'samples': int,
    'rejected': int,
    'physically_consistent': bool,
}


# fayet_identify's exit statuses (README: Exit status): an estimate that fits with mass and
# COM identified, an error, a usage error, an estimate printed that is not to be trusted
OK, ERROR, USAGE, NOT_TRUSTED = 0, 1, 2, 3


def identify_json(*args: str, status: int = OK) -> dict:
    proc = run_cli('fayet_identify', *args, '--json')
    assert proc.returncode == status, proc.stderr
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
    assert proc.returncode == NOT_TRUSTED  # world axes read as body ones: the fit fails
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
    rec = sim.payload_experiment(duration=2.0, gravity=[0, 0, -9.81], rng=np.random.default_rng(0))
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
    rec = sim.payload_experiment(duration=1.0, gravity=[0, 0, -9.81], rng=np.random.default_rng(0))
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
    # the two-topic bag works once the topic is chosen (2 s: too short to identify the mass)
    out = identify_json(str(tmp_path / 'b'), '--pose-topic', '/target_pose', status=NOT_TRUSTED)
    assert out['samples'] > 0


def test_simulate_errors(tmp_path):
    proc = run_cli('fayet_simulate', str(BAGS / 'payload_clean'))  # the output exists
    assert proc.returncode == ERROR and proc.stderr.startswith('error: ')
    assert len(proc.stderr.strip().splitlines()) == 1
    proc = run_cli('fayet_simulate', str(tmp_path / 'x'), '--duration', '-2')
    assert proc.returncode == USAGE and proc.stderr.startswith('error: --duration must be > 0')
    assert proc.stderr.strip().endswith('(see fayet_simulate --help)')
    assert not (tmp_path / 'x').exists()


def test_plot_changes_no_number(tmp_path):
    # an ill-posed case (a 10 g tool under F/T noise: the least-squares H is not positive
    # definite, the barrier is active): the windows --plot asks for change no estimate
    rec = sim.payload_experiment(
        duration=10.0,
        gravity=[0.0, 0.0, -9.81],
        noise=sim.Noise(position=1e-4, orientation=1e-3, force=0.05, torque=0.002),
        rng=np.random.default_rng(3),
        body=sim.light_tool_body(),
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


# ---------------------------------------------------------------------- exit statuses


@pytest.mark.parametrize(
    'options',
    [('--gravity', '0', '0', '9.81'), ('--cutoff', '0'), ('--reaction',)],
    ids=['gravity_flipped', 'no_lowpass', 'reaction_forced_on_a_body_sensor'],
)
def test_an_estimate_whose_fit_fails_exits_3_and_is_printed(options):
    proc = run_cli('fayet_identify', str(BAGS / 'payload_noisy'), '--json', *options)
    assert proc.returncode == NOT_TRUSTED, proc.stderr
    assert 'error:' not in proc.stderr and 'warning: ' in proc.stderr
    out = json.loads(proc.stdout)
    # the premise: a wrong mass, printed, that the fit check refuses to vouch for
    assert abs(out['mass'] - out['truth']['mass']) > 0.1 * out['truth']['mass']
    assert out['fit']['ok'] is False
    assert not any(out['excitation']['identified'].values())


def test_every_format_is_printed_with_exit_3(capsys):
    from fayet_ros.cli.identify import identify_main

    for fmt, words in (('table', 'mass [kg]'), ('urdf', '<inertial>'), ('yaml', 'tool:')):
        status = identify_main([str(BAGS / 'payload_noisy'), '--cutoff', '0', '--format', fmt])
        out, err = capsys.readouterr()
        assert status == NOT_TRUSTED, (fmt, err)
        assert words in out and 'error:' not in err, fmt


def test_a_good_estimate_exits_0_and_static_poses_too_without_the_inertia(tmp_path):
    proc = run_cli('fayet_identify', str(BAGS / 'payload_noisy'), '--json')
    assert proc.returncode == OK, proc.stderr
    assert all(json.loads(proc.stdout)['excitation']['identified'].values())
    # 12 orientations at rest: mass, COM and the offset identified, the inertia not, which
    # is what such data can give: a result to use
    path = tmp_path / 'static'
    write_recording(static_poses(3), str(path))
    proc = run_cli('fayet_identify', str(path), '--json')
    assert proc.returncode == OK, proc.stderr
    out = json.loads(proc.stdout)
    assert out['fit']['ok'] is True
    assert out['excitation']['identified'] == {'mass': True, 'com': True, 'inertia': False}
    assert out['error']['mass_rel'] < 1e-3


def test_a_fit_that_holds_with_the_mass_not_identified_exits_3():
    # the paper's 1 s recording fits exactly, but is too short for an uncertainty
    proc = run_cli('fayet_identify', str(BAGS / 'paper_1N'), '--cutoff', '0', '--json')
    assert proc.returncode == NOT_TRUSTED, proc.stderr
    out = json.loads(proc.stdout)
    assert out['fit']['ok'] is True and not out['excitation']['identified']['mass']
    (line,) = proc.stderr.splitlines()
    assert line.startswith('warning: mass and com not identified') and 'exit status 3' in line


@pytest.mark.parametrize(
    ('options', 'words'),
    [
        (('--json', '--format', 'yaml'), '--json and --format yaml'),
        (('--joint-states', '/joint_states', '--tf'), 'exclude each other'),
        (('--pose-topic', '/pose', '--joint-states', '/joint_states'), 'exclude each other'),
        (('--urdf', 'robot.urdf', '--tf'), '--urdf goes with --joint-states'),
        (('--body-frame', 'tool0'), 'needs the poses from a robot'),
        (('--reaction', '--wrench-sign', 'body'), 'contradict'),
        (('--bias', 'estimate', '--wrench-frame', 'world'), 'world-frame'),
        (('--prior-weight', '2'), 'weight alone'),
        (('--prior-weight', '-1'), 'prior weight'),
        (('--bounding-box', '0', '0', '0', '-1', '1', '1'), 'min < max'),
        (('--time-offset', 'soon'), 'soon'),
        (('--window', '0'), 'duration > 0'),
        (('--cutoff', 'inf'), 'finite frequency > 0 Hz'),
        (('--cutoff', 'nan'), 'finite frequency > 0 Hz'),
        (('--cutoff=-1',), 'finite frequency > 0 Hz'),
        (('--no-such-option',), 'unrecognized'),
    ],
)
def test_a_wrong_command_line_exits_2_in_one_line(capsys, options, words):
    from fayet_ros.cli.identify import identify_main

    try:  # in this process: the same code as the console script, without its start-up
        status = identify_main([str(BAGS / 'payload_noisy'), *options])
    except SystemExit as exit:  # argparse's own
        status = exit.code
    out, err = capsys.readouterr()
    assert status == USAGE, err
    (line,) = err.splitlines()
    assert line.startswith('error: ') and line.endswith('(see fayet_identify --help)'), line
    assert words in line, line
    assert out == ''


def test_a_conflict_exits_2_as_a_user_runs_it():
    proc = run_cli('fayet_identify', str(BAGS / 'payload_noisy'), '--json', '--format', 'urdf')
    assert proc.returncode == USAGE and proc.stdout == '', proc.stderr
    assert proc.stderr.startswith('error: --json and --format urdf contradict each other')


# ---------------------------------------------------------------------- the low-pass's limits
def test_a_cutoff_too_low_for_the_recording_names_the_smallest_that_works():
    proc = run_cli('fayet_identify', str(BAGS / 'payload_noisy'), '--cutoff', '0.1')
    assert proc.returncode == ERROR
    (line,) = proc.stderr.splitlines()
    assert line.startswith('error: no usable samples: ') and 'longest unbroken run' in line, line
    assert 'more than the recording allows' in line, line
    from fayet_ros.preprocess.stages.fir import taps_count

    assert f'spans {taps_count(0.1, 200.0) / 200.0:.1f} s' in line, line  # 200 Hz poses
    cutoff = float(line.split('the smallest cutoff that works here is ')[1].split(' Hz')[0])
    # the one named gives samples, one step (of its two digits) below it none
    below = cutoff - 10 ** (np.floor(np.log10(cutoff)) - 1)
    proc = run_cli('fayet_identify', str(BAGS / 'payload_noisy'), '--cutoff', f'{below:g}')
    assert proc.returncode == ERROR and 'the smallest cutoff that works' in proc.stderr
    proc = run_cli('fayet_identify', str(BAGS / 'payload_noisy'), '--cutoff', f'{cutoff:g}',
                   '--json')  # fmt: skip
    assert proc.returncode in (OK, NOT_TRUSTED), proc.stderr
    assert json.loads(proc.stdout)['samples'] > 0


# ---------------------------------------------------------------------- help texts
def _help(parser) -> str:
    return ' '.join(parser.format_help().split())


def test_identify_help_says_what_a_bag_and_the_cutoff_may_be(tmp_path):
    from fayet_ros.cli.identify import identify_parser

    text = _help(identify_parser())
    assert 'a rosbag2 directory (mcap or sqlite3 storage), or one .mcap or .db3 file' in text
    assert 'at most 0.4 x the pose rate (80 Hz for 200 Hz poses)' in text
    assert 'exit status: 0 an estimate that fits' in text
    # what the help promises: one storage file alone is a bag
    mcap = tmp_path / 'alone.mcap'
    mcap.write_bytes(next((BAGS / 'payload_noisy').glob('*.mcap')).read_bytes())
    assert run_cli('fayet_simulate', str(tmp_path / 'sq'), '--duration', '8', '--storage',
                   'sqlite3').returncode == 0  # fmt: skip
    db3 = tmp_path / 'alone.db3'
    db3.write_bytes(next((tmp_path / 'sq').glob('*.db3')).read_bytes())
    for path in (mcap, db3):
        out = identify_json(str(path))
        assert out['error']['mass_rel'] < 1e-3, path


def test_simulate_help_gives_the_default_duration_of_each_scenario(tmp_path, capsys):
    from fayet_ros.cli.simulate import simulate_main, simulate_parser

    text = _help(simulate_parser())
    given = text.split('--duration DURATION seconds (default: ')[1].split(')')[0]
    durations = {name: float(s.split()[0]) for name, s in
                 (part.split(' ', 1) for part in given.split(', '))}  # fmt: skip
    assert set(durations) == {'payload', 'paper', 'arm'}
    # the default rates: poses 200 Hz (payload), 1000 Hz (paper), joint states 500 Hz (arm)
    for name, rate, topic in (('payload', 200, '/pose'), ('paper', 1000, '/pose'),
                              ('arm', 500, '/joint_states')):  # fmt: skip
        assert f'{name}: ' in text and f'{durations[name]:g} s' in text
        assert simulate_main([str(tmp_path / name), '--scenario', name]) == OK
        counts = {t.name: t.count for t in bag.list_topics(tmp_path / name)}
        assert counts[topic] == round(durations[name] * rate) + 1, (name, counts)
    capsys.readouterr()


def test_the_table_lists_segments_only_with_segments():
    plain = run_cli('fayet_identify', str(BAGS / 'payload_noisy'))
    assert plain.returncode == OK, plain.stderr
    assert not [line for line in plain.stdout.splitlines() if line.startswith('segment')]
    split = run_cli('fayet_identify', str(BAGS / 'payload_noisy'), '--segments')
    assert split.returncode == OK, split.stderr
    (line,) = [line for line in split.stdout.splitlines() if line.startswith('segment')]
    assert 'mass 2.0000' in line, line


def test_the_layers_errors_are_caught_once_their_modules_are_loaded() -> None:
    # identify_main catches them by module name, so that robot/ need not load for a pose bag
    import importlib

    from fayet_ros.cli import identify

    for module, name in identify._LAYER_ERRORS:
        error = getattr(importlib.import_module(module), name)
        assert error in identify._loaded_errors(), (module, name)


@pytest.mark.parametrize(
    ('args', 'words'),
    [
        (('--urdf', 'missing.urdf'), "error: cannot read URDF file 'missing.urdf'"),
        (('--base-frame', 'nowhere'), "error: base frame 'nowhere' is not a link of robot"),
    ],
)
def test_a_robot_error_is_one_line(args, words) -> None:
    proc = run_cli('fayet_identify', str(BAGS / 'arm_noisy'), '--joint-states', '/joint_states',
                   *args)  # fmt: skip
    assert proc.returncode == 1
    assert proc.stderr.startswith(words) and proc.stderr.count('\n') == 1, proc.stderr
