"""Vectorised CDR of serialized messages (numpy only, no ROS, no rosbags): stamped messages
decoded and encoded, JointStates decoded.

PoseStamped, WrenchStamped and InertiaStamped are a header and then a fixed number of
float64. Serialized as little-endian plain CDR (XCDR1, what rmw_fastrtps and rosbag2 write),
their bytes are, from the start of the buffer::

    0   encapsulation header 00 01 00 00 (CDR_LE)
    4   int32 stamp.sec          8   uint32 stamp.nanosec
    12  uint32 s = len(frame_id) + 1     16  frame_id bytes, NUL
    4 + p  float64 fields, p = 8 * ceil((12 + s) / 8) (alignment counts after the header)

so messages of one byte length L share p = L - 4 - 8 k (k float64 fields): a whole group is
one (m, L) uint8 array whose columns are viewed as the fields. Anything else (big-endian,
other encodings, damaged bytes) is left to the caller's deserializer: rosbags' in
:mod:`fayet_ros.bag.messages`, rclpy's in the node.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from fayet_ros.bag.errors import BagError
from fayet_ros.bag.packed import Packed, lengths_of
from fayet_ros.core.stamps import NS

__all__ = [
    'decode_stamped',
    'encode_stamped',
    'inertia_floats',
    'pose_floats',
    'wrench_floats',
    'JointStateLayout',
    'joint_state_layout',
    'JointStateGroup',
    'decode_joint_states',
]


def decode_stamped(
    raws: Sequence[bytes], nfloat: int
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.bool_], str | None]:
    """Stamps (n,) [ns], values (n, nfloat), which messages were decoded (n,), and the first
    message's frame_id (None if it was not decoded). Undecoded rows are left zero."""
    n = len(raws)
    stamps = np.zeros(n, np.int64)
    values = np.zeros((n, nfloat))
    done = np.zeros(n, bool)
    first_frame_id: str | None = None
    if n == 0:
        return stamps, values, done, first_frame_id
    lengths = lengths_of(raws)
    # one length (one frame_id) is the common case, and np.unique is slow to start
    lo, hi = int(lengths.min()), int(lengths.max())
    unique = np.array([lo]) if lo == hi else np.unique(lengths)
    for length in unique.tolist():
        pad_end = length - 4 - 8 * nfloat  # end of header + padding, counted after 4 bytes
        if pad_end < 16 or pad_end % 8:
            continue
        rows = np.arange(n) if unique.size == 1 else np.flatnonzero(lengths == length)
        if isinstance(raws, Packed):
            buf = raws.rows(rows, length)
        elif unique.size == 1:
            buf = np.frombuffer(b''.join(raws), np.uint8).reshape(n, length)
        else:
            buf = np.frombuffer(b''.join([raws[i] for i in rows.tolist()]), np.uint8)
            buf = buf.reshape(rows.size, length)
        strlen = np.ascontiguousarray(buf[:, 12:16]).view('<u4')[:, 0].astype(np.int64)
        good = (buf[:, 0] == 0) & (buf[:, 1] == 1) & (strlen >= 1)
        good &= (12 + strlen + 7) // 8 * 8 == pad_end  # the string ends where floats start
        good &= buf[np.arange(rows.size), 15 + np.clip(strlen, 1, pad_end - 12)] == 0
        if not good.any():
            continue
        sel = buf if good.all() else buf[good]
        sec = np.ascontiguousarray(sel[:, 4:8]).view('<i4')[:, 0].astype(np.int64)
        nsec = np.ascontiguousarray(sel[:, 8:12]).view('<u4')[:, 0].astype(np.int64)
        idx = rows[good]
        stamps[idx] = sec * NS + nsec
        values[idx] = np.ascontiguousarray(sel[:, 4 + pad_end :]).view('<f8')
        done[idx] = True
        if rows[0] == 0 and good[0]:
            try:
                first_frame_id = buf[0, 16 : 15 + strlen[0]].tobytes().decode('utf-8')
            except UnicodeDecodeError:
                done[0] = False  # let the deserializer judge it
    return stamps, values, done, first_frame_id


