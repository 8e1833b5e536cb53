"""The study's primary metric (``analysis.primary``): the one that answers its question.

Regret, reward and tasks completed can rank the same policies differently (in task mode
a policy that sends requests to Earth earns less regret per event but finishes fewer
tasks), so a study says which one it is asked: the summary is ranked by it, the paired
table and the report lead with it, and the report says why that one.
"""

from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

from analysis.task_outcomes import completions_per_run
from ledger.contract import POLICY, RUN, TASKS_DONE


@dataclass(frozen=True)
class Metric:
    name: str  # analysis.primary's value
    column: str  # its per-run column (``StudyDigest.runs``, with tasks merged in)
    paired: str  # its metric name in paired.csv
    lower_is_better: bool
    words: str  # how the report names it


METRICS = {
    "regret": Metric("regret", "final_cum_regret", "final_cum_regret", True, "final regret"),
    "reward": Metric("reward", "reward_sum", "total_reward", False, "total reward per run"),
    "tasks_completed": Metric(
        "tasks_completed", TASKS_DONE, "tasks_completed", False, "tasks completed per run"
    ),
}


@dataclass(frozen=True)
class Primary:
    """The metric the report leads with, and why it is that one."""

    metric: Metric
    why: str

    @property
    def name(self) -> str:
        return self.metric.name


#: ``analysis.primary`` of a folder whose saved scenario predates the field: regret,
#: as the version that wrote it ranked (``mission.cli.analyze.analysis_settings``)
PREDATES = "predates"


def choose_primary(setting: str | None, task_mode: bool, has_tasks: bool) -> Primary:
    """``analysis.primary`` resolved for a study: the scenario's choice, else regret in
    study mode and tasks completed in task mode (regret where tasks.csv is missing);
    ``PREDATES``: regret, the ranking of the version that wrote the folder."""
    if setting == PREDATES:
        return Primary(
            METRICS["regret"],
            "the folder's scenario predates analysis.primary, so it is ranked as it was "
            "written (set analysis.primary in its scenario.resolved.yaml to choose)",
        )
    if setting is not None and setting not in METRICS:
        # a hand-edited scenario file (the analysis reads it without validating it)
        fallback = choose_primary(None, task_mode, has_tasks)
        return Primary(
            fallback.metric,
            f"analysis.primary {setting!r} in the folder's scenario is not one of "
            f"{', '.join(METRICS)}; {fallback.why}",
        )
    if setting == "tasks_completed" and not has_tasks:
        return Primary(
            METRICS["regret"],
            "analysis.primary is tasks_completed, but this folder has no checked tasks.csv; "
            "ranked by regret instead",
        )
    if setting is not None:
        return Primary(METRICS[setting], "the scenario's analysis.primary")
    if task_mode and has_tasks:
        return Primary(
            METRICS["tasks_completed"],
            "the default in task mode, where the question is the work done: regret, reward "
            "and tasks completed can rank policies differently (set analysis.primary)",
        )
    if task_mode:
        return Primary(
            METRICS["regret"],
            "the default in task mode is tasks completed, but this folder has no checked tasks.csv",
        )
    return Primary(METRICS["regret"], "the default in study mode, the study's own measure")


def with_tasks(runs: pd.DataFrame, completions: pd.DataFrame | None) -> pd.DataFrame:
    """The per-run table with each run's tasks completed (summed over robots), when known."""
    if completions is None:
        return runs
    done = completions_per_run(completions)[[POLICY, RUN, TASKS_DONE]]
    key = runs[[POLICY, RUN]].assign(**{POLICY: runs[POLICY].astype(str)})
    merged = key.merge(done, on=[POLICY, RUN], how="left", sort=False)
    return runs.assign(**{TASKS_DONE: merged[TASKS_DONE].to_numpy()})


def rank_by(summary: pd.DataFrame, runs: pd.DataFrame, primary: Primary) -> pd.DataFrame:
    """``summary`` with ``rank`` by the primary metric's mean over runs (1 = best; ties
    share the better rank)."""
    m = primary.metric
    means = runs.groupby(runs[POLICY].astype(str), sort=False)[m.column].mean()
    values = summary[POLICY].astype(str).map(means)
    ranked = values.rank(method="min", ascending=m.lower_is_better)
    return summary.assign(rank=ranked.astype("Int64"))
