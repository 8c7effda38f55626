"""The table b-tree pages of an SQLite database file read directly, after the file format
(https://www.sqlite.org/fileformat.html), as SQLite's own recovery does: the rows of a damaged
rosbag2 ``.db3`` that SQLite cannot reach (behind a broken interior page, a cut, a damaged
header), found on the leaf pages, cells checked one by one, overflow chains followed."""

from __future__ import annotations

import struct
from typing import Any

__all__ = ['SQLITE_MAGIC', 'Pages', 'geometry']


SQLITE_MAGIC = b'SQLite format 3\x00'
_TABLE_INTERIOR, _TABLE_LEAF = 0x05, 0x0D
_BTREE_KINDS = frozenset((0x02, 0x05, 0x0A, 0x0D))  # index/table interior, index/table leaf
_PAGE_SIZES = (512, 1024, 2048, 4096, 8192, 16384, 32768, 65536)
_FIXED_SIZES = {0: 0, 1: 1, 2: 2, 3: 3, 4: 4, 5: 6, 6: 8, 7: 8, 8: 0, 9: 0}  # serial type: bytes
_INT_TYPES = frozenset((1, 2, 3, 4, 5, 6, 8, 9))


def _varint(buf: Any, k: int, end: int) -> tuple[int, int]:
    """SQLite's variable-length integer at k (1 to 9 bytes, big-endian: 7 bits a byte while
    the high bit is set, all 8 of a ninth): (value, offset after it), (-1, end) if it does not
    end before end."""
    value = 0
    for i in range(min(9, end - k)):
        b = buf[k + i]
        if i == 8:
            return (value << 8) | b, k + 9
        value = (value << 7) | (b & 0x7F)
        if b < 0x80:
            return value, k + i + 1
    return -1, end


def _serial_size(t: int) -> int:
    """Bytes of a record column of serial type t; -1 for the types SQLite never writes."""
    if t >= 12:
        return (t - 12) // 2
    return _FIXED_SIZES.get(t, -1)


def _int_column(buf: bytes, k: int, t: int) -> int:
    """The integer column of serial type t (1-6, 8, 9) at k."""
    if t >= 8:
        return t - 8
    return int.from_bytes(buf[k : k + _FIXED_SIZES[t]], 'big', signed=True)


# a cell's place: (rowid, payload size, file offset of the payload, bytes of it on the page,
# first overflow page or 0)
_Cell = tuple[int, int, int, int, int]


