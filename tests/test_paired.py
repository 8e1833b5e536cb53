"""Paired statistics, the two ANOVAs and task-mode outcomes, against answers worked
out by hand (analysis.paired, analysis.oneway, analysis.task_outcomes)."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from scipy import stats as sps

from analysis.oneway import anova_per_event, lag1_autocorrelation
from analysis.paired import (
    IDENTICAL,
    choose_reference,
    difference_stats,
    paired_table,
    per_run_differences,
    write_paired_figure,
)
from analysis.runs import per_run
from analysis.stats import crossover
from analysis.tables import analyze
from analysis.task_outcomes import per_run_outcomes, task_outcomes, with_task_outcomes

try:
    from analysis_fixtures import make_ledger, write_study
except ImportError:  # tests/ imported as a package
    from tests.analysis_fixtures import make_ledger, write_study


def runs_table(final: dict[str, list[float]], reward: dict[str, list[float]]) -> pd.DataFrame:
    rows = []
    for policy, values in final.items():
        for run, (f, r) in enumerate(zip(values, reward[policy], strict=True)):
            rows.append({"policy": policy, "run": run, "final_cum_regret": f, "reward_sum": r})
    frame = pd.DataFrame(rows)
    frame["policy"] = pd.Categorical(frame["policy"], categories=list(final))
    return frame


RUNS = runs_table(
    {"ref": [10.0, 20.0, 30.0, 40.0], "a": [11.0, 22.0, 33.0, 44.0], "b": [5.0, 25.0, 25.0, 35.0]},
    {"ref": [1.0, 1.0, 1.0, 1.0], "a": [2.0, 2.0, 2.0, 2.0], "b": [1.0, 1.0, 1.0, 1.0]},
)


def test_per_run_differences_are_policy_minus_reference_run_by_run():
    diff = per_run_differences(RUNS, "ref")
    assert list(diff["policy"]) == ["a"] * 4 + ["b"] * 4
    assert diff["final_cum_regret"].tolist() == [1, 2, 3, 4, -5, 5, -5, -5]
    assert diff["total_reward"].tolist() == [1, 1, 1, 1, 0, 0, 0, 0]


def test_only_runs_both_policies_have_are_paired():
    partial = RUNS[~((RUNS["policy"] == "a") & (RUNS["run"] == 3))]
    diff = per_run_differences(partial, "ref")
    assert diff.loc[diff["policy"] == "a", "run"].tolist() == [0, 1, 2]


def test_difference_stats_known_answer():
    # d = 1, 2, 3, 4: mean 2.5, sd sqrt(5/3), t(3) interval; Wilcoxon exact p = 2/2^4
    got = difference_stats(np.array([1.0, 2.0, 3.0, 4.0]))
    half = sps.t.ppf(0.975, 3) * math.sqrt(5 / 3) / 2
    assert got["mean_diff"] == pytest.approx(2.5)
    assert got["ci_low"] == pytest.approx(2.5 - half) and got["ci_high"] == pytest.approx(
        2.5 + half
    )
    assert got["share_lower"] == 0.0
    assert got["wilcoxon_p"] == pytest.approx(0.125)
    assert got["note"] == ""


def test_all_zero_differences_say_identical_not_nan():
    got = difference_stats(np.zeros(20))
    assert got["note"] == IDENTICAL and math.isnan(got["wilcoxon_p"])
    assert got["mean_diff"] == 0.0 and got["share_lower"] == 0.0


def test_paired_table_rows_and_identical_rewards():
    table = paired_table(RUNS, "ref")
    assert list(table.columns)[:3] == ["policy", "reference", "metric"]
    b_reward = table[(table["policy"] == "b") & (table["metric"] == "total_reward")].iloc[0]
    assert b_reward["note"] == IDENTICAL
    a_regret = table[(table["policy"] == "a") & (table["metric"] == "final_cum_regret")].iloc[0]
    assert a_regret["runs"] == 4 and a_regret["mean_diff"] == pytest.approx(2.5)
    b_regret = table[(table["policy"] == "b") & (table["metric"] == "final_cum_regret")].iloc[0]
    assert b_regret["share_lower"] == 0.75


def test_reference_is_the_scenarios_else_the_best_by_final_regret():
    assert choose_reference(RUNS, "a")[0] == "a"
    ref, why = choose_reference(RUNS, "informed_static")
    # means: ref 25, a 27.5, b 22.5
    assert ref == "b" and "'informed_static'" in why and "not in the study" in why


def test_pairing_removes_the_between_world_variation():
    """Fixed seed: two policies differ by 0.1 per run, worlds vary with sd 10. The
    paired CI excludes 0; an unpaired t interval of the same runs does not."""
    rng = np.random.default_rng(7)
    world = rng.normal(100, 10, 200)
    runs = runs_table(
        {"ref": list(world), "p": list(world + 0.1 + rng.normal(0, 0.05, 200))},
        {"ref": [0.0] * 200, "p": [0.0] * 200},
    )
    row = paired_table(runs, "ref").iloc[0]
    assert row["ci_low"] > 0 and row["wilcoxon_p"] < 1e-10
    unpaired = sps.ttest_ind(world + 0.1, world, equal_var=False).pvalue
    assert unpaired > 0.5


def test_anova_per_event_known_answer_and_its_unit():
    # two policies, three events: means 1, 2, 3 and 2, 3, 4 -> SSB 1.5, SSW 4, F(1, 4) = 1.5
    curves = pd.DataFrame(
        {
            "policy": ["x"] * 3 + ["y"] * 3,
            "event": [0, 1, 2] * 2,
            "regret_mean": [1.0, 2.0, 3.0, 2.0, 3.0, 4.0],
        }
    )
    res = anova_per_event(curves)
    assert (res.df_between, res.df_within, res.unit) == (1, 4, "event")
    assert res.f == pytest.approx(1.5) and res.eta_squared == pytest.approx(1.5 / 5.5)


def test_lag1_autocorrelation_known_answers():
    curves = pd.DataFrame(
        {"policy": ["x"] * 4 + ["y"] * 3, "event": [0, 1, 2, 3, 0, 1, 2]}
        | {"regret_mean": [1.0, 2.0, 3.0, 4.0, 5.0, 5.0, 5.0]}
    )
    r = lag1_autocorrelation(curves)
    assert r["x"] == pytest.approx(0.25) and math.isnan(r["y"])  # constant: undefined


def test_lag1_autocorrelation_of_an_ar1_series():
    rng = np.random.default_rng(3)
    x = np.zeros(20_000)
    for i in range(1, len(x)):
        x[i] = 0.8 * x[i - 1] + rng.normal()
    curves = pd.DataFrame({"policy": "p", "event": np.arange(len(x)), "regret_mean": x})
    assert lag1_autocorrelation(curves)["p"] == pytest.approx(0.8, abs=0.02)


@pytest.mark.slow
def test_analyze_reports_both_anovas_and_the_paired_table(tmp_path):
    ledger = make_ledger(runs=6, events=120, seed=2)
    report = analyze(write_study(tmp_path / "s", ledger))
    assert report.anova.unit == "run" and report.anova.df_within == 3 * 6 - 3
    assert report.anova_event.unit == "event" and report.anova_event.df_within == 3 * 120 - 3
    assert report.paired_reference == "informed_static"
    assert set(report.paired["policy"]) == {"random", "linucb_hybrid"}
    files = report.statistics_files()
    assert files["anova.csv"].splitlines()[0].startswith("unit,f,df_between")
    assert files["paired.csv"].count("\n") == 1 + 4
    assert not report.task_mode and "idle_hours" not in report.summary


def test_an_absent_reference_is_said_to_be_absent(tmp_path):
    ledger = make_ledger(runs=4, events=60, policies=("random", "linucb_hybrid"))
    report = analyze(write_study(tmp_path / "s", ledger))
    assert report.crossover.verdict() == "not computed"
    assert "informed_static" in report.crossover.reason and "absent" in report.crossover.reason
    # the paired table falls back to the best policy by final regret
    assert report.paired_reference == "linucb_hybrid"
    assert crossover(ledger, "linucb_hybrid", "random").verdict() != "not computed"


@pytest.mark.slow
def test_paired_figure_is_written(tmp_path):
    ledger = make_ledger(runs=5, events=50)
    paths = write_paired_figure(tmp_path, per_run(ledger), "informed_static")
    assert [p.name for p in paths] == ["paired_differences.png", "paired_differences.svg"]
    assert all(p.stat().st_size > 1000 for p in paths)


# --------------------------------------------------------------------------- task mode

TASK_ROWS = pd.DataFrame(
    {
        "policy": ["p", "p", "p", "q", "q"],
        "run": [0, 0, 1, 0, 1],
        "event": [0, 1, 0, 0, 0],
        "actor": pd.Categorical(["Hab-1", "Earth-1", "Earth-1", "Hab-1", "Hab-1"]),
        "regret": [1.0, 2.0, 3.0, 0.5, 0.5],
        "request_hours": [0.0, 1.0, 0.0, 0.0, 0.0],
        "end_hours": [0.5, 2.5, 1.0, 0.25, 0.25],
        "wait_hours": [0.0, 0.25, 0.0, 0.0, 0.0],
        "help_hours": [0.5, 0.5, 0.3, 0.25, 0.25],
        "delay_hours": [0.0, 0.75, 0.7, 0.0, 0.0],
    }
)


def test_task_outcomes_known_answers():
    # split in two chunks inside run 0 of p: sums must still add up
    runs = per_run_outcomes([TASK_ROWS.iloc[:1], TASK_ROWS.iloc[1:]], frozenset({"Earth-1"}))
    out = task_outcomes(runs, mission_hours=10.0).set_index("policy")
    # p: run 0 idle 0.5 + 1.5 = 2, run 1 idle 1 -> 1.5 per run; 2 of 3 requests to Earth
    assert out.loc["p", "idle_hours"] == pytest.approx(1.5)
    assert out.loc["p", "wait_hours"] == pytest.approx(0.125)
    assert out.loc["p", "delay_hours"] == pytest.approx((0.75 + 0.7) / 2)
    assert out.loc["p", "earth_share"] == pytest.approx(2 / 3)
    # regret per mission hour: runs 3/10 and 3/10
    assert out.loc["p", "regret_per_hour"] == pytest.approx(0.3)
    assert out.loc["q", "earth_share"] == 0.0 and out.loc["q", "idle_hours"] == 0.25


def test_unknown_actor_kinds_give_no_earth_share():
    runs = per_run_outcomes([TASK_ROWS], None)
    out = task_outcomes(runs, None, ground_known=False)
    assert out["earth_share"].isna().all() and out["regret_per_hour"].isna().all()


def test_task_columns_join_the_summary_after_the_studys():
    summary = pd.DataFrame({"policy": ["q", "p"], "rank": [1, 2]})
    runs = per_run_outcomes([TASK_ROWS], frozenset({"Earth-1"}))
    merged = with_task_outcomes(summary, task_outcomes(runs, 10.0))
    assert list(merged["policy"]) == ["q", "p"] and list(merged.columns)[:2] == ["policy", "rank"]
    assert "earth_share" in merged and with_task_outcomes(summary, None) is summary


@pytest.mark.slow
def test_a_task_mode_study_folder_reports_its_outcomes(tmp_path):
    ledger = make_ledger(runs=3, events=20, seed=4)
    n = len(ledger)
    rng = np.random.default_rng(0)
    ledger["request_hours"] = ledger["hours"]
    ledger["start_hours"] = ledger["hours"]
    ledger["wait_hours"] = 0.0
    ledger["help_hours"] = rng.uniform(0.1, 0.5, n)
    ledger["delay_hours"] = np.where(ledger["actor"].str.startswith("Earth"), 0.7, 0.0)
    ledger["end_hours"] = ledger["hours"] + ledger["help_hours"] + ledger["delay_hours"]
    folder = write_study(tmp_path / "t", ledger)
    (folder / "scenario.resolved.yaml").write_text(
        "name: t\nclock: {duration_days: 2.0, hours_per_day: 24.66}\n"
        "actors:\n- {name: Hab-1, kind: crew}\n- {name: EVA-1, kind: crew}\n"
        "- {name: Earth-1, kind: ground}\n- {name: Earth-2, kind: ground}\n"
    )
    report = analyze(folder)
    assert report.task_mode
    row = report.summary.set_index("policy").loc["random"]
    mine = ledger[ledger["policy"] == "random"]
    assert row["earth_share"] == pytest.approx(mine["actor"].str.startswith("Earth").mean())
    idle = (mine["end_hours"] - mine["request_hours"]).groupby(mine["run"]).sum().mean()
    assert row["idle_hours"] == pytest.approx(idle)
    regret = mine.groupby("run")["regret"].sum().mean() / (2 * 24.66)
    assert row["regret_per_hour"] == pytest.approx(regret)


# --------------------------------------------------------------------------- end to end


def _small(tmp_path: Path, name: str, days: float, runs: int) -> Path:
    data = yaml.safe_load((Path(__file__).parent.parent / "scenarios" / f"{name}.yaml").read_text())
    data["clock"]["duration_days"] = days
    data["runs"] = runs
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.slow
@pytest.mark.parametrize(("name", "days"), [("mars_sol", 0.5), ("mars_traverse", 1.0)])
def test_run_and_analyze_write_the_same_statistics_files(tmp_path, capsys, name, days):
    from mission.cli import main

    out = tmp_path / "out"
    assert main([str(_small(tmp_path, name, days, 3)), "--out", str(out), "--jobs", "1"]) == 0
    files = {f: (out / f).read_text() for f in ("paired.csv", "anova.csv", "summary.csv")}
    printed = capsys.readouterr().out
    assert "unit = run" in printed and "unit = event" in printed and "Paired" in printed
    assert main(["analyze", str(out), "--no-figures"]) == 0
    # the run's in-memory columns and analyze's read of the file give the same numbers
    for f, text in files.items():
        assert pd.read_csv(out / f).equals(pd.read_csv(io.StringIO(text))), f
    summary = pd.read_csv(out / "summary.csv")
    assert ("earth_share" in summary) == (name == "mars_traverse")
    if name == "mars_traverse":
        assert "Task mode" in capsys.readouterr().out
        assert summary["earth_share"].between(0, 1).all() and (summary["idle_hours"] > 0).all()


def test_no_analysis_submodule_shadows_a_public_name():
    """`from analysis import anova` must stay the function after every submodule is
    imported (a module named analysis/anova.py would replace it: issue #14)."""
    import importlib
    import pkgutil

    import analysis

    for info in pkgutil.iter_modules(analysis.__path__):
        importlib.import_module(f"analysis.{info.name}")
    for name in analysis.__all__:
        assert callable(getattr(analysis, name)), name
