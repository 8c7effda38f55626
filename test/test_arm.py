"""Offline identification from a robot stack's recording: the simulated UR5e with a wrist F/T
sensor carrying a payload (fayet_ros.sim.arm), written as /joint_states +
/robot_description or /tf + /tf_static (rosbags, tmp_path), identified by fayet_identify.

The issue's bars on 40 s of the noisy arm (joints σ 2e-5 rad, wrench σ 0.2 N / 0.01 N m, a
sensor bias): mass <= 0.2 %, COM <= 1 mm, inertia <= 2 % (Frobenius), bias within 0.1 N and
0.01 N m, from the joint states and from /tf, for each of three seeds. The wrench stamps are
on time here (the clock offset is estimated elsewhere); scripts/arm_accuracy.py also gives
the figures with stamps 4 ms late.
"""

from __future__ import annotations

from dataclasses import replace
import json
from pathlib import Path

import numpy as np
import pytest
from support import errors, run_cli

from fayet_ros import bag, sim
from fayet_ros.bag.arrays import JointStates, TfTransforms
from fayet_ros.core.estimator import EstimatorSettings
from fayet_ros.pipeline.offline import OFFLINE, identify_bag
from fayet_ros.pipeline.recordings import write_arm_recording
from fayet_ros.pipeline.robot_input import RobotInput

BAR = {'mass': 0.002, 'com': 1e-3, 'inertia': 0.02}
BIAS_BAR = (0.1, 0.01)  # N, N m
SEEDS = (1, 2, 3)
WITH_BIAS = replace(OFFLINE, estimator=EstimatorSettings(bias=True))


def arm(seed: int, **kw) -> sim.ArmRecording:
    return sim.arm_experiment(
        noise=kw.pop('noise', sim.ARM_NOISY),
        sensor=kw.pop('sensor', sim.ARM_SENSOR),
        rng=np.random.default_rng(seed),
        **kw,
    )


@pytest.fixture(scope='module')
def arm_bags(tmp_path_factory) -> dict[int, tuple[sim.ArmRecording, Path, Path]]:
    out = {}
    for seed in SEEDS:
        rec = arm(seed)
        folder = tmp_path_factory.mktemp(f'arm{seed}')
        write_arm_recording(rec, str(folder / 'js'))
        write_arm_recording(rec, str(folder / 'tf'), tf=True)
        out[seed] = (rec, folder / 'js', folder / 'tf')
    return out


def assert_bars(res, rec: sim.ArmRecording, what: str) -> None:
    e = errors(res.parameters, res.truth)
    assert e['mass'] <= BAR['mass'], f'{what}: mass {100 * e["mass"]:.3f} %'
    assert e['com'] <= BAR['com'], f'{what}: COM {1e3 * e["com"]:.3f} mm'
    assert e['inertia'] <= BAR['inertia'], f'{what}: inertia {100 * e["inertia"]:.3f} %'
    force, torque = res.estimate.bias
    assert np.abs(force - rec.sensor.bias_force).max() <= BIAS_BAR[0], f'{what}: bias {force}'
    assert np.abs(torque - rec.sensor.bias_torque).max() <= BIAS_BAR[1], f'{what}: {torque}'


@pytest.mark.slow
@pytest.mark.parametrize('seed', SEEDS)
def test_noisy_arm_from_joint_states_and_from_tf_meets_the_bars(arm_bags, seed):
    rec, js_bag, tf_bag = arm_bags[seed]
    from_js = identify_bag(str(js_bag), WITH_BIAS, robot=RobotInput(joint_states='/joint_states'))
    assert_bars(from_js, rec, f'seed {seed}, joint states')
    assert from_js.samples > 19_000 and not from_js.rejected
    assert from_js.source.base_frame == 'world' and from_js.source.body_frame == 'ft_sensor'
    from_tf = identify_bag(str(tf_bag), WITH_BIAS, robot=RobotInput(tf=True))
    assert_bars(from_tf, rec, f'seed {seed}, tf')
    # the same poses: robot_state_publisher's TF is the forward kinematics of the same states
    np.testing.assert_allclose(from_tf.estimate.H, from_js.estimate.H, rtol=0, atol=1e-9)


def test_noise_free_arm_recovers_the_payload_and_the_bias(tmp_path):
    rec = arm(4, duration=12.0, noise=sim.ArmNoise())
    path = str(tmp_path / 'js')
    write_arm_recording(rec, path, compress=False)
    res = identify_bag(path, WITH_BIAS, robot=RobotInput(joint_states='/joint_states'))
    e = errors(res.parameters, rec.truth)
    # exact samples but finite differences and the filter: 1e-5 of each
    assert e['mass'] < 1e-5 and e['com'] < 1e-7 and e['inertia'] < 1e-4, e
    force, torque = res.estimate.bias
    np.testing.assert_allclose(force, rec.sensor.bias_force, atol=1e-4)
    np.testing.assert_allclose(torque, rec.sensor.bias_torque, atol=1e-5)


