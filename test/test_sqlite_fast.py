"""The sqlite3 fast path (fayet_ros.bag.sqlite_fast: metadata.yaml through libyaml, the .db3
files through the standard library) gives what rosbags' public Reader.messages gives, and
steps aside for rosbags where it cannot be sure."""

from __future__ import annotations

from pathlib import Path
import shutil
from typing import Any

import numpy as np
import pytest
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from test_bag import reader_messages
import yaml

from fayet_ros.bag import reader as bag_reader
from fayet_ros.bag import source as bag_source
from fayet_ros.bag import sqlite_fast

BAGS = Path(__file__).resolve().parents[1] / 'bags'
SQLITE_BAGS = sorted(p.parent.name for p in BAGS.glob('*/*.db3'))
STORE = get_typestore(Stores.ROS2_JAZZY)
T0 = 1_700_000_000_000_000_000
QOS = Qos(
    QosHistory.KEEP_LAST, 10, QosReliability.RELIABLE, QosDurability.VOLATILE,
    QosTime(0, 0), QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False,
)  # fmt: skip


def everything(path: Path, fast: bool, **window: int) -> tuple[list, list[str], Any]:
    """(code, bytes, log time) of every topic of the bag, the paths, and topics + range:
    fast through Source (the sqlite3 path where it applies), else rosbags' own Reader."""
    if fast:
        src = bag_source.Source(path)
        reader: Any = src.reader
    else:
        reader = Reader(path)
        reader.open()
    try:
        names = sorted({c.topic for c in reader.connections})
        code = {t: k for k, t in enumerate(names)}
        got, paths = reader_messages(reader, code, fast, **window)
        seen = (bag_source._topics(reader), int(reader.start_time), int(reader.end_time))
    finally:
        reader.close()
    return got, paths, seen


def assert_as_rosbags(path: Path, *, taken: bool, **window: int) -> list:
    got, paths, seen = everything(path, True, **window)
    want, _, want_seen = everything(path, False, **window)
    assert paths == (['sqlite'] if taken else ['rosbags'])
    assert got == want  # the same messages, bytes and log times, in the same order
    assert seen == want_seen
    return got


