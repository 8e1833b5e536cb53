"""analysis.primary: the metric that answers a study's question ranks the summary, leads
the paired table and the report, and the report says why that one (regret by default
in study mode, tasks completed in task mode; tasks completed refused in study mode)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from mission.cli import main
from mission.config import load_scenario
from mission.study import run_study
from tests.conftest import small_scenario


def test_tasks_completed_is_refused_in_study_mode(tmp_path, capsys) -> None:
    path = tmp_path / "s.yaml"
    path.write_text(
        "name: s\nactors: {crew: 1, ground: 1}\npolicies: [random]\n"
        "analysis: {primary: tasks_completed}\n"
    )
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "analysis.primary: got 'tasks_completed' in study mode" in err
    assert "Traceback" not in err


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("primary") / "study"
    assert run_study(small_scenario(runs=4), out, jobs=1).ok
    return out


def test_study_mode_ranks_by_regret_and_says_why(study, capsys) -> None:
    assert main(["analyze", str(study), "--no-figures", "--no-report"]) == 0
    printed = " ".join(capsys.readouterr().out.split())
    assert "Policies ranked by final regret" in printed
    assert "analysis.primary: regret): the default in study mode" in printed
    summary = pd.read_csv(study / "summary.csv")
    expected = summary["final_cum_regret"].rank(method="min").astype(int)
    assert (summary["rank"] == expected).all()
    paired = pd.read_csv(study / "paired.csv")
    assert paired.groupby("policy", sort=False)["metric"].first().eq("final_cum_regret").all()


def test_reward_as_the_primary_metric_reranks_and_leads(study, tmp_path, capsys) -> None:
    import shutil

    import yaml

    folder = tmp_path / "by_reward"
    shutil.copytree(study, folder)
    resolved = folder / "scenario.resolved.yaml"
    doc = yaml.safe_load(resolved.read_text())
    doc["analysis"]["primary"] = "reward"  # the analysis follows the folder's scenario
    resolved.write_text(yaml.safe_dump(doc))
    assert main(["analyze", str(folder), "--no-figures", "--no-report", "--overwrite"]) == 0
    printed = " ".join(capsys.readouterr().out.split())
    assert "Policies ranked by total reward per run" in printed
    assert "the scenario's analysis.primary" in printed
    summary = pd.read_csv(folder / "summary.csv")
    runs = pd.read_csv(folder / "runs.csv")
    total = runs.groupby("policy")["total_reward"].mean()
    expected = summary["policy"].map(total).rank(method="min", ascending=False).astype(int)
    assert (summary["rank"] == expected).all()
    paired = pd.read_csv(folder / "paired.csv")
    assert paired.groupby("policy", sort=False)["metric"].first().eq("total_reward").all()


@pytest.mark.slow
def test_task_mode_leads_with_tasks_completed(tmp_path, capsys) -> None:
    out = tmp_path / "tasks"
    scenario = load_scenario(
        Path("scenarios/mars_traverse.yaml"),
        {"runs": 3, "clock.duration_days": 0.5, "output.trace_run": None},
    )
    assert run_study(scenario, out, jobs=1).ok
    assert main(["analyze", str(out), "--no-figures"]) == 0
    printed = " ".join(capsys.readouterr().out.split())
    assert "Policies ranked by tasks completed per run" in printed
    assert "the default in task mode, where the question is the work done" in printed
    assert "Crossover on cumulative regret:" in printed
    summary = pd.read_csv(out / "summary.csv")
    expected = summary["tasks_per_run"].rank(method="min", ascending=False).astype(int)
    assert (summary["rank"] == expected).all()
    paired = pd.read_csv(out / "paired.csv")
    assert paired.groupby("policy", sort=False)["metric"].first().eq("tasks_completed").all()
    runs = pd.read_csv(out / "runs.csv")
    one = paired[(paired.metric == "tasks_completed")].iloc[0]
    mine = runs[runs.policy == one.policy].set_index("run")["tasks_completed"]
    ref = runs[runs.policy == one.reference].set_index("run")["tasks_completed"]
    assert one.mean_diff == pytest.approx((mine - ref).mean())
    assert "Ranked by tasks completed per run" in (out / "report.html").read_text()


def test_a_folder_that_predates_the_field_keeps_its_ranking(study, tmp_path, capsys) -> None:
    import shutil

    import yaml

    folder = tmp_path / "old"
    shutil.copytree(study, folder)
    resolved = folder / "scenario.resolved.yaml"
    doc = yaml.safe_load(resolved.read_text())
    del doc["analysis"]["primary"]
    resolved.write_text(yaml.safe_dump(doc))
    assert main(["analyze", str(folder), "--no-figures", "--no-report"]) == 0
    printed = " ".join(capsys.readouterr().out.split())
    assert "predates analysis.primary, so it is ranked as it was written" in printed
    doc["analysis"]["primary"] = "speed"  # hand-edited: not a metric
    resolved.write_text(yaml.safe_dump(doc))
    assert main(["analyze", str(folder), "--no-figures", "--no-report"]) == 0
    printed = " ".join(capsys.readouterr().out.split())
    assert "analysis.primary 'speed' in the folder's scenario is not one of" in printed
