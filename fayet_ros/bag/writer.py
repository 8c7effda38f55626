"""rosbag2 recordings written from arrays (version 9, mcap or sqlite3, through rosbags'
``Writer``): a payload's poses and wrenches (:func:`write_bag`) and a robot stack's topics
(:func:`write_robot_bag`).

Messages are written in log-time order, ties in the order of their streams; stamped messages
are serialized with numpy (:func:`fayet_ros.bag.cdr.encode_stamped`), the others one by one
with the Jazzy typestore. The same inputs give byte-identical files.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import suppress
from dataclasses import dataclass
import os
from pathlib import Path
import shutil
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

from fayet_ros.bag.arrays import (
    InertiaRecord,
    JointStates,
    PoseArrays,
    TfTransforms,
    WrenchArrays,
    as_stamps,
)
from fayet_ros.bag.cdr import encode_stamped
from fayet_ros.bag.errors import BagError, as_path
from fayet_ros.bag.messages import (
    INERTIA_TYPE,
    JOINT_STATE_TYPE,
    MAX_LOG_NS,
    POSE_TYPE,
    ROBOT_DESCRIPTION,
    STRING_TYPE,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    TF_TYPE,
    WRENCH_TYPE,
    typestore,
)
from fayet_ros.core.stamps import NS
from fayet_ros.errors import one_line

__all__ = ['write_bag', 'write_robot_bag']

_STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}


class _Packed:
    """Serialized messages of one length, concatenated: message k is bytes k L .. (k + 1) L."""

    def __init__(self, raw: bytes, length: int) -> None:
        self.raw, self.length = raw, length

    def __getitem__(self, k: int) -> bytes:
        return self.raw[k * self.length : (k + 1) * self.length]


@dataclass(frozen=True)
class _Stream:
    """The messages of one topic: log times (n,) [ns] and their bytes; ``tie`` orders
    messages of equal log time across streams."""

    topic: str
    msgtype: str
    logs: NDArray[np.int64]
    datas: list[bytes] | _Packed
    tie: int


def _new_bag(path: str | os.PathLike[str], storage: str) -> Path:
    if storage not in _STORAGES:
        raise BagError(f'expected storage mcap or sqlite3, got {storage!r}')
    bag = as_path(path)
    if bag.exists() or bag.is_symlink():
        raise BagError(f'{str(bag)!r} exists already; not overwriting')
    return bag


def _write(bag: Path, storage: str, streams: list[_Stream], *, compress: bool = False) -> None:
    """Write the streams (each given stream gets its topic, in this order, messages or not)
    in log-time order; on failure nothing is left behind."""
    sizes = [s.logs.size for s in streams]
    logs = np.concatenate([s.logs for s in streams])
    ties = np.repeat([s.tie for s in streams], sizes)
    which = np.repeat(np.arange(len(streams)), sizes)  # message k: streams[which[k]] ...
    index = np.arange(logs.size) - np.cumsum([0, *sizes])[which]  # ... its index[k]-th
    order = np.lexsort((ties, logs)).tolist()
    try:
        writer = Writer(bag, version=9, storage_plugin=_STORAGES[storage])
        if compress:
            writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        writer.open()
    except Exception as err:
        raise BagError(f'cannot create bag {str(bag)!r}: {one_line(err)}') from err
    try:
        store = typestore()
        conns = [writer.add_connection(s.topic, s.msgtype, typestore=store) for s in streams]
        write = writer.write
        log_list, which_list, index_list = logs.tolist(), which.tolist(), index.tolist()
        for k in order:
            s = which_list[k]
            write(conns[s], log_list[k], streams[s].datas[index_list[k]])
        writer.close()
    except BaseException as err:
        with suppress(Exception):
            writer.abort()
        shutil.rmtree(bag, ignore_errors=True)
        if isinstance(err, Exception):
            raise BagError(f'cannot write bag {str(bag)!r}: {one_line(err)}') from err
        raise


def _at(log: int, raw: bytes) -> tuple[NDArray[np.int64], list[bytes]]:
    return np.array([log], np.int64), [raw]


def write_bag(
    path: str | os.PathLike[str],
    *,
    pose: PoseArrays,
    wrench: WrenchArrays,
    inertia: InertiaRecord | None = None,
    pose_topic: str = '/pose',
    wrench_topic: str = '/wrench',
    inertia_topic: str = '/ground_truth/inertia',
    storage: str = 'mcap',
    log_times: tuple[NDArray[np.int64], NDArray[np.int64]] | None = None,
) -> None:
    """Write a new rosbag2 directory (version 9) with pose, wrench and optional inertia.

    Each message is logged at its header stamp, or at log_times = (pose_log_ns,
    wrench_log_ns) when given (to model late arrival); messages are written in log-time
    order (stable: ties keep array order, pose before wrench). The inertia message is
    written once, first, at the earliest log time (its header keeps inertia.stamp).
    Every frame_id is that of its arrays. Same inputs give byte-identical files.
    """
    if not isinstance(pose, PoseArrays):
        raise BagError(f'expected pose as PoseArrays, got {type(pose).__name__}')
    if not isinstance(wrench, WrenchArrays):
        raise BagError(f'expected wrench as WrenchArrays, got {type(wrench).__name__}')
    if inertia is not None and not isinstance(inertia, InertiaRecord):
        raise BagError(f'expected inertia as InertiaRecord or None, got {type(inertia).__name__}')
    if storage not in _STORAGES:
        raise BagError(f'expected storage mcap or sqlite3, got {storage!r}')
    topics = [pose_topic, wrench_topic] + ([inertia_topic] if inertia is not None else [])
    if len(set(topics)) != len(topics):
        raise BagError(f'expected distinct topic names, got {topics}')
    bag = _new_bag(path, storage)
    if log_times is None:
        pose_log, wrench_log = pose.stamps, wrench.stamps
    else:
        if len(log_times) != 2:
            raise BagError(
                f'expected log_times as (pose_log_ns, wrench_log_ns), got {log_times!r}'
            )
        pose_log = as_stamps(log_times[0], 'pose log times', len(pose))
        wrench_log = as_stamps(log_times[1], 'wrench log times', len(wrench))
    all_log = np.concatenate([pose_log, wrench_log])
    if all_log.size and all_log.min() < 0:
        raise BagError(f'expected log times >= 0 ns, got {int(all_log.min())}')
    poses = _Packed(*encode_stamped(
        pose.stamps, np.hstack([pose.positions, pose.quaternions]), pose.frame_id, 'pose'
    ))  # fmt: skip
    wrenches = _Packed(*encode_stamped(
        wrench.stamps, np.hstack([wrench.forces, wrench.torques]), wrench.frame_id, 'wrench'
    ))  # fmt: skip
    streams = [
        _Stream(pose_topic, POSE_TYPE, pose_log, poses, 1),
        _Stream(wrench_topic, WRENCH_TYPE, wrench_log, wrenches, 2),
    ]
    if inertia is not None:
        raw = _inertia_cdr(inertia)
        log = int(all_log.min()) if all_log.size else inertia.stamp
        if not 0 <= log <= MAX_LOG_NS:
            raise BagError(f'expected an inertia log time >= 0 ns, got {log}')
        streams.append(_Stream(inertia_topic, INERTIA_TYPE, *_at(log, raw), 0))
    _write(bag, storage, streams)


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
    bag = _new_bag(path, storage)
    store = typestore()
    stamped = [wrench.stamps] + [s.stamps for s in (joint_states, tf) if s is not None]
    first = min((int(s.min()) for s in stamped if s.size), default=0)
    streams: list[_Stream] = []
    if robot_description is not None:
        raw = bytes(store.serialize_cdr(store.types[STRING_TYPE](data=robot_description),
                                        STRING_TYPE))  # fmt: skip
        streams.append(_Stream(ROBOT_DESCRIPTION, STRING_TYPE, *_at(first, raw), 0))
    if inertia is not None:
        streams.append(_Stream(inertia_topic, INERTIA_TYPE, *_at(first, _inertia_cdr(inertia)), 1))
    if tf_static is not None:
        static = list(_tf_messages(tf_static, one=True))
        logs = np.full(len(static), first, np.int64)
        streams.append(_Stream(TF_STATIC_TOPIC, TF_TYPE, logs, [raw for _, raw in static], 2))
    if tf is not None:
        dynamic = list(_tf_messages(tf))
        logs = np.array([log for log, _ in dynamic], np.int64)
        streams.append(_Stream(TF_TOPIC, TF_TYPE, logs, [raw for _, raw in dynamic], 4))
    if joint_states is not None:
        raws = _joint_state_cdr(joint_states, velocities, joint_states_frame)
        streams.append(_Stream(joint_states_topic, JOINT_STATE_TYPE, joint_states.stamps, raws, 3))
    wrenches = _Packed(*encode_stamped(
        wrench.stamps, np.hstack([wrench.forces, wrench.torques]), wrench.frame_id, 'wrench'
    ))  # fmt: skip
    streams.append(_Stream(wrench_topic, WRENCH_TYPE, wrench.stamps, wrenches, 5))
    _write(bag, storage, streams, compress=compress)


# ---------------------------------------------------------------------------- messages


def _header(stamp: int, frame_id: str) -> Any:
    types = typestore().types
    sec, nsec = divmod(int(stamp), NS)
    if not -(2**31) <= sec < 2**31:
        raise BagError(f'expected stamps within int32 seconds, got {stamp} ns')
    return types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec), frame_id=frame_id
    )


def _inertia_cdr(inertia: InertiaRecord) -> bytes:
    store = typestore()
    types = store.types
    if not -(2**31) <= inertia.stamp // NS < 2**31:
        raise BagError(f'expected an inertia stamp within int32 seconds, got {inertia.stamp}')
    c, i = inertia.com, inertia.inertia
    msg = types[INERTIA_TYPE](
        header=_header(inertia.stamp, inertia.frame_id),
        inertia=types['geometry_msgs/msg/Inertia'](
            m=inertia.mass,
            com=types['geometry_msgs/msg/Vector3'](x=c[0], y=c[1], z=c[2]),
            ixx=i[0, 0], ixy=i[0, 1], ixz=i[0, 2], iyy=i[1, 1], iyz=i[1, 2], izz=i[2, 2],
        ),
    )  # fmt: skip
    return bytes(store.serialize_cdr(msg, INERTIA_TYPE))


def _joint_state_cdr(
    states: JointStates, velocities: NDArray[np.float64] | None, frame_id: str
) -> list[bytes]:
    store = typestore()
    message = store.types[JOINT_STATE_TYPE]
    n = len(states)
    vel = np.zeros((n, 0)) if velocities is None else np.asarray(velocities, float)
    names = list(states.names)
    return [
        bytes(
            store.serialize_cdr(
                message(
                    header=_header(int(states.stamps[j]), frame_id),
                    name=names,
                    position=states.positions[j],
                    velocity=vel[j],
                    effort=np.zeros(0),
                ),
                JOINT_STATE_TYPE,
            )
        )  # fmt: skip
        for j in range(n)
    ]


def _tf_messages(tf: TfTransforms, *, one: bool = False) -> Iterator[tuple[int, bytes]]:
    """(stamp, TFMessage) per stamp, all transforms of that stamp in it, in stamp order (one:
    a single message of every transform, in their order, as /tf_static holds them)."""
    if not len(tf):
        return
    store = typestore()
    types = store.types
    poses = np.hstack([tf.translations, tf.rotations]).tolist()
    if one:
        groups = [list(range(len(tf)))]
    else:
        order = np.argsort(tf.stamps, kind='stable')
        stamps = tf.stamps[order]
        starts = np.flatnonzero(np.r_[True, stamps[1:] != stamps[:-1]])
        groups = [part.tolist() for part in np.split(order, starts[1:])]
    for rows in groups:
        transforms = []
        for i in rows:
            x, y, z, qx, qy, qz, qw = poses[i]
            transforms.append(types['geometry_msgs/msg/TransformStamped'](
                header=_header(int(tf.stamps[i]), tf.parents[i]),
                child_frame_id=tf.children[i],
                transform=types['geometry_msgs/msg/Transform'](
                    translation=types['geometry_msgs/msg/Vector3'](x=x, y=y, z=z),
                    rotation=types['geometry_msgs/msg/Quaternion'](x=qx, y=qy, z=qz, w=qw),
                ),
            ))  # fmt: skip
        msg = types[TF_TYPE](transforms=transforms)
        yield int(tf.stamps[rows[0]]), bytes(store.serialize_cdr(msg, TF_TYPE))
