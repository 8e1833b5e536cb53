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
import csv
import gzip
import io
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np
import pandas as pd

from analysis.contract import (
    ASLEEP,
    BASE_COLUMNS,
    CATEGORY_COLUMNS,
    CUM_REGRET,
    EVENT,
    FAILED_RUNS_FILE,
    HOURS,
    INT_DTYPES,
    POLICY,
    REGRET,
    RESOLVED_SCENARIO_FILE,
    REWARD,
    RUN,
    TASK_COLUMNS,
    is_context_column,
)
from analysis.load import DIGEST_COLUMNS, MISSING_NUMBER, ledger_file, parse_options, tidy

_FINITE_COLUMNS = (REGRET, REWARD, CUM_REGRET, HOURS)
_BOOL_TEXT = frozenset({"true", "false", "1", "0", "1.0", "0.0", "yes", "no"})
_LONGEST_LINE = 1 << 20  # a ledger line is a few hundred bytes; more is not a ledger
_BLOCK = 16 << 20  # bytes per block when a bad line is searched for
_STREAM_BLOCK = 1 << 20  # bytes per read when the reader does not say
_INT32_MAX = 2**31 - 1


class LedgerError(ValueError):
    """A ledger that ``analyze`` refuses: ``path:line: message`` (line 1-based)."""

    def __init__(self, path: Path, line: int | None, message: str) -> None:
        self.path, self.line, self.message = Path(path), line, message
        where = f"{path}:{line}" if line is not None else str(path)
        super().__init__(f"{where}: {message}")


@dataclass(frozen=True)
class Expected:
    """What a study folder says its ledger holds (None: not known, not checked)."""

    runs: int | None = None
    policies: tuple[str, ...] | None = None
    tasks: bool | None = None
    failed: frozenset[int] = frozenset()  # runs listed in failed_runs.csv


