"""The fast read path of healthy sqlite3 bags: metadata.yaml read strictly
(:mod:`fayet_ros.bag.strict_yaml`) and the .db3 files through the standard library's sqlite3,
so that neither rosbags nor a YAML library is imported; the same messages as rosbags'
``Reader.messages``, in the same order.

:func:`open_sqlite` returns a :class:`SqliteBag` (the part of rosbags' ``Reader`` that
:class:`fayet_ros.bag.source.Source` uses: ``connections``, ``start_time``, ``end_time``,
``compression_mode``, ``path``) only where it can be sure to read what rosbags reads, else
None and the caller opens the bag with rosbags, which decides (and reports) as before:

- metadata.yaml: read as rosbags' ruamel.yaml reads it, or not at all (a doubt: anything
  outside :mod:`fayet_ros.bag.strict_yaml`'s subset, a value of another type than rosbag2
  writes there);
- rosbag2 version <= 9, storage sqlite3, no compression, CDR, every file present;
- per .db3 file: the queries rosbags runs when it opens one succeed (a damaged file fails here
  as it fails there), a ``messages(timestamp)`` index (rosbags' ``ORDER BY timestamp`` then
  follows it, ties in row order), and every topic's QoS and type hash compared as rosbags
  compares them (per file, a topic row is read when its name, type, serialization format,
  QoS profiles and hash match the metadata's), QoS profiles that parse strictly.

Per file, the messages of the wanted topics in (log time, row) order, with log times in
[start, stop); files in metadata's order, as rosbags reads them.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import suppress
from operator import itemgetter
from pathlib import Path, PurePath
import sqlite3
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from fayet_ros.bag.strict_yaml import Doubt as _Doubt
from fayet_ros.bag.strict_yaml import load as _load

if TYPE_CHECKING:
    from fayet_ros.bag.mcap_index import Block

__all__ = ['Conn', 'SqliteBag', 'SqliteReadError', 'open_sqlite']

BATCH = 8192  # rows per block
WHOLE = 32 << 20  # a file up to this size [bytes] is read at once


class SqliteReadError(Exception):
    """SQLite failed while the fast path read a file (one line); the caller salvages."""


class Conn(NamedTuple):
    """A topic of metadata.yaml: what Source reads of rosbags' Connection."""

    id: int
    topic: str
    msgtype: str
    msgcount: int


def _typed(x: Any, kind: type) -> Any:
    if type(x) is not kind:  # bool is not an int here
        raise _Doubt(f'expected {kind.__name__}, got {x!r}')
    return x


_QOS_KEYS = {
    'history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan', 'liveliness',
    'liveliness_lease_duration', 'avoid_ros_namespace_conventions',
}  # fmt: skip


def _qos(value: Any) -> Any:
    """QoS profiles as a strictly read value that rosbags' parse_qos reads without error
    (equal values: equal profiles); [] for none."""
    if not value:
        return []
    items = _load(value) if isinstance(value, str) else value
    if not isinstance(items, list):
        raise _Doubt('QoS profiles')
    for item in items:
        if not isinstance(item, dict) or not _QOS_KEYS <= item.keys():
            raise _Doubt('QoS profile')
        for key in ('deadline', 'lifespan', 'liveliness_lease_duration'):
            if not isinstance(item[key], dict) or not {'sec', 'nsec'} <= item[key].keys():
                raise _Doubt('QoS time')
    return items


