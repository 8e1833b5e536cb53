"""The Parquet ledger (``output.format: parquet``): a run's part, the joined file, warm start.

The same columns, in the same order, as the CSV ledger (``analysis.contract``), with
the dtypes ``analysis.load`` gives a CSV ledger: ``run`` and ``event`` int32, ``seed``
int64, the name columns dictionary-encoded (pandas categories), ``asleep`` a boolean,
every other column a float64. Floats are the full doubles, not the CSV's ten digits.

pyarrow is imported only when a Parquet ledger is written or read, so a CSV study
never needs it (the ``parquet`` extra).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Any

import numpy as np

from analysis.contract import (
    ACTOR,
    EVENT,
    HOURS,
    INT_DTYPES,
    OBSERVED_REWARD,
    PRIOR_COLUMNS,
    PROBABILITY,
    RUN,
    SEED,
    SUBTASK,
    actor_column,
    column_order,
    shared_column,
)
from mission import parquet_footer
from policies.base import Setting
from policies.warmstart import LoggedRows

#: rows per row group of the joined ledger: about 25 runs of the baseline, 20-odd MB
#: of columns in memory while it is written, and large enough that readers' per-group
#: cost is nothing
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
    """One run's part: a whole Parquet file, in memory (its checksum is of these bytes).

    Only the label columns are dictionary-encoded: their dictionary (the labels) is
    the same in every run, so the join can copy the parts' pages into one column
    chunk; a float's dictionary would be the run's own values.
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


def kept(columns: dict, keep: Iterable[str]) -> dict:
    """The ``keep`` columns as a reader of the Parquet ledger gets them (exact values,
    in ``ledger.read_back``'s shape: labelled columns as ``(codes, labels)``)."""
    labels = columns.get("_labels", {})
    out: dict = {}
    wanted = set(keep)
    for name in column_order(columns):  # in ledger order, as ``read_back`` gives them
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


def write_joined(
    raw: IO[bytes], parts: Iterable[Path], footers: parquet_footer.Footers | None = None
) -> None:
    """Join the run parts, in order, into the open file ``raw``
    (``mission.ledger.concatenate_parquet`` makes the file atomic); ``footers``: those
    of the parts read already (``parquet_footer.Footers``).

    The parts' pages are copied into row groups of ``GROUP_ROWS`` rows and their
    footers merged (``mission.parquet_footer``): nothing is decoded or compressed
    again. Parts it cannot join so (written by another version, say) are read and
    written again instead, a row group at a time.
    """
    parts = list(parts)
    try:
        plan = parquet_footer.plan(parts, footers)
    except (OSError, parquet_footer.Unjoinable):
        _encode_joined(raw, parts)  # a part pyarrow cannot read fails there, with its message
        return
    parquet_footer.write(raw, plan, GROUP_ROWS, _append)


def _append(source: IO[bytes], start: int, size: int, sink: IO[bytes]) -> None:
    """Append ``size`` bytes of ``source`` from ``start`` to ``sink``, in the kernel
    where it can (``copy_file_range``), else through a buffer."""
    sink.flush()  # the kernel copy appends at the descriptor's offset
    done = 0
    copy = getattr(os, "copy_file_range", None)
    try:
        while copy is not None and done < size:
            step = copy(source.fileno(), sink.fileno(), size - done, start + done)
            if step == 0:
                break
            done += step
    except OSError:
        if done:
            raise  # part-way: the rest must not be appended a second time
    source.seek(start + done)
    while done < size:
        chunk = source.read(min(1 << 20, size - done))
        if not chunk:
            raise OSError(f"{source.name}: ended {size - done} bytes early")
        sink.write(chunk)
        done += len(chunk)


def _encode_joined(raw: IO[bytes], parts: list[Path]) -> None:
    """Read the parts and write them again, ``GROUP_ROWS`` rows a row group, so that
    memory stays at one row group whatever the study size."""
    pa, pq = _arrow()
    writer = None
    waiting: list[Any] = []
    held = 0
    try:
        for part in parts:
            table = pq.read_table(part)
            if writer is None:
                schema = table.schema
                writer = pq.ParquetWriter(raw, schema, compression=COMPRESSION)
            elif table.schema != schema:
                # parts of an earlier version, whose fields were nullable, beside ours
                table = table.cast(schema)
            waiting.append(table)
            held += table.num_rows
            if held >= GROUP_ROWS:
                writer.write_table(pa.concat_tables(waiting), row_group_size=GROUP_ROWS)
                waiting, held = [], 0
        if waiting:
            writer.write_table(pa.concat_tables(waiting), row_group_size=GROUP_ROWS)
    finally:
        if writer is not None:
            writer.close()


def compact(values: np.ndarray) -> np.ndarray:
    """Integers in the narrowest type that holds them (these arrays cross processes)."""
    if not len(values):
        return values
    narrow = np.result_type(np.min_scalar_type(values.min()), np.min_scalar_type(values.max()))
    return values.astype(narrow) if narrow.itemsize < values.dtype.itemsize else values


def read_prior(path: Path, setting: Setting) -> LoggedRows:
    """A Parquet ledger's rows for warm start (``ledger.read_prior`` for ``.parquet``).

    Raises:
        ValueError: a required column is missing or not numeric (names the file).
    """
    _, pq = _arrow()
    z_cols = [shared_column(f) for f in setting.shared_features]
    x_cols = [actor_column(f) for f in setting.actor_features]
    try:
        schema = pq.read_schema(path)
    except Exception as exc:
        raise ValueError(f"{path}: not a readable Parquet ledger ({exc})") from None
    header = set(schema.names)
    needed = [*PRIOR_COLUMNS, *z_cols, *x_cols]
    missing = [c for c in needed if c not in header]
    if missing:
        raise ValueError(f"{path}: ledger lacks the column(s) {', '.join(missing)}")
    optional = [c for c in (PROBABILITY, EVENT, HOURS) if c in header]
    frame = pq.read_table(path, columns=[*needed, *optional]).to_pandas()
    for c in [*z_cols, *x_cols, OBSERVED_REWARD, *optional]:
        if frame[c].dtype.kind not in "fiub":
            raise ValueError(f"{path}: column {c!r} is not a number ({frame[c].dtype})")
    n = len(frame)

    def numbers(cols: list[str]) -> np.ndarray:
        return frame[cols].to_numpy(dtype=float).reshape(n, len(cols))

    return LoggedRows(
        subtask=frame[SUBTASK].astype(str).tolist(),
        actor=frame[ACTOR].astype(str).tolist(),
        observed_reward=frame[OBSERVED_REWARD].astype(float).tolist(),
        shared=numbers(z_cols),
        chosen_context=numbers(x_cols),
        probability=(
            frame[PROBABILITY].astype(float).tolist() if PROBABILITY in frame else [1.0] * n
        ),
        event=(frame[EVENT].astype(int).tolist() if EVENT in frame else [0] * n),
        hours=(frame[HOURS].astype(float).tolist() if HOURS in frame else [0.0] * n),
        source=str(path),
    )


def first_run_of(path: Path) -> int | None:
    """The run of a part's first row (to say whose rows a misplaced part holds)."""
    _, pq = _arrow()
    try:
        column = pq.ParquetFile(path).read_row_group(0, columns=[RUN]).column(0)
        return int(column[0].as_py()) if len(column) else None
    except Exception:
        return None
