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
read into ``(field id, type, value)`` triples and footers written back (each part's
footer is checked to come back byte for byte). A part is copied only when every
field of its footer is one whose meaning is known here: a page index, a bloom
filter, encryption, a second row group, unlike schemas or dictionaries make ``plan``
raise ``Unjoinable``, and the caller re-encodes instead.
"""

from __future__ import annotations

import contextlib
import os
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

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


#: a struct's field: (field id, compact protocol type, value)
Field = tuple[int, int, Any]
Struct = Sequence[Field]


class Unjoinable(ValueError):
    """A part whose footer holds something this module does not move safely."""


_INTEGERS = frozenset({_I16, _I32, _I64})


# The reading and writing below run once per field of every part's footer (a thousand
# of them in a ledger part), so they are plain functions on (bytes, offset) with the
# varints inlined: a method call per byte made the join's footer reading take seconds.


def read_struct(data: bytes, at: int = 0) -> tuple[Struct, int]:
    """The struct at ``data[at:]`` as ``(field id, type, value)`` triples, and the offset
    after it. A list or set is ``(element type, items)``; a binary, ``bytes``.

    Tuples, not lists: the join holds the column metadata of every part, and tuples
    of numbers and bytes are left alone by the garbage collector, whose passes over
    as many lists took longer than reading the footers.

    Raises:
        Unjoinable: a type a Parquet footer does not use, or the data ends inside it.
    """
    try:
        return _struct(data, at)
    except IndexError:
        raise Unjoinable("a footer or page header cut short") from None


def _uvarint(data: bytes, at: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        b = data[at]
        at += 1
        value |= (b & 0x7F) << shift
        if b < 0x80:
            return value, at
        shift += 7


def _struct(data: bytes, at: int) -> tuple[Struct, int]:
    fields: list[Field] = []
    field = 0
    while True:
        header = data[at]
        at += 1
        if not header:
            return tuple(fields), at
        kind = header & 0x0F
        if header >> 4:
            field += header >> 4
        else:
            n, at = _uvarint(data, at)
            field = (n >> 1) ^ -(n & 1)
        if kind in _INTEGERS:
            n = data[at]
            if n < 0x80:
                at += 1
            else:
                n, at = _uvarint(data, at)
            value: object = (n >> 1) ^ -(n & 1)
        elif kind == _STRUCT:
            value, at = _struct(data, at)
        else:
            value, at = _value(kind, data, at)
        fields.append((field, kind, value))


def _value(kind: int, data: bytes, at: int) -> tuple[object, int]:
    """A value of any type but a struct (``_struct`` reads those itself)."""
    if kind in (_TRUE, _FALSE):  # a struct field's boolean is its type
        return kind == _TRUE, at
    if kind == _I8:
        return data[at], at + 1
    if kind in _INTEGERS:
        n, at = _uvarint(data, at)
        return (n >> 1) ^ -(n & 1), at
    if kind == _DOUBLE:
        if at + 8 > len(data):
            raise IndexError
        return data[at : at + 8], at + 8
    if kind == _BINARY:
        size, at = _uvarint(data, at)
        if at + size > len(data):
            raise IndexError
        return data[at : at + size], at + size
    if kind == _STRUCT:
        return _struct(data, at)
    if kind in (_LIST, _SET):
        header = data[at]
        at += 1
        size, element = header >> 4, header & 0x0F
        if size == 15:
            size, at = _uvarint(data, at)
        items: list = []
        if element in (_TRUE, _FALSE):
            # a boolean element is a byte (1 true, 2 false), kept as it was
            if at + size > len(data):
                raise IndexError
            return (element, tuple(data[at : at + size])), at + size
        for _ in range(size):
            item, at = _struct(data, at) if element == _STRUCT else _value(element, data, at)
            items.append(item)
        return (element, tuple(items)), at
    raise Unjoinable(f"compact protocol type {kind} (not in a Parquet footer)")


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
    elif kind in _INTEGERS:
        _zigzag(value, out)
    elif kind == _DOUBLE:
        out += value
    elif kind == _BINARY:
        _varint(len(value), out)
        out += value
    elif kind in (_LIST, _SET):
        element, items = value
        _list_header(element, len(items), out)
        if element in (_TRUE, _FALSE):
            out += bytes(items)
        elif element == _STRUCT:
            for item in items:
                write_struct(item, out)
        else:
            for item in items:
                _write_value(element, item, out)
    else:
        write_struct(value, out)


def _list_header(element: int, size: int, out: bytearray) -> None:
    if size < 15:
        out.append(size << 4 | element)
    else:
        out.append(0xF0 | element)
        _varint(size, out)


def write_struct(fields: Struct, out: bytearray) -> None:
    """Append a struct read by ``read_struct`` (possibly changed) to ``out``."""
    last = 0
    for field, kind, value in fields:
        if kind in (_TRUE, _FALSE):
            kind = _TRUE if value else _FALSE
        if 0 < field - last <= 15:
            out.append((field - last) << 4 | kind)
        else:
            out.append(kind)
            _zigzag(field, out)
        if kind in _INTEGERS:
            n = (value << 1) ^ (value >> 63)
            if n < 0x80:
                out.append(n)
            else:
                _varint(n, out)
        elif kind == _STRUCT:
            write_struct(value, out)
        elif kind not in (_TRUE, _FALSE):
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
    meta: dict[int, Field]  # ColumnMetaData fields by id


@dataclass
class Part:
    """One part's footer, as the join needs it."""

    path: Path
    #: the footer's fields, its row group left out (that is ``rows`` and ``chunks``)
    footer: Struct
    rows: int
    chunks: list[_Chunk]