def expected_of(folder: str | Path) -> Expected:
    """The runs, policy labels and mode of ``folder/scenario.resolved.yaml`` and the
    failed runs of ``folder/failed_runs.csv``; whatever is missing is not checked.

    Only the YAML is read (no validation): an analyst's folder of CSVs without a
    scenario file still analyses, with the checks that need no scenario.
    """
    import yaml

    folder = Path(folder)
    try:
        data = yaml.safe_load((folder / RESOLVED_SCENARIO_FILE).read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        data = None
    data = data if isinstance(data, dict) else {}
    runs = data.get("runs")
    runs = runs if isinstance(runs, int) and not isinstance(runs, bool) and runs >= 0 else None
    policies = None
    listed = data.get("policies")
    if isinstance(listed, list) and listed and all(isinstance(p, dict) for p in listed):
        labels = [p.get("label") or p.get("name") for p in listed]
        if all(isinstance(label, str) for label in labels):
            policies = tuple(dict.fromkeys(labels))
    failures = data.get("failures")
    mode = failures.get("mode") if isinstance(failures, dict) else None
    tasks = None if mode is None else mode == "tasks"
    failed: set[int] = set()
    try:
        with open(folder / FAILED_RUNS_FILE, newline="") as fh:
            for row in csv.DictReader(fh):
                with contextlib.suppress(TypeError, ValueError):
                    failed.add(int(row.get(RUN) or ""))
    except (OSError, UnicodeDecodeError, csv.Error):
        pass
    return Expected(runs, policies, tasks, frozenset(failed))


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


class _Structure:
    """The order of a ledger's rows (docs/ledger.md), checked a chunk at a time.

    Rows come by run (increasing), then policy (in the scenario's order), then event
    0, 1, 2, ...; in study mode every (run, policy) has the same number of events
    (the policies share the world), in task mode each policy's count is its own and
    a policy may have no rows in a run.
    """

    def __init__(self, path: Path, expected: Expected, tasks: bool) -> None:
        self.path, self.expected, self.tasks = path, expected, tasks
        self.known = expected.policies is not None
        self.labels: list[str] = list(expected.policies or ())  # by id
        self.ids = {label: i for i, label in enumerate(self.labels)}
        # the scenario's order of policies; without a scenario, the first run's
        self.order: list[int] = list(range(len(self.labels)))
        self.position = {i: i for i in self.order}
        self.first_run: int | None = None
        self.run = self.pos = -1  # the open (run, policy) block
        self.event = -1
        self.length = 0  # rows of the open block so far
        self.start = 0  # its first line
        self.rows_per_block: int | None = None  # study mode: the first block's

    def ids_of(self, policy: pd.Series) -> np.ndarray:
        """Each row's policy id (ids are the same from chunk to chunk)."""
        mapping = np.empty(len(policy.cat.categories), dtype=np.int64)
        for i, label in enumerate(map(str, policy.cat.categories)):
            if label not in self.ids:
                self.ids[label] = len(self.labels)
                self.labels.append(label)
            mapping[i] = self.ids[label]
        return mapping[policy.cat.codes.to_numpy()]

    def check(self, run: np.ndarray, pid: np.ndarray, event: np.ndarray, row0: int) -> None:
        """Check one chunk's rows (the ``row0``-th row of the ledger first)."""
        n = len(run)
        change = np.empty(n, dtype=bool)
        change[0] = run[0] != self.run or self.pos < 0 or pid[0] != self.order[self.pos]
        np.not_equal(run[1:], run[:-1], out=change[1:])
        change[1:] |= pid[1:] != pid[:-1]
        previous = np.empty(n, dtype=np.int64)
        previous[0] = self.event
        previous[1:] = event[:-1]
        wanted = np.where(change, 0, previous + 1)
        wrong = np.flatnonzero(event != wanted)
        stop = int(wrong[0]) if len(wrong) else n
        done = 0
        for s in np.flatnonzero(change[: stop + 1]).tolist():
            self.length += s - done
            done = s
            self._next_block(int(run[s]), int(pid[s]), row0 + s + 2)
        if stop < n:
            got, want = int(event[stop]), int(wanted[stop])
            raise LedgerError(
                self.path,
                row0 + stop + 2,
                f"event {got} of run {int(run[stop])}, policy {self.labels[int(pid[stop])]}: "
                f"expected event {want} (events of a run and policy are 0, 1, 2, ... in "
                "order: rows lost or repeated?)",
            )
        self.length += n - done
        self.event = int(event[-1])

    def _name(self, pos: int) -> str:
        return self.labels[self.order[pos]]

    def _position(self, pid: int, run: int, line: int) -> int:
        if pid in self.position:
            return self.position[pid]
        label = self.labels[pid]
        if not self.known and (self.first_run is None or run == self.first_run):
            self.position[pid] = len(self.order)
            self.order.append(pid)
            return self.position[pid]
        known = [self.labels[i] for i in self.order]
        where = "the scenario's policies" if self.known else "the first run's policies"
        raise LedgerError(
            self.path, line, f"policy {label!r} is not one of {where} ({', '.join(known)})"
        )

    def _next_block(self, run: int, pid: int, line: int) -> None:
        """A (run, policy) block starts at ``line``: close the open one, check the step."""
        if self.pos >= 0:
            self._close_block()
        if run < 0 or (self.expected.runs is not None and run >= self.expected.runs):
            runs = self.expected.runs
            known = f" ({RESOLVED_SCENARIO_FILE} has runs: {runs})" if runs is not None else ""
            raise LedgerError(self.path, line, f"run {run} is not a run of this study{known}")
        pos = self._position(pid, run, line)
        if self.pos < 0:
            failed = self.expected.failed
            first = next(r for r in range(len(failed) + 1) if r not in failed)
            self._missing(line, range(first, run), f"the ledger starts with run {run}")
            self.first_run = run
            if not self.tasks and pos != 0:
                raise LedgerError(
                    self.path, line, f"run {run} has no rows of policy {self._name(0)}"
                )
        elif run == self.run:
            if pos <= self.pos:
                raise LedgerError(
                    self.path,
                    line,
                    f"run {run}: policy {self._name(pos)} after {self._name(self.pos)} (the "
                    f"policies come in the order {', '.join(map(self._name, range(len(self.order))))}"
                    ": rows repeated?)",
                )
            if not self.tasks and pos != self.pos + 1:
                raise LedgerError(
                    self.path, line, f"run {run} has no rows of policy {self._name(self.pos + 1)}"
                )
        elif run < self.run:
            raise LedgerError(
                self.path,
                line,
                f"run {run} after run {self.run} (runs come in increasing order: rows repeated?)",
            )
        else:
            self._end_run(line)
            self._missing(line, range(self.run + 1, run), f"run {run} follows run {self.run}")
            if not self.tasks and pos != 0:
                raise LedgerError(
                    self.path, line, f"run {run} has no rows of policy {self._name(0)}"
                )
        self.run, self.pos, self.length, self.event, self.start = run, pos, 0, -1, line

    def _close_block(self) -> None:
        if self.tasks:
            return
        if self.rows_per_block is None:
            self.rows_per_block = self.length
        elif self.length != self.rows_per_block:
            first = self.labels[self.order[0]]
            raise LedgerError(
                self.path,
                self.start + min(self.length, self.rows_per_block),
                f"run {self.run}, policy {self._name(self.pos)} has {self.length} events, "
                f"run {self.first_run}, policy {first} has {self.rows_per_block} (in study mode "
                "every run and policy has the same events: rows lost or repeated?)",
            )

    def _end_run(self, line: int) -> None:
        if not self.tasks and self.pos != len(self.order) - 1:
            raise LedgerError(
                self.path, line, f"run {self.run} has no rows of policy {self._name(self.pos + 1)}"
            )

    def _missing(self, line: int, runs: range, what: str) -> None:
        lost = [r for r in runs if r not in self.expected.failed]
        if lost:
            shown = ", ".join(map(str, lost[:5])) + (", ..." if len(lost) > 5 else "")
            raise LedgerError(
                self.path,
                line,
                f"{what}: run(s) {shown} missing (and not listed in {FAILED_RUNS_FILE})",
            )

    def finish(self, line: int) -> None:
        """The ledger ended; ``line`` is the line after its last row."""
        if self.pos < 0:
            raise LedgerError(self.path, line, "the ledger has a header but no rows")
        self._close_block()
        self._end_run(line)
        if self.expected.runs is not None:
            self._missing(
                line,
                range(self.run + 1, self.expected.runs),
                f"the ledger ends after run {self.run}",
            )


def _value_problem(frame: pd.DataFrame, last: str) -> tuple[int, str] | None:
    """The first row of a parsed chunk whose numbers no ledger holds, and why.

    Each check first asks one question of the whole column (a finite sum has no NaN
    or inf; a minimum of 0 has no negative), so a good chunk costs one pass a column.
    """
    found: list[tuple[int, str]] = []

    def first(mask: np.ndarray, describe) -> None:
        hit = np.flatnonzero(mask)
        if len(hit):
            found.append((int(hit[0]), describe(int(hit[0]))))

    for column in _FINITE_COLUMNS:
        if column in frame.columns:
            values = frame[column].to_numpy()
            if not np.isfinite(values.sum()):
                first(
                    ~np.isfinite(values),
                    lambda i, c=column, v=values: f"{c} is {v[i]} (expected a finite number)",
                )
    if REGRET in frame.columns:
        regret = frame[REGRET].to_numpy()
        if regret.min() < 0:
            scale = np.abs(frame[REWARD].to_numpy()) if REWARD in frame.columns else 0.0
            first(
                regret < -1e-9 * np.maximum(1.0, scale),
                lambda i: (
                    f"regret is {regret[i]} (regret is oracle_reward - reward: never negative)"
                ),
            )
    if ASLEEP in frame.columns and frame[ASLEEP].dtype != bool:
        text = frame[ASLEEP].astype(str).str.strip().str.lower()
        values = frame[ASLEEP].to_numpy()
        first(
            ~text.isin(_BOOL_TEXT).to_numpy(),
            lambda i: f"asleep is {values[i]!r} (expected True or False)",
        )
    if last in frame.columns:
        column = frame[last]
        numeric = pd.api.types.is_float_dtype(column)
        if not numeric or np.isnan(column.to_numpy().sum()):
            first(
                column.isna().to_numpy(),
                lambda i: f"the last column, {last}, is empty or not a number",
            )
    return min(found) if found else None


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
    expected = expected if expected is not None else expected_of(path.parent)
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
        structure = _Structure(path, expected, tasks)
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
                bad = _value_problem(chunk, last)
                try:
                    pid = structure.ids_of(chunk[POLICY])
                    structure.check(chunk[RUN].to_numpy(), pid, chunk[EVENT].to_numpy(), done)
                except LedgerError as exc:
                    if bad is None or exc.line is None or exc.line <= done + bad[0] + 2:
                        raise refuse(exc.line or done + 2, exc.message) from None
                if bad is not None:
                    raise refuse(done + bad[0] + 2, bad[1])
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
