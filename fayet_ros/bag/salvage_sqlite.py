"""A damaged rosbag2 SQLite file read as far as it goes (:class:`SqliteFile`).

First through apsw, read-only: the ``topics`` table, then the ``messages`` table by ranges
of row ids; a range that SQLite cannot read is halved until the unreadable rows are isolated
(ranges of 16 ids at the finest). A file cut inside a page is read twice through an apsw VFS
that fills the missing part of the page with 00 and then FF bytes: rows that differ lie
across the cut and are left out (SQLite's own zero fill makes them look whole). Where that
read meets damage (SQLite cannot open the file or read its topics, the file is cut short, a
range is unreadable, row ids are missing), the table pages are read directly as well
(:mod:`fayet_ros.bag.sqlite_pages`). Rows SQLite delivered are taken from SQLite; a row id
found on two pages with different contents is left out.
"""

from __future__ import annotations

from collections.abc import Iterator
import contextlib
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fayet_ros.bag.damage import Tally
from fayet_ros.bag.salvage import Found, RawBlock, SalvageError
from fayet_ros.bag.sqlite_pages import SQLITE_MAGIC, Pages, geometry
from fayet_ros.errors import one_line

__all__ = ['SqliteFile']


def _filled_vfs(name: str, size: int, fill: bytes) -> Any:
    """An apsw VFS that reads a file as it is and the part of a read past its end as fill
    (SQLite's own VFS zero-fills it, and a row in a page cut by the end then comes out with
    a zeroed tail that looks like data)."""
    import apsw

    class File(apsw.VFSFile):
        def xRead(self, amount: int, offset: int) -> bytes:  # noqa: N802 (apsw's name)
            have = max(0, min(amount, size - offset))
            data = super().xRead(have, offset) if have else b''
            return data + fill * (amount - len(data))

    class Vfs(apsw.VFS):
        def __init__(self) -> None:
            super().__init__(name, '')

        def xOpen(self, filename: Any, flags: Any) -> File:  # noqa: N802 (apsw's name)
            return File('', filename, flags)

    return Vfs()


def _sql_errors() -> tuple[type[Exception], ...]:
    """What reading a damaged SQLite file raises: SQLite's errors, and text that does not
    decode (a damaged record can turn a blob into text)."""
    import apsw

    return (apsw.Error, UnicodeDecodeError, ValueError, OverflowError)


