"""The Parquet ledger (``output.format: parquet``): a dataset folder, nothing joined.

``ledger.parquet/`` holds one Parquet file per work item (``BlockFile``:
``run-NNNNNN-ROWS-CHECKSUM.parquet``, ``NNNNNN`` its first run), or per run where a remote
worker sent the run back (``part_bytes``), each written and committed by the worker that
ran it, where it runs: there is no join step. ``pandas.read_parquet``, ``pyarrow.dataset``,
DuckDB and polars read the folder as one table; ``dataset_files`` gives its files in run
order (their names sort so). Ledgers of format version 1 are a single ``ledger.parquet``
file, read by the same functions.

The same columns, in the same order, as the CSV ledger (``ledger.contract``), with
the dtypes ``ledger.read`` gives a CSV ledger: ``run`` and ``event`` int32, ``seed``
int64, the name columns dictionary-encoded (pandas categories), ``asleep`` a boolean,
every other column a float64. Floats are the full doubles, not the CSV's ten digits.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ledger.contract import INT_DTYPES, RUN, SEED, column_order
from ledger.csvtext import compact

#: rows a reader gathers from consecutive files before it hands them on as one batch
#: (``iter_batches``): about 25 runs of the baseline, whose files hold 10,355 rows each
GROUP_ROWS = 256_000
#: zstd: a third smaller than snappy here, and still far faster than the CSV text
#: (lz4 would take a part 1.6 of its 4.5 ms less to write, for a ledger a fifth larger)
COMPRESSION = "zstd"
#: the columns with min/max statistics: those by which a reader can skip row groups,
#: which hold whole runs; every other column spans about its whole range in each one,
#: and computing their statistics took a fifth of a part's encoding
STATISTICS = (RUN, SEED)


def _arrow() -> tuple[Any, Any]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    return pa, pq


def arrow_table(columns: dict) -> Any:
    """One run's columns (``RunResult.columns``) as a ``pyarrow.Table`` in ledger order.

    Every field is required (not nullable): a ledger has no missing values, and a
    Parquet writer then stores no definition levels (a tenth of a part's encoding).
    """
    pa, _ = _arrow()
    labels = columns.get("_labels", {})
    arrays, names = [], []
    for name in column_order(columns):
        values = np.asarray(columns[name])
        if name in labels:
            array = pa.DictionaryArray.from_arrays(
                pa.array(values.astype(np.int32, copy=False)),
                pa.array(list(labels[name]), type=pa.string()),
            )
        elif name in INT_DTYPES:
            array = pa.array(values.astype(INT_DTYPES[name], copy=False))
        elif values.dtype == bool:
            array = pa.array(values)
        else:
            array = pa.array(values.astype(np.float64, copy=False))
        arrays.append(array)
        names.append(name)
    schema = pa.schema(
        [pa.field(n, a.type, nullable=False) for n, a in zip(names, arrays, strict=True)]
    )
    return pa.Table.from_arrays(arrays, schema=schema)


def part_bytes(columns: dict) -> bytes:
    """One run's file of the dataset, in memory (its checksum is of these bytes): one
    row group, the whole run.

    Only the label columns are dictionary-encoded (their dictionary is the labels); a
    float's dictionary would be the run's own values, costing more than it saves.
    """
    pa, pq = _arrow()
    sink = pa.BufferOutputStream()
    order = column_order(columns)
    labels = [k for k in order if k in columns.get("_labels", {})]
    pq.write_table(
        arrow_table(columns),
        sink,
        compression=COMPRESSION,
        use_dictionary=labels,
        write_statistics=[k for k in STATISTICS if k in order],
    )
    return sink.getvalue().to_pybytes()


class BlockFile:
    """A work item's runs as one file of the dataset, in memory: its runs in the order
    added, row groups of about ``GROUP_ROWS`` rows (a few dozen runs each), so that the
    folder holds a file per work item, not per run, and a reader opens few files.

    A block's runs finish together (they step in lockstep), so committing them as one
    file loses no finished run to a kill that a file per run would have kept.
    """

    def __init__(self, sink: Any = None) -> None:
        """``sink``: a binary file object the file is written to as its row groups are
        encoded (``finish`` then returns None); None: in memory (``finish`` returns it)."""
        self._target = sink
        self._writer: Any = None
        self._sink: Any = None
        self._waiting: list[Any] = []
        self._held = 0
        self.rows = 0

    def add(self, columns: dict) -> None:
        """One run's columns (``RunResult.columns``), after those added before.

        A run longer than a row group (a single long mission) is written a row group
        at a time as it comes, so the writer never buffers the whole run encoded.
        """
        table = arrow_table(columns)
        self.rows += table.num_rows
        if table.num_rows > GROUP_ROWS:
            self._flush(columns)
            for start in range(0, table.num_rows, GROUP_ROWS):
                self._write(table.slice(start, GROUP_ROWS), columns)
            return
        self._waiting.append(table)
        self._held += table.num_rows
        if self._held >= GROUP_ROWS:
            self._flush(columns)

    def _flush(self, columns: dict) -> None:
        pa, pq = _arrow()
        if not self._waiting:
            return
        self._write(pa.concat_tables(self._waiting), columns)
        self._waiting, self._held = [], 0

    def _write(self, table: Any, columns: dict) -> None:
        """``table`` as the file's next row group (the writer made with the first)."""
        pa, pq = _arrow()
        if self._writer is None:
            order = column_order(columns)
            self._sink = (
                pa.BufferOutputStream()
                if self._target is None
                else pa.PythonFile(self._target, "w")
            )
            self._writer = pq.ParquetWriter(
                self._sink,
                table.schema,
                compression=COMPRESSION,
                use_dictionary=[k for k in order if k in columns.get("_labels", {})],
                write_statistics=[k for k in STATISTICS if k in order],
            )
        self._writer.write_table(table, row_group_size=max(GROUP_ROWS, table.num_rows))

    def finish(self, columns: dict) -> memoryview | None:
        """The file's bytes (``columns``: any of its runs', for the encoding), as a view
        of the writer's buffer, not copied; None when it went to the ``sink``."""
        self._flush(columns)
        self._writer.close()
        return memoryview(self._sink.getvalue()) if self._target is None else None


def runs_of(path: Path) -> tuple[int, ...] | None:
    """The runs whose rows a file of the dataset holds (its ``run`` column's values), in
    order; None when it is not a readable Parquet file."""
    _, pq = _arrow()
    try:
        column = pq.read_table(path, columns=[RUN]).column(0).to_numpy()
    except Exception:  # pyarrow raises its own errors for a damaged file
        return None
    return tuple(int(r) for r in dict.fromkeys(column.tolist()))


def kept(columns: dict, keep: Iterable[str]) -> dict:
    """The ``keep`` columns as a reader of the Parquet ledger gets them (exact values, in
    ``LedgerFormatter.rows_and_read_back``'s shape: labelled columns as ``(codes, labels)``)."""
    labels = columns.get("_labels", {})
    out: dict = {}
    wanted = set(keep)
    for name in column_order(columns):  # in ledger order, as ``rows_and_read_back`` gives them
        if name not in wanted:
            continue
        values = np.asarray(columns[name])
        if name in labels:
            out[name] = (compact(values), tuple(labels[name]))
        elif values.dtype.kind in "iu":
            out[name] = compact(values)
        else:
            out[name] = values
    return out


def part_rows(path: Path) -> int | None:
    """The rows a part's own footer says it holds; None when it is not a Parquet file."""
    _, pq = _arrow()
    try:
        return pq.ParquetFile(path).metadata.num_rows
    except Exception:  # pyarrow raises its own errors for a damaged footer
        return None


def first_run_of(path: Path) -> int | None:
    """The run of a part's first row (to say whose rows a misplaced part holds)."""
    _, pq = _arrow()
    try:
        column = pq.ParquetFile(path).read_row_group(0, columns=[RUN]).column(0)
        return int(column[0].as_py()) if len(column) else None
    except Exception:
        return None


def dataset_files(path: Path) -> list[Path]:
    """The files of the Parquet ledger at ``path``, in run order: a dataset folder's
    ``*.parquet`` files by name (hidden ``.`` and ``_`` names skipped, as pyarrow's
    dataset discovery does: a temporary file being written is one), or the file itself
    (format version 1)."""
    path = Path(path)
    if not path.is_dir():
        return [path]
    return sorted(
        p for p in path.iterdir() if p.suffix == ".parquet" and not p.name.startswith((".", "_"))
    )


def read_schema(path: Path) -> Any:
    """The ledger's schema (its first file's: every file of a dataset has the same)."""
    _, pq = _arrow()
    files = dataset_files(path)
    if not files:
        raise ValueError(f"{path}: the Parquet dataset folder holds no file")
    return pq.read_schema(files[0])


def read_table(path: Path, columns: Iterable[str] | None = None) -> Any:
    """The whole ledger (``columns`` only) as one ``pyarrow.Table``, rows in run order."""
    files = dataset_files(path)
    if not files:
        return read_schema(path).empty_table()
    return _dataset(files).to_table(columns=None if columns is None else list(columns))


def iter_batches(
    path: Path, columns: Iterable[str] | None = None, rows: int = GROUP_ROWS
) -> Iterator[Any]:
    """The ledger as ``pyarrow.Table`` batches of about ``rows`` rows, in run order.

    A dataset's files hold one run each: the folder is read as one ``pyarrow.dataset``
    scan (its threads decode files ahead) and consecutive files' batches are handed on
    together, so a reader's cost per batch is paid per a few dozen runs, not per run. A
    single file (format version 1) is read a batch of row groups at a time.
    """
    _, pq = _arrow()
    wanted = None if columns is None else list(columns)
    files = dataset_files(path)
    if len(files) == 1 and not Path(path).is_dir():
        with pq.ParquetFile(files[0]) as file:
            yield from file.iter_batches(batch_size=rows, columns=wanted)
        return
    pa, _ = _arrow()
    held: list[Any] = []
    count = 0
    # one scan of the whole folder (ordered: file by file, each in its rows' order)
    for batch in _dataset(files).to_batches(columns=wanted, batch_size=rows):
        held.append(batch)
        count += batch.num_rows
        if count >= rows:
            yield pa.Table.from_batches(held)
            held, count = [], 0
    if held:
        yield pa.Table.from_batches(held)


def _dataset(files: list[Path]) -> Any:
    """``files`` as one ``pyarrow.dataset`` whose scan keeps their order (and, within
    each, the order of its rows)."""
    import pyarrow.dataset as ds

    return ds.dataset([str(f) for f in files], format="parquet")
