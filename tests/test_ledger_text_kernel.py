"""The ledger text's compiled kernel: its factorize, and the faults around it (no Numba,
a broken load; the cache faults of both kernels are in test_compiled.py). Its bytes equal numpy's in test_ledger_arrow.py and
test_ledger_text.py, whose every test runs on both paths."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mission import ledger, ledger_text
from mission.engine.lockstep import run_block
from mission.engine.model import RequestModel
from tests.conftest import hide_numba, small_scenario

ROOT = Path(__file__).resolve().parents[1]
needs_numba = pytest.mark.skipif(
    ledger_text.compiled_kernels() is None, reason="Numba is not installed"
)


def _rows(runs: int = 1) -> tuple[list[dict], list[bytes]]:
    scenario = small_scenario(policies=[{"name": "random"}, {"name": "klempucb"}], runs=runs)
    results = run_block(scenario, list(range(runs)), RequestModel(scenario))
    columns = [r.columns for r in results]
    return columns, [ledger.to_csv_text(c, header=False).encode() for c in columns]


@needs_numba
@pytest.mark.parametrize("size", [0, 1, 7, 5000])
def test_the_compiled_factorize_is_pandas_factorize(size: int) -> None:
    rng = np.random.default_rng(size)
    # few distinct keys, many repeats, and keys that differ only in their low or high bits
    pool = np.concatenate([rng.integers(-(2**63), 2**63, 50), np.arange(40), np.arange(40) << 52])
    keys = rng.choice(pool, size).astype(np.int64)
    inverse, distinct = ledger_text.compiled_kernels().distinct(keys)
    want_inverse, want_distinct = pd.factorize(keys)
    np.testing.assert_array_equal(inverse, want_inverse)
    np.testing.assert_array_equal(distinct, want_distinct)


def test_without_numba_the_numpy_code_writes_the_same_bytes(monkeypatch) -> None:
    columns, expected = _rows(2)
    hide_numba(monkeypatch)
    ledger_text.compiled_kernels.cache_clear()
    try:
        formatter = ledger.LedgerFormatter("arrow")
        assert formatter._arrow.kernels is None
        assert [formatter.rows_bytes(c) for c in columns] == expected
    finally:
        ledger_text.compiled_kernels.cache_clear()


@needs_numba
def test_a_kernel_that_fails_to_load_falls_back_with_a_warning(monkeypatch) -> None:
    from mission import ledger_text_kernel

    def broken() -> None:
        raise OSError("llvmlite: cannot load the shared library")

    columns, expected = _rows()
    monkeypatch.setattr(ledger_text_kernel, "warm_up", broken)
    ledger_text.compiled_kernels.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="without its compiled kernel.*cannot load"):
            formatter = ledger.LedgerFormatter("arrow")
        assert formatter._arrow.kernels is None
        assert formatter.rows_bytes(columns[0]) == expected[0]
    finally:
        ledger_text.compiled_kernels.cache_clear()