class Pages:
    """The table b-tree pages of an SQLite database file read directly, as the file format
    describes them (https://www.sqlite.org/fileformat.html): the rows SQLite itself cannot
    reach (a file cut short, a broken interior page, a damaged header page).

    A page belongs to the table whose b-tree reaches it from the root page sqlite_master
    (page 1) gives, where that can be read; any other table leaf page (0x0D) is taken by the
    shape of its records: [NULL (the rowid), int, int, blob] is a row of ``messages``, [NULL,
    text, text, ...] with a topic name and a type name one of ``topics``. A cell is taken when
    all of it fits: its pointer and its bytes inside the page and the file, serial types that
    SQLite writes, a record as long as the payload, and for a payload larger than a page its
    chain of overflow pages in the file and ending where the payload ends."""

    def __init__(self, mm: Any, size: int, page_size: int, reserved: int) -> None:
        self.mm, self.size, self.page_size = mm, size, page_size
        self.usable = page_size - reserved
        self.pages = -(-size // page_size)
        self.overflow_lost = 0  # rows whose overflow chain is broken or cut

    def _header(self, page: int) -> int:
        """File offset of a page's b-tree header (page 1 starts with the file header)."""
        return (page - 1) * self.page_size + (100 if page == 1 else 0)

    def kind(self, page: int) -> int:
        h = self._header(page)
        return int(self.mm[h]) if h < self.size else -1

    def cells(self, page: int) -> list[int]:
        """File offsets of the cells of a table b-tree page whose header and cell pointer
        array lie in the file (else none); pointers outside the page's cell area are left
        out."""
        h = self._header(page)
        base = (page - 1) * self.page_size
        head = 8 if self.kind(page) == _TABLE_LEAF else 12
        if h + head > self.size:
            return []
        n = int.from_bytes(self.mm[h + 3 : h + 5], 'big')
        stop = h + head + 2 * n
        if stop > min(base + self.usable, self.size):
            return []
        offsets = struct.unpack_from(f'>{n}H', self.mm, h + head)
        return [base + o for o in offsets if stop - base <= o < self.usable]

    def tree(self, root: int) -> set[int]:
        """The pages the table b-tree at root reaches."""
        seen: set[int] = set()
        todo = [root]
        while todo:
            page = todo.pop()
            if page in seen or not 1 <= page <= self.pages:
                continue
            seen.add(page)
            if self.kind(page) == _TABLE_INTERIOR:
                h = self._header(page)
                todo += [int.from_bytes(self.mm[c : c + 4], 'big') for c in self.cells(page)]
                todo.append(int.from_bytes(self.mm[h + 8 : h + 12], 'big'))
        return seen

    def cell(self, c: int) -> _Cell | None:
        """The table leaf cell at c, if its header and its bytes on the page are there."""
        base = c - c % self.page_size
        limit = min(base + self.usable, self.size)
        payload, k = _varint(self.mm, c, limit)
        rowid, k = _varint(self.mm, k, limit)
        if payload < 0 or not 0 < rowid < 2**63:
            return None
        u = self.usable
        local, first = payload, 0
        if payload > u - 35:  # the rest in overflow pages (section 1.6 of the file format)
            least = (u - 12) * 32 // 255 - 23
            most = least + (payload - least) % (u - 4)
            local = most if most <= u - 35 else least
            if k + local + 4 > limit:
                return None
            first = int.from_bytes(self.mm[k + local : k + local + 4], 'big')
        if k + local > limit:
            return None
        return rowid, payload, k, local, first

    def payload(self, cell: _Cell, start: int, length: int) -> bytes | None:
        """Bytes [start, start + length) of a cell's payload, through its overflow pages;
        None where the chain leaves the file."""
        _, size, k, local, page = cell
        stop = start + length
        if stop <= local:
            return self.mm[k + start : k + stop]
        parts = [self.mm[k + start : k + local]] if start < local else []
        at = local  # the payload offset of the next overflow page's bytes
        while at < stop:
            if not 2 <= page <= self.pages:
                return None
            off = (page - 1) * self.page_size
            take = min(self.usable - 4, size - at)
            if off + 4 + take > self.size:
                return None
            lo, hi = max(start, at), min(stop, at + take)
            if lo < hi:
                parts.append(self.mm[off + 4 + lo - at : off + 4 + hi - at])
            at += take
            page = int.from_bytes(self.mm[off : off + 4], 'big')
        return b''.join(parts)

    def chained(self, cell: _Cell) -> bool:
        """Whether a cell's overflow pages are all in the file and the chain ends with the
        payload."""
        _, size, _, at, page = cell
        while at < size:
            if not 2 <= page <= self.pages:
                return False
            off = (page - 1) * self.page_size
            take = min(self.usable - 4, size - at)
            if off + 4 + take > self.size:
                return False
            at += take
            page = int.from_bytes(self.mm[off : off + 4], 'big')
        return page == 0

    def record(self, cell: _Cell) -> tuple[list[int], int] | None:
        """The serial types of a cell's record and its header size, if the record's size is
        the payload's."""
        head = self.payload(cell, 0, min(cell[1], 64))
        if head is None:
            return None
        end, j = _varint(head, 0, len(head))
        if not j <= end <= len(head):
            return None
        types = []
        while j < end:
            t, j = _varint(head, j, end)
            types.append(t)
        sizes = [_serial_size(t) for t in types]
        if j != end or min(sizes, default=-1) < 0 or end + sum(sizes) != cell[1]:
            return None
        return types, end

    def message(self, c: int) -> tuple[int, int, int, _Cell, int, int] | None:
        """(rowid, topic id, timestamp, cell, payload offset and length of the data) of a
        messages row at c: record [NULL, int, int, blob] (written out here, not through
        :meth:`record`: it runs for every cell of a damaged bag)."""
        cell = self.cell(c)
        if cell is None:
            return None
        size = cell[1]
        head = self.payload(cell, 0, min(size, 64))  # the header and the two integers
        if not head or not 5 <= head[0] < 0x80 or head[0] > len(head):
            return None
        end, j = head[0], 1
        types: list[int] = []
        while j < end and len(types) < 5:
            t = 0
            while j < end:
                b = head[j]
                j += 1
                t = (t << 7) | (b & 0x7F)
                if b < 0x80:
                    break
            types.append(t)
        if len(types) != 4 or j != end:
            return None
        t0, t1, t2, t3 = types
        if t0 != 0 or t1 not in _INT_TYPES or t2 not in _INT_TYPES or t3 < 12 or t3 % 2:
            return None
        s1, s2 = _FIXED_SIZES[t1], _FIXED_SIZES[t2]
        if end + s1 + s2 + (t3 - 12) // 2 != size or end + s1 + s2 > len(head):
            return None
        tid, stamp = _int_column(head, end, t1), _int_column(head, end + s1, t2)
        return cell[0], tid, stamp, cell, end + s1 + s2, (t3 - 12) // 2

    def data(self, c: int) -> bytes | None:
        """The data blob of the messages row at c."""
        row = self.message(c)
        return None if row is None else self.payload(row[3], row[4], row[5])

    def texts(self, c: int, count: int) -> tuple[int, list[int], list[str]] | None:
        """(rowid, serial types, the first count columns after the rowid as text) of a row
        [NULL, text or int ...] at c."""
        cell = self.cell(c)
        rec = self.record(cell) if cell is not None else None
        if cell is None or rec is None or len(rec[0]) <= count or rec[0][0] != 0:
            return None
        types, end = rec
        sizes = [_serial_size(t) for t in types]
        raw = self.payload(cell, end, sum(sizes[1 : count + 1]))
        if raw is None:
            return None
        out, k = [], 0
        for t, n in zip(types[1 : count + 1], sizes[1 : count + 1], strict=True):
            try:
                out.append(raw[k : k + n].decode() if t >= 13 and t % 2 else '')
            except UnicodeDecodeError:
                return None
            k += n
        return cell[0], types, out

    def topic(self, c: int) -> tuple[int, str, str] | None:
        """(id, name, type) of a topics row at c."""
        row = self.texts(c, 2)
        if row is None:
            return None
        rowid, types, (name, msgtype) = row
        texts = all(t >= 13 and t % 2 for t in types[1:])
        if not (4 <= len(types) <= 6 and texts and name.startswith('/') and '/' in msgtype):
            return None
        return rowid, name, msgtype

    def owners(self) -> dict[int, str]:
        """Table name of each page the b-trees of sqlite_master reach (none if page 1 cannot
        be read)."""
        master = self.tree(1) if self.kind(1) in (_TABLE_LEAF, _TABLE_INTERIOR) else set()
        roots: dict[str, int] = {}
        for page in sorted(master):
            if self.kind(page) != _TABLE_LEAF:
                continue
            for c in self.cells(page):
                row = self.texts(c, 3)  # type, name, tbl_name; then rootpage
                cell = self.cell(c)
                if row is None or cell is None or row[2][0] != 'table' or len(row[1]) != 5:
                    continue
                types = row[1]
                if types[3] not in _INT_TYPES:
                    continue
                at = sum(_serial_size(t) for t in types[:3])
                rec = self.record(cell)
                raw = self.payload(cell, rec[1] + at, _serial_size(types[3])) if rec else None
                if raw is not None:
                    roots.setdefault(row[2][1], _int_column(raw, 0, types[3]))
        owner = dict.fromkeys(master, 'sqlite_master')
        for name, root in roots.items():
            for page in self.tree(root):
                owner.setdefault(page, name)
        return owner

    def scan(
        self, known: set[int], topics_read: bool
    ) -> tuple[dict[int, tuple[str, str]], list[tuple[int, int, int, int]]]:
        """The topics ({id: (name, type)}) and the messages rows ([(rowid, topic id,
        timestamp, cell offset)], in file order) that can be read from the pages, less the
        rows of known ids (in the pages of topics too unless topics_read: ids of both
        tables start at 1)."""
        owner = self.owners()
        topics: dict[int, tuple[str, str]] = {}
        rows: list[tuple[int, int, int, int]] = []
        for page in range(1, self.pages + 1):
            table = owner.get(page)
            if self.kind(page) != _TABLE_LEAF or table not in (None, 'messages', 'topics'):
                continue
            skip = known if table == 'messages' or (table is None and topics_read) else set()
            for c in self.cells(page):
                if skip and (self.cell(c) or (0,))[0] in skip:
                    continue
                row = self.message(c) if table != 'topics' else None
                if row is not None:
                    if self.chained(row[3]):
                        rows.append((row[0], row[1], row[2], c))
                    else:
                        self.overflow_lost += 1
                    continue
                topic = self.topic(c) if table != 'messages' else None
                if topic is not None:
                    topics.setdefault(topic[0], topic[1:])
        return topics, rows


def geometry(mm: Any, head: bytes, size: int) -> tuple[int, int]:
    """(page size, reserved bytes a page) of an SQLite file: from its header, or where the
    header is damaged, the page size at which the most pages start like b-tree pages."""
    if head.startswith(SQLITE_MAGIC):
        page = int.from_bytes(head[16:18], 'big')
        page = 65536 if page == 1 else page
        if page in _PAGE_SIZES and head[20] < page // 2:
            return page, head[20]
    share = {}
    for page in _PAGE_SIZES:
        starts = range(page, min(size, 256 * page), page)
        share[page] = sum(mm[k] in _BTREE_KINDS for k in starts) / max(len(starts), 1)
    best = max(share.values())
    return min(p for p, s in share.items() if s >= 0.9 * best), 0
