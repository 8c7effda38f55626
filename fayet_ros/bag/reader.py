"""rosbag2 read and write with numpy arrays in and out (rosbags only, no rclpy).

Arrays (n messages of one topic, in bag order = log-time order):

- ``PoseArrays`` (``geometry_msgs/msg/PoseStamped``; pose of the body frame B in the frame
  ``frame_id``, normally the world W):
  ``stamps`` (n,) int64, header stamp in ns since the epoch (sec * 10**9 + nanosec);
  ``positions`` (n, 3) float64, T = position of A (origin of B) in W, m;
  ``quaternions`` (n, 4) float64, R (B to W) as x, y, z, w (scalar last, as in the message);
  ``frame_id`` str, header.frame_id of the first message ('' when there is none).
- ``WrenchArrays`` (``geometry_msgs/msg/WrenchStamped``; expressed in ``frame_id``):
  ``stamps`` (n,) int64 ns; ``forces`` (n, 3) float64, N; ``torques`` (n, 3) float64, N m.
- ``InertiaRecord`` (``geometry_msgs/msg/InertiaStamped``): ``stamp`` int ns, ``frame_id``,
  ``mass`` kg, ``com`` (3,) m, ``inertia`` (3, 3) kg m^2, the symmetric tensor
  [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]] with the message's ixx..izz
  (URDF convention, ixy = -integral of x y dm); written from its upper triangle.

Reading decodes the raw CDR bytes of many messages at once with numpy instead of one
``deserialize_cdr`` call per message. For a stamped message the XCDR1 little-endian layout
is fixed once the frame_id length is known (offsets from the start of the buffer)::

    0   encapsulation header 00 01 00 00 (CDR_LE)
    4   int32 stamp.sec          8   uint32 stamp.nanosec
    12  uint32 s = len(frame_id) + 1     16  frame_id bytes, NUL
    4 + p  float64 fields, p = 8 * ceil((12 + s) / 8) (alignment counts after the header)

so messages with the same byte length L share p = L - 4 - 8 k (k float64 fields) and are
stacked into an (m, L) uint8 array whose columns are viewed as the fields. A message that
does not fit (big-endian, XCDR2, length or string length inconsistent) goes through
``typestore.deserialize_cdr`` instead. Writing uses the same layout, vectorised.

Read paths (chosen in :mod:`fayet_ros.bag.source`): an indexed MCAP file is read by
:mod:`fayet_ros.bag.mcap_index` (chunk by chunk with numpy, through rosbags' internals; the only
module that uses them), everything else through rosbags' public ``Reader.messages``. Both
give the same messages in the same order (log time, then file order). When the fast path
does not apply, or finds rosbags' internals changed in the middle of a read, reading goes
on through ``Reader.messages`` after the last message delivered: a rosbags upgrade costs
speed, not correctness. ``iter_chunks(...).paths`` names
the paths a read took ('indexed', 'rosbags', 'salvage').

Damaged recordings (a recorder that died: an MCAP file without summary and index, garbage in
a chunk, bad SQLite pages, no metadata.yaml). Where rosbags cannot open the storage, or a
read meets damage (then from the last message delivered on), the storage files are read
record by record by :mod:`fayet_ros.bag.salvage`, which skips what is unreadable; topics and
types then come from the storage's own Schema / Channel records (or topics table), not
from metadata.yaml, and counts are of the messages that can be read. A message that does
not decode as its type is left out too (a read where none decodes is a BagError). Every
reader works on such a bag and says what it met:

- ``Bag.salvaged``: None for an intact bag; else a frozen :class:`Salvage`
  ``(reason: str, messages: int, bytes_skipped: int, chunks_lost: int)`` of the latest
  ``Bag.iter_chunks`` read (final once its chunks have been read; before any, of the pass
  that ``Bag.topics`` made over a bag rosbags could not open). ``messages`` counts the
  messages that read delivered.
- ``iter_chunks(...).salvaged`` and ``iter_raw(...).salvaged``: the same for one read.
- ``salvage_report(path)``: the Salvage of a read of every message (one full pass), or None.

For a CLI: ``warning: `` and ``s.warning()`` (``bag damaged (reason): read N messages,
skipped B bytes, C chunks lost``) and JSON ``"salvaged": dataclasses.asdict(s)``. Damage is
never an empty read: a damaged bag where nothing can be read is a BagError.

Errors of this layer are ``BagError`` (one line); no rosbags, mcap or SQLite exception
leaves ``list_topics``, ``iter_chunks``, ``read_inertia``, ``time_range``, ``iter_raw``,
``salvage_report`` or ``write_bag``.
"""

