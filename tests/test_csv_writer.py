"""The CSV ledger's rows: pyarrow's CSV writer from columns rounded to 10 significant
digits (``ledger.csvtext``), read back by one ``pandas.read_csv`` as the rounded values."""

from __future__ import annotations

import io

import numpy as np
import pandas as pd
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from ledger.csvtext import LedgerFormatter, header_line, round_significant
from mission.engine.lockstep import run_block
from mission.engine.model import RequestModel
from mission.engine.tasks import run_tasks
from tests.conftest import small_scenario
from tests.test_tasks import task_scenario

POLICIES = [{"name": "random"}, {"name": "informed_static"}, {"name": "klempucb"}]


def _read(columns: dict, text: bytes) -> pd.DataFrame:
    return pd.read_csv(io.BytesIO(header_line(columns).encode() + text), keep_default_na=False)


def _reference(value: float) -> float:
    """What a reader of ``%.10g`` text (74641ee's ledgers) got for ``value``."""
    return float(f"{value:.10g}")


# below the largest doubles, whose ten-digit text rounds up past them to infinity
finite = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e300, max_value=1e300)


@settings(max_examples=200, deadline=None)
@example([-0.0, 0.0, 1e-300, -1e300, 0.1 + 0.2, 1e-5, 2.5e-14, 123456789012345.0])
@given(st.lists(finite, min_size=1, max_size=50))
def test_rounding_gives_the_double_of_the_ten_digit_text(values):
    rounded = round_significant(np.asarray(values))
    expected = np.asarray([_reference(v) for v in values])
    # one unit of the tenth digit at most, and only within a rounding error of a tie
    assert np.allclose(rounded, expected, rtol=1.0001e-9, atol=0)
    assert (np.signbit(rounded) == np.signbit(np.asarray(values))).all()  # -0.0 stays


def test_rounding_equals_the_text_on_random_bit_patterns():
    bits = np.random.default_rng(3).integers(0, 2**63, 200_000, dtype=np.int64)
    values = bits.view(np.float64)
    values = values[np.isfinite(values) & (np.abs(values) < 1e300)]
    rounded = round_significant(values)
    expected = np.asarray([_reference(v) for v in values.tolist()])
    assert (rounded == expected).mean() > 0.9999
    assert np.allclose(rounded, expected, rtol=1.0001e-9, atol=0)
    assert np.isnan(round_significant(np.array([np.nan]))).all()
    assert (round_significant(np.array([np.inf, -np.inf])) == [np.inf, -np.inf]).all()


@pytest.mark.parametrize("mode", ["study", "tasks"])
def test_read_csv_gives_the_rounded_columns_and_the_kept_values_exactly(mode):
    if mode == "study":
        scenario = small_scenario(policies=POLICIES, runs=2)
        result = run_block(scenario, [0, 1], RequestModel(scenario))[1]
    else:
        scenario = task_scenario(policies=POLICIES[:2])
        result = run_tasks(scenario, 0, RequestModel(scenario))
    columns = result.columns
    labels = columns["_labels"]
    keep = [c for c in columns if not c.startswith("_")]
    text, kept = LedgerFormatter().rows_and_read_back(columns, keep)
    frame = _read(columns, text)
    assert list(frame.columns) == header_line(columns).strip().split(",")
    assert b'"' not in text
    for name in keep:
        values = np.asarray(columns[name])
        got = frame[name]
        if name in labels:
            assert got.tolist() == [labels[name][i] for i in values]
            codes, names = kept[name]
            assert tuple(names) == tuple(labels[name]) and (codes == values).all()
        elif values.dtype == bool:
            assert got.dtype == bool and (got.to_numpy() == values).all()
        elif values.dtype.kind in "iu":
            assert got.dtype.kind == "i" and (got.to_numpy() == values).all()
        else:
            # a float column of whole numbers (tick) reads as integers, as "%.10g" did
            assert got.dtype.kind in "fi", name
            assert (got.to_numpy(dtype=float) == round_significant(values)).all(), name
            assert (got.to_numpy(dtype=float) == kept[name]).all(), name


def test_columns_reused_from_the_previous_run_only_when_their_bytes_are_identical():
    # a worker turns the columns every run shares (event, tick, z_...) into text once; a
    # column that changed in any way, even 0.0 to -0.0 or in place, is written anew
    scenario = small_scenario(policies=POLICIES, runs=2)
    first, second = run_block(scenario, [0, 1], RequestModel(scenario))
    worker = LedgerFormatter()
    for result in (first, second, first):
        assert worker.rows(result.columns) == LedgerFormatter().rows(result.columns)
    columns = dict(first.columns)
    columns["tick"] = np.asarray(columns["tick"], dtype=float).copy()
    worker.rows(columns)
    columns["tick"][0] = -0.0
    columns["tick"][-1] += 1.0  # changed in place, same array object
    text = worker.rows(columns)
    assert text == LedgerFormatter().rows(columns)
    assert text.splitlines()[0].split(",")[4] == "-0"
    relabelled = dict(first.columns, _labels=dict(first.columns["_labels"]))
    relabelled["_labels"]["policy"] = tuple(f"p{i}" for i in range(len(POLICIES)))
    assert worker.rows(relabelled) == LedgerFormatter().rows(relabelled)


def test_a_formatter_that_saw_other_runs_writes_what_a_fresh_one_writes():
    scenario = small_scenario(policies=POLICIES, runs=3)
    results = run_block(scenario, [0, 1, 2], RequestModel(scenario))
    worker = LedgerFormatter()
    texts = [worker.rows(r.columns) for r in results]
    assert texts == [LedgerFormatter().rows(r.columns) for r in results]
    assert len(set(texts)) == 3  # the runs differ: the reuse did not copy a run over


def test_an_empty_run_is_empty_text():
    columns = {"run": np.zeros(0, dtype=np.int64), "reward": np.zeros(0)}
    assert LedgerFormatter().rows(columns) == ""
