"""The study's figures (6a-d, 5, 7, 8) and a sensitivity bar chart, from CSV results only.

Every figure is written as PNG and SVG; functions return the paths they wrote.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")  # files only: no display is assumed (CI, remote runs)

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from analysis.contract import (
    ACTOR,
    ASLEEP,
    CELL,
    CUM_REGRET,
    EVENT,
    HOURS,
    LOCATION,
    N_ACTORS,
    N_SUBTASKS,
    POLICY,
    RUN,
)
from analysis.digest import cell_digests, digest_frame, read_digest  # noqa: E402
from analysis.labels import cell_labels, field_name, label_columns  # noqa: E402
from analysis.load import (  # noqa: E402
    is_sweep,
    load_trace,
    trace_file,
)
from analysis.stats import (  # noqa: E402
    DEFAULT_POLICY,
    DEFAULT_REFERENCE,
    DEFAULT_Z,
    SCALING_FACTORS,
    AnovaResult,
    Crossover,
    ScalingFit,
    anova,
    cell_crossover_row,
    compact_letters,
    crossover,
    p_relation,
    per_run,
    policy_order,
    relative_row,
    run_mean_ci,
    scaling_fit,
    summary_table,
    tukey,
    varying_factors,
)

if TYPE_CHECKING:
    from analysis.report import Report

# Fixed colours for the known policies so every figure (and every study) agrees;
# unknown labels get a stable colour from their name.
POLICY_COLOURS = {
    "random": "#7f7f7f",
    "uninformed_static": "#ff7f0e",
    "informed_static": "#2ca02c",
    "linucb_hybrid": "#1f77b4",
    "linucb_disjoint": "#17becf",
    "klempucb": "#d62728",
    "thompson": "#9467bd",
    "greedy": "#8c564b",
    "oracle": "#000000",
}
_FALLBACK = plt.get_cmap("tab20").colors
LOCATION_COLOURS = {
    "sleeping": "#3b4cc0",
    "off_duty": "#3b4cc0",
    "habitat": "#b0d7a8",
    "on_duty": "#b0d7a8",
    "eva": "#f4a582",
}


def policy_colour(policy: str) -> str | tuple:
    if policy in POLICY_COLOURS:
        return POLICY_COLOURS[policy]
    return _FALLBACK[zlib.crc32(policy.encode()) % len(_FALLBACK)]


def _save(fig: plt.Figure, out_dir: Path, name: str) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / f"{name}.png", out_dir / f"{name}.svg"]
    # the tight box is measured once (a full draw) and used for both files
    box = fig.get_tightbbox().padded(plt.rcParams["savefig.pad_inches"])
    fig.savefig(paths[0], dpi=150, bbox_inches=box)
    # no date and fixed element ids: the same ledger gives the same bytes, so
    # figures can be compared (and kept under version control) like the ledger
    with plt.rc_context({"svg.hashsalt": name}):
        fig.savefig(paths[1], bbox_inches=box, metadata={"Date": None})
    plt.close(fig)
    return paths


def _save_regret_axes(
    fig: plt.Figure, ax: plt.Axes, xlabel: str, title: str, path: Path
) -> list[Path]:
    """The cumulative-regret figures' shared frame (labels, grid, legend outside, origin)."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel("cumulative regret (reward units)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False)
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    return _save(fig, path.parent, path.name)


# --------------------------------------------------------------------------- Fig. 6a/c


