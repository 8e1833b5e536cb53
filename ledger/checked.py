"""Checked reading: a ledger ``analyze`` can trust, or the first line that breaks the rules.

``analyze`` reports numbers that go into papers, so it refuses a ledger it cannot
trust instead of reporting numbers from it. The checks ride on the one streaming
read that the digest makes anyway (``read_checked_chunks``): a multi-GB ledger is
neither read twice nor loaded whole. Only when a problem is found is the file
scanned again, to name the first bad line exactly.
"""

from __future__ import annotations

import codecs
import contextlib
import gzip
import io
import zlib
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO

import numpy as np
import pandas as pd

from ledger.checked_parquet import read_checked_parquet
from ledger.contract import (
    ASLEEP,
    BASE_COLUMNS,
    CATEGORY_COLUMNS,
    EVENT,
    INT_DTYPES,
    POLICY,
    RUN,
    TASK_COLUMNS,
    is_context_column,
    is_parquet,
)
from ledger.read import DIGEST_COLUMNS, MISSING_NUMBER, ledger_file, parse_options, tidy
from ledger.rules import (
    Expected,
    LedgerError,
    Structure,
    check_chunk,
    expected_of,
)

_LONGEST_LINE = 1 << 20  # a ledger line is a few hundred bytes; more is not a ledger
_BLOCK = 16 << 20  # bytes per block when a bad line is searched for
_STREAM_BLOCK = 1 << 20  # bytes per read when the reader does not say
_INT32_MAX = 2**31 - 1


def _open_binary(path: Path) -> IO[bytes]:
    return gzip.open(path, "rb") if path.name.endswith(".gz") else open(path, "rb")


def _read_problem(exc: BaseException) -> str:
    if isinstance(exc, EOFError) or "end-of-stream" in str(exc):
        return "the compressed ledger is cut short (it ends before gzip's end marker)"
    if isinstance(exc, (gzip.BadGzipFile, zlib.error)):
        return f"the compressed ledger is damaged ({exc})"
    return f"the ledger could not be read ({exc})"


def _byte_problem(
    data: bytes, utf8: codecs.IncrementalDecoder | None = None
) -> tuple[int, str] | None:
    """The first byte in ``data`` that no mission-sim ledger holds, and what it is.

    ``utf8``: a decoder fed every block of a stream, for characters cut by a block's end.
    """
    found = []
    quote = data.find(b'"')
    if quote >= 0:
        found.append(
            (
                quote,
                "a quoted field: ledger names are letters, digits, '_', '.' and '-' "
                "(docs/ledger.md), so a mission-sim ledger never quotes one",
            )
        )
    nul = data.find(b"\0")
    if nul >= 0:
        found.append((nul, "NUL bytes (the file was cut short or overwritten?)"))
    if not data.isascii() or (utf8 is not None and utf8.getstate()[0]):
        try:
            utf8.decode(data) if utf8 is not None else data.decode("utf-8")
        except UnicodeDecodeError as exc:
            found.append((min(max(exc.start, 0), len(data) - 1), "bytes that are not UTF-8 text"))
    return min(found) if found else None


def verify_record(path: Path) -> None:
    """Refuse the ledger at ``path`` unless it matches its folder's record
    (``ledger.record``): ``LedgerError`` naming the file that differs. A bare ledger,
    outside any mission-sim folder, is read with one line saying it is unverified."""
    from ledger.record import RecordError, verify_once

    try:
        verify_once(path)
    except RecordError as exc:
        raise LedgerError(exc.path, None, exc.why) from None


_NO_END_OF_LINE = "the last line has no end of line: the ledger looks cut short"


def _field_problem(line: bytes, fields: int) -> str | None:
    """What is wrong with one raw line (with its end of line) of a ledger with ``fields``."""
    if not line.endswith(b"\n"):
        return _NO_END_OF_LINE
    bad = _byte_problem(line)
    if bad is not None:
        return bad[1]
    got = line.count(b",") + 1
    if got == fields:
        return None
    if not line.strip():
        return f"a blank line (expected {fields} fields)"
    why = "a name with a comma, or two lines run together?" if got > fields else "cut short?"
    return f"{got} fields, but the header has {fields} ({why})"


