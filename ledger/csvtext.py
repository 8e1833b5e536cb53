"""The CSV ledger's rows, written by pyarrow's CSV writer from numerically rounded columns.

Floats are rounded to ``SIGNIFICANT_DIGITS`` significant digits as numbers (numpy), and
pyarrow writes each rounded double in the fewest digits that read back as it: ten
significant digits at most, so a reader gets the rounded values exactly. No text is
formatted by our own code. The bytes are pyarrow's, not those of ``%.10g`` that ledgers
of format version 1 hold (``1e-05`` is ``0.00001`` now); the values are the same to
ten significant digits (``tests/test_ledger_values.py``).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pa_csv

from ledger.contract import (
    OBSERVED_REWARD,
    REWARD,
    SIGNIFICANT_DIGITS,
    column_order,
)

_POW10 = 10.0 ** np.arange(23)  # exact doubles: every power of ten up to 1e22 is one
#: what pyarrow writes for a boolean is ``true``; the ledger has always said ``True``
_BOOL_TEXT = pa.array(["False", "True"], type=pa.string())
_WRITE = pa_csv.WriteOptions(include_header=False, quoting_style="none", batch_size=1 << 16)


def round_significant(values: np.ndarray, digits: int = SIGNIFICANT_DIGITS) -> np.ndarray:
    """``values`` rounded to ``digits`` significant digits, as the nearest doubles.

    One correctly rounded multiplication or division by an exact power of ten, then
    numpy's rounding to a whole number (exact below 2**53): the result differs from
    ``float('%.10g' % v)`` only where ``v`` lies within a rounding error of a tie, and
    then by one unit of the last digit. Zero (and -0.0), infinities and NaN are kept.
    Magnitudes outside 1e-13 .. 1e31 are rounded by Python's formatting instead.
    """
    x = np.asarray(values, dtype=np.float64)
    size = np.abs(x)
    finite = np.isfinite(x) & (size > 0)
    exponent = np.floor(np.log10(np.where(finite, size, 1.0))).astype(np.int64)
    scale = digits - 1 - exponent  # the value times 10**scale has ``digits`` whole digits
    out = x.copy()
    up = finite & (scale >= 0) & (scale < len(_POW10))
    p = _POW10[scale[up]]
    out[up] = np.round(x[up] * p) / p
    down = finite & (scale < 0) & (scale > -len(_POW10))
    if down.any():
        p = _POW10[-scale[down]]
        out[down] = np.round(x[down] / p) * p
    # below 1e-13 or above 1e31 no exact power of ten scales the value: Python's
    # correctly rounded text does (no ledger column holds such values but a regret of
    # a rounding error's size, near 1e-17)
    rest = finite & ((scale >= len(_POW10)) | (scale <= -len(_POW10)))
    if rest.any():
        out[rest] = [float(f"{v:.{digits - 1}e}") for v in x[rest].tolist()]
    return out


def header_line(columns: Iterable[str]) -> str:
    """The ledger's header (names are never quoted: ``docs/ledger.md``, Names)."""
    return ",".join(column_order(columns)) + "\n"