def cumulative_regret(
    curves: pd.DataFrame,
    out_dir: str | Path,
    cross: Crossover | None = None,
    z: float = DEFAULT_Z,
    title: str = "Mean cumulative regret",
    name: str = "cumulative_regret",
) -> list[Path]:
    """Mean cumulative regret per policy vs event, bands of +-z SE, crossover marked."""
    fig, ax = plt.subplots(figsize=(8, 5))
    for policy in policy_order(curves):
        c = curves[curves[POLICY].astype(str) == policy]
        x, m = c[EVENT].to_numpy(), c["cum_regret_mean"].to_numpy()
        se = np.nan_to_num(c["cum_regret_se"].to_numpy())
        colour = policy_colour(policy)
        ax.plot(x, m, color=colour, lw=1.6, label=policy)
        ax.fill_between(x, m - z * se, m + z * se, color=colour, alpha=0.2, lw=0)
    runs = int(curves["n"].max()) if len(curves) else 0
    if cross is not None and cross.event is not None:
        ax.axvline(cross.event, color="black", ls="--", lw=1)
        when = f" (~{cross.hours:.1f} h)" if cross.hours is not None else ""
        ax.annotate(
            f"crossover: event {cross.event}{when}\n{cross.policy} < {cross.reference}",
            xy=(cross.event, 0.95),
            xycoords=("data", "axes fraction"),
            xytext=(6, 0),
            textcoords="offset points",
            va="top",
            fontsize=9,
        )
    elif cross is not None:
        ax.text(
            0.02,
            0.97,
            f"no crossover: {cross.policy} never stays\nsignificantly below {cross.reference}",
            transform=ax.transAxes,
            va="top",
            fontsize=9,
        )
    return _save_regret_axes(
        fig,
        ax,
        "assignment event (index within run)",
        f"{title} ({runs} runs, bands \u00b1{z:g} SE)",
        Path(out_dir) / name,
    )


# --------------------------------------------------------------------------- Fig. 6b/d


def regret_per_event(
    ledger: pd.DataFrame | None,
    out_dir: str | Path,
    result: AnovaResult | None = None,
    pairs: pd.DataFrame | None = None,
    level: float = 0.95,
    name: str = "regret_per_event",
    runs: pd.DataFrame | None = None,
) -> list[Path]:
    """Mean regret per event per policy with t CIs over runs, ANOVA and Tukey letters.

    ``runs`` is ``per_run(ledger)`` when the caller has it already (``ledger`` may
    then be None).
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
    fig, ax = plt.subplots(figsize=(max(5.0, 1.3 * len(table) + 2), 4.8))
    x = np.arange(len(table))
    means = table["mean"].to_numpy()
    low = np.nan_to_num(means - table["ci_low"].to_numpy())
    high = np.nan_to_num(table["ci_high"].to_numpy() - means)
    colours = [policy_colour(p) for p in table[POLICY]]
    ax.bar(x, means, color=colours, alpha=0.85, width=0.6)
    ax.errorbar(x, means, yerr=[low, high], fmt="none", ecolor="black", capsize=5, lw=1.2)
    top = float(np.nanmax(means + high)) if len(means) else 1.0
    for xi, policy, m, h in zip(x, table[POLICY], means, high, strict=True):
        if policy in letters:
            ax.text(xi, m + h + 0.02 * top, letters[policy], ha="center", va="bottom", fontsize=10)
    ax.set_xticks(x, table[POLICY], rotation=20, ha="right")
    ax.set_ylabel("mean regret per event (reward units)")
    ax.set_ylim(0, top * 1.25)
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
    ax.text(0.02, 0.97, f"{anova_text}\n{tukey_text}", transform=ax.transAxes, va="top", fontsize=9)
    runs = int(table["runs"].max()) if len(table) else 0
    ax.set_title(f"Mean regret per event, {level:.0%} CI over {runs} runs")
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, Path(out_dir), name)


# --------------------------------------------------------------------------- Fig. 7


def single_run(
    ledger: pd.DataFrame,
    out_dir: str | Path,
    run: int | None = None,
    name: str = "single_run",
) -> list[Path]:
    """One run's cumulative regret per policy, with each choice of an asleep actor marked."""
    if run is None:
        run = int(ledger[RUN].iloc[0])
    one = ledger[ledger[RUN] == run]
    use_hours = HOURS in one.columns
    fig, ax = plt.subplots(figsize=(8, 5))
    marked = False
    for policy in policy_order(one):
        p = one[one[POLICY].astype(str) == policy].sort_values(EVENT)
        x = p[HOURS].to_numpy() if use_hours else p[EVENT].to_numpy()
        colour = policy_colour(policy)
        ax.plot(x, p[CUM_REGRET].to_numpy(), color=colour, lw=1.5, label=policy)
        if ASLEEP in p.columns:
            bad = p[ASLEEP].to_numpy(dtype=bool)
            if bad.any():
                marked = True
                ax.scatter(
                    x[bad], p[CUM_REGRET].to_numpy()[bad], marker="x", s=22, color=colour, lw=1
                )
    if marked:
        ax.scatter([], [], marker="x", color="black", label="asleep / off-duty actor chosen")
    xlabel = "mission time (hours)" if use_hours else "assignment event (index within run)"
    title = f"Run {run}: cumulative regret and poor choices"
    return _save_regret_axes(fig, ax, xlabel, title, Path(out_dir) / name)


