"""Forward kinematics from a URDF (fayet_ros.robot.model, fayet_ros.robot.urdf) against independent
computations: the UR5e's published DH parameters (fayet_ros.sim.arm, its own code),
scipy's rotations for each joint type, and a force at a point for the wrench's change of
frame. Tolerances: 1e-12 m / rad for the oracle (the issue's bar), 1e-12 elsewhere unless
stated."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fayet_ros import sim
from fayet_ros.bag.arrays import JointStates
from fayet_ros.bag.cdr import JointStateGroup
from fayet_ros.core.rotations import quaternion_to_matrix
from fayet_ros.core.transforms import WrenchTransform, homogeneous, invert, rpy_to_matrix
from fayet_ros.robot.live import LiveJointStates
from fayet_ros.robot.model import JointStatePoses, RobotError
from fayet_ros.robot.urdf import load_urdf, parse_urdf

UR5E = sim.urdf_text()
NAMES = sim.JOINT_NAMES


def rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Angle [rad] of Ra^T Rb (n,), accurate for small angles (from the skew part)."""
    D = np.swapaxes(Ra, -1, -2) @ Rb
    v = np.stack([D[:, 2, 1] - D[:, 1, 2], D[:, 0, 2] - D[:, 2, 0], D[:, 1, 0] - D[:, 0, 1]], 1)
    return np.arcsin(np.clip(np.linalg.norm(v, axis=1) / 2, 0.0, 1.0))


def test_forward_kinematics_equals_the_ur5e_dh_oracle():
    model = parse_urdf(UR5E)
    q = np.random.default_rng(7).uniform(-2 * np.pi, 2 * np.pi, (20_000, 6))
    # the DH base is ur_description's `base`, the DH flange its `tool0`
    X = model.chain('base', 'tool0').transforms(q)
    D = sim.dh_transforms(q)[:, 6]
    assert np.abs(X[:, :3, 3] - D[:, :3, 3]).max() <= 1e-12  # m
    assert rotation_angle(X[:, :3, :3], D[:, :3, :3]).max() <= 1e-12  # rad
    # the whole chain world -> sensor: the mount and the sensor's offset and rotation too
    setup = sim.ArmSetup()
    X = model.chain('world', sim.SENSOR).transforms(q)
    D = setup.world_to_dh_base() @ D @ setup.tool_to_sensor()
    assert np.abs(X[:, :3, 3] - D[:, :3, 3]).max() <= 1e-12
    assert rotation_angle(X[:, :3, :3], D[:, :3, :3]).max() <= 1e-12


def test_joint_states_in_any_order_give_the_same_poses():
    model = parse_urdf(UR5E)
    rng = np.random.default_rng(3)
    q = rng.uniform(-3, 3, (500, 6))
    poses = JointStatePoses(model, base='world', body=sim.SENSOR)
    stamps = np.arange(500, dtype=np.int64)
    ref = poses.poses(JointStates(stamps, NAMES, q))
    order = rng.permutation(6)
    # shuffled, with an extra joint (a gripper's) that the chain does not use
    names = tuple(NAMES[i] for i in order) + ('finger_joint',)
    shuffled = np.c_[q[:, order], rng.uniform(size=500)]
    got = poses.poses(JointStates(stamps, names, shuffled))
    np.testing.assert_array_equal(got[1], ref[1])
    np.testing.assert_array_equal(got[2], ref[2])
    # and the poses are those of the chain
    X = model.chain('world', sim.SENSOR).transforms(q)
    np.testing.assert_allclose(got[1], X[:, :3, 3], rtol=0, atol=1e-15)
    np.testing.assert_allclose(quaternion_to_matrix(got[2]), X[:, :3, :3], rtol=0, atol=1e-14)