class SqliteFile:
    """Every readable message of one rosbag2 SQLite file (see the module docstring)."""

    _FINEST = 16  # row ids: an unreadable range is halved down to this
    _BLOCK = 4096

    def __init__(self, path: Path, tally: Tally) -> None:
        self.path = path
        self.tally = tally
        self.channels: dict[int, tuple[str, str]] = {}
        self.bad_rows = 0
        self.damaged = False  # the read through SQLite met damage: the pages are read too
        self._cons: list[Any] = []

    def blocks(self) -> Iterator[RawBlock]:
        import mmap

        size = self.path.stat().st_size
        with open(self.path, 'rb') as f:
            head = f.read(100)
            refused = None
            if not head.startswith(SQLITE_MAGIC):
                refused = SalvageError(
                    f'{self.path.name} is not an SQLite database: expected the header '
                    f"'SQLite format 3', got {head[:16]!r}"
                )
                if len(head) < 100:
                    raise refused
            found = Found()
            vfses: list[Any] = []
            try:
                if refused is None:
                    try:
                        vfses = self._open(head, size)
                    except SalvageError as err:
                        refused = err
                if self._cons:
                    self._sql_rows(found, size)
                with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
                    pages = None
                    if self.damaged or refused is not None:
                        pages = Pages(mm, size, *geometry(mm, head, size))
                        self._scan(pages, found)
                    if not self.channels and refused is not None:
                        raise refused
                    if refused is not None:  # but the pages hold topics
                        damaged = f'the header of {self.path.name} is damaged'
                        sqlite = head.startswith(SQLITE_MAGIC)
                        self.tally.note(str(refused) if sqlite else damaged)
                    yield from self._ordered(found, pages)
            finally:
                for con in self._cons:
                    con.close()
                self._cons = []
                for vfs in vfses:
                    vfs.unregister()

    def _open(self, head: bytes, size: int) -> list[Any]:
        """Connections to the file through the VFSes of _filled_vfs, and its topics; the
        VFSes (to unregister). SalvageError if SQLite cannot open it (topics it cannot read
        are noted: the pages may hold them)."""
        import apsw

        # a file cut inside a page is read twice, the missing part of that page as 00 and as
        # FF bytes: a row that differs between the two reads lies across the cut
        fills = [b'\x00', b'\xff'] if self._missing_tail(head, size) else [b'\x00']
        names = [f'fayet-salvage-{id(self)}-{k}' for k in range(len(fills))]
        vfses = [_filled_vfs(name, size, fill) for name, fill in zip(names, fills, strict=True)]
        try:
            for name in names:
                con = apsw.Connection(str(self.path), flags=apsw.SQLITE_OPEN_READONLY, vfs=name)
                self._cons.append(con)
                # SQLite refuses a file shorter than its header says (a cut) unless the
                # schema may be "written"; the connection is read-only all the same
                con.execute('PRAGMA writable_schema=ON')
        except _sql_errors() as err:
            self.damaged = True
            for con in self._cons:
                con.close()
            self._cons = []
            for vfs in vfses:
                vfs.unregister()
            raise SalvageError(f'cannot open {self.path.name}: {one_line(err)}') from err
        try:
            rows = self._cons[0].execute('SELECT id, name, type FROM topics').fetchall()
        except _sql_errors() as err:
            self.damaged = True
            self.tally.note(f'no readable topics table in {self.path.name}: {one_line(err)}')
            return vfses
        self.channels = {
            i: (name, kind)
            for i, name, kind in rows
            if isinstance(i, int) and isinstance(name, str) and isinstance(kind, str)
        }
        return vfses

    def _missing_tail(self, head: bytes, size: int) -> bool:
        """Note the bytes the header says the database has beyond the end of the file (a cut);
        whether the cut is inside a page."""
        if len(head) < 32:
            return False
        page = int.from_bytes(head[16:18], 'big')
        page = 65536 if page == 1 else page
        pages = int.from_bytes(head[28:32], 'big')
        missing = page * pages - size
        if not (pages and missing > 0):
            return False
        self.damaged = True
        self.tally.bytes_skipped += missing
        self.tally.note(f'{self.path.name} ends {missing} bytes short of its size (cut short)')
        return size % page != 0

    def _rows(self, a: int, b: int) -> list[tuple[int, int, int, bytes]]:
        """Rows with a <= id < b (the same in every read); unreadable sub-ranges are left out."""

        query = 'SELECT id, topic_id, timestamp, data FROM messages WHERE id >= ? AND id < ?'
        try:
            reads = [con.execute(query, (a, b)).fetchall() for con in self._cons]
        except _sql_errors() as err:
            self.damaged = True
            if b - a <= self._FINEST:
                self.tally.note(f'unreadable rows in {self.path.name}: {one_line(err)}')
                return []
            mid = (a + b) // 2
            return self._rows(a, mid) + self._rows(mid, b)
        if len(reads) == 1:
            return reads[0]
        same = set(reads[1])
        kept = [r for r in reads[0] if r in same]
        self.bad_rows += len(reads[0]) - len(kept)
        return kept

    def _sql_rows(self, found: Found, size: int) -> None:
        """The first pass through SQLite: the messages rows it reads, in found (source 0,
        where and extra: the row id); their data is read again in the second pass."""
        try:
            lo, hi = self._cons[0].execute('SELECT min(id), max(id) FROM messages').fetchone()
        except _sql_errors():
            lo, hi = None, None
            self.damaged = True
        # rosbag2 numbers rows from 1; ids from a damaged page, or none, are not believed
        a = lo if isinstance(lo, int) and -self._BLOCK <= lo <= 1 else 1
        if not (isinstance(hi, int) and a <= hi <= a + size):
            hi = None  # then as far as the rows seen so far say the file can hold
        seen, seen_bytes = 0, 0
        start = a
        empty = 0  # blocks in a row without a readable row
        while a <= (
            hi if hi is not None else start + 2 * size // (16 + seen_bytes // max(seen, 1))
        ):
            rows = self._rows(a, a + self._BLOCK)
            a += self._BLOCK
            empty = 0 if rows else empty + 1
            if hi is None and empty > 2:
                break  # SQLite reaches no more rows: what is left is read from the pages
            for rid, tid, stamp, data in rows:
                if (
                    isinstance(rid, int)
                    and a - self._BLOCK <= rid < a
                    and isinstance(tid, int)
                    and isinstance(stamp, int)
                    and isinstance(data, bytes)
                ):
                    found.add(stamp, tid, 0, rid, rid)
                    seen += 1
                    seen_bytes += len(data)
                else:
                    self.bad_rows += 1
        ids = found.array(4)
        if self.bad_rows or (ids.size and (ids[0] != 1 or ids[-1] != ids.size)):
            self.damaged = True  # rows SQLite does not reach, or rows that are not messages

    def _scan(self, pages: Pages, found: Found) -> None:
        """The rows of the table pages that SQLite did not deliver, in found (source 1, where:
        the cell's file offset, extra: the row id); topics it did not read."""
        have = set(found.array(4).tolist())
        topics, rows = pages.scan(have, topics_read=bool(self.channels))
        for tid, key in topics.items():
            self.channels.setdefault(tid, key)
        first: dict[int, tuple[int, int, int, int]] = {}
        conflicts: set[int] = set()
        for row in rows:
            rid = row[0]
            if rid in have:
                continue
            twin = first.setdefault(rid, row)
            if twin is not row and (
                twin[1:3] != row[1:3] or pages.data(twin[3]) != pages.data(row[3])
            ):
                conflicts.add(rid)  # a page written over another, or damage: neither is sure
        for rid, (_, tid, stamp, c) in first.items():
            if rid not in conflicts:
                found.add(stamp, tid, 1, c, rid)
        name = self.path.name
        if pages.overflow_lost:
            self.tally.note(f'{pages.overflow_lost} rows of {name} lost with overflow pages')
        if conflicts:
            self.tally.note(f'{len(conflicts)} row ids of {name} found twice, left out')
        if len(first) > len(conflicts):
            self.tally.note(
                f'{len(first) - len(conflicts)} rows of {name} read from its pages directly '
                '(SQLite does not reach them)'
            )

    def _ordered(self, found: Found, pages: Pages | None) -> Iterator[RawBlock]:
        """The second pass: the rows in bag order (timestamp, then row id), data read a batch
        at a time; a stretch of row ids found in neither pass counts as a chunk lost."""
        ids = np.unique(found.array(4))
        if ids.size:
            self.tally.chunks_lost += int(np.count_nonzero(np.diff(ids) > 1)) + int(ids[0] > 1)
        order, unknown = found.order(self.channels, tie=found.array(4))
        self.bad_rows += unknown
        if self.bad_rows:
            self.tally.note(f'{self.bad_rows} rows of {self.path.name} are not messages')
        lost = [0]

        def fetch(
            source: NDArray[np.int64], where: NDArray[np.int64], _: NDArray[np.int64]
        ) -> list[bytes | None]:
            out: list[bytes | None] = [None] * source.size
            sql = np.flatnonzero(source == 0)
            got = self._select(where[sql]) if sql.size else {}
            for i, rid in zip(sql.tolist(), where[sql].tolist(), strict=True):
                out[i] = got.get(rid)
            if pages is not None:
                for i in np.flatnonzero(source == 1).tolist():
                    out[i] = pages.data(int(where[i]))
            lost[0] += out.count(None)
            return out

        yield from found.blocks(order, self.channels, fetch)
        if lost[0]:
            self.tally.note(f'{lost[0]} rows of {self.path.name} could not be read again')

    def _select(self, ids: NDArray[np.int64]) -> dict[int, bytes]:
        """The data of the rows of these ids (all read in the first pass), by runs of
        consecutive ids; a run that SQLite no longer reads is read row by row."""
        ids = np.unique(ids)
        got: dict[int, bytes] = {}
        con = self._cons[0]
        for run in np.split(ids, np.flatnonzero(np.diff(ids) != 1) + 1):
            lo, hi = int(run[0]), int(run[-1])
            try:
                rows = con.execute(
                    'SELECT id, data FROM messages WHERE id >= ? AND id <= ?', (lo, hi)
                ).fetchall()
            except _sql_errors():
                rows = []
                for rid in run.tolist():
                    with contextlib.suppress(*_sql_errors()):
                        rows += con.execute(
                            'SELECT id, data FROM messages WHERE id = ?', (rid,)
                        ).fetchall()
            got.update((r, d) for r, d in rows if isinstance(d, bytes))
        return got
