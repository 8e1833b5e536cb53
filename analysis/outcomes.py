"""Task-mode outcomes beyond regret: robots' idle time, who is asked, per-hour regret.

In task mode (``failures.mode: tasks``) each policy has its own world: a policy that
keeps robots waiting sees fewer requests, so final cumulative regret compares
different horizons. Regret per event and per mission hour put policies on the same
footing; idle, wait, help and light-time hours per run and the share of requests
sent to Earth (ground controllers) say what the choices cost the robots.

Everything comes from the ledger's task-mode columns (docs/ledger.md), read a chunk
at a time; the actors' kinds and the mission's length come from the folder's
``scenario.resolved.yaml`` (read as plain YAML, not validated).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from analysis.contract import (
    ACTOR,
    DELAY_HOURS,
    END_HOURS,
    EVENT,
    HELP_HOURS,
    POLICY,
    REGRET,
    REQUEST_HOURS,
    RESOLVED_SCENARIO_FILE,
    RUN,
    TASK_COLUMNS,
    WAIT_HOURS,
)
from analysis.load import ledger_file, read_ledger_chunks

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
#: the caption of every task-mode table
HORIZON_NOTE = (
    "task mode: each policy has its own world and its own number of events, so final "
    "regret compares different horizons; compare regret per event and per mission hour"
)


def is_task_ledger(path: str | Path) -> bool:
    """Whether the ledger in ``path`` (a folder or file) has the task-mode columns."""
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


def read_task_outcomes(folder: str | Path) -> pd.DataFrame | None:
    """``task_outcomes`` of a study folder's ledger; None when it is not a task-mode ledger."""
    folder = Path(folder)
    if not is_task_ledger(folder):
        return None
    ground, hours = scenario_facts(folder if folder.is_dir() else folder.parent)
    runs = per_run_outcomes(read_ledger_chunks(folder, OUTCOME_COLUMNS), ground)
    return task_outcomes(runs, hours, ground is not None)


def with_task_outcomes(summary: pd.DataFrame, outcomes: pd.DataFrame | None) -> pd.DataFrame:
    """The summary with the task-mode columns appended (unchanged in study mode)."""
    if outcomes is None:
        return summary
    merged = summary.merge(outcomes, on=POLICY, how="left", sort=False)
    return merged[[*summary.columns, *TASK_SUMMARY_COLUMNS]]


def format_hours(value: float) -> str:
    return "-" if not np.isfinite(value) else f"{value:.3g}"