@pytest.mark.slow
def test_another_body_frame_moves_the_wrench_and_keeps_the_bias_in_the_sensor_axes(arm_bags):
    rec, js_bag, _ = arm_bags[1]
    robot = RobotInput(joint_states='/joint_states', body_frame='tool0')
    res = identify_bag(str(js_bag), WITH_BIAS, robot=robot)
    X = sim.ArmSetup().tool_to_sensor()  # X_tool0_S
    np.testing.assert_allclose(res.source.wrench_transform.X, X, atol=1e-15)
    truth = rec.truth.transformed(X[:3, :3], X[:3, 3])  # the payload in tool0
    np.testing.assert_allclose(res.truth.com, truth.com, atol=1e-15)
    assert_bars(res, rec, 'body frame tool0')
    same = identify_bag(str(js_bag), WITH_BIAS, robot=RobotInput(joint_states='/joint_states'))
    # the same body seen from two frames: the estimates agree once moved into one frame
    moved = same.parameters.transformed(X[:3, :3], X[:3, 3])
    assert errors(res.parameters, moved)['inertia'] < 0.01
    np.testing.assert_allclose(res.estimate.bias[0], same.estimate.bias[0], atol=0.02)
    # its standard deviations too are in the sensor's axes, like the bias they belong to:
    # the covariance of (b_F, b_M) in tool0 carried to S, F_S = R^T F, M_S = R^T (M - p x F)
    u = res.estimate.uncertainty
    R, p = X[:3, :3], X[:3, 3]
    p_x = np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]])
    A = np.block([[R.T, np.zeros((3, 3))], [-R.T @ p_x, R.T]])
    std = np.sqrt(np.diag(A @ u.cov[10:16, 10:16] @ A.T))
    np.testing.assert_allclose(u.std_bias_force, std[:3], rtol=1e-9)
    np.testing.assert_allclose(u.std_bias_torque, std[3:], rtol=1e-9)


def test_the_command_line_with_joint_states_and_tf(tmp_path):
    rec = arm(5, duration=20.0)
    for kind in ('js', 'tf'):
        write_arm_recording(rec, str(tmp_path / kind), tf=kind == 'tf')
    out = run_cli('fayet_identify', str(tmp_path / 'js'), '--joint-states', '/joint_states',
                  '--json')  # fmt: skip
    assert out.returncode == 0, out.stderr
    js = json.loads(out.stdout)
    assert js['pose_source'] == {
        'kind': 'joint_states',
        'base_frame': 'world',
        'body_frame': 'ft_sensor',
        'sensor_frame': 'ft_sensor',
        'wrench_transform': None,
        'joints': list(sim.JOINT_NAMES),
        'robot_description': '/robot_description',
    }
    assert js['bias']['estimated'] and js['pose_topic'] == '/joint_states'
    assert js['error']['mass_rel'] < BAR['mass'] and js['error']['com_m'] < BAR['com']
    out = run_cli('fayet_identify', str(tmp_path / 'tf'), '--tf', '--json', '--body-frame',
                  'tool0')  # fmt: skip
    assert out.returncode == 0, out.stderr
    tf = json.loads(out.stdout)
    assert tf['pose_source']['kind'] == 'tf' and tf['pose_source']['body_frame'] == 'tool0'
    assert tf['pose_source']['moving_frames'][-1] == 'wrist_3_link'
    np.testing.assert_allclose(
        tf['pose_source']['wrench_transform'], sim.ArmSetup().tool_to_sensor(),
        atol=1e-15,
    )  # fmt: skip
    assert tf['error']['mass_rel'] < BAR['mass'] and tf['error']['com_m'] < BAR['com']
    # the bias in the sensor's axes, whichever the body frame
    np.testing.assert_allclose(tf['bias']['force'], js['bias']['force'], atol=0.02)
    # the URDF from a file instead of the bag's
    urdf = tmp_path / 'arm.urdf'
    urdf.write_text(rec.urdf)
    out = run_cli('fayet_identify', str(tmp_path / 'js'), '--joint-states', '/joint_states',
                  '--urdf', str(urdf), '--json')  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)['pseudo_inertia'] == js['pseudo_inertia']
    table = run_cli('fayet_identify', str(tmp_path / 'js'), '--joint-states', '/joint_states')
    assert 'joint_states /joint_states: ft_sensor in world' in table.stdout


