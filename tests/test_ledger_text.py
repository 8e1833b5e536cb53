"""The ledger's CSV text: the fast formatter writes what pandas would write."""

from __future__ import annotations

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from mission import ledger
from mission.engine.lockstep import run_block
from mission.engine.model import RequestModel
from mission.engine.tasks import run_tasks
from tests.conftest import small_scenario
from tests.test_tasks import task_scenario

POLICIES = [{"name": "random"}, {"name": "informed_static"}, {"name": "klempucb"}]


def test_study_rows_equal_pandas_to_csv():
    scenario = small_scenario(policies=POLICIES, runs=2)
    for result in run_block(scenario, [0, 1], RequestModel(scenario)):
        assert ledger.LedgerFormatter().rows(result.columns) == ledger.to_csv_text(
            result.columns, header=False
        )


def test_task_mode_rows_equal_pandas_to_csv():
    scenario = task_scenario(policies=POLICIES[:2])
    result = run_tasks(scenario, 0, RequestModel(scenario))
    assert ledger.LedgerFormatter().rows(result.columns) == ledger.to_csv_text(
        result.columns, header=False
    )


finite = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@example([-0.0, 0.0, 1e-300, -1e300, 0.1 + 0.2], [0, -1, 2**62])  # "-0" is not "0"
@given(
    st.lists(finite, min_size=1, max_size=40),
    st.lists(st.integers(-(2**62), 2**62), min_size=1, max_size=40),
)
def test_any_finite_floats_and_integers_equal_pandas(floats, ints):
    n = min(len(floats), len(ints))
    columns = {
        "run": np.asarray(ints[:n], dtype=np.int64),
        "reward": np.asarray(floats[:n], dtype=np.float64),
        "asleep": np.arange(n) % 2 == 0,
        "actor": np.arange(n) % 2,
        "_labels": {"actor": ("Hab-1", "Earth-1")},
    }
    assert ledger.LedgerFormatter().rows(columns) == ledger.to_csv_text(columns, header=False)


def test_columns_reused_from_the_previous_run_only_when_their_bytes_are_identical():
    # a worker formats the columns every run shares (event, tick, z_...) once; a
    # column that changed in any way, even 0.0 to -0.0 or in place, is formatted anew
    scenario = small_scenario(policies=POLICIES, runs=2)
    formatter = ledger.LedgerFormatter()
    first, second = run_block(scenario, [0, 1], RequestModel(scenario))
    for result in (first, second, first):
        assert formatter.rows(result.columns) == ledger.to_csv_text(result.columns, header=False)
    columns = dict(first.columns)
    columns["tick"] = np.asarray(columns["tick"], dtype=float).copy()
    formatter.rows(columns)
    columns["tick"][0] = -0.0  # was 0.0: equal, but written "-0"
    columns["tick"][-1] += 1.0  # changed in place, same array object
    assert formatter.rows(columns) == ledger.to_csv_text(columns, header=False)
    relabelled = dict(first.columns, _labels=dict(first.columns["_labels"]))
    relabelled["_labels"]["policy"] = tuple(f"p{i}" for i in range(len(POLICIES)))
    assert formatter.rows(relabelled) == ledger.to_csv_text(relabelled, header=False)


def test_a_formatter_that_saw_other_runs_writes_what_a_fresh_one_writes():
    scenario = small_scenario(policies=POLICIES, runs=3)
    results = run_block(scenario, [0, 1, 2], RequestModel(scenario))
    worker = ledger.LedgerFormatter()
    texts = [worker.rows(r.columns) for r in results]
    assert texts == [ledger.LedgerFormatter().rows(r.columns) for r in results]
    assert len(set(texts)) == 3  # the runs differ: the reuse did not copy a run over
