"""Tests of fayet_ros.bag.reader: round trips, the vectorised CDR codec, chunking, errors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
import pytest
from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from fayet_ros import bag
from fayet_ros.bag import cdr
from fayet_ros.bag import messages as bag_messages
from fayet_ros.bag import reader as bag_reader
from fayet_ros.bag import source as bag_source
from fayet_ros.bag.arrays import Chunk, InertiaRecord, PoseArrays, WrenchArrays
from fayet_ros.bag.damage import Read
from fayet_ros.bag.errors import BagError, TopicInfo
from fayet_ros.bag.reader import iter_chunks, list_topics, read_inertia
from fayet_ros.bag.writer import write_bag

STORAGES = ['mcap', 'sqlite3']
T0 = 1_700_000_000_123_456_789  # ns, an arbitrary epoch stamp with sub-second digits

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
TYPES = TYPESTORE.types


def make_streams(
    rng: np.random.Generator, npose: int, nwrench: int
) -> tuple[PoseArrays, WrenchArrays]:
    """Pose at 200 Hz and wrench at 1 kHz with jittered stamps and random values."""
    pose_stamps = T0 + np.arange(npose, dtype=np.int64) * 5_000_000
    pose_stamps += rng.integers(0, 1000, npose)
    wrench_stamps = T0 + np.arange(nwrench, dtype=np.int64) * 1_000_000 + 17
    quats = rng.normal(size=(npose, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    pose = PoseArrays(pose_stamps, rng.normal(size=(npose, 3)), quats, 'world')
    wrench = WrenchArrays(
        wrench_stamps, 10 * rng.normal(size=(nwrench, 3)), rng.normal(size=(nwrench, 3)), 'ft'
    )
    return pose, wrench


def make_inertia(rng: np.random.Generator) -> InertiaRecord:
    a = rng.normal(size=(3, 3))
    return InertiaRecord(
        stamp=T0, frame_id='payload', mass=2.5, com=rng.normal(size=3), inertia=a @ a.T
    )


def read_all(path: Path, chunk_size: int = 20000, **kwargs: Any) -> tuple[list[Chunk], Any]:
    """All chunks, and their concatenation as (PoseArrays, WrenchArrays)."""
    chunks = list(
        iter_chunks(
            path,
            pose_topic=kwargs.get('pose_topic', '/pose'),
            wrench_topic=kwargs.get('wrench_topic', '/wrench'),
            chunk_size=chunk_size,
        )
    )
    return chunks, concat(chunks)


def concat(chunks: list[Chunk]) -> tuple[PoseArrays, WrenchArrays]:
    pose = PoseArrays(
        np.concatenate([np.empty(0, np.int64)] + [c.pose.stamps for c in chunks]),
        np.concatenate([np.empty((0, 3))] + [c.pose.positions for c in chunks]),
        np.concatenate([np.empty((0, 4))] + [c.pose.quaternions for c in chunks]),
        chunks[0].pose.frame_id if chunks else '',
    )
    wrench = WrenchArrays(
        np.concatenate([np.empty(0, np.int64)] + [c.wrench.stamps for c in chunks]),
        np.concatenate([np.empty((0, 3))] + [c.wrench.forces for c in chunks]),
        np.concatenate([np.empty((0, 3))] + [c.wrench.torques for c in chunks]),
        chunks[0].wrench.frame_id if chunks else '',
    )
    return pose, wrench


def assert_pose_equal(a: PoseArrays, b: PoseArrays) -> None:
    # bit-exact: float64 goes through the bag as its 8 bytes
    assert a.stamps.dtype == np.int64 and b.stamps.dtype == np.int64
    np.testing.assert_array_equal(a.stamps, b.stamps)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.quaternions, b.quaternions)
    assert a.frame_id == b.frame_id


def assert_wrench_equal(a: WrenchArrays, b: WrenchArrays) -> None:
    np.testing.assert_array_equal(a.stamps, b.stamps)
    np.testing.assert_array_equal(a.forces, b.forces)
    np.testing.assert_array_equal(a.torques, b.torques)
    assert a.frame_id == b.frame_id


def stamp_ns(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def header(ns: int, frame_id: str) -> Any:
    return TYPES['std_msgs/msg/Header'](
        stamp=TYPES['builtin_interfaces/msg/Time'](sec=ns // 10**9, nanosec=ns % 10**9),
        frame_id=frame_id,
    )


def pose_msg(ns: int, frame_id: str, v: NDArray[np.float64]) -> Any:
    return TYPES['geometry_msgs/msg/PoseStamped'](
        header=header(ns, frame_id),
        pose=TYPES['geometry_msgs/msg/Pose'](
            position=TYPES['geometry_msgs/msg/Point'](x=v[0], y=v[1], z=v[2]),
            orientation=TYPES['geometry_msgs/msg/Quaternion'](x=v[3], y=v[4], z=v[5], w=v[6]),
        ),
    )


def wrench_msg(ns: int, frame_id: str, v: NDArray[np.float64]) -> Any:
    vec = TYPES['geometry_msgs/msg/Vector3']
    return TYPES['geometry_msgs/msg/WrenchStamped'](
        header=header(ns, frame_id),
        wrench=TYPES['geometry_msgs/msg/Wrench'](
            force=vec(x=v[0], y=v[1], z=v[2]), torque=vec(x=v[3], y=v[4], z=v[5])
        ),
    )


def reference_arrays(path: Path) -> dict[str, list[Any]]:
    """Every message deserialised one by one with rosbags, per topic, in bag order."""
    out: dict[str, list[Any]] = {}
    with Reader(path) as reader:
        for conn, _, raw in reader.messages():
            out.setdefault(conn.topic, []).append(TYPESTORE.deserialize_cdr(raw, conn.msgtype))
    return out


def reader_messages(
    reader: Reader,
    code: dict[str, int],
    fast: bool,
    start: int | None = None,
    stop: int | None = None,
) -> tuple[list, list[str]]:
    """(code, CDR bytes, log time) of every message of code's topics with log times in
    [start, stop) through bag's reader paths (fast: the indexed MCAP path where it applies),
    and the paths taken."""
    read = Read()
    blocks = bag_source.reader_blocks(
        reader, code, read, bag_source.Cursor(), fast=fast, start=start, stop=stop
    )
    return [(c, d, int(t)) for b in blocks for c, d, t in zip(*b, strict=True)], read.paths


def bag_files(path: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(path.iterdir())}


# ---------------------------------------------------------------------------- round trips


@pytest.mark.parametrize('storage', STORAGES)
def test_round_trip_is_exact(tmp_path: Path, storage: str) -> None:
    rng = np.random.default_rng(1)
    pose, wrench = make_streams(rng, 600, 3000)
    inertia = make_inertia(rng)
    out = tmp_path / 'bag'
    write_bag(out, pose=pose, wrench=wrench, inertia=inertia, storage=storage)

    assert list_topics(out) == [
        TopicInfo('/ground_truth/inertia', 'geometry_msgs/msg/InertiaStamped', 1),
        TopicInfo('/pose', 'geometry_msgs/msg/PoseStamped', 600),
        TopicInfo('/wrench', 'geometry_msgs/msg/WrenchStamped', 3000),
    ]
    chunks, (pose2, wrench2) = read_all(out)
    assert len(chunks) == 1
    assert_pose_equal(pose2, pose)
    assert_wrench_equal(wrench2, wrench)

    got = read_inertia(out)
    assert got is not None
    assert got.stamp == inertia.stamp
    assert got.frame_id == 'payload'
    assert got.mass == inertia.mass
    np.testing.assert_array_equal(got.com, inertia.com)
    # the message holds the upper triangle; the input was symmetric to the last bit
    np.testing.assert_array_equal(
        got.inertia, np.triu(inertia.inertia) + np.triu(inertia.inertia, 1).T
    )
    np.testing.assert_allclose(got.inertia, inertia.inertia, rtol=0, atol=1e-15)


@pytest.mark.parametrize('storage', STORAGES)
def test_inertia_is_written_first_at_the_earliest_log_time(tmp_path: Path, storage: str) -> None:
    rng = np.random.default_rng(2)
    pose, wrench = make_streams(rng, 10, 50)
    write_bag(tmp_path / 'b', pose=pose, wrench=wrench, inertia=make_inertia(rng), storage=storage)
    with Reader(tmp_path / 'b') as reader:
        first = next(iter(reader.messages()))
    assert first[0].topic == '/ground_truth/inertia'
    assert first[1] == min(pose.stamps[0], wrench.stamps[0])


def test_read_inertia_returns_the_first_message_and_none_without_topic(tmp_path: Path) -> None:
    out = tmp_path / 'b'
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection(
            '/mass', 'geometry_msgs/msg/InertiaStamped', typestore=TYPESTORE
        )
        for k in range(3):
            msg = TYPES['geometry_msgs/msg/InertiaStamped'](
                header=header(T0 + k, 'b'),
                inertia=TYPES['geometry_msgs/msg/Inertia'](
                    m=float(k + 1),
                    com=TYPES['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
                    ixx=1.0,
                    ixy=0.1,
                    ixz=0.2,
                    iyy=2.0,
                    iyz=0.3,
                    izz=3.0,
                ),
            )
            writer.write(conn, T0 + k, TYPESTORE.serialize_cdr(msg, msg.__msgtype__))
    got = read_inertia(out, topic='/mass')
    assert got is not None and got.mass == 1.0 and got.stamp == T0
    np.testing.assert_array_equal(got.inertia, [[1.0, 0.1, 0.2], [0.1, 2.0, 0.3], [0.2, 0.3, 3.0]])
    assert read_inertia(out) is None  # '/ground_truth/inertia' is absent


@pytest.mark.parametrize('storage', STORAGES)
def test_empty_streams_round_trip(tmp_path: Path, storage: str) -> None:
    out = tmp_path / 'b'
    write_bag(out, pose=PoseArrays.empty(), wrench=WrenchArrays.empty(), storage=storage)
    assert [t.count for t in list_topics(out)] == [0, 0]
    assert list(iter_chunks(out, pose_topic='/pose', wrench_topic='/wrench')) == []
    assert read_inertia(out) is None
    empty = PoseArrays.empty()
    assert empty.positions.shape == (0, 3) and empty.quaternions.shape == (0, 4)
    assert WrenchArrays.empty().torques.shape == (0, 3)


@pytest.mark.parametrize('storage', STORAGES)
def test_log_times_order_the_bag_and_stamps_stay(tmp_path: Path, storage: str) -> None:
    rng = np.random.default_rng(3)
    pose, wrench = make_streams(rng, 100, 500)
    # late arrival: each pose logged 0..20 ms after its stamp, so some overtake each other
    pose_log = pose.stamps + rng.integers(0, 20_000_000, pose.stamps.size)
    wrench_log = wrench.stamps + 300_000
    out = tmp_path / 'b'
    write_bag(out, pose=pose, wrench=wrench, storage=storage, log_times=(pose_log, wrench_log))
    with Reader(out) as reader:
        logged = [(c.topic, t) for c, t, _ in reader.messages()]
    assert [t for _, t in logged] == sorted(t for _, t in logged)
    assert sorted(t for topic, t in logged if topic == '/pose') == sorted(pose_log.tolist())

    _, (pose2, wrench2) = read_all(out)
    order = np.argsort(pose_log, kind='stable')
    assert not np.array_equal(order, np.arange(order.size))  # the test does reorder
    np.testing.assert_array_equal(pose2.stamps, pose.stamps[order])
    np.testing.assert_array_equal(pose2.positions, pose.positions[order])
    np.testing.assert_array_equal(pose2.quaternions, pose.quaternions[order])
    assert_wrench_equal(wrench2, wrench)


def test_bare_mcap_file_is_readable(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    pose, wrench = make_streams(rng, 20, 100)
    write_bag(tmp_path / 'b', pose=pose, wrench=wrench)
    _, (pose2, wrench2) = read_all(tmp_path / 'b' / 'b.mcap')
    assert_pose_equal(pose2, pose)
    assert_wrench_equal(wrench2, wrench)


# ---------------------------------------------------------------------------- the codec


def write_mixed_bag(path: Path, storage: str, rng: np.random.Generator) -> None:
    """Messages serialised by rosbags: frame_ids of many lengths, some big-endian."""
    frame_ids = ['', 'a', 'abc', 'abcd', 'abcdefg', 'abcdefgh', 'world', 'x' * 13, 'é/ü', 'y' * 40]
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        pc = writer.add_connection('/p', 'geometry_msgs/msg/PoseStamped', typestore=TYPESTORE)
        wc = writer.add_connection('/w', 'geometry_msgs/msg/WrenchStamped', typestore=TYPESTORE)
        for k in range(400):
            ns = T0 + k * 1_000_000 + int(rng.integers(0, 999))
            fid = frame_ids[int(rng.integers(len(frame_ids)))]
            big = bool(rng.random() < 0.1)
            if k % 3 == 0:
                msg = pose_msg(ns, fid, rng.normal(size=7))
                conn = pc
            else:
                msg = wrench_msg(ns, fid, rng.normal(size=6))
                conn = wc
            raw = TYPESTORE.serialize_cdr(msg, msg.__msgtype__, little_endian=not big)
            writer.write(conn, ns, raw)


@pytest.mark.parametrize('storage', STORAGES)
def test_vectorised_decoder_equals_deserialize_cdr(tmp_path: Path, storage: str) -> None:
    rng = np.random.default_rng(5)
    out = tmp_path / 'b'
    write_mixed_bag(out, storage, rng)
    ref = reference_arrays(out)
    assert len({m.header.frame_id for m in ref['/p']}) >= 5  # many layouts in one topic

    for chunk_size in (1, 13, 100000):
        chunks, (pose, wrench) = read_all(out, chunk_size, pose_topic='/p', wrench_topic='/w')
        np.testing.assert_array_equal(pose.stamps, [stamp_ns(m) for m in ref['/p']])
        np.testing.assert_array_equal(
            pose.positions,
            [[m.pose.position.x, m.pose.position.y, m.pose.position.z] for m in ref['/p']],
        )
        q = [m.pose.orientation for m in ref['/p']]
        np.testing.assert_array_equal(pose.quaternions, [[o.x, o.y, o.z, o.w] for o in q])
        np.testing.assert_array_equal(wrench.stamps, [stamp_ns(m) for m in ref['/w']])
        f = [m.wrench.force for m in ref['/w']]
        t = [m.wrench.torque for m in ref['/w']]
        np.testing.assert_array_equal(wrench.forces, [[v.x, v.y, v.z] for v in f])
        np.testing.assert_array_equal(wrench.torques, [[v.x, v.y, v.z] for v in t])
        # frame_id of each chunk part = its first message's
        seen_p, seen_w = 0, 0
        for chunk in chunks:
            if len(chunk.pose):
                assert chunk.pose.frame_id == ref['/p'][seen_p].header.frame_id
            if len(chunk.wrench):
                assert chunk.wrench.frame_id == ref['/w'][seen_w].header.frame_id
            seen_p += len(chunk.pose)
            seen_w += len(chunk.wrench)
        assert (seen_p, seen_w) == (len(ref['/p']), len(ref['/w']))


def test_encoder_equals_serialize_cdr(tmp_path: Path) -> None:
    rng = np.random.default_rng(6)
    for fid in ['', 'a', 'abcd', 'abcde', 'world', 'x' * 12, 'ß' * 7]:
        stamps = T0 + rng.integers(-(10**12), 10**12, 5)
        stamps[0] = -1  # before the epoch: sec = -1, nanosec = 999999999
        values = rng.normal(size=(5, 7))
        raw, length = cdr.encode_stamped(stamps, values, fid, 'pose')
        assert len(raw) == 5 * length
        for k in range(5):
            ref = TYPESTORE.serialize_cdr(pose_msg(int(stamps[k]), fid, values[k]), bag.POSE_TYPE)
            assert raw[k * length : (k + 1) * length] == bytes(ref)


def test_decoder_refuses_garbage_with_bag_error() -> None:
    with pytest.raises(BagError, match='not a valid geometry_msgs/msg/PoseStamped'):
        bag_messages.decode_stamped(
            [b'\x00\x01\x00\x00\x01'], 7, bag.POSE_TYPE, cdr.pose_floats, '/p'
        )


# ---------------------------------------------------------------------------- chunking


@pytest.mark.parametrize('storage', STORAGES)
def test_chunk_size_does_not_change_the_result(tmp_path: Path, storage: str) -> None:
    rng = np.random.default_rng(7)
    pose, wrench = make_streams(rng, 200, 1000)
    out = tmp_path / 'b'
    write_bag(out, pose=pose, wrench=wrench, inertia=make_inertia(rng), storage=storage)
    small, (pose7, wrench7) = read_all(out, 7)
    big, (pose_big, wrench_big) = read_all(out, 100000)
    assert [len(c.pose) + len(c.wrench) for c in small] == [7] * 171 + [3]
    assert len(big) == 1
    assert_pose_equal(pose7, pose_big)
    assert_wrench_equal(wrench7, wrench_big)
    assert_pose_equal(pose7, pose)
    # each chunk is a stretch of the bag in log-time order
    ends = [max(c.pose.stamps.max(initial=0), c.wrench.stamps.max(initial=0)) for c in small]
    starts = [
        min(c.pose.stamps.min(initial=2**62), c.wrench.stamps.min(initial=2**62)) for c in small
    ]
    assert all(e <= s for e, s in zip(ends[:-1], starts[1:], strict=True))


def write_raw_mcap(
    path: Path, events: list[tuple[int, int]], compression: CompressionMode
) -> None:
    """An MCAP bag of (log time, 0 pose | 1 wrench) events, in the order given."""
    rng = np.random.default_rng(8)
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    if compression != CompressionMode.NONE:
        writer.set_compression(compression, CompressionFormat.ZSTD)
    with writer:
        conns = [
            writer.add_connection('/pose', bag.POSE_TYPE, typestore=TYPESTORE),
            writer.add_connection('/wrench', bag.WRENCH_TYPE, typestore=TYPESTORE),
            writer.add_connection('/other', bag.WRENCH_TYPE, typestore=TYPESTORE),
        ]
        stamps = np.array([t for t, _ in events], np.int64)
        raws = [
            cdr.encode_stamped(stamps, rng.normal(size=(stamps.size, n)), 'f' * n, 'x')
            for n in (7, 6)
        ]
        for k, (t, code) in enumerate(events):
            raw, length = raws[code]
            writer.write(conns[code], t, raw[k * length : (k + 1) * length])
            if k % 5 == 0:
                writer.write(conns[2], t, raws[1][0][:length])


@pytest.mark.parametrize(
    'compression', [CompressionMode.NONE, CompressionMode.STORAGE, CompressionMode.MESSAGE]
)
def test_fast_mcap_path_equals_rosbags_iteration(
    tmp_path: Path, compression: CompressionMode
) -> None:
    rng = np.random.default_rng(9)
    n = 24000  # about 3 MiB: several MCAP chunks of 1 MiB
    # log times out of order in the file, so chunk time ranges overlap; equal times too
    times = T0 + rng.integers(0, 5_000_000_000, n)
    times[100:200] = times[99]
    codes = (rng.random(n) < 0.2).astype(int)
    events = list(zip(times.tolist(), (1 - codes).tolist(), strict=True))
    out = tmp_path / 'b'
    write_raw_mcap(out, events, compression)
    with Reader(out) as reader:
        indexed = bag_source.indexed_mcap(reader)
        if compression == CompressionMode.MESSAGE:
            assert indexed is None  # falls back to rosbags
        else:
            assert indexed is not None and len(indexed.storages[0].chunks) >= 3
            indexed.close()
            starts = sorted(
                (c.message_start_time, c.message_end_time) for c in indexed.storages[0].chunks
            )
            assert any(a[1] >= b[0] for a, b in zip(starts, starts[1:], strict=False))
        code = {'/pose': 0, '/wrench': 1}
        fast, paths = reader_messages(reader, code, fast=True)
        slow, _ = reader_messages(reader, code, fast=False)
    assert paths == (['rosbags'] if compression == CompressionMode.MESSAGE else ['indexed'])
    assert len(fast) == n
    assert fast == slow

    for chunk_size in (5000, 100000):
        a = concat(list(bag_reader._iter_chunks(out, '/pose', '/wrench', chunk_size, fast=True)))
        b = concat(list(bag_reader._iter_chunks(out, '/pose', '/wrench', chunk_size, fast=False)))
        assert_pose_equal(a[0], b[0])
        assert_wrench_equal(a[1], b[1])


def test_stopping_early_closes_the_bag(tmp_path: Path) -> None:
    rng = np.random.default_rng(10)
    pose, wrench = make_streams(rng, 50, 250)
    write_bag(tmp_path / 'b', pose=pose, wrench=wrench)
    it = iter_chunks(tmp_path / 'b', pose_topic='/pose', wrench_topic='/wrench', chunk_size=10)
    first = next(it)
    assert len(first.pose) + len(first.wrench) == 10
    it.close()  # type: ignore[attr-defined]
    assert list(it) == []


# ---------------------------------------------------------------------------- determinism


@pytest.mark.parametrize('storage', STORAGES)
def test_output_is_byte_identical(tmp_path: Path, storage: str) -> None:
    outs = []
    for run in ('one', 'two'):
        rng = np.random.default_rng(11)
        pose, wrench = make_streams(rng, 300, 1500)
        out = tmp_path / run / 'bag'
        write_bag(out, pose=pose, wrench=wrench, inertia=make_inertia(rng), storage=storage)
        outs.append(bag_files(out))
    assert outs[0].keys() == {'metadata.yaml', 'bag.mcap' if storage == 'mcap' else 'bag.db3'}
    assert outs[0] == outs[1]


# ---------------------------------------------------------------------------- errors


@pytest.fixture
def small_bag(tmp_path: Path) -> Path:
    rng = np.random.default_rng(12)
    pose, wrench = make_streams(rng, 20, 100)
    out = tmp_path / 'small'
    write_bag(out, pose=pose, wrench=wrench, inertia=make_inertia(rng))
    return out


def readers(path: Path) -> list[Any]:
    return [
        lambda: list_topics(path),
        lambda: iter_chunks(path, pose_topic='/pose', wrench_topic='/wrench'),
        lambda: read_inertia(path),
    ]


def test_missing_path(tmp_path: Path) -> None:
    for call in readers(tmp_path / 'nope'):
        with pytest.raises(BagError, match=r"no such bag: '.*nope' \(path does not exist\)"):
            call()


def test_folder_that_is_not_a_bag(tmp_path: Path) -> None:
    (tmp_path / 'plain').mkdir()
    (tmp_path / 'notes.txt').write_text('hello')
    for call in readers(tmp_path / 'plain'):
        with pytest.raises(BagError, match=r"'.*plain' is not a rosbag2 directory \(no metadata"):
            call()
    with pytest.raises(BagError, match='is not a rosbag2 directory'):
        list_topics(tmp_path / 'notes.txt')


def test_absent_topic_names_it_and_lists_the_topics(small_bag: Path) -> None:
    with pytest.raises(BagError) as err:
        iter_chunks(small_bag, pose_topic='/pose', wrench_topic='/ft')  # raised at the call
    text = str(err.value)
    assert "no topic '/ft'" in text
    assert '/pose (geometry_msgs/msg/PoseStamped)' in text
    assert '/wrench (geometry_msgs/msg/WrenchStamped)' in text


def test_wrong_message_type(small_bag: Path) -> None:
    with pytest.raises(
        BagError,
        match='expected geometry_msgs/msg/PoseStamped, got geometry_msgs/msg/WrenchStamped',
    ):
        iter_chunks(small_bag, pose_topic='/wrench', wrench_topic='/pose')
    with pytest.raises(BagError, match='expected geometry_msgs/msg/InertiaStamped, got'):
        read_inertia(small_bag, topic='/pose')


def test_bad_chunk_size_and_same_topics(small_bag: Path) -> None:
    for bad in (0, -3, 2.5, True):
        with pytest.raises(BagError, match='chunk_size'):
            iter_chunks(small_bag, pose_topic='/pose', wrench_topic='/wrench', chunk_size=bad)
    with pytest.raises(BagError, match='two different topics'):
        iter_chunks(small_bag, pose_topic='/pose', wrench_topic='/pose')


def stamped_rows(pose: PoseArrays, wrench: WrenchArrays) -> set[tuple]:
    """Each message as a hashable row: (0 pose | 1 wrench, stamp, values...)."""
    rows = {
        (0, int(t), *v)
        for t, v in zip(
            pose.stamps, np.hstack([pose.positions, pose.quaternions]).tolist(), strict=True
        )
    }
    rows |= {
        (1, int(t), *v)
        for t, v in zip(
            wrench.stamps, np.hstack([wrench.forces, wrench.torques]).tolist(), strict=True
        )
    }
    return rows


@pytest.mark.parametrize('storage', STORAGES)
def test_truncated_storage_file_is_salvaged(tmp_path: Path, storage: str) -> None:
    rng = np.random.default_rng(13)
    pose, wrench = make_streams(rng, 200, 1000)
    out = tmp_path / 'b'
    write_bag(out, pose=pose, wrench=wrench, inertia=make_inertia(rng), storage=storage)
    data = out / ('b.mcap' if storage == 'mcap' else 'b.db3')
    data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    topics = {t.name: t for t in list_topics(out)}  # from the storage's own records
    assert set(topics) == {'/pose', '/wrench', '/ground_truth/inertia'}
    it = iter_chunks(out, pose_topic='/pose', wrench_topic='/wrench')
    _, (pose2, wrench2) = [], concat(list(it))
    assert it.salvaged is not None and 'cut short' in it.salvaged.reason  # type: ignore[attr-defined]
    assert it.salvaged.messages == len(pose2) + len(wrench2)  # type: ignore[attr-defined]
    assert (topics['/pose'].count, topics['/wrench'].count) == (len(pose2), len(wrench2))
    # the first part of the recording, every message as it was written
    assert 0.3 * 1200 < len(pose2) + len(wrench2) < 1200
    assert stamped_rows(pose2, wrench2) <= stamped_rows(pose, wrench)
    assert pose2.stamps.max() < pose.stamps.max() and wrench2.stamps.max() < wrench.stamps.max()
    assert read_inertia(out) is not None
    # cut to its header: nothing is readable, which is an error, not an empty bag
    data.write_bytes(data.read_bytes()[:40])
    for call in readers(out):
        with pytest.raises(
            BagError, match=r"cannot read bag '.*b' \(damaged or truncated\?\)"
        ) as e:
            call()
        assert '\n' not in str(e.value)


def test_damaged_mcap_record_is_left_out(small_bag: Path) -> None:
    data = small_bag / 'small.mcap'
    raw = bytearray(data.read_bytes())
    # a pose message: CDR frame_id length 6 then 'world' NUL, at offset 12 of its data
    first = raw.index(b'\x06\x00\x00\x00world\x00') - 12
    raw[first - 31] = 0x42  # that message record's opcode
    data.write_bytes(bytes(raw))
    _, (pose, wrench) = read_all(small_bag)
    it = iter_chunks(small_bag, pose_topic='/pose', wrench_topic='/wrench')
    list(it)
    assert it.paths == ['salvage']  # type: ignore[attr-defined]  # the probe found it
    assert 'MCAP message index does not match' in it.salvaged.reason  # type: ignore[attr-defined]
    # that message, and the one just before it (the damage may have begun there), are lost
    assert 120 - 2 <= len(pose) + len(wrench) <= 120 - 1  # the one before may be the inertia
    assert len(pose) == 19


def test_damaged_metadata(small_bag: Path) -> None:
    (small_bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: [unclosed\n')
    for call in readers(small_bag):
        with pytest.raises(BagError, match='cannot read bag'):
            call()


def test_write_refuses_to_overwrite_and_bad_input(tmp_path: Path, small_bag: Path) -> None:
    rng = np.random.default_rng(14)
    pose, wrench = make_streams(rng, 5, 10)
    before = bag_files(small_bag)
    with pytest.raises(BagError, match='exists already; not overwriting'):
        write_bag(small_bag, pose=pose, wrench=wrench)
    assert bag_files(small_bag) == before
    with pytest.raises(BagError, match="expected storage mcap or sqlite3, got 'bag'"):
        write_bag(tmp_path / 'x', pose=pose, wrench=wrench, storage='bag')
    with pytest.raises(BagError, match=r'pose log times of shape \(5,\), got \(4,\)'):
        write_bag(
            tmp_path / 'x', pose=pose, wrench=wrench, log_times=(pose.stamps[:4], wrench.stamps)
        )
    with pytest.raises(BagError, match='log times >= 0'):
        write_bag(
            tmp_path / 'x',
            pose=pose,
            wrench=wrench,
            log_times=(pose.stamps * 0 - 1, wrench.stamps),
        )
    with pytest.raises(BagError, match='distinct topic names'):
        write_bag(tmp_path / 'x', pose=pose, wrench=wrench, wrench_topic='/pose')
    assert not (tmp_path / 'x').exists()


def test_arrays_check_their_shapes() -> None:
    with pytest.raises(BagError, match=r'pose quaternions \(x, y, z, w\) of shape \(2, 4\), got'):
        PoseArrays(np.zeros(2, np.int64), np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(BagError, match=r'wrench forces of shape \(3, 3\), got \(3,\)'):
        WrenchArrays(np.zeros(3, np.int64), np.zeros(3), np.zeros((3, 3)))
    with pytest.raises(BagError, match='integer nanoseconds, got dtype float64'):
        PoseArrays(np.zeros(2), np.zeros((2, 3)), np.zeros((2, 4)))
    with pytest.raises(BagError, match='symmetric inertia tensor'):
        InertiaRecord(0, 'b', 1.0, np.zeros(3), np.triu(np.ones((3, 3))))


def test_raw_messages_and_time_range(tmp_path: Path) -> None:
    from fayet_ros.bag.reader import iter_raw, time_range

    rng = np.random.default_rng(3)
    pose, wrench = make_streams(rng, 30, 50)
    write_bag(tmp_path / 'b', pose=pose, wrench=wrench)
    first, last = time_range(tmp_path / 'b')
    assert first == min(pose.stamps.min(), wrench.stamps.min())
    assert last == max(pose.stamps.max(), wrench.stamps.max()) + 1  # one past the last
    got = list(iter_raw(tmp_path / 'b', topics=['/pose']))
    assert [t for t, _, _ in got] == ['/pose'] * 30
    # a topic that is not in the bag is left out, the others keep their names
    both = list(iter_raw(tmp_path / 'b', topics=['/pose', '/absent', '/wrench']))
    assert sorted({t for t, _, _ in both}) == ['/pose', '/wrench'] and len(both) == 80
    assert list(iter_raw(tmp_path / 'b', topics=['/absent'])) == []
    assert [ns for _, ns, _ in got] == sorted(pose.stamps.tolist())
    mid = int(np.sort(pose.stamps)[10])
    assert len(list(iter_raw(tmp_path / 'b', topics=['/pose'], start=mid))) == 20
