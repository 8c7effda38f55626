"""Poses from recorded TF (fayet_ros.robot.tf): equal to forward kinematics at the recorded stamps,
exact between them when each joint turns at a constant rate (slerp and lerp are then exact),
streamed in chunks with bounded buffers, and one clear error for a broken tree."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from fayet_ros import sim
from fayet_ros.bag.arrays import JointStates, TfTransforms
from fayet_ros.core.transforms import to_pose
from fayet_ros.robot.tf import TfError, TfPoses, slerp
from fayet_ros.robot.urdf import parse_urdf

MODEL = parse_urdf(sim.urdf_text())
SENSOR = sim.SENSOR


def tf_rows(edges: dict, stamps: dict | np.ndarray) -> TfTransforms:
    """Rows of transforms: each edge (parent, child) at its stamps (an array for all, or a
    dict per child)."""
    parts = []
    for (parent, child), X in edges.items():
        s = stamps[child] if isinstance(stamps, dict) else stamps
        X = np.broadcast_to(X, (s.size, 4, 4))
        pos, quat = to_pose(X)
        parts.append((s, [parent] * s.size, [child] * s.size, pos, quat))
    return TfTransforms(
        np.concatenate([p[0] for p in parts]),
        [x for p in parts for x in p[1]],
        [x for p in parts for x in p[2]],
        np.concatenate([p[3] for p in parts]),
        np.concatenate([p[4] for p in parts]),
    )


def robot_tf(q: np.ndarray, stamps: np.ndarray) -> tuple[TfTransforms, TfTransforms]:
    states = JointStates(stamps, sim.JOINT_NAMES, q)
    dynamic, static = sim.tf_of_joint_states(MODEL, states)
    return tf_rows(dynamic, stamps), tf_rows(static, stamps[:1])


def chunks(tf: TfTransforms, n: int) -> list[TfTransforms]:
    order = np.argsort(tf.stamps, kind='stable')
    out = []
    for part in np.array_split(order, n):
        idx = part.tolist()
        out.append(
            TfTransforms(
                tf.stamps[part],
                [tf.parents[i] for i in idx],
                [tf.children[i] for i in idx],
                tf.translations[part],
                tf.rotations[part],
            )
        )
    return out


def test_tf_poses_equal_forward_kinematics_at_the_recorded_stamps():
    rng = np.random.default_rng(1)
    n = 3000
    stamps = 1_000_000_000 + 2_000_000 * np.arange(n, dtype=np.int64)
    q = np.cumsum(rng.normal(0, 0.01, (n, 6)), axis=0)
    dynamic, static = robot_tf(q, stamps)
    poses = TfPoses(base=None, body=SENSOR)
    poses.add(static, static=True)
    got = []
    for part in chunks(dynamic, 7):
        poses.add(part, static=False)
        got.append(poses.poses())
        # what is held is what a later stamp needs, not the recording
        assert poses._pending <= len(part) + 6
    got.append(poses.poses(final=True))
    s = np.concatenate([g[0] for g in got])
    p = np.concatenate([g[1] for g in got])
    quat = np.concatenate([g[2] for g in got])
    np.testing.assert_array_equal(s, stamps)
    assert poses.base == 'world'  # the root of the tree
    X = MODEL.chain('world', SENSOR).transforms(q)
    ref_p, ref_q = to_pose(X)
    np.testing.assert_allclose(p, ref_p, rtol=0, atol=1e-12)
    assert np.abs(np.abs(np.sum(quat * ref_q, axis=1)) - 1).max() <= 1e-12


def test_interpolation_is_exact_for_joints_at_constant_rates():
    # each edge recorded on its own clock; joint i turns at a constant rate, so its rotation
    # is slerp between samples, and its translation constant: tf2's interpolation is exact
    rates = np.array([0.3, -0.2, 0.5, 0.7, -0.4, 1.1])  # rad/s
    t = {}
    for k, child in enumerate(['shoulder_link', 'upper_arm_link', 'forearm_link',
                               'wrist_1_link', 'wrist_2_link', 'wrist_3_link']):  # fmt: skip
        t[child] = 1_000_000_000 + 10_000_000 * np.arange(101, dtype=np.int64) + 1_000_000 * k

    def q_at(s: np.ndarray) -> np.ndarray:
        return 0.2 + np.outer((s - 1_000_000_000) * 1e-9, rates)

    dynamic = {}
    for joint in MODEL.joints.values():
        if joint.moving:
            i = sim.JOINT_NAMES.index(joint.name)
            dynamic[(joint.parent, joint.child)] = joint.transforms(q_at(t[joint.child])[:, i])
    static = {(j.parent, j.child): j.origin for j in MODEL.joints.values() if not j.moving}
    poses = TfPoses(base='base_link', body=SENSOR)
    poses.add(tf_rows(static, np.zeros(1, np.int64)), static=True)
    poses.add(tf_rows(dynamic, t), static=False)
    s, p, quat = poses.poses(final=True)
    # from the last edge's first stamp to the first edge's last: every edge brackets them
    first, last = t['wrist_3_link'][0], t['shoulder_link'][-1]
    union = np.unique(np.concatenate(list(t.values())))
    np.testing.assert_array_equal(s, union[(union >= first) & (union <= last)])
    assert poses.skipped['tf_extrapolation'] == 5  # the stamps before wrist_3's first
    X = MODEL.chain('base_link', SENSOR).transforms(q_at(s))
    ref_p, ref_q = to_pose(X)
    np.testing.assert_allclose(p, ref_p, rtol=0, atol=1e-12)
    assert np.abs(np.abs(np.sum(quat * ref_q, axis=1)) - 1).max() <= 1e-12


def test_slerp_equals_scipy():
    rng = np.random.default_rng(8)
    q0 = Rotation.random(200, random_state=1).as_quat()
    q1 = Rotation.random(200, random_state=2).as_quat()
    q1[::2] *= -1  # either sign: the shorter arc
    u = rng.uniform(size=200)
    got = Rotation.from_quat(slerp(q0, q1, u)).as_matrix()
    want = np.stack([
        Slerp([0.0, 1.0], Rotation.from_quat([a, b]))(x).as_matrix()
        for a, b, x in zip(q0, q1, u, strict=True)
    ])  # fmt: skip
    np.testing.assert_allclose(got, want, atol=1e-12)


def _tree(drop: str | None = None, base: str | None = None) -> TfPoses:
    stamps = 1_000_000_000 + 2_000_000 * np.arange(50, dtype=np.int64)
    dynamic, static = robot_tf(np.zeros((50, 6)), stamps)
    if drop is not None:
        keep = [i for i, c in enumerate(static.children) if c != drop]
        static = TfTransforms(
            static.stamps[keep],
            [static.parents[i] for i in keep],
            [static.children[i] for i in keep],
            static.translations[keep],
            static.rotations[keep],
        )
    poses = TfPoses(base=base, body=SENSOR, sensor=SENSOR)
    poses.add(static, static=True)
    poses.add(dynamic, static=False)
    return poses


def test_a_broken_chain_is_one_clear_error():
    poses = _tree(drop='base_link_inertia', base='world')
    assert poses.poses()[0].size == 0  # not yet: the rest of the tree may come
    with pytest.raises(TfError) as err:
        poses.poses(final=True)
    message = str(err.value)
    assert message.startswith(
        "broken TF chain: no transform path from 'world' to 'ft_sensor' ('ft_sensor' hangs "
        "from 'base_link_inertia'"
    ), message
    assert '\n' not in message
    # by default W is the root of B's own tree: the part that is there
    assert _tree(drop='base_link_inertia').poses(final=True)[0].size == 50


def test_frames_not_in_the_tf_and_a_moving_sensor():
    poses = TfPoses(base='map', body=SENSOR)
    tree = _tree().tree
    poses.tree = tree
    with pytest.raises(TfError, match="base frame 'map' is not in the recorded TF"):
        poses.poses(final=True)
    with pytest.raises(TfError, match="'ft_sensor' is not rigidly attached to 'wrist_2_link'"):
        tree.fixed('wrist_2_link', SENSOR)
    X = tree.fixed('tool0', SENSOR)
    np.testing.assert_allclose(X, sim.ArmSetup().tool_to_sensor(), atol=1e-15)
