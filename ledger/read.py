"""Read simulator results (ledgers, sweeps, traces) into tidy DataFrames.

Only the documented CSV columns (docs/ledger.md) are relied upon, so an analyst
with nothing but the result folders can use this module.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ledger.contract import (
    ACTOR,
    ASLEEP,
    CATEGORY_COLUMNS,
    CELL,
    COST,
    CUM_REGRET,
    EVENT,
    HOURS,
    INT_DTYPES,
    LEDGER_NAMES,
    LOCATION,
    POLICY,
    REGRET,
    REWARD,
    RUN,
    RUNS_FILE,
    SWEEP_FILE,
    SWEEP_RESULT_START,
    TASK_COLUMNS,
    TRACE_CATEGORY_COLUMNS,
    TRACE_NAMES,
    is_parquet,
    ledger_in,
    runs_only,
)

#: what a writer may have put for a missing number (ours writes "nan")
MISSING_NUMBER = ["", "nan", "NaN", "NAN", "-nan", "NA", "N/A", "n/a", "null", "NULL", "None"]

# The columns the statistics and figures need; everything else (context features,
# seeds, probabilities) is only read when asked for.
STATS_COLUMNS = (RUN, POLICY, EVENT, REGRET, CUM_REGRET, REWARD, ASLEEP)
FIGURE_COLUMNS = (*STATS_COLUMNS, HOURS, ACTOR, LOCATION)
#: what a study's digest reads (``analysis.digest``): every statistic and study figure
#: (cost and actor: the outcome figures; the task-mode columns only where they exist)
DIGEST_COLUMNS = (*STATS_COLUMNS, HOURS, COST, ACTOR, *TASK_COLUMNS)


def ledger_file(path: str | Path) -> Path:
    """The ledger inside a study folder (or the path itself if it is a ledger file or a
    Parquet dataset folder)."""
    path = Path(path)
    if path.is_file() or (path.is_dir() and is_parquet(path)):
        return path
    found = ledger_in(path)
    if found is not None:
        return found
    if runs_only(path):
        raise FileNotFoundError(
            f"{path} kept runs only (output.keep: runs): it has no per-event ledger; "
            f"its per-run table is {path / RUNS_FILE}"
        )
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


#: up to this many categories, ``_used_in_appearance_order`` finds each one's first
#: row with a scan of its own; past it, one sort of the codes is cheaper
_FEW_CATEGORIES = 64


def _used_in_appearance_order(series: pd.Series) -> pd.Series:
    """The categories in use, ordered by first appearance: what
    ``_in_appearance_order(series.cat.remove_unused_categories())`` gives, from a count
    and a scan of the codes per category instead of sorting them (a ledger's millions of
    rows name a few policies and actors)."""
    categories = series.cat.categories
    codes = series.cat.codes.to_numpy()
    if len(categories) > _FEW_CATEGORIES or not len(codes) or codes.min() < 0:
        return _in_appearance_order(series.cat.remove_unused_categories())
    used = np.flatnonzero(np.bincount(codes, minlength=len(categories)))
    order = used[np.argsort([np.argmax(codes == k) for k in used], kind="stable")]
    if len(order) == len(categories) and (order == np.arange(len(order))).all():
        return series
    recode = np.zeros(len(categories), dtype=codes.dtype)
    recode[order] = np.arange(len(order))
    column = pd.Categorical.from_codes(recode[codes], categories=categories[order])
    return pd.Series(column, index=series.index, name=series.name)


def read_ledger(path: str | Path, columns: Iterable[str] | None = None) -> pd.DataFrame:
    """Read one ledger file (CSV or Parquet) with compact dtypes; `columns` limits what is
    parsed."""
    path = ledger_file(path)
    if is_parquet(path):
        from ledger import parquet

        wanted = _wanted(path, parquet.read_schema(path).names, columns)
        return tidy(parquet_frame(parquet.read_table(path, columns=wanted)))
    return tidy(pd.read_csv(path, **_csv_options(path, columns)))


def read_ledger_chunks(
    path: str | Path, columns: Iterable[str] | None = None, rows: int = 500_000
) -> Iterator[pd.DataFrame]:
    """``read_ledger`` a chunk of ``rows`` rows at a time (categories per chunk)."""
    path = ledger_file(path)
    if is_parquet(path):
        from ledger import parquet

        wanted = _wanted(path, parquet.read_schema(path).names, columns)
        for batch in parquet.iter_batches(path, wanted, rows):
            yield tidy(parquet_frame(batch))
        return
    with pd.read_csv(path, chunksize=rows, **_csv_options(path, columns)) as reader:
        for chunk in reader:
            yield tidy(chunk)


def parquet_frame(table: Any) -> pd.DataFrame:
    """A pyarrow table or batch of ledger columns as the frame ``read_csv`` would give:
    name columns as categories (dictionary-encoded or not), the ``INT_DTYPES``."""
    frame = table.to_pandas()
    for c in CATEGORY_COLUMNS:
        if c in frame.columns and not isinstance(frame[c].dtype, pd.CategoricalDtype):
            frame[c] = frame[c].astype("category")
    for c, dtype in INT_DTYPES.items():
        if c in frame.columns and frame[c].dtype != dtype:
            frame[c] = frame[c].astype(dtype)
    return frame


def _csv_options(path: Path, columns: Iterable[str] | None) -> dict[str, Any]:
    return parse_options(_wanted(path, _read_header(path), columns))


def _wanted(path: Path, header: list[str], columns: Iterable[str] | None) -> list[str]:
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
    return wanted


def parse_options(wanted: list[str], text: Iterable[str] = ()) -> dict[str, Any]:
    """read_csv's options for the ``wanted`` columns; ``text``: read as strings."""
    dtype: dict[str, str] = {c: "category" for c in CATEGORY_COLUMNS if c in wanted}
    dtype.update({c: t for c, t in INT_DTYPES.items() if c in wanted})
    dtype.update({c: "object" for c in text if c in wanted and c not in dtype})
    for c in wanted:
        if c not in dtype and c != ASLEEP:
            dtype[c] = "float64"
    # Only numbers may be missing: an actor or subtask may well be named "NA" or
    # "null", which pandas would otherwise read as a missing value.
    missing = {c: MISSING_NUMBER for c in wanted if dtype.get(c) == "float64"}
    return {"usecols": wanted, "dtype": dtype, "keep_default_na": False, "na_values": missing}