class Footers:
    """Parts' footers, each read once: ``plan`` reads those of its parts, and a study
    hands it those read while its other runs went on (``note``), so that the join
    left after the last run is page copies.

    A field equal in several parts (the schema, most column metadata) is held once:
    500 parts' footers take a few MB instead of 50.
    """

    def __init__(self) -> None:
        self._parts: dict[Path, Part] = {}
        self._shared: dict[Field, Field] = {}

    def read(self, path: Path) -> Part:
        """``path``'s footer, read now unless it was before.

        Raises:
            Unjoinable: the footer holds something ``write`` cannot copy as it is.
            OSError: the part cannot be read.
        """
        part = self._parts.get(path)
        if part is None:
            with open(path, "rb") as fh:
                try:
                    part = _read_part(path, fh, self._shared)
                except (KeyError, TypeError, struct.error) as exc:  # fields of unlike types
                    raise Unjoinable(
                        f"{path.name}: a footer not as written here ({exc!r})"
                    ) from None
            self._parts[path] = part
        return part

    def note(self, path: Path) -> None:
        """Read ``path``'s footer ahead of the join; one that cannot be read is left
        for ``plan`` to meet (and say why)."""
        with contextlib.suppress(OSError, Unjoinable):
            self.read(path)

    def clear(self) -> None:
        self._parts.clear()
        self._shared.clear()


@dataclass
class Plan:
    """What ``write`` joins: the first part's footer fields and each part's columns."""

    template: Struct
    parts: list[Part]


def plan(paths: list[Path], footers: Footers | None = None) -> Plan:
    """Read every part's footer (and dictionary pages), unless ``footers`` holds it
    already, and check they can be joined.

    Raises:
        Unjoinable: a part holds something ``write`` cannot copy as it is.
        OSError: a part cannot be read.
    """
    footers = footers or Footers()
    parts = [footers.read(path) for path in paths]
    if not parts:
        raise Unjoinable("no parts")
    first = parts[0]
    kept = [f for f in first.footer if f[0] not in (_ROWS, _ROW_GROUPS)]
    for part in parts[1:]:
        if [f for f in part.footer if f[0] not in (_ROWS, _ROW_GROUPS)] != kept:
            raise Unjoinable(f"{part.path.name}: its schema or file metadata differ")
        for chunk, other in zip(part.chunks, first.chunks, strict=True):
            if chunk.dictionary != other.dictionary:
                raise Unjoinable(f"{part.path.name}: a dictionary page differs")
            if any(chunk.meta[f] != other.meta[f] for f in _SAME_META):
                raise Unjoinable(f"{part.path.name}: a column's type or encodings differ")
    return Plan(first.footer, parts)


