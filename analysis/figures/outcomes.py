"""Outcomes beyond regret, over mission time: reward, cost and wake share per policy, who
gets asked, task-mode delays and Earth share, and the regret rate around drift changes.

Every function takes tables of ``analysis.digest.StudyDigest`` (sums per policy, run
and time bin), so none needs the ledger.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

# computed without matplotlib (report.html uses them too); re-exported from here
from analysis.figures.inputs import (
    _policies,
    change_rates,
    drift_changes,
    earth_actors,
    task_table,
    with_completions,
)
from analysis.figures.style import (
    LEVEL,
    PALETTE_ACTORS,
    Change,
    Styles,
    legend_outside,
    mark_changes,
    over_runs,
    plt,
    save,
)
from ledger.contract import (
    ACTOR,
    ASLEEP,
    COST,
    DELAY_HOURS,
    GOALS_DONE,
    HELP_HOURS,
    POLICY,
    REGRET,
    REWARD,
    RUN,
    TASKS_DONE,
    WAIT_HOURS,
)

_PANELS = (
    (REWARD, "reward per request"),
    (COST, "cost per request"),
    (ASLEEP, "share of requests to a\nsleeping / off-duty actor"),
)


def _per_run_rates(bins: pd.DataFrame, column: str) -> pd.DataFrame:
    """Per (policy, run, bin): the bin's mean of ``column`` per request."""
    out = bins[[POLICY, RUN, "bin"]].copy()
    out["value"] = bins[column].to_numpy() / bins["n"].to_numpy()
    return out


def _bin_curves(ax, table: pd.DataFrame, order, styles: Styles, width: float, lw, alpha) -> None:
    """Each policy's mean over runs per time bin (at the bin's centre) and its band."""
    for policy in order:
        one = table[table[POLICY].astype(str) == policy]
        x = (one["bin"].to_numpy() + 0.5) * width
        colour, line = styles.colour(policy), styles.line(policy)
        ax.plot(x, one["mean"], color=colour, ls=line, lw=lw, label=policy)
        ax.fill_between(x, one["lo"], one["hi"], color=colour, alpha=alpha, lw=0)