from __future__ import annotations

from collections.abc import Generator, Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from functools import lru_cache
from itertools import compress
import os
from pathlib import Path
import shutil
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray
from rosbags.rosbag2 import StoragePlugin, Writer

from fayet_ros.bag.cdr import decode_stamped, pose_floats, wrench_floats
from fayet_ros.bag.damage import Salvage
from fayet_ros.bag.source import SUFFIXES, BagError, Read, Source, TopicInfo, storage_files
from fayet_ros.core.stamps import NS
from fayet_ros.errors import one_line

POSE_TYPE = 'geometry_msgs/msg/PoseStamped'
WRENCH_TYPE = 'geometry_msgs/msg/WrenchStamped'
INERTIA_TYPE = 'geometry_msgs/msg/InertiaStamped'

_STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
_MAX_LOG_NS = 2**63 - 1

__all__ = [
    'INERTIA_TYPE',
    'POSE_TYPE',
    'WRENCH_TYPE',
    'Bag',
    'BagError',
    'Chunk',
    'InertiaRecord',
    'PoseArrays',
    'Salvage',
    'TopicInfo',
    'WrenchArrays',
    'iter_chunks',
    'iter_raw',
    'list_topics',
    'read_inertia',
    'salvage_report',
    'time_range',
    'write_bag',
]


def _as_array(value: Any, dtype: Any, shape: tuple[int | None, ...], what: str) -> NDArray:
    """Return value as a C-contiguous array of dtype; None in shape matches any length."""
    try:
        arr = np.ascontiguousarray(value, dtype=dtype)
    except (TypeError, ValueError) as err:
        raise BagError(f'expected {what} as an array of {np.dtype(dtype)}, got {err}') from None
    if arr.ndim != len(shape) or any(
        s is not None and s != a for s, a in zip(shape, arr.shape, strict=True)
    ):
        want = '(' + ', '.join('n' if s is None else str(s) for s in shape)
        want += ',)' if len(shape) == 1 else ')'
        raise BagError(f'expected {what} of shape {want}, got {arr.shape}')
    return arr


def _as_stamps(value: Any, what: str, n: int | None = None) -> NDArray[np.int64]:
    """Integer nanosecond stamps as int64 (floats are refused: they lose nanoseconds)."""
    arr = np.asarray(value)
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        raise BagError(f'expected {what} as integer nanoseconds, got dtype {arr.dtype}')
    return _as_array(arr, np.int64, (n,), what)


@dataclass(frozen=True, eq=False)
class PoseArrays:
    """PoseStamped messages as arrays (see the module docstring for units and frames)."""

    stamps: NDArray[np.int64]
    positions: NDArray[np.float64]
    quaternions: NDArray[np.float64]
    frame_id: str = ''

    def __post_init__(self) -> None:
        stamps = _as_stamps(self.stamps, 'pose stamps')
        n = stamps.shape[0]
        object.__setattr__(self, 'stamps', stamps)
        object.__setattr__(
            self, 'positions', _as_array(self.positions, np.float64, (n, 3), 'pose positions')
        )
        object.__setattr__(
            self,
            'quaternions',
            _as_array(self.quaternions, np.float64, (n, 4), 'pose quaternions (x, y, z, w)'),
        )
        if not isinstance(self.frame_id, str):
            raise BagError(f'expected pose frame_id as str, got {type(self.frame_id).__name__}')

    @classmethod
    def empty(cls, frame_id: str = '') -> PoseArrays:
        """No messages: arrays of shape (0,), (0, 3), (0, 4)."""
        return cls(np.empty(0, np.int64), np.empty((0, 3)), np.empty((0, 4)), frame_id)

    def __len__(self) -> int:
        return int(self.stamps.shape[0])


