"""Regret figures: cumulative regret (Fig. 6a/c) on a symlog axis with 95% bands, the
crossover pair with the crossover test's +-z SE bands, regret per event as dots with 95%
intervals on a linear axis with ANOVA and Tukey (Fig. 6b/d), and one run's regret and poor choices (Fig. 7)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.figures.style import (
    LEVEL,
    MAX_MARKERS,
    Change,
    Styles,
    legend_outside,
    mark_changes,
    plt,
    save,
    t_factor,
    thin,
)
from analysis.numbers import fmt
from analysis.stats import (
    AnovaResult,
    Crossover,
    anova,
    compact_letters,
    p_relation,
    per_run,
    policy_order,
    reached_curves,
    run_mean_ci,
    tukey,
)
from ledger.contract import ASLEEP, CUM_REGRET, EVENT, HOURS, POLICY, RUN


def _frame(fig: plt.Figure, ax: plt.Axes, xlabel: str, ylabel: str, title: str) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=11)
    ax.grid(alpha=0.3, which="major")
    legend_outside(ax)
    ax.set_xlim(left=0)


def symlog_threshold(values: np.ndarray) -> float:
    """Where a symlog regret axis turns linear: a thousandth of the largest value, so
    three decades are logarithmic and a policy near zero is still apart from zero."""
    finite = np.asarray(values, dtype=float)
    finite = finite[np.isfinite(finite)]
    top = float(finite.max()) if len(finite) else 1.0
    return max(top / 1000.0, 1e-9)


def _mark_crossover(ax: plt.Axes, cross: Crossover | None) -> None:
    if cross is not None and cross.event is not None:
        ax.axvline(cross.event, color="black", ls="--", lw=1)
        when = f" (~{cross.hours:.1f} h)" if cross.hours is not None else ""
        ax.annotate(
            f"crossover: event {cross.event}{when}\n{cross.policy} < {cross.reference}",
            xy=(cross.event, 0.03),
            xycoords=("data", "axes fraction"),
            xytext=(6, 0),
            textcoords="offset points",
            va="bottom",
            fontsize=9,
        )
    elif cross is not None:
        missing = " and ".join(getattr(cross, "absent", ()))
        note = (
            f"no crossover computed:\n{missing} absent from the study"
            if missing
            else f"no crossover: {cross.policy} never stays\nsignificantly below {cross.reference}"
        )
        ax.text(
            0.98,
            0.03,
            note,
            transform=ax.transAxes,
            va="bottom",
            ha="right",
            fontsize=9,
        )


# --------------------------------------------------------------------------- Fig. 6a/c


def cumulative_regret(
    curves: pd.DataFrame,
    out_dir: str | Path,
    cross: Crossover | None = None,
    styles: Styles | None = None,
    title: str = "Mean cumulative regret",
    name: str = "cumulative_regret",
    changes: Sequence[Change] = (),
    min_runs: int | None = None,
) -> list[Path]:
    """Mean cumulative regret per policy vs event, 95% t bands over runs, crossover marked.

    The y axis is symlog (linear only near zero), so a policy whose regret stays near
    zero is as visible as one a hundred times higher. Where runs end at different
    events (task mode), the curves stop at the last event reached by
    ``min_runs_per_event`` runs (``min_runs``: the scenario's setting), and a panel
    below shows how many runs reached each event, so that no band is drawn from a few
    runs.
    """
    order = policy_order(curves)
    styles = styles or Styles(order)
    reached = reached_curves(curves, min_runs)
    if reached.cut:
        fig, (ax, left) = plt.subplots(
            2, 1, figsize=(8, 6.2), sharex=True, gridspec_kw={"height_ratios": [4, 1.3]}
        )
    else:
        fig, ax = plt.subplots(figsize=(8, 5))
    for policy in order:
        c = reached.curves[reached.curves[POLICY].astype(str) == policy]
        x, m, se, n = thin(
            c[EVENT].to_numpy(),
            c["cum_regret_mean"].to_numpy(),
            np.nan_to_num(c["cum_regret_se"].to_numpy()),
            c["n"].to_numpy(),
        )
        half = np.nan_to_num(t_factor(n)) * se
        colour, line = styles.colour(policy), styles.line(policy)
        ax.plot(x, m, color=colour, ls=line, lw=1.6, label=policy)
        ax.fill_between(x, np.maximum(m - half, 0), m + half, color=colour, alpha=0.2, lw=0)
    runs = reached.runs if reached.runs else (int(curves["n"].max()) if len(curves) else 0)
    ax.set_yscale("symlog", linthresh=symlog_threshold(curves["cum_regret_mean"].to_numpy()))
    ax.set_ylim(bottom=0)
    _mark_crossover(ax, cross)
    mark_changes(ax, _in_events(changes, curves))
    scope = f", events reached by {reached.min_runs}+ runs" if reached.cut else ""
    _frame(
        fig,
        ax,
        "" if reached.cut else "assignment event (index within run)",
        "cumulative regret (reward units, symlog)",
        f"{title} ({runs} runs, bands {LEVEL:.0%} CI{scope})",
    )
    if reached.cut:
        for policy in order:
            c = curves[curves[POLICY].astype(str) == policy]
            left.step(c[EVENT], c["n"], where="post", color=styles.colour(policy), lw=1.2)
        left.axhline(reached.min_runs, color="black", ls=":", lw=1)
        left.annotate(
            f"{reached.min_runs} runs: the statistics stop here",
            xy=(0.01, reached.min_runs),
            xycoords=("axes fraction", "data"),
            ha="left",
            va="bottom",
            fontsize=8,
        )
        left.set_ylim(0, runs * 1.05)
        left.set_ylabel("runs reaching\nthe event", fontsize=9)
        left.set_xlabel("assignment event (index within run)")
        left.grid(alpha=0.3)
    return save(fig, Path(out_dir), name)


def _in_events(changes: Sequence[Change], curves: pd.DataFrame) -> list[Change]:
    """Changes given in hours placed on the event axis (the first event at or after)."""
    if not changes or "hours_mean" not in curves.columns:
        return []
    first = curves[curves[POLICY] == curves[POLICY].iloc[0]]
    hours, events = first["hours_mean"].to_numpy(), first[EVENT].to_numpy()
    out = []
    for change in changes:
        k = int(np.searchsorted(hours, change.hours))
        if k < len(events):
            out.append(Change(float(events[k]), change.text))
    return out


def crossover_figure(
    curves: pd.DataFrame,
    out_dir: str | Path,
    cross: Crossover,
    styles: Styles | None = None,
    name: str = "crossover",
    min_runs: int | None = None,
) -> list[Path]:
    """The crossover pair's mean cumulative regret with the test's own +-z SE bands.

    These bands are the crossover statistic (mean + z SE of one policy below mean - z
    SE of the other from then on), not confidence intervals; the title says so.
    """
    styles = styles or Styles(policy_order(curves))
    reached = reached_curves(curves, min_runs)
    curves = reached.curves
    fig, ax = plt.subplots(figsize=(8, 5))
    z = cross.z
    for policy in (cross.policy, cross.reference):
        c = curves[curves[POLICY].astype(str) == policy]
        if not len(c):
            continue
        x, m, se = thin(
            c[EVENT].to_numpy(),
            c["cum_regret_mean"].to_numpy(),
            np.nan_to_num(c["cum_regret_se"].to_numpy()),
        )
        colour, line = styles.colour(policy), styles.line(policy)
        ax.plot(x, m, color=colour, ls=line, lw=1.6, label=policy)
        ax.fill_between(x, m - z * se, m + z * se, color=colour, alpha=0.2, lw=0)
    _mark_crossover(ax, cross)
    # symlog as in the regret figure: a static table's curve near 0 stays visible
    pair = curves[curves[POLICY].astype(str).isin((cross.policy, cross.reference))]
    ax.set_yscale("symlog", linthresh=symlog_threshold(pair["cum_regret_mean"].to_numpy()))
    ax.set_ylim(bottom=0)
    runs = int(curves["n"].max()) if len(curves) else 0
    _frame(
        fig,
        ax,
        "assignment event (index within run)",
        "cumulative regret (reward units, symlog)",
        f"Crossover test: {cross.policy} vs {cross.reference} ({runs} runs"
        + (f", events reached by {reached.min_runs}+ runs" if reached.cut else "")
        + ")\n"
        f"bands \u00b1{z:g} SE: the crossover criterion, not a confidence interval",
    )
    return save(fig, Path(out_dir), name)


# --------------------------------------------------------------------------- Fig. 6b/d


def regret_per_event(
    ledger: pd.DataFrame | None,
    out_dir: str | Path,
    result: AnovaResult | None = None,
    pairs: pd.DataFrame | None = None,
    level: float = LEVEL,
    name: str = "regret_per_event",
    runs: pd.DataFrame | None = None,
    styles: Styles | None = None,
) -> list[Path]:
    """Mean regret per event per policy with t CIs over runs, ANOVA and Tukey letters.

    One dot per policy at its mean with its interval, on a linear axis from zero, so
    that a mark's position is its value (a bar on a log axis has a length that means
    nothing). Policies are ranked from the lowest regret (top) down, and each row
    prints its mean, interval and Tukey letters, so that values too small to tell
    apart on the axis are still read exactly. ``runs`` is ``per_run(ledger)`` when the
    caller has it already (``ledger`` may then be None).
    """
    runs = per_run(ledger) if runs is None else runs
    table = run_mean_ci(ledger, level, runs)
    result = result if result is not None else anova(ledger, runs)
    pairs = pairs if pairs is not None else tukey(ledger, level, runs)
    letters = (
        compact_letters(dict(zip(table[POLICY], table["mean"], strict=True)), pairs)
        if len(pairs)
        else {}
    )
    table = table.sort_values("mean", kind="stable").reset_index(drop=True)
    styles = styles or Styles(list(table[POLICY]))
    fig, ax = plt.subplots(figsize=(6.5, 1.9 + 0.48 * len(table)))
    y = np.arange(len(table))
    means = table["mean"].to_numpy(dtype=float)
    low = np.nan_to_num(means - table["ci_low"].to_numpy(dtype=float))
    high = np.nan_to_num(table["ci_high"].to_numpy(dtype=float) - means)
    for yi, policy, m, lo, hi in zip(y, table[POLICY], means, low, high, strict=True):
        ax.errorbar(
            m,
            yi,
            xerr=[[lo], [hi]],
            fmt="o",
            ms=7,
            color=styles.colour(policy),
            ecolor=styles.colour(policy),
            capsize=4,
            lw=1.6,
        )
    top = float(np.nanmax(means + high)) if len(means) else 1.0
    top = top if np.isfinite(top) and top > 0 else 1.0
    bottom = min(0.0, float(np.nanmin(means - low))) if len(means) else 0.0
    margin = 0.04 * (top - bottom)
    ax.set_xlim(bottom - margin, top + margin)
    if bottom < 0:
        ax.axvline(0.0, color="black", lw=0.8)
    # each row's numbers in a column right of the axes, clear of every interval
    ax.annotate(
        f"mean [{level:.0%} CI]  Tukey",
        xy=(1.0, -0.5),
        xycoords=("axes fraction", "data"),
        xytext=(8, 0),
        textcoords="offset points",
        ha="left",
        va="center",
        fontsize=9,
        fontweight="bold",
    )
    for yi, policy, row in zip(y, table[POLICY], table.itertuples(index=False), strict=True):
        ci = (
            f"[{fmt(row.ci_low)}, {fmt(row.ci_high)}]"
            if np.isfinite(row.ci_low)
            else "(one run: no CI)"
        )
        letter = f"  {letters[policy]}" if policy in letters else ""
        ax.annotate(
            f"{fmt(row.mean)} {ci}{letter}",
            xy=(1.0, yi),
            xycoords=("axes fraction", "data"),
            xytext=(8, 0),
            textcoords="offset points",
            ha="left",
            va="center",
            fontsize=9,
            family="monospace",
        )
    ax.set_yticks(y, table[POLICY])
    ax.set_ylim(len(table) - 0.5, -0.5)  # the lowest regret on top
    ax.set_xlabel(f"mean regret per event (reward units; dot: mean over runs, bar: {level:.0%} CI)")
    anova_text = (
        f"ANOVA: F({result.df_between}, {result.df_within}) = {result.f:.4g}, "
        f"p {p_relation(result.p)}, \u03b7\u00b2 = {result.eta_squared:.3f}"
    )
    tukey_text = (
        "Tukey HSD: policies sharing a letter do not differ "
        f"(\u03b1 = {1 - level:.2g}); {int(pairs['significant'].sum())}/{len(pairs)} pairs differ"
        if len(pairs)
        else "Tukey HSD: not applicable"
    )
    runs_n = int(table["runs"].max()) if len(table) else 0
    ax.set_title(
        f"Mean regret per event, {level:.0%} CI over {runs_n} runs\n{anova_text}\n{tukey_text}",
        fontsize=10,
    )
    ax.grid(axis="x", alpha=0.3)
    return save(fig, Path(out_dir), name)


# --------------------------------------------------------------------------- Fig. 7


def single_run(
    ledger: pd.DataFrame,
    out_dir: str | Path,
    run: int | None = None,
    name: str = "single_run",
    styles: Styles | None = None,
    changes: Sequence[Change] = (),
) -> list[Path]:
    """One run's cumulative regret per policy, its choices of an asleep actor marked.

    At most ``MAX_MARKERS`` marks per policy (evenly spaced among its poor choices,
    the legend says how many stand for one), so thousands do not merge into a line.
    """
    if run is None:
        run = int(ledger[RUN].iloc[0])
    one = ledger[ledger[RUN] == run]
    use_hours = HOURS in one.columns
    order = policy_order(one)
    styles = styles or Styles(order)
    fig, ax = plt.subplots(figsize=(8, 5))
    thinned = False
    for policy in order:
        p = one[one[POLICY].astype(str) == policy].sort_values(EVENT)
        x = p[HOURS].to_numpy() if use_hours else p[EVENT].to_numpy()
        y = p[CUM_REGRET].to_numpy()
        colour, line = styles.colour(policy), styles.line(policy)
        xs, ys = thin(x, y)
        bad = np.flatnonzero(p[ASLEEP].to_numpy(dtype=bool)) if ASLEEP in p.columns else []
        # the policy's own count in its label: the marks alone may stand for many
        label = f"{policy}: {len(bad):,} asleep choices" if ASLEEP in p.columns else policy
        ax.plot(xs, ys, color=colour, ls=line, lw=1.5, label=label)
        if len(bad):
            step = max(1, -(-len(bad) // MAX_MARKERS))
            thinned = thinned or step > 1
            pick = bad[::step]
            ax.scatter(x[pick], y[pick], marker="x", s=20, color=colour, lw=0.9, zorder=3)
    if ASLEEP in one.columns:
        text = "\u00d7 a choice of an asleep /\noff-duty actor" + (
            f"\n(at most {MAX_MARKERS} \u00d7 per policy,\nevenly spaced among them)"
            if thinned
            else ""
        )
        ax.scatter([], [], marker="x", color="black", label=text)
    ax.set_yscale("symlog", linthresh=symlog_threshold(one[CUM_REGRET].to_numpy()))
    ax.set_ylim(bottom=0)
    if use_hours:
        mark_changes(ax, changes)
    xlabel = "mission time (hours)" if use_hours else "assignment event (index within run)"
    _frame(
        fig,
        ax,
        xlabel,
        "cumulative regret (reward units, symlog)",
        f"Run {run}: cumulative regret and poor choices",
    )
    return save(fig, Path(out_dir), name)
