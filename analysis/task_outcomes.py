"""Task-mode outcomes beyond regret: robots' idle time, who is asked, per-hour regret.

In task mode (``failures.mode: tasks``) each policy has its own world: a policy that
keeps robots waiting sees fewer requests, so final cumulative regret compares
different horizons. Regret per event and per mission hour put policies on the same
footing; idle, wait, help and light-time hours per run and the share of requests
sent to Earth (ground controllers) say what the choices cost the robots.

Everything comes from the ledger's task-mode columns (docs/ledger.md), read a chunk
at a time; the actors' kinds and the mission's length come from the folder's
``scenario.resolved.yaml`` (read as plain YAML, not validated). The work each policy
got done (subtasks, tasks, goals completed) comes from the folder's ``tasks.csv``,
checked before use: a folder without it (an older study) or with a damaged one still
analyses, saying why the completions are not reported.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from analysis.runs import t_interval
from ledger.contract import (
    ACTOR,
    COMPLETION_COLUMNS,
    COMPLETIONS_FILE,
    DELAY_HOURS,
    END_HOURS,
    EVENT,
    GOALS_DONE,
    HELP_HOURS,
    POLICY,
    REGRET,
    REQUEST_HOURS,
    RESOLVED_SCENARIO_FILE,
    ROBOT,
    RUN,
    SUBTASKS_DONE,
    TASK_COLUMNS,
    TASKS_DONE,
    WAIT_HOURS,
    is_parquet,
)
from ledger.read import ledger_file, read_ledger_chunks

#: the columns task outcomes read
OUTCOME_COLUMNS = (RUN, POLICY, EVENT, ACTOR, REGRET, REQUEST_HOURS, END_HOURS) + (
    WAIT_HOURS,
    HELP_HOURS,
    DELAY_HOURS,
)
#: what task mode adds to summary.csv, after the study's columns
TASK_SUMMARY_COLUMNS = (
    "regret_per_hour",
    "idle_hours",
    "wait_hours",
    "help_hours",
    "delay_hours",
    "earth_share",
)
#: what tasks.csv adds to a task-mode summary.csv, after TASK_SUMMARY_COLUMNS: per
#: run (summed over robots), the mean over runs and, for tasks and goals, its t interval
COMPLETION_SUMMARY_COLUMNS = (
    "subtasks_per_run",
    "tasks_per_run",
    "tasks_ci_low",
    "tasks_ci_high",
    "goals_per_run",
    "goals_ci_low",
    "goals_ci_high",
)
#: why a task-mode folder's summary has no completions: it has no tasks.csv
NOT_RECORDED = (
    f"{COMPLETIONS_FILE} is absent (a study from before mission-sim recorded them): "
    "tasks and goals completed are not recorded"
)
#: the caption of every task-mode table
HORIZON_NOTE = (
    "task mode: each policy has its own world and its own number of events, so final "
    "regret compares different horizons; compare regret per event and per mission hour"
)


def is_task_ledger(path: str | Path) -> bool:
    """Whether the ledger in ``path`` (a folder or file) has the task-mode columns."""
    if is_parquet(ledger_file(path)):
        from ledger import parquet

        header = parquet.read_schema(ledger_file(path)).names
        return all(c in header for c in TASK_COLUMNS)
    with open(ledger_file(path), "rb") as handle:
        first = handle.readline()
    if first[:2] == b"\x1f\x8b":  # gzip: read the header through pandas
        header = list(pd.read_csv(ledger_file(path), nrows=0).columns)
    else:
        header = first.decode("utf-8", "replace").strip().split(",")
    return all(c in header for c in TASK_COLUMNS)


def scenario_facts(folder: str | Path) -> tuple[frozenset[str] | None, float | None]:
    """(names of the ground actors, mission length in hours) from the resolved scenario;
    None for what it does not say (no file, a hand-edited one)."""
    try:
        doc = yaml.safe_load((Path(folder) / RESOLVED_SCENARIO_FILE).read_text()) or {}
    except (OSError, yaml.YAMLError):
        return None, None
    if not isinstance(doc, dict):
        return None, None
    ground = None
    actors = doc.get("actors")
    if isinstance(actors, list):
        ground = frozenset(
            str(a.get("name")) for a in actors if isinstance(a, dict) and a.get("kind") == "ground"
        )
    hours = None
    clock = doc.get("clock")
    if isinstance(clock, dict):
        try:
            if clock.get("duration_hours") is not None:
                hours = float(clock["duration_hours"])
            else:
                hours = float(clock["duration_days"]) * float(clock.get("hours_per_day", 24.0))
        except (KeyError, TypeError, ValueError):
            hours = None
    return ground, hours


def per_run_outcomes(chunks: Iterable[pd.DataFrame], ground: frozenset[str] | None) -> pd.DataFrame:
    """Per (policy, run): events, regret_sum, idle/wait/help/delay hours, ground requests."""
    parts = []
    for chunk in chunks:
        frame = pd.DataFrame(
            {
                POLICY: chunk[POLICY].astype(str),
                RUN: chunk[RUN],
                "events": 1,
                "regret_sum": chunk[REGRET],
                "idle_hours": chunk[END_HOURS] - chunk[REQUEST_HOURS],
                "wait_hours": chunk[WAIT_HOURS],
                "help_hours": chunk[HELP_HOURS],
                "delay_hours": chunk[DELAY_HOURS],
                "ground": chunk[ACTOR].astype(str).isin(ground or ()),
            }
        )
        parts.append(frame.groupby([POLICY, RUN], sort=False).sum())
    if not parts:
        raise ValueError("the ledger has no rows")
    # a run cut by a chunk boundary is in two parts: sums add up
    return pd.concat(parts).groupby(level=[0, 1], sort=False).sum().reset_index()


def task_outcomes(
    runs: pd.DataFrame, mission_hours: float | None, ground_known: bool = True
) -> pd.DataFrame:
    """One row per policy (in ``runs``' order): TASK_SUMMARY_COLUMNS.

    regret_per_hour: mean over runs of the run's regret over the mission's hours;
    idle_hours (request to resumption: wait + help + light-time), wait_hours,
    help_hours, delay_hours: mean over runs of the run's total; earth_share: pooled
    share of requests given to ground controllers (NaN when kinds are unknown).
    """
    rows = []
    for policy, group in runs.groupby(POLICY, sort=False):
        events = float(group["events"].sum())
        rows.append(
            {
                POLICY: str(policy),
                "regret_per_hour": float((group["regret_sum"] / mission_hours).mean())
                if mission_hours
                else math.nan,
                **{c: float(group[c].mean()) for c in TASK_SUMMARY_COLUMNS[1:5]},
                "earth_share": float(group["ground"].sum() / events)
                if ground_known and events
                else math.nan,
            }
        )
    return pd.DataFrame(rows, columns=[POLICY, *TASK_SUMMARY_COLUMNS])


@dataclass(frozen=True)
class TaskRuns:
    """A task-mode ledger's ``per_run_outcomes`` and the scenario facts they are read with."""

    runs: pd.DataFrame
    mission_hours: float | None
    ground_known: bool

    def outcomes(self) -> pd.DataFrame:
        """``task_outcomes`` of these runs: one row per policy."""
        return task_outcomes(self.runs, self.mission_hours, self.ground_known)


def read_task_runs(folder: str | Path) -> TaskRuns | None:
    """The per-run task outcomes of a study folder's ledger; None when it is not a
    task-mode ledger."""
    folder = Path(folder)
    if not is_task_ledger(folder):
        return None
    ground, hours = scenario_facts(folder if folder.is_dir() else folder.parent)
    runs = per_run_outcomes(read_ledger_chunks(folder, OUTCOME_COLUMNS), ground)
    return TaskRuns(runs, hours, ground is not None)


def read_task_outcomes(folder: str | Path) -> pd.DataFrame | None:
    """``task_outcomes`` of a study folder's ledger; None when it is not a task-mode ledger."""
    task = read_task_runs(folder)
    return None if task is None else task.outcomes()


def with_task_outcomes(
    summary: pd.DataFrame, outcomes: pd.DataFrame | None, completed: pd.DataFrame | None = None
) -> pd.DataFrame:
    """The summary with the task-mode columns appended (unchanged in study mode), and
    ``completion_outcomes`` after them when there are any."""
    if outcomes is None:
        return summary
    merged = summary.merge(outcomes, on=POLICY, how="left", sort=False)
    columns = [*summary.columns, *TASK_SUMMARY_COLUMNS]
    if completed is not None:
        merged = merged.merge(completed, on=POLICY, how="left", sort=False)
        columns += COMPLETION_SUMMARY_COLUMNS
    return merged[columns]


def completions_per_run(table: pd.DataFrame) -> pd.DataFrame:
    """A checked ``tasks.csv`` summed over robots: one row per (policy, run), in the
    table's order, with ``policy`` as text and the three counts."""
    table = table.assign(**{POLICY: table[POLICY].astype(str)})
    counts = [SUBTASKS_DONE, TASKS_DONE, GOALS_DONE]
    return table.groupby([POLICY, RUN], sort=False)[counts].sum().reset_index()


def completion_outcomes(table: pd.DataFrame, level: float = 0.95) -> pd.DataFrame:
    """One row per policy (in ``table``'s order): COMPLETION_SUMMARY_COLUMNS, from a
    checked ``tasks.csv`` (``read_completions``)."""
    per_run = completions_per_run(table).set_index([POLICY, RUN])
    rows = []
    for policy, group in per_run.groupby(level=0, sort=False):
        row = {POLICY: str(policy), "subtasks_per_run": float(group[SUBTASKS_DONE].mean())}
        for name, column in (("tasks", TASKS_DONE), ("goals", GOALS_DONE)):
            mean, low, high = t_interval(group[column].to_numpy(), level)
            row.update({f"{name}_per_run": mean, f"{name}_ci_low": low, f"{name}_ci_high": high})
        rows.append(row)
    return pd.DataFrame(rows, columns=[POLICY, *COMPLETION_SUMMARY_COLUMNS])


def read_completions(
    folder: str | Path, runs: Iterable[int], policies: Iterable[str]
) -> tuple[pd.DataFrame | None, str | None]:
    """``(tasks.csv, None)`` of a task-mode folder whose ledger holds ``runs`` and
    ``policies``, or ``(None, why it is not used)``: absent (NOT_RECORDED), unreadable,
    or breaking a rule of docs/ledger.md (counts whole and >= 0, goals <= tasks <=
    subtasks, one row per run, policy and robot, the ledger's runs and policies)."""
    path = Path(folder) / COMPLETIONS_FILE
    if not path.is_file():
        return None, NOT_RECORDED
    try:
        table = pd.read_csv(path, dtype={POLICY: str, ROBOT: str}, keep_default_na=False)
        why = _completions_problem(table, set(runs), set(policies))
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        why = f"cannot be read as a table ({str(exc).splitlines()[0]})"
    if why is None:
        return table, None
    return None, f"{path}: {why}; tasks and goals completed are not reported"


def _completions_problem(table: pd.DataFrame, runs: set[int], policies: set[str]) -> str | None:
    if tuple(table.columns) != COMPLETION_COLUMNS:
        return f"columns {', '.join(map(str, table.columns))} (expected {', '.join(COMPLETION_COLUMNS)})"
    if not len(table):
        return "no rows"
    counts = [RUN, SUBTASKS_DONE, TASKS_DONE, GOALS_DONE]
    for column in counts:
        values = pd.to_numeric(table[column], errors="coerce")
        bad = ~(values >= 0) | (values != values.round())
        if bad.any():
            i = int(bad.to_numpy().argmax())
            return f"line {i + 2}: {column} is {table[column].iloc[i]!r} (expected a whole number >= 0)"
        table[column] = values.astype("int64")
    order = (table[GOALS_DONE] > table[TASKS_DONE]) | (table[TASKS_DONE] > table[SUBTASKS_DONE])
    if order.any():
        i = int(order.to_numpy().argmax())
        r = table.iloc[i]
        return (
            f"line {i + 2}: {r[GOALS_DONE]} goals, {r[TASKS_DONE]} tasks, {r[SUBTASKS_DONE]} "
            "subtasks (expected goals <= tasks <= subtasks: a goal is done when its tasks are)"
        )
    twice = table.duplicated([RUN, POLICY, ROBOT])
    if twice.any():
        i = int(twice.to_numpy().argmax())
        r = table.iloc[i]
        return f"line {i + 2}: run {r[RUN]}, policy {r[POLICY]}, robot {r[ROBOT]} a second time"
    have = set(table[RUN].tolist())
    if have != runs:
        extra = sorted(have - runs)
        if extra:
            return f"holds run(s) {_few(extra)}, which the ledger does not"
        return f"lacks run(s) {_few(sorted(runs - have))} of the ledger"
    unknown = sorted(set(table[POLICY]) - policies)
    if unknown:
        return f"policy {unknown[0]!r} is not one of the ledger's ({', '.join(sorted(policies))})"
    return None


def _few(values: list[int], most: int = 5) -> str:
    return ", ".join(map(str, values[:most])) + (" ..." if len(values) > most else "")


def format_hours(value: float) -> str:
    return "-" if not np.isfinite(value) else f"{value:.3g}"
