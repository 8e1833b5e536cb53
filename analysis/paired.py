"""Paired statistics for a common-random-numbers design.

Every policy of a study sees the same worlds run by run (the same seeds, the same
failures, the same humans), so the difference between two policies is best measured
run by run: the per-run difference removes the variation between worlds that an
unpaired test (ANOVA, Tukey) counts as noise. For each policy against a reference:
the mean per-run difference of final cumulative regret and of total reward, its 95%
t interval, the share of runs where the policy is lower, and a Wilcoxon signed-rank p.

Everything here starts from the per-run table (``analysis.runs.per_run``, the digest's
``runs``), never from the ledger, so it costs nothing measurable after the digest.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

import analysis.labels as labels_module
from analysis.figure_files import save
from analysis.runs import t_interval
from ledger.contract import PAIRED_COLUMNS, PAIRED_FILE, POLICY, RUN, TASKS_DONE

#: per-run metrics compared, as (name in paired.csv, column of the per-run table); tasks
#: completed only where a task-mode folder's tasks.csv gives them (``analysis.primary``)
METRICS = (
    ("final_cum_regret", "final_cum_regret"),
    ("total_reward", "reward_sum"),
    ("tasks_completed", TASKS_DONE),
)
#: the word paired.csv's ``note`` holds when every per-run difference is exactly 0
IDENTICAL = "identical"


def choose_reference(
    runs: pd.DataFrame, preferred: str | None = None, primary=None
) -> tuple[str, str]:
    """(reference policy, why it was chosen).

    ``preferred`` (the scenario's ``analysis.crossover_reference``) when the study has
    it; else the best policy by the primary metric (``analysis.primary.Primary``;
    default: the lowest mean final cumulative regret).
    """
    names = [str(p) for p in pd.unique(runs[POLICY].astype(str))]
    if not names:
        raise ValueError("no policies to compare")
    if preferred is not None and preferred in names:
        return preferred, "the scenario's analysis.crossover_reference"
    column, lower, words = "final_cum_regret", True, "the lowest mean final cumulative regret"
    if primary is not None and primary.metric.column in runs.columns:
        m = primary.metric
        column, lower = m.column, m.lower_is_better
        words = f"the {'lowest' if lower else 'highest'} mean {m.words}"
    means = runs.groupby(runs[POLICY].astype(str), sort=False)[column].mean()
    best = str(means.idxmin() if lower else means.idxmax())
    why = words
    if preferred is not None:
        why += f" ({preferred!r}, the crossover reference, is not in the study)"
    return best, why


def _wide(runs: pd.DataFrame, column: str) -> pd.DataFrame:
    """runs x policies of one per-run column, policies in the study's order."""
    order = [str(p) for p in pd.unique(runs[POLICY].astype(str))]
    frame = runs[[RUN, column]].assign(**{POLICY: runs[POLICY].astype(str)})
    return frame.pivot(index=RUN, columns=POLICY, values=column)[order]


def per_run_differences(runs: pd.DataFrame, reference: str) -> pd.DataFrame:
    """Per (policy, run): policy minus ``reference`` of each metric, one row per pair.

    Columns: policy, run, final_cum_regret, total_reward (the differences). Only runs
    both policies have are paired; the reference itself has no rows. ``runs`` is the
    per-run table (``per_run`` or ``StudyDigest.runs``).
    """
    frames = []
    for name, column in METRICS:
        if column not in runs.columns:
            continue
        wide = _wide(runs, column)
        if reference not in wide.columns:
            raise ValueError(f"reference policy {reference!r} is not in the study")
        diff = wide.drop(columns=[reference]).sub(wide[reference], axis=0)
        long = diff.stack(future_stack=True).rename(name)
        frames.append(long)
    out = pd.concat(frames, axis=1).dropna(how="any").reset_index()
    out.columns = [RUN, POLICY, *[f.name for f in frames]]
    order = [p for p in pd.unique(runs[POLICY].astype(str)) if p != reference]
    out[POLICY] = pd.Categorical(out[POLICY], categories=order)
    out = out.sort_values([POLICY, RUN], kind="stable").reset_index(drop=True)
    return out[[POLICY, RUN, *[f.name for f in frames]]]


def difference_stats(diff: np.ndarray, level: float = 0.95) -> dict:
    """mean_diff, ci_low, ci_high, share_lower, wilcoxon_p, note of one set of differences."""
    diff = np.asarray(diff, dtype=float)
    mean, low, high = t_interval(diff, level)
    n = len(diff)
    share = float((diff < 0).mean()) if n else math.nan
    note = ""
    if n and not np.any(diff):
        # scipy raises (or returns NaN) on all-zero differences; the answer is known
        p, note = math.nan, IDENTICAL
    elif n < 2:
        p = math.nan
    else:
        p = _wilcoxon_p(diff)
    return {
        "mean_diff": mean,
        "ci_low": low,
        "ci_high": high,
        "share_lower": share,
        "wilcoxon_p": p,
        "note": note,
    }


def _wilcoxon_p(diff: np.ndarray) -> float:
    """``scipy.stats.wilcoxon(diff, zero_method="wilcox").pvalue``: two-sided, scipy's
    choice of exact or normal-approximation p (``method="auto"``)."""
    from scipy import stats  # here: the figure workers import this module too

    with warnings.catch_warnings():
        # small samples with zeros: some scipy versions warn that the p is rough
        warnings.simplefilter("ignore", UserWarning)
        return float(stats.wilcoxon(diff, zero_method="wilcox").pvalue)


def paired_table(
    runs: pd.DataFrame,
    reference: str | None = None,
    level: float = 0.95,
    differences: pd.DataFrame | None = None,
    first: str | None = None,
) -> pd.DataFrame:
    """paired.csv: one row per (policy, metric) against ``reference`` (PAIRED_COLUMNS).

    ``reference`` None: ``choose_reference(runs)``. ``differences``: the
    ``per_run_differences`` when the caller has them. ``first``: the metric each
    policy's rows start with (the primary metric's name in paired.csv).
    """
    if reference is None:
        reference = choose_reference(runs)[0]
    if differences is None:
        differences = per_run_differences(runs, reference)
    rows = []
    metrics = [name for name, _ in METRICS if name in differences.columns]
    if first in metrics:
        metrics = [first, *(m for m in metrics if m != first)]
    for policy, group in differences.groupby(POLICY, observed=True, sort=True):
        for metric in metrics:
            values = group[metric].to_numpy(dtype=float)
            rows.append(
                {
                    "policy": str(policy),
                    "reference": reference,
                    "metric": metric,
                    "runs": len(values),
                    **difference_stats(values, level),
                }
            )
    return pd.DataFrame(rows, columns=list(PAIRED_COLUMNS))


def paired_csv(table: pd.DataFrame) -> str:
    """paired.csv's text (NaN as empty, as pandas writes it)."""
    return table.to_csv(index=False, lineterminator="\n")


# --------------------------------------------------------------------------- figure


def colours(labels: Sequence[str]) -> dict[str, object]:
    """The colour every other figure gives each policy (``analysis.labels.label_styles``).
    ``compare``'s ``label@folder`` gets the colour of ``label``, so a policy looks the
    same in every folder."""
    base = list(dict.fromkeys(str(label).split("@")[0] for label in labels))
    styles = labels_module.label_styles(base)
    return {label: styles[str(label).split("@")[0]][0] for label in labels}


def figure_size(labels: Sequence[str], panels: int) -> tuple[float, float]:
    """Room for the longest policy label beside every panel (inches)."""
    label = 0.075 * max((len(str(x)) for x in labels), default=8)
    return (panels * (4.6 + label), 1.2 + 0.5 * len(labels))


def _symlog_threshold(values: np.ndarray) -> float:
    """Linear part of the symlog axis: a tenth of the median non-zero |difference|."""
    nonzero = np.abs(values[np.isfinite(values) & (values != 0)])
    return float(np.median(nonzero) / 10) if len(nonzero) else 1.0


def write_paired_figure(
    folder: str | Path,
    runs: pd.DataFrame,
    reference: str | None = None,
    differences: pd.DataFrame | None = None,
    level: float = 0.95,
    name: str = "paired_differences",
    title: str | None = None,
    figures_dir: str | Path | None = None,
) -> list[Path]:
    """``folder/figures/<name>.png`` and ``.svg``: each policy's per-run difference from
    the reference (final cumulative regret, total reward), one dot per run, the mean
    and its 95% t interval in black, on a symmetric log axis so small and large
    differences both show. Returns the paths written (none without pairs)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if reference is None:
        reference = choose_reference(runs)[0]
    if differences is None:
        differences = per_run_differences(runs, reference)
    policies = [str(p) for p in differences[POLICY].cat.categories]
    metrics = [m for m, _ in METRICS if m in differences.columns]
    if not policies or not len(differences):
        return []
    colour = colours(policies)
    rng = np.random.default_rng(0)  # the jitter only; fixed so the file is reproducible
    fig, axes = plt.subplots(
        1, len(metrics), figsize=figure_size(policies, len(metrics)), squeeze=False
    )
    mean_label = f"mean of the runs, {level:.0%} t CI"
    for ax, metric in zip(axes[0], metrics, strict=True):
        ends = []  # the dots and the intervals: the axis must hold both
        for i, policy in enumerate(policies):
            values = differences.loc[differences[POLICY] == policy, metric].to_numpy(float)
            y = i + rng.uniform(-0.22, 0.22, len(values))
            ax.scatter(values, y, s=14, alpha=0.55, color=colour[policy], lw=0)
            ends.append(values)
            mean, low, high = t_interval(values, level)
            if np.isfinite(low):
                labelled = mean_label in ax.get_legend_handles_labels()[1]
                ax.errorbar(
                    mean,
                    i,
                    xerr=[[mean - low], [high - mean]],
                    fmt="D",
                    ms=5,
                    color="black",
                    label=None if labelled else mean_label,
                )
                ends.append(np.array([low, high]))
        ax.axvline(0.0, color="black", lw=0.8, ls="--")
        every = differences[metric].to_numpy(float)
        linthresh = _symlog_threshold(every)
        ax.set_xscale("symlog", linthresh=linthresh)
        # a factor of 2 beyond the extremes, on a log axis, keeps every mark inside
        shown = np.concatenate(ends) if ends else every
        low_end, high_end = min(np.nanmin(shown), 0.0), max(np.nanmax(shown), 0.0)
        ax.set_xlim(
            low_end * 2 if low_end < 0 else -linthresh, high_end * 2 if high_end > 0 else linthresh
        )
        ax.set_yticks(range(len(policies)), policies)
        ax.set_ylim(len(policies) - 0.5, -0.5)
        label = {"final_cum_regret": "final cumulative regret", "total_reward": "total reward"}.get(
            metric, "tasks completed"
        )
        ax.set_xlabel(f"{label}\npolicy - {reference}, per run")
        ax.grid(axis="x", alpha=0.3)
    runs_n = int(differences[RUN].nunique())
    # the mean of a cloud in two clusters lies between them, where no run is: the
    # legend says what the black mark is, so it is not read as a typical run
    dot = plt.Line2D([], [], marker="o", ls="", color="grey", alpha=0.6, label="one run")
    handles = [dot, *axes[0][0].get_legend_handles_labels()[0][:1]]
    fig.legend(
        handles=handles,
        labels=[h.get_label() for h in handles],
        loc="upper center",
        bbox_to_anchor=(0.5, 0.0),
        ncol=2,
        frameon=False,
        fontsize=8,
        title="the mean may lie between clusters of runs, where no run is",
        title_fontsize=8,
    )
    fig.suptitle(
        title
        or f"Paired per-run differences from {reference} ({runs_n} runs; mean, {level:.0%} CI)",
        fontsize=10,
    )
    out_dir = Path(figures_dir) if figures_dir is not None else Path(folder) / "figures"
    fig.tight_layout()
    return save(fig, out_dir, name)


__all__ = [
    "IDENTICAL",
    "METRICS",
    "PAIRED_FILE",
    "choose_reference",
    "difference_stats",
    "paired_csv",
    "paired_table",
    "per_run_differences",
    "write_paired_figure",
]
