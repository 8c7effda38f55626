"""The fence around rosbags' internals (fayet_ros.bag.mcap_index): the indexed MCAP path gives what
rosbags' public Reader.messages gives, is taken on the bundled bags, and steps aside (the same
arrays, only slower) when the internals are not what it expects."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_bag import reader_messages

from fayet_ros import bag
from fayet_ros.bag import mcap_index as bag_fast
from fayet_ros.bag import reader as bag_reader
from fayet_ros.bag import source as bag_source

BAGS = Path(__file__).resolve().parents[1] / 'bags'
# the bags of pose and wrench (bags/arm_noisy is a robot stack's: joint states, no /pose)
BUNDLED = sorted(
    p.parent.name
    for p in BAGS.glob('*/metadata.yaml')
    if 'geometry_msgs/msg/PoseStamped' in p.read_text()
)
MCAP_BAGS = sorted(p.parent.name for p in BAGS.glob('*/*.mcap') if p.parent.name in BUNDLED)
TOPICS = {'/pose': 0, '/wrench': 1, '/ground_truth/inertia': 2}


def arrays(chunks: list[bag.Chunk]) -> dict[str, Any]:
    """Every array of the chunks concatenated, and the frame_id and length of each part."""
    out: dict[str, Any] = {}
    for part, names in (
        ('pose', ('stamps', 'positions', 'quaternions')),
        ('wrench', ('stamps', 'forces', 'torques')),
    ):
        parts = [getattr(c, part) for c in chunks]
        for name in names:
            out[f'{part}.{name}'] = np.concatenate([getattr(p, name) for p in parts])
        out[f'{part}.frame_ids'] = [(p.frame_id, len(p)) for p in parts]
    return out


def assert_same(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], list):
            assert a[key] == b[key], key
        else:  # bit for bit, dtype included
            assert a[key].dtype == b[key].dtype, key
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def read(path: Path, fast: bool = True, chunk_size: int = 7000) -> tuple[dict[str, Any], list]:
    it = bag_reader._iter_chunks(path, '/pose', '/wrench', chunk_size, fast=fast)
    chunks = list(it)
    return arrays(chunks), it.paths


def read_open(opened: bag.Bag, chunk_size: int = 7000) -> tuple[dict[str, Any], list]:
    it = opened.iter_chunks(pose_topic='/pose', wrench_topic='/wrench', chunk_size=chunk_size)
    chunks = list(it)
    return arrays(chunks), it.paths


@pytest.fixture(scope='module')
def reference() -> dict[str, dict[str, Any]]:
    """Each bundled bag read through rosbags' public Reader.messages only."""
    return {name: read(BAGS / name, fast=False)[0] for name in BUNDLED}


def test_the_bundled_bags_are_both_storages() -> None:
    assert len(MCAP_BAGS) >= 5
    assert set(BUNDLED) - set(MCAP_BAGS)  # and at least one sqlite3 bag
    assert all(next((BAGS / n).glob('*.db3'), None) for n in set(BUNDLED) - set(MCAP_BAGS))


@pytest.mark.parametrize('name', BUNDLED)
def test_fast_path_equals_public_reader(name: str, reference: dict) -> None:
    got, paths = read(BAGS / name)
    assert paths == (['indexed'] if name in MCAP_BAGS else ['rosbags'])
    assert len(got['pose.stamps']) > 1000 and len(got['wrench.stamps']) > 1000
    assert_same(got, reference[name])
    # every message of the three topics: codes, bytes and log times, in order
    with bag.Bag(BAGS / name) as opened:
        reader = opened._src.reader
        counts = {t.name: t.count for t in opened.topics}
        assert set(TOPICS) <= set(counts)
        blocks = {fast: reader_messages(reader, TOPICS, fast)[0] for fast in (True, False)}
    assert len(blocks[True]) == sum(counts[t] for t in TOPICS)
    assert blocks[True] == blocks[False]


@pytest.mark.parametrize('name', ['payload_damaged', 'paper_1N'])
def test_fast_path_in_a_time_window_equals_public_reader(name: str) -> None:
    # payload_damaged logs messages out of order (chunk time ranges overlap)
    with bag.Bag(BAGS / name) as opened:
        reader = opened._src.reader
        t0, t1 = bag.time_range(BAGS / name)
        third = (t1 - t0) // 3
        for start, stop in [(t0 + third, t0 + 2 * third), (t0 + third, None), (None, t0 + 7)]:
            fast, paths = reader_messages(reader, TOPICS, True, start, stop)
            slow, _ = reader_messages(reader, TOPICS, False, start, stop)
            assert paths == ['indexed']
            assert fast == slow and fast
            assert all((start or 0) <= t < (stop or 2**63) for _, _, t in fast)
        raw = bag.iter_raw(BAGS / name, topics=list(TOPICS), start=t0 + third)
        assert len(list(raw)) == len(reader_messages(reader, TOPICS, False, t0 + third)[0])
        assert raw.paths == ['indexed'] and raw.salvaged is None


