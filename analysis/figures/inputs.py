"""What the figures are drawn from, without matplotlib: policy styles, the scenario's
changes and ground actors, the tables of the task and drift figures, and the 95%
intervals over runs.

Kept apart from the drawing modules so that a process which only plans figures (the
analysis, handing them to worker processes) or reports these tables (report.html)
never imports matplotlib (about a second).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.labels import label_styles
from analysis.runs import t_quantile
from ledger.contract import (
    ACTOR,
    DELAY_HOURS,
    GOALS_DONE,
    HELP_HOURS,
    POLICY,
    REGRET,
    RESOLVED_SCENARIO_FILE,
    RUN,
    TASKS_DONE,
    WAIT_HOURS,
)

#: the confidence level of every band and error bar but the crossover figure's
LEVEL = 0.95

#: actors' colours (Paul Tol's "muted" scheme), apart from the policies' palette
PALETTE_ACTORS = (
    "#332288",
    "#88CCEE",
    "#44AA99",
    "#117733",
    "#999933",
    "#DDCC77",
    "#CC6677",
    "#882255",
    "#AA4499",
)

LOCATION_COLOURS = {
    "sleeping": "#3b4cc0",
    "off_duty": "#3b4cc0",
    "habitat": "#b0d7a8",
    "on_duty": "#b0d7a8",
    "eva": "#f4a582",
}


class Styles:
    """Colour and line style per policy label for one study (``labels.label_styles``)."""

    def __init__(self, labels: Sequence[str]) -> None:
        self.labels = [str(label) for label in labels]
        self._styles = label_styles(self.labels)

    def colour(self, label: str) -> str:
        return self._get(label)[0]

    def line(self, label: str) -> str:
        return self._get(label)[1]

    def _get(self, label: str) -> tuple[str, str]:
        if label not in self._styles:
            self.labels.append(label)
            self._styles = label_styles(self.labels)
        return self._styles[label]


def t_factor(n: np.ndarray | float, level: float = LEVEL) -> np.ndarray:
    """Student's t quantile for a two-sided ``level`` interval of a mean of ``n`` values."""
    n = np.asarray(n, dtype=float)
    with np.errstate(invalid="ignore"):
        return np.where(n > 1, t_quantile(0.5 + level / 2, np.maximum(n - 1, 1)), np.nan)


def over_runs(table: pd.DataFrame, keys: list[str], value: str) -> pd.DataFrame:
    """Mean over runs of ``value`` per ``keys``, with a ``LEVEL`` t interval (lo, hi)."""
    grouped = table.groupby(keys, observed=True, sort=True)[value]
    out = grouped.agg(["mean", "std", "count"]).reset_index()
    half = t_factor(out["count"].to_numpy()) * out["std"].to_numpy()
    half = half / np.sqrt(out["count"].to_numpy(dtype=float))
    out["lo"] = out["mean"] - np.nan_to_num(half)
    out["hi"] = out["mean"] + np.nan_to_num(half)
    return out


@dataclass(frozen=True)
class Change:
    """A change in the world at a known time (drift: an injury, a replacement)."""

    hours: float
    text: str


def _policies(table: pd.DataFrame) -> list[str]:
    column = table[POLICY]
    if isinstance(column.dtype, pd.CategoricalDtype):
        # the codes in use, not the values as text: a digest's table has a row per
        # policy, run and bin (tens of thousands)
        used = np.unique(column.cat.codes.to_numpy())
        return [str(column.cat.categories[code]) for code in used if code >= 0]
    return [str(p) for p in pd.unique(column)]


def task_table(
    tasks: pd.DataFrame, actor_runs: pd.DataFrame | None, ground: Sequence[str]
) -> pd.DataFrame:
    """Per (policy, run): idle hours, events, mean wait/help/delay per request, Earth share."""
    out = tasks[[POLICY, RUN, "events", "idle_hours"]].copy()
    for column in (WAIT_HOURS, HELP_HOURS, DELAY_HOURS):
        if column in tasks.columns:
            out[column] = tasks[column] / tasks["events"]
    if actor_runs is not None and len(ground):
        earth = actor_runs[actor_runs[ACTOR].astype(str).isin(set(ground))]
        sent = earth.groupby([POLICY, RUN], observed=True)["n"].sum()
        total = actor_runs.groupby([POLICY, RUN], observed=True)["n"].sum()
        share = (sent.reindex(total.index, fill_value=0) / total).rename("earth_share")
        out = out.merge(share.reset_index(), on=[POLICY, RUN], how="left")
    return out


def with_completions(table: pd.DataFrame, completions: pd.DataFrame | None) -> pd.DataFrame:
    """``task_table`` with each (policy, run)'s tasks and goals completed, summed over
    robots, from a checked ``tasks.csv`` (``analysis.task_outcomes.read_completions``)."""
    if completions is None:
        return table
    sums = completions.groupby([POLICY, RUN])[[TASKS_DONE, GOALS_DONE]].sum()
    index = pd.MultiIndex.from_arrays([table[POLICY].astype(str), table[RUN].astype(int)])
    out = table.copy()
    for column in (TASKS_DONE, GOALS_DONE):
        out[column] = sums[column].reindex(index).to_numpy()
    return out