def encode_stamped(
    stamps: NDArray[np.int64], values: NDArray[np.float64], frame_id: str, what: str
) -> tuple[bytes, int]:
    """Stamped messages (header + float64 body) serialized as CDR_LE, all of one length: the
    messages concatenated, and the length of one."""
    n, nfloat = values.shape
    fid = frame_id.encode('utf-8') + b'\x00'
    pad_end = (12 + len(fid) + 7) // 8 * 8
    length = 4 + pad_end + 8 * nfloat
    sec, nsec = np.divmod(stamps, NS)
    if n and (sec.min() < -(2**31) or sec.max() >= 2**31):
        raise BagError(
            f'expected {what} stamps within the int32 seconds of builtin_interfaces/Time, '
            f'got {int(stamps.min())} .. {int(stamps.max())} ns'
        )
    buf = np.zeros((n, length), np.uint8)
    buf[:, 1] = 1  # CDR_LE encapsulation 00 01 00 00
    buf[:, 4:8] = sec.astype('<i4').view(np.uint8).reshape(n, 4)
    buf[:, 8:12] = nsec.astype('<u4').view(np.uint8).reshape(n, 4)
    buf[:, 12:16] = np.frombuffer(np.array(len(fid), '<u4').tobytes(), np.uint8)
    buf[:, 16 : 16 + len(fid)] = np.frombuffer(fid, np.uint8)
    buf[:, 4 + pad_end :] = values.astype('<f8').view(np.uint8).reshape(n, 8 * nfloat)
    return buf.tobytes(), length


# The float fields of a deserialized message, in the order of the serialized body: the
# fallback for what decode_stamped leaves undecoded (any message class with these fields:
# rosbags' or rclpy's).
def pose_floats(msg: Any) -> list[float]:
    """PoseStamped: position x, y, z, orientation x, y, z, w."""
    p, q = msg.pose.position, msg.pose.orientation
    return [p.x, p.y, p.z, q.x, q.y, q.z, q.w]


def wrench_floats(msg: Any) -> list[float]:
    """WrenchStamped: force x, y, z, torque x, y, z."""
    f, t = msg.wrench.force, msg.wrench.torque
    return [f.x, f.y, f.z, t.x, t.y, t.z]


def inertia_floats(msg: Any) -> list[float]:
    """InertiaStamped: m, com x, y, z, ixx, ixy, ixz, iyy, iyz, izz."""
    m = msg.inertia
    return [m.m, m.com.x, m.com.y, m.com.z, m.ixx, m.ixy, m.ixz, m.iyy, m.iyz, m.izz]


# ---------------------------------------------------------------------- sensor_msgs/JointState
# After the header (stamp, frame_id) a JointState is four sequences: string[] name, float64[]
# position, velocity, effort. Each sequence is a uint32 count (4-byte aligned), a string is a
# uint32 length (with the NUL) and its bytes, float64 data are 8-byte aligned; alignment is
# counted after the 4-byte encapsulation header. Messages of one publisher have the same
# names, so the same bytes up to the positions: a group of equal length whose bytes from the
# frame_id to the positions equal those of its first message shares its layout.


class JointStateLayout(NamedTuple):
    """Where the positions of a little-endian XCDR1 JointState are: ``names``, ``frame_id``,
    the byte ``offset`` of position[0] from the start of the buffer, their number ``size``."""

    names: tuple[str, ...]
    frame_id: str
    offset: int
    size: int


def _align(offset: int, size: int) -> int:
    # alignment counts from the end of the 4-byte encapsulation header
    return 4 + (offset - 4 + size - 1) // size * size


def joint_state_layout(raw: bytes) -> JointStateLayout | None:
    """The layout of one serialized JointState; None if it is not little-endian XCDR1 or its
    lengths do not fit the buffer's."""
    n = len(raw)
    if n < 20 or raw[0] != 0 or raw[1] != 1:
        return None
    view = memoryview(raw)

    def u32(at: int) -> int | None:
        return int.from_bytes(view[at : at + 4], 'little') if at + 4 <= n else None

    def string(at: int) -> tuple[str, int] | None:
        length = u32(at)
        if length is None or length < 1 or at + 4 + length > n or raw[at + 3 + length] != 0:
            return None
        try:
            return bytes(view[at + 4 : at + 3 + length]).decode('utf-8'), at + 4 + length
        except UnicodeDecodeError:
            return None

    got = string(12)
    if got is None:
        return None
    frame_id, at = got
    at = _align(at, 4)
    count = u32(at)
    if count is None or count > n:
        return None
    at += 4
    names = []
    for _ in range(count):
        got = string(_align(at, 4))
        if got is None:
            return None
        names.append(got[0])
        at = got[1]
    at = _align(at, 4)
    positions = u32(at)
    if positions is None:
        return None
    offset = _align(at + 4, 8) if positions else at + 4
    at = offset + 8 * positions
    for _ in ('velocity', 'effort'):  # the rest must fit too: a truncated message is refused
        at = _align(at, 4)
        size = u32(at)
        if size is None:
            return None
        at = (_align(at + 4, 8) if size else at + 4) + 8 * size
    if not at <= n < at + 8:  # (the transport may pad the end)
        return None
    return JointStateLayout(tuple(names), frame_id, offset, positions)