@dataclass(frozen=True, eq=False)
class WrenchArrays:
    """WrenchStamped messages as arrays (see the module docstring for units and frames)."""

    stamps: NDArray[np.int64]
    forces: NDArray[np.float64]
    torques: NDArray[np.float64]
    frame_id: str = ''

    def __post_init__(self) -> None:
        stamps = _as_stamps(self.stamps, 'wrench stamps')
        n = stamps.shape[0]
        object.__setattr__(self, 'stamps', stamps)
        object.__setattr__(
            self, 'forces', _as_array(self.forces, np.float64, (n, 3), 'wrench forces')
        )
        object.__setattr__(
            self, 'torques', _as_array(self.torques, np.float64, (n, 3), 'wrench torques')
        )
        if not isinstance(self.frame_id, str):
            raise BagError(f'expected wrench frame_id as str, got {type(self.frame_id).__name__}')

    @classmethod
    def empty(cls, frame_id: str = '') -> WrenchArrays:
        """No messages: arrays of shape (0,), (0, 3), (0, 3)."""
        return cls(np.empty(0, np.int64), np.empty((0, 3)), np.empty((0, 3)), frame_id)

    def __len__(self) -> int:
        return int(self.stamps.shape[0])


@dataclass(frozen=True, eq=False)
class InertiaRecord:
    """One InertiaStamped message: mass, centre of mass and inertia tensor."""

    stamp: int
    frame_id: str
    mass: float
    com: NDArray[np.float64]
    inertia: NDArray[np.float64]

    def __post_init__(self) -> None:
        if isinstance(self.stamp, bool) or not isinstance(self.stamp, (int, np.integer)):
            raise BagError(f'expected inertia stamp as int ns, got {type(self.stamp).__name__}')
        object.__setattr__(self, 'stamp', int(self.stamp))
        object.__setattr__(self, 'mass', float(self.mass))
        object.__setattr__(self, 'com', _as_array(self.com, np.float64, (3,), 'inertia com'))
        inertia = _as_array(self.inertia, np.float64, (3, 3), 'inertia tensor')
        scale = float(np.max(np.abs(inertia), initial=0.0))
        if not np.allclose(inertia, inertia.T, rtol=0.0, atol=1e-12 * scale):
            raise BagError(f'expected a symmetric inertia tensor, got {inertia.tolist()}')
        object.__setattr__(self, 'inertia', inertia)


@dataclass(frozen=True, eq=False)
class Chunk:
    """The pose and wrench messages of one stretch of a bag, each in bag order.

    ``frame_id`` of each part is that of its first message in this chunk.
    """

    pose: PoseArrays
    wrench: WrenchArrays


# ---------------------------------------------------------------------------- helpers


@lru_cache(maxsize=1)
def _typestore() -> Any:
    """The Jazzy typestore, built only when needed: the fast read path never needs it.

    (Importing rosbags.typesys costs 20 ms and building the store 0.1 s.)
    """
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _as_path(path: str | os.PathLike[str]) -> Path:
    try:
        return Path(os.fspath(path))
    except TypeError:
        raise BagError(f'expected a bag path (str or os.PathLike), got {path!r}') from None


def _bag_path(path: str | os.PathLike[str]) -> Path:
    """Check that path is a rosbag2 directory (or a bare .mcap / .db3 file).

    A directory without metadata.yaml is taken when it holds storage files (a recorder that
    died before writing it).
    """
    bag = _as_path(path)
    if not bag.exists():
        raise BagError(f'no such bag: {str(bag)!r} (path does not exist)')
    if bag.is_dir():
        if not (bag / 'metadata.yaml').is_file() and not storage_files(bag):
            raise BagError(f'{str(bag)!r} is not a rosbag2 directory (no metadata.yaml)')
    elif bag.suffix not in SUFFIXES:
        raise BagError(
            f'{str(bag)!r} is not a rosbag2 directory (expected a directory with '
            f'metadata.yaml, or a .mcap or .db3 file)'
        )
    return bag


# ---------------------------------------------------------------------------- CDR codec


