"""Robot-stack recordings (fayet_ros.bag.robot_messages, fayet_ros.bag.cdr's JointState decoder):
written with rosbags on tmp_path and read back; the numpy decoder against rosbags' deserializer."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from fayet_ros import bag, sim
from fayet_ros.bag import cdr
from fayet_ros.bag.arrays import JointStates, TfTransforms

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
NS = 1_000_000_000


def joint_state(stamp: int, names, position, velocity=(), frame_id='') -> bytes:
    sec, nsec = divmod(stamp, NS)
    msg = T['sensor_msgs/msg/JointState'](
        header=T['std_msgs/msg/Header'](
            stamp=T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec), frame_id=frame_id
        ),
        name=list(names),
        position=np.asarray(position, float),
        velocity=np.asarray(velocity, float),
        effort=np.zeros(0),
    )
    return bytes(STORE.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))


def test_joint_state_decoder_equals_rosbags():
    rng = np.random.default_rng(2)
    raws, want = [], []
    layouts = [
        (('a', 'bb', 'ccc'), ''),
        (('ccc', 'a', 'bb'), 'base_link'),  # another order and a frame_id
        (('shoulder_pan_joint',) * 2 + ('x' * 13,), 'w'),
        ((), ''),  # no joints at all
    ]
    for i in range(400):
        names, frame = layouts[int(rng.integers(len(layouts)))]
        pos = rng.normal(size=len(names))
        vel = rng.normal(size=len(names)) if i % 3 else ()
        raws.append(joint_state(NS + 1000 * i, names, pos, vel, frame))
        want.append((NS + 1000 * i, names, pos))
    raws.insert(5, raws[5][:-3])  # truncated: not decodable by layout
    raws.insert(9, joint_state(NS, ('a', 'b'), [1.0]))  # fewer positions than names
    stamps, groups, failed, frame_id = cdr.decode_joint_states(raws)
    assert failed.tolist() == [5, 9]
    assert frame_id == STORE.deserialize_cdr(raws[0], 'sensor_msgs/msg/JointState').header.frame_id
    got: dict[int, tuple[tuple[str, ...], np.ndarray]] = {}
    for g in groups:
        for row, p in zip(g.rows.tolist(), g.positions, strict=True):
            got[row] = (g.names, p)
    rows = [i for i in range(len(raws)) if i not in (5, 9)]
    assert sorted(got) == rows
    for (stamp, names, _), row in zip(want, rows, strict=True):
        ref = STORE.deserialize_cdr(raws[row], 'sensor_msgs/msg/JointState')
        assert stamps[row] == stamp == ref.header.stamp.sec * NS + ref.header.stamp.nanosec
        assert got[row][0] == tuple(ref.name) == names
        np.testing.assert_array_equal(got[row][1], ref.position)


def _rows(n: int) -> TfTransforms:
    rng = np.random.default_rng(4)
    q = rng.normal(size=(n, 4))
    return TfTransforms(
        NS + 10_000_000 * np.repeat(np.arange(n // 2, dtype=np.int64), 2),
        ['world', 'link_a'] * (n // 2),
        ['link_a', 'link_b'] * (n // 2),
        rng.normal(size=(n, 3)),
        q / np.linalg.norm(q, axis=1, keepdims=True),
    )


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_robot_bag_round_trip(tmp_path, storage):
    rec = sim.arm_experiment(duration=2.0, noise=sim.ARM_NOISY, rng=np.random.default_rng(1))
    wrench = bag.WrenchArrays(rec.wrench_stamps, rec.forces, rec.torques, rec.wrench_frame)
    tf, static = _rows(200), _rows(2)
    path = tmp_path / 'robot'
    bag.write_robot_bag(
        path, wrench=wrench, joint_states=rec.joint_states, robot_description=rec.urdf,
        tf=tf, tf_static=static, storage=storage, compress=storage == 'mcap',
    )  # fmt: skip
    topics = {t.name: t.msgtype for t in bag.list_topics(path)}
    assert topics == {
        '/wrench': bag.WRENCH_TYPE,
        '/joint_states': bag.JOINT_STATE_TYPE,
        '/robot_description': bag.STRING_TYPE,
        '/tf': bag.TF_TYPE,
        '/tf_static': bag.TF_TYPE,
    }
    assert bag.read_string(path) == rec.urdf
    for size in (20000, 333):
        parts = list(
            bag.iter_robot_chunks(
                path, wrench_topic='/wrench', joint_states_topic='/joint_states', tf=True,
                chunk_size=size,
            )
        )  # fmt: skip
        js_stamps = np.concatenate([p.joint_states.stamps for p in parts])
        np.testing.assert_array_equal(js_stamps, rec.joint_states.stamps)
        positions = []
        for p in parts:
            for g in p.joint_states.groups:
                assert g.names == sim.JOINT_NAMES
                positions.append(g.positions[np.argsort(g.rows)])
        np.testing.assert_array_equal(np.concatenate(positions), rec.joint_states.positions)
        np.testing.assert_array_equal(np.concatenate([p.wrench.forces for p in parts]), rec.forces)
        assert parts[0].wrench.frame_id == sim.SENSOR
        got_tf = np.concatenate([p.tf.translations for p in parts])
        np.testing.assert_array_equal(got_tf, tf.translations)
        assert sum((p.tf.children for p in parts), []) == tf.children
        np.testing.assert_array_equal(
            np.concatenate([p.tf_static.rotations for p in parts]), static.rotations
        )


def test_robot_bag_errors(tmp_path):
    path = tmp_path / 'robot'
    js = JointStates(np.array([NS], np.int64), ('a',), np.zeros((1, 1)))
    bag.write_robot_bag(path, wrench=bag.WrenchArrays.empty('s'), joint_states=js)
    with pytest.raises(bag.BagError, match="no topic '/joints' in bag"):
        bag.iter_robot_chunks(path, wrench_topic='/wrench', joint_states_topic='/joints')
    with pytest.raises(bag.BagError, match=r"topic '/wrench' .* expected sensor_msgs"):
        bag.iter_robot_chunks(path, wrench_topic='/wrench', joint_states_topic='/wrench')
    with pytest.raises(bag.BagError, match='no /tf or /tf_static topic'):
        bag.iter_robot_chunks(path, wrench_topic='/wrench', tf=True)
    assert bag.read_string(path) is None
    with pytest.raises(bag.BagError, match='exists already'):
        bag.write_robot_bag(path, wrench=bag.WrenchArrays.empty())


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_robot_messages_that_do_not_decode_are_left_out_and_counted(tmp_path, storage):
    # as on the pose path: a wrench or TF message that is no valid message of its type is
    # damage, left out and reported in ``salvaged``; the good data around it is read
    from rosbags.rosbag2 import StoragePlugin, Writer

    rng = np.random.default_rng(3)
    n = 50
    stamps = NS + 1_000_000 * np.arange(n, dtype=np.int64)
    raw, length = cdr.encode_stamped(stamps, rng.normal(size=(n, 6)), 'ft', 'wrench')
    wrenches = [raw[k * length : (k + 1) * length] for k in range(n)]
    tf = T['tf2_msgs/msg/TFMessage'](transforms=[])
    tf_raw = bytes(STORE.serialize_cdr(tf, bag.TF_TYPE))
    path = tmp_path / 'b'
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        w = writer.add_connection('/wrench', bag.WRENCH_TYPE, typestore=STORE)
        t = writer.add_connection('/tf', bag.TF_TYPE, typestore=STORE)
        for k in range(n):
            writer.write(
                w, int(stamps[k]), b'\x00\x01\x00\x00\x01' if k in (7, 8) else wrenches[k]
            )
            writer.write(t, int(stamps[k]), b'\x00\x01' if k == 20 else tf_raw)
    chunks = bag.iter_robot_chunks(path, wrench_topic='/wrench', tf=True, chunk_size=16)
    got = np.concatenate([c.wrench.stamps for c in chunks])
    np.testing.assert_array_equal(got, np.delete(stamps, [7, 8]))
    assert chunks.salvaged is not None
    assert '3 messages that do not decode were left out' in chunks.salvaged.reason
    assert chunks.salvaged.messages == 2 * n - 3
