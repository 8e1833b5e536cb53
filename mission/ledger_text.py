"""The ledger's CSV text built column by column in numpy and written by pyarrow.

``mission.ledger.LedgerFormatter`` uses this when pyarrow is installed. Python's
``'%.10g' % value`` costs about 0.3 us a value and joining the fields row by row
about as much again per field; here each distinct float is formatted by array
arithmetic (a value whose rounding numpy cannot decide safely is handed to Python)
and ``pyarrow.csv.write_csv`` assembles the rows in C++. The bytes are those of
``DataFrame.to_csv(float_format="%.10g")`` (tests compare the two on random frames).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.csv as pa_csv

from analysis.contract import FLOAT_FORMAT

DIGITS = 10  # FLOAT_FORMAT's precision, %.10g
_POW10 = 10.0 ** np.arange(23)  # exact doubles: every power of ten up to 1e22 is one
_IPOW10 = 10 ** np.arange(DIGITS, dtype=np.int64)
_WRITE = pa_csv.WriteOptions(include_header=False, quoting_style="none", batch_size=1 << 16)

# A value's text is taken from a row of `source` (sign, the ten digits of its rounded
# mantissa, constant characters, the exponent's sign and digits) through one of the
# templates below, then the characters it does not have are masked out: the sign
# of a positive value, trailing zero digits and the point before them, a third
# exponent digit below 1e100.
_SIGN, _DOT, _ZERO, _E, _ESIGN, _EXP = 10, 11, 12, 13, 14, 15
_WIDTH = 17  # sign, d . ddddddddd e +ddd
_NONE = -1  # template slot unused
_ALWAYS = 0  # slot needs digit 0, which every value has


def _templates() -> tuple[np.ndarray, np.ndarray]:
    """Per style (fixed with exponent -4 .. 9, then exponential): source column and need.

    A slot's need is the index of the significant digit it requires (shown only if
    the value has that many significant digits): a digit needs itself, the point
    needs the digit after it; -2 marks the sign, -3 the third exponent digit.
    """
    columns = np.full((15, _WIDTH), _ZERO, dtype=np.intp)
    needs = np.full((15, _WIDTH), _NONE, dtype=np.intp)

    def put(style: int, slots: list[tuple[int, int]]) -> None:
        slots = [(_SIGN, -2), *slots]
        for j, (column, need) in enumerate(slots):
            columns[style, j], needs[style, j] = column, need

    for exponent in range(-4, DIGITS):
        style = exponent + 4
        if exponent < 0:  # 0.000ddddddddddd
            lead = [(_ZERO, _ALWAYS), (_DOT, _ALWAYS)] + [(_ZERO, _ALWAYS)] * (-exponent - 1)
            put(style, lead + [(d, d) for d in range(DIGITS)])
        else:  # ddd.ddddddd
            whole = [(d, _ALWAYS) for d in range(exponent + 1)]
            point = [(_DOT, exponent + 1)] if exponent + 1 < DIGITS else []
            put(style, whole + point + [(d, d) for d in range(exponent + 1, DIGITS)])
    put(
        14,
        [(0, _ALWAYS), (_DOT, 1)]
        + [(d, d) for d in range(1, DIGITS)]
        + [(_E, _ALWAYS), (_ESIGN, _ALWAYS), (_EXP, _ALWAYS), (_EXP + 1, _ALWAYS), (_EXP + 2, -3)],
    )
    return columns, needs


_COLUMNS, _NEEDS = _templates()


def _masks() -> tuple[np.ndarray, np.ndarray]:
    """Shown slots and text length by (style, significant digits, negative, e+100)."""
    style, significant, negative, hundreds = np.meshgrid(
        np.arange(15), np.arange(11), [0, 1], [0, 1], indexing="ij"
    )
    need = _NEEDS[style.ravel()]
    shown = (need >= 0) & (need < significant.reshape(-1, 1))
    shown |= (need == -2) & (negative.reshape(-1, 1) == 1)
    shown |= (need == -3) & (hundreds.reshape(-1, 1) == 1)
    return shown, shown.sum(axis=1)


_SHOWN, _LENGTH = _masks()
# every number 0 .. 9999 as four digit characters (one uint32), and its trailing zeros
_FOUR = np.frombuffer(b"".join(b"%04d" % i for i in range(10_000)), dtype=np.uint32)
_ZEROS = np.array([4 - len((b"%04d" % i).rstrip(b"0")) for i in range(10_000)], dtype=np.int64)
# exponents 0 .. 399 as three characters, left-aligned ("05" + pad, "123")
_THREE = np.frombuffer(
    b"".join((b"%02d0" % i if i < 100 else b"%d" % i) + b"\0" for i in range(400)), dtype=np.uint32
)
_CONSTANT = np.frombuffer(b"-.0e", dtype=np.uint8)


def format_floats(values: np.ndarray) -> tuple[np.ndarray, bytes, np.ndarray]:
    """``FLOAT_FORMAT % v`` of each value as Arrow string buffers: (offsets, data, slot).

    Value ``i``'s text is text number ``slot[i]`` (those numpy formats come first). Exact for every double: the
    rounding to ten digits is done in binary (one correctly rounded multiplication
    or division by an exact power of ten, error under 1e-6 of a unit of the tenth
    digit), and any value within 1e-5 of a tie, zero, non-finite, or outside
    1e-12 .. 1e31 is formatted by Python instead.
    """
    values = np.asarray(values, dtype=np.float64)
    n = len(values)
    negative = np.signbit(values)
    size = np.abs(values)
    usable = np.isfinite(size) & (size >= 1e-12) & (size < 1e31)
    exponent = np.zeros(n, dtype=np.int64)
    exponent[usable] = np.floor(np.log10(size[usable]))
    scaled = _scale(size, exponent, usable)
    # log10 can be one off next to a power of ten: move into [1e9, 1e10)
    high = scaled >= 1e10
    low = scaled < 1e9
    if high.any() or low.any():
        exponent += high.astype(np.int64) - low
        scaled = _scale(size, exponent, usable)
    whole = np.floor(scaled)
    fraction = scaled - whole  # exact for doubles >= 1
    mantissa = whole.astype(np.int64) + (fraction > 0.5)
    carry = mantissa == 10**DIGITS  # 9.9999999996 -> 10.00000000: one more digit up
    mantissa[carry] = 10 ** (DIGITS - 1)
    exponent += carry
    usable &= (np.abs(fraction - 0.5) > 1e-5) & (mantissa >= 10 ** (DIGITS - 1))
    usable &= mantissa < 10**DIGITS

    # values of one style (where the point goes, or an exponent) share a template:
    # grouped, each group's characters are a fixed choice of its source columns
    style = np.where((exponent >= -4) & (exponent < DIGITS), exponent + 4, 14).astype(np.int8)
    style[~usable] = 15  # formatted by Python, last
    order = np.argsort(style, kind="stable")  # a radix sort for int8
    counts = np.bincount(style, minlength=16)
    m = n - counts[15]
    fast = order[:m]
    mantissa, exponent, negative, style = (
        mantissa[fast],
        exponent[fast],
        negative[fast],
        style[fast],
    )
    source = np.empty((m, _EXP + 3), dtype=np.uint8)
    high, low = np.divmod(mantissa, 10_000)
    top, middle = np.divmod(high, 10_000)
    four = np.empty((m, 3), dtype=np.uint32)  # as characters: "00dd" "dddd" "dddd"
    four[:, 0] = _FOUR[top]
    four[:, 1] = _FOUR[middle]
    four[:, 2] = _FOUR[low]
    source[:, :DIGITS] = four.view(np.uint8).reshape(m, 12)[:, 2:]
    source[:, _SIGN:_ESIGN] = _CONSTANT
    source[:, _ESIGN] = np.where(exponent < 0, ord("-"), ord("+"))
    power = np.abs(exponent)
    source[:, _EXP:] = _THREE[power].view(np.uint8).reshape(m, 4)[:, :3]
    zeros = np.where(
        low == 0, np.where(middle == 0, 8 + _ZEROS[top], 4 + _ZEROS[middle]), _ZEROS[low]
    )
    key = ((style.astype(np.intp) * 11 + DIGITS - zeros) * 2 + negative) * 2 + (power >= 100)
    shown = _SHOWN[key]

    pieces = []
    start = 0
    for group in np.flatnonzero(counts[:15]).tolist():
        end = start + counts[group]
        chars = source[start:end].take(_COLUMNS[group], axis=1)
        pieces.append(chars[shown[start:end]].tobytes())
        start = end
    lengths = np.empty(n, dtype=np.int64)
    lengths[:m] = _LENGTH[key]
    rest = [(FLOAT_FORMAT % v).encode() for v in values[order[m:]].tolist()]
    lengths[m:] = [len(t) for t in rest]
    offsets = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(lengths, out=offsets[1:])
    position = np.empty(n, dtype=np.intp)
    position[order] = np.arange(n)
    return offsets, b"".join(pieces + rest), position


def _scale(size: np.ndarray, exponent: np.ndarray, usable: np.ndarray) -> np.ndarray:
    """``size * 10**(9 - exponent)`` with one rounding (0 where not usable)."""
    shift = np.where(usable, DIGITS - 1 - exponent, 0)
    power = _POW10[np.clip(np.abs(shift), 0, 22)]
    with np.errstate(invalid="ignore", over="ignore"):  # inf and nan are not usable anyway
        out = np.where(shift >= 0, size * power, size / power)
    out[~usable] = 5e9
    return out


def float_strings(values: np.ndarray) -> tuple[pa.StringArray, np.ndarray]:
    """A float column as (its distinct texts, each row's index into them).

    Distinct bit patterns, not values: -0.0 equals 0.0 but is written "-0".
    """
    # a hash table, not a sort: the order of the distinct texts does not matter
    inverse, bits = pd.factorize(np.ascontiguousarray(values, dtype=np.float64).view(np.int64))
    offsets, data, slot = format_floats(bits.view(np.float64))
    text = pa.StringArray.from_buffers(len(bits), pa.py_buffer(offsets), pa.py_buffer(data))
    return text, slot[inverse]


def column_strings(
    values: np.ndarray, labels: tuple[str, ...] | None
) -> tuple[pa.Array, np.ndarray]:
    """One column as (distinct CSV fields, index of each row's field)."""
    if labels is not None:
        return pa.array(labels, type=pa.string()), values
    if values.dtype == bool:
        return pa.array(["False", "True"]), values.astype(np.intp)
    if values.dtype.kind in "iu":
        unique, inverse = np.unique(values, return_inverse=True)
        return pa.array(unique).cast(pa.string()), inverse  # exact decimal, as str()
    return float_strings(values)


def quotable(text: str) -> bool:
    """Whether pandas would quote ``text`` (pyarrow refuses to write it unquoted)."""
    return not text or any(c in text for c in ',"\r\n')


def write_rows(strings: list[pa.Array], names: list[str]) -> bytes:
    """The rows of equally long string columns, comma-separated, one line each."""
    sink = pa.BufferOutputStream()
    pa_csv.write_csv(pa.Table.from_arrays(strings, names=names), sink, _WRITE)
    return sink.getvalue().to_pybytes()


def lines(text: pa.Array) -> bytes:
    """Distinct fields one a line, for a CSV parser."""
    return write_rows([text], ["text"])


class ArrowFormatter:
    """``LedgerFormatter``'s work in Arrow: a column's rows as one string array.

    A column whose dtype, shape, bytes and labels are those of the previous run
    (the request times and shared context are the same in every run of a study)
    reuses that run's array.
    """

    def __init__(self) -> None:
        #: column -> (values, labels, (distinct fields, index), one string per row)
        self._last: dict[
            str, tuple[np.ndarray, tuple | None, tuple[pa.Array, np.ndarray], pa.Array]
        ] = {}

    def format(
        self, columns: dict, names: list[str], same_as: dict[str, str]
    ) -> tuple[bytes, dict[str, tuple[pa.Array, np.ndarray]]]:
        """The CSV rows of ``names`` and each column's (distinct fields, index).

        ``same_as`` maps a column to an earlier one whose text it has when the two
        hold the same bytes (observed_reward is reward without observation noise).
        """
        labels = columns.get("_labels", {})
        strings: dict[str, pa.Array] = {}
        done: dict[str, tuple[pa.Array, np.ndarray]] = {}
        fresh: dict[str, tuple[np.ndarray, tuple | None]] = {}
        for name in names:
            values = np.ascontiguousarray(columns[name])
            label = tuple(labels[name]) if name in labels else None
            last = self._last.get(name)
            if last is not None and last[1] == label and _same(last[0], values):
                done[name], strings[name] = last[2], last[3]
            else:
                fresh[name] = (values, label)
        twins = {
            k: t
            for k, t in same_as.items()
            if k in fresh and t in fresh and _same(fresh[k][0], fresh[t][0])
        }
        # the float columns share one set of distinct texts: one call formats them all,
        # and a value two columns hold (reward and oracle_reward, often) is formatted once
        floats = [
            k
            for k, (v, label) in fresh.items()
            if label is None and v.dtype.kind == "f" and k not in twins
        ]
        if floats:
            text, index = float_strings(np.concatenate([fresh[k][0] for k in floats]))
            start = 0
            for k in floats:
                done[k] = (text, index[start : start + len(fresh[k][0])])
                start += len(fresh[k][0])
        for name, (values, label) in fresh.items():
            if name in twins:
                continue
            if name not in done:
                done[name] = column_strings(values, label)
            text, index = done[name]
            strings[name] = text.take(pa.array(index))
        for name, twin in twins.items():
            done[name], strings[name] = done[twin], strings[twin]
        for name, (values, label) in fresh.items():
            self._last[name] = (values.copy(), label, done[name], strings[name])
        done = {k: done[k] for k in names}  # in column order, as the Python formatter's
        if not names or len(strings[names[0]]) == 0:
            return b"", done
        return write_rows([strings[k] for k in names], names), done


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Identical dtype, shape and bytes (unlike ``==``, tells -0.0 from 0.0)."""
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