def outcomes_over_time(
    bins: pd.DataFrame,
    width: float,
    out_dir: str | Path,
    styles: Styles | None = None,
    changes: Sequence[Change] = (),
    name: str = "outcomes_over_time",
) -> list[Path]:
    """Reward, cost and wake share per request over mission time, per policy.

    Each run's mean in a time bin of ``width`` hours, then the mean over runs with a
    95% t interval (the band). Regret alone hides that policies earn different rewards.
    """
    panels = [(c, label) for c, label in _PANELS if c in bins.columns]
    order = _policies(bins)
    styles = styles or Styles(order)
    fig, axes = plt.subplots(len(panels), 1, figsize=(8.5, 2.4 * len(panels) + 1), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, (column, label) in zip(axes, panels, strict=True):
        table = over_runs(_per_run_rates(bins, column), [POLICY, "bin"], "value")
        _bin_curves(ax, table, order, styles, width, lw=1.5, alpha=0.18)
        ax.set_ylabel(label, fontsize=9)
        ax.grid(alpha=0.3)
        mark_changes(ax, changes, label=ax is axes[0])
    if ASLEEP in bins.columns:
        axes[-1].set_ylim(bottom=0)
    legend_outside(axes[0])
    axes[-1].set_xlabel(f"mission time (hours; bins of {width:g} h)")
    axes[-1].set_xlim(left=0)
    runs = bins[RUN].nunique()
    fig.suptitle(f"Outcomes over time ({runs} runs, bands {LEVEL:.0%} CI over runs)", y=1.0)
    fig.tight_layout()
    return save(fig, Path(out_dir), name)


#: at most this many actors' legend fits a panel's slot of ``actor_share``
LEGEND_IN_PANEL = 8


def actor_share(
    actors: pd.DataFrame,
    width: float,
    out_dir: str | Path,
    changes: Sequence[Change] = (),
    name: str = "actor_share",
) -> list[Path]:
    """Who gets asked as the mission goes on: each actor's share of a policy's requests
    per time bin (over all runs), one stacked panel per policy.

    Each bin is drawn as a step over its whole width, from the mission's start to the
    last bin's end, so that no strip is left blank at either end (a curve through the
    bins' centres would leave half a bin empty there, which reads as missing data).
    Two panels a row at fonts readable once the page scales the figure down; when the
    last row has a free slot, the legend takes it.
    """
    order = _policies(actors)
    names = [str(a) for a in pd.unique(actors[ACTOR].astype(str))]
    colours = {a: PALETTE_ACTORS[i % len(PALETTE_ACTORS)] for i, a in enumerate(names)}
    hatches = {a: ("" if i < len(PALETTE_ACTORS) else "//") for i, a in enumerate(names)}
    cols = min(2, len(order))
    rows = math.ceil(len(order) / cols)
    # the spare slot holds a legend of up to LEGEND_IN_PANEL actors; a longer one
    # would stretch its row, so it goes right of the panels in columns instead
    spare = rows * cols > len(order) and len(names) <= LEGEND_IN_PANEL
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(4.6 * cols, 2.7 * rows + 0.7),
        sharex=True,
        sharey=True,
        squeeze=False,
    )
    axes = axes.ravel()
    end = float((actors["bin"].max() + 1) * width) if len(actors) else width
    for ax, policy in zip(axes, order, strict=False):
        one = actors[actors[POLICY].astype(str) == policy]
        wide = one.pivot_table(index="bin", columns=ACTOR, values="n", aggfunc="sum", observed=True)
        wide.columns = [str(c) for c in wide.columns]
        wide = wide.reindex(columns=names).fillna(0.0)
        share = wide.div(wide.sum(axis=1), axis=0)
        # the bins' left edges and the last one's right edge, the last value repeated
        edges = np.r_[share.index.to_numpy() * width, (share.index.to_numpy()[-1] + 1) * width]
        ax.stackplot(
            edges,
            *(np.r_[share[a].to_numpy(), share[a].to_numpy()[-1]] for a in names),
            colors=[colours[a] for a in names],
            hatch=[hatches[a] for a in names],
            labels=names,
            alpha=0.9,
            lw=0,
            step="post",
        )
        mark_changes(ax, changes, label=False)
        ax.set_title(policy, fontsize=12)
        ax.set_ylim(0, 1)
        ax.set_xlim(0, end)
        ax.tick_params(labelsize=10)
    for ax in axes[len(order) :]:
        ax.set_axis_off()
    for ax in axes[len(order) - cols : len(order)]:
        ax.set_xlabel("mission time (hours)", fontsize=11)
        ax.xaxis.set_tick_params(labelbottom=True)
    for ax in axes[::cols]:
        ax.set_ylabel("share of requests", fontsize=11)
    handles, labels = axes[0].get_legend_handles_labels()
    if spare:
        axes[-1].legend(
            handles, labels, loc="center", frameon=False, fontsize=11, title="actor asked"
        )
    else:
        fig.legend(
            handles,
            labels,
            loc="center left",
            bbox_to_anchor=(1.0, 0.5),
            frameon=False,
            fontsize=11,
            title="actor asked",
            ncol=math.ceil(len(names) / (4 * rows)),
        )
    fig.suptitle(
        f"Who gets asked: each actor's share of requests (bins of {width:g} h)", fontsize=13
    )
    fig.tight_layout()
    return save(fig, Path(out_dir), name)


_TASK_PANELS = (
    ("idle_hours", "robot idle hours per run\n(end - request, summed)"),
    ("events", "requests per run"),
    (WAIT_HOURS, "queue wait per request (h)"),
    (HELP_HOURS, "help per request (h)"),
    (DELAY_HOURS, "light-time delay\nper request (h)"),
    ("earth_share", "share of requests\nsent to Earth"),
    (TASKS_DONE, "tasks completed per run\n(summed over robots)"),
    (GOALS_DONE, "goals completed per run\n(summed over robots)"),
)


def _same_counts(table: pd.DataFrame, a: str, b: str) -> bool:
    """Whether columns ``a`` and ``b`` are both there and equal in every row."""
    if a not in table.columns or b not in table.columns:
        return False
    return bool(np.array_equal(table[a].to_numpy(float), table[b].to_numpy(float), equal_nan=True))


