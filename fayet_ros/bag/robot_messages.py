"""rosbag2 recordings of a robot stack: ``sensor_msgs/JointState``, ``tf2_msgs/TFMessage``
(``/tf``, ``/tf_static``) and the URDF on ``/robot_description`` (``std_msgs/String``),
beside the sensor's ``geometry_msgs/WrenchStamped``; read and written with rosbags' public
API (``Reader.messages``, ``Writer``, the Jazzy typestore), arrays in and out.

Arrays (units and frames as in :mod:`fayet_ros.bag.reader`):

- joint states: header stamps (n,) int64 ns and the positions in groups of messages with one
  name list (:class:`fayet_ros.bag.cdr.JointStateGroup`: ``rows``, ``names``, ``positions``
  (m, k) [rad or m]), decoded with numpy (:func:`fayet_ros.bag.cdr.decode_joint_states`); a
  message that does not fit goes through ``typestore.deserialize_cdr``
- TF: :class:`fayet_ros.robot.tf.TfTransforms`, one row per transform (header stamp, parent =
  header.frame_id, child = child_frame_id, translation, rotation x, y, z, w)
- robot description: the URDF text of the first message on the topic (it is latched: one
  message, at the start)

Errors are :class:`fayet_ros.bag.reader.BagError`, as in the rest of the io layer.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import suppress
from dataclasses import dataclass, field
from functools import lru_cache
from itertools import islice
import os
from pathlib import Path
import shutil
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer

from fayet_ros.bag import cdr
from fayet_ros.bag.arrays import JointStates, TfTransforms
from fayet_ros.bag.reader import (
    INERTIA_TYPE,
    WRENCH_TYPE,
    BagError,
    InertiaRecord,
    WrenchArrays,
    list_topics,
)
from fayet_ros.core.stamps import NS
from fayet_ros.errors import one_line

__all__ = [
    'JOINT_STATE_TYPE',
    'TF_TYPE',
    'STRING_TYPE',
    'ROBOT_DESCRIPTION',
    'TF_TOPIC',
    'TF_STATIC_TOPIC',
    'JointStateMessages',
    'RobotChunk',
    'iter_robot_chunks',
    'read_string',
    'write_robot_bag',
]

JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
TF_TYPE = 'tf2_msgs/msg/TFMessage'
STRING_TYPE = 'std_msgs/msg/String'
ROBOT_DESCRIPTION = '/robot_description'
TF_TOPIC = '/tf'
TF_STATIC_TOPIC = '/tf_static'

_STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}


@lru_cache(maxsize=1)
def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


@dataclass(frozen=True, eq=False)
class JointStateMessages:
    """Joint-state messages of a stretch of a bag: ``stamps`` (n,) int ns and ``groups`` of
    one name list each; ``undecodable`` counts messages that were no JointState."""

    stamps: NDArray[np.int64]
    groups: list[cdr.JointStateGroup]
    undecodable: int = 0

    def __len__(self) -> int:
        return int(self.stamps.shape[0])


@dataclass(frozen=True, eq=False)
class RobotChunk:
    """The next messages of a bag, each kind in bag order: the wrench, the joint states, the
    transforms on /tf and on /tf_static."""

    wrench: WrenchArrays
    joint_states: JointStateMessages
    tf: TfTransforms
    tf_static: TfTransforms
    frames: dict[str, str] = field(default_factory=dict)  # header.frame_id of the first each


def _check_topic(topics: dict[str, str], topic: str, msgtype: str, path: Path) -> None:
    if topic not in topics:
        have = ', '.join(f'{k} ({v})' for k, v in sorted(topics.items())) or 'none'
        raise BagError(f'no topic {topic!r} in bag {str(path)!r}; topics in the bag: {have}')
    if topics[topic] != msgtype:
        raise BagError(f'topic {topic!r} in bag {str(path)!r}: expected {msgtype}, got '
                       f'{topics[topic]}')  # fmt: skip


def _decode_wrenches(raws: list[bytes], topic: str) -> WrenchArrays:
    stamps, values, done, frame_id = cdr.decode_stamped(raws, 6)
    for i in np.flatnonzero(~done).tolist():
        try:
            msg = _typestore().deserialize_cdr(raws[i], WRENCH_TYPE)
        except Exception as err:
            raise BagError(
                f'message {i} of a chunk on topic {topic!r} is not a valid {WRENCH_TYPE}: '
                f'{one_line(err)}'
            ) from err
        stamps[i] = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
        values[i] = cdr.wrench_floats(msg)
        if i == 0:
            frame_id = msg.header.frame_id
    return WrenchArrays(stamps, values[:, :3], values[:, 3:], frame_id or '')


def _decode_joint_states(raws: list[bytes]) -> tuple[JointStateMessages, str | None]:
    stamps, groups, failed, frame_id = cdr.decode_joint_states(raws)
    bad: list[int] = []
    extra: dict[tuple[str, ...], list[tuple[int, list[float]]]] = {}
    for i in failed.tolist():
        try:
            msg = _typestore().deserialize_cdr(raws[i], JOINT_STATE_TYPE)
        except Exception:  # noqa: BLE001 - not a JointState: counted, left out
            bad.append(i)
            continue
        if len(msg.position) != len(msg.name):
            bad.append(i)  # positions missing (a velocity-only message): no pose from it
            continue
        stamps[i] = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
        extra.setdefault(tuple(msg.name), []).append((i, list(msg.position)))
    for names, rows in extra.items():
        groups.append(
            cdr.JointStateGroup(
                np.array([r for r, _ in rows], np.intp),
                names,
                np.array([p for _, p in rows], np.float64).reshape(len(rows), len(names)),
            )
        )
    if bad:  # renumber the rows without the undecodable messages
        keep = np.ones(len(raws), bool)
        keep[bad] = False
        new_index = np.cumsum(keep) - 1
        stamps = stamps[keep]
        groups = [cdr.JointStateGroup(new_index[g.rows], g.names, g.positions) for g in groups]
    return JointStateMessages(stamps, groups, len(bad)), frame_id


def _decode_tf(raws: list[bytes], topic: str) -> TfTransforms:
    store = _typestore()
    stamps: list[int] = []
    parents: list[str] = []
    children: list[str] = []
    values: list[list[float]] = []
    for i, raw in enumerate(raws):
        try:
            msg = store.deserialize_cdr(raw, TF_TYPE)
        except Exception as err:
            raise BagError(
                f'message {i} of a chunk on topic {topic!r} is not a valid {TF_TYPE}: '
                f'{one_line(err)}'
            ) from err
        for tr in msg.transforms:
            stamps.append(tr.header.stamp.sec * NS + tr.header.stamp.nanosec)
            parents.append(tr.header.frame_id.lstrip('/'))
            children.append(tr.child_frame_id.lstrip('/'))
            t, r = tr.transform.translation, tr.transform.rotation
            values.append([t.x, t.y, t.z, r.x, r.y, r.z, r.w])
    v = np.array(values, np.float64).reshape(-1, 7)
    return TfTransforms(np.array(stamps, np.int64), parents, children, v[:, :3], v[:, 3:])


def iter_robot_chunks(
    path: str | os.PathLike[str],
    *,
    wrench_topic: str,
    joint_states_topic: str | None = None,
    tf: bool = False,
    chunk_size: int = 20000,
) -> Iterator[RobotChunk]:
    """Stream the wrench and the joint states (``joint_states_topic``) and/or /tf and
    /tf_static (``tf``) of a bag in log-time order, ``chunk_size`` messages at a time (memory
    O(chunk_size)). The bag and its topics are checked before the first chunk."""
    infos = list_topics(path)  # BagError for anything that is not a readable bag
    bag = Path(os.fspath(path))
    topics = {t.name: t.msgtype for t in infos}
    wanted = {wrench_topic: 'wrench'}
    _check_topic(topics, wrench_topic, WRENCH_TYPE, bag)
    if joint_states_topic is not None:
        _check_topic(topics, joint_states_topic, JOINT_STATE_TYPE, bag)
        wanted[joint_states_topic] = 'joint_states'
    if tf:
        if TF_TOPIC not in topics and TF_STATIC_TOPIC not in topics:
            raise BagError(f'no /tf or /tf_static topic in bag {str(bag)!r}')
        for topic, kind in ((TF_TOPIC, 'tf'), (TF_STATIC_TOPIC, 'tf_static')):
            if topic in topics:
                _check_topic(topics, topic, TF_TYPE, bag)
                wanted[topic] = kind
    if len(wanted) != len(set(wanted.values())):
        raise BagError(f'expected different topics, got {sorted(wanted)}')
    return _chunks(bag, wanted, chunk_size)


def _chunks(bag: Path, wanted: dict[str, str], chunk_size: int) -> Iterator[RobotChunk]:
    try:
        reader = Reader(bag)
        reader.open()
    except Exception as err:
        raise BagError(f'cannot read bag {str(bag)!r}: {one_line(err)}') from err
    try:
        conns = [c for c in reader.connections if c.topic in wanted]
        messages = reader.messages(connections=conns)
        while True:
            try:
                batch = list(islice(messages, chunk_size))
            except Exception as err:
                raise BagError(
                    f'cannot read bag {str(bag)!r} (damaged or truncated?): {one_line(err)}'
                ) from err
            if not batch:
                break
            raws: dict[str, list[bytes]] = {kind: [] for kind in wanted.values()}
            for conn, _, data in batch:
                raws[wanted[conn.topic]].append(bytes(data))
            topic_of = {kind: topic for topic, kind in wanted.items()}
            js, js_frame = _decode_joint_states(raws.get('joint_states', []))
            wrench = _decode_wrenches(raws['wrench'], topic_of['wrench'])
            frames = {'wrench': wrench.frame_id} if len(wrench) else {}
            if js_frame is not None:
                frames['joint_states'] = js_frame
            yield RobotChunk(
                wrench=wrench,
                joint_states=js,
                tf=_decode_tf(raws['tf'], TF_TOPIC) if 'tf' in raws else TfTransforms.empty(),
                tf_static=(
                    _decode_tf(raws['tf_static'], TF_STATIC_TOPIC)
                    if 'tf_static' in raws
                    else TfTransforms.empty()
                ),
                frames=frames,
            )
    finally:
        with suppress(Exception):
            reader.close()


def read_string(path: str | os.PathLike[str], topic: str = ROBOT_DESCRIPTION) -> str | None:
    """The text of the first std_msgs/String on ``topic`` (None when the bag has no such
    topic or no message on it)."""
    infos = list_topics(path)
    bag = Path(os.fspath(path))
    topics = {t.name: t.msgtype for t in infos}
    if topic not in topics:
        return None
    _check_topic(topics, topic, STRING_TYPE, bag)
    try:
        reader = Reader(bag)
        reader.open()
    except Exception as err:
        raise BagError(f'cannot read bag {str(bag)!r}: {one_line(err)}') from err
    try:
        conns = [c for c in reader.connections if c.topic == topic]
        for _, _, data in reader.messages(connections=conns):
            try:
                return str(_typestore().deserialize_cdr(bytes(data), STRING_TYPE).data)
            except Exception as err:
                raise BagError(
                    f'the message on {topic!r} is not a valid {STRING_TYPE}: {one_line(err)}'
                ) from err
        return None
    except BagError:
        raise
    except Exception as err:
        raise BagError(f'cannot read bag {str(bag)!r}: {one_line(err)}') from err
    finally:
        with suppress(Exception):
            reader.close()


# ---------------------------------------------------------------------------- writing


def _time(store: Any, stamp: int) -> Any:
    sec, nsec = divmod(int(stamp), NS)
    if not -(2**31) <= sec < 2**31:
        raise BagError(f'expected stamps within int32 seconds, got {stamp} ns')
    return store.types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec)


def _header(store: Any, stamp: int, frame_id: str) -> Any:
    return store.types['std_msgs/msg/Header'](stamp=_time(store, stamp), frame_id=frame_id)


def _tf_message(store: Any, stamps: Sequence[int], edges: list[tuple[str, str, NDArray]]) -> Any:
    T = store.types
    transforms = []
    for stamp, (parent, child, pose) in zip(stamps, edges, strict=True):
        transforms.append(
            T['geometry_msgs/msg/TransformStamped'](
                header=_header(store, stamp, parent),
                child_frame_id=child,
                transform=T['geometry_msgs/msg/Transform'](
                    translation=T['geometry_msgs/msg/Vector3'](x=pose[0], y=pose[1], z=pose[2]),
                    rotation=T['geometry_msgs/msg/Quaternion'](
                        x=pose[3], y=pose[4], z=pose[5], w=pose[6]
                    ),
                ),
            )
        )
    return T[TF_TYPE](transforms=transforms)


def _tf_messages(store: Any, tf: TfTransforms) -> Iterator[tuple[int, bytes]]:
    """One TFMessage per stamp (all transforms of that stamp), in stamp order."""
    if not len(tf):
        return
    order = np.argsort(tf.stamps, kind='stable')
    stamps = tf.stamps[order]
    starts = np.flatnonzero(np.r_[True, stamps[1:] != stamps[:-1]])
    ends = np.r_[starts[1:], stamps.size]
    poses = np.hstack([tf.translations, tf.rotations])
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        rows = order[a:b].tolist()
        edges = [(tf.parents[i], tf.children[i], poses[i]) for i in rows]
        msg = _tf_message(store, [int(tf.stamps[i]) for i in rows], edges)
        yield int(stamps[a]), bytes(store.serialize_cdr(msg, TF_TYPE))


def write_robot_bag(
    path: str | os.PathLike[str],
    *,
    wrench: WrenchArrays,
    joint_states: JointStates | None = None,
    velocities: NDArray[np.float64] | None = None,
    robot_description: str | None = None,
    inertia: InertiaRecord | None = None,
    tf: TfTransforms | None = None,
    tf_static: TfTransforms | None = None,
    joint_states_frame: str = '',
    wrench_topic: str = '/wrench',
    joint_states_topic: str = '/joint_states',
    inertia_topic: str = '/ground_truth/inertia',
    storage: str = 'mcap',
    compress: bool = False,
) -> None:
    """Write a new rosbag2 (version 9) of a robot stack's topics: the wrench, and any of the
    joint states (with ``velocities`` (n, k) if given), the robot description (latched: at
    the first log time), the ground truth, /tf (one message per stamp) and /tf_static (one
    message). Every message is logged at its header stamp (the latched ones at the start).
    ``compress``: zstd-compressed mcap chunks (storage compression, read transparently)."""
    if storage not in _STORAGES:
        raise BagError(f'expected storage mcap or sqlite3, got {storage!r}')
    bag = Path(os.fspath(path))
    if bag.exists() or bag.is_symlink():
        raise BagError(f'{str(bag)!r} exists already; not overwriting')
    store = _typestore()
    T = store.types
    stamps_all = [wrench.stamps]
    if joint_states is not None:
        stamps_all.append(joint_states.stamps)
    if tf is not None and len(tf):
        stamps_all.append(tf.stamps)
    first = (
        int(min(int(s.min()) for s in stamps_all if s.size))
        if any(s.size for s in stamps_all)
        else 0
    )
    # (log time, order within the same time, connection name, bytes)
    out: list[tuple[int, int, str, bytes]] = []
    if robot_description is not None:
        msg = T[STRING_TYPE](data=robot_description)
        out.append((first, 0, ROBOT_DESCRIPTION, bytes(store.serialize_cdr(msg, STRING_TYPE))))
    if inertia is not None:
        i, c = inertia.inertia, inertia.com
        msg = T[INERTIA_TYPE](
            header=_header(store, inertia.stamp, inertia.frame_id),
            inertia=T['geometry_msgs/msg/Inertia'](
                m=inertia.mass,
                com=T['geometry_msgs/msg/Vector3'](x=c[0], y=c[1], z=c[2]),
                ixx=i[0, 0], ixy=i[0, 1], ixz=i[0, 2], iyy=i[1, 1], iyz=i[1, 2], izz=i[2, 2],
            ),
        )  # fmt: skip
        out.append((first, 1, inertia_topic, bytes(store.serialize_cdr(msg, INERTIA_TYPE))))
    if tf_static is not None and len(tf_static):
        poses = np.hstack([tf_static.translations, tf_static.rotations])
        edges = [(p, c, poses[k]) for k, (p, c) in
                 enumerate(zip(tf_static.parents, tf_static.children, strict=True))]  # fmt: skip
        msg = _tf_message(store, tf_static.stamps.tolist(), edges)
        out.append((first, 2, TF_STATIC_TOPIC, bytes(store.serialize_cdr(msg, TF_TYPE))))
    if joint_states is not None:
        names = list(joint_states.names)
        n, k = joint_states.positions.shape
        vel = np.zeros((n, 0)) if velocities is None else np.asarray(velocities, float)
        for j in range(n):
            msg = T[JOINT_STATE_TYPE](
                header=_header(store, int(joint_states.stamps[j]), joint_states_frame),
                name=names,
                position=joint_states.positions[j],
                velocity=vel[j],
                effort=np.zeros(0),
            )
            raw = bytes(store.serialize_cdr(msg, JOINT_STATE_TYPE))
            out.append((int(joint_states.stamps[j]), 3, joint_states_topic, raw))
    for stamp, raw in _tf_messages(store, tf if tf is not None else TfTransforms.empty()):
        out.append((stamp, 3, TF_TOPIC, raw))
    wf = np.hstack([wrench.forces, wrench.torques])
    for j in range(len(wrench)):
        msg = T[WRENCH_TYPE](
            header=_header(store, int(wrench.stamps[j]), wrench.frame_id),
            wrench=T['geometry_msgs/msg/Wrench'](
                force=T['geometry_msgs/msg/Vector3'](x=wf[j, 0], y=wf[j, 1], z=wf[j, 2]),
                torque=T['geometry_msgs/msg/Vector3'](x=wf[j, 3], y=wf[j, 4], z=wf[j, 5]),
            ),
        )
        out.append(
            (int(wrench.stamps[j]), 4, wrench_topic, bytes(store.serialize_cdr(msg, WRENCH_TYPE)))
        )
    out.sort(key=lambda m: (m[0], m[1]))
    types = {
        ROBOT_DESCRIPTION: STRING_TYPE,
        inertia_topic: INERTIA_TYPE,
        TF_STATIC_TOPIC: TF_TYPE,
        TF_TOPIC: TF_TYPE,
        joint_states_topic: JOINT_STATE_TYPE,
        wrench_topic: WRENCH_TYPE,
    }
    try:
        writer = Writer(bag, version=9, storage_plugin=_STORAGES[storage])
        if compress:
            writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        writer.open()
    except Exception as err:
        raise BagError(f'cannot create bag {str(bag)!r}: {one_line(err)}') from err
    given = {
        ROBOT_DESCRIPTION: robot_description is not None,
        inertia_topic: inertia is not None,
        TF_STATIC_TOPIC: tf_static is not None,
        TF_TOPIC: tf is not None,
        joint_states_topic: joint_states is not None,
        wrench_topic: True,
    }
    try:
        # every stream given has its topic, messages or not
        conns = {
            topic: writer.add_connection(topic, types[topic], typestore=store)
            for topic, present in given.items()
            if present
        }
        for log, _, topic, raw in out:
            writer.write(conns[topic], log, raw)
        writer.close()
    except BaseException as err:
        with suppress(Exception):
            writer.close()
        shutil.rmtree(bag, ignore_errors=True)
        if isinstance(err, Exception):
            raise BagError(f'cannot write bag {str(bag)!r}: {one_line(err)}') from err
        raise