def tidy(frame: pd.DataFrame) -> pd.DataFrame:
    """Booleans as booleans; categories without unused values, in order of appearance."""
    if ASLEEP in frame.columns:
        frame[ASLEEP] = _as_bool(frame[ASLEEP])
    for c in CATEGORY_COLUMNS:
        if c in frame.columns:
            frame[c] = _used_in_appearance_order(frame[c])
    return frame


def frame_from_columns(columns: dict[str, Any]) -> pd.DataFrame:
    """A ledger DataFrame from columns a study kept in memory.

    ``columns`` maps each column, in ledger order, to its values, labelled ones as
    ``(codes, labels)`` (``mission.run_frames.ColumnStore``). The result equals what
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
            data[name] = _used_in_appearance_order(column)
        elif name in INT_DTYPES:
            data[name] = values.astype(INT_DTYPES[name], copy=False)
        elif values.dtype == bool:
            data[name] = values
        else:
            data[name] = values.astype(np.float64, copy=False)
    return pd.DataFrame(data, copy=False)


def read_sweep_index(path: str | Path) -> pd.DataFrame:
    """The sweep's cell table: cell, swept field columns, n_actors, n_subtasks (without
    the result columns its analysis writes after them)."""
    index = pd.read_csv(Path(path) / SWEEP_FILE)
    if CELL not in index.columns:
        raise ValueError(f"{path}/{SWEEP_FILE} has no {CELL!r} column")
    index[CELL] = index[CELL].astype(str)
    if SWEEP_RESULT_START in index.columns:
        # the results the analysis added are not the study's index of cells
        index = index.iloc[:, : list(index.columns).index(SWEEP_RESULT_START)]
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


def unify_categories(frames: list[pd.DataFrame]) -> list[pd.DataFrame]:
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
    frame = pd.concat(unify_categories(frames), ignore_index=True)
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
    frame = pd.read_csv(found, dtype=_trace_dtypes(_read_header(found)))
    for c in TRACE_CATEGORY_COLUMNS:
        if c in frame.columns:
            frame[c] = _in_appearance_order(frame[c])
    return frame


def _trace_dtypes(header: Iterable[str]) -> dict[str, Any]:
    dtype: dict[str, Any] = {c: "category" for c in TRACE_CATEGORY_COLUMNS if c in header}
    if RUN in header:
        dtype[RUN] = INT_DTYPES[RUN]
    return dtype


def load_trace_chunks(
    path: str | Path, columns: Iterable[str], rows: int
) -> Iterator[pd.DataFrame]:
    """trace.csv (a file or a study folder) ``rows`` rows at a time, in file order, with
    those of ``columns`` it has, parsed as ``load_trace`` parses them (each chunk's
    categories are its own): a long run's trace (four million rows for 690 days of
    1-minute ticks) need not be held whole."""
    found = trace_file(path)
    if found is None:
        raise FileNotFoundError(f"no {' or '.join(TRACE_NAMES)} in {path}")
    header = _read_header(found)
    wanted = [c for c in header if c in set(columns)]
    with pd.read_csv(found, usecols=wanted, dtype=_trace_dtypes(wanted), chunksize=rows) as reader:
        yield from reader