# --------------------------------------------------------------------------- Fig. 5

_TRACE_PANELS = (
    ("time_awake", "time awake (h)"),
    ("time_in_location", "time in location (h)"),
    ("time_since_food", "time since food (h)"),
    ("stress", "stress (units)"),
)


def actor_trace(
    trace: pd.DataFrame,
    out_dir: str | Path,
    actor: str | None = None,
    run: int | None = None,
    name: str = "actor_trace",
) -> list[Path]:
    """One actor's state variables over a run, location shaded behind every panel."""
    if run is None and RUN in trace.columns:
        run = int(trace[RUN].iloc[0])
    one = trace if run is None else trace[trace[RUN] == run]
    if actor is None:
        actor = str(one[ACTOR].iloc[0])
    one = one[one[ACTOR].astype(str) == actor].sort_values(HOURS)
    panels = [(c, label) for c, label in _TRACE_PANELS if c in one.columns]
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 1.7 * len(panels) + 1), sharex=True)
    axes = np.atleast_1d(axes)
    hours = one[HOURS].to_numpy()
    spans = []
    if LOCATION in one.columns and len(one):
        loc = one[LOCATION].astype(str).to_numpy()
        change = np.flatnonzero(loc[1:] != loc[:-1]) + 1
        starts = np.r_[0, change]
        ends = np.r_[change, len(loc) - 1]
        spans = [(hours[s], hours[e], loc[s]) for s, e in zip(starts, ends, strict=True)]
    for ax, (column, label) in zip(axes, panels, strict=True):
        for start, end, where in spans:
            ax.axvspan(start, end, color=LOCATION_COLOURS.get(where, "#dddddd"), alpha=0.25, lw=0)
        # Samples of quantities that grow or decay continuously: join them linearly.
        ax.plot(hours, one[column].to_numpy(), color="black", lw=1.2)
        ax.set_ylabel(label, fontsize=9)
        ax.grid(alpha=0.3)
    seen = list(dict.fromkeys(where for *_, where in spans))
    handles = [
        plt.Rectangle((0, 0), 1, 1, color=LOCATION_COLOURS.get(w, "#dddddd"), alpha=0.4)
        for w in seen
    ]
    if handles:
        axes[0].legend(
            handles,
            seen,
            ncol=len(seen),
            loc="lower left",
            bbox_to_anchor=(0, 1.0),
            frameon=False,
            fontsize=9,
        )
    axes[-1].set_xlabel("mission time (hours)")
    fig.suptitle(f"State of {actor}" + (f" in run {run}" if run is not None else ""), y=1.0)
    fig.tight_layout()
    return _save(fig, Path(out_dir), name)


# --------------------------------------------------------------------------- Fig. 8


_FACTOR_LABELS = {N_ACTORS: "number of actors", N_SUBTASKS: "number of subtask types"}


