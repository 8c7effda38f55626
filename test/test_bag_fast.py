"""The indexed MCAP path (fayet_ros.bag.mcap_index, on mcap's public summary and chunk index)
gives what rosbags' public Reader.messages gives, is taken on the bundled bags, and steps aside
(the same arrays, only slower) where its files are not the ones rosbags reads."""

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
    assert paths == (['indexed'] if name in MCAP_BAGS else ['sqlite'])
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
def test_fast_path_is_taken_on_the_bundled_mcap_bags(
    name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    with bag.Bag(BAGS / name) as opened:
        indexed = bag_source.indexed_mcap(opened._src.reader)
        assert indexed is not None and indexed.storages[0].chunks
        n_chunks = len(indexed.storages[0].chunks)
        indexed.close()
        it = opened.iter_chunks(pose_topic='/pose', wrench_topic='/wrench')
        n = sum(len(c.pose) + len(c.wrench) for c in it)
        assert it.paths == ['indexed']  # and never rosbags' per-message iteration
        assert n == sum(t.count for t in opened.topics if t.name in ('/pose', '/wrench'))
        # the probe's decoded first chunk is used, not decoded a second time
        calls: list[int] = []
        real = bag_fast._Storage.locate

        def counted(st: Any, chunk: Any, channels: list[int]) -> Any:
            calls.append(chunk.chunk_start_offset)
            return real(st, chunk, channels)

        monkeypatch.setattr(bag_fast._Storage, 'locate', counted)
        list(opened.iter_chunks(pose_topic='/pose', wrench_topic='/wrench'))
        assert sorted(calls) == sorted(set(calls))
        assert len(calls) == n_chunks


@pytest.mark.parametrize('change', ['metadata counts another number', 'a file not in metadata'])
def test_files_rosbags_does_not_read_give_the_same_arrays(
    change: str, tmp_path: Path, reference: dict
) -> None:
    # the indexed path reads the storage files it finds; where their indexes do not count
    # what rosbags will read, it steps aside for rosbags' public reader
    import shutil

    out = tmp_path / 'b'
    shutil.copytree(BAGS / 'payload_noisy', out)
    meta = out / 'metadata.yaml'
    if change == 'metadata counts another number':
        text = meta.read_text()
        assert '- message_count: 6001\n' in text  # /pose's
        meta.write_text(text.replace('- message_count: 6001\n', '- message_count: 5\n'))
    else:  # an unlisted file whose messages rosbags never reads
        shutil.copy(out / 'payload_noisy.mcap', out / 'payload_noisy_7.mcap')
    with bag.Bag(out) as opened:
        assert bag_source.indexed_mcap(opened._src.reader) is None
        got, paths = read_open(opened)
    assert paths == ['rosbags']
    assert_same(got, reference['payload_noisy'])


def test_mcap_index_uses_no_rosbags() -> None:
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(bag_fast))
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    names += [n.module or '' for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert 'mcap.reader' in names and not [n for n in names if n.startswith('rosbags')]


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
        indexed = bag_source.indexed_mcap(opened._src.reader)
        assert indexed is not None
        first = min(indexed.storages[0].chunks, key=lambda c: c.chunk_start_offset)
        indexed.close()
    raw = bytearray(data.read_bytes())
    raw[first.chunk_start_offset + 9 : first.chunk_start_offset + 33] = bytes(24)
    data.write_bytes(bytes(raw))
    with bag.Bag(out) as opened:
        with pytest.raises(bag_fast.IndexDamage, match='chunk header'):
            bag_source.indexed_mcap(opened._src.reader)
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
    # the salvage readers are for damaged bags: an intact read of an indexed bag does not pay
    # for importing them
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
    assert not {m for m in mods if m.startswith('fayet_ros.bag.salvage')}