class LedgerFormatter:
    """Runs' columns as CSV rows (``rows_bytes``), one run at a time.

    The request times and the shared context (event, tick, hours, z_*) are the same
    in every run of a study, so a worker that writes all its runs with one formatter
    turns those columns into text once: a column is reused only when its dtype,
    shape and bytes are those last written (unlike ``==``, that tells -0.0 from 0.0).
    The rows never depend on what was written before: only the time they take does.
    """

    def __init__(self) -> None:
        #: column -> (its values, their rounded doubles, their text as a pyarrow array)
        self._last: dict[str, tuple[np.ndarray, np.ndarray, pa.Array]] = {}
        #: column -> whether its values repeated enough last time to be written once each
        self._distinct: dict[str, bool] = {}

    def rows(self, columns: dict) -> str:
        """The rows of one run as CSV text, without header."""
        return self.rows_bytes(columns).decode()

    def rows_bytes(self, columns: dict) -> bytes:
        """The rows of one run as CSV text in UTF-8, as the ledger's part files hold them."""
        return self._write(columns)[0]

    def rows_and_read_back(self, columns: dict, keep: Iterable[str]) -> tuple[bytes, dict]:
        """``rows_bytes`` and the ``keep`` columns as a reader of that text gets them:
        floats are the rounded doubles (what ``pandas.read_csv`` parses from the text),
        labels ``(codes, labels)``, integers in the narrowest type that holds them.

        The analysis of a study that just ran then skips parsing the ledger it wrote.
        """
        data, rounded = self._write(columns)
        labels = columns.get("_labels", {})
        kept: dict[str, Any] = {}
        wanted = set(keep)
        for name in column_order(columns):
            if name not in wanted:
                continue
            values = np.asarray(columns[name])
            if name in rounded:
                kept[name] = rounded[name]
            elif name in labels:
                kept[name] = (compact(values), tuple(labels[name]))
            else:
                kept[name] = compact(values) if values.dtype.kind in "iu" else values
        return data, kept

    def _write(self, columns: dict) -> tuple[bytes, dict[str, np.ndarray]]:
        labels = columns.get("_labels", {})
        arrays: list[pa.Array] = []
        names = column_order(columns)
        rounded: dict[str, np.ndarray] = {}
        for name in names:
            values = np.ascontiguousarray(columns[name])
            if name in labels:
                arrays.append(
                    pa.DictionaryArray.from_arrays(
                        pa.array(values.astype(np.int32, copy=False)),
                        pa.array(list(labels[name]), type=pa.string()),
                    )
                )
            elif values.dtype == bool:
                arrays.append(
                    pa.DictionaryArray.from_arrays(pa.array(values.view(np.int8)), _BOOL_TEXT)
                )
            elif values.dtype.kind in "iu":
                arrays.append(pa.array(values))
            else:
                rounded[name], text = self._floats(name, values, columns, rounded)
                arrays.append(text)
        if not names or not len(arrays[0]):
            return b"", rounded
        sink = pa.BufferOutputStream()
        pa_csv.write_csv(pa.Table.from_arrays(arrays, names=names), sink, _WRITE)
        return sink.getvalue().to_pybytes(), rounded

    def _floats(
        self, name: str, values: np.ndarray, columns: dict, done: dict[str, np.ndarray]
    ) -> tuple[np.ndarray, pa.Array]:
        """(rounded doubles, their text) of one float column, reused when it can be."""
        last = self._last.get(name)
        if last is not None and _same(last[0], values):
            return last[1], last[2]
        reward = self._last.get(REWARD)
        if name == OBSERVED_REWARD and REWARD in done and _same(values, columns.get(REWARD)):
            rounded, text = done[REWARD], reward[2]  # no observation noise: the same text
        elif self._distinct.get(name, True):
            rounded = round_significant(values)
            # each distinct value written once (pyarrow's cast, the CSV writer's own
            # formatting); costs, contexts and times repeat across rows and policies
            unique, inverse = np.unique(rounded.view(np.int64), return_inverse=True)
            dictionary = pc.cast(pa.array(unique.view(np.float64)), pa.string())
            text = pa.DictionaryArray.from_arrays(
                pa.array(inverse.astype(np.int32, copy=False)), dictionary
            )
            # a column whose values mostly differ (rewards) is written straight next time
            self._distinct[name] = 2 * len(unique) <= len(values)
        else:
            rounded = round_significant(values)
            text = pc.cast(pa.array(rounded), pa.string())
        self._last[name] = (values.copy(), rounded, text)
        return rounded, text


def _same(a: np.ndarray, b: Any) -> bool:
    """Identical dtype, shape and bytes (unlike ``==``, tells -0.0 from 0.0)."""
    if b is None:
        return False
    b = np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def compact(values: np.ndarray) -> np.ndarray:
    """Integers in the narrowest type that holds them (these arrays cross processes)."""
    if not len(values):
        return values
    narrow = np.result_type(np.min_scalar_type(values.min()), np.min_scalar_type(values.max()))
    return values.astype(narrow) if narrow.itemsize < values.dtype.itemsize else values
