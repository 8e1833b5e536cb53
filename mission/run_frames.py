"""A run's columns as the simulator hands them on: one run's ledger columns and its trace
as DataFrames, and the runs' kept columns joined for an analysis in memory (``ColumnStore``).

The ledger's files (contract, CSV and Parquet writers, atomic writes, the record, the
readers) are the ``ledger`` package's.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from ledger.contract import ACTOR, KIND, LOCATION, column_order

__all__ = ["ColumnStore", "frame", "trace_frame"]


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
    """Runs' kept columns (``LedgerFormatter.rows_and_read_back``) joined into one array per column.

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