class _CheckedStream(io.RawIOBase):
    """The bytes of a ledger after its header, handed on to pandas as they come.

    On the way it counts commas (with pandas' row count this proves every line has
    the header's number of fields: see ``read_checked_chunks``) and stops at the line
    holding the first quote, NUL or byte that is not UTF-8, or at a read error, and
    keeps the problem for the caller. The data is passed on uncopied: this is the
    only per-byte cost of the checks.
    """

    def __init__(self, raw: IO[bytes]) -> None:
        super().__init__()
        self._raw = raw
        self._done = False
        self._open = 0  # bytes since the last end of line
        self._utf8 = codecs.getincrementaldecoder("utf-8")()
        self.commas = 0
        self.problem: str | None = None

    def readable(self) -> bool:
        return True

    def read(self, size: int | None = -1) -> bytes:
        if self._done:
            return b""
        try:
            data = self._raw.read(size if size is not None and size > 0 else _STREAM_BLOCK)
        except (EOFError, OSError, zlib.error) as exc:
            return self._stop(_read_problem(exc))
        if not data:
            return self._stop(_NO_END_OF_LINE if self._open else None)
        end = data.rfind(b"\n")
        self._open = len(data) - end - 1 if end >= 0 else self._open + len(data)
        bad = _byte_problem(data, self._utf8)
        if bad is not None:
            # the caller names the line (pandas never sees it whole)
            data = data[: data.rfind(b"\n", 0, bad[0]) + 1]
            self._stop(bad[1])
        elif self._open > _LONGEST_LINE:
            self._stop(f"a line longer than {_LONGEST_LINE} bytes (not a ledger?)")
        self.commas += int(np.count_nonzero(np.frombuffer(data, np.uint8) == 44))
        return data

    def _stop(self, problem: str | None) -> bytes:
        self._done, self.problem = True, problem
        return b""


def _header(raw: IO[bytes], path: Path) -> list[str]:
    try:
        first = raw.readline(_LONGEST_LINE)
    except (EOFError, OSError, zlib.error) as exc:
        raise LedgerError(path, 1, _read_problem(exc)) from None
    if not first:
        raise LedgerError(path, 1, "the file is empty (expected the header line of a ledger)")
    if not first.endswith(b"\n"):
        raise LedgerError(path, 1, "the file ends inside its header line (no rows)")
    bad = _byte_problem(first)
    if bad is not None:
        raise LedgerError(path, 1, bad[1])
    names = first.decode("utf-8").rstrip("\r\n").split(",")
    seen: set[str] = set()
    for name in names:
        if not name.strip():
            raise LedgerError(path, 1, "an empty column name in the header")
        if name in seen:
            raise LedgerError(path, 1, f"column {name!r} appears twice in the header")
        seen.add(name)
    return names


def _first_bad_line(path: Path, fields: int, stop: int) -> tuple[int, str] | None:
    """The first line up to ``stop`` with the wrong number of fields or bad bytes.

    Only called once a problem is known, to name its line exactly: lines are found
    a block at a time with numpy, and only a block with a bad line is looked at in
    Python.
    """
    line = 1  # lines before the block
    tail = b""
    try:
        with _open_binary(path) as fh:
            fh.readline(_LONGEST_LINE)  # the header was checked on its own
            line = 2
            while line <= stop:
                data = fh.read(_BLOCK)
                buf = tail + data
                if not data:
                    return (line, _field_problem(buf, fields) or "") if buf else None
                cut = buf.rfind(b"\n") + 1
                block, tail = buf[:cut], buf[cut:]
                if len(tail) > _LONGEST_LINE:
                    return line, f"a line longer than {_LONGEST_LINE} bytes (not a ledger?)"
                if not cut:
                    continue
                arr = np.frombuffer(block, np.uint8)
                ends = np.flatnonzero(arr == 10)
                commas = np.diff(np.searchsorted(np.flatnonzero(arr == 44), ends), prepend=0)
                wrong = np.flatnonzero(commas != fields - 1)
                bad = _byte_problem(block)
                first = int(wrong[0]) if len(wrong) else len(ends)
                if bad is not None:
                    first = min(first, int(np.searchsorted(ends, bad[0])))
                if first < len(ends) and line + first <= stop:
                    start = int(ends[first - 1]) + 1 if first else 0
                    text = block[start : int(ends[first]) + 1]
                    return line + first, _field_problem(text, fields) or ""
                line += len(ends)
    except (EOFError, OSError, zlib.error) as exc:
        return line, _read_problem(exc)
    return None


def _converted(text: str, column: str) -> str | None:
    """Why one field of a row pandas could not convert is wrong (None: it is fine)."""
    if column in INT_DTYPES:
        try:
            value = float(text)
        except ValueError:
            return f"{column} is {text!r} (expected a whole number)"
        if not value.is_integer() or not 0 <= value <= _INT32_MAX:
            return f"{column} is {text!r} (expected a whole number from 0 to {_INT32_MAX})"
        return None
    if column == ASLEEP or column in CATEGORY_COLUMNS:
        return None
    if text in MISSING_NUMBER:
        return None
    try:
        float(text)
    except ValueError:
        return f"{column} is {text!r} (expected a number)"
    return None


