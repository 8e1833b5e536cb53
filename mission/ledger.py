"""The ledger: column order, CSV formatting, atomic files.

Column names and types are stated once, in ``analysis.contract``. A run's rows are formatted to CSV
text in the worker that produced them (formatting is the expensive part, so it
runs in parallel); the parent only writes bytes, in run order, so the file is
identical whatever the number of workers.
"""

from __future__ import annotations

import contextlib
import csv
import gzip
import io
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np
import pandas as pd

from analysis.contract import (
    ACTOR,
    EVENT,
    FLOAT_FORMAT,
    HOURS,
    KIND,
    LOCATION,
    OBSERVED_REWARD,
    PRIOR_COLUMNS,
    PROBABILITY,
    REWARD,
    SUBTASK,
    actor_column,
    column_order,
    is_parquet,
    shared_column,
)
from analysis.links import refuse_link_write
from mission import ledger_parquet, parquet_footer
from mission.ledger_parquet import compact as _compact
from policies.base import Setting
from policies.warmstart import LoggedRows, PriorSpec

try:
    from mission import ledger_text
except ImportError:  # no pyarrow: the pure-Python formatter writes the same bytes, slower
    ledger_text = None  # type: ignore[assignment]


def frame(columns: dict) -> pd.DataFrame:
    """Columnar run output -> DataFrame with names instead of indices."""
    labels = columns.get("_labels", {})
    data = {}
    for name in column_order(columns):
        values = columns[name]
        if name in labels:
            values = pd.Categorical.from_codes(values, categories=list(labels[name]))
        data[name] = values
    return pd.DataFrame(data)


def _fields(name: str, values: np.ndarray, labels: dict) -> tuple[np.ndarray, np.ndarray]:
    """One column as (distinct CSV fields, index of each row's field).

    Each distinct value is formatted once and gathered: ticks, contexts, costs and
    labels repeat across rows and policies, and formatting dominates writing.
    Output is identical to pandas' ``to_csv(float_format=FLOAT_FORMAT)`` for
    finite values (tested); a NaN, which no ledger column holds, would be "nan".
    """
    if name in labels:
        return np.asarray(labels[name], dtype=object), values
    if values.dtype == bool:
        return np.array(["False", "True"], dtype=object), values.astype(np.intp)
    if values.dtype.kind in "iu":
        unique, inverse = np.unique(values, return_inverse=True)
        text = list(map(str, unique.tolist()))
    else:
        # distinct bit patterns, not values: -0.0 equals 0.0 but is written "-0"
        bits, inverse = np.unique(
            values.astype(np.float64, copy=False).view(np.int64), return_inverse=True
        )
        unique = bits.view(np.float64)
        # one %-operation for all values: a quarter faster than a call per value
        text = ((FLOAT_FORMAT + "\n") * len(unique) % tuple(unique.tolist())).split("\n")
        text.pop()
    return np.asarray(text, dtype=object), inverse