@pytest.mark.parametrize('name', MCAP_BAGS)
def test_fast_path_is_taken_on_the_bundled_mcap_bags(name: str) -> None:
    with bag.Bag(BAGS / name) as opened:
        indexed = bag_fast.probe(opened._src.reader)
        assert indexed is not None and indexed.storages[0].chunks
        it = opened.iter_chunks(pose_topic='/pose', wrench_topic='/wrench')
        n = sum(len(c.pose) + len(c.wrench) for c in it)
        assert it.paths == ['indexed']  # and never rosbags' per-message iteration
        assert n == sum(t.count for t in opened.topics if t.name in ('/pose', '/wrench'))
        # the probe's decoded first chunk is used, not decoded a second time
        calls: list[int] = []
        real = bag_fast._chunk_messages

        def counted(st: Any, chunk: Any, channels: list[int]) -> Any:
            calls.append(chunk.chunk_start_offset)
            return real(st, chunk, channels)

        bag_fast._chunk_messages = counted
        try:
            list(opened.iter_chunks(pose_topic='/pose', wrench_topic='/wrench'))
        finally:
            bag_fast._chunk_messages = real
        assert sorted(calls) == sorted(set(calls))
        assert len(calls) == len(indexed.storages[0].chunks)


class Disguised:
    """Stands for a rosbags object; hides some attributes and replaces others (a rosbags
    release whose internals differ). Anything else, and every method, is the real one's."""

    def __init__(self, real: Any, hide: tuple[str, ...] = (), **replace: Any) -> None:
        self._real, self._hide, self._replace = real, hide, replace

    def __getattr__(self, name: str) -> Any:
        if name in self._hide:
            raise AttributeError(name)
        if name in self._replace:
            return self._replace[name]
        return getattr(self._real, name)


def disguise(opened: bag.Bag, monkeypatch: pytest.MonkeyPatch, **storage_change: Any) -> None:
    """Put Disguised stand-ins for the directory reader and its MCAP storage of an open bag,
    and make the fast module take them for rosbags' classes."""
    directory = opened._src.reader.storage
    storage = Disguised(directory.storages[0], **storage_change)
    opened._src.reader.storage = Disguised(directory, storages=[storage])
    monkeypatch.setattr(bag_fast, 'DirectoryReader', Disguised)
    monkeypatch.setattr(bag_fast, 'McapReader', Disguised)


def raises(exc: type[BaseException]) -> Any:
    def call(*_: Any, **__: Any) -> Any:
        raise exc('changed in a newer rosbags')

    return call


@pytest.mark.parametrize(
    'change',
    [
        'import failed',
        'decompress raises AttributeError',
        'decompress returns str',
        'storage has no chunks',
        'storage has no bio',
        'chunk field of another type',
        'chunk offsets mean something else',
        'channel_count counts something else',
    ],
)
def test_unexpected_internals_give_the_same_arrays(
    change: str, monkeypatch: pytest.MonkeyPatch, reference: dict
) -> None:
    path = BAGS / 'payload_noisy'
    with bag.Bag(path) as opened:
        chunks = opened._src.reader.storage.storages[0].chunks
        if change == 'import failed':
            monkeypatch.setattr(bag_fast, 'McapReader', None)
        elif change == 'decompress raises AttributeError':
            monkeypatch.setattr(bag_fast, 'mcap_decompress', raises(AttributeError))
        elif change == 'decompress returns str':
            monkeypatch.setattr(bag_fast, 'mcap_decompress', lambda *_: 'records')
        elif change == 'storage has no chunks':
            disguise(opened, monkeypatch, hide=('chunks',))
        elif change == 'storage has no bio':
            disguise(opened, monkeypatch, hide=('bio',))
        elif change == 'chunk field of another type':
            changed = [c._replace(channel_count=list(c.channel_count.items())) for c in chunks]
            disguise(opened, monkeypatch, chunks=changed)
        elif change == 'chunk offsets mean something else':
            changed = [c._replace(chunk_start_offset=c.chunk_start_offset + 9) for c in chunks]
            disguise(opened, monkeypatch, chunks=changed)
        else:
            changed = [
                c._replace(channel_count={k: 2 * v for k, v in c.channel_count.items()})
                for c in chunks
            ]
            disguise(opened, monkeypatch, chunks=changed)
        assert bag_fast.probe(opened._src.reader) is None
        got, paths = read_open(opened)
        truth = opened.read_inertia()
    assert paths == ['rosbags']
    assert_same(got, reference['payload_noisy'])
    assert truth is not None and truth.mass == bag.read_inertia(path).mass