@pytest.mark.parametrize('name', SQLITE_BAGS)
def test_bundled_sqlite_bags_read_as_rosbags_reads_them(name: str) -> None:
    got = assert_as_rosbags(BAGS / name, taken=True)
    assert len(got) > 1000
    start, end = got[len(got) // 3][2], got[2 * len(got) // 3][2]
    assert_as_rosbags(BAGS / name, taken=True, start=start, stop=end)
    # and the arrays of a read equal those read through rosbags' per-message iteration
    fast = bag_reader._iter_chunks(BAGS / name, '/pose', '/wrench', 7000, fast=True)
    slow = bag_reader._iter_chunks(BAGS / name, '/pose', '/wrench', 7000, fast=False)
    pairs = list(zip(fast, slow, strict=True))
    assert fast.paths == ['sqlite'] and slow.paths == ['rosbags']
    for a, b in pairs:
        for part in ('pose', 'wrench'):
            x, y = getattr(a, part), getattr(b, part)
            assert x.frame_id == y.frame_id
            for field in ('stamps', 'positions', 'quaternions', 'forces', 'torques'):
                if hasattr(x, field):
                    np.testing.assert_array_equal(getattr(x, field), getattr(y, field))


def pose(ns: int, frame: str, v: np.ndarray) -> Any:
    m = STORE.types
    stamp = m['builtin_interfaces/msg/Time'](sec=ns // 10**9, nanosec=ns % 10**9)
    hdr = m['std_msgs/msg/Header'](stamp=stamp, frame_id=frame)
    p = m['geometry_msgs/msg/Point'](x=v[0], y=v[1], z=v[2])
    q = m['geometry_msgs/msg/Quaternion'](x=v[3], y=v[4], z=v[5], w=v[6])
    return m['geometry_msgs/msg/PoseStamped'](
        header=hdr, pose=m['geometry_msgs/msg/Pose'](position=p, orientation=q)
    )


def write_bag(
    path: Path,
    *,
    seed: int = 1,
    n: int = 3000,
    offset: int = 0,
    compression: CompressionMode | None = None,
) -> Path:
    """A sqlite3 bag of several topics and types, QoS profiles on some, messages written
    out of log-time order with ties (as a merge of recordings writes them)."""
    rng = np.random.default_rng(seed)
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3)
    if compression is not None:
        writer.set_compression(compression, CompressionFormat.ZSTD)
    with writer as w:
        p = w.add_connection('/pose', 'geometry_msgs/msg/PoseStamped', typestore=STORE,
                             offered_qos_profiles=[QOS])  # fmt: skip
        s = w.add_connection('/note', 'std_msgs/msg/String', typestore=STORE)
        o = w.add_connection('/other_pose', 'geometry_msgs/msg/PoseStamped', typestore=STORE)
        rows = []
        for _ in range(n):
            ns = T0 + offset + int(rng.integers(0, n // 2)) * 1_000_000  # ties
            kind = int(rng.integers(0, 3))
            if kind == 1:
                msg: Any = STORE.types['std_msgs/msg/String'](data='x' * int(rng.integers(0, 9)))
                rows.append((s, ns, STORE.serialize_cdr(msg, 'std_msgs/msg/String')))
            else:
                frame = ['world', 'a', 'base_link'][int(rng.integers(0, 3))]
                msg = pose(ns, frame, rng.normal(size=7))
                raw = STORE.serialize_cdr(msg, 'geometry_msgs/msg/PoseStamped')
                rows.append((p if kind == 0 else o, ns, raw))
        for conn, ns, raw in rows:  # in the order drawn: not the log-time order
            w.write(conn, ns, raw)
    return path


def test_a_bag_of_several_topics_out_of_order_with_ties(tmp_path: Path) -> None:
    path = write_bag(tmp_path / 'b')
    got = assert_as_rosbags(path, taken=True)
    logs = [t for _, _, t in got]
    assert logs == sorted(logs) and len(set(logs)) < len(logs)  # ties, in row order
    assert {c for c, _, _ in got} == {0, 1, 2}
    assert_as_rosbags(path, taken=True, start=logs[100], stop=logs[-100])


def test_a_bag_too_large_to_read_at_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = write_bag(tmp_path / 'b')
    monkeypatch.setattr(sqlite_fast, 'WHOLE', 0)  # the query per read, ordered by SQLite
    assert_as_rosbags(path, taken=True)
    assert_as_rosbags(path, taken=True, start=T0 + 10**8, stop=T0 + 10**9)


def metadata(path: Path) -> dict:
    return yaml.safe_load((path / 'metadata.yaml').read_text())


def test_two_files_are_read_in_metadata_order(tmp_path: Path) -> None:
    a = write_bag(tmp_path / 'a', seed=2, n=800)
    b = write_bag(tmp_path / 'b', seed=3, n=900, offset=2 * 10**8)  # overlapping log times
    shutil.move(b / 'b.db3', a / 'b.db3')
    meta, other = metadata(a), metadata(b)['rosbag2_bagfile_information']
    info = meta['rosbag2_bagfile_information']
    info['relative_file_paths'] = ['b.db3', 'a.db3']  # the later file first
    info['message_count'] += other['message_count']
    key = 'topics_with_message_count'
    for t, u in zip(info[key], other[key], strict=True):
        t['message_count'] += u['message_count']
    (a / 'metadata.yaml').write_text(yaml.safe_dump(meta))
    got = assert_as_rosbags(a, taken=True)
    logs = [t for _, _, t in got]
    assert len(got) == 1700 and logs[899] > logs[900]  # file by file, as rosbags reads
    assert logs[:900] == sorted(logs[:900]) and logs[900:] == sorted(logs[900:])


def edited(src: Path, out: Path, old: str, new: str) -> Path:
    shutil.copytree(src, out)
    text = (out / 'metadata.yaml').read_text()
    assert old in text
    (out / 'metadata.yaml').write_text(text.replace(old, new))
    return out


@pytest.mark.parametrize(
    ('old', 'new', 'taken'),
    [
        # the same metadata written otherwise: quoted, more keys, other spellings
        ('storage_identifier: sqlite3', "storage_identifier: 'sqlite3'", True),
        ('storage_identifier: sqlite3', 'storage_identifier: "sqlite3"', True),
        ('  version: 9', '  version: 9\n  extra:\n    a:\n    - 1\n    - "c"\n    b: {}', True),
        ('custom_data: null', 'custom_data: ~', True),
        # outside the subset read without a YAML library: rosbags reads it
        ('storage_identifier: sqlite3', 'storage_identifier: sqlite3  # plugin', False),
        ('  version: 9', '  version: 9\n  extra: {a: [1, 2], b: "c"}', False),
        # a scalar YAML 1.1 and 1.2 read otherwise, an explicit tag, a duplicate key
        ('custom_data: null', 'custom_data: {flag: yes}', False),
        ('custom_data: null', 'custom_data: {n: 012}', False),
        ('custom_data: null', 'custom_data: !!str x', False),
        ('  version: 9', '  version: 9\n  version: 9', False),
        # a type hash that differs from the file's: rosbags reads none of the topic's rows
        ('RIHS01_', 'RIHS01_0', True),
        # QoS written otherwise than in the file: the same for rosbags, perhaps
        ('history: keep_last', 'history: 1', False),
        # a version rosbags does not know, a file that is not there: rosbags says so
        ('  version: 9', '  version: 10', False),
        ('- b.db3', '- c.db3', False),
    ],
)
def test_unusual_metadata(tmp_path: Path, old: str, new: str, taken: bool) -> None:
    path = edited(write_bag(tmp_path / 'b', n=600), tmp_path / 'e', old, new)
    try:
        Reader(path).open()
    except Exception:  # rosbags cannot open it: neither can the fast path, nor does it try
        assert sqlite_fast.open_sqlite(path) is None
        return
    got = assert_as_rosbags(path, taken=taken)
    if old == 'RIHS01_':
        assert not got  # every topic's hash differs: rosbags reads no message
    else:
        assert len(got) == 600


def test_metadata_that_is_not_utf8_is_left_to_rosbags(tmp_path: Path) -> None:
    path = write_bag(tmp_path / 'b', n=50)
    meta = path / 'metadata.yaml'
    meta.write_bytes(meta.read_bytes().replace(b'ros_distro: rosbags', b'ros_distro: \xff'))
    assert sqlite_fast.open_sqlite(path) is None  # no exception: rosbags says what it says
    with pytest.raises(Exception) as rosbags_says:
        Reader(path).open()
    with pytest.raises(bag_reader.BagError, match='cannot read bag'):
        bag_reader.Bag(path)
    assert 'utf-8' in str(rosbags_says.value)


def test_a_compressed_bag_is_left_to_rosbags(tmp_path: Path) -> None:
    path = write_bag(tmp_path / 'b', n=500, compression=CompressionMode.MESSAGE)
    assert sqlite_fast.open_sqlite(path) is None
    assert len(assert_as_rosbags(path, taken=False)) == 500


@pytest.mark.parametrize(
    'text',
    [
        'a: 1\nb:\n- x\n- "y"\n- 0\nc:\n  d: true\n  e: False\n  f: null\n  g: ""\n',
        'a: -1', 'a: 1.5', 'a: 1e3', 'a: 0x1F', 'a: 0o17', 'a: 1_000', 'a: .inf', 'a: on',
        'a: No', 'a: 2024-01-01', 'a: 1:20', "a: '012'", 'a: |\n  two\n  lines\n', 'a: [] ',
        'a: &x 1\nb: *x', 'a: {<<: {b: 1}}', 'a: NULL', 'a: TRUE', 'a: tRue', 'a: "1"',
        "a: 'it''s'", 'a: "x\\ty"', 'a: b c', 'a: b\n  c', 'a:\n- 1\nb: 2', 'a: \t1',
        'a: \ufeffb', '- 1\n- - 2', '[]', 'a:\n  - b: 1\n    c:\n    - 2\n  - 3',
    ],
)  # fmt: skip
def test_metadata_text_read_as_rosbags_reads_it_or_not_at_all(text: str) -> None:
    from ruamel.yaml import YAML

    want = YAML(typ='safe').load(text)
    try:
        got = sqlite_fast._load(text)
    except sqlite_fast._Doubt:
        return
    assert sqlite_fast._same(got, want), (got, want)


def test_metadata_files_edited_at_random_are_read_as_rosbags_reads_them_or_not_at_all(
    tmp_path: Path,
) -> None:
    from ruamel.yaml import YAML

    ruamel = YAML(typ='safe')
    texts = [(BAGS / n / 'metadata.yaml').read_text() for n in SQLITE_BAGS]
    texts.append((write_bag(tmp_path / 'b', n=50) / 'metadata.yaml').read_text())
    for text in texts:  # as written: read
        assert sqlite_fast._same(sqlite_fast._load(text), ruamel.load(text))
    rng = np.random.default_rng(9)
    bits = ['- ', '-', ' ', ':', ': ', '#', "'", '"', '[', ']', '{', '}', 'yes', '012', '1.5',
            '~', 'True', '\t', 'a: b', '- a', '&x', '*x', '!!str', '|', '>', '%', '1_0', '-1',
            '\\n', "''", 'x:', '? ', 'on', '\r', '\x85']  # fmt: skip
    read = 0
    for k in range(3000):
        lines = texts[k % len(texts)].split('\n')
        for _ in range(int(rng.integers(1, 4))):
            i = int(rng.integers(len(lines)))
            j = int(rng.integers(len(lines[i]) + 1))
            op = rng.random()
            if op < 0.4:
                lines[i] = lines[i][:j] + bits[int(rng.integers(len(bits)))] + lines[i][j:]
            elif op < 0.6:
                lines[i] = ' ' + lines[i] if op < 0.5 else lines[i][1:]
            elif op < 0.8:
                lines.insert(i, lines[int(rng.integers(len(lines)))])
            else:
                lines[i] = lines[i][:j] + lines[i][j + 1 :]
        text = '\n'.join(lines)
        try:
            got = sqlite_fast._load(text)
        except sqlite_fast._Doubt:
            continue
        read += 1
        assert sqlite_fast._same(got, ruamel.load(text)), text  # and ruamel reads it too
    assert read > 300  # the subset is not empty