def _decode_stamped(
    raws: list[bytes],
    nfloat: int,
    msgtype: str,
    floats_of: Callable[[Any], list[float]],
    topic: str,
    lenient: bool = False,
) -> tuple[NDArray[np.int64], NDArray[np.float64], str, int, str]:
    """Decode stamped messages whose body is nfloat float64 after the header.

    Returns stamps (n,) int64 ns, values (n, nfloat) float64, the first frame_id, and the
    number of messages left out with the first one's error: a message that is not a valid
    msgtype is a BagError, unless lenient, where such messages are left out.
    """
    stamps, values, fast, first_frame_id = decode_stamped(raws, nfloat)
    if not raws:
        return stamps, values, '', 0, ''
    slow = np.flatnonzero(~fast).tolist()
    if first_frame_id is None and (not slow or slow[0] != 0):
        slow.insert(0, 0)
    bad: list[int] = []
    why = ''
    for i in slow:
        try:
            msg = _typestore().deserialize_cdr(raws[i], msgtype)
            stamp = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
            floats = floats_of(msg)
            frame_id = msg.header.frame_id
        except Exception as err:
            text = f'a message on topic {topic!r} is not a valid {msgtype}: {one_line(err)}'
            if lenient:
                bad.append(i)
                why = why or text
                continue
            raise BagError(text) from err
        stamps[i] = stamp
        values[i] = floats
        if i == 0:
            first_frame_id = frame_id
    if bad:
        keep = np.ones(len(raws), bool)
        keep[bad] = False
        stamps, values = stamps[keep], values[keep]
        if bad[0] == 0 and stamps.size:  # the first message left out: the next one's frame
            first_frame_id = (
                _typestore()
                .deserialize_cdr(raws[int(np.flatnonzero(keep)[0])], msgtype)
                .header.frame_id
            )
    return stamps, values, first_frame_id or '', len(bad), why


def _encode_stamped(
    stamps: NDArray[np.int64], values: NDArray[np.float64], frame_id: str, what: str
) -> tuple[bytes, int]:
    """Serialise stamped messages (header + float64 body) as CDR_LE, all of one length.

    Returns the concatenated messages and the length of one message.
    """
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


# ---------------------------------------------------------------------------- public API


def list_topics(path: str | os.PathLike[str]) -> list[TopicInfo]:
    """Topics of a bag, sorted by name, with message type and count (of a damaged bag: the
    topics of its storage's own records, and the messages that can be read)."""
    with _opened(path) as src:
        return src.topics()


@contextmanager
def _opened(path: str | os.PathLike[str]) -> Iterator[Source]:
    src = Source(_bag_path(path))
    try:
        yield src
    finally:
        src.close()


def _chunk_of(
    codes: list[int],
    datas: list[bytes],
    pose_topic: str,
    wrench_topic: str,
    read: Read,
) -> Chunk:
    pose_raw = list(compress(datas, [1 - c for c in codes]))
    wrench_raw = list(compress(datas, codes))
    # a message that does not decode is damage: left out and reported, not the end of the read
    stamps, values, frame_id, bad, why = _decode_stamped(
        pose_raw, 7, POSE_TYPE, pose_floats, pose_topic, lenient=True
    )
    pose = PoseArrays(stamps, values[:, :3], values[:, 3:], frame_id)
    if bad:
        read.left_out(bad, why)
    stamps, values, frame_id, bad, why = _decode_stamped(
        wrench_raw, 6, WRENCH_TYPE, wrench_floats, wrench_topic, lenient=True
    )
    wrench = WrenchArrays(stamps, values[:, :3], values[:, 3:], frame_id)
    if bad:
        read.left_out(bad, why)
    return Chunk(pose, wrench)


