"""The inputs of ``fayet_node``: the serialized messages of a subscription taken in bulk
(:class:`Inbox`), and decoded many at once with numpy (:mod:`fayet_ros.bag.cdr`; rclpy's
deserializer for what numpy does not decode).

rclpy's executor rebuilds its wait set for every wake-up, and a callback per message does not
keep up with kHz inputs. So the input subscriptions are in a :class:`PolledGroup`, which the
executor never waits on nor dispatches: a timer of the node takes everything queued on them
(:meth:`Inbox.drain`; the subscription's ``queue_depth`` holds what comes in between).
"""

from __future__ import annotations

from collections.abc import Callable
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rclpy.callback_groups import CallbackGroup
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from fayet_ros.bag import cdr
from fayet_ros.core.stamps import NS

__all__ = ['Inbox', 'PolledGroup', 'decode_stamped', 'decode_joint_states']


def decode_stamped(
    raws: list[bytes],
    nfloat: int,
    msg_type: type,
    values_of: Callable[[Any], list[float]],
) -> tuple[NDArray[np.int64], NDArray[np.float64], int]:
    """Header stamps and float64 body of serialized stamped messages, many at once.

    Little-endian XCDR1 (what rmw_fastrtps sends) is decoded with numpy
    (:func:`fayet_ros.bag.cdr.decode_stamped`); any other message is deserialized by rclpy.
    Returns stamps (n,) int ns, values (n, nfloat) and the number of messages that could not
    be decoded (left out).
    """
    n = len(raws)
    stamps, values, done, _ = cdr.decode_stamped(raws, nfloat)
    if n == 0:
        return stamps, values, 0
    for i in np.flatnonzero(~done).tolist():
        try:
            msg = deserialize_message(raws[i], msg_type)
            stamps[i] = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
            values[i] = values_of(msg)
            done[i] = True
        except Exception:  # noqa: BLE001 - any failure means: not a message of this type
            pass
    undecodable = int(n - done.sum())
    if undecodable:
        stamps, values = stamps[done], values[done]
    return stamps, values, undecodable


class Inbox:
    """Serialized messages of one input topic, taken from the subscription in bulk."""

    def __init__(
        self, kind: str, nfloat: int, msg_type: type, values_of: Callable, limit: int
    ) -> None:
        self.kind = kind  # 'pose', 'wrench' or 'joint_state': prefix of the rejection causes
        self.nfloat = nfloat
        self.msg_type = msg_type
        self.values_of = values_of
        self.limit = limit  # bytes: a larger message is dropped undecoded
        self.raws: list[bytes] = []
        self.too_large = 0  # dropped, not yet counted by the pipeline
        self.received = 0  # messages taken since the node started
        self.subscription: Any = None
        self.last = time.monotonic()  # when a message last came (wall clock)

    @property
    def silence(self) -> tuple[str, str, float]:
        """(topic, message type, seconds since its last message)."""
        kind = f'{self.msg_type.__module__.split(".")[0]}/{self.msg_type.__name__}'
        return self.subscription.topic_name, kind, time.monotonic() - self.last

    def drain(self, limit: int) -> int:
        """Store every message already queued on the subscription (at most ``limit``); how
        many were taken."""
        taken: list[bytes] = []
        append, msg_type = taken.append, self.msg_type
        handle = self.subscription.handle
        with handle:
            take = handle.take_message
            for _ in range(limit):
                message = take(msg_type, True)
                if message is None:
                    break
                append(message[0])
        count = len(taken)
        if not count:
            return 0
        if max(map(len, taken)) > self.limit:
            kept = [raw for raw in taken if len(raw) <= self.limit]
            self.too_large += count - len(kept)
            taken = kept
        self.raws.extend(taken)
        self.received += count
        self.last = time.monotonic()
        return count

    def decode(self) -> tuple[NDArray[np.int64], NDArray[np.float64], int]:
        """Arrays of the stored messages (emptied), and how many did not decode."""
        raws, self.raws = self.raws, []
        return decode_stamped(raws, self.nfloat, self.msg_type, self.values_of)

    def decode_wrenches(self) -> tuple[NDArray[np.int64], NDArray[np.float64], int, str | None]:
        """As :meth:`decode`, and the first message's header.frame_id (None if none)."""
        frame_id = None
        if self.raws:
            _, _, done, frame_id = cdr.decode_stamped(self.raws[:1], self.nfloat)
            if not done[0]:
                try:
                    frame_id = deserialize_message(self.raws[0], self.msg_type).header.frame_id
                except Exception:  # noqa: BLE001 - undecodable: counted by decode()
                    frame_id = None
        return (*self.decode(), frame_id)


def decode_joint_states(
    raws: list[bytes],
) -> tuple[NDArray[np.int64], list[cdr.JointStateGroup], int]:
    """Header stamps and positions of serialized JointStates (numpy, by layout:
    :func:`fayet_ros.bag.cdr.decode_joint_states`; rclpy's deserializer for the rest), and the
    number that could not be used (not a JointState, or fewer positions than names)."""
    stamps, groups, failed, _ = cdr.decode_joint_states(raws)
    if not failed.size:
        return stamps, groups, 0
    bad: list[int] = []
    extra: dict[tuple[str, ...], list[tuple[int, list[float]]]] = {}
    for i in failed.tolist():
        try:
            msg = deserialize_message(raws[i], JointState)
        except Exception:  # noqa: BLE001 - not a JointState
            bad.append(i)
            continue
        if len(msg.position) != len(msg.name):
            bad.append(i)
            continue
        stamps[i] = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
        extra.setdefault(tuple(msg.name), []).append((i, list(msg.position)))
    for names, rows in extra.items():
        positions = np.array([p for _, p in rows], np.float64).reshape(len(rows), len(names))
        groups.append(cdr.JointStateGroup(np.array([r for r, _ in rows], np.intp), names,
                                          positions))  # fmt: skip
    if bad:
        keep = np.ones(len(raws), bool)
        keep[bad] = False
        index = np.cumsum(keep) - 1
        stamps = stamps[keep]
        groups = [cdr.JointStateGroup(index[g.rows], g.names, g.positions) for g in groups]
    return stamps, groups, len(bad)


class PolledGroup(CallbackGroup):
    """A callback group whose entities the executor never waits on nor runs: subscriptions
    taken by the node itself (:meth:`Inbox.drain`), so that a message does not wake it."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        pass