def test_live_joint_states_in_one_batch_equal_one_message_at_a_time():
    # the node pushes the joint states it took in a batch (one forward kinematics call);
    # the reference: every message pushed on its own, as it came
    rng = np.random.default_rng(5)
    n = 400
    q = rng.uniform(-3, 3, (n, 6))
    stamps = 10**9 + 2_000_000 * np.arange(n, dtype=np.int64)
    order = rng.permutation(6)
    layouts = [
        (NAMES, q),
        (tuple(NAMES[i] for i in order) + ('finger_joint',), np.c_[q[:, order], q[:, 0]]),
        (NAMES[1:], q[:, 1:]),  # a joint of the chain missing
        (('finger_joint',), q[:, :1]),  # a gripper's own joint states
    ]
    which = rng.choice(len(layouts), n, p=[0.5, 0.3, 0.1, 0.1])

    def groups(rows: np.ndarray) -> list[JointStateGroup]:
        out = []
        for k, (names, positions) in enumerate(layouts):
            mine = np.flatnonzero(which[rows] == k)
            if mine.size:
                out.append(JointStateGroup(mine, names, positions[rows[mine]]))
        return out

    def live() -> LiveJointStates:
        robot = LiveJointStates(hold=n)
        robot.set_description(UR5E)
        robot.set_sensor(sim.SENSOR)
        return robot

    batched = live()
    got = batched.push(stamps, groups(np.arange(n)))
    single = live()
    parts = [single.push(stamps[i : i + 1], groups(np.array([i]))) for i in range(n)]
    keep = np.isin(which, (0, 1))
    np.testing.assert_array_equal(got.stamps, stamps[keep])
    np.testing.assert_array_equal(got.stamps, np.concatenate([p.stamps for p in parts]))
    for field in ('positions', 'quaternions'):
        ref = np.concatenate([getattr(p, field) for p in parts])
        np.testing.assert_allclose(getattr(got, field), ref, rtol=0, atol=1e-15)
    expected = {
        'joint_state_missing_joint': int(np.sum(which == 2)),
        'joint_state_other_joints': int(np.sum(which == 3)),
    }
    assert batched.take_rejected() == single.take_rejected() == expected
    # and the poses are those of the chain
    X = parse_urdf(UR5E).chain('world', sim.SENSOR).transforms(q[keep])
    np.testing.assert_allclose(got.positions, X[:, :3, 3], rtol=0, atol=1e-15)


ALL_TYPES = """<robot name="types">
  <link name="a"/><link name="b"/><link name="c"/><link name="d"/><link name="e"/>
  <link name="f"/><link name="g"/>
  <joint name="j1" type="continuous"><parent link="a"/><child link="b"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0.3 -0.5 1.1"/><axis xyz="1 2 -0.5"/></joint>
  <joint name="j2" type="prismatic"><parent link="b"/><child link="c"/>
    <origin xyz="0 0.05 0.4" rpy="-1.2 0.2 0.4"/><axis xyz="0 -1 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="j3" type="fixed"><parent link="c"/><child link="d"/>
    <origin xyz="0.2 0.1 -0.1" rpy="2.0 0.1 -0.3"/></joint>
  <joint name="j4" type="revolute"><parent link="d"/><child link="e"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j5" type="revolute"><parent link="b"/><child link="f"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 0 1"/><mimic joint="j1" multiplier="-2" offset="0.25"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j6" type="fixed"><parent link="f"/><child link="g"/>
    <origin rpy="0 0 0.7"/></joint>
</robot>"""


def _joint(xyz, rpy, motion: np.ndarray) -> np.ndarray:
    """X_parent_child: the origin (scipy's extrinsic x-y-z Euler angles = URDF rpy) then the
    joint's motion."""
    origin = homogeneous(Rotation.from_euler('xyz', rpy).as_matrix(), xyz)
    return origin @ motion


def _rot(axis, q):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return homogeneous(Rotation.from_rotvec(q[:, None] * axis).as_matrix(), np.zeros(3))


def _slide(axis, q):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return homogeneous(np.eye(3), q[:, None] * axis)


