"""The ledger's CSV text built in numpy and assembled by one pyarrow ``take``.

``mission.ledger.LedgerFormatter`` uses this when pyarrow is installed. Python's
``'%.10g' % value`` costs about 0.3 us a value and joining the fields row by row
about as much again per field. Here each distinct float is formatted by array
arithmetic into a fixed-width slot (a value whose rounding numpy cannot decide
safely is handed to Python), every distinct field's text ends in a comma, and a
run's rows are one ``take`` of those texts in row-major order: the taken array's
data buffer is the CSV text once each row's last comma is made a newline. The
bytes are those of ``DataFrame.to_csv(float_format="%.10g")`` (tests compare the
two on random frames).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
import pyarrow as pa

from analysis.contract import FLOAT_FORMAT

DIGITS = 10  # FLOAT_FORMAT's precision, %.10g
_POW10 = 10.0 ** np.arange(23)  # exact doubles: every power of ten up to 1e22 is one
#: a value's slot: a spare byte for the sign, up to 15 characters of digits, zeros
#: and point, "e+dd", the comma (21 bytes), in whole words
_SLOT = 24
#: rows per ``take``: the text of one stays far below 2 GB (Arrow's 32-bit offsets)
CHUNK_ROWS = 1 << 16
#: neighbouring fresh columns with at most this many combinations of texts (subtask,
#: actor, location, asleep: 120) are one field of the take: fewer strings to lay out
COMBINE = 1024
#: a dictionary at least this large gets 64-bit offsets (tests lower it)
LARGE = 2**31 - 1
# every number 0 .. 9999 as four digit characters (one uint32), and its trailing zeros
_FOUR = np.frombuffer(b"".join(b"%04d" % i for i in range(10_000)), dtype=np.uint32)
_ZEROS = np.array([4 - len((b"%04d" % i).rstrip(b"0")) for i in range(10_000)], dtype=np.int64)
_TWO = np.frombuffer(b"".join(b"%02d" % i for i in range(100)), dtype=np.uint16)
_ZERO, _POINT, _MINUS, _PLUS, _E, _COMMA, _NEWLINE = (ord(c) for c in "0.-+e,\n")


@dataclass(frozen=True, slots=True)
class Field:
    """One CSV field of every row: distinct texts (separator included) and each row's.

    ``parsed`` is, for a float column, the value a reader parses from each row's
    text (the %.10g-rounded value, not the full double); None otherwise.
    """

    text: pa.Array
    index: np.ndarray
    parsed: np.ndarray | None = None


def float_texts(values: np.ndarray) -> tuple[pa.Array, np.ndarray, np.ndarray]:
    """``FLOAT_FORMAT % v + ","`` of each value: (texts, where, parsed).

    Value ``i``'s text is ``texts[where[i]]`` (the strings between are unused), and
    ``parsed[i]`` is what ``float`` or ``pandas.read_csv`` makes of it. Exact for
    every double: the rounding to ten digits is done in binary (one correctly
    rounded multiplication or division by an exact power of ten, error under 1e-6
    of a unit of the tenth digit), and any value within 1e-5 of a tie, zero,
    non-finite, or outside 1e-12 .. 1e31 is formatted by Python instead.
    """
    values = np.asarray(values, dtype=np.float64)
    n = len(values)
    negative = np.signbit(values)
    size = np.abs(values)
    usable = np.isfinite(size) & (size >= 1e-12) & (size < 1e31)
    size = np.where(usable, size, 1.0)  # the others are Python's: any harmless number
    exponent = np.floor(np.log10(size)).astype(np.int64)
    scaled = _scale(size, exponent)
    # log10 can be one off next to a power of ten: move into [1e9, 1e10)
    off = np.flatnonzero((scaled >= 1e10) | (scaled < 1e9))
    if len(off):
        exponent[off] += np.where(scaled[off] >= 1e10, 1, -1)
        scaled[off] = _scale(size[off], exponent[off])
    whole = np.floor(scaled)
    fraction = scaled - whole  # exact for doubles >= 1
    mantissa = whole.astype(np.int64) + (fraction > 0.5)
    carry = mantissa == 10**DIGITS  # 9.9999999996 -> 10.00000000: one more digit up
    mantissa[carry] = 10 ** (DIGITS - 1)
    exponent += carry
    usable &= (np.abs(fraction - 0.5) > 1e-5) & (mantissa >= 10 ** (DIGITS - 1))
    usable &= mantissa < 10**DIGITS
    mantissa[~usable] = 10 ** (DIGITS - 1)

    # the text's value, as a reader computes it: the ten digits times 10**(exponent-9),
    # both exact doubles (|exponent - 9| <= 22 here), so one correctly rounded operation
    shift = exponent - (DIGITS - 1)
    power = _POW10[np.abs(shift)]
    parsed = np.where(shift >= 0, mantissa * power, mantissa / power)
    np.negative(parsed, out=parsed, where=negative)

    high, low = np.divmod(mantissa, 10_000)
    top, middle = np.divmod(high, 10_000)
    zeros = _ZEROS[low]  # trailing zeros of the ten digits
    zeros += (zeros == 4) * (_ZEROS[middle] + (_ZEROS[middle] == 4) * _ZEROS[top])
    significant = DIGITS - zeros
    fixed = (exponent >= -4) & (exponent < DIGITS)
    point_after = np.where(fixed, exponent, 0)  # the exponential form is d.ddd then e+dd
    point = 6 + point_after  # the point's column in the slot (column 0 is for a sign)
    slots = np.zeros((n, _SLOT // 8), dtype=np.uint64)
    slots[:, 0], slots[:, 1] = _with_point(_FOUR[top], _FOUR[middle], _FOUR[low], point)
    base = np.arange(0, n * _SLOT, _SLOT, dtype=np.int64)
    flat = slots.view(np.uint8).reshape(-1)
    first = 4 + np.minimum(point_after, 0)  # a sign's column: the text starts after it
    flat[base + first] = _MINUS
    stop = np.where(significant - 1 > point_after, 6 + significant, point)
    scientific = np.flatnonzero(~fixed & usable)
    if len(scientific):  # "e-05": the stripped zeros' columns take it
        at = (base + stop)[scientific]
        flat[at] = _E
        flat[at + 1] = np.where(exponent[scientific] < 0, _MINUS, _PLUS)
        two = _TWO[np.abs(exponent[scientific])].view(np.uint8).reshape(-1, 2)
        flat[at + 2] = two[:, 0]
        flat[at + 3] = two[:, 1]
        stop[scientific] += 4
    flat[base + stop] = _COMMA

    rest = np.flatnonzero(~usable)
    texts = [FLOAT_FORMAT % v for v in values[rest].tolist()]
    parsed[rest] = [float(t) for t in texts]  # "-0" is -0.0, as for read_csv
    extra = [(t + ",").encode() for t in texts]
    offsets = np.empty(2 * n + len(rest) + 1, dtype=np.int64)
    offsets[0 : 2 * n : 2] = base + first + 1 - negative
    offsets[1 : 2 * n : 2] = base + stop + 1
    offsets[2 * n] = n * _SLOT
    np.cumsum([len(t) for t in extra], out=offsets[2 * n + 1 :])
    offsets[2 * n + 1 :] += n * _SLOT
    where = np.arange(0, 2 * n, 2, dtype=np.int64)
    where[rest] = 2 * n + np.arange(len(rest))
    data = flat if not extra else np.concatenate([flat, np.frombuffer(b"".join(extra), np.uint8)])
    return _strings(offsets, data), where, parsed


def _masks() -> np.ndarray:
    """Per point column c: the 128-bit masks of the bytes before c and after c, and
    the point at c, each as (low word, high word)."""
    every = (1 << 128) - 1
    words = []
    for c in range(16):
        below = (1 << 8 * c) - 1
        above = every ^ ((1 << 8 * (c + 1)) - 1)
        words.append([w for x in (below, above, _POINT << 8 * c) for w in (x % 2**64, x >> 64)])
    return np.array(words, dtype=np.uint64).T


_MASKS = _masks()
_ZEROS_LOW = np.uint64(int.from_bytes(b"000", "little"))
_ZERO_HIGH = np.uint64(_ZERO << 56)


def _with_point(top: np.ndarray, middle: np.ndarray, low: np.ndarray, point: np.ndarray):
    """The 16 characters "0" "0000" ten digits "0" with a point put in before column
    ``point``, the characters after it moved right by one, as two words.

    ``top``, ``middle``, ``low`` are the digits as four characters each ("00dd",
    "dddd", "dddd"). Every fixed-point text is then a contiguous piece: 12.5 is
    "0000012.50000000", 0.00125 "00.000125000000", each starting after column 4
    (or one more zero before the point).
    """
    u64 = np.uint64
    top, middle, low = (x.astype(u64) for x in (top, middle, low))
    first = _ZEROS_LOW | (top << u64(24)) | ((middle & u64(0xFF)) << u64(56))
    second = (middle >> u64(8)) | (low << u64(24)) | _ZERO_HIGH
    moved_first = first << u64(8)
    moved_second = (second << u64(8)) | (first >> u64(56))
    below_1, below_2, above_1, above_2, dot_1, dot_2 = (m[point] for m in _MASKS)
    return (
        (first & below_1) | (moved_first & above_1) | dot_1,
        (second & below_2) | (moved_second & above_2) | dot_2,
    )


def _scale(size: np.ndarray, exponent: np.ndarray) -> np.ndarray:
    """``size * 10**(9 - exponent)`` with one rounding."""
    shift = DIGITS - 1 - exponent
    power = _POW10[np.abs(shift)]
    return np.where(shift >= 0, size * power, size / power)


def _strings(offsets: np.ndarray, data: np.ndarray) -> pa.Array:
    """A string array over ``data`` (64-bit offsets only when 32 bits cannot hold them)."""
    if offsets[-1] >= LARGE:
        kind, offsets = pa.large_string(), offsets.astype(np.int64, copy=False)
    else:
        kind, offsets = pa.string(), offsets.astype(np.int32)
    return pa.Array.from_buffers(
        kind, len(offsets) - 1, [None, pa.py_buffer(offsets), pa.py_buffer(data)]
    )


def _offset_type(text: pa.Array) -> type:
    return np.int64 if pa.types.is_large_string(text.type) else np.int32


def float_fields(columns: dict[str, np.ndarray], names: list[str]) -> dict[str, Field]:
    """The float columns ``names`` as Fields sharing one set of distinct texts.

    Distinct bit patterns, not values: -0.0 equals 0.0 but is written "-0". A value
    two columns hold (reward and oracle_reward, often) is formatted once.
    """
    sizes = [len(columns[k]) for k in names]
    values = np.concatenate([columns[k] for k in names]).astype(np.float64, copy=False)
    # a hash table, not a sort: the order of the distinct texts does not matter
    inverse, bits = pd.factorize(values.view(np.int64))
    text, where, parsed = float_texts(bits.view(np.float64))
    out = {}
    start = 0
    for name, size in zip(names, sizes, strict=True):
        index = inverse[start : start + size]
        out[name] = Field(text, where[index], parsed[index])
        start += size
    return out


def other_field(values: np.ndarray, labels: tuple[str, ...] | None) -> Field:
    """A label, boolean or integer column as a Field."""
    if labels is not None:
        return Field(pa.array([t + "," for t in labels], type=pa.string()), values)
    if values.dtype == bool:
        return Field(pa.array(["False,", "True,"]), values.astype(np.intp))
    # exact decimal, as str(); one distinct value (run, seed) is the common case
    if len(values) and values.min() == values.max():
        return Field(pa.array([f"{values[0]},"]), np.zeros(len(values), dtype=np.intp))
    inverse, unique = pd.factorize(values)
    return Field(pa.array([f"{v}," for v in unique.tolist()], type=pa.string()), inverse)


def rows_text(fields: list[Field]) -> bytes:
    """The rows of ``fields``, one ``take`` a chunk of rows.

    Every text ends in a comma, so the taken strings' data is the rows' text but for
    the comma that ends each row, which becomes the newline.
    """
    every, starts = _catalogue(fields)
    rows = len(fields[0].index)
    chunks = []
    for lo in range(0, rows, CHUNK_ROWS):
        hi = min(rows, lo + CHUNK_ROWS)
        taken = _take(every, starts, [f.index[lo:hi] for f in fields])
        offsets = np.frombuffer(taken.buffers()[1], dtype=_offset_type(taken))
        data = taken.buffers()[2]
        np.frombuffer(data, dtype=np.uint8)[offsets[len(fields) :: len(fields)] - 1] = _NEWLINE
        chunks.append(data[: offsets[len(taken)]].to_pybytes())
    return chunks[0] if len(chunks) == 1 else b"".join(chunks)


def joined(fields: list[Field], every_row: bool = False) -> Field:
    """Neighbouring fields as one: the combinations of their texts the rows use (with
    ``every_row``, each row's own, for fields whose combinations would be too many)."""
    if every_row:
        members = [f.index for f in fields]
        index = np.arange(len(fields[0].index))
    else:
        sizes = [len(f.text) for f in fields]
        code = np.zeros(len(fields[0].index), dtype=np.int64)
        for field, size in zip(fields, sizes, strict=True):
            code = code * size + field.index
        present = np.bincount(code, minlength=int(np.prod(sizes))) > 0
        members = list(np.unravel_index(np.flatnonzero(present), sizes))
        index = (np.cumsum(present) - 1)[code]
    taken = _take(*_catalogue(fields), members)
    offsets = np.frombuffer(taken.buffers()[1], dtype=_offset_type(taken))
    data = np.frombuffer(taken.buffers()[2], dtype=np.uint8)
    return Field(_strings(offsets[: len(taken) + 1 : len(fields)].copy(), data), index)


def _catalogue(fields: list[Field]) -> tuple[pa.Array, list[int]]:
    """Every field's texts in one array (a set of texts fields share, once: the float
    columns all share one), and the position of each field's first text in it."""
    shared = {id(f.text): f.text for f in fields}
    first = dict(zip(shared, np.cumsum([0] + [len(t) for t in shared.values()])[:-1], strict=True))
    texts = list(shared.values())
    if any(pa.types.is_large_string(t.type) for t in texts):
        texts = [t.cast(pa.large_string()) for t in texts]
    return pa.concat_arrays(texts), [first[id(f.text)] for f in fields]


def _take(every: pa.Array, starts: list[int], indexes: list[np.ndarray]) -> pa.Array:
    """For each row, the texts ``indexes[j][row]`` of field ``j``, one after another."""
    index = np.empty((len(indexes[0]), len(indexes)), dtype=np.int64)
    for j, (field_index, start) in enumerate(zip(indexes, starts, strict=True)):
        np.add(field_index, start, out=index[:, j])
    return every.take(pa.array(index.reshape(-1)))


class ArrowFormatter:
    """``LedgerFormatter``'s work in numpy and Arrow.

    A column whose dtype, shape, bytes and labels are those of the previous run
    (the request times and shared context are the same in every run of a study)
    reuses that run's Field.
    """

    def __init__(self) -> None:
        #: column -> (values, labels, its Field)
        self._last: dict[str, tuple[np.ndarray, tuple | None, Field]] = {}
        #: neighbouring reused columns -> (their Fields, those as one)
        self._joined: dict[tuple[str, ...], tuple[list[Field], Field]] = {}

    def format(
        self, columns: dict, names: list[str], same_as: dict[str, str]
    ) -> tuple[bytes, dict[str, Field]]:
        """The CSV rows of ``names`` and each column's Field.

        ``same_as`` maps a column to an earlier one whose text it has when the two
        hold the same bytes (observed_reward is reward without observation noise).
        """
        labels = columns.get("_labels", {})
        done: dict[str, Field] = {}
        fresh: dict[str, tuple[np.ndarray, tuple | None]] = {}
        for name in names:
            values = np.ascontiguousarray(columns[name])
            label = tuple(labels[name]) if name in labels else None
            last = self._last.get(name)
            if last is not None and last[1] == label and _same(last[0], values):
                if len(last[2].text) > len(values):  # reused: keep only the texts it uses
                    self._last[name] = last = (last[0], label, _own(last[2]))
                done[name] = last[2]
            else:
                fresh[name] = (values, label)
        twins = {
            k: t
            for k, t in same_as.items()
            if k in fresh and t in fresh and _same(fresh[k][0], fresh[t][0])
        }
        floats = [
            k
            for k, (v, label) in fresh.items()
            if label is None and v.dtype.kind == "f" and k not in twins
        ]
        if floats:
            done.update(float_fields({k: fresh[k][0] for k in floats}, floats))
        for name, (values, label) in fresh.items():
            if name not in done and name not in twins:
                done[name] = other_field(values, label)
        for name, twin in twins.items():
            done[name] = done[twin]
        for name, (values, label) in fresh.items():
            self._last[name] = (values.copy(), label, done[name])
        done = {k: done[k] for k in names}  # in column order, as the Python formatter's
        if not names or len(done[names[0]].index) == 0:
            return b"", done
        return rows_text(self._fewer(names, fresh, done)), done

    def _fewer(self, names: list[str], fresh: dict, done: dict[str, Field]) -> list[Field]:
        """The rows' fields, fewer: neighbouring reused columns as one (made once, kept
        while they are reused), neighbouring fresh ones with few combinations as one."""
        out: list[Field] = []
        stretch: list[str] = []
        combinations = 0  # of the fresh stretch; 0 while it is one of reused columns

        def close() -> None:
            fields = [done[k] for k in stretch]
            if len(fields) == 1:
                out.append(fields[0])
            elif combinations:
                out.append(joined(fields))
            else:
                key = tuple(stretch)
                last = self._joined.get(key)
                if last is None or any(a is not b for a, b in zip(last[0], fields, strict=True)):
                    joint = joined(fields, every_row=True)
                    last = self._joined[key] = (fields, joint)
                out.append(last[1])

        for name in names:
            size = len(done[name].text) if name in fresh else 0  # 0: reused
            both_reused = stretch and not size and not combinations
            both_few = size and combinations and size * combinations <= COMBINE
            if both_reused or both_few:
                stretch.append(name)
                combinations *= size
                continue
            if stretch:
                close()
            stretch, combinations = [name], size
        close()
        return out


def _own(field: Field) -> Field:
    """``field`` with texts of its own: those its rows use, not the run's shared ones."""
    used, index = np.unique(field.index, return_inverse=True)
    return Field(field.text.take(pa.array(used)), index, field.parsed)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Identical dtype, shape and bytes (unlike ``==``, tells -0.0 from 0.0)."""
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
