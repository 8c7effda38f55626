"""The messages a bag holds here, serialized bytes to arrays: their type names and topics, the
Jazzy typestore (built only when a message needs it), and the decoding of each kind.

Stamped messages and joint states are decoded with numpy (:mod:`fayet_ros.bag.cdr`); a
message that does not fit its layout goes through ``typestore.deserialize_cdr``, and one that
is no valid message of its type either is left out and counted (``bad``, with the first one's
error in ``why``), as a damaged recording needs; TF messages and strings are deserialized one
by one.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fayet_ros.bag import cdr
from fayet_ros.bag.arrays import (
    InertiaRecord,
    JointStateMessages,
    PoseArrays,
    TfTransforms,
    WrenchArrays,
)
from fayet_ros.bag.errors import BagError
from fayet_ros.core.stamps import NS
from fayet_ros.errors import one_line

__all__ = [
    'INERTIA_TYPE',
    'JOINT_STATE_TYPE',
    'MAX_LOG_NS',
    'POSE_TYPE',
    'ROBOT_DESCRIPTION',
    'STRING_TYPE',
    'TF_STATIC_TOPIC',
    'TF_TOPIC',
    'TF_TYPE',
    'WRENCH_TYPE',
    'decode_inertia',
    'decode_joint_states',
    'decode_poses',
    'decode_stamped',
    'decode_string',
    'decode_tf',
    'decode_wrenches',
    'typestore',
]

POSE_TYPE = 'geometry_msgs/msg/PoseStamped'
WRENCH_TYPE = 'geometry_msgs/msg/WrenchStamped'
INERTIA_TYPE = 'geometry_msgs/msg/InertiaStamped'
JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
TF_TYPE = 'tf2_msgs/msg/TFMessage'
STRING_TYPE = 'std_msgs/msg/String'
ROBOT_DESCRIPTION = '/robot_description'
TF_TOPIC = '/tf'
TF_STATIC_TOPIC = '/tf_static'

#: the latest log time a bag can hold [ns] (rosbag2's int64)
MAX_LOG_NS = 2**63 - 1

# (stamps (n,) ns, values (n, k), the first frame_id, messages left out, why)
Decoded = tuple[NDArray[np.int64], NDArray[np.float64], str, int, str]


@lru_cache(maxsize=1)
def typestore() -> Any:
    """The Jazzy typestore, built on first use (slow to build): the vectorised decoders need
    it only for messages that do not fit their layout."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _invalid(topic: str, msgtype: str, err: BaseException) -> str:
    return f'a message on topic {topic!r} is not a valid {msgtype}: {one_line(err)}'


def decode_stamped(
    raws: Sequence[bytes],
    nfloat: int,
    msgtype: str,
    floats_of: Callable[[Any], list[float]],
    topic: str,
    lenient: bool = False,
) -> Decoded:
    """Stamped messages whose body is nfloat float64 after the header: stamps, values, the
    first frame_id, and the number of messages left out with the first one's error. A
    message that is not a valid msgtype is a BagError, unless lenient (then left out)."""
    stamps, values, fast, first_frame_id = cdr.decode_stamped(raws, nfloat)
    if not raws:
        return stamps, values, '', 0, ''
    slow = np.flatnonzero(~fast).tolist()
    if first_frame_id is None and (not slow or slow[0] != 0):
        slow.insert(0, 0)
    bad: list[int] = []
    why = ''
    for i in slow:
        try:
            msg = typestore().deserialize_cdr(raws[i], msgtype)
            stamp = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
            floats = floats_of(msg)
            frame_id = msg.header.frame_id
        except Exception as err:
            if not lenient:
                raise BagError(_invalid(topic, msgtype, err)) from err
            bad.append(i)
            why = why or _invalid(topic, msgtype, err)
            continue
        stamps[i] = stamp
        values[i] = floats
        if i == 0:
            first_frame_id = frame_id
    if bad:
        keep = np.ones(len(raws), bool)
        keep[bad] = False
        stamps, values = stamps[keep], values[keep]
        if bad[0] == 0 and stamps.size:  # the first message left out: the next one's frame
            first = raws[int(np.flatnonzero(keep)[0])]
            first_frame_id = typestore().deserialize_cdr(first, msgtype).header.frame_id
    return stamps, values, first_frame_id or '', len(bad), why