def change_rates(
    bins: pd.DataFrame, width: float, changes: Sequence[Change], window: float = 24.0
) -> pd.DataFrame:
    """Mean regret per request in the ``window`` hours before and after each change.

    Per run the regret of the requests whose time bin lies wholly inside the window,
    over their number; then the mean over runs with a 95% t interval. Columns:
    change, hours, policy, before, before_lo, before_hi, after, after_lo, after_hi.
    """
    rows = []
    start = bins["bin"].to_numpy() * width
    end = start + width
    for change in changes:
        before = (start >= change.hours - window) & (end <= change.hours)
        after = (start >= change.hours) & (end <= change.hours + window)
        parts = {}
        for side, mask in (("before", before), ("after", after)):
            part = bins[mask].groupby([POLICY, RUN], observed=True)[[REGRET, "n"]].sum()
            part["value"] = part[REGRET] / part["n"]
            parts[side] = over_runs(part.reset_index(), [POLICY], "value").set_index(POLICY)
        for policy in _policies(bins):
            row = {"change": change.text, "hours": change.hours, POLICY: policy}
            for side, table in parts.items():
                got = table.loc[policy] if policy in table.index else None
                for suffix, column in (("", "mean"), ("_lo", "lo"), ("_hi", "hi")):
                    row[side + suffix] = float(got[column]) if got is not None else math.nan
            rows.append(row)
    return pd.DataFrame(rows)


def earth_actors(scenario: dict | None) -> list[str]:
    """The ground controllers' names of a resolved scenario (``actors``)."""
    actors = (scenario or {}).get("actors")
    if isinstance(actors, dict):
        ground = actors.get("ground") or []
        return [str(g if not isinstance(g, dict) else g.get("name")) for g in ground]
    if isinstance(actors, list):
        return [
            str(a.get("name"))
            for a in actors
            if isinstance(a, dict) and str(a.get("kind", "")).lower() == "ground"
        ]
    return []


def drift_changes(scenario: dict | None) -> list[Change]:
    """The step changes of a resolved scenario's ``drift`` block, in hours."""
    scenario = scenario or {}
    drift = scenario.get("drift") or {}
    clock = scenario.get("clock") or {}
    # a step's sol is the crew's day (mission.drift)
    per_day = float(clock.get("crew_day_hours") or clock.get("hours_per_day", 24.66) or 24.66)
    out = []
    for step in drift.get("steps") or []:
        if not isinstance(step, dict) or "sol" not in step:
            continue
        what = {"scale": "injured", "redraw": "replaced"}.get(str(step.get("change")), "changed")
        who = step.get("actor", "")
        out.append(Change(float(step["sol"]) * per_day, f"{who} {what} (sol {step['sol']:g})"))
    return sorted(out, key=lambda c: c.hours)


def read_scenario(folder: str | Path) -> dict:
    """A result folder's scenario.resolved.yaml as plain data ({} if absent or unreadable).

    Only read, never validated: an analyst's folder with a hand-edited file still
    gets its figures (without the drift marks or Earth share it cannot find).
    """
    import yaml

    try:
        data = yaml.safe_load((Path(folder) / RESOLVED_SCENARIO_FILE).read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return {}
    return data if isinstance(data, dict) else {}


def ratio_interval(finals: pd.DataFrame, policy: str, reference: str) -> tuple[float, ...]:
    """Ratio of mean final regrets (``policy`` / ``reference``) with a ``LEVEL`` interval.

    ``finals``: per-run ``final_cum_regret`` (``digest.runs``). Every policy sees the
    same worlds, so the runs are paired: the delta method with the covariance of
    the two policies' final regrets over runs. NaNs when a policy is missing.
    """
    a = finals[finals[POLICY].astype(str) == policy].set_index("run")["final_cum_regret"]
    b = finals[finals[POLICY].astype(str) == reference].set_index("run")["final_cum_regret"]
    both = pd.concat([a, b], axis=1, join="inner").dropna()
    n = len(both)
    if n == 0 or both.iloc[:, 1].mean() == 0:
        return (math.nan, math.nan, math.nan)
    ma, mb = both.iloc[:, 0].mean(), both.iloc[:, 1].mean()
    ratio = ma / mb
    if n < 2:
        return (ratio, math.nan, math.nan)
    cov = np.cov(both.to_numpy().T, ddof=1)
    var = ratio**2 * (cov[0, 0] / ma**2 + cov[1, 1] / mb**2 - 2 * cov[0, 1] / (ma * mb)) / n
    half = float(t_factor(n)) * math.sqrt(max(var, 0.0))
    return (ratio, ratio - half, ratio + half)
