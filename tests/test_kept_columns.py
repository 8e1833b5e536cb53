"""Columns a study hands back in memory equal those read from the ledger it wrote.

The command line analyses a study that just finished from these columns instead
of parsing its ledger; every number and figure must be the same either way.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import yaml

from analysis.digest import DIGEST_COLUMNS as DIGEST
from ledger.read import FIGURE_COLUMNS, frame_from_columns, read_ledger
from mission import run_frames, study
from mission.cli import main
from mission.study import run_study
from tests.conftest import small_scenario
from tests.test_tasks import task_scenario

POLICIES = [
    {"name": "random"},
    {"name": "informed_static"},
    {"name": "linucb_hybrid"},
    {"name": "klempucb"},
]


@pytest.mark.parametrize("jobs", [1, 2])
def test_kept_columns_equal_the_ledger_read_back(tmp_path, jobs):
    scenario = small_scenario(policies=POLICIES, runs=5)
    report = run_study(scenario, tmp_path, jobs=jobs, keep=FIGURE_COLUMNS)
    kept = report.take_kept()
    assert kept is not None
    from_memory = frame_from_columns(kept)
    from_disk = read_ledger(tmp_path, FIGURE_COLUMNS)
    # exact: floats are the values parsed from the ledger's 10-digit text, not the
    # simulator's full-precision ones, and categories keep the ledger's order
    pd.testing.assert_frame_equal(from_memory, from_disk, check_exact=True)
    assert (from_memory["regret"] >= 0).all()


def test_kept_columns_of_task_mode_equal_the_ledger(tmp_path):
    scenario = task_scenario(policies=POLICIES[:2], runs=2)
    report = run_study(scenario, tmp_path, jobs=1, keep=FIGURE_COLUMNS)
    from_memory = frame_from_columns(report.take_kept())
    pd.testing.assert_frame_equal(
        from_memory, read_ledger(tmp_path, FIGURE_COLUMNS), check_exact=True
    )


def test_nothing_is_kept_past_the_memory_cap(tmp_path, monkeypatch):
    monkeypatch.setattr(study.runner, "KEEP_BYTES", 1000)
    report = run_study(small_scenario(runs=2), tmp_path, jobs=1, keep=FIGURE_COLUMNS)
    assert report.take_kept() is None  # the analysis then reads the ledger


def test_resumed_runs_are_not_kept(tmp_path):
    scenario = small_scenario(runs=3)
    run_study(scenario, tmp_path, jobs=1)
    report = run_study(scenario, tmp_path, jobs=1, resume=True, keep=FIGURE_COLUMNS)
    assert report.take_kept() is None


@pytest.mark.slow
def test_run_and_analyze_write_identical_summary_and_figures(tmp_path, capsys):
    scenario = {
        "name": "kept",
        "actors": {"crew": 2, "ground": 2},
        "clock": {"duration_days": 0.3},
        "policies": POLICIES,
        "runs": 4,
        "seed": 3,
    }
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(scenario))
    out = tmp_path / "out"
    assert main([str(path), "--out", str(out), "--jobs", "2"]) == 0
    printed_by_run = capsys.readouterr().out
    written = {p.name: p.read_bytes() for p in [out / "summary.csv", *(out / "figures").iterdir()]}
    assert len(written) > 4
    assert main(["analyze", str(out)]) == 0
    printed_by_analyze = capsys.readouterr().out
    again = {p.name: p.read_bytes() for p in [out / "summary.csv", *(out / "figures").iterdir()]}
    assert again == written
    # the same tables, but for the run's own first line ("N run(s) in ...")
    assert printed_by_run.split("\n", 1)[1] == printed_by_analyze


def test_labels_that_look_missing_are_read_as_names(tmp_path):
    # A scenario may no longer name an actor "NA" or "null" (mission.config.check_name),
    # but a ledger written before that rule, or by hand, still holds such names:
    # pandas reads them as missing unless told otherwise.
    scenario = small_scenario(
        actors=[
            {"name": "Hab-A", "kind": "crew"},
            {"name": "Hab-B", "kind": "crew"},
            {"name": "Earth-1", "kind": "ground"},
        ],
        runs=2,
    )
    run_study(scenario, tmp_path, jobs=1)
    path = tmp_path / "ledger.csv"
    text = path.read_text()
    path.write_text(text.replace(",Hab-A,", ",NA,").replace(",Hab-B,", ",null,"))
    from_disk = read_ledger(tmp_path, FIGURE_COLUMNS)
    assert set(from_disk["actor"].cat.categories) <= {"NA", "null", "Earth-1"}
    assert {"NA", "null"} <= set(from_disk["actor"])
    assert from_disk["actor"].notna().all()


def _run_columns(run: int, rows: int) -> dict:
    return {
        "run": np.full(rows, run, dtype=np.uint8 if run < 256 else np.uint16),
        "regret": np.arange(rows, dtype=np.float64) + run,
        "actor": (np.arange(rows, dtype=np.int8) % 2, ("Hab-1", "Earth-1")),
    }


def test_column_store_puts_runs_in_order_whatever_their_arrival():
    store = run_frames.ColumnStore(budget=10**6, rows_hint=2)  # a small hint: it must grow
    arrival = [3, 0, 257, 2, 1] + list(range(4, 257)) + [258]
    rows = {r: 1 + r % 3 for r in arrival}
    for r in arrival:
        store.add(r, _run_columns(r, rows[r]))
    out = store.columns(259)
    expected = [np.full(rows[r], r) for r in range(259)]
    # run 257 arrived as uint16 after uint8 runs: the column widened, values intact
    assert np.array_equal(out["run"], np.concatenate(expected))
    assert np.array_equal(
        out["regret"], np.concatenate([np.arange(rows[r]) + r for r in range(259)])
    )
    codes, labels = out["actor"]
    assert labels == ("Hab-1", "Earth-1") and len(codes) == len(out["run"])


def test_column_store_gives_nothing_when_a_run_is_missing_or_labels_disagree():
    store = run_frames.ColumnStore(budget=10**6)
    store.add(0, _run_columns(0, 3))
    assert store.columns(2) is None
    store = run_frames.ColumnStore(budget=10**6)
    store.add(0, _run_columns(0, 3))
    other = _run_columns(1, 3)
    other["actor"] = (other["actor"][0], ("Hab-1", "Hab-2"))
    store.add(1, other)
    assert store.columns(2) is None


def test_column_store_gives_up_past_its_budget():
    store = run_frames.ColumnStore(budget=200)
    store.add(0, _run_columns(0, 5))
    assert store.nbytes <= 200
    store.add(1, _run_columns(1, 50))
    assert store.columns(2) is None and store.nbytes == 0


@pytest.mark.slow
def test_a_ledger_joined_in_the_background_is_the_same_file(tmp_path):
    scenario = small_scenario(policies=POLICIES, runs=4)
    run_study(scenario, tmp_path / "now", jobs=2)
    report = run_study(scenario, tmp_path / "later", jobs=2, background=True, keep=DIGEST)
    assert report.take_kept() is not None  # usable before the ledger exists
    report.wait()
    assert (tmp_path / "later" / "ledger.csv").read_bytes() == (
        tmp_path / "now" / "ledger.csv"
    ).read_bytes()
    assert not (tmp_path / "later" / ".parts").exists()


def test_an_error_joining_in_the_background_reaches_check(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr("mission.study.report.concatenate", broken)
    report = run_study(small_scenario(runs=2), tmp_path, jobs=1, background=True)
    report.wait()  # a disk error is the study's outcome, not an exception of the join
    with pytest.raises(
        study.StudyIncomplete, match=r"ledger.csv could not be written \(disk full\)"
    ):
        report.check()
    assert not (tmp_path / "ledger.csv").exists()
    assert len(list((tmp_path / ".parts").glob("run-*.csv"))) == 2  # kept for --resume
