"""The messages of a robot stack's bag read with rosbags' public ``Reader.messages``: the
wrench, ``sensor_msgs/JointState`` and ``tf2_msgs/TFMessage`` (``/tf``, ``/tf_static``) chunk
by chunk, and the URDF on ``/robot_description`` (the text of its first message: it is
latched). Arrays: :mod:`fayet_ros.bag.arrays`; decoding: :mod:`fayet_ros.bag.messages`."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import suppress
from itertools import islice
import os
from pathlib import Path
from typing import Any

from rosbags.rosbag2 import Reader

from fayet_ros.bag.arrays import RobotChunk, TfTransforms
from fayet_ros.bag.errors import BagError
from fayet_ros.bag.messages import (
    JOINT_STATE_TYPE,
    ROBOT_DESCRIPTION,
    STRING_TYPE,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    TF_TYPE,
    WRENCH_TYPE,
    decode_joint_states,
    decode_string,
    decode_tf,
    decode_wrenches,
)
from fayet_ros.bag.reader import list_topics
from fayet_ros.errors import one_line

__all__ = ['iter_robot_chunks', 'read_string']


def _check_topic(topics: dict[str, str], topic: str, msgtype: str, path: Path) -> None:
    if topic not in topics:
        have = ', '.join(f'{k} ({v})' for k, v in sorted(topics.items())) or 'none'
        raise BagError(f'no topic {topic!r} in bag {str(path)!r}; topics in the bag: {have}')
    if topics[topic] != msgtype:
        raise BagError(f'topic {topic!r} in bag {str(path)!r}: expected {msgtype}, got '
                       f'{topics[topic]}')  # fmt: skip


def _strict(decoded: tuple[Any, int, str]) -> Any:
    arrays, bad, why = decoded
    if bad:
        raise BagError(why)
    return arrays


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
            js, js_frame = decode_joint_states(raws.get('joint_states', []))
            wrench = _strict(decode_wrenches(raws['wrench'], topic_of['wrench']))
            frames = {'wrench': wrench.frame_id} if len(wrench) else {}
            if js_frame is not None:
                frames['joint_states'] = js_frame
            yield RobotChunk(
                wrench=wrench,
                joint_states=js,
                tf=(
                    _strict(decode_tf(raws['tf'], TF_TOPIC))
                    if 'tf' in raws
                    else TfTransforms.empty()
                ),
                tf_static=(
                    _strict(decode_tf(raws['tf_static'], TF_STATIC_TOPIC))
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
            return decode_string(bytes(data), topic, lenient=False)
        return None
    except BagError:
        raise
    except Exception as err:
        raise BagError(f'cannot read bag {str(bag)!r}: {one_line(err)}') from err
    finally:
        with suppress(Exception):
            reader.close()