def task_outcomes(
    table: pd.DataFrame,
    out_dir: str | Path,
    styles: Styles | None = None,
    name: str = "task_outcomes",
) -> list[Path]:
    """Task mode: idle hours, requests, wait, help, light-time delay, Earth share and,
    when ``table`` has them (``with_completions``), tasks and goals completed per policy
    (means over runs, 95% t intervals). Goals are left out when they equal the tasks in
    every run (one task per goal), the tasks panel saying so."""
    panels = [(c, label) for c, label in _TASK_PANELS if c in table.columns]
    if _same_counts(table, TASKS_DONE, GOALS_DONE):
        # one task per goal (e.g. the traverse): two panels would draw the same bars
        panels = [
            (c, "tasks = goals completed per run\n(one task per goal; over robots)")
            if c == TASKS_DONE
            else (c, label)
            for c, label in panels
            if c != GOALS_DONE
        ]
    order = _policies(table)
    styles = styles or Styles(order)
    cols = 3
    rows = math.ceil(len(panels) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.0 * cols, 2.9 * rows + 0.6), squeeze=False)
    axes = axes.ravel()
    x = np.arange(len(order))
    for ax, (column, label) in zip(axes, panels, strict=False):
        stats = over_runs(table, [POLICY], column).set_index(POLICY)
        stats.index = stats.index.astype(str)
        stats = stats.reindex(order)
        means = stats["mean"].to_numpy()
        err = np.vstack([means - stats["lo"].to_numpy(), stats["hi"].to_numpy() - means])
        ax.bar(x, means, color=[styles.colour(p) for p in order], width=0.65, alpha=0.9)
        ax.errorbar(x, means, yerr=np.nan_to_num(err), fmt="none", ecolor="black", capsize=4)
        ax.set_title(label, fontsize=9)
        ax.set_ylim(bottom=0, top=max(float(np.nanmax(stats["hi"].to_numpy())) * 1.1, 1e-3))
        if not np.nanmax(np.abs(means)) > 0:
            ax.text(0.5, 0.5, "0 for every policy", transform=ax.transAxes, ha="center")
        ax.set_xticks(x, order, rotation=30, ha="right", fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    for ax in axes[len(panels) :]:
        ax.set_visible(False)
    runs = table[RUN].nunique()
    what = "robot time, where requests go" + (", work done" if TASKS_DONE in table.columns else "")
    fig.suptitle(f"Task mode: {what} ({runs} runs, {LEVEL:.0%} CI)")
    fig.tight_layout()
    return save(fig, Path(out_dir), name)


def drift_regret(
    bins: pd.DataFrame,
    width: float,
    changes: Sequence[Change],
    out_dir: str | Path,
    styles: Styles | None = None,
    window: float = 24.0,
    name: str = "drift_regret",
) -> list[Path]:
    """Regret per request over time with each change marked (left), and the rate in the
    ``window`` hours before and after each change per policy (right, 95% CI)."""
    order = _policies(bins)
    styles = styles or Styles(order)
    fig, (left, right) = plt.subplots(
        1, 2, figsize=(13, 4.8), gridspec_kw={"width_ratios": [1.6, 1]}
    )
    table = over_runs(_per_run_rates(bins, REGRET), [POLICY, "bin"], "value")
    _bin_curves(left, table, order, styles, width, lw=1.4, alpha=0.15)
    mark_changes(left, changes)
    left.set_yscale("symlog", linthresh=max(float(np.nanmax(table["mean"])) / 100, 1e-9))
    left.set_ylim(bottom=0)
    left.set_xlim(left=0)
    left.set_xlabel(f"mission time (hours; bins of {width:g} h)")
    left.set_ylabel("regret per request (symlog)")
    left.grid(alpha=0.3)
    rates = change_rates(bins, width, changes, window)
    k = len(changes)
    slot = 0.8 / max(len(order), 1)
    for i, policy in enumerate(order):
        one = rates[rates[POLICY] == policy]
        for j, (_, row) in enumerate(one.iterrows()):
            xs = np.array([3 * j, 3 * j + 1]) + (i - len(order) / 2) * slot
            ys = np.array([row["before"], row["after"]])
            lo = ys - np.array([row["before_lo"], row["after_lo"]])
            hi = np.array([row["before_hi"], row["after_hi"]]) - ys
            right.errorbar(
                xs,
                ys,
                yerr=np.nan_to_num(np.vstack([lo, hi])),
                fmt="o",
                color=styles.colour(policy),
                ls=styles.line(policy),
                ms=4,
                capsize=3,
                lw=1.1,
                label=policy if j == 0 else None,  # one legend entry per policy
            )
    ticks = [3 * j + d for j in range(k) for d in (0, 1)]
    right.set_xticks(ticks, ["before", "after"] * k, fontsize=8)
    for j, change in enumerate(changes):
        right.annotate(
            change.text,
            xy=(3 * j + 0.5, 0),
            xycoords=("data", "axes fraction"),
            xytext=(0, -28),
            textcoords="offset points",
            ha="center",
            va="top",
            fontsize=8,
        )
    right.set_xlim(-0.8, 3 * k - 1.2)
    right.set_yscale("symlog", linthresh=max(float(np.nanmax(table["mean"])) / 100, 1e-9))
    right.set_ylim(bottom=0)
    right.set_ylabel(f"regret per request, {window:g} h window")
    right.grid(axis="y", alpha=0.3)
    legend_outside(right)
    fig.suptitle(
        f"Regret around each change ({bins[RUN].nunique()} runs, {LEVEL:.0%} CI over runs)"
    )
    fig.tight_layout()
    return save(fig, Path(out_dir), name)


__all__ = [
    "actor_share",
    "change_rates",
    "drift_changes",
    "drift_regret",
    "earth_actors",
    "outcomes_over_time",
    "task_outcomes",
    "task_table",
    "with_completions",
]
