"""Damaged and unfinished recordings (fayet_ros.bag.salvage through fayet_ros.bag.reader): what is
intact is read, what was lost is reported, and any mutation of a valid bag gives data or one
BagError, never another exception or a hang."""

from __future__ import annotations

from collections.abc import Callable
import json
from pathlib import Path
import shutil
import signal
from typing import Any

from conftest import BAGS, run_cli
import numpy as np
import pytest
from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer
from support import message_spans

from fayet_ros import bag
from fayet_ros.bag.arrays import PoseArrays, WrenchArrays
from fayet_ros.bag.damage import Salvage
from fayet_ros.bag.errors import BagError
from fayet_ros.bag.reader import (
    iter_chunks,
    iter_raw,
    list_topics,
    read_inertia,
    salvage_report,
    time_range,
)
from fayet_ros.bag.writer import write_bag

T0 = 1_700_000_000_123_456_789
TOPICS = {'pose_topic': '/pose', 'wrench_topic': '/wrench'}


def streams(seconds: float, seed: int) -> tuple[PoseArrays, WrenchArrays]:
    """Pose at 200 Hz and wrench at 1 kHz, random values (the bag layer does not care)."""
    rng = np.random.default_rng(seed)
    npose, nwrench = int(200 * seconds), int(1000 * seconds)
    ps = T0 + np.arange(npose, dtype=np.int64) * 5_000_000 + rng.integers(0, 1000, npose)
    ws = T0 + np.arange(nwrench, dtype=np.int64) * 1_000_000 + 370_000
    q = rng.normal(size=(npose, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    pose = PoseArrays(ps, rng.normal(size=(npose, 3)), q, 'world')
    wrench = WrenchArrays(
        ws, 10 * rng.normal(size=(nwrench, 3)), rng.normal(size=(nwrench, 3)), 'ft'
    )
    return pose, wrench


def make_bag(path: Path, seconds: float, storage: str = 'mcap', seed: int = 1) -> Path:
    pose, wrench = streams(seconds, seed)
    inertia = bag.InertiaRecord(T0, 'body', 2.0, np.array([0.1, 0.0, 0.05]), np.eye(3) * 0.01)
    write_bag(path, pose=pose, wrench=wrench, inertia=inertia, storage=storage)
    return path


def compressed_copy(src: Path, dst: Path, mode: CompressionMode = CompressionMode.STORAGE) -> Path:
    """The same messages in an MCAP bag with zstd-compressed chunks (or messages)."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    writer = Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(mode, CompressionFormat.ZSTD)
    with Reader(src) as reader, writer:
        conns = {
            c.id: writer.add_connection(c.topic, c.msgtype, typestore=store)
            for c in reader.connections
        }
        for conn, t, raw in reader.messages():
            writer.write(conns[conn.id], t, raw)
    return dst


def storage_file(path: Path) -> Path:
    return next(p for p in path.iterdir() if p.suffix in ('.mcap', '.db3'))


def rows(chunks: list[bag.Chunk]) -> list[tuple]:
    """Every message of the chunks as (0 pose | 1 wrench, stamp, values...): the poses in
    bag order, then the wrenches in bag order (independent of where the chunks split)."""
    pose, wrench = [], []
    for c in chunks:
        p, w = c.pose, c.wrench
        pv = np.hstack([p.positions, p.quaternions]).tolist()
        wv = np.hstack([w.forces, w.torques]).tolist()
        pose += [(0, int(t), *v) for t, v in zip(p.stamps.tolist(), pv, strict=True)]
        wrench += [(1, int(t), *v) for t, v in zip(w.stamps.tolist(), wv, strict=True)]
    return pose + wrench


def is_prefix(got: list[tuple], intact: list[tuple]) -> bool:
    """Whether each stream of got is the first part of that stream of intact."""
    return all(
        [r for r in got if r[0] == k]
        == [r for r in intact if r[0] == k][: sum(r[0] == k for r in got)]
        for k in (0, 1)
    )


def read_rows(path: Path) -> tuple[list[tuple], Any]:
    it = iter_chunks(path, **TOPICS)
    chunks = list(it)
    return rows(chunks), it


@pytest.fixture(scope='module')
def twenty(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A 20 s MCAP bag (24 000 pose and wrench messages, three chunks), read intact."""
    path = make_bag(tmp_path_factory.mktemp('twenty') / 'bag', 20.0)
    intact, it = read_rows(path)
    assert it.salvaged is None and it.paths == ['indexed']
    return {'path': path, 'rows': intact, 'spans': message_spans(storage_file(path))}


def damaged_copy(src: Path, dst: Path, mutate: Callable[[bytes], bytes]) -> Path:
    shutil.copytree(src, dst)
    data = storage_file(dst)
    data.write_bytes(mutate(data.read_bytes()))
    return dst


# ---------------------------------------------------------------------------- the cases


@pytest.mark.parametrize('fraction', [0.6, 0.999])
def test_a_cut_recording_yields_what_is_before_the_cut(
    tmp_path: Path, twenty: dict, fraction: float
) -> None:
    size = storage_file(twenty['path']).stat().st_size
    cut = int(fraction * size)
    path = damaged_copy(twenty['path'], tmp_path / 'cut', lambda d: d[:cut])
    before = sum(1 for _, end in twenty['spans'] if end <= cut)
    got, it = read_rows(path)
    print(
        f'cut at {fraction:.1%}: {len(got)} of {before} messages before the cut, '
        f'{len(twenty["rows"])} in all; {it.salvaged}'
    )
    assert len(got) >= 0.9 * before
    if fraction > 0.99:
        assert len(got) >= 0.9 * len(twenty['rows'])
        assert got == twenty['rows']  # only the summary and index were cut: everything is there
    else:
        assert is_prefix(got, twenty['rows'])  # the first part, in order, as written
    assert it.paths == ['salvage']
    s = it.salvaged
    assert isinstance(s, Salvage) and 'cut short' in s.reason
    assert s.messages == len(got)
    assert s.chunks_lost == (0 if fraction > 0.99 else 1)
    assert 0 < s.bytes_skipped < size - cut + 1024  # at most the record the cut went through


def test_4kib_zeroed_in_the_middle_loses_only_those_messages(tmp_path: Path, twenty: dict) -> None:
    size = storage_file(twenty['path']).stat().st_size
    mid = size // 2

    def zero(d: bytes) -> bytes:
        return d[:mid] + bytes(4096) + d[mid + 4096 :]

    path = damaged_copy(twenty['path'], tmp_path / 'zeroed', zero)
    hit = sum(1 for start, end in twenty['spans'] if start < mid + 4096 and end > mid)
    got, it = read_rows(path)
    print(
        f'4 KiB zeroed: {len(got)} of {len(twenty["rows"])} ({hit} messages touched); '
        f'{it.salvaged}'
    )
    assert hit > 10
    # the rest: all but the messages the zeros touched, and the one just before them
    assert len(got) >= len(twenty['rows']) - hit - 1
    intact = set(twenty['rows'])
    assert all(r in intact for r in got)
    order = {r: k for k, r in enumerate(twenty['rows'])}
    assert [order[r] for r in got] == sorted(order[r] for r in got)
    assert it.paths == ['indexed', 'salvage']  # damage met in the middle of the indexed read
    s = it.salvaged
    assert s is not None and s.chunks_lost == 1 and s.messages == len(got)
    assert 4096 <= s.bytes_skipped <= 4096 + 2 * 200
    # the player's reader meets the same damage and goes on the same way
    raw = iter_raw(path, topics=['/pose', '/wrench'])
    assert len(list(raw)) == len(got)
    assert raw.paths == ['indexed', 'salvage'] and raw.salvaged == s  # type: ignore[attr-defined]


def test_a_cut_compressed_chunk_is_read_as_far_as_it_decompresses(
    tmp_path: Path, twenty: dict
) -> None:
    from mcap.records import Chunk, Message
    from mcap.stream_reader import StreamReader, breakup_chunk

    src = compressed_copy(twenty['path'], tmp_path / 'zstd')
    chunks = []  # (file offset, length, messages) of each chunk, with the mcap library
    with open(storage_file(src), 'rb') as f:
        pos = 8
        for rec in StreamReader(f, emit_chunks=True).records:
            if isinstance(rec, Chunk):
                n = sum(isinstance(r, Message) for r in breakup_chunk(rec))
                chunks.append((pos, f.tell() - pos, n, rec.compression))
            pos = f.tell()
    assert len(chunks) >= 3 and chunks[0][3] == 'zstd'
    cut = chunks[1][0] + chunks[1][1] // 2  # half way through the second chunk
    path = damaged_copy(src, tmp_path / 'cut', lambda d: d[:cut])
    got, it = read_rows(path)
    first_chunk = chunks[0][2] - 1  # less the inertia message
    assert is_prefix(got, twenty['rows'])
    assert first_chunk + 1000 < len(got) < first_chunk + chunks[1][2]
    assert it.salvaged is not None and it.salvaged.chunks_lost == 1


def test_a_cut_bag_of_compressed_messages(tmp_path: Path, twenty: dict) -> None:
    src = compressed_copy(twenty['path'], tmp_path / 'msgzstd', CompressionMode.MESSAGE)
    size = storage_file(src).stat().st_size
    path = damaged_copy(src, tmp_path / 'cut', lambda d: d[: int(0.6 * size)])
    got, it = read_rows(path)
    assert it.paths == ['salvage'] and it.salvaged is not None
    assert 0.5 * len(twenty['rows']) < len(got) < 0.7 * len(twenty['rows'])
    assert is_prefix(got, twenty['rows'])


# ---------------------------------------------------------------------------- the API


def test_every_reader_works_on_a_cut_bag_and_reports(tmp_path: Path, twenty: dict) -> None:
    size = storage_file(twenty['path']).stat().st_size
    path = damaged_copy(twenty['path'], tmp_path / 'cut', lambda d: d[: int(0.6 * size)])
    got, it = read_rows(path)
    # metadata.yaml still says 24 000 messages: the counts come from what the file holds
    assert (path / 'metadata.yaml').read_text() == (twenty['path'] / 'metadata.yaml').read_text()
    assert sum(t.count for t in list_topics(twenty['path'])) == len(twenty['rows']) + 1
    topics = {t.name: t for t in list_topics(path)}
    assert topics['/pose'].count == sum(1 for r in got if r[0] == 0)
    assert topics['/wrench'].count == sum(1 for r in got if r[0] == 1)
    assert topics['/ground_truth/inertia'].count == 1
    assert topics['/pose'].msgtype == bag.POSE_TYPE
    truth = read_inertia(path)
    assert truth is not None and truth.mass == 2.0
    start, end = time_range(path)
    assert (start, end) == (min(r[1] for r in got), max(r[1] for r in got) + 1)  # log = stamp
    raw = iter_raw(path, topics=['/pose', '/wrench'])
    messages = list(raw)
    for k, topic in enumerate(['/pose', '/wrench']):  # logged at their stamps
        assert [m[1] for m in messages if m[0] == topic] == [r[1] for r in got if r[0] == k]
    assert [m[1] for m in messages] == sorted(m[1] for m in messages)  # in log-time order
    assert raw.salvaged == it.salvaged  # type: ignore[attr-defined]
    assert salvage_report(path) is not None
    with bag.Bag(path) as opened:
        assert opened.topics  # a pass over the file: it reports already
        assert opened.salvaged is not None and opened.salvaged.messages == len(got) + 1
        chunks = list(opened.iter_chunks(**TOPICS))
        assert rows(chunks) == got
        assert opened.salvaged == it.salvaged
        assert opened.read_inertia() is not None
    # an intact bag reports nothing
    with bag.Bag(twenty['path']) as opened:
        list(opened.iter_chunks(**TOPICS))
        assert opened.salvaged is None
    assert salvage_report(twenty['path']) is None


def test_a_recording_without_metadata_yaml(tmp_path: Path, twenty: dict) -> None:
    # intact file: read as it is, indexed
    whole = tmp_path / 'whole'
    whole.mkdir()
    shutil.copy(storage_file(twenty['path']), whole)
    got, it = read_rows(whole)
    assert got == twenty['rows'] and it.paths == ['indexed'] and it.salvaged is None
    # the recorder died: no metadata.yaml and no summary
    dead = tmp_path / 'dead'
    dead.mkdir()
    data = storage_file(twenty['path']).read_bytes()
    (dead / 'dead_0.mcap').write_bytes(data[: len(data) // 2])
    got, it = read_rows(dead)
    assert 0 < len(got) and is_prefix(got, twenty['rows'])
    assert it.salvaged is not None and 'cut short' in it.salvaged.reason
    # a directory with neither is still no bag
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagError, match=r'not a rosbag2 directory \(no metadata.yaml\)'):
        list_topics(tmp_path / 'empty')


def test_garbage_after_the_magic_is_an_error_not_an_empty_bag(
    tmp_path: Path, twenty: dict
) -> None:
    rng = np.random.default_rng(3)
    path = damaged_copy(
        twenty['path'],
        tmp_path / 'garbage',
        lambda d: d[:8] + rng.integers(0, 256, 50_000, np.uint8).tobytes(),
    )
    for call in (lambda: list_topics(path), lambda: list(iter_chunks(path, **TOPICS))):
        with pytest.raises(BagError, match=r'cannot read bag .* \(damaged or truncated\?\): .*'):
            call()


@pytest.mark.parametrize('where', ['cut', 'pages'])
def test_sqlite_bag_damaged_in_its_tail_or_pages(tmp_path: Path, where: str) -> None:
    src = make_bag(tmp_path / 'src', 8.0, storage='sqlite3')
    intact, _ = read_rows(src)
    size = storage_file(src).stat().st_size
    page = 4096
    if where == 'cut':
        path = damaged_copy(src, tmp_path / 'd', lambda d: d[: int(0.6 * size)])
    else:  # two pages in the middle overwritten with garbage
        at = size // 2 // page * page
        rng = np.random.default_rng(4)
        junk = rng.integers(0, 256, 2 * page, np.uint8).tobytes()
        path = damaged_copy(src, tmp_path / 'd', lambda d: d[:at] + junk + d[at + 2 * page :])
    got, it = read_rows(path)
    print(f'sqlite {where}: {len(got)} of {len(intact)}; {it.salvaged}')
    assert it.salvaged is not None and it.salvaged.messages == len(got)
    assert set(got) <= set(intact)
    if where == 'cut':
        assert 0.3 * len(intact) < len(got) < len(intact)
        assert 'cut short' in it.salvaged.reason
    else:
        assert 0.9 * len(intact) < len(got) < len(intact)
        assert it.salvaged.chunks_lost >= 1


def test_identify_from_a_cut_recording(tmp_path: Path) -> None:
    path = damaged_copy(BAGS / 'payload_noisy', tmp_path / 'cut', lambda d: d[: int(0.6 * len(d))])
    proc = run_cli('fayet_identify', str(path), '--json')
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    e = out['error']
    print(
        f'cut at 60 %: {out["samples"]} samples, mass {100 * e["mass_rel"]:.4f} %, '
        f'com {1e3 * e["com_m"]:.4f} mm, inertia {100 * e["inertia_rel"]:.3f} %'
    )
    # the tolerances of the damaged-bag test (test_damaged.py), on 60 % of the data
    assert e['mass_rel'] <= 2e-3 and e['com_m'] <= 1e-3 and e['inertia_rel'] <= 2e-2
    assert 0.5 * 6000 < out['samples'] < 0.7 * 6000


# ---------------------------------------------------------------------------- fuzz

MUTATIONS = ['bit flips', 'zeroed run', 'truncation', 'duplicated block', 'two of them']


def mutate(data: bytes, kind: str, rng: np.random.Generator) -> bytes:
    n = len(data)
    if kind == 'two of them':
        for k in rng.choice(4, 2, replace=False).tolist():
            data = mutate(data, MUTATIONS[k], rng)
        return data
    if kind == 'bit flips':
        buf = bytearray(data)
        for at in rng.integers(0, n, int(rng.integers(1, 17))).tolist():
            buf[at] ^= 1 << int(rng.integers(8))
        return bytes(buf)
    if kind == 'zeroed run':
        at, length = int(rng.integers(0, n)), int(rng.integers(1, 8193))
        return data[:at] + bytes(min(length, n - at)) + data[at + length :]
    if kind == 'truncation':
        return data[: int(rng.integers(0, n))]
    # a block of the file repeated somewhere else (a write retried at the wrong place)
    a, length, b = int(rng.integers(0, n)), int(rng.integers(1, 16385)), int(rng.integers(0, n))
    return data[:b] + data[a : a + length] + data[b:]


class Hang(Exception):
    pass


def _alarm(*_: Any) -> None:
    raise Hang('no answer within 20 s')


def exercise(path: Path) -> tuple[int, list[str]]:
    """Every reader of the bag layer on path: messages delivered by iter_chunks (or -1) and
    the BagErrors met. Any other exception propagates."""
    errors: list[str] = []
    delivered = -1

    def attempt(call: Callable[[], Any]) -> Any:
        try:
            return call()
        except BagError as err:
            assert '\n' not in str(err)
            errors.append(str(err))
            return None

    got = attempt(lambda: rows(list(iter_chunks(path, **TOPICS))))
    if got is not None:
        delivered = len(got)
    attempt(lambda: list_topics(path))
    attempt(lambda: time_range(path))
    attempt(lambda: read_inertia(path))
    attempt(lambda: list(iter_raw(path, topics=['/pose', '/wrench', '/ground_truth/inertia'])))
    attempt(lambda: salvage_report(path))

    def opened() -> None:
        with bag.Bag(path) as b:
            assert isinstance(b.topics, list)
            list(b.iter_chunks(**TOPICS))
            b.read_inertia()
            s = b.salvaged
            assert s is None or isinstance(s, Salvage)

    attempt(opened)
    return delivered, errors


@pytest.fixture(scope='module')
def fuzz_bases(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, set]]:
    root = tmp_path_factory.mktemp('fuzz')
    bases = {
        'mcap': make_bag(root / 'mcap', 0.5, seed=5),  # one chunk, 600 messages
        'mcap-2chunks': make_bag(root / 'mcap2', 9.0, seed=6),  # 10 800 messages, 2 chunks
        'sqlite3': make_bag(root / 'sqlite3', 0.5, storage='sqlite3', seed=7),
    }
    bases['mcap-zstd'] = compressed_copy(bases['mcap'], root / 'zstd')
    return {name: (path, set(read_rows(path)[0])) for name, path in bases.items()}


def run_fuzz(cases: range, fuzz_bases: dict, tmp_path: Path) -> dict[str, int]:
    small = ['mcap', 'mcap-zstd', 'sqlite3']
    outcome = {'data': 0, 'BagError': 0}
    old = signal.signal(signal.SIGALRM, _alarm)
    try:
        for case in cases:
            rng = np.random.default_rng([2026, case])
            # the big bag is slow to read: one case in eight
            name = 'mcap-2chunks' if case % 8 == 7 else small[case % 3]
            kind = MUTATIONS[case % len(MUTATIONS)]
            base, intact = fuzz_bases[name]
            path = tmp_path / f'case{case}'
            damaged_copy(base, path, lambda d, kind=kind, rng=rng: mutate(d, kind, rng))
            signal.alarm(20)
            try:
                delivered, errors = exercise(path)
            except Exception as err:
                raise AssertionError(f'case {case} ({name}, {kind}): {err!r}') from err
            finally:
                signal.alarm(0)
            if kind == 'truncation':  # a cut never makes up a message
                assert set(read_rows(path)[0]) <= intact if delivered > 0 else True, case
            outcome['data' if delivered >= 0 else 'BagError'] += 1
            shutil.rmtree(path)
    finally:
        signal.signal(signal.SIGALRM, old)
    return outcome


def test_fuzz_data_or_one_bag_error(fuzz_bases: dict, tmp_path: Path) -> None:
    outcome = run_fuzz(range(300), fuzz_bases, tmp_path)
    print(f'fuzz, 300 cases: {outcome}')
    assert outcome['data'] > 150  # most damage leaves something to read


@pytest.mark.slow
def test_fuzz_many_more_cases(
    fuzz_bases: dict, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    # about 4 minutes: only when asked for (pytest -m slow), not in the default suite
    if 'slow' not in (request.config.getoption('markexpr') or ''):
        pytest.skip('3000 fuzz cases: run with -m slow')
    outcome = run_fuzz(range(300, 3300), fuzz_bases, tmp_path)
    print(f'fuzz, 3000 cases: {outcome}')
    assert outcome['data'] > 1500


def test_fayet_identify_and_fayet_play_say_what_was_salvaged(tmp_path):
    # the recorder died: the first 60 % of the noisy payload's mcap, no summary, no index
    import json
    import shutil

    from support import BAGS, run_cli

    cut = tmp_path / 'cut'
    shutil.copytree(BAGS / 'payload_noisy', cut)
    mcap = next(cut.glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: int(0.6 * len(data))])
    proc = run_cli('fayet_identify', str(cut), '--json')
    assert proc.returncode == 0, proc.stderr
    warnings = [line for line in proc.stderr.splitlines() if line.startswith('warning: ')]
    assert len(warnings) == 1 and 'bag damaged' in warnings[0], proc.stderr
    out = json.loads(proc.stdout)
    assert set(out['salvaged']) == {'reason', 'messages', 'bytes_skipped', 'chunks_lost'}
    assert out['salvaged']['messages'] > 0.9 * 0.6 * 36001
    e = out['error']  # within the clean bag's accuracy bars
    assert e['mass_rel'] <= 1e-3 and e['com_m'] <= 0.5e-3 and e['inertia_rel'] <= 1e-2, e
    play = run_cli('fayet_play', str(cut), '--rate', '0', '--quiet', '--wait-subscribers', '0')
    assert play.returncode == 0, play.stderr
    assert any(line.startswith('warning: bag damaged') for line in play.stderr.splitlines())


# ---------------------------------------------------------------------------- order and pages


def topic_by_topic_copy(src: Path, dst: Path, storage: str, first: str) -> Path:
    """The messages of src written topic ``first`` first, then the others (as a converter or a
    merge of bags writes them): the file's order is not the log-time order."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    plugin = StoragePlugin.SQLITE3 if storage == 'sqlite3' else StoragePlugin.MCAP
    with Reader(src) as reader, Writer(dst, version=9, storage_plugin=plugin) as writer:
        conns = {
            c.id: writer.add_connection(c.topic, c.msgtype, typestore=store)
            for c in reader.connections
        }
        messages = sorted(reader.messages(), key=lambda m: m[0].topic != first)  # stable
        for conn, t, raw in messages:
            writer.write(conns[conn.id], t, raw)
    return dst


ALL_TOPICS = ['/pose', '/wrench', '/ground_truth/inertia']


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_salvage_gives_bag_order_whatever_the_order_of_the_file(
    tmp_path: Path, storage: str
) -> None:
    # 30 s: the wrench stream alone fills the first two MCAP chunks (SQLite: 4096 rows)
    src = make_bag(tmp_path / 'src', 30.0, storage=storage)
    by_topic = topic_by_topic_copy(src, tmp_path / 'by_topic', storage, first='/wrench')
    intact = list(iter_raw(by_topic, topics=ALL_TOPICS))
    assert [m[1] for m in intact] == sorted(m[1] for m in intact)  # rosbags' read: bag order
    size = storage_file(by_topic).stat().st_size
    at = size // 4 // 4096 * 4096  # in the first chunk: the salvage takes over early
    path = damaged_copy(
        by_topic, tmp_path / 'zeroed', lambda d: d[:at] + bytes(4096) + d[at + 4096 :]
    )
    raw = iter_raw(path, topics=ALL_TOPICS)
    got = list(raw)
    print(f'{storage}, topic by topic, 4 KiB zeroed: {len(got)} of {len(intact)}; {raw.salvaged}')  # type: ignore[attr-defined]
    assert raw.paths[-1] == 'salvage'  # type: ignore[attr-defined]
    logs = [m[1] for m in got]
    assert logs == sorted(logs)
    assert len(set(got)) == len(got) and set(got) <= set(intact)  # none twice, none made up
    # at most the rows or records the zeroed 4 KiB held, and the record just before
    assert len(got) >= len(intact) - 4096 // min(len(m[2]) for m in intact) - 2


def leaf_rows(db: Path, table: str = 'messages') -> tuple[int, list[tuple[int, int, str]]]:
    """Page size and (page, cells, kind) of each page of a table's b-tree, by SQLite's own
    account of the intact file (its dbstat table)."""
    import sqlite3

    con = sqlite3.connect(f'file:{db}?mode=ro', uri=True)
    try:
        size = con.execute('PRAGMA page_size').fetchone()[0]
        pages = con.execute(
            'SELECT pageno, ncell, pagetype, path FROM dbstat WHERE name = ?', (table,)
        ).fetchall()
    finally:
        con.close()
    return size, pages


@pytest.mark.parametrize('fraction', [0.4, 0.47, 0.55])
def test_a_cut_sqlite_bag_gives_the_rows_of_its_pages_before_the_cut(
    tmp_path: Path, fraction: float
) -> None:
    # the bundled 30 s bag: its b-tree's interior pages lie at 58 % of the file
    src = BAGS / 'payload_world_noisy'
    db = storage_file(src)
    page, pages = leaf_rows(db)
    cut = int(fraction * db.stat().st_size)
    leaves = [(p, n) for p, n, kind, _ in pages if kind == 'leaf']
    before = sum(n for p, n in leaves if p * page <= cut)  # pages wholly before the cut
    across = sum(n for p, n in leaves if (p - 1) * page < cut < p * page)
    path = damaged_copy(src, tmp_path / 'cut', lambda d: d[:cut])
    intact = set(iter_raw(src, topics=ALL_TOPICS))
    raw = iter_raw(path, topics=ALL_TOPICS)
    got = list(raw)
    s = raw.salvaged  # type: ignore[attr-defined]
    print(f'sqlite cut at {fraction:.0%}: {len(got)} rows, {before} on the pages before; {s}')
    assert set(got) <= intact and len(set(got)) == len(got)
    assert before <= len(got) <= before + across
    assert [m[1] for m in got] == sorted(m[1] for m in got)
    assert s is not None and 'cut short' in s.reason and s.messages == len(got)


def test_identify_from_a_cut_sqlite_bag(tmp_path: Path) -> None:
    path = damaged_copy(
        BAGS / 'payload_world_noisy', tmp_path / 'cut', lambda d: d[: int(0.45 * len(d))]
    )
    proc = run_cli('fayet_identify', str(path), '--json', '--wrench-frame', 'world')
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    e = out['error']
    # the tolerances of the damaged-bag test (test_damaged.py), on 45 % of the data
    assert e['mass_rel'] <= 2e-3 and e['com_m'] <= 1e-3 and e['inertia_rel'] <= 2e-2
    assert 0.35 * 6000 < out['samples'] < 0.5 * 6000
    assert out['salvaged']['messages'] > 0.4 * 36001


@pytest.mark.parametrize('where', ['root', 'interior', 'header'])
def test_sqlite_pages_sqlite_cannot_reach_are_read(tmp_path: Path, where: str) -> None:
    """A zeroed interior page (the b-tree's root, or one below it) or a zeroed first page
    (the file header and the schema): SQLite reaches none or half of the rows, yet every row
    is on a leaf page, intact."""
    src = BAGS / 'payload_world_noisy'
    db = storage_file(src)
    page, pages = leaf_rows(db)
    interior = {path: p for p, _, kind, path in pages if kind == 'internal'}
    number = {'root': interior['/'], 'interior': interior['/000/'], 'header': 1}[where]
    at = (number - 1) * page
    path = damaged_copy(src, tmp_path / 'd', lambda d: d[:at] + bytes(page) + d[at + page :])
    intact = list(iter_raw(src, topics=ALL_TOPICS))
    raw = iter_raw(path, topics=ALL_TOPICS)
    got = list(raw)
    print(f'sqlite, {where} page zeroed: {len(got)} of {len(intact)}; {raw.salvaged}')  # type: ignore[attr-defined]
    assert got == intact
    assert raw.salvaged is not None and raw.salvaged.chunks_lost == 0  # type: ignore[attr-defined]


def test_sqlite_rows_with_overflow_pages(tmp_path: Path) -> None:
    """Messages larger than a page continue on overflow pages: read whole from the pages when
    SQLite cannot reach them, and left out when their chain is broken."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    src = make_bag(tmp_path / 'src', 2.0, storage='sqlite3')
    big = tmp_path / 'big'
    sizes = [3_000, 5_000, 20_000, 70_000]
    with Reader(src) as reader, Writer(big, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        conns = {
            c.id: w.add_connection(c.topic, c.msgtype, typestore=store) for c in reader.connections
        }
        blob = w.add_connection('/blob', 'std_msgs/msg/String', typestore=store)
        for k, (conn, t, raw) in enumerate(reader.messages()):
            w.write(conns[conn.id], t, raw)
            if k % 500 == 250 and sizes:
                text = ''.join(chr(97 + (i * 7 + k) % 26) for i in range(sizes.pop(0)))
                msg = store.types['std_msgs/msg/String'](data=text)
                w.write(blob, t, bytes(store.serialize_cdr(msg, 'std_msgs/msg/String')))
    db = storage_file(big)
    page, pages = leaf_rows(db)
    chains: dict[str, list[tuple[int, int]]] = {}
    for p, _, kind, path in pages:
        if kind == 'overflow':  # path: the cell's, '+', the page's place in its chain
            cell, _, k = path.partition('+')
            chains.setdefault(cell, []).append((int(k, 16), p))
    assert sorted(map(len, chains.values())) == [1, 4, 17]  # 5, 20, 70 kB; 3 kB fits a page
    root = next(p for p, _, kind, path in pages if path == '/')
    intact = list(iter_raw(big, topics=['/blob', *ALL_TOPICS]))

    def zero(d: bytes, numbers: list[int]) -> bytes:
        for number in numbers:
            at = (number - 1) * page
            d = d[:at] + bytes(page) + d[at + page :]
        return d

    # SQLite reaches no row (the root zeroed): every row from its pages, overflow included
    path = damaged_copy(big, tmp_path / 'root', lambda d: zero(d, [root]))
    got = list(iter_raw(path, topics=['/blob', *ALL_TOPICS]))
    assert got == intact
    # and the first overflow page of the 20 kB message zeroed too: that message is lost
    broken = next(dict(c)[0] for c in chains.values() if len(c) == 4)
    path = damaged_copy(big, tmp_path / 'chain', lambda d: zero(d, [root, broken]))
    raw = iter_raw(path, topics=['/blob', *ALL_TOPICS])
    got = list(raw)
    lost = [m for m in intact if m not in got]
    assert len(lost) == 1 and lost[0][0] == '/blob' and len(lost[0][2]) > 20_000
    assert got == [m for m in intact if m != lost[0]]
    assert 'lost with overflow pages' in str(salvage_report(path))


# ---------------------------------------------------------------------------- robot stacks


@pytest.fixture(scope='module')
def arm_bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A simulated arm recorded as a robot stack does, with joint states and with /tf."""
    from fayet_ros import sim
    from fayet_ros.pipeline.recordings import write_arm_recording

    rec = sim.arm_experiment(duration=20.0, noise=sim.ARM_NOISY, rng=np.random.default_rng(5))
    folder = tmp_path_factory.mktemp('arm')
    write_arm_recording(rec, str(folder / 'joint_states'))
    write_arm_recording(rec, str(folder / 'tf'), tf=True)
    return {'joint_states': folder / 'joint_states', 'tf': folder / 'tf'}


def zero_middle(data: bytes) -> bytes:
    mid = len(data) // 2
    return data[:mid] + bytes(4096) + data[mid + 4096 :]


@pytest.mark.parametrize('damage', ['cut', 'zeroed'])
@pytest.mark.parametrize('kind', ['joint_states', 'tf'])
def test_a_damaged_robot_bag_is_salvaged_like_a_pose_bag(
    tmp_path: Path, arm_bags: dict[str, Path], kind: str, damage: str
) -> None:
    # the same reader as pose bags: the recorder died (60 % of the file, no summary, no
    # index) or 4 KiB of a chunk zeroed; what is intact is identified, the damage reported
    intact = arm_bags[kind]
    mutate = (lambda d: d[: int(0.6 * len(d))]) if damage == 'cut' else zero_middle
    path = damaged_copy(intact, tmp_path / 'damaged', mutate)
    args = ['--joint-states', '/joint_states'] if kind == 'joint_states' else ['--tf']
    proc = run_cli('fayet_identify', str(path), '--json', *args)
    assert proc.returncode == 0, proc.stderr
    warnings = [line for line in proc.stderr.splitlines() if line.startswith('warning: ')]
    assert any('bag damaged' in w for w in warnings), proc.stderr
    out = json.loads(proc.stdout)
    assert set(out['salvaged']) == {'reason', 'messages', 'bytes_skipped', 'chunks_lost'}
    read = (
        {'/wrench', '/joint_states'}
        if kind == 'joint_states'
        else {'/wrench', '/tf', '/tf_static'}
    )
    total = sum(t.count for t in list_topics(intact) if t.name in read)
    low, high = (0.5, 0.7) if damage == 'cut' else (0.5, 1.0)  # a zstd chunk lost: ~1/5
    assert low * total < out['salvaged']['messages'] < high * total
    assert out['salvaged']['chunks_lost'] >= (damage == 'zeroed')  # a cut may end a chunk
    e = out['error']  # the truth is in the bag: the estimate is one of the payload
    assert e['mass_rel'] <= 0.05 and e['com_m'] <= 0.01, e
    chunks = bag.iter_robot_chunks(
        path,
        wrench_topic='/wrench',
        joint_states_topic='/joint_states' if kind == 'joint_states' else None,
        tf=kind == 'tf',
    )
    assert sum(len(c.wrench) for c in chunks) > 0
    assert chunks.salvaged is not None and chunks.paths[-1] == 'salvage'