def scaling(
    cells: pd.DataFrame,
    out_dir: str | Path,
    fit: ScalingFit | None = None,
    name: str = "crossover_scaling",
    factors: Sequence[str] | None = None,
) -> list[Path]:
    """Crossover event vs each count that varies (actors, subtask types), with the linear fit.

    One panel per count in `factors` (default: those that differ between cells).
    """
    factors = list(varying_factors(cells) if factors is None else factors)
    if not factors:
        raise ValueError(
            f"{' and '.join(SCALING_FACTORS)} are the same in every cell: nothing to scale against"
        )
    fit = fit if fit is not None else scaling_fit(cells, factors)
    fig, axes = plt.subplots(
        1, len(factors), figsize=(5.5 * len(factors), 4.5), sharey=True, squeeze=False
    )
    crossed = cells[np.isfinite(cells["crossover"].to_numpy(dtype=float))]
    never = cells[~np.isfinite(cells["crossover"].to_numpy(dtype=float))]
    cmap = plt.get_cmap("viridis")
    for ax, xcol in zip(axes[0], factors, strict=True):
        # Points of the same other count share a colour (and a fitted line).
        group_col = next(f for f in SCALING_FACTORS if f != xcol)
        levels = sorted(cells[group_col].unique()) if group_col in cells else [None]
        for i, level in enumerate(levels):
            colour = cmap(i / max(len(levels) - 1, 1))
            part = crossed if level is None else crossed[crossed[group_col] == level]
            part = part.sort_values(xcol)
            ax.scatter(
                part[xcol],
                part["crossover"],
                color=colour,
                s=40,
                zorder=3,
                label=f"{group_col} = {level}" if level is not None else None,
            )
            if np.isfinite(fit.a):
                xs = np.linspace(cells[xcol].min(), cells[xcol].max(), 50)
                b = 0.0 if math.isnan(fit.b) else fit.b
                c = 0.0 if math.isnan(fit.c) else fit.c
                other = 0.0 if level is None else level
                na, ns = (xs, other) if xcol == N_ACTORS else (other, xs)
                ax.plot(xs, fit.a + b * na + c * ns, color=colour, lw=1, ls="--")
        if len(never):
            ymax = crossed["crossover"].max() if len(crossed) else 1.0
            ax.scatter(
                never[xcol],
                np.full(len(never), ymax * 1.08),
                marker="^",
                color="red",
                s=40,
                label="never crossed (plotted at top)",
            )
        ax.set_xlabel(_FACTOR_LABELS[xcol])
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, frameon=False)
    axes[0][0].set_ylabel("crossover (assignment event)")
    fig.suptitle(f"Crossover scaling: {fit.text()}", fontsize=10)
    fig.tight_layout()
    return _save(fig, Path(out_dir), name)


def tick_labels_overlap(fig: plt.Figure, ax: plt.Axes, angle: float) -> bool:
    """Whether neighbouring x tick labels would overlap (the canvas must be drawn).

    Horizontal labels: their boxes intersect. Rotated labels are parallel strips;
    their axis-aligned boxes overlap long before the text does, so compare the gap
    between strips (tick spacing times sin(angle)) with the text's line height.
    """
    labels = [t for t in ax.get_xticklabels() if t.get_text()]
    if len(labels) < 2:
        return False
    if angle == 0:
        boxes = [t.get_window_extent() for t in labels]
        return any(a.overlaps(b) for a, b in zip(boxes, boxes[1:], strict=False))
    xs = np.sort(ax.transData.transform([(t.get_position()[0], 0) for t in labels])[:, 0])
    spacing = float(np.diff(xs).min())
    lines = max(t.get_text().count("\n") + 1 for t in labels)
    # 1.2 line spacing plus a little air between neighbours.
    height = lines * labels[0].get_fontsize() * 1.3 * fig.dpi / 72
    return spacing * math.sin(math.radians(angle)) < height


def fit_tick_labels(fig: plt.Figure, ax: plt.Axes, flat: Sequence[str] | None = None) -> float:
    """Rotate the x tick labels until neighbours no longer overlap; returns the angle used.

    Tried in turn: horizontal, 35 degrees, vertical. Rotated labels are anchored at
    their right end so each still points at its tick. Stacked (multi-line) labels
    read badly when rotated: `flat` gives one-line versions to use then.
    """
    ticks = ax.get_xticks()
    current = ax.get_xticklabels()
    stacked = [t.get_text() for t in current]
    size = current[0].get_fontsize() if current else None
    angle = 0.0
    for angle in (0.0, 35.0, 90.0):
        texts = stacked if angle == 0 or flat is None else list(flat)
        # set_xticks, not Text.set_text: the tick formatter would redraw the old text.
        ax.set_xticks(
            ticks,
            texts,
            fontsize=size,
            rotation=angle,
            ha="center" if angle == 0 else "right",
            va="top" if angle == 0 else "center",
            rotation_mode="default" if angle == 0 else "anchor",
        )
        fig.canvas.draw()
        if not tick_labels_overlap(fig, ax, angle):
            break
    return angle