def _same(a: Any, b: Any) -> bool:
    """Equal values of the same types (True is not 1)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


class _Topic(NamedTuple):
    name: str
    msgtype: str
    qos: Any
    digest: Any


class _File:
    """One .db3 file, opened read-only: the ids of its topic rows that rosbags would read,
    and (a file of at most WHOLE bytes) every message read at once, in row order."""

    def __init__(self, path: Path, topics: list[_Topic]) -> None:
        self.path = path
        self.db = sqlite3.connect(f'file:{path}?immutable=1&mode=ro', uri=True)
        self.rows: tuple[NDArray[np.int64], NDArray[np.int64], tuple[bytes, ...]] | None = None
        try:
            self.ids = self._open(topics)
        except BaseException:
            self.db.close()
            raise

    def _open(self, topics: list[_Topic]) -> dict[int, str]:
        q = self.db.execute
        tables = {r[0] for r in q("SELECT name FROM sqlite_master WHERE type='table'")}
        if not {'messages', 'topics'} <= tables:
            raise _Doubt('tables')
        if q('PRAGMA table_info(schema)').fetchall():
            row = q('SELECT schema_version FROM schema').fetchone()
            schema = -1 if row is None else row[0]
        elif any(r[1] == 'offered_qos_profiles' for r in q('PRAGMA table_info(topics)')):
            schema = 2
        else:
            schema = 1
        if type(schema) is not int:
            raise _Doubt('schema')
        columns = [(r[1], r[2].upper(), r[5]) for r in q('PRAGMA table_info(messages)')]
        if ('id', 'INTEGER', 1) not in columns:  # id is the row id: ties in row order
            raise _Doubt('messages.id')
        # rosbags' ORDER BY timestamp follows the index (ties in row order) when it is the
        # only one on the table
        indexes = q('PRAGMA index_list(messages)').fetchall()
        if not indexes or any(
            r[4] or [c[2] for c in q(f'PRAGMA index_info("{r[1]}")')] != ['timestamp']
            for r in indexes
        ):
            raise _Doubt('indexes')
        encodings: dict[str, str] = {}
        if schema >= 4:
            for r in q('SELECT topic_type, encoding, encoded_message_definition, '
                       'type_description_hash FROM message_definitions ORDER BY id'):  # fmt: skip
                encodings.setdefault(r[0], r[1])
        cols = ['id', 'name', 'type', 'serialization_format']
        cols += ['offered_qos_profiles'] if schema >= 2 else []
        cols += ['type_description_hash'] if schema >= 4 else []
        rows = q(f'SELECT {", ".join(cols)} FROM topics ORDER BY id').fetchall()
        # what rosbags reads when it opens the file: every page of the messages table (here
        # with the messages themselves, or their topics counted) and its index
        if self.path.stat().st_size <= WHOLE:
            self._read_whole()
        else:
            q('SELECT topic_id, count(*) FROM messages GROUP BY topic_id').fetchall()
        q('SELECT MIN(timestamp), MAX(timestamp) + 1, COUNT(*) FROM messages').fetchall()
        ids: dict[int, str] = {}
        for row in rows:
            cid, name, msgtype, fmt = row[:4]
            qos = _qos(row[4]) if schema >= 2 else []
            digest = row[5] if schema >= 4 else ''
            if encodings.get(msgtype, 'ros2msg') not in ('ros2msg', 'ros2idl'):
                raise _Doubt('message definition encoding')
            if fmt != 'cdr':
                continue  # metadata's topics are all CDR: no match
            same = [
                t for t in topics
                if t.name == name and t.msgtype == msgtype
                and (not digest or not t.digest or t.digest == digest)
            ]  # fmt: skip
            if any(_same(t.qos, qos) for t in same):
                ids[cid] = name
            elif same:  # other profiles that rosbags may read as the same
                raise _Doubt('QoS profiles')
        return ids

    def _read_whole(self) -> None:
        got = self.db.execute('SELECT topic_id, timestamp, data FROM messages ORDER BY id')
        rows = got.fetchall()
        if not rows:
            self.rows = (np.empty(0, np.int64), np.empty(0, np.int64), ())
            return
        cids, stamps, datas = zip(*rows, strict=True)
        topic_ids, logs = np.array(cids), np.array(stamps)
        if topic_ids.dtype != np.int64 or logs.dtype != np.int64:
            raise _Doubt('topic ids or timestamps that are not integers')
        self.rows = (topic_ids, logs, datas)

    def blocks(self, code: dict[str, int], start: int | None, stop: int | None) -> Iterator[Block]:
        ids = {cid: code[name] for cid, name in self.ids.items() if name in code}
        if not ids:
            return
        if self.rows is not None:
            yield from self._whole_blocks(ids, start, stop)
            return
        where = [f'messages.topic_id IN ({",".join("?" * len(ids))})']
        args: list[int] = list(ids)
        if start is not None:
            where.append('messages.timestamp >= ?')
            args.append(start)
        if stop is not None:
            where.append('messages.timestamp < ?')
            args.append(stop)
        cur = self.db.execute(
            'SELECT messages.topic_id, messages.timestamp, messages.data FROM messages '
            f'WHERE {" AND ".join(where)} ORDER BY messages.timestamp, messages.id',
            args,
        )
        while rows := cur.fetchmany(BATCH):
            cids, stamps, datas = zip(*rows, strict=True)
            yield [ids[c] for c in cids], list(datas), np.array(stamps, np.int64)

    def _whole_blocks(
        self, ids: dict[int, int], start: int | None, stop: int | None
    ) -> Iterator[Block]:
        assert self.rows is not None
        topic_ids, logs, datas = self.rows
        lut = np.full(int(topic_ids.max(initial=0)) + 1, -1, np.int64)
        known = topic_ids >= 0
        for cid, c in ids.items():
            if 0 <= cid < lut.size:
                lut[cid] = c
        codes = np.where(known, lut[np.where(known, topic_ids, 0)], -1)
        keep = codes >= 0
        if start is not None:
            keep &= logs >= start
        if stop is not None:
            keep &= logs < stop
        rows = np.flatnonzero(keep)
        # (log time, row): rosbags' ORDER BY timestamp along the index
        if rows.size > 1 and (np.diff(logs[rows]) < 0).any():
            rows = rows[np.argsort(logs[rows], kind='stable')]
        for at in range(0, rows.size, BATCH):
            part = rows[at : at + BATCH]
            got = itemgetter(*part.tolist())(datas)
            yield codes[part].tolist(), list(got) if part.size > 1 else [got], logs[part]


class SqliteBag:
    """A healthy sqlite3 bag directory, opened (see :func:`open_sqlite`)."""

    compression_mode = None

    def __init__(
        self, path: Path, connections: list[Conn], start: int, end: int, files: list[_File]
    ) -> None:
        self.path, self.connections = path, connections
        self.start_time, self.end_time = start, end
        self.files = files

    def blocks(
        self, code: dict[str, int], start: int | None = None, stop: int | None = None
    ) -> Iterator[Block]:
        """Blocks of the topics of code (topic -> code) as rosbags reads them; SQLite errors
        raise SqliteReadError."""
        try:
            for f in self.files:
                yield from f.blocks(code, start, stop)
        except sqlite3.Error as err:
            raise SqliteReadError(f'{err}') from err

    def close(self) -> None:
        for f in self.files:
            with suppress(Exception):
                f.db.close()
        self.files = []


def open_sqlite(bag: Path) -> SqliteBag | None:
    """The bag directory opened by the fast path, or None where it cannot be sure."""
    meta = bag / 'metadata.yaml'
    if not bag.is_dir() or not meta.is_file():
        return None
    files: list[_File] = []
    try:
        info = _load(meta.read_text())['rosbag2_bagfile_information']
        if _typed(info['version'], int) > 9 or info['storage_identifier'] != 'sqlite3':
            raise _Doubt('version or storage')
        if (info.get('compression_mode') or '').lower() not in ('', 'none'):
            raise _Doubt('compression')
        paths = [bag / PurePath(_typed(x, str)).name for x in info['relative_file_paths']]
        if not paths or not all(p.is_file() and p.suffix == '.db3' for p in paths):
            raise _Doubt('files')
        conns, topics = [], []
        for no, x in enumerate(info['topics_with_message_count']):
            t = x['topic_metadata']
            if t['serialization_format'] != 'cdr':
                raise _Doubt('serialization format')
            digest = t.get('type_description_hash', '')
            if digest is not None and type(digest) is not str:
                raise _Doubt('hash')
            topic = _Topic(_typed(t['name'], str), _typed(t['type'], str),
                           _qos(t.get('offered_qos_profiles', [])), digest)  # fmt: skip
            topics.append(topic)
            conns.append(Conn(no + 1, topic.name, topic.msgtype, _typed(x['message_count'], int)))
        duration = _typed(info['duration']['nanoseconds'], int)
        start = _typed(info['starting_time']['nanoseconds_since_epoch'], int)
        count = _typed(info['message_count'], int)
        info.get('files', [])[:]  # as rosbags takes it
        for p in paths:
            files.append(_File(p, topics))
    except Exception:  # a doubt, a key or type rosbags would not take, SQLite's errors ...
        for f in files:
            f.db.close()
        return None
    begin, end = (start, start + duration + 1) if count else (2**63 - 1, 0)
    return SqliteBag(bag, conns, begin, end, files)
