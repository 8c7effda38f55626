"""Where a read of a bag gets its messages, in bag order: rosbags, or salvage.

:mod:`fayet_ros.bag.reader` (arrays, decoding, the public API) reads every bag through
:class:`Source`: a bag that rosbags opens is read through rosbags (:func:`reader_blocks`: the
indexed MCAP path of :mod:`fayet_ros.bag.mcap_index` where it applies, else rosbags' public
``Reader.messages``); where rosbags cannot open the storage, or a read meets damage, the
storage files are read by :mod:`fayet_ros.bag.salvage`, after the messages already delivered
(:class:`Cursor`). A :class:`Read` holds what one read met (its paths and its tally).

A block is (topic codes, CDR bytes, log times [ns] as int64) of consecutive messages.
"""

from __future__ import annotations

from collections.abc import Generator, Iterator
from contextlib import suppress
from itertools import islice
import os
from pathlib import Path
import re
import sys
from typing import TYPE_CHECKING, Any

import numpy as np

from fayet_ros.bag.damage import Read
from fayet_ros.bag.errors import BagError, TopicInfo, read_failed
from fayet_ros.bag.messages import MAX_LOG_NS
from fayet_ros.errors import one_line

if TYPE_CHECKING:
    from rosbags.rosbag2 import Reader
    from typing_extensions import TypeIs

    from fayet_ros.bag.damage import Tally
    from fayet_ros.bag.mcap_index import Block, IndexedMcap
    from fayet_ros.bag.salvage import RawBlock
    from fayet_ros.bag.salvage_mcap import McapFile
    from fayet_ros.bag.salvage_sqlite import SqliteFile
    from fayet_ros.bag.sqlite_fast import SqliteBag

__all__ = ['Cursor', 'Source', 'indexed_mcap', 'reader_blocks', 'storage_files']

SUFFIXES = ('.mcap', '.db3')


def storage_files(bag: Path) -> list[Path]:
    """The storage files of a bag: the file itself, or a directory's .mcap / .db3 files in the
    order rosbag2 numbers them (name_0, name_1, ...)."""
    if not bag.is_dir():
        return [bag]

    def order(p: Path) -> tuple[str, int, str]:
        stem, _, number = p.stem.rpartition('_')
        return (stem, int(number), p.name) if number.isdigit() else (p.stem, -1, p.name)

    return sorted((p for p in bag.iterdir() if p.suffix in SUFFIXES and p.is_file()), key=order)


def _rosbags_reader(path: Path) -> Reader:
    from rosbags.rosbag2 import Reader  # not for the bags of the sqlite3 path

    reader = Reader(path)
    reader.open()
    return reader


def _opens(path: Path) -> bool:
    """Whether rosbags opens one storage file on its own."""
    try:
        _rosbags_reader(path).close()
    except Exception:
        return False
    return True


class Scan:
    """Every salvageable message of a damaged bag counted: topics, log time range, report."""

    def __init__(self, topics: list[TopicInfo], start: int, end: int, read: Read) -> None:
        self.topics, self.start, self.end, self.read = topics, start, end, read