class _ChunkIterator(Iterator[Chunk]):
    """Chunks of an open bag; closes it when exhausted, closed or collected (if it owns it).

    ``paths``: the read paths taken so far ('indexed', 'rosbags', 'salvage');
    ``salvaged``: None, or the :class:`Salvage` of the damage met so far.
    """

    def __init__(
        self,
        src: Source,
        pose_topic: str,
        wrench_topic: str,
        chunk_size: int,
        fast: bool,
        owns_source: bool = True,
    ) -> None:
        self._src: Source | None = src
        self._owns_source = owns_source
        self._read = Read()
        self._gen = self._run(src, pose_topic, wrench_topic, chunk_size, fast)

    @property
    def paths(self) -> list[str]:
        return self._read.paths

    @property
    def salvaged(self) -> Salvage | None:
        return self._read.salvaged

    def _run(
        self, src: Source, pose_topic: str, wrench_topic: str, chunk_size: int, fast: bool
    ) -> Generator[Chunk, None, None]:
        code = {pose_topic: 0, wrench_topic: 1}
        codes: list[int] = []
        datas: list[bytes] = []
        read = self._read
        for block_codes, block_datas, _ in src.blocks(code, read, fast=fast):
            codes += block_codes
            datas += block_datas
            while len(datas) >= chunk_size:
                yield _chunk_of(
                    codes[:chunk_size], datas[:chunk_size], pose_topic, wrench_topic, read
                )
                del codes[:chunk_size], datas[:chunk_size]
        if datas:
            yield _chunk_of(codes, datas, pose_topic, wrench_topic, read)
        if read.undecodable and not read.delivered:  # nothing decodes: not damage, wrong data
            raise BagError(read.why_undecodable)

    def __next__(self) -> Chunk:
        if self._src is None:
            raise StopIteration
        try:
            return next(self._gen)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Stop early and close the bag."""
        src, self._src = self._src, None
        if src is not None:
            self._gen.close()
            if self._owns_source:
                src.close()

    def __del__(self) -> None:
        self.close()


def iter_chunks(
    path: str | os.PathLike[str],
    *,
    pose_topic: str,
    wrench_topic: str,
    chunk_size: int = 20000,
) -> Iterator[Chunk]:
    """Stream the pose and wrench messages of a bag in log-time order.

    Each Chunk holds the next chunk_size messages of the two topics together (the last one
    fewer); memory is O(chunk_size). A bag with no such messages yields no chunk. The bag
    and its topics are checked when this is called, not at the first next(). The iterator's
    ``salvaged`` is None, or (damaged bag) the :class:`Salvage` of the read so far.
    """
    return _iter_chunks(path, pose_topic, wrench_topic, chunk_size, fast=True)


def _check_chunk_args(pose_topic: str, wrench_topic: str, chunk_size: int) -> None:
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer)):
        raise BagError(f'expected chunk_size as a positive int, got {chunk_size!r}')
    if chunk_size < 1:
        raise BagError(f'expected chunk_size >= 1, got {chunk_size}')
    if pose_topic == wrench_topic:
        raise BagError(f'expected two different topics, got {pose_topic!r} twice')


def _iter_chunks(
    path: str | os.PathLike[str], pose_topic: str, wrench_topic: str, chunk_size: int, fast: bool
) -> _ChunkIterator:
    """iter_chunks; fast=False reads through rosbags' own message iteration (reference)."""
    _check_chunk_args(pose_topic, wrench_topic, chunk_size)
    src = Source(_bag_path(path))
    try:
        src.check(pose_topic, POSE_TYPE)
        src.check(wrench_topic, WRENCH_TYPE)
    except BaseException:
        src.close()
        raise
    return _ChunkIterator(src, pose_topic, wrench_topic, int(chunk_size), fast)


def read_inertia(
    path: str | os.PathLike[str], *, topic: str = '/ground_truth/inertia'
) -> InertiaRecord | None:
    """The first InertiaStamped message on topic; None if the bag has no such topic (or, in
    a damaged bag, none of its messages can be read).

    (The first, not the last: reading stops there, which saves a pass over the bag.)
    """
    with _opened(path) as src:
        return _read_inertia(src, topic)