@pytest.mark.parametrize('exc', [AttributeError, TypeError, KeyError])
def test_internals_failing_mid_read_continue_through_the_public_reader(
    exc: type[Exception], monkeypatch: pytest.MonkeyPatch, reference: dict
) -> None:
    real = bag_fast._chunk_messages
    calls: list[int] = []

    def second_fails(st: Any, chunk: Any, channels: list[int]) -> Any:
        calls.append(1)
        if len(calls) == 2:  # the first chunk is the probe's; the second one fails
            raise exc('changed in a newer rosbags')
        return real(st, chunk, channels)

    monkeypatch.setattr(bag_fast, '_chunk_messages', second_fails)
    for chunk_size in (7000, 13):
        calls.clear()
        got, paths = read(BAGS / 'payload_noisy', chunk_size=chunk_size)
        assert paths == ['indexed', 'rosbags']
        if chunk_size == 7000:
            assert_same(got, reference['payload_noisy'])
        else:  # chunks of 13 messages: the same messages in the same order
            ref = reference['payload_noisy']
            for key in ('pose.stamps', 'wrench.stamps', 'pose.positions', 'wrench.torques'):
                np.testing.assert_array_equal(got[key], ref[key], err_msg=key)


def test_cursor_goes_on_after_ties_without_repeating_or_losing() -> None:
    # ten messages at one log time, delivered in part before the switch
    msgs = [(k % 2, bytes([k]), 100 if 2 <= k < 12 else k) for k in range(15)]
    msgs.sort(key=lambda m: m[2])
    for cut in range(len(msgs) + 1):
        cursor = bag_source.Cursor()
        head = msgs[:cut]
        for i in range(0, cut, 3):  # in blocks of 3
            part = head[i : i + 3]
            logs = np.array([m[2] for m in part], np.int64)
            cursor.advance(([m[0] for m in part], [m[1] for m in part], logs))
        # the other path re-reads from the last log time on, in blocks of 4
        again = [m for m in msgs if cursor.last is None or m[2] >= cursor.last]
        blocks = [
            (
                [m[0] for m in again[i : i + 4]],
                [m[1] for m in again[i : i + 4]],
                np.array([m[2] for m in again[i : i + 4]], np.int64),
            )
            for i in range(0, len(again), 4)
        ]
        rest = [
            (c, d, int(t)) for b in cursor.after(iter(blocks)) for c, d, t in zip(*b, strict=True)
        ]
        assert head + rest == msgs, cut


def test_damage_is_not_hidden_by_the_fallback(tmp_path: Path, reference: dict) -> None:
    # a chunk header zeroed where the index points: damage (other chunks are where the index
    # says), never read around silently by rosbags' public reader, but salvaged and reported
    import shutil

    out = tmp_path / 'b'
    shutil.copytree(BAGS / 'payload_noisy', out)
    data = out / 'payload_noisy.mcap'
    with bag.Bag(out) as opened:
        chunks = opened._src.reader.storage.storages[0].chunks
        first = min(chunks, key=lambda c: c.chunk_start_offset)
    raw = bytearray(data.read_bytes())
    raw[first.chunk_start_offset + 9 : first.chunk_start_offset + 33] = bytes(24)
    data.write_bytes(bytes(raw))
    with bag.Bag(out) as opened:
        with pytest.raises(bag_fast.IndexDamage, match='chunk header'):
            bag_fast.probe(opened._src.reader)
        got, paths = read_open(opened)
        assert paths == ['salvage']
        assert opened.salvaged is not None
        assert 'damaged MCAP chunk header' in opened.salvaged.reason
    ref = reference['payload_noisy']
    # the records of that chunk are read on their own (uncompressed); every message is intact
    for part in ('pose', 'wrench'):
        stamps = got[f'{part}.stamps']
        assert 0.99 * len(ref[f'{part}.stamps']) <= len(stamps) <= len(ref[f'{part}.stamps'])
        assert np.isin(stamps, ref[f'{part}.stamps']).all()


def test_an_intact_read_loads_no_salvage_code() -> None:
    # the salvage readers (and the mcap library) are for damaged bags: an intact read of an
    # indexed bag does not pay for importing them
    import subprocess
    import sys

    code = (
        'import sys\n'
        'from fayet_ros import bag\n'
        f'with bag.Bag({str(BAGS / "payload_noisy")!r}) as b:\n'
        '    b.topics\n'
        "    it = b.iter_chunks(pose_topic='/pose', wrench_topic='/wrench')\n"
        '    n = sum(len(c.pose) for c in it)\n'
        '    assert n > 0 and b.read_inertia() is not None and b.salvaged is None\n'
        "print(' '.join(sorted(sys.modules)))\n"
    )
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True)
    mods = set(out.stdout.split())
    assert 'fayet_ros.bag.mcap_index' in mods and 'fayet_ros.bag.damage' in mods
    assert not {m for m in mods if m == 'fayet_ros.bag.salvage' or m.split('.')[0] == 'mcap'}