def _first_unconvertible(
    path: Path, names: list[str], columns: list[str], start: int, stop: int
) -> tuple[int, str] | None:
    """The first line in ``start..stop`` with a field pandas could not convert."""
    positions = [(names.index(c), c) for c in columns]
    with _open_binary(path) as fh:
        for number, raw in enumerate(fh, start=1):
            if number < start:
                continue
            if number > stop:
                break
            fields = raw.decode("utf-8", "replace").rstrip("\r\n").split(",")
            for position, column in positions:
                text = fields[position] if position < len(fields) else ""
                why = _converted(text, column)
                if why is not None:
                    return number, why
    return None


def read_checked_chunks(
    path: str | Path,
    columns: Iterable[str] = DIGEST_COLUMNS,
    rows: int = 500_000,
    expected: Expected | None = None,
) -> Iterator[pd.DataFrame]:
    """``read_ledger_chunks``, refusing a ledger that is not what docs/ledger.md says.

    Raises ``LedgerError`` naming the file, the first bad line (1-based, as an editor
    numbers it) and what is wrong, before or instead of yielding rows from beyond it:
    a header without the documented columns, a line with another number of fields
    than the header (a name with a comma), a quoted field, NUL or non-UTF-8 bytes, a
    cut-short last line or compressed file, NaN or inf in ``regret``, ``reward``,
    ``cum_regret`` or ``hours``, a negative regret, an ``asleep`` that is not a
    boolean, events of a (run, policy) that are not 0..n-1 in order, (run, policy)
    blocks of different lengths in study mode, runs out of order, runs or policies
    the folder's ``scenario.resolved.yaml`` does not have, missing runs that
    ``failed_runs.csv`` does not list, and a ledger without rows.

    Every line having the header's number of fields is proved without a per-line
    test: pandas gives each line one row (blank lines too); a line with fewer fields
    leaves its last column empty (checked), so if the commas in the lines add up to
    (fields - 1) per row, no line has more either.
    """
    path = ledger_file(path)
    verify_record(path)
    expected = expected if expected is not None else expected_of(path.parent)
    if is_parquet(path):
        yield from read_checked_parquet(path, columns, rows, expected)
        return
    raw = _open_binary(path)
    try:
        names = _header(raw, path)
        tasks = expected.tasks if expected.tasks is not None else TASK_COLUMNS[0] in names
        required = BASE_COLUMNS + (TASK_COLUMNS if tasks else ())
        lacking = [c for c in required if c not in names]
        if lacking:
            raise LedgerError(
                path,
                1,
                f"the header lacks the column(s) {', '.join(lacking)} (docs/ledger.md "
                f"lists the columns of a {'task-mode ' if tasks else ''}ledger)",
            )
        last = names[-1]
        wanted = set(columns) | {RUN, POLICY, EVENT, last}
        usecols = [c for c in names if c in wanted]
        # the last column is read too (see above): as a number if the format says so
        numeric = last in BASE_COLUMNS + TASK_COLUMNS or is_context_column(last)
        options = parse_options(usecols, () if numeric else (last,))
        stream = _CheckedStream(raw)
        structure = Structure(path, expected, tasks)
        done = 0  # rows yielded so far
        drop = [] if last in set(columns) else [last]

        def refuse(line: int, message: str) -> LedgerError:
            # a line with the wrong number of fields explains what came after it
            earlier = _first_bad_line(path, len(names), line)
            return LedgerError(path, *(earlier if earlier is not None else (line, message)))

        def unconvertible(exc: Exception) -> LedgerError:
            # pandas could not convert a field of the next chunk: find which, where
            stop = done + rows + 1
            earlier = _first_bad_line(path, len(names), stop)
            if earlier is not None:
                return LedgerError(path, *earlier)
            found = _first_unconvertible(path, names, usecols, done + 2, stop)
            if found is not None:
                return LedgerError(path, *found)
            return LedgerError(path, None, f"lines {done + 2} to {stop}: {exc}")

        try:
            reader = pd.read_csv(
                stream,
                header=None,
                names=names,
                chunksize=rows,
                skip_blank_lines=False,
                engine="c",
                **options,
            )
        except pd.errors.EmptyDataError:
            reader = None  # no rows (or a bad first one): said below
        except (ValueError, OverflowError) as exc:
            raise unconvertible(exc) from None
        with reader if reader is not None else contextlib.nullcontext():
            while reader is not None:
                try:
                    chunk = next(reader)
                except StopIteration:
                    break
                except (ValueError, OverflowError) as exc:
                    raise unconvertible(exc) from None
                if not len(chunk):
                    continue
                check_chunk(chunk, structure, last, done, refuse)
                done += len(chunk)
                for column in drop:
                    del chunk[column]  # in place: drop() would copy the chunk
                yield tidy(chunk)
        if stream.commas != (len(names) - 1) * done:
            raise refuse(done + 1, "the lines' fields do not add up")
        if stream.problem is not None:
            raise refuse(done + 2, stream.problem)
        try:
            structure.finish(done + 2)
        except LedgerError as exc:
            raise refuse(exc.line or done + 2, exc.message) from None
    finally:
        raw.close()
