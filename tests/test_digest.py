"""A ledger read a group of runs at a time gives the statistics of the whole ledger."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analysis import digest as digest_module
from analysis.digest import DIGEST_COLUMNS, digest_frame, read_digest
from analysis.stats import per_run, regret_curves
from ledger.read import read_ledger

try:
    from analysis_fixtures import make_ledger, write_study
except ImportError:  # tests/ imported as a package
    from tests.analysis_fixtures import make_ledger, write_study


@pytest.fixture
def study(tmp_path):
    ledger = make_ledger(runs=9, events=40)
    ledger.loc[ledger["run"] == 4, "regret"] *= 3.0  # groups that differ
    return write_study(tmp_path / "study", ledger)


@pytest.mark.parametrize("group_rows, chunk_rows", [(10**9, 10**9), (400, 333), (1, 97)])
@pytest.mark.slow
def test_groups_of_runs_give_the_whole_ledgers_statistics(
    study, monkeypatch, group_rows, chunk_rows
):
    # chunks of 333 or 97 rows cut runs in two; groups of 400 rows hold a few runs,
    # groups of 1 row hold one run each
    monkeypatch.setattr(digest_module, "GROUP_ROWS", group_rows)
    monkeypatch.setattr(digest_module, "_CHUNK_ROWS", chunk_rows)
    whole = read_ledger(study, DIGEST_COLUMNS)
    from_file = read_digest(study)
    from_memory = digest_frame(whole)
    # the file and the frame are cut into the same groups: identical to the last bit
    for name in ("runs", "curves", "first_run", "bins", "actors", "actor_runs"):
        pd.testing.assert_frame_equal(
            getattr(from_file, name), getattr(from_memory, name), check_exact=True
        )
    # one group: per_run and regret_curves of the whole ledger, exactly; several: the
    # same up to rounding (pandas' grouped sums are not always added in row order,
    # and curves combine moments)
    one_group = group_rows > len(whole)
    exact = {"check_exact": True} if one_group else {"check_exact": False, "rtol": 1e-12}
    pd.testing.assert_frame_equal(from_file.runs, per_run(whole), **exact)
    pd.testing.assert_frame_equal(from_file.curves, regret_curves(whole), **exact)
    first = whole[whole["run"] == whole["run"].iloc[0]].reset_index(drop=True)
    pd.testing.assert_frame_equal(from_file.first_run, first, check_exact=True)


def test_combined_standard_errors_match_a_direct_computation(monkeypatch, tmp_path):
    # known answer: per event, the runs' cum_regret values are 0, 1, ..., R-1 shifted
    runs, events = 7, 5
    ledger = make_ledger(runs=runs, events=events, policies=("random",))
    ledger["cum_regret"] = ledger["run"] + ledger["event"] * 10.0
    folder = write_study(tmp_path / "known", ledger)
    monkeypatch.setattr(digest_module, "GROUP_ROWS", 2 * events)  # two runs per group
    curves = read_digest(folder).curves
    values = np.arange(runs, dtype=float)
    assert np.allclose(curves["cum_regret_mean"], values.mean() + 10.0 * np.arange(events))
    assert np.allclose(curves["cum_regret_se"], values.std(ddof=1) / np.sqrt(runs))
    assert (curves["n"] == runs).all()


@pytest.mark.parametrize("group_rows", [10**9, 80])
def test_time_bins_sum_to_the_ledgers_totals(study, monkeypatch, group_rows):
    # whatever the groups, the per-(policy, run, bin) sums add up to the per-run sums,
    # and the actor counts to the number of requests of each policy
    monkeypatch.setattr(digest_module, "GROUP_ROWS", group_rows)
    whole = read_ledger(study, DIGEST_COLUMNS)
    d = read_digest(study)
    # 40 events of 5 minutes: 3.25 h, so bins of 0.25 h (at most 40 bins)
    assert d.bin_hours == 0.25
    by_run = d.bins.groupby(["policy", "run"], observed=True)[["n", "reward", "cost"]].sum()
    direct = whole.groupby(["policy", "run"], observed=True).agg(
        n=("event", "size"), reward=("reward", "sum"), cost=("cost", "sum")
    )
    pd.testing.assert_frame_equal(by_run, direct, check_exact=False, rtol=1e-12, check_dtype=False)
    # bin of a row: floor(hours / width); hours = event * 5 / 60, so event 3 is in bin 0
    first = d.bins[(d.bins["run"] == 0) & (d.bins["policy"] == "random")]
    assert first["n"].iloc[0] == 3 and first["bin"].iloc[0] == 0
    counts = d.actors.groupby("policy", observed=True)["n"].sum()
    assert (counts == len(whole) // 3).all()
    assert d.tasks is None  # a study-mode ledger has no task columns


def test_task_mode_sums(tmp_path):
    ledger = make_ledger(runs=3, events=10, policies=("random", "informed_static"))
    ledger["request_hours"] = ledger["hours"] - 0.5
    ledger["start_hours"] = ledger["hours"]
    ledger["wait_hours"] = 0.5
    ledger["help_hours"] = 0.25
    ledger["delay_hours"] = 0.0
    ledger["end_hours"] = ledger["hours"] + 0.25
    for column in ("policy", "actor", "location", "subtask", "robot", "oracle_actor"):
        ledger[column] = ledger[column].astype("category")
    d = digest_frame(ledger)
    # idle = end - request = 0.75 h per request, 10 requests per run
    assert np.allclose(d.tasks["idle_hours"], 7.5)
    assert (d.tasks["events"] == 10).all()
    assert np.allclose(d.tasks["wait_hours"], 5.0)


def test_bin_width_is_a_round_number_of_hours():
    assert digest_module.bin_width(168.0) == 6.0  # 7 days: 28 bins
    assert digest_module.bin_width(172.6) == 6.0
    assert digest_module.bin_width(10.0) == 0.25
    assert digest_module.bin_width(24 * 400) == 256.0


def test_the_final_cum_regret_is_that_of_the_first_row_of_the_largest_event():
    """Whatever the rows' order; a repeated last event counts by its first row."""
    ledger = make_ledger(runs=5, events=30)
    last = ledger.groupby(["policy", "run"], observed=True)["event"].idxmax().to_numpy()
    again = ledger.loc[last].assign(cum_regret=-1.0)  # the same events, later or earlier
    ledger = pd.concat([ledger, again], ignore_index=True)
    ledger = ledger.sample(frac=1.0, random_state=8).reset_index(drop=True)
    table = per_run(ledger)
    assert 0 < (table["final_cum_regret"] == -1.0).sum() < len(table)  # both orders met
    for row in table.itertuples():
        rows = ledger[(ledger["policy"] == row.policy) & (ledger["run"] == row.run)]
        top = rows[rows["event"] == rows["event"].max()]
        assert row.final_cum_regret == top["cum_regret"].iloc[0]