class Source:
    """An opened bag: a healthy sqlite3 bag directory opened by
    :mod:`fayet_ros.bag.sqlite_fast`, else a rosbags Reader, or, when rosbags cannot open its
    storage (damaged, cut short, no metadata.yaml), the storage files read by
    :mod:`fayet_ros.bag.salvage`."""

    def __init__(self, bag: Path) -> None:
        self.bag = bag
        self.reader: Reader | SqliteBag | None = None
        self.damage: str | None = None  # why the storage is salvaged from the start
        self.per_message_zstd = False  # metadata says: compression_mode message
        self.files = storage_files(bag)
        self._scan: Scan | None = None
        if self.files and all(f.suffix == '.db3' for f in self.files):
            from fayet_ros.bag.sqlite_fast import open_sqlite

            self.reader = open_sqlite(bag)
            if self.reader is not None:
                return
        try:
            self.reader = _rosbags_reader(bag)
            return
        except Exception as err:  # ReaderError, OSError, struct.error, apsw errors ...
            failure: BaseException = err
        self.per_message_zstd = _per_message_zstd(bag)
        if not self.files or any(f.suffix not in SUFFIXES for f in self.files):
            raise read_failed(bag, failure) from failure
        if bag.is_dir() and (bag / 'metadata.yaml').is_file():
            if all(_opens(f) for f in self.files):
                raise read_failed(bag, failure) from failure  # metadata.yaml is at fault
            self.damage = f'rosbags cannot open it: {self._short(failure)}'
        elif bag.is_dir():
            if len(self.files) == 1 and _opens(self.files[0]):
                self.reader = _rosbags_reader(self.files[0])  # whole; only metadata.yaml lost
                return
            self.damage = 'no metadata.yaml (recording not closed?)'
        else:
            self.damage = f'rosbags cannot open it: {self._short(failure)}'

    def _short(self, err: BaseException) -> str:
        """err in one line, the bag's own path left out of it."""
        text = one_line(err)
        return text.replace(str(self.bag) + os.sep, '').replace(str(self.bag), '')

    def close(self) -> None:
        reader, self.reader = self.reader, None
        if reader is not None:
            with suppress(Exception):
                reader.close()

    # ------------------------------------------------------------------ topics

    def scan(self) -> Scan:
        """(Damaged bags) one pass over every message: topics and counts from the storage's
        own Schema / Channel (or topics table) records, log time range, report."""
        if self._scan is None:
            read = Read()
            counts: dict[tuple[str, str], int] = {}
            start, end = MAX_LOG_NS, 0
            readers: list[Any] = []
            for keys, _, logs in self._salvage_blocks(read, readers):
                for key in keys:
                    counts[key] = counts.get(key, 0) + 1
                read.delivered += len(keys)
                start = min(start, int(logs.min()))
                end = max(end, int(logs.max()) + 1)
            for rd in readers:
                for key in rd.channels.values():
                    counts.setdefault(key, 0)
            if not counts:  # damage is not an empty bag
                reason = read.salvaged.reason if read.salvaged else ''
                raise read_failed(self.bag, f'no topic can be read; {reason}')
            self._scan = Scan(topic_infos(counts), start, end, read)
        return self._scan

    def topics(self) -> list[TopicInfo]:
        if self.reader is not None:
            return _topics(self.reader)
        return self.scan().topics

    def check(self, topic: str, msgtype: str) -> None:
        """BagError unless the bag has topic, carrying msgtype only."""
        topics = self.topics()
        info = next((t for t in topics if t.name == topic), None)
        if info is None:
            have = ', '.join(f'{t.name} ({t.msgtype})' for t in topics) or 'none'
            damage = f' (damaged: {self.damage})' if self.reader is None else ''
            raise BagError(
                f'no topic {topic!r} in bag {str(self.bag)!r}{damage}; topics in the bag: {have}'
            )
        if info.msgtype != msgtype:
            raise BagError(
                f'topic {topic!r} in bag {str(self.bag)!r}: expected {msgtype}, got {info.msgtype}'
            )

    def has(self, topic: str) -> bool:
        return any(t.name == topic for t in self.topics())

    def time_range(self) -> tuple[int, int]:
        if self.reader is not None:
            return int(self.reader.start_time), int(self.reader.end_time)
        scan = self.scan()
        return scan.start, scan.end

    # ------------------------------------------------------------------ messages

    def blocks(
        self,
        code: dict[str, int],
        read: Read,
        *,
        fast: bool = True,
        start: int | None = None,
        stop: int | None = None,
        require: bool = True,
    ) -> Generator[Block, None, None]:
        """Blocks of the messages of the topics in code (topic -> code) in bag order, log
        times in [start, stop).

        Through rosbags (the indexed MCAP path where it applies, see
        :mod:`fayet_ros.bag.mcap_index`), and where that meets damage, or the storage could not be
        opened, through :mod:`fayet_ros.bag.salvage`, after the messages already delivered.
        require: a salvage that delivers no message at all is a BagError (damage is not an empty
        bag).
        """
        cursor = Cursor()
        if self.reader is not None:
            try:
                for block in reader_blocks(
                    self.reader, code, read, cursor, fast=fast, start=start, stop=stop
                ):
                    read.delivered += len(block[0])
                    yield block
                return
            except _Damage as err:
                read.damaged(str(err))
        else:
            read.damaged(str(self.damage))
        read.paths.append('salvage')
        lo = -1 if start is None else start
        hi = MAX_LOG_NS + 1 if stop is None else stop
        salvaged = self._salvage_blocks(read, [])
        for block in cursor.after(_wanted(salvaged, code, lo, hi)):
            read.delivered += len(block[0])
            yield block
        if require and not read.delivered:
            reason = read.salvaged.reason if read.salvaged else ''
            raise read_failed(
                self.bag, f'no intact message on {", ".join(sorted(code))}; {reason}'
            )

    def _salvage_blocks(self, read: Read, readers: list[Any]) -> Iterator[RawBlock]:
        from fayet_ros.bag.salvage import SalvageError, unzstd  # only for damaged bags

        tally = read.tally if read.tally is not None else read.damaged(str(self.damage))
        if self.reader is not None:
            self.per_message_zstd = _per_message_zstd(self.bag)
        for path in self.files:
            rd = _salvage_reader(path, tally)
            readers.append(rd)
            try:
                blocks = rd.blocks()
                yield from unzstd(blocks, tally) if self.per_message_zstd else blocks
            except SalvageError as err:
                raise read_failed(self.bag, f'{"; ".join(tally.reasons)}; {err}') from err
            except OSError as err:
                raise read_failed(self.bag, err) from err