def test_every_joint_type_against_scipy_rotations():
    model = parse_urdf(ALL_TYPES)
    q = np.random.default_rng(5).uniform(-2, 2, (300, 3))
    q1, q2, q4 = q.T
    X_ab = _joint([0.1, -0.2, 0.3], [0.3, -0.5, 1.1], _rot([1, 2, -0.5], q1))
    X_bc = _joint([0, 0.05, 0.4], [-1.2, 0.2, 0.4], _slide([0, -1, 1], q2))
    X_cd = _joint([0.2, 0.1, -0.1], [2.0, 0.1, -0.3], np.eye(4))
    X_de = _rot([1, 0, 0], q4)  # URDF defaults: origin 0, axis x
    chain = model.chain('a', 'e')
    assert chain.actuated == ('j1', 'j2', 'j4')
    np.testing.assert_allclose(chain.transforms(q), X_ab @ X_bc @ X_cd @ X_de, rtol=0, atol=1e-14)
    # the mimic joint j5 = -2 j1 + 0.25 (from its leader, whatever a message says of it)
    X_bf = _joint([0.3, 0, 0], [0, 0, 0], _rot([0, 0, 1], -2 * q1 + 0.25))
    X_fg = _joint([0, 0, 0], [0, 0, 0.7], np.eye(4))
    mimic = model.chain('a', 'g')
    assert mimic.actuated == ('j1',)
    np.testing.assert_allclose(mimic.transforms(q[:, :1]), X_ab @ X_bf @ X_fg, atol=1e-14)
    assert model.mimic_joints == ['j5'] and any('mimic joint j5' in n for n in model.notes)
    # across branches: from e to g through their common ancestor b
    across = model.chain('e', 'g')
    assert across.actuated == ('j2', 'j4', 'j1')
    got = across.transforms(np.c_[q2, q4, q1])
    np.testing.assert_allclose(got, invert(X_bc @ X_cd @ X_de) @ X_bf @ X_fg, atol=1e-13)


def test_rpy_is_urdf_fixed_axis_roll_pitch_yaw():
    rpy = np.random.default_rng(2).uniform(-3, 3, (100, 3))
    np.testing.assert_allclose(
        rpy_to_matrix(rpy), Rotation.from_euler('xyz', rpy).as_matrix(), rtol=0, atol=1e-15
    )


def test_fixed_transform_and_its_refusal():
    model = parse_urdf(UR5E)
    X = model.chain('tool0', sim.SENSOR).fixed_transform()
    np.testing.assert_allclose(X, sim.ArmSetup().tool_to_sensor(), atol=1e-15)
    with pytest.raises(RobotError, match='not rigidly attached.*wrist_3_joint'):
        model.chain('wrist_2_link', sim.SENSOR).fixed_transform()


def test_the_wrench_moved_between_frames_equals_a_force_at_a_point():
    rng = np.random.default_rng(4)
    R = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
    p = rng.normal(size=3)
    moved = WrenchTransform(homogeneous(R, p))  # X_B_S
    f_S = rng.normal(size=(50, 3))
    r_S = rng.normal(size=(50, 3))  # where each force acts, in S
    # the moment about each origin of a force at a point: r × f
    f_B, m_B = moved.apply(f_S, np.cross(r_S, f_S))
    r_B = r_S @ R.T + p
    np.testing.assert_allclose(f_B, f_S @ R.T, atol=1e-14)
    np.testing.assert_allclose(m_B, np.cross(r_B, f_B), atol=1e-13)
    back = moved.back(f_B, m_B)
    np.testing.assert_allclose(back[0], f_S, atol=1e-14)
    np.testing.assert_allclose(back[1], np.cross(r_S, f_S), atol=1e-13)


def test_sensor_motion_equals_finite_differences_of_the_dh_pose():
    # the simulator's forward recursion of velocities and accelerations, against central
    # differences (h = 1e-4 s: truncation ~1e-8, rounding ~1e-8)
    traj = sim.FourierTrajectory.random(np.random.default_rng(9))
    h = 1e-4
    t = np.linspace(1.0, 9.0, 40)
    m = sim.sensor_motion(t, *traj.sample(t))
    mp = sim.sensor_motion(t + h, *traj.sample(t + h))
    mm = sim.sensor_motion(t - h, *traj.sample(t - h))
    np.testing.assert_allclose((mp.T - 2 * m.T + mm.T) / h**2, m.T_dd, atol=2e-5)
    R_d = (mp.R - mm.R) / (2 * h)
    W = np.swapaxes(m.R, 1, 2) @ R_d  # omega_b×
    omega = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], 1)
    np.testing.assert_allclose(omega, m.omega_b, atol=1e-7)
    np.testing.assert_allclose((mp.omega_b - mm.omega_b) / (2 * h), m.alpha_b, atol=1e-6)


