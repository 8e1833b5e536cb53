"""The ledger's CSV text compiled with Numba: the same bytes as :mod:`mission.ledger_text`.

Why compiled: the numpy code formats a float in a dozen array passes over fixed
24-byte slots, and lays out the rows with a pyarrow ``take`` of one index per
field and row; a study's workers spend more CPU there than on anything but the
simulation. Here each distinct float is formatted in one scalar pass, straight
into a compact buffer, and each row's fields are copied straight into the text.

Why the bytes are the same: the rounding is the numpy code's, operation for
operation (one correctly rounded multiplication or division by an exact power of
ten, the digits decided only more than 1e-5 of a unit away from a tie), and what
it cannot decide safely (zero, non-finite, outside 1e-12 .. 1e31, near a tie) is
handed to Python's ``'%.10g'`` as there. tests/test_ledger_text_kernel.py checks
the texts and the parsed values against Python on the numpy code's hard cases.

Numba is optional: :func:`mission.ledger_text.compiled_kernels` imports this module
on first use and runs the numpy code where that fails. The compiled code is cached
in ~/.cache/mission-sim/numba (``cache=True``): compiled once per machine, loaded after that.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pyarrow as pa

from analysis.contract import FLOAT_FORMAT
from mission import ledger_text
from policies import compiled

#: the longest text: a sign, "0.0001" and nine more digits, or d.ddddddddde+dd, a comma
MAX_TEXT = 18
_POW10 = 10.0 ** np.arange(23)  # exact doubles: every power of ten up to 1e22 is one
_LOW, _HIGH = 10**9, 10**10  # the ten-digit mantissas
_ZERO, _POINT, _MINUS, _PLUS, _E, _COMMA, _NEWLINE = (ord(c) for c in "0.-+e,\n")


jit = compiled.jit()


@jit
def _scale(size, exponent):
    """``size * 10**(9 - exponent)`` with one rounding (``|9 - exponent| <= 22``)."""
    shift = 9 - exponent
    if shift >= 0:
        return size * _POW10[shift]
    return size / _POW10[-shift]


@jit
def format_floats(values, data, offsets, parsed, undecided):
    """Each value's ``'%.10g,'`` into ``data`` from ``offsets[i]`` to ``offsets[i + 1]``,
    and what a reader parses from it into ``parsed``.

    A value this cannot decide safely gets an empty text, and its index goes into
    ``undecided``; returns how many did.
    """
    digits = np.empty(10, dtype=np.int64)
    count = 0
    # unsigned positions: no check for a negative index in each write
    one = numba.uint64(1)
    at = numba.uint64(0)
    offsets[0] = 0
    for i in range(values.shape[0]):
        value = values[i]
        size = abs(value)
        exponent = 0
        mantissa = 0
        usable = math.isfinite(size) and size >= 1e-12 and size < 1e31
        if usable:
            exponent = int(math.floor(math.log10(size)))
            # the powers of ten the table holds (never out of it, as numpy's log10's)
            usable = -13 <= exponent <= 31
        if usable:
            scaled = _scale(size, exponent)
            # log10 can be one off next to a power of ten: move into [1e9, 1e10)
            if scaled >= 1e10 or scaled < 1e9:
                exponent += 1 if scaled >= 1e10 else -1
                usable = -13 <= exponent <= 31
                scaled = _scale(size, exponent) if usable else 1.0
        if usable:
            whole = math.floor(scaled)
            fraction = scaled - whole  # exact for doubles >= 1
            mantissa = int(whole) + (1 if fraction > 0.5 else 0)
            if mantissa == _HIGH:  # 9.9999999996 -> 10.00000000: one more digit up
                mantissa = _LOW
                exponent += 1
            usable = abs(fraction - 0.5) > 1e-5 and _LOW <= mantissa < _HIGH and exponent <= 31
        if not usable:
            undecided[count] = i
            count += 1
            parsed[i] = 0.0
            offsets[i + 1] = at
            continue
        # the text's value, as a reader computes it: both factors exact doubles
        shift = exponent - 9
        number = mantissa * _POW10[shift] if shift >= 0 else mantissa / _POW10[-shift]
        negative = math.copysign(1.0, value) < 0
        parsed[i] = -number if negative else number
        rest = mantissa
        for k in range(9, -1, -1):
            digits[k] = rest % 10
            rest //= 10
        significant = 10
        while digits[significant - 1] == 0:
            significant -= 1
        if negative:
            data[at] = _MINUS
            at += one
        if -4 <= exponent < 10:
            if exponent >= 0:
                for k in range(exponent + 1):
                    data[at] = _ZERO + digits[k]
                    at += one
                first = exponent + 1  # the first digit after the point
            else:
                data[at] = _ZERO
                at += one
                data[at] = _POINT
                at += one
                for _ in range(-exponent - 1):
                    data[at] = _ZERO
                    at += one
                first = 0
            if significant > first:
                if first:
                    data[at] = _POINT
                    at += one
                for k in range(first, significant):
                    data[at] = _ZERO + digits[k]
                    at += one
        else:
            data[at] = _ZERO + digits[0]
            at += one
            if significant > 1:
                data[at] = _POINT
                at += one
                for k in range(1, significant):
                    data[at] = _ZERO + digits[k]
                    at += one
            data[at] = _E
            data[at + one] = _MINUS if exponent < 0 else _PLUS
            at += one + one
            data[at] = _ZERO + abs(exponent) // 10
            data[at + one] = _ZERO + abs(exponent) % 10
            at += one + one
        data[at] = _COMMA
        at += one
        offsets[i + 1] = at
    return count


@jit
def gather(data, offsets, index, ends, newline):
    """Row ``r`` is the texts ``index[j, r]`` of the fields ``j``, one after another:
    the rows' text, and each row's end in ``ends``. With ``newline``, each row's
    last byte (its last field's comma) becomes a newline."""
    fields, rows = index.shape
    total = 0
    for j in range(fields):
        for r in range(rows):
            k = index[j, r]
            total += offsets[k + 1] - offsets[k]
    out = np.empty(total, dtype=np.uint8)
    # unsigned positions: no check for a negative index in the copy (half its time)
    at = numba.uint64(0)
    for r in range(rows):
        for j in range(fields):
            k = index[j, r]
            start = numba.uint64(offsets[k])
            for p in range(numba.uint64(offsets[k + 1]) - start):
                out[at + p] = data[start + p]
            at += numba.uint64(offsets[k + 1]) - start
        ends[r] = at
        if newline and at:
            out[at - numba.uint64(1)] = _NEWLINE
    return out


@jit
def factorize(keys, table, inverse, distinct):
    """``pd.factorize(keys)``: each key's number in ``inverse`` and the distinct keys,
    in order of first appearance, in ``distinct``; returns how many there are.

    ``table`` (-1 everywhere, a power of two above twice the keys) is an open-addressed
    hash table of those numbers: one probe or two a key, where a sort would be n log n.
    """
    bits = numba.uint64(64 - int(np.log2(table.shape[0])))
    mask = numba.uint64(table.shape[0] - 1)
    count = 0
    for i in range(keys.shape[0]):
        key = keys[i]
        # Fibonacci hashing: the high bits of the product mix every bit of the key
        slot = (numba.uint64(key) * numba.uint64(0x9E3779B97F4A7C15)) >> bits
        while True:
            number = table[slot]
            if number < 0:
                table[slot] = number = count
                distinct[count] = key
                count += 1
                break
            if distinct[number] == key:
                break
            slot = (slot + numba.uint64(1)) & mask
        inverse[i] = number
    return count


def distinct(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``pd.factorize`` of int64 ``keys``, compiled: (inverse, distinct keys), the same."""
    size = 1 << max(4, (2 * len(keys)).bit_length())
    inverse = np.empty(len(keys), dtype=np.int64)
    found = np.empty(len(keys), dtype=np.int64)
    count = factorize(keys, np.full(size, -1, dtype=np.int32), inverse, found)
    return inverse, found[:count]


def float_texts(values: np.ndarray) -> tuple[pa.Array, np.ndarray, np.ndarray]:
    """:func:`mission.ledger_text.float_texts`, compiled: the same texts and values."""
    values = np.ascontiguousarray(values, dtype=np.float64)
    n = len(values)
    data = np.empty(n * MAX_TEXT, dtype=np.uint8)
    offsets = np.empty(n + 1, dtype=np.int64)
    parsed = np.empty(n, dtype=np.float64)
    undecided = np.empty(n, dtype=np.int64)
    count = format_floats(values, data, offsets, parsed, undecided)
    rest = undecided[:count]
    used = int(offsets[n])
    where = np.arange(n, dtype=np.int64)
    if not count:
        return ledger_text._strings(offsets, data[:used]), where, parsed
    texts = [FLOAT_FORMAT % v for v in values[rest].tolist()]
    parsed[rest] = [float(t) for t in texts]  # "-0" is -0.0, as for read_csv
    extra = [(t + ",").encode() for t in texts]
    ends = used + np.cumsum([len(t) for t in extra], dtype=np.int64)
    data = np.concatenate([data[:used], np.frombuffer(b"".join(extra), np.uint8)])
    where[rest] = n + np.arange(count)
    return ledger_text._strings(np.concatenate([offsets, ends]), data), where, parsed


def taken(every: pa.Array, starts: list[int], indexes: list[np.ndarray], newline: bool):
    """The texts ``indexes[j][row]`` of field ``j`` row after row (``_take``'s, compiled):
    (the bytes, each row's end)."""
    kind = np.int64 if pa.types.is_large_string(every.type) else np.int32
    offsets = np.frombuffer(every.buffers()[1], dtype=kind)[every.offset :][: len(every) + 1]
    data = np.frombuffer(every.buffers()[2], dtype=np.uint8)
    index = np.empty((len(indexes), len(indexes[0])), dtype=np.int64)
    for j, (field_index, start) in enumerate(zip(indexes, starts, strict=True)):
        np.add(field_index, start, out=index[j])
    ends = np.empty(len(indexes[0]), dtype=np.int64)
    out = gather(data, offsets.astype(np.int64), index, ends, newline)
    return out, ends


def warm_up() -> None:
    """Load (or compile) every kernel now, with the argument types the formatter uses."""
    compiled.warm_up((_scale, format_floats, gather, factorize), _tiny_calls)


def _tiny_calls() -> None:
    inverse, keys = distinct(np.array([1.5, 0.0, 1.5]).view(np.int64))
    text, where, _ = float_texts(keys.view(np.float64))
    out, _ = taken(text, [0], [where[inverse]], True)
    if out.tobytes() != b"1.5\n0\n1.5\n":
        raise RuntimeError(f"the compiled ledger text is wrong: {out.tobytes()!r}")