@pytest.fixture(scope='module')
def bad_bags(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp('bad')
    rec = arm(6, duration=3.0)
    wrench = bag.WrenchArrays(rec.wrench_stamps, rec.forces, rec.torques, rec.wrench_frame)
    js = rec.joint_states
    five = JointStates(js.stamps, js.names[:5], js.positions[:, :5])
    paths = {name: folder / name for name in ('good', 'tf', 'five', 'no_urdf', 'no_static')}
    write_arm_recording(rec, str(paths['good']))
    write_arm_recording(rec, str(paths['tf']), tf=True)
    bag.write_robot_bag(
        paths['five'], wrench=wrench, joint_states=five, robot_description=rec.urdf
    )
    bag.write_robot_bag(paths['no_urdf'], wrench=wrench, joint_states=js)
    # /tf_static without base_link -> base_link_inertia: the arm hangs in the air
    chunk = next(bag.iter_robot_chunks(paths['tf'], wrench_topic='/wrench', tf=True))
    s = chunk.tf_static
    keep = [i for i, c in enumerate(s.children) if c != 'base_link_inertia']
    static = TfTransforms(
        s.stamps[keep], [s.parents[i] for i in keep], [s.children[i] for i in keep],
        s.translations[keep], s.rotations[keep],
    )  # fmt: skip
    bag.write_robot_bag(paths['no_static'], wrench=wrench, tf=chunk.tf, tf_static=static)
    bad = folder / 'bad.urdf'
    bad.write_text(rec.urdf.replace('</robot>', ''))
    paths['bad_urdf'] = bad
    return paths


CASES = {
    'a URDF that does not parse': (
        ('good', '--joint-states', '/joint_states', '--urdf', '{bad_urdf}'),
        "URDF file '{bad_urdf}' is not a valid URDF",
    ),
    'a base frame not in it': (
        ('good', '--joint-states', '/joint_states', '--base-frame', 'map'),
        "base frame 'map' is not a link of robot 'ur5e_ft'",
    ),
    'a body frame not in it': (
        ('good', '--joint-states', '/joint_states', '--body-frame', 'gripper'),
        "body frame 'gripper' is not a link of robot 'ur5e_ft'",
    ),
    'a joint state missing a joint': (
        ('five', '--joint-states', '/joint_states'),
        'joint state lacks joint(s) wrist_3_joint of the chain world -> ft_sensor',
    ),
    'no robot description': (
        ('no_urdf', '--joint-states', '/joint_states'),
        'no /robot_description (std_msgs/String) in the bag: give the URDF with --urdf FILE',
    ),
    'a broken TF chain': (
        ('no_static', '--tf', '--base-frame', 'world'),
        "broken TF chain: no transform path from 'world' to 'ft_sensor'",
    ),
    'a body frame not in the TF': (
        ('tf', '--tf', '--body-frame', 'gripper'),
        "body frame 'gripper' is not in the recorded TF",
    ),
    'a body that moves against the sensor': (
        ('tf', '--tf', '--body-frame', 'wrist_2_link'),
        "'ft_sensor' is not rigidly attached to 'wrist_2_link'",
    ),
    'no such joint-state topic': (
        ('good', '--joint-states', '/joints'),
        "no topic '/joints' in the bag",
    ),
    'both pose sources': (
        ('good', '--joint-states', '/joint_states', '--tf'),
        '--joint-states and --tf exclude each other',
    ),
    'a frame without a robot': (('good', '--body-frame', 'tool0'), '--body-frame needs'),
    'a robot bag read for a pose topic': (
        ('good',),
        'no geometry_msgs/msg/PoseStamped topic in the bag (pose stream); topics: ',
    ),
}
#: The cases the command line alone shows wrong: a usage error (exit status 2, not 1)
USAGE_CASES = {'both pose sources', 'a frame without a robot'}


@pytest.mark.parametrize('case', sorted(CASES))
def test_bad_robot_input_is_one_clear_line(bad_bags, case):
    args, words = CASES[case]
    names = {k: str(v) for k, v in bad_bags.items()}
    argv = [str(bad_bags[args[0]]), *(a.format(**names) for a in args[1:])]
    out = run_cli('fayet_identify', *argv)
    assert out.returncode == (2 if case in USAGE_CASES else 1), out.stderr
    lines = out.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith('error: '), out.stderr
    assert words.format(**names) in lines[0], lines[0]
    if case == 'a robot bag read for a pose topic':
        assert lines[0].endswith('; the bag has joint states: try --joint-states /joint_states')
    assert out.stdout == ''


def test_the_simulator_writes_the_arm_scenario(tmp_path):
    out = run_cli('fayet_simulate', str(tmp_path / 'a'), '--scenario', 'arm', '--duration',
                  '2', '--noisy', '--bias-force', '1', '2', '3', '--stamp-offset', '0.004',
                  '--seed', '3')  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == f'wrote {tmp_path / "a"}: 1001 joint states, 2000 wrenches (mcap)'
    topics = {t.name: (t.msgtype, t.count) for t in bag.list_topics(tmp_path / 'a')}
    assert topics == {
        '/joint_states': (bag.JOINT_STATE_TYPE, 1001),
        '/wrench': (bag.WRENCH_TYPE, 2000),
        '/robot_description': (bag.STRING_TYPE, 1),
        '/ground_truth/inertia': (bag.INERTIA_TYPE, 1),
    }
    rec = arm(3, duration=2.0, sensor=replace(sim.ARM_SENSOR))
    chunk = next(bag.iter_robot_chunks(tmp_path / 'a', wrench_topic='/wrench'))
    # stamped 4 ms after the joint states' clock
    np.testing.assert_array_equal(chunk.wrench.stamps, rec.wrench_stamps + 4_000_000)
    out = run_cli('fayet_simulate', str(tmp_path / 'b'), '--scenario', 'arm', '--tf',
                  '--duration', '1')  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert {t.name for t in bag.list_topics(tmp_path / 'b')} == {
        '/tf', '/tf_static', '/wrench', '/robot_description', '/ground_truth/inertia'
    }  # fmt: skip
    out = run_cli('fayet_simulate', str(tmp_path / 'c'), '--noise-joint', '1e-5')
    assert out.returncode == 2 and 'options of --scenario arm' in out.stderr


ARM_BAG = Path(__file__).resolve().parents[1] / 'bags' / 'arm_noisy'


def test_the_bundled_arm_bag_is_what_make_bags_regenerates(tmp_path):
    from importlib import util

    spec = util.spec_from_file_location(
        'make_bags', ARM_BAG.parents[1] / 'scripts' / 'make_bags.py'
    )
    assert spec is not None and spec.loader is not None
    make_bags = util.module_from_spec(spec)
    spec.loader.exec_module(make_bags)
    make_bags.write_arm(tmp_path / 'arm')

    def arrays(path: Path) -> dict[str, np.ndarray]:
        chunks = list(bag.iter_robot_chunks(path, wrench_topic='/wrench',
                                                  joint_states_topic='/joint_states'))  # fmt: skip
        return {
            'js.stamps': np.concatenate([c.joint_states.stamps for c in chunks]),
            'js.positions': np.concatenate(
                [g.positions for c in chunks for g in c.joint_states.groups]
            ),
            'wrench.stamps': np.concatenate([c.wrench.stamps for c in chunks]),
            'wrench.forces': np.concatenate([c.wrench.forces for c in chunks]),
            'wrench.torques': np.concatenate([c.wrench.torques for c in chunks]),
        }

    new, old = arrays(tmp_path / 'arm'), arrays(ARM_BAG)
    for key, value in old.items():
        if key.endswith('stamps'):
            np.testing.assert_array_equal(new[key], value, err_msg=key)
        else:  # by value (another CPU rounds sin/cos differently), as test_damaged does
            np.testing.assert_allclose(new[key], value, rtol=0, atol=1e-10 * np.abs(value).max())
    assert bag.read_string(ARM_BAG) == bag.read_string(tmp_path / 'arm')


def test_the_bundled_arm_bag_meets_the_bars_from_its_20_s():
    res = identify_bag(str(ARM_BAG), WITH_BIAS, robot=RobotInput(joint_states='/joint_states'))
    e = errors(res.parameters, res.truth)
    assert e['mass'] <= BAR['mass'] and e['com'] <= BAR['com'], e
    assert e['inertia'] <= BAR['inertia'], e


def test_the_gravity_compensation_cog_is_in_the_sensor_frame_whatever_the_body_frame():
    # ros2_control's filter reads CoG in sensor_frame: the same point with B = the sensor's
    # frame (default) and with B = tool0 (the COM moved back into the sensor's axes)
    import yaml

    base = ['fayet_identify', str(ARM_BAG), '--joint-states', '/joint_states', '--format']
    cogs = []
    for extra in ([], ['--body-frame', 'tool0']):
        out = run_cli(*base, 'yaml', *extra)
        assert out.returncode == 0, out.stderr
        params = yaml.safe_load(out.stdout)['gravity_compensation']['params']
        assert params['sensor_frame'] == 'ft_sensor'
        cogs.append(params['tool']['CoG'])
    np.testing.assert_allclose(cogs[0], cogs[1], atol=2e-5)
    # and the URDF keeps B: tool0's origin is 38 mm from the sensor's along z here
    urdf = run_cli(*base, 'json', '--body-frame', 'tool0')
    com = json.loads(urdf.stdout)['com']
    assert abs(com[2] - cogs[0][2]) > 0.02