def _salvage_reader(path: Path, tally: Tally) -> McapFile | SqliteFile:
    """The salvage reader of a storage file, by its suffix."""
    from fayet_ros.bag.salvage import SalvageError

    if path.suffix == '.mcap':
        from fayet_ros.bag.salvage_mcap import McapFile

        return McapFile(path, tally)
    if path.suffix == '.db3':
        from fayet_ros.bag.salvage_sqlite import SqliteFile

        return SqliteFile(path, tally)
    raise SalvageError(f'cannot salvage {path.name}: expected a .mcap or .db3 file')


def _per_message_zstd(bag: Path) -> bool:
    """Whether metadata.yaml says each message's data is zstd-compressed on its own (the
    YAML is not parsed: this is for bags rosbags cannot open, whose metadata may be bad)."""
    meta = bag / 'metadata.yaml'
    try:
        text = meta.read_text(errors='replace') if meta.is_file() else ''
    except OSError:
        return False
    return re.search(r'^\s*compression_mode:\s*[\'"]?message', text, re.I | re.M) is not None


def topic_infos(counts: dict[tuple[str, str], int]) -> list[TopicInfo]:
    types: dict[str, set[str]] = {}
    per_topic: dict[str, int] = {}
    for (topic, msgtype), n in counts.items():
        types.setdefault(topic, set()).add(msgtype)
        per_topic[topic] = per_topic.get(topic, 0) + n
    return [
        TopicInfo(name, ' | '.join(sorted(types[name])), per_topic[name]) for name in sorted(types)
    ]


def _topics(reader: Reader | SqliteBag) -> list[TopicInfo]:
    return topic_infos(_counts(reader))


def _counts(reader: Reader | SqliteBag) -> dict[tuple[str, str], int]:
    counts: dict[tuple[str, str], int] = {}
    for conn in reader.connections:
        key = (conn.topic, conn.msgtype)
        counts[key] = counts.get(key, 0) + conn.msgcount
    return counts


def _wanted(blocks: Iterator[RawBlock], code: dict[str, int], lo: int, hi: int) -> Iterator[Block]:
    """Salvaged blocks narrowed to the topics of code and log times in [lo, hi)."""
    for keys, datas, logs in blocks:
        keep = [i for i, k in enumerate(keys) if k[0] in code]
        if len(keep) != len(keys) or lo >= 0 or hi <= MAX_LOG_NS:
            keep = [i for i in keep if lo <= logs[i] < hi]
            if not keep:
                continue
            yield [code[keys[i][0]] for i in keep], [datas[i] for i in keep], logs[keep]
        else:
            yield [code[k[0]] for k in keys], datas, logs


class _Damage(Exception):
    """The storage is damaged where rosbags or the indexed path read it (one line)."""


class Cursor:
    """How far a read in bag order (log time, then file order) has got: the last log time
    delivered and the messages delivered at it, so that a read of the same bag by another
    path can go on after them without repeating or losing one."""

    def __init__(self) -> None:
        self.last: int | None = None
        self.at_last: list[tuple[int, bytes]] = []

    def advance(self, block: Block) -> None:
        codes, datas, logs = block
        if not len(logs):
            return
        last = int(logs[-1])
        k = int(np.searchsorted(logs, last))  # the first at the last log time (logs sorted)
        tied = list(zip(codes[k:], datas[k:], strict=True))
        if k == 0 and last == self.last:
            self.at_last += tied
        else:
            self.last, self.at_last = last, tied

    def after(self, blocks: Iterator[Block]) -> Iterator[Block]:
        """The messages of blocks (a read of the same bag in bag order) not yet delivered;
        the cursor follows them."""
        last, todo = self.last, list(self.at_last)
        for codes, datas, logs in blocks:
            if last is not None and len(logs) and logs.min() <= last:
                keep = []
                for i, (c, d, t) in enumerate(zip(codes, datas, logs.tolist(), strict=True)):
                    if t < last or t == last and (c, d) in todo:
                        if t == last:
                            todo.remove((c, d))
                        continue
                    keep.append(i)
                codes = [codes[i] for i in keep]
                datas = [datas[i] for i in keep]
                logs = logs[keep]
            if len(logs):
                if last is not None and logs[-1] > last and not todo:
                    last = None  # past the delivered ones: the rest is all new
                block = (codes, datas, logs)
                self.advance(block)
                yield block