def _read_part(path: Path, fh: IO[bytes], shared: dict[Field, Field]) -> Part:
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
    fields, _ = read_struct(footer)
    again = bytearray()
    write_struct(fields, again)
    if bytes(again) != footer or {f for f, _, _ in fields} - _FILE_FIELDS:
        raise Unjoinable("a footer this module does not read and write back as it was")
    groups = next((v[1] for f, _, v in fields if f == _ROW_GROUPS), ())
    if len(groups) != 1:
        raise Unjoinable(f"{len(groups)} row groups (expected one)")
    group = {f: v for f, _, v in groups[0]}
    if set(group) - _GROUP_FIELDS or not {1, 3} <= set(group):
        raise Unjoinable("a row group field this module does not know")
    chunks = [_chunk(fh, c, end, shared) for c in group[1][1]]
    kept = tuple(
        (f, kind, (_STRUCT, ()))
        if f == _ROW_GROUPS
        else shared.setdefault((f, kind, v), (f, kind, v))
        for f, kind, v in fields
    )
    return Part(path, kept, group[3], chunks)


def _chunk(fh: IO[bytes], column: Struct, end: int, shared: dict[Field, Field]) -> _Chunk:
    chunk = {f: v for f, _, v in column}
    # file_path (1) empty, file_offset (2) zero, as parquet-cpp writes them; no page
    # index (4 to 7) or encryption (8, 9)
    if set(chunk) - {1, 2, 3} or chunk.get(1) or chunk.get(2) or 3 not in chunk:
        raise Unjoinable("a column chunk field this module does not move")
    meta = {f[0]: shared.setdefault(f, f) for f in chunk[3]}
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
        fields, at = read_struct(dictionary)
        header = {f: v for f, _, v in fields}
        if (
            header.get(1) != _DICTIONARY_PAGE
            or 2 not in header
            or at + header.get(3, -1) != len(dictionary)
        ):
            raise Unjoinable("a dictionary page not followed at once by the data pages")
        unpacked = at + header[2]
    return _Chunk(start, size, dictionary, unpacked, meta)


def write(sink: IO[bytes], plan: Plan, group_rows: int, append: Callable) -> None:
    """The joined file: the parts' pages in row groups of at least ``group_rows`` rows
    (the last may have fewer), then the footer. ``append(source, start, size, sink)``
    copies bytes of an open part to the end of ``sink``."""
    sink.write(MAGIC)
    at = len(MAGIC)
    groups = []
    batch: list[Part] = []
    rows = 0
    for number, part in enumerate(plan.parts):
        batch.append(part)
        rows += part.rows
        if rows >= group_rows or number == len(plan.parts) - 1:
            group, at = _write_group(sink, batch, at, len(groups), append)
            groups.append(group)
            batch, rows = [], 0
    fields = []
    for field, kind, value in plan.template:
        if field == _ROWS:
            value = sum(part.rows for part in plan.parts)
        elif field == _ROW_GROUPS:
            value = (_STRUCT, groups)
        fields.append([field, kind, value])
    footer = bytearray()
    write_struct(fields, footer)
    sink.write(bytes(footer) + struct.pack("<I", len(footer)) + MAGIC)


def _write_group(
    sink: IO[bytes], batch: list[Part], at: int, ordinal: int, append: Callable
) -> tuple[list[list], int]:
    files = [open(part.path, "rb") for part in batch]  # noqa: SIM115 (closed below)
    try:
        columns = []
        first_at = at
        for j in range(len(batch[0].chunks)):
            chunks = [part.chunks[j] for part in batch]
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
        [3, _I64, sum(part.rows for part in batch)],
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
