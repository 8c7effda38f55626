"""The messages of a robot stack's bag: the wrench, ``sensor_msgs/JointState`` and
``tf2_msgs/TFMessage`` (``/tf``, ``/tf_static``) chunk by chunk, and the URDF on
``/robot_description`` (the text of its first message: it is latched). Read through the same
:class:`fayet_ros.bag.source.Source` as pose bags (indexed MCAP, rosbags, salvage); messages
that do not decode are left out and counted. Arrays: :mod:`fayet_ros.bag.arrays`; decoding:
:mod:`fayet_ros.bag.messages`."""

from __future__ import annotations

from collections.abc import Sequence
import os

from fayet_ros.bag import messages
from fayet_ros.bag.arrays import RobotChunk, TfTransforms
from fayet_ros.bag.damage import Read
from fayet_ros.bag.errors import BagError
from fayet_ros.bag.reader import ChunkIterator, bag_path, first_message
from fayet_ros.bag.source import Source

__all__ = ['iter_robot_chunks', 'read_string']

# the topic codes: 0 wrench, 1 joint states, 2 /tf, 3 /tf_static


def iter_robot_chunks(
    path: str | os.PathLike[str],
    *,
    wrench_topic: str,
    joint_states_topic: str | None = None,
    tf: bool = False,
    chunk_size: int = 20000,
) -> ChunkIterator[RobotChunk]:
    """Stream the wrench and the joint states (``joint_states_topic``) and/or /tf and
    /tf_static (``tf``) of a bag in log-time order, ``chunk_size`` messages at a time (memory
    O(chunk_size)). The bag and its topics are checked before the first chunk; the
    iterator's ``salvaged`` is None, or (damaged bag) the Salvage of the read so far."""
    src = Source(bag_path(path))
    try:
        code = _robot_topics(src, wrench_topic, joint_states_topic, tf)
    except BaseException:
        src.close()
        raise
    topic_of = dict(zip(code.values(), code, strict=True))

    def make(codes: list[int], datas: Sequence[bytes], read: Read) -> RobotChunk:
        return _robot_chunk(codes, datas, topic_of, read)

    return ChunkIterator(src, code, make, chunk_size)


def _robot_topics(
    src: Source, wrench_topic: str, joint_states_topic: str | None, tf: bool
) -> dict[str, int]:
    """The topics to read (topic -> the code of its kind), checked against the bag."""
    src.check(wrench_topic, messages.WRENCH_TYPE)
    wanted = [(wrench_topic, 0)]
    if joint_states_topic is not None:
        src.check(joint_states_topic, messages.JOINT_STATE_TYPE)
        wanted.append((joint_states_topic, 1))
    if tf:
        if not src.has(messages.TF_TOPIC) and not src.has(messages.TF_STATIC_TOPIC):
            raise BagError(f'no /tf or /tf_static topic in bag {str(src.bag)!r}')
        for topic, kind in ((messages.TF_TOPIC, 2), (messages.TF_STATIC_TOPIC, 3)):
            if src.has(topic):
                src.check(topic, messages.TF_TYPE)
                wanted.append((topic, kind))
    code = dict(wanted)
    if len(code) != len(wanted):
        raise BagError(f'expected different topics, got {sorted(t for t, _ in wanted)}')
    return code


def _robot_chunk(
    codes: list[int], datas: Sequence[bytes], topic_of: dict[int, str], read: Read
) -> RobotChunk:
    raws: dict[int, list[bytes]] = {k: [] for k in topic_of}
    for c, d in zip(codes, datas, strict=True):
        raws[c].append(d)
    # a message that does not decode is damage: left out and reported, not the end of the read
    wrench, bad, why = messages.decode_wrenches(raws[0], topic_of[0])
    if bad:
        read.left_out(bad, why)
    js, js_frame = messages.decode_joint_states(
        raws.get(1, [])
    )  # its own count: joint_state_undecodable
    tfs = []
    for kind in (2, 3):
        if kind not in raws:
            tfs.append(TfTransforms.empty())
            continue
        transforms, bad, why = messages.decode_tf(raws[kind], topic_of[kind])
        if bad:
            read.left_out(bad, why)
        tfs.append(transforms)
    frames = {'wrench': wrench.frame_id} if len(wrench) else {}
    if js_frame is not None:
        frames['joint_states'] = js_frame
    return RobotChunk(wrench=wrench, joint_states=js, tf=tfs[0], tf_static=tfs[1], frames=frames)


def read_string(
    path: str | os.PathLike[str], topic: str = messages.ROBOT_DESCRIPTION
) -> str | None:
    """The text of the first std_msgs/String on ``topic`` (None when the bag has no such
    topic or no message on it)."""
    src = Source(bag_path(path))
    try:
        raw = first_message(src, topic, messages.STRING_TYPE)
        if raw is None:
            return None
        return messages.decode_string(raw, topic, lenient=src.reader is None)
    finally:
        src.close()
