"""Checked reading of a Parquet ledger: the rules of ``ledger.rules``, a batch
of rows at a time, with row numbers (1-based, the first data row being row 1) where
the CSV checks give line numbers.

What a CSV needs checked byte by byte (field counts, quotes, UTF-8) a Parquet file
states in its schema, so here the schema is checked instead: every documented column,
of its documented kind (integer, float, boolean, text).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path

import pandas as pd

from ledger.contract import (
    ASLEEP,
    BASE_COLUMNS,
    CATEGORY_COLUMNS,
    EVENT,
    INT_DTYPES,
    POLICY,
    RUN,
    TASK_COLUMNS,
)
from ledger.read import parquet_frame, tidy
from ledger.rules import Expected, LedgerError, Structure, check_chunk


def _kind(arrow_type) -> str:
    import pyarrow as pa

    if pa.types.is_dictionary(arrow_type):
        arrow_type = arrow_type.value_type
    if pa.types.is_integer(arrow_type):
        return "int"
    if pa.types.is_floating(arrow_type):
        return "float"
    if pa.types.is_boolean(arrow_type):
        return "bool"
    if pa.types.is_string(arrow_type) or pa.types.is_large_string(arrow_type):
        return "str"
    return str(arrow_type)


def _schema_problem(schema, tasks: bool) -> str | None:
    names = list(schema.names)
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        return f"column(s) {', '.join(twice)} appear twice in the schema"
    required = BASE_COLUMNS + (TASK_COLUMNS if tasks else ())
    lacking = [c for c in required if c not in names]
    if lacking:
        return (
            f"the schema lacks the column(s) {', '.join(lacking)} (docs/ledger.md lists the "
            f"columns of a {'task-mode ' if tasks else ''}ledger)"
        )
    for name in names:
        got = _kind(schema.field(name).type)
        if name in INT_DTYPES:
            want = ("int",)
        elif name in CATEGORY_COLUMNS:
            want = ("str",)
        elif name == ASLEEP:
            want = ("bool",)
        elif name in required or name.startswith(("z_", "x_")):
            want = ("float", "int")
        else:
            continue
        if got not in want:
            return f"column {name} is {got} (expected {' or '.join(want)}, docs/ledger.md)"
    return None


def read_checked_parquet(
    path: Path, columns: Iterable[str], rows: int, expected: Expected
) -> Iterator[pd.DataFrame]:
    """``ledger.checked.read_checked_chunks`` for a ``.parquet`` ledger.

    Raises ``LedgerError`` as ``FILE: row N: what is wrong`` (or ``FILE: what is wrong``
    for the file as a whole: unreadable, a schema without the documented columns).
    """
    from ledger import parquet

    try:
        schema = parquet.read_schema(path)
    except Exception as exc:  # pyarrow's own errors: not Parquet, a cut-short footer
        raise LedgerError(path, None, f"not a readable Parquet ledger ({exc})") from None
    tasks = expected.tasks if expected.tasks is not None else TASK_COLUMNS[0] in schema.names
    problem = _schema_problem(schema, tasks)
    if problem is not None:
        raise LedgerError(path, None, problem)
    last = schema.names[-1]
    wanted = set(columns) | {RUN, POLICY, EVENT, last}
    usecols = [c for c in schema.names if c in wanted]
    structure = Structure(path, expected, tasks)
    done = 0

    def at_row(line: int, message: str) -> LedgerError:
        # the rules number lines as a CSV would (header = line 1): row = line - 1
        return LedgerError(path, None, f"row {line - 1}: {message}")

    try:
        for batch in parquet.iter_batches(path, usecols, rows):
            if not batch.num_rows:
                continue
            chunk = parquet_frame(batch)
            check_chunk(chunk, structure, last, done, at_row)
            done += len(chunk)
            if last not in set(columns):
                del chunk[last]
            yield tidy(chunk)
    except LedgerError:
        raise
    except (OSError, ValueError) as exc:
        # pyarrow raises ArrowInvalid / OSError for a damaged page
        raise LedgerError(path, None, f"row {done + 1}: could not be read ({exc})") from None
    try:
        structure.finish(done + 2)
    except LedgerError as exc:
        raise at_row(exc.line or done + 2, exc.message) from None
