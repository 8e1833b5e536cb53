"""Per-event statistics when runs end at different events (task mode): only the events
enough runs reached enter the crossover and the per-event ANOVA, the figure shows the
runs left, and the crossover is also given on mission time, where every run is seen."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from analysis.stats import (
    crossover,
    crossover_on_hours,
    hours_curves,
    min_runs_per_event,
    reached_curves,
)


@pytest.mark.parametrize(
    ("runs", "setting", "expected"),
    [
        (40, None, 20),
        (100, None, 50),
        (7, None, 5),
        (9, None, 5),
        (3, None, 3),
        (1, None, 1),
        (40, 30, 30),
        (40, 400, 40),
        (40, 1, 1),
    ],
)
def test_the_default_is_half_the_runs_and_at_least_five(runs, setting, expected) -> None:
    assert min_runs_per_event(runs, setting) == expected


def _curves(n_by_event: list[int], policy_means: dict[str, list[float]], se: float = 1.0):
    rows = []
    for policy, means in policy_means.items():
        for event, (n, mean) in enumerate(zip(n_by_event, means, strict=True)):
            rows.append(
                {
                    "policy": policy,
                    "event": event,
                    "n": n,
                    "cum_regret_mean": mean,
                    "cum_regret_se": se if n > 1 else math.nan,
                }
            )
    return pd.DataFrame(rows)


def test_the_crossover_is_judged_over_the_events_enough_runs_reached() -> None:
    # 40 runs; from event 6 on only 3, then 1 run remain. The learner is below the table
    # from event 2 through event 5 (all runs), and the tail of a few runs would refuse
    # it (one run: undefined errors) as the old verdict did
    n = [40, 40, 40, 40, 40, 40, 3, 1]
    curves = _curves(
        n, {"learner": [0, 1, 2, 3, 4, 5, 30, 40], "table": [0, 1, 20, 30, 40, 50, 60, 70]}
    )
    old = crossover(curves, "learner", "table", z=2.0, min_runs=1)
    assert old.event is None and "undefined (one run)" in old.reason
    new = crossover(curves, "learner", "table", z=2.0)
    assert new.event == 2
    assert "reached by at least 20 of 40 runs" in new.reason and "through event 5" in new.reason
    cut = reached_curves(curves)
    assert cut.cut and cut.min_runs == 20 and set(cut.curves["event"]) == set(range(6))


def test_study_mode_curves_are_never_cut() -> None:
    curves = _curves([8] * 5, {"a": [0, 1, 2, 3, 4]})
    reached = reached_curves(curves)
    assert not reached.cut and reached.note() == "" and reached.curves is curves


def test_hours_curves_see_every_run_at_every_bin_end() -> None:
    # two runs of one policy, bins of 2 h: run 0 has regret 1 in bin 0 and 3 in bin 2,
    # run 1 has 2 in bin 1 (its other bins had no request: cumulative regret carries on)
    bins = pd.DataFrame(
        {
            "policy": ["p", "p", "p"],
            "run": [0, 0, 1],
            "bin": [0, 2, 1],
            "n": [1, 1, 1],
            "regret": [1.0, 3.0, 2.0],
        }
    )
    curves = hours_curves(bins, 2.0)
    np.testing.assert_allclose(curves["cum_regret_mean"], [0.5, 1.5, 3.0])
    np.testing.assert_allclose(curves["hours_mean"], [2.0, 4.0, 6.0])
    assert (curves["n"] == 2).all()
    # run 0: 1, 1, 4; run 1: 0, 2, 2 -> sample sd / sqrt(2)
    expected = np.std([[1, 0], [1, 2], [4, 2]], axis=1, ddof=1) / math.sqrt(2)
    np.testing.assert_allclose(curves["cum_regret_se"], expected)


def test_the_crossover_on_mission_time_says_the_hour() -> None:
    rng = np.random.default_rng(4)
    rows = []
    for run in range(10):
        for b in range(6):
            # the learner's regret per bin falls to 0 after bin 1; the table's stays 5
            rows.append(
                {
                    "policy": "learner",
                    "run": run,
                    "bin": b,
                    "n": 3,
                    "regret": (10.0 if b < 2 else 0.0) + rng.normal(0, 0.1),
                }
            )
            rows.append(
                {
                    "policy": "table",
                    "run": run,
                    "bin": b,
                    "n": 3,
                    "regret": 5.0 + rng.normal(0, 0.1),
                }
            )
    result = crossover_on_hours(pd.DataFrame(rows), 4.0, "learner", "table", z=5.0)
    # cumulative: learner 10, 20, 20, 20, 20, 20; table 5, 10, 15, 20, 25, 30: below
    # from bin 4, which ends at hour 20
    assert result.unit == "hours" and result.hours == 20.0 and result.verdict() == "hour 20"
    assert "from hour 20 through the last hour (24)" in result.reason


@pytest.mark.slow
def test_a_task_mode_study_reports_both_crossovers_and_draws_the_runs_left(tmp_path, capsys):
    from pathlib import Path

    from mission.cli import main

    out = tmp_path / "trav"
    code = main(["scenarios/mars_traverse.yaml", "--runs", "8", "--out", str(out), "--jobs", "1"])
    assert code == 0
    printed = " ".join(capsys.readouterr().out.split())
    assert "Crossover on mission time:" in printed
    runs = pd.read_csv(out / "runs.csv")
    assert runs["events"].nunique() > 1  # the runs end at different events
    # so the last events are reached by fewer than 5 of the 8 runs and are left out
    assert "(compared over the events reached by at least 5 of 8 runs" in printed
    assert "On mission time (every run seen" in (out / "report.html").read_text()
    svg = Path(out / "figures" / "cumulative_regret.svg").read_text()
    assert "runs reaching" in svg and "the statistics stop here" in svg
