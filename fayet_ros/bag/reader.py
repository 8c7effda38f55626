"""Reading rosbag2 recordings into arrays: the topics of a bag, its pose and wrench messages
chunk by chunk, its ground truth, its raw messages for a replay, and what a damaged bag
salvaged.

Every read goes through :class:`fayet_ros.bag.source.Source` (indexed MCAP, rosbags, or
salvage from the last message delivered on); all give the same messages in the same order.
A damaged bag is read for what is intact: ``salvaged`` (of a ``Bag``, of a read, or
``salvage_report``) is None for an intact bag, else a :class:`Salvage` that a front end
prints as ``warning:`` and puts in its JSON as ``salvaged``. A message that does not decode
as its type is left out and counted; a read where nothing can be read is a BagError. No
rosbags, mcap or SQLite exception leaves this module.
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Iterator, Sequence
from contextlib import contextmanager, suppress
from itertools import chain, compress
import os
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

import numpy as np

from fayet_ros.bag.arrays import Chunk, InertiaRecord
from fayet_ros.bag.damage import Read, Salvage
from fayet_ros.bag.errors import BagError, TopicInfo, as_path
from fayet_ros.bag.messages import (
    INERTIA_TYPE,
    POSE_TYPE,
    WRENCH_TYPE,
    decode_inertia,
    decode_poses,
    decode_wrenches,
)
from fayet_ros.bag.packed import Packed, concat
from fayet_ros.bag.source import SUFFIXES, Source, storage_files

if TYPE_CHECKING:
    from fayet_ros.bag.mcap_index import Block

__all__ = [
    'Bag',
    'ChunkIterator',
    'bag_path',
    'first_message',
    'iter_chunks',
    'iter_raw',
    'list_topics',
    'read_inertia',
    'salvage_report',
    'time_range',
]

T = TypeVar('T')


def bag_path(path: str | os.PathLike[str]) -> Path:
    """Check that path is a rosbag2 directory (or a bare .mcap / .db3 file).

    A directory without metadata.yaml is taken when it holds storage files (a recorder that
    died before writing it).
    """
    bag = as_path(path)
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


def list_topics(path: str | os.PathLike[str]) -> list[TopicInfo]:
    """Topics of a bag, sorted by name, with message type and count (of a damaged bag: the
    topics of its storage's own records, and the messages that can be read)."""
    with _opened(path) as src:
        return src.topics()


@contextmanager
def _opened(path: str | os.PathLike[str]) -> Iterator[Source]:
    src = Source(bag_path(path))
    try:
        yield src
    finally:
        src.close()


def _chunk_of(
    codes: list[int],
    datas: Sequence[bytes],
    pose_topic: str,
    wrench_topic: str,
    read: Read,
) -> Chunk:
    pose_raw: Sequence[bytes]
    wrench_raw: Sequence[bytes]
    if isinstance(datas, Packed):
        is_wrench = np.array(codes, bool)
        pose_raw, wrench_raw = datas.take(np.flatnonzero(~is_wrench)), datas.take(is_wrench)
    else:
        pose_raw = list(compress(datas, [1 - c for c in codes]))
        wrench_raw = list(compress(datas, codes))
    # a message that does not decode is damage: left out and reported, not the end of the read
    pose, bad, why = decode_poses(pose_raw, pose_topic)
    if bad:
        read.left_out(bad, why)
    wrench, bad, why = decode_wrenches(wrench_raw, wrench_topic)
    if bad:
        read.left_out(bad, why)
    return Chunk(pose, wrench)


class ChunkIterator(Iterator[T]):
    """Chunks of an open bag, chunk_size messages of the topics of code at a time, each made
    by ``make(codes, datas, read)``; closes the bag when exhausted, closed or collected (if
    it owns it).

    ``paths``: the read paths taken so far ('sqlite', 'indexed', 'rosbags', 'salvage');
    ``salvaged``: None, or the :class:`Salvage` of the damage met so far.
    """

    def __init__(
        self,
        src: Source,
        code: dict[str, int],
        make: Callable[[list[int], Sequence[bytes], Read], T],
        chunk_size: int,
        *,
        fast: bool = True,
        owns_source: bool = True,
    ) -> None:
        self._src: Source | None = src
        self._owns_source = owns_source
        self._read = Read()
        self._gen = self._run(src.blocks(code, self._read, fast=fast), make, chunk_size)

    @property
    def paths(self) -> list[str]:
        return self._read.paths

    @property
    def salvaged(self) -> Salvage | None:
        return self._read.salvaged

    def _run(
        self,
        blocks: Iterator[Block],
        make: Callable[[list[int], Sequence[bytes], Read], T],
        size: int,
    ) -> Generator[T, None, None]:
        codes: list[int] = []
        parts: list[Sequence[bytes]] = []  # the bytes of codes' messages, block by block
        read = self._read
        for block_codes, block_datas, _ in blocks:
            codes += block_codes
            parts.append(block_datas)
            while len(codes) >= size:
                datas = _joined(parts)
                yield make(codes[:size], datas[:size], read)
                del codes[:size]
                parts = [datas[size:]]
        if codes:
            yield make(codes, _joined(parts), read)
        if read.undecodable and not read.delivered:  # nothing decodes: not damage, wrong data
            raise BagError(read.why_undecodable)

    def __next__(self) -> T:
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


def _joined(parts: list[Sequence[bytes]]) -> Sequence[bytes]:
    """The messages of parts in one sequence: a Packed if all are (no bytes copied)."""
    if all(isinstance(p, Packed) for p in parts):
        return concat(parts)  # type: ignore[arg-type]  # all Packed
    return list(chain.from_iterable(parts))


def _pose_chunks(
    src: Source, pose_topic: str, wrench_topic: str, chunk_size: int, fast: bool, owns: bool
) -> ChunkIterator[Chunk]:
    def make(codes: list[int], datas: Sequence[bytes], read: Read) -> Chunk:
        return _chunk_of(codes, datas, pose_topic, wrench_topic, read)

    code = {pose_topic: 0, wrench_topic: 1}
    return ChunkIterator(src, code, make, chunk_size, fast=fast, owns_source=owns)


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
) -> ChunkIterator[Chunk]:
    """iter_chunks; fast=False reads through rosbags' own message iteration (reference)."""
    _check_chunk_args(pose_topic, wrench_topic, chunk_size)
    src = Source(bag_path(path))
    try:
        src.check(pose_topic, POSE_TYPE)
        src.check(wrench_topic, WRENCH_TYPE)
    except BaseException:
        src.close()
        raise
    return _pose_chunks(src, pose_topic, wrench_topic, int(chunk_size), fast, True)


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
    raw = first_message(src, topic, INERTIA_TYPE)  # ground truth is written once, at the start
    if raw is None:
        return None
    # the vectorised decoder: no typestore built for one message
    return decode_inertia(raw, topic, lenient=src.reader is None)


def first_message(src: Source, topic: str, msgtype: str) -> bytes | None:
    """The bytes of the first message on topic (None: no such topic, or no message on it
    that can be read); a BagError if topic carries another type."""
    if not src.has(topic):
        return None
    src.check(topic, msgtype)
    raw = None
    # the block reader, not reader.messages(): rosbags' merge decodes every chunk first
    blocks = src.blocks({topic: 0}, Read(), require=False)
    for _, datas, _ in blocks:
        if datas:
            raw = datas[0]
            break
    with suppress(Exception):
        blocks.close()
    return raw


class Bag:
    """One opened bag for several reads (each open parses metadata.yaml again).

    ``with Bag(path) as b: b.topics; b.iter_chunks(...); b.read_inertia(); b.salvaged``.
    A bag whose storage is damaged or cut short opens too: its reads deliver what is intact,
    and ``salvaged`` tells what was met.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = bag_path(path)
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
        it = _pose_chunks(src, pose_topic, wrench_topic, int(chunk_size), True, False)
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
