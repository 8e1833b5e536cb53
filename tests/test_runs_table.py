"""runs.csv: one row per policy and run, written by run and analyze, its values the
ledger's own (final regret, total reward, events; in task mode the robots' hours, the
share sent to Earth and, from tasks.csv, the work completed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ledger.contract import (
    RUNS_COLUMNS,
    RUNS_COMPLETION_COLUMNS,
    RUNS_FILE,
    RUNS_TASK_COLUMNS,
)
from mission.cli import main
from mission.config import load_scenario
from mission.study import run_study
from tests.conftest import small_scenario


def test_a_study_writes_one_row_per_policy_and_run_with_the_ledgers_values(tmp_path) -> None:
    out = tmp_path / "study"
    scenario = small_scenario(runs=3)
    assert run_study(scenario, out, jobs=1).ok
    assert main(["analyze", str(out), "--no-figures", "--no-report"]) == 0
    table = pd.read_csv(out / RUNS_FILE)
    assert list(table.columns) == list(RUNS_COLUMNS)  # no task-mode column in study mode
    ledger = pd.read_csv(out / "ledger.csv")
    labels = [p.display for p in scenario.policies]
    assert list(table["policy"].unique()) == labels  # the study's order, then runs
    assert len(table) == len(labels) * scenario.runs
    by = ledger.groupby(["policy", "run"], sort=False)
    expected = pd.DataFrame(
        {
            "events": by.size(),
            "final_regret": by["cum_regret"].last(),
            "total_reward": by["reward"].sum(),
        }
    )
    got = table.set_index(["policy", "run"])
    for column in expected:
        np.testing.assert_allclose(got[column], expected.loc[got.index, column], rtol=1e-12)
    np.testing.assert_allclose(got["regret_per_event"], got["final_regret"] / got["events"])
    np.testing.assert_allclose(got["reward_per_event"], got["total_reward"] / got["events"])


@pytest.mark.slow
def test_a_task_mode_study_adds_hours_earth_share_and_work_completed(tmp_path) -> None:
    out = tmp_path / "tasks"
    scenario = load_scenario(
        Path("scenarios/mars_traverse.yaml"),
        {"runs": 2, "clock.duration_days": 0.5, "output.trace_run": None},
    )
    assert run_study(scenario, out, jobs=1).ok
    assert main(["analyze", str(out), "--no-figures", "--no-report"]) == 0
    table = pd.read_csv(out / RUNS_FILE).set_index(["policy", "run"])
    assert list(table.columns) == [*RUNS_COLUMNS[2:], *RUNS_TASK_COLUMNS, *RUNS_COMPLETION_COLUMNS]
    ledger = pd.read_csv(out / "ledger.csv")
    ground = {a.name for a in scenario.actors if a.kind == "ground"}
    by = ledger.groupby(["policy", "run"])
    earth = by["actor"].agg(lambda a: a.isin(ground).mean())
    idle = by.apply(lambda g: (g["end_hours"] - g["request_hours"]).sum(), include_groups=False)
    np.testing.assert_allclose(table["earth_share"], earth.loc[table.index], rtol=1e-12)
    np.testing.assert_allclose(table["idle_hours"], idle.loc[table.index], rtol=1e-9)
    np.testing.assert_allclose(table["wait_hours"], by["wait_hours"].sum().loc[table.index])
    hours = scenario.clock.duration_days * scenario.clock.hours_per_day
    np.testing.assert_allclose(table["regret_per_hour"], table["final_regret"] / hours)
    done = pd.read_csv(out / "tasks.csv").groupby(["policy", "run"]).sum(numeric_only=True)
    for mine, theirs in zip(
        RUNS_COMPLETION_COLUMNS, ("subtasks_done", "tasks_done", "goals_done"), strict=True
    ):
        assert (table[mine] == done.loc[table.index, theirs]).all()