def _read_inertia(src: Source, topic: str) -> InertiaRecord | None:
    if not src.has(topic):
        return None
    src.check(topic, INERTIA_TYPE)
    raw = None
    # the block reader, not reader.messages(): rosbags' merge primes every mcap chunk and
    # scans each whole for a matching message (80 ms on a 30 s bag)
    blocks = src.blocks({topic: 0}, Read(), require=False)
    for _, datas, _ in blocks:
        if datas:
            raw = datas[0]
            break  # the first one: ground truth is written once, at the start
    with suppress(Exception):
        blocks.close()
    if raw is None:
        return None
    # the vectorised decoder avoids building the typestore (0.2 s) for one message
    stamps, values, frame_id, bad, _ = _decode_stamped(
        [raw], 10, INERTIA_TYPE, _inertia_floats, topic, lenient=src.reader is None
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


class Bag:
    """One opened bag for several reads (opening parses metadata.yaml: about 35 ms a time).

    ``with Bag(path) as b: b.topics; b.iter_chunks(...); b.read_inertia(); b.salvaged``.
    A bag whose storage is damaged or cut short opens too: its reads deliver what is intact,
    and ``salvaged`` tells what was met.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = _bag_path(path)
        self._src: Source | None = Source(self.path)
        self._last: Read | None = None  # the read that salvaged tells of

    def _open_source(self) -> Source:
        if self._src is None:
            raise BagError(f'bag {str(self.path)!r} is closed')
        return self._src

    @property
    def topics(self) -> list[TopicInfo]:
        """Topics in the bag, sorted by name (of a damaged bag: from its storage's own
        records, counting the messages that can be read)."""
        src = self._open_source()
        topics = src.topics()
        if src.reader is None and self._last is None:
            self._last = src.scan().read
        return topics

    @property
    def salvaged(self) -> Salvage | None:
        """None while no damage was met; else the :class:`Salvage` of the latest
        ``iter_chunks`` read (updated as it goes, final once it is exhausted), or before
        any, of the pass that counted a damaged bag's topics."""
        return None if self._last is None else self._last.salvaged

    def iter_chunks(
        self, *, pose_topic: str, wrench_topic: str, chunk_size: int = 20000
    ) -> Iterator[Chunk]:
        """As :func:`iter_chunks`, on this open bag."""
        src = self._open_source()
        _check_chunk_args(pose_topic, wrench_topic, chunk_size)
        src.check(pose_topic, POSE_TYPE)
        src.check(wrench_topic, WRENCH_TYPE)
        it = _ChunkIterator(
            src, pose_topic, wrench_topic, int(chunk_size), True, owns_source=False
        )
        self._last = it._read
        return it

    def read_inertia(self, *, topic: str = '/ground_truth/inertia') -> InertiaRecord | None:
        """As :func:`read_inertia`, on this open bag."""
        return _read_inertia(self._open_source(), topic)

    def close(self) -> None:
        src, self._src = self._src, None
        if src is not None:
            src.close()

    def __enter__(self) -> Bag:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _inertia_floats(msg: Any) -> list[float]:
    m = msg.inertia
    return [m.m, m.com.x, m.com.y, m.com.z, m.ixx, m.ixy, m.ixz, m.iyy, m.iyz, m.izz]


def _inertia_cdr(inertia: InertiaRecord) -> bytes:
    store = _typestore()
    types = store.types
    sec, nsec = divmod(inertia.stamp, NS)
    if not -(2**31) <= sec < 2**31:
        raise BagError(f'expected an inertia stamp within int32 seconds, got {inertia.stamp}')
    c, i = inertia.com, inertia.inertia
    msg = types[INERTIA_TYPE](
        header=types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec),
            frame_id=inertia.frame_id,
        ),
        inertia=types['geometry_msgs/msg/Inertia'](
            m=inertia.mass,
            com=types['geometry_msgs/msg/Vector3'](x=c[0], y=c[1], z=c[2]),
            ixx=i[0, 0],
            ixy=i[0, 1],
            ixz=i[0, 2],
            iyy=i[1, 1],
            iyz=i[1, 2],
            izz=i[2, 2],
        ),
    )
    return bytes(store.serialize_cdr(msg, INERTIA_TYPE))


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
    bag = _as_path(path)
    if bag.exists() or bag.is_symlink():
        raise BagError(f'{str(bag)!r} exists already; not overwriting')

    npose, nwrench = len(pose), len(wrench)
    if log_times is None:
        pose_log, wrench_log = pose.stamps, wrench.stamps
    else:
        if len(log_times) != 2:
            raise BagError(
                f'expected log_times as (pose_log_ns, wrench_log_ns), got {log_times!r}'
            )
        pose_log = _as_stamps(log_times[0], 'pose log times', npose)
        wrench_log = _as_stamps(log_times[1], 'wrench log times', nwrench)
    all_log = np.concatenate([pose_log, wrench_log])
    if all_log.size and all_log.min() < 0:
        raise BagError(f'expected log times >= 0 ns, got {int(all_log.min())}')
    order = np.argsort(all_log, kind='stable').tolist()
    all_log_list = all_log.tolist()

    pose_raw, pose_len = _encode_stamped(
        pose.stamps, np.hstack([pose.positions, pose.quaternions]), pose.frame_id, 'pose'
    )
    wrench_raw, wrench_len = _encode_stamped(
        wrench.stamps, np.hstack([wrench.forces, wrench.torques]), wrench.frame_id, 'wrench'
    )
    inertia_raw = _inertia_cdr(inertia) if inertia is not None else None
    inertia_log = int(all_log.min()) if all_log.size else (inertia.stamp if inertia else 0)
    if inertia_raw is not None and not 0 <= inertia_log <= _MAX_LOG_NS:
        raise BagError(f'expected an inertia log time >= 0 ns, got {inertia_log}')

    store = _typestore()
    try:
        writer = Writer(bag, version=9, storage_plugin=_STORAGES[storage])
        writer.open()
    except Exception as err:
        raise BagError(f'cannot create bag {str(bag)!r}: {one_line(err)}') from err
    try:
        pose_conn = writer.add_connection(pose_topic, POSE_TYPE, typestore=store)
        wrench_conn = writer.add_connection(wrench_topic, WRENCH_TYPE, typestore=store)
        if inertia_raw is not None:
            inertia_conn = writer.add_connection(inertia_topic, INERTIA_TYPE, typestore=store)
            writer.write(inertia_conn, inertia_log, inertia_raw)
        write = writer.write
        for k in order:
            if k < npose:
                write(pose_conn, all_log_list[k], pose_raw[k * pose_len : (k + 1) * pose_len])
            else:
                j = k - npose
                write(
                    wrench_conn, all_log_list[k], wrench_raw[j * wrench_len : (j + 1) * wrench_len]
                )
        writer.close()
    except BaseException as err:
        with suppress(Exception):
            writer.abort()
        shutil.rmtree(bag, ignore_errors=True)
        if isinstance(err, Exception):
            raise BagError(f'cannot write bag {str(bag)!r}: {one_line(err)}') from err
        raise