def relative_regret(
    cells: pd.DataFrame,
    out_dir: str | Path,
    policy: str = DEFAULT_POLICY,
    reference: str = DEFAULT_REFERENCE,
    swept: list[str] | None = None,
    name: str = "relative_regret",
) -> list[Path]:
    """Final mean cumulative regret of `policy` relative to `reference`, one bar per cell.

    `cells` needs a `ratio` column (see stats.relative_row); bars are labelled
    by the swept values (sweep.csv columns other than cell and the counts by default).
    """
    if swept is None:
        swept = label_columns(cells)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(cells) + 2), 4.8))
    x = np.arange(len(cells))
    ratio = cells["ratio"].to_numpy(dtype=float)
    colours = [
        policy_colour(policy) if r < 1 else policy_colour(reference)
        for r in np.nan_to_num(ratio, nan=1)
    ]
    ax.bar(x, np.nan_to_num(ratio), color=colours, width=0.6, alpha=0.85)
    for xi, r in zip(x, ratio, strict=True):
        ax.text(
            xi,
            (0 if math.isnan(r) else r) + 0.01,
            "n/a" if math.isnan(r) else f"{r:.2f}",
            ha="center",
            va="bottom",
            fontsize=8,
        )
    ax.axhline(1.0, color="black", lw=1, ls="--", label=f"equal to {reference}")
    # One line per swept field (all named in the axis label); only plain numbers get
    # their field name, so long labels of lists and mappings are not made longer.
    if swept:
        ticks = cell_labels(cells, swept, names="scalars")
        flat = cell_labels(cells, swept, sep=" | ", names="scalars")
    else:
        ticks = flat = [str(c) for c in cells[CELL]]
    ax.set_xticks(x, ticks, fontsize=8)
    ax.set_ylabel(f"final regret, {policy} / {reference}")
    ax.set_xlabel(
        "sweep cell" + (f" ({' / '.join(field_name(c) for c in swept)})" if swept else "")
    )
    ax.set_title(f"Final mean cumulative regret of {policy} relative to {reference}")
    ax.legend(frameon=False, fontsize=9)
    ax.grid(axis="y", alpha=0.3)
    ax.set_ylim(0, max(1.2, float(np.nanmax(ratio)) * 1.15 if np.isfinite(ratio).any() else 1.2))
    fit_tick_labels(fig, ax, flat)
    return _save(fig, Path(out_dir), name)


# --------------------------------------------------------------------------- driver


def write_figures(
    result_dir: str | Path,
    out_dir: str | Path | None = None,
    policy: str = DEFAULT_POLICY,
    reference: str = DEFAULT_REFERENCE,
    z: float = DEFAULT_Z,
    ledger: pd.DataFrame | None = None,
    report: Report | None = None,
) -> list[Path]:
    """Write every figure that applies to a study or sweep folder (default: <dir>/figures).

    A study's ledger is read a group of runs at a time (``analysis.digest``);
    ``ledger`` (at least ``DIGEST_COLUMNS``): the same when the caller already has it
    in memory. ``report``: ``analyze``'s result for the same ledger, whose digest and
    tests are then reused rather than computed again.
    """
    result_dir = Path(result_dir)
    out = Path(out_dir) if out_dir is not None else result_dir / "figures"
    if is_sweep(result_dir):
        return _sweep_figures(result_dir, out, policy, reference, z)
    if report is not None and report.digest is not None:
        digest, result, pairs = report.digest, report.anova, report.tukey
    else:
        digest = digest_frame(ledger) if ledger is not None else read_digest(result_dir)
        result, pairs = None, None
    cross = report.crossover if report is not None else None
    if cross is None or (cross.policy, cross.reference, cross.z) != (policy, reference, z):
        cross = crossover(digest.curves, policy, reference, z)
    paths = cumulative_regret(digest.curves, out, cross, z)
    paths += regret_per_event(None, out, result, pairs, runs=digest.runs)
    paths += single_run(digest.first_run, out)
    if result_dir.is_dir() and trace_file(result_dir) is not None:
        paths += actor_trace(load_trace(result_dir), out)
    return paths


def _sweep_figures(
    result_dir: Path, out: Path, policy: str, reference: str, z: float
) -> list[Path]:
    rows = []
    for cell, digest in cell_digests(result_dir):
        row = cell_crossover_row(None, cell, policy, reference, z, curves=digest.curves)
        row.update(relative_row(summary_table(None, runs=digest.runs), policy, reference))
        rows.append(row)
    cells = pd.DataFrame(rows)
    paths: list[Path] = []
    # A sweep over anything but the counts has nothing to plot against them.
    factors = varying_factors(cells)
    if factors:
        paths += scaling(cells, out, factors=factors)
    paths += relative_regret(cells, out, policy, reference)
    return paths
