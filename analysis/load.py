"""Read simulator results (ledgers, sweeps, traces) into tidy DataFrames.

Only the documented CSV columns (docs/ledger.md) are relied upon, so an analyst
with nothing but the result folders can use this module.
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
from typing import IO, Any

import numpy as np
import pandas as pd

from analysis.contract import (
    ACTOR,
    ASLEEP,
    BASE_COLUMNS,
    CATEGORY_COLUMNS,
    CELL,
    CUM_REGRET,
    EVENT,
    FAILED_RUNS_FILE,
    HOURS,
    INT_DTYPES,
    LEDGER_NAMES,
    LOCATION,
    POLICY,
    REGRET,
    RESOLVED_SCENARIO_FILE,
    REWARD,
    RUN,
    SWEEP_FILE,
    TASK_COLUMNS,
    TRACE_CATEGORY_COLUMNS,
    TRACE_NAMES,
    is_context_column,
)

# What a writer may have put for a missing number (ours writes "nan")
_MISSING_NUMBER = ["", "nan", "NaN", "NAN", "-nan", "NA", "N/A", "n/a", "null", "NULL", "None"]

# The columns the statistics and figures need; everything else (context features,
# seeds, probabilities) is only read when asked for.
STATS_COLUMNS = (RUN, POLICY, EVENT, REGRET, CUM_REGRET, REWARD, ASLEEP)
FIGURE_COLUMNS = (*STATS_COLUMNS, HOURS, ACTOR, LOCATION)
#: what a study's digest reads (``analysis.digest``): every statistic and study figure
DIGEST_COLUMNS = (*STATS_COLUMNS, HOURS)


def ledger_file(path: str | Path) -> Path:
    """The ledger file inside a study folder (or the path itself if it is a file)."""
    path = Path(path)
    if path.is_file():
        return path
    for name in LEDGER_NAMES:
        if (path / name).is_file():
            return path / name
    raise FileNotFoundError(f"no {' or '.join(LEDGER_NAMES)} in {path}")


def is_sweep(path: str | Path) -> bool:
    """A sweep folder is recognised by its sweep.csv index of cells."""
    return (Path(path) / SWEEP_FILE).is_file()


def _read_header(path: Path) -> list[str]:
    return list(pd.read_csv(path, nrows=0).columns)


def _as_bool(series: pd.Series) -> pd.Series:
    if series.dtype == bool:
        return series
    # A writer may have used 0/1 or lower-case words; accept them rather than fail.
    text = series.astype(str).str.strip().str.lower()
    return text.isin(["true", "1", "1.0", "yes"])


def _in_appearance_order(series: pd.Series) -> pd.Series:
    """Categories ordered by first appearance, so group-bys keep the scenario's order."""
    order = list(pd.unique(series))
    return series.cat.reorder_categories(order) if len(order) else series


def read_ledger(path: str | Path, columns: Iterable[str] | None = None) -> pd.DataFrame:
    """Read one ledger file with compact dtypes; `columns` limits what is parsed."""
    path = ledger_file(path)
    return _tidy(pd.read_csv(path, **_csv_options(path, columns)))


def read_ledger_chunks(
    path: str | Path, columns: Iterable[str] | None = None, rows: int = 500_000
) -> Iterator[pd.DataFrame]:
    """``read_ledger`` a chunk of ``rows`` rows at a time (categories per chunk)."""
    path = ledger_file(path)
    with pd.read_csv(path, chunksize=rows, **_csv_options(path, columns)) as reader:
        for chunk in reader:
            yield _tidy(chunk)


def _csv_options(path: Path, columns: Iterable[str] | None) -> dict[str, Any]:
    header = _read_header(path)
    if columns is None:
        wanted = header
    else:
        wanted_set = set(columns)
        missing = sorted(wanted_set - set(header))
        # Absent optional columns are tolerated except those the statistics need.
        needed_missing = [c for c in missing if c in (RUN, POLICY, EVENT)]
        if needed_missing:
            raise ValueError(f"{path}: ledger lacks required columns {needed_missing}")
        wanted = [c for c in header if c in wanted_set]
    return _parse_options(wanted)


def _parse_options(wanted: list[str], text: Iterable[str] = ()) -> dict[str, Any]:
    """read_csv's options for the ``wanted`` columns; ``text``: read as strings."""
    dtype: dict[str, str] = {c: "category" for c in CATEGORY_COLUMNS if c in wanted}
    dtype.update({c: t for c, t in INT_DTYPES.items() if c in wanted})
    dtype.update({c: "object" for c in text if c in wanted and c not in dtype})
    for c in wanted:
        if c not in dtype and c != ASLEEP:
            dtype[c] = "float64"
    # Only numbers may be missing: an actor or subtask may well be named "NA" or
    # "null", which pandas would otherwise read as a missing value.
    missing = {c: _MISSING_NUMBER for c in wanted if dtype.get(c) == "float64"}
    return {"usecols": wanted, "dtype": dtype, "keep_default_na": False, "na_values": missing}


def _tidy(frame: pd.DataFrame) -> pd.DataFrame:
    """Booleans as booleans; categories without unused values, in order of appearance."""
    if ASLEEP in frame.columns:
        frame[ASLEEP] = _as_bool(frame[ASLEEP])
    for c in CATEGORY_COLUMNS:
        if c in frame.columns:
            frame[c] = _in_appearance_order(frame[c].cat.remove_unused_categories())
    return frame


