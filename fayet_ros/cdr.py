"""Vectorised decoding of serialized stamped messages (numpy only, no ROS, no rosbags).

PoseStamped and WrenchStamped are a header and then a fixed number of float64. Serialized as
little-endian plain CDR (XCDR1, what rmw_fastrtps and rosbag2 write), their bytes are, from
the start of the buffer: 0 encapsulation ``00 01``, 2 options, 4 int32 ``stamp.sec``, 8 uint32
``stamp.nanosec``, 12 uint32 ``s = len(frame_id) + 1``, 16 ``frame_id`` and a NUL, padding to
8-byte alignment (counted after the 4-byte encapsulation), then the floats at
``4 + 8 ceil((12 + s) / 8)``. Messages of one length share one layout, so a whole group is
one 2-D byte array viewed as columns. Anything else (big-endian, other encodings, damaged
bytes) is left to the caller's deserializer: rosbags' in :mod:`fayet_ros.bag`, rclpy's in the
node.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ['decode_stamped', 'pose_floats', 'wrench_floats']

_NS = 1_000_000_000


def decode_stamped(
    raws: list[bytes], nfloat: int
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
    lengths = np.fromiter(map(len, raws), dtype=np.int64, count=n)
    # one length (one frame_id) is the common case; np.unique's first call costs 14 ms
    lo, hi = int(lengths.min()), int(lengths.max())
    unique = np.array([lo]) if lo == hi else np.unique(lengths)
    for length in unique.tolist():
        pad_end = length - 4 - 8 * nfloat  # end of header + padding, counted after 4 bytes
        if pad_end < 16 or pad_end % 8:
            continue
        if unique.size == 1:
            rows = np.arange(n)
            buf = np.frombuffer(b''.join(raws), np.uint8).reshape(n, length)
        else:
            rows = np.flatnonzero(lengths == length)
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
        stamps[idx] = sec * _NS + nsec
        values[idx] = np.ascontiguousarray(sel[:, 4 + pad_end :]).view('<f8')
        done[idx] = True
        if rows[0] == 0 and good[0]:
            try:
                first_frame_id = buf[0, 16 : 15 + strlen[0]].tobytes().decode('utf-8')
            except UnicodeDecodeError:
                done[0] = False  # let the deserializer judge it
    return stamps, values, done, first_frame_id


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