class LedgerFormatter:
    """Formats runs' columns to CSV text, reusing what the previous run shares.

    The request times and the shared context (event, tick, hours, z_*) are the same
    in every run of a study, so a worker that makes one formatter and formats all
    its runs with it formats those columns once; a column is reused only when its
    dtype, shape and bytes are those last formatted (unlike ``==``, that tells -0.0
    from 0.0) and its labels are the same. The text never depends on what was
    formatted before: only the time it takes does.

    ``engine`` is ``"arrow"`` (the floats formatted and the rows laid out by numpy
    and one pyarrow ``take``; kept floats come from the digits, not from
    parsing the text: about 4x faster; the default when pyarrow is installed) or
    ``"python"``; all write the same bytes and keep the same values (tested).
    """

    def __init__(self, engine: str | None = None) -> None:
        if engine is None:
            engine = "python" if ledger_text is None else "arrow"
        if engine not in ("arrow", "python") or (engine == "arrow" and ledger_text is None):
            raise ValueError(f"LedgerFormatter: engine {engine!r} is not available")
        self.engine = engine
        self._arrow = ledger_text.ArrowFormatter() if engine == "arrow" else None
        #: column -> (values, labels, (distinct fields, index), one string per row)
        self._last: dict[
            str, tuple[np.ndarray, tuple | None, tuple[np.ndarray, np.ndarray], list[str]]
        ] = {}
        #: neighbouring reused columns -> (their string lists, those joined by commas)
        self._last_joined: dict[tuple[str, ...], tuple[list[list[str]], list[str]]] = {}

    def rows(self, columns: dict) -> str:
        """The rows of one run as CSV text, without header."""
        text = self._format(columns)
        return text.decode() if isinstance(text, bytes) else text

    def rows_bytes(self, columns: dict) -> bytes:
        """``rows`` encoded as UTF-8, as the ledger's part files hold them."""
        text = self._format(columns)
        return text if isinstance(text, bytes) else text.encode()

    def rows_and_read_back(self, columns: dict, keep: Iterable[str]) -> tuple[bytes, dict]:
        """``rows_bytes`` and the ``keep`` columns as a reader of that text gets them.

        The analysis of a study that just ran can then skip parsing the ledger it
        wrote (``read_back``).
        """
        wanted = set(keep)
        if self._arrow is not None:
            rows, fields = self._format_arrow(columns)
            kept = {
                k: _exact(k, columns) if f.parsed is None else f.parsed
                for k, f in fields.items()
                if k in wanted
            }
            return rows, kept
        text, done = self._format_python(columns)
        return text.encode(), read_back({k: f for k, f in done.items() if k in wanted}, columns)

    def _format(self, columns: dict) -> str | bytes:
        if self._arrow is not None:
            return self._format_arrow(columns)[0]
        return self._format_python(columns)[0]

    def _format_arrow(self, columns: dict) -> tuple[bytes, dict]:
        return self._arrow.format(columns, column_order(columns), {OBSERVED_REWARD: REWARD})

    def _format_python(self, columns: dict) -> tuple[str, dict[str, tuple[np.ndarray, np.ndarray]]]:
        labels = columns.get("_labels", {})
        last_of = self._last
        fields: list[list[str]] = []
        reused: list[tuple[str, list[str]]] = []  # the current stretch of reused columns
        done: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for name in column_order(columns):
            values = np.ascontiguousarray(columns[name])
            label = tuple(labels[name]) if name in labels else None
            last = last_of.get(name)
            if last is not None and last[1] == label and _same(last[0], values):
                done[name] = last[2]
                reused.append((name, last[3]))
                continue
            fields += self._joined(reused)
            reused = []
            if name == OBSERVED_REWARD and _same(values, np.asarray(columns.get(REWARD))):
                done[name] = done[REWARD]  # no observation noise: the same text
            else:
                done[name] = _fields(name, values, labels)
            text, index = done[name]
            strings = text[index].tolist()
            last_of[name] = (values.copy(), label, done[name], strings)
            fields.append(strings)
        fields += self._joined(reused)
        if not fields or not fields[0]:
            return "", done
        return "\n".join(map(",".join, zip(*fields, strict=True))) + "\n", done

    def _joined(self, stretch: list[tuple[str, list[str]]]) -> list[list[str]]:
        """Neighbouring reused columns as one field list, itself reused when it can be."""
        if len(stretch) < 2:
            return [strings for _, strings in stretch]
        key = tuple(name for name, _ in stretch)
        lists = [strings for _, strings in stretch]
        last = self._last_joined.get(key)
        if last is None or any(a is not b for a, b in zip(last[0], lists, strict=True)):
            last = (lists, list(map(",".join, zip(*lists, strict=True))))
            self._last_joined[key] = last
        return [last[1]]


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Identical dtype, shape and bytes (unlike ``==``, tells -0.0 from 0.0)."""
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def read_back(fields: dict[str, tuple[np.ndarray, np.ndarray]], columns: dict) -> dict:
    """What ``pandas.read_csv`` makes of the Python formatter's columns, without the text.

    Floats are parsed from their formatted text (ten significant digits, not the
    full value), by pandas' own parser, once per distinct field; labels stay codes
    with their label list (``(codes, labels)``); integers and booleans are exact.
    """
    labels = columns.get("_labels", {})
    out: dict = {}
    floats = [k for k in fields if k not in labels and np.asarray(columns[k]).dtype.kind == "f"]
    chunks = []  # (column, distinct fields it uses, each row's among them, their lines)
    for k in floats:
        used, inverse = np.unique(fields[k][1], return_inverse=True)
        lines = "".join(t + "\n" for t in fields[k][0][used].tolist())
        chunks.append((k, len(used), inverse, lines))
    if any(lines for *_, lines in chunks):
        source = io.StringIO("".join(lines for *_, lines in chunks))
        numbers = pd.read_csv(source, header=None, dtype=np.float64).iloc[:, 0].to_numpy()
    start = 0
    for k, used, inverse, _ in chunks:
        out[k] = numbers[start : start + used][inverse] if used else np.empty(0)
        start += used
    return {k: out[k] if k in out else _exact(k, columns) for k in fields}


def _exact(name: str, columns: dict) -> Any:
    """A column that is not a float as its reader gets it: labels as (codes, labels)."""
    values = np.asarray(columns[name])
    labels = columns.get("_labels", {})
    if name in labels:
        return (_compact(values), tuple(labels[name]))
    return _compact(values) if values.dtype.kind in "iu" else values


def to_csv_text(columns: dict, header: bool) -> str:
    """Reference formatter through pandas (tests check ``LedgerFormatter`` against it)."""
    buffer = io.StringIO()
    frame(columns).to_csv(
        buffer, index=False, header=header, float_format=FLOAT_FORMAT, lineterminator="\n"
    )
    return buffer.getvalue()


def header_line(columns: dict) -> str:
    return ",".join(column_order(columns)) + "\n"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()  # what open() would give; mkstemp alone makes files 0600


@contextlib.contextmanager
def _atomic_file(path: Path, durable: bool = True) -> Iterator[IO[bytes]]:
    """A binary file that appears under ``path`` whole, or not at all.

    Written to a temporary file beside ``path``, flushed to disk (``durable``; without,
    left to the kernel's writeback), then renamed over it; on any error the temporary
    file is removed and ``path`` is untouched.
    """
    path = Path(path)
    refuse_link_write(path)  # nothing written through a link inside a result folder
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            yield fh
            fh.flush()
            if durable:
                os.fsync(fh.fileno())
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write(path: Path, data: bytes | str, durable: bool = True) -> None:
    """Write ``path`` so that it either has the new content whole or is untouched.

    ``durable=False``: no fsync. Whole or untouched still holds for a killed process;
    after a power loss or an OS crash the file may be missing, empty or cut short, so
    it is only for files checked before use (a run's part and its checksum).
    """
    with _atomic_file(path, durable) as fh:
        fh.write(data.encode() if isinstance(data, str) else data)


def concatenate(target: Path, header: str, parts: Iterable[Path], compress: bool) -> None:
    """Join the header and run parts, in order, into ``target`` atomically."""
    with _atomic_file(target) as raw:
        sink = gzip.GzipFile(fileobj=raw, mode="wb", compresslevel=6, mtime=0) if compress else raw
        sink.write(header.encode())
        for part in parts:
            with open(part, "rb") as fh:
                if compress:
                    shutil.copyfileobj(fh, sink, 1 << 20)
                    continue
                raw.flush()  # the kernel copy appends at the descriptor's offset
                if not _copy_in_kernel(fh, raw):
                    shutil.copyfileobj(fh, raw, 1 << 20)
        if compress:
            sink.close()


def concatenate_parquet(
    target: Path, parts: Iterable[Path], footers: parquet_footer.Footers | None = None
) -> None:
    """Join Parquet run parts, in order, into ``target`` atomically (row groups streamed);
    ``footers``: those of the parts already read."""
    with _atomic_file(target) as raw:
        ledger_parquet.write_joined(raw, parts, footers)


def _copy_in_kernel(source: IO[bytes], sink: IO[bytes]) -> bool:
    """Append ``source`` to ``sink`` without passing the bytes through Python.

    ``copy_file_range`` copies inside the kernel: a 1.2 GB ledger joins in 0.4 s
    here instead of 5 s through user-space buffers. Returns False (nothing
    copied) where the call is missing or refused, so the caller copies instead.
    """
    copy = getattr(os, "copy_file_range", None)
    if copy is None:
        return False
    size = os.fstat(source.fileno()).st_size
    done = 0
    try:
        while done < size:
            step = copy(source.fileno(), sink.fileno(), size - done)
            if step == 0:
                break
            done += step
    except OSError:
        if done:
            raise  # part-way: the caller must not append the rest a second time
        return False
    if done < size:
        raise OSError(f"{source.name}: copied {done} of {size} bytes")
    return True


def trace_frame(
    trace: dict, actor_names: tuple[str, ...], kinds: tuple[str, ...], locations
) -> pd.DataFrame:
    df = pd.DataFrame({k: v for k, v in trace.items()})
    actor = np.asarray(trace[ACTOR])
    df[ACTOR] = np.asarray(actor_names, dtype=object)[actor]
    df.insert(4, KIND, np.asarray(kinds, dtype=object)[actor])
    df[LOCATION] = np.asarray(locations, dtype=object)[np.asarray(trace[LOCATION])]
    return df


class ColumnStore:
    """Runs' columns (``read_back`` output) joined into one array per column.

    Runs arrive in any order, each as many small arrays; holding those until the
    end would keep the study's columns in the allocator's small-object heap twice
    over. Here each run is copied into large arrays at once (grown by doubling)
    and the pieces are dropped; ``columns`` puts the rows in run order.

    ``budget`` caps the bytes held; past it the store empties itself and
    ``columns`` returns None (the caller then reads the ledger instead).
    """

    def __init__(self, budget: int, rows_hint: int = 0) -> None:
        self.budget = budget
        self.rows_hint = rows_hint
        self.labels: dict[str, tuple[str, ...]] = {}
        self.arrays: dict[str, np.ndarray] | None = {}
        self.size = 0
        self.spans: dict[int, tuple[int, int]] = {}  # run -> (first row, rows)

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in (self.arrays or {}).values())

    def add(self, run: int, columns: dict[str, Any]) -> None:
        if self.arrays is None or run in self.spans:
            return
        plain = {}
        for name, value in columns.items():
            if isinstance(value, tuple):
                value, labels = value
                if self.labels.setdefault(name, labels) != labels:
                    self.drop()  # runs disagree on labels: not one categorical column
                    return
            plain[name] = np.asarray(value)
        rows = len(next(iter(plain.values()), ()))
        if self.arrays and set(plain) != set(self.arrays):
            self.drop()
            return
        for name, value in plain.items():
            self._reserve(name, value.dtype, self.size + rows)
            if self.arrays is None:
                return
            self.arrays[name][self.size : self.size + rows] = value
        self.spans[run] = (self.size, rows)
        self.size += rows

    def _reserve(self, name: str, dtype: np.dtype, rows: int) -> None:
        held = self.arrays.get(name)
        want = np.result_type(held.dtype, dtype) if held is not None else dtype
        if held is not None and len(held) >= rows and want == held.dtype:
            return
        capacity = max(rows, self.rows_hint, 2 * len(held) if held is not None else 0)
        grown = np.empty(capacity, dtype=want)
        if held is not None:
            grown[: self.size] = held[: self.size]
        self.arrays[name] = grown
        if self.nbytes > self.budget:
            self.drop()

    def drop(self) -> None:
        self.arrays = None
        self.spans.clear()

    def columns(self, runs: int) -> dict[str, Any] | None:
        """Columns of runs ``0 .. runs-1`` in run order; None unless all were added.

        Hands the arrays over: the store is empty afterwards.
        """
        if self.arrays is None or sorted(self.spans) != list(range(runs)):
            return None
        starts = [self.spans[r][0] for r in range(runs)]
        in_order = all(a <= b for a, b in zip(starts, starts[1:], strict=False))
        order = None
        if not in_order:
            order = np.concatenate(
                [np.arange(s, s + n) for s, n in (self.spans[r] for r in range(runs))]
            )
        out: dict[str, Any] = {}
        for name in list(self.arrays):
            held = self.arrays.pop(name)
            if order is not None:
                values = held[order]
            else:  # trim the spare capacity, if any
                values = held if len(held) == self.size else held[: self.size].copy()
            del held
            out[name] = (values, self.labels[name]) if name in self.labels else values
        self.drop()
        return out


# --------------------------------------------------------------------------- warm start


def hand_prior(selector: object, setting: Setting) -> None:
    """Read the ledger(s) of ``selector.prior``, if any, and hand their rows to it.

    Policies do not read files (the column names are stated in ``analysis.contract``,
    which ``policies`` may not import), so the engine calls this before ``bind``.
    """
    prior = getattr(selector, "prior", None)
    if prior is not None:
        selector.hand_prior(read_prior(prior, setting))


def read_prior(prior: PriorSpec, setting: Setting) -> list[LoggedRows]:
    """The rows of the ledger(s) ``prior`` (a path, a sequence of paths, or None).

    Raises:
        ValueError: a required column is missing or a value is not a number (the
            message names the file, the line and the column).
    """
    if prior is None:
        return []
    paths = [prior] if isinstance(prior, str | os.PathLike) else prior
    return [
        ledger_parquet.read_prior(Path(p), setting)
        if is_parquet(p)
        else _read_logged(Path(p), setting)
        for p in paths
    ]


def _open_text(path: Path) -> IO[str]:
    # the simulator writes ledger.csv.gz when output.compress is true
    if path.suffix == ".gz":
        return gzip.open(path, "rt", newline="")
    return open(path, newline="")


def _number(value: str, path: Path, line: int, column: str) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(
            f"{path}: row at line {line}: column {column!r} is not a number: {value!r}"
        ) from None


def _read_logged(path: Path, setting: Setting) -> LoggedRows:
    z_cols = [shared_column(f) for f in setting.shared_features]
    x_cols = [actor_column(f) for f in setting.actor_features]
    subtasks: list[str] = []
    actors: list[str] = []
    rewards: list[float] = []
    shared: list[list[float]] = []
    chosen: list[list[float]] = []
    probabilities: list[float] = []
    events: list[int] = []
    hours: list[float] = []
    with _open_text(path) as fh:
        reader = csv.DictReader(fh)
        header = set(reader.fieldnames or ())
        needed = [*PRIOR_COLUMNS, *z_cols, *x_cols]
        missing = [c for c in needed if c not in header]
        if missing:
            raise ValueError(f"{path}: ledger lacks the column(s) {', '.join(missing)}")
        for row in reader:
            line = reader.line_num
            subtasks.append(row[SUBTASK])
            actors.append(row[ACTOR])
            shared.append([_number(row[c], path, line, c) for c in z_cols])
            chosen.append([_number(row[c], path, line, c) for c in x_cols])
            rewards.append(_number(row[OBSERVED_REWARD], path, line, OBSERVED_REWARD))
            probability = row.get(PROBABILITY)
            probabilities.append(
                1.0 if probability in (None, "") else _number(probability, path, line, PROBABILITY)
            )
            event = row.get(EVENT)
            events.append(int(_number(event, path, line, EVENT)) if event else 0)
            hour = row.get(HOURS)
            hours.append(_number(hour, path, line, HOURS) if hour else 0.0)
    k, d = len(z_cols), len(x_cols)
    return LoggedRows(
        subtask=subtasks,
        actor=actors,
        observed_reward=rewards,
        shared=np.array(shared, dtype=float).reshape(len(shared), k),
        chosen_context=np.array(chosen, dtype=float).reshape(len(chosen), d),
        probability=probabilities,
        event=events,
        hours=hours,
        source=str(path),
    )