def frame_from_columns(columns: dict[str, Any]) -> pd.DataFrame:
    """A ledger DataFrame from columns a study kept in memory.

    ``columns`` maps each column, in ledger order, to its values, labelled ones as
    ``(codes, labels)`` (``mission.ledger.ColumnStore``). The result equals what
    ``read_ledger`` gives for the same columns of the written ledger, dtypes and
    category order included (tested), so analysing a study that just finished
    need not parse its ledger. The arrays are used, not copied.
    """
    if not columns:
        raise ValueError("no columns to analyse")
    data: dict[str, Any] = {}
    for name, values in columns.items():
        if isinstance(values, tuple):
            codes, labels = values
            column = pd.Series(pd.Categorical.from_codes(codes, categories=list(labels)))
            data[name] = _in_appearance_order(column.cat.remove_unused_categories())
        elif name in INT_DTYPES:
            data[name] = values.astype(INT_DTYPES[name], copy=False)
        elif values.dtype == bool:
            data[name] = values
        else:
            data[name] = values.astype(np.float64, copy=False)
    return pd.DataFrame(data, copy=False)


def read_sweep_index(path: str | Path) -> pd.DataFrame:
    """The sweep's cell table: cell, swept field columns, n_actors, n_subtasks."""
    index = pd.read_csv(Path(path) / SWEEP_FILE)
    if CELL not in index.columns:
        raise ValueError(f"{path}/{SWEEP_FILE} has no {CELL!r} column")
    index[CELL] = index[CELL].astype(str)
    return index


def iter_cells(
    path: str | Path, columns: Iterable[str] | None = None
) -> Iterator[tuple[dict, pd.DataFrame]]:
    """Yield (cell row of sweep.csv, cell ledger) one cell at a time.

    Analysing cell by cell keeps memory at one ledger even for large sweeps.
    """
    path = Path(path)
    cols = None if columns is None else list(columns)
    for row in read_sweep_index(path).to_dict("records"):
        yield row, read_ledger(path / str(row[CELL]), cols)


def _unify_categories(frames: list[pd.DataFrame]) -> list[pd.DataFrame]:
    """Give every categorical column the same categories so concat keeps the dtype."""
    if not frames:
        return frames
    out = [f.copy() for f in frames]
    for col in out[0].columns:
        if not all(isinstance(f[col].dtype, pd.CategoricalDtype) for f in out if col in f):
            continue
        cats: list = []
        seen: set = set()
        for f in out:
            if col in f:
                for c in f[col].cat.categories:
                    if c not in seen:
                        seen.add(c)
                        cats.append(c)
        for f in out:
            if col in f:
                f[col] = f[col].cat.set_categories(cats)
    return out


def load_sweep(path: str | Path, columns: Iterable[str] | None = None) -> pd.DataFrame:
    """All cells' ledgers concatenated, with the sweep.csv columns prepended."""
    index = read_sweep_index(path)
    cell_columns = list(index.columns)
    frames = []
    for row, ledger in iter_cells(path, columns):
        for pos, col in enumerate(cell_columns):
            value = row[col]
            if isinstance(value, str):
                codes = np.zeros(len(ledger), dtype=np.int8)
                column = pd.Categorical.from_codes(codes, categories=[value])
            else:
                column = np.full(len(ledger), value)
            ledger.insert(pos, col, column)
        frames.append(ledger)
    if not frames:
        raise ValueError(f"{path}/{SWEEP_FILE} lists no cells")
    frame = pd.concat(_unify_categories(frames), ignore_index=True)
    frame.attrs["cell_columns"] = cell_columns
    return frame


def load(path: str | Path, columns: Iterable[str] | None = None) -> pd.DataFrame:
    """Load a ledger file, a study folder or a sweep folder into one DataFrame.

    For a sweep the cell columns of sweep.csv come first and are listed in
    ``frame.attrs["cell_columns"]``. Pass `columns` to parse only what you need.
    """
    path = Path(path)
    if path.is_dir() and is_sweep(path):
        return load_sweep(path, columns)
    return read_ledger(path, columns)


def trace_file(path: str | Path) -> Path | None:
    """The trace file of a study folder, or None when the study wrote none."""
    path = Path(path)
    if path.is_file():
        return path
    for name in TRACE_NAMES:
        if (path / name).is_file():
            return path / name
    return None


def load_trace(path: str | Path) -> pd.DataFrame:
    """Read trace.csv (a file or a study folder) in long format, one row per sample."""
    found = trace_file(path)
    if found is None:
        raise FileNotFoundError(f"no {' or '.join(TRACE_NAMES)} in {path}")
    header = _read_header(found)
    dtype = {c: "category" for c in TRACE_CATEGORY_COLUMNS if c in header}
    if RUN in header:
        dtype[RUN] = INT_DTYPES[RUN]
    frame = pd.read_csv(found, dtype=dtype)
    for c in TRACE_CATEGORY_COLUMNS:
        if c in frame.columns:
            frame[c] = _in_appearance_order(frame[c])
    return frame


# --------------------------------------------------------------------------- checked reading
#
# ``analyze`` reports numbers that go into papers, so it refuses a ledger it cannot
# trust instead of reporting numbers from it. The checks ride on the one streaming
# read that the digest makes anyway (``read_checked_chunks``): a multi-GB ledger is
# neither read twice nor loaded whole. Only when a problem is found is the file
# scanned again, to name the first bad line exactly.

# Numbers the statistics use: NaN or inf in any of them would pass into the report.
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
            known = f" (scenario.resolved.yaml has runs: {runs})" if runs is not None else ""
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
                f"{what}: run(s) {shown} missing (and not listed in failed_runs.csv)",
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
    if text in _MISSING_NUMBER:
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
        options = _parse_options(usecols, () if numeric else (last,))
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
                yield _tidy(chunk)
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