def indexed_mcap(
    reader: Reader | SqliteBag, wanted: dict[tuple[str, str], int] | None = None
) -> IndexedMcap | None:
    """The indexed MCAP path for the files of an open reader, or None where it does not
    apply (see :func:`fayet_ros.bag.mcap_index.probe`)."""
    if reader.compression_mode:
        return None  # each message (or each file) compressed on its own
    files = storage_files(Path(str(reader.path)))
    if not _mcap_only(files):
        return None
    from fayet_ros.bag import mcap_index

    counts = {key: n for key, n in _counts(reader).items() if n}
    return mcap_index.probe(files, counts, wanted)


def _mcap_only(files: list[Path]) -> bool:
    """Whether the indexed MCAP path can apply (the mcap library stays unloaded for SQLite)."""
    return bool(files) and all(p.suffix == '.mcap' for p in files)


def reader_blocks(
    reader: Reader | SqliteBag,
    code: dict[str, int],
    read: Read,
    cursor: Cursor,
    *,
    fast: bool = True,
    start: int | None = None,
    stop: int | None = None,
) -> Iterator[Block]:
    """Blocks of the topics of code: the sqlite3 path of :mod:`fayet_ros.bag.sqlite_fast` or
    the indexed MCAP path of :mod:`fayet_ros.bag.mcap_index` where it applies, else rosbags'
    public ``Reader.messages``. fast=False forces ``Reader.messages`` (the reference the fast
    paths are tested against). Damage raises _Damage; the cursor follows what was delivered."""
    if _is_sqlite(reader):
        if fast:
            yield from _sqlite_blocks(reader, code, read, cursor, start, stop)
            return
        reference = _rosbags_reader(reader.path)
        try:
            yield from reader_blocks(reference, code, read, cursor, start=start, stop=stop)
        finally:
            reference.close()
        return
    conns = [c for c in reader.connections if c.topic in code]
    if fast and _mcap_only(storage_files(Path(str(reader.path)))):
        from fayet_ros.bag.mcap_index import IndexDamage

        wanted = {(c.topic, c.msgtype): code[c.topic] for c in conns}
        try:
            indexed = indexed_mcap(reader, wanted)
        except IndexDamage as err:
            raise _Damage(one_line(err)) from err
        if indexed is not None:
            read.paths.append('indexed')
            try:
                for block in indexed.blocks(wanted, start, stop):
                    cursor.advance(block)
                    yield block
                return
            except IndexDamage as err:
                raise _Damage(one_line(err)) from err
            finally:
                indexed.close()
    read.paths.append('rosbags')
    if not conns:
        return
    try:
        first = start if cursor.last is None else cursor.last
        messages = reader.messages(connections=conns, start=first, stop=stop)
        yield from cursor.after(_rosbags_blocks(messages, code))
    except Exception as err:  # rosbags raises ReaderError, struct.error, apsw errors ...
        raise _Damage(one_line(err)) from err


def _is_sqlite(reader: Reader | SqliteBag) -> TypeIs[SqliteBag]:
    # the module is loaded when a SqliteBag exists (and stays unloaded for MCAP bags)
    fast = sys.modules.get('fayet_ros.bag.sqlite_fast')
    return fast is not None and isinstance(reader, fast.SqliteBag)


def _sqlite_blocks(
    reader: SqliteBag,
    code: dict[str, int],
    read: Read,
    cursor: Cursor,
    start: int | None,
    stop: int | None,
) -> Iterator[Block]:
    from fayet_ros.bag.sqlite_fast import SqliteReadError

    read.paths.append('sqlite')
    try:
        for block in reader.blocks(code, start, stop):
            cursor.advance(block)
            yield block
    except SqliteReadError as err:
        raise _Damage(one_line(err)) from err


def _rosbags_blocks(messages: Iterator[Any], code: dict[str, int]) -> Iterator[Block]:
    while batch := list(islice(messages, 8192)):
        yield (
            [code[c.topic] for c, _, _ in batch],
            [d for _, _, d in batch],
            np.fromiter((t for _, t, _ in batch), np.int64, len(batch)),
        )