# Layouts seen, by message length: (bytes from the frame_id to the positions, layout). A
# publisher's messages all match one: the layout is walked once, not for every batch.
_LAYOUTS: dict[int, list[tuple[bytes, JointStateLayout]]] = {}
_MAX_LAYOUTS = 256


def _cached_layout(raw: bytes) -> JointStateLayout | None:
    for prefix, known in _LAYOUTS.get(len(raw), []):
        if raw[12 : known.offset] == prefix and raw[:2] == b'\x00\x01':
            return known
    layout = joint_state_layout(raw)
    if layout is not None:
        if sum(map(len, _LAYOUTS.values())) >= _MAX_LAYOUTS:
            _LAYOUTS.clear()
        _LAYOUTS.setdefault(len(raw), []).append((bytes(raw[12 : layout.offset]), layout))
    return layout


class JointStateGroup(NamedTuple):
    """Messages of one layout: their indices in the input ``rows`` (n,), ``names`` (k,) and
    ``positions`` (n, k)."""

    rows: NDArray[np.intp]
    names: tuple[str, ...]
    positions: NDArray[np.float64]


def decode_joint_states(
    raws: list[bytes],
) -> tuple[NDArray[np.int64], list[JointStateGroup], NDArray[np.intp], str | None]:
    """Header stamps (n,) [ns] of serialized JointStates, their positions in groups of one
    layout, the indices of the messages not decoded (not little-endian XCDR1, damaged, or with
    fewer positions than names: left to the caller's deserializer) and the first decoded
    message's frame_id."""
    n = len(raws)
    stamps = np.zeros(n, np.int64)
    groups: list[JointStateGroup] = []
    failed: list[int] = []
    frame_id: str | None = None
    first_row = n
    if n == 0:
        return stamps, groups, np.zeros(0, np.intp), frame_id
    lengths = np.fromiter(map(len, raws), dtype=np.int64, count=n)
    order = np.argsort(lengths, kind='stable')
    bounds = np.flatnonzero(np.diff(lengths[order])) + 1
    for rows in np.split(order, bounds):
        length = int(lengths[rows[0]])
        buf = np.frombuffer(b''.join([raws[i] for i in rows.tolist()]), np.uint8)
        buf = buf.reshape(rows.size, length)
        todo = np.ones(rows.size, bool)
        while todo.any():
            first = int(np.flatnonzero(todo)[0])
            layout = _cached_layout(raws[int(rows[first])])
            if layout is None or layout.size != len(layout.names):
                todo[first] = False
                failed.append(int(rows[first]))
                continue
            same = todo & np.all(buf[:, 12 : layout.offset] == buf[first, 12 : layout.offset], 1)
            sel = buf[same]
            sec = np.ascontiguousarray(sel[:, 4:8]).view('<i4')[:, 0].astype(np.int64)
            nsec = np.ascontiguousarray(sel[:, 8:12]).view('<u4')[:, 0].astype(np.int64)
            idx = rows[same]
            stamps[idx] = sec * NS + nsec
            end = layout.offset + 8 * layout.size
            values = np.ascontiguousarray(sel[:, layout.offset : end]).view('<f8')
            groups.append(JointStateGroup(idx, layout.names, values.reshape(idx.size, -1)))
            if int(idx[0]) < first_row:
                first_row, frame_id = int(idx[0]), layout.frame_id
            todo &= ~same
    return stamps, groups, np.array(sorted(failed), np.intp), frame_id