def decode_poses(raws: Sequence[bytes], topic: str) -> tuple[PoseArrays, int, str]:
    """PoseStamped messages; those that do not decode left out (their number, why)."""
    stamps, values, frame_id, bad, why = decode_stamped(
        raws, 7, POSE_TYPE, cdr.pose_floats, topic, lenient=True
    )
    return PoseArrays(stamps, values[:, :3], values[:, 3:], frame_id), bad, why


def decode_wrenches(raws: Sequence[bytes], topic: str) -> tuple[WrenchArrays, int, str]:
    """WrenchStamped messages; those that do not decode left out (their number, why)."""
    stamps, values, frame_id, bad, why = decode_stamped(
        raws, 6, WRENCH_TYPE, cdr.wrench_floats, topic, lenient=True
    )
    return WrenchArrays(stamps, values[:, :3], values[:, 3:], frame_id), bad, why


def decode_inertia(raw: bytes, topic: str, *, lenient: bool) -> InertiaRecord | None:
    """One InertiaStamped message (lenient: None if it does not decode, else a BagError)."""
    stamps, values, frame_id, bad, _ = decode_stamped(
        [raw], 10, INERTIA_TYPE, cdr.inertia_floats, topic, lenient=lenient
    )
    if bad:
        return None
    m, cx, cy, cz, ixx, ixy, ixz, iyy, iyz, izz = values[0].tolist()
    return InertiaRecord(
        stamp=int(stamps[0]),
        frame_id=frame_id,
        mass=m,
        com=np.array([cx, cy, cz]),
        inertia=np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]),
    )


def decode_joint_states(raws: list[bytes]) -> tuple[JointStateMessages, str | None]:
    """JointState messages in groups of one name list, and the first one's frame_id; those
    that are no JointState, or have fewer positions than names, left out and counted."""
    stamps, groups, failed, frame_id = cdr.decode_joint_states(raws)
    bad: list[int] = []
    extra: dict[tuple[str, ...], list[tuple[int, list[float]]]] = {}
    for i in failed.tolist():
        try:
            msg = typestore().deserialize_cdr(raws[i], JOINT_STATE_TYPE)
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


def decode_tf(raws: list[bytes], topic: str) -> tuple[TfTransforms, int, str]:
    """The transforms of TFMessages, one row each (frame names without a leading '/');
    messages that do not decode left out (their number, why)."""
    store = typestore()
    stamps: list[int] = []
    parents: list[str] = []
    children: list[str] = []
    values: list[list[float]] = []
    bad, why = 0, ''
    for raw in raws:
        try:
            msg = store.deserialize_cdr(raw, TF_TYPE)
        except Exception as err:
            bad += 1
            why = why or _invalid(topic, TF_TYPE, err)
            continue
        for tr in msg.transforms:
            stamps.append(tr.header.stamp.sec * NS + tr.header.stamp.nanosec)
            parents.append(tr.header.frame_id.lstrip('/'))
            children.append(tr.child_frame_id.lstrip('/'))
            t, r = tr.transform.translation, tr.transform.rotation
            values.append([t.x, t.y, t.z, r.x, r.y, r.z, r.w])
    v = np.array(values, np.float64).reshape(-1, 7)
    tf = TfTransforms(np.array(stamps, np.int64), parents, children, v[:, :3], v[:, 3:])
    return tf, bad, why


def decode_string(raw: bytes, topic: str, *, lenient: bool) -> str | None:
    """The text of a std_msgs/String (lenient: None if it does not decode, else a
    BagError)."""
    try:
        return str(typestore().deserialize_cdr(raw, STRING_TYPE).data)
    except Exception as err:
        if lenient:
            return None
        raise BagError(
            f'the message on {topic!r} is not a valid {STRING_TYPE}: {one_line(err)}'
        ) from err
