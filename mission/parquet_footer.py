"""Parquet files of one row group each joined by copying pages: nothing re-encoded.

A Parquet file is ``PAR1``, its column chunks, a footer (a Thrift ``FileMetaData``
in the compact protocol), the footer's length and ``PAR1``; a column chunk is an
optional dictionary page, then data pages, each self-contained. The pages of the
same column of consecutive parts, one after another, are one longer column chunk
when the parts have no dictionary page for it or the very same one (the labels'):
the first part's dictionary page is kept, the others' skipped. So ``write`` joins
parts into row groups of any size with file copies and a new footer; no page is
decoded, decompressed or compressed again (``ledger_parquet.part_bytes`` writes
parts that way: dictionaries for the label columns only).

Only what this needs of the compact protocol is here: footers and page headers are
read into ``[field id, type, value]`` lists and footers written back (each part's
footer is checked to come back byte for byte). A part is copied only when every
field of its footer is one whose meaning is known here: a page index, a bloom
filter, encryption, a second row group, unlike schemas or dictionaries make ``plan``
raise ``Unjoinable``, and the caller re-encodes instead.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO

MAGIC = b"PAR1"
# compact protocol types
_TRUE, _FALSE, _I8, _I16, _I32, _I64, _DOUBLE, _BINARY, _LIST, _SET, _STRUCT = (
    1,
    2,
    3,
    4,
    5,
    6,
    7,
    8,
    9,
    10,
    12,
)
# parquet.thrift field ids
_ROWS, _ROW_GROUPS = 3, 4  # FileMetaData; also version, schema, key-value metadata,
_FILE_FIELDS = frozenset(range(1, 8))  # created_by, column orders (not encryption)
#: RowGroup: columns, total_byte_size, num_rows, file_offset, total_compressed_size,
#: ordinal (not sorting_columns)
_GROUP_FIELDS = frozenset({1, 2, 3, 5, 6, 7})
#: ColumnMetaData: type, encodings, path, codec, num_values, uncompressed and
#: compressed sizes, data page offset, dictionary page offset, statistics, encoding
#: stats, size statistics (not key-value metadata, index page, bloom filter, geo)
_META_FIELDS = frozenset({1, 2, 3, 4, 5, 6, 7, 9, 11, 12, 13, 16})
_SAME_META = (1, 2, 3, 4)  # type, encodings, path, codec: equal in every part
_DICTIONARY_PAGE = 2  # PageType
#: Statistics min_value / max_value compared as the column's physical type
_DECODE = {0: lambda b: b[0], 1: "<i", 2: "<q", 4: "<f", 5: "<d", 6: bytes}


class Unjoinable(ValueError):
    """A part whose footer holds something this module does not move safely."""


class _Reader:
    def __init__(self, data: bytes) -> None:
        self.data, self.at = data, 0

    def byte(self) -> int:
        self.at += 1
        return self.data[self.at - 1]

    def varint(self) -> int:
        shift = value = 0
        while True:
            b = self.byte()
            value |= (b & 0x7F) << shift
            shift += 7
            if not b & 0x80:
                return value

    def zigzag(self) -> int:
        n = self.varint()
        return (n >> 1) ^ -(n & 1)

    def value(self, kind: int) -> object:
        if kind in (_TRUE, _FALSE):  # a struct field's boolean is its type
            return kind == _TRUE
        if kind == _I8:
            return self.byte()
        if kind in (_I16, _I32, _I64):
            return self.zigzag()
        if kind in (_DOUBLE, _BINARY):
            size = 8 if kind == _DOUBLE else self.varint()
            self.at += size
            return self.data[self.at - size : self.at]
        if kind in (_LIST, _SET):
            header = self.byte()
            size, element = header >> 4, header & 0x0F
            if size == 15:
                size = self.varint()
            # a boolean element is a byte (1 true, 2 false), kept as it was
            read = self.byte if element in (_TRUE, _FALSE) else lambda: self.value(element)
            return (element, [read() for _ in range(size)])
        if kind == _STRUCT:
            return self.struct()
        raise Unjoinable(f"compact protocol type {kind} (not in a Parquet footer)")

    def struct(self) -> list[list]:
        fields: list[list] = []
        last = 0
        while header := self.byte():
            kind, delta = header & 0x0F, header >> 4
            field = last + delta if delta else self.zigzag()
            fields.append([field, kind, self.value(kind)])
            last = field
        return fields


def _varint(n: int, out: bytearray) -> None:
    while n > 0x7F:
        out.append(n & 0x7F | 0x80)
        n >>= 7
    out.append(n)


def _zigzag(n: int, out: bytearray) -> None:
    _varint((n << 1) ^ (n >> 63), out)


def _write_value(kind: int, value: object, out: bytearray) -> None:
    if kind in (_TRUE, _FALSE):
        return  # in the field's type
    if kind == _I8:
        out.append(value)
    elif kind in (_I16, _I32, _I64):
        _zigzag(value, out)
    elif kind == _DOUBLE:
        out += value
    elif kind == _BINARY:
        _varint(len(value), out)
        out += value
    elif kind in (_LIST, _SET):
        element, items = value
        _list_header(element, len(items), out)
        for item in items:
            if element in (_TRUE, _FALSE):
                out.append(item)
            else:
                _write_value(element, item, out)
    else:
        write_struct(value, out)


def _list_header(element: int, size: int, out: bytearray) -> None:
    if size < 15:
        out.append(size << 4 | element)
    else:
        out.append(0xF0 | element)
        _varint(size, out)


def write_struct(fields: list[list], out: bytearray) -> None:
    """Append a struct read by ``_Reader.struct`` (possibly changed) to ``out``."""
    last = 0
    for field, kind, value in fields:
        if kind in (_TRUE, _FALSE):
            kind = _TRUE if value else _FALSE
        if 0 < field - last <= 15:
            out.append((field - last) << 4 | kind)
        else:
            out.append(kind)
            _zigzag(field, out)
        _write_value(kind, value, out)
        last = field
    out.append(0)


@dataclass
class _Chunk:
    """One column of one part: where its bytes are, its dictionary page, its metadata."""

    start: int  # first byte: the dictionary page, or else the first data page
    size: int  # every byte of it (total_compressed_size)
    dictionary: bytes  # the dictionary page, header included (b"": none)
    dictionary_unpacked: int  # that page's header and uncompressed bytes
    meta: dict[int, list]  # ColumnMetaData fields by id


@dataclass
class Plan:
    """What ``write`` joins: the first part's footer fields and each part's columns."""

    template: list[list]
    parts: list[tuple[Path, int, list[_Chunk]]]  # (path, rows, columns)


def plan(paths: list[Path]) -> Plan:
    """Read every part's footer (and dictionary pages) and check they can be joined.

    Raises:
        Unjoinable: a part holds something ``write`` cannot copy as it is.
        OSError: a part cannot be read.
    """
    template = None
    parts = []
    for path in paths:
        with open(path, "rb") as fh:
            fields, chunks, rows = _read_part(fh)
        kept = [f for f in fields if f[0] not in (_ROWS, _ROW_GROUPS)]
        if template is None:
            template, first = fields, (kept, chunks)
        elif kept != first[0]:
            raise Unjoinable(f"{path.name}: its schema or file metadata differ")
        for chunk, other in zip(chunks, first[1], strict=True):
            if chunk.dictionary != other.dictionary:
                raise Unjoinable(f"{path.name}: a dictionary page differs")
            if any(chunk.meta[f] != other.meta[f] for f in _SAME_META):
                raise Unjoinable(f"{path.name}: a column's type or encodings differ")
        parts.append((path, rows, chunks))
    if template is None:
        raise Unjoinable("no parts")
    return Plan(template, parts)


def _read_part(fh: IO[bytes]) -> tuple[list[list], list[_Chunk], int]:
    size = os.fstat(fh.fileno()).st_size
    head = fh.read(4)
    fh.seek(size - 8)
    tail = fh.read(8)
    if size < 12 or head != MAGIC or tail[4:] != MAGIC:
        raise Unjoinable("not a plain Parquet file (no PAR1 at both ends)")
    length = struct.unpack("<I", tail[:4])[0]
    end = size - 8 - length  # the column chunks lie in [4, end)
    if end < 4:
        raise Unjoinable("footer longer than the file")
    fh.seek(end)
    footer = fh.read(length)
    fields = _Reader(footer).struct()
    again = bytearray()
    write_struct(fields, again)
    if bytes(again) != footer or {f for f, _, _ in fields} - _FILE_FIELDS:
        raise Unjoinable("a footer this module does not read and write back as it was")
    groups = next((v[1] for f, _, v in fields if f == _ROW_GROUPS), [])
    if len(groups) != 1:
        raise Unjoinable(f"{len(groups)} row groups (expected one)")
    group = {f: v for f, _, v in groups[0]}
    if set(group) - _GROUP_FIELDS:
        raise Unjoinable("a row group field this module does not know")
    chunks = [_chunk(fh, c, end) for c in group[1][1]]
    return fields, chunks, group[3]


def _chunk(fh: IO[bytes], column: list[list], end: int) -> _Chunk:
    chunk = {f: v for f, _, v in column}
    # file_path (1) empty, file_offset (2) zero, as parquet-cpp writes them; no page
    # index (4 to 7) or encryption (8, 9)
    if set(chunk) - {1, 2, 3} or chunk.get(1) or chunk.get(2) or 3 not in chunk:
        raise Unjoinable("a column chunk field this module does not move")
    meta = {f[0]: f for f in chunk[3]}
    if set(meta) - _META_FIELDS or not {1, 2, 3, 4, 5, 6, 7, 9} <= set(meta):
        raise Unjoinable("a column metadata field this module does not move")
    data, size = meta[9][2], meta[7][2]
    start = meta[11][2] if 11 in meta else data
    if not 4 <= start <= data < start + size <= end:
        raise Unjoinable("a column chunk outside the file's pages")
    dictionary, unpacked = b"", 0
    if start < data:
        fh.seek(start)
        dictionary = fh.read(data - start)
        reader = _Reader(dictionary)
        header = {f: v for f, _, v in reader.struct()}
        if header.get(1) != _DICTIONARY_PAGE or reader.at + header.get(3, -1) != len(dictionary):
            raise Unjoinable("a dictionary page not followed at once by the data pages")
        unpacked = reader.at + header[2]
    return _Chunk(start, size, dictionary, unpacked, meta)


def write(sink: IO[bytes], plan: Plan, group_rows: int, append: Callable) -> None:
    """The joined file: the parts' pages in row groups of at least ``group_rows`` rows
    (the last may have fewer), then the footer. ``append(source, start, size, sink)``
    copies bytes of an open part to the end of ``sink``."""
    sink.write(MAGIC)
    at = len(MAGIC)
    groups = []
    batch: list[tuple[Path, int, list[_Chunk]]] = []
    rows = 0
    for number, part in enumerate(plan.parts):
        batch.append(part)
        rows += part[1]
        if rows >= group_rows or number == len(plan.parts) - 1:
            group, at = _write_group(sink, batch, at, len(groups), append)
            groups.append(group)
            batch, rows = [], 0
    fields = []
    for field, kind, value in plan.template:
        if field == _ROWS:
            value = sum(part[1] for part in plan.parts)
        elif field == _ROW_GROUPS:
            value = (_STRUCT, groups)
        fields.append([field, kind, value])
    footer = bytearray()
    write_struct(fields, footer)
    sink.write(bytes(footer) + struct.pack("<I", len(footer)) + MAGIC)


def _write_group(
    sink: IO[bytes], batch: list, at: int, ordinal: int, append: Callable
) -> tuple[list[list], int]:
    files = [open(path, "rb") for path, _, _ in batch]  # noqa: SIM115 (closed below)
    try:
        columns = []
        first_at = at
        for j in range(len(batch[0][2])):
            chunks = [chunks[j] for _, _, chunks in batch]
            start = at
            for k, (fh, chunk) in enumerate(zip(files, chunks, strict=True)):
                skip = len(chunk.dictionary) if k else 0  # the first dictionary serves all
                append(fh, chunk.start + skip, chunk.size - skip, sink)
                at += chunk.size - skip
            columns.append([[2, _I64, 0], [3, _STRUCT, _merged_meta(chunks, start)]])
    finally:
        for fh in files:
            fh.close()
    metas = [{f: v for f, _, v in column[1][2]} for column in columns]
    group = [
        [1, _LIST, (_STRUCT, columns)],
        [2, _I64, sum(m[6] for m in metas)],
        [3, _I64, sum(rows for _, rows, _ in batch)],
        [5, _I64, first_at],
        [6, _I64, sum(m[7] for m in metas)],
        [7, _I16, ordinal],
    ]
    if ordinal >= 2**15:
        del group[-1]  # an i16 cannot number it; the ordinal is optional
    return group, at


def _merged_meta(chunks: list[_Chunk], start: int) -> list[list]:
    first = chunks[0]
    skipped = [(len(c.dictionary), c.dictionary_unpacked) for c in chunks[1:]]
    out = [first.meta[f] for f in _SAME_META]
    out.append([5, _I64, sum(c.meta[5][2] for c in chunks)])
    out.append([6, _I64, sum(c.meta[6][2] for c in chunks) - sum(u for _, u in skipped)])
    out.append([7, _I64, sum(c.size for c in chunks) - sum(b for b, _ in skipped)])
    out.append([9, _I64, start + len(first.dictionary)])
    if first.dictionary:
        out.append([11, _I64, start])
    statistics = _merged_statistics(first.meta[1][2], [c.meta.get(12) for c in chunks])
    if statistics:
        out.append([12, _STRUCT, statistics])
    if all(13 in c.meta for c in chunks):
        out.append([13, _LIST, (_STRUCT, _merged_page_counts([c.meta[13] for c in chunks]))])
    sizes = [c.meta.get(16) for c in chunks]
    if all(sizes):
        merged = _merged_sizes([{f: v for f, _, v in s[2]} for s in sizes])
        if merged:
            out.append([16, _STRUCT, merged])
    return out


def _merged_statistics(physical: int, parts: list) -> list[list]:
    """null_count summed, min_value and max_value of all (exactness kept); nothing of a
    statistic some part lacks (the deprecated min and max, distinct_count are left out)."""
    if not all(parts):
        return []
    stats = [{f: v for f, _, v in s[2]} for s in parts]
    out = []
    if all(3 in s for s in stats):
        out.append([3, _I64, sum(s[3] for s in stats)])
    decode = _DECODE.get(physical)
    if decode is not None and all(5 in s and 6 in s for s in stats):
        key = decode if callable(decode) else (lambda b, f=decode: struct.unpack(f, b)[0])
        out.append([5, _BINARY, max((s[5] for s in stats), key=key)])
        out.append([6, _BINARY, min((s[6] for s in stats), key=key)])
        for field in (7, 8):  # is_max_value_exact, is_min_value_exact
            if all(field in s for s in stats):
                out.append([field, _TRUE, all(s[field] for s in stats)])
    return out


def _merged_page_counts(parts: list[list]) -> list[list[list]]:
    """PageEncodingStats summed by (page type, encoding); one dictionary page in all."""
    counts: dict[tuple[int, int], int] = {}
    for number, entries in enumerate(parts):
        for entry in entries[2][1]:
            e = {f: v for f, _, v in entry}
            key = (e[1], e[2])
            if e[1] == _DICTIONARY_PAGE and number:
                continue
            counts[key] = counts.get(key, 0) + e[3]
    return [[[1, _I32, t], [2, _I32, e], [3, _I32, n]] for (t, e), n in counts.items()]


def _merged_sizes(parts: list[dict]) -> list[list]:
    """SizeStatistics summed (their level histograms element by element)."""
    out = []
    if all(1 in p for p in parts):
        out.append([1, _I64, sum(p[1] for p in parts)])
    for field in (2, 3):
        lists = [p.get(field) for p in parts]
        if all(lists) and len({len(x[1]) for x in lists}) == 1:
            summed = [sum(v) for v in zip(*(x[1] for x in lists), strict=True)]
            out.append([field, _LIST, (_I64, summed)])
    return out