def test_missing_joint_is_one_clear_line():
    model = parse_urdf(UR5E)
    poses = JointStatePoses(model, base='world', body=sim.SENSOR)
    names = NAMES[:5]
    with pytest.raises(RobotError) as err:
        poses.poses(JointStates(np.zeros(2, np.int64), names, np.zeros((2, 5))))
    assert str(err.value).startswith('joint state lacks joint(s) wrist_3_joint of the chain')
    assert '\n' not in str(err.value)
    out = poses.convert(np.arange(3, dtype=np.int64), [
        _Group(np.array([0, 2]), names, np.zeros((2, 5))),
        _Group(np.array([1]), ('finger_joint',), np.zeros((1, 1))),
    ])  # fmt: skip
    assert out.rejected == {'joint_state_missing_joint': 2, 'joint_state_other_joints': 1}
    assert len(out.stamps) == 0 and out.missing[0][0] == ('wrist_3_joint',)


class _Group:
    def __init__(self, rows, names, positions):
        self.rows, self.names, self.positions = rows, names, positions


BAD = {
    'not XML': ('<robot name="x"><link name="a"/>', 'is not a valid URDF'),
    'not a robot': ('<nothing/>', 'is not a valid URDF'),
    'no link': ('<robot name="x"></robot>', 'no <link>'),
    'unknown joint type': (
        '<robot name="x"><link name="a"/><link name="b"/><joint name="j" type="hinge">'
        '<parent link="a"/><child link="b"/></joint></robot>',
        'not a valid URDF',
    ),
    'child link missing': (
        '<robot name="x"><link name="a"/><joint name="j" type="fixed"><parent link="a"/>'
        '<child link="b"/></joint></robot>',
        "its child link 'b' is not a link",
    ),
    'two roots': ('<robot name="x"><link name="a"/><link name="b"/></robot>', 'one root link'),
    'bad origin': (
        '<robot name="x"><link name="a"/><link name="b"/><joint name="j" type="fixed">'
        '<parent link="a"/><child link="b"/><origin xyz="1 2"/></joint></robot>',
        'not a valid URDF',
    ),
    'empty': ('  ', 'is empty'),
}


@pytest.mark.parametrize('case', sorted(BAD))
def test_a_bad_urdf_is_one_line(case, capfd):
    text, words = BAD[case]
    with pytest.raises(RobotError) as err:
        parse_urdf(text, source='URDF file x.urdf')
    message = str(err.value)
    assert words in message and '\n' not in message, message
    out, errors = capfd.readouterr()
    assert out == '' and errors == ''  # urdf_parser_py's own prints are collected


def test_unknown_elements_become_notes_not_prints(capfd):
    text = UR5E.replace('</robot>', '<gazebo><plugin name="p"/></gazebo><sensor_x/>\n</robot>')
    model = parse_urdf(text)
    out, errors = capfd.readouterr()
    assert errors == '' and out == ''
    assert model.notes == ['Unknown tag "sensor_x" in /robot[@name=\'ur5e_ft\']']
    assert model.root == 'world'


def test_frames_not_in_the_model(tmp_path):
    path = tmp_path / 'arm.urdf'
    path.write_text(UR5E)
    model = load_urdf(path)
    with pytest.raises(RobotError, match=r"body frame 'gripper' is not a link of robot 'ur5e_ft'"):
        model.chain('world', 'gripper')
    with pytest.raises(RobotError, match="base frame 'map' is not a link"):
        JointStatePoses(model, base='map', body='tool0')
    with pytest.raises(RobotError, match='cannot read URDF file .*: No such file'):
        load_urdf(tmp_path / 'missing.urdf')