def time_range(path: str | os.PathLike[str]) -> tuple[int, int]:
    """(start, end) log time of the bag's messages [ns]: start is the first message's,
    end is one past the last's (as rosbags counts it, so that [start, end) holds all); of a
    damaged bag, of the messages that can be read."""
    with _opened(path) as src:
        return src.time_range()


class _RawIterator(Iterator[tuple[str, int, bytes]]):
    """(topic, log time, CDR bytes) of a bag; ``salvaged`` as for iter_chunks."""

    def __init__(
        self, path: str | os.PathLike[str], topics: list[str], start: int | None, stop: int | None
    ) -> None:
        self._read = Read()
        self._gen = self._run(path, list(topics), start, stop)

    @property
    def salvaged(self) -> Salvage | None:
        return self._read.salvaged

    @property
    def paths(self) -> list[str]:
        return self._read.paths

    def _run(
        self, path: str | os.PathLike[str], topics: list[str], start: int | None, stop: int | None
    ) -> Generator[tuple[str, int, bytes], None, None]:
        with _opened(path) as src:
            have = {t.name for t in src.topics()}
            names = [t for t in dict.fromkeys(topics) if t in have]
            code = {t: k for k, t in enumerate(names)}
            if not code:
                return
            for codes, datas, logs in src.blocks(code, self._read, start=start, stop=stop):
                yield from zip([names[c] for c in codes], logs.tolist(), datas, strict=True)

    def __next__(self) -> tuple[str, int, bytes]:
        return next(self._gen)

    def close(self) -> None:
        self._gen.close()


def iter_raw(
    path: str | os.PathLike[str],
    *,
    topics: list[str],
    start: int | None = None,
    stop: int | None = None,
) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time [ns], serialized CDR message) of ``topics`` in log-time order, for
    log times in [start, stop). For replaying a bag as it was recorded (``fayet_play``).
    The bag is opened at the first next(); the iterator's ``salvaged`` is None, or (damaged
    bag) the :class:`Salvage` of the read so far."""
    return _RawIterator(path, topics, start, stop)


def salvage_report(path: str | os.PathLike[str]) -> Salvage | None:
    """None for an intact bag, else what a read of all its messages meets (one full pass)."""
    with _opened(path) as src:
        if src.reader is None:
            return src.scan().read.salvaged
        read = Read()
        code = {t.name: 0 for t in src.topics()}
        for _ in src.blocks(code, read, require=False):
            pass
        return read.salvaged
