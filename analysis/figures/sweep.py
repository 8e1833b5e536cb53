"""Sweep figures: crossover scaling (Fig. 8), final regret ratio per cell, regret curves
of every cell overlaid, and the swept quantity against the ratio and the crossover (the
regime map is ``analysis.figures.regimes``)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.ticker import FixedLocator, FuncFormatter, MaxNLocator, NullFormatter

from analysis.figures.style import LEVEL, Styles, legend_outside, plt, save, thin
from analysis.labels import (
    LINE_STYLES,
    cell_labels,
    field_name,
    label_columns,
    label_styles,
    parse_value,
    value_labels,
)
from analysis.stats import (
    DEFAULT_POLICY,
    DEFAULT_REFERENCE,
    SCALING_FACTORS,
    ScalingFit,
    scaling_fit,
    varying_factors,
)
from ledger.contract import CELL, EVENT, N_ACTORS, N_SUBTASKS, POLICY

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
        # Cells of one count but different other counts often cross at nearly the same
        # event: each group is shifted a little sideways so no point hides another
        # (the fitted lines stay at the true counts).
        xs_all = np.unique(cells[xcol].to_numpy(dtype=float))
        step = float(np.diff(xs_all).min()) if len(xs_all) > 1 else 1.0
        for i, level in enumerate(levels):
            colour = cmap(i / max(len(levels) - 1, 1))
            part = crossed if level is None else crossed[crossed[group_col] == level]
            part = part.sort_values(xcol)
            dodge = (i - (len(levels) - 1) / 2) * step * 0.07
            ax.scatter(
                part[xcol].to_numpy(dtype=float) + dodge,
                part["crossover"],
                color=colour,
                edgecolors="black",
                linewidths=0.4,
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
        if len(xs_all) <= 12:  # the grid's own counts, not 6, 10, 14 between them
            ax.set_xticks(xs_all, [f"{v:g}" for v in xs_all])
        else:
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, frameon=False)
    axes[0][0].set_ylabel("crossover (assignment event)")
    fig.suptitle(f"Crossover scaling: {fit.text()}", fontsize=10)
    fig.tight_layout()
    return save(fig, Path(out_dir), name)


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


#: labelled ticks of a ratio axis per decade, densest first; the first that labels
#: at least four ticks is used, so a narrow range still reads without guessing
_RATIO_SUBS = ((1.0, 2.0, 5.0), (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0))


def ratio_limits(values: np.ndarray) -> tuple[float, float]:
    """The limits of a log ratio axis: every positive value and 1 with some air."""
    finite = values[np.isfinite(values) & (values > 0)]
    lo = min(0.8, float(finite.min()) / 1.25) if len(finite) else 0.5
    hi = max(1.25, float(finite.max()) * 1.25) if len(finite) else 2.0
    return lo, hi


def ratio_ticks(lo: float, hi: float) -> list[float]:
    """Labelled ticks of a log ratio axis from ``lo`` to ``hi``.

    1-2-5 per decade; when that labels fewer than four ticks (a range of less than
    about one decade) the intermediate values too, so no point sits between two
    labels a factor of two apart.
    """
    decades = range(math.floor(math.log10(lo)), math.ceil(math.log10(hi)) + 1)
    ticks: list[float] = []
    for subs in _RATIO_SUBS:
        ticks = [
            float(f"{s * 10.0**d:.6g}") for d in decades for s in subs if lo <= s * 10.0**d <= hi
        ]
        if len(ticks) >= 4:
            break
    return ticks


def _log_ratio_axis(ax: plt.Axes, values: np.ndarray, axis: str = "y") -> None:
    """A log axis for ratios (0.5 and 2 equally far from 1), ticks as plain numbers."""
    lo, hi = ratio_limits(values)
    set_scale = ax.set_yscale if axis == "y" else ax.set_xscale
    set_lim = ax.set_ylim if axis == "y" else ax.set_xlim
    which = ax.yaxis if axis == "y" else ax.xaxis
    set_scale("log")
    set_lim(lo, hi)
    which.set_major_locator(FixedLocator(ratio_ticks(lo, hi)))
    which.set_minor_formatter(NullFormatter())
    which.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))


def relative_regret(
    cells: pd.DataFrame,
    out_dir: str | Path,
    policy: str = DEFAULT_POLICY,
    reference: str = DEFAULT_REFERENCE,
    swept: list[str] | None = None,
    name: str = "relative_regret",
) -> list[Path]:
    """Final mean cumulative regret of `policy` relative to `reference`, one point per cell.

    `cells` needs a `ratio` column (see stats.relative_row), and `ratio_lo`/`ratio_hi`
    for error bars (``ratio_interval``); the ratio axis is logarithmic, so 0.5 and 2
    lie equally far from 1. Points are labelled by the swept values (sweep.csv columns
    other than cell and the counts by default).
    """
    if swept is None:
        swept = label_columns(cells)
    styles = Styles([policy, reference])
    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(cells) + 2), 4.8))
    x = np.arange(len(cells))
    ratio = cells["ratio"].to_numpy(dtype=float)
    lo = (
        cells["ratio_lo"].to_numpy(dtype=float)
        if "ratio_lo" in cells
        else np.full_like(ratio, np.nan)
    )
    hi = (
        cells["ratio_hi"].to_numpy(dtype=float)
        if "ratio_hi" in cells
        else np.full_like(ratio, np.nan)
    )
    shown = np.r_[ratio, lo, hi]  # the axis limits come from these (ratio_limits)
    bottom, _ = ratio_limits(shown)
    # A log axis cannot show a bound at or below 0: that bar runs to the bottom of the
    # axes and ends in an arrowhead, rather than stopping at the point (which would
    # read as a tight bound).
    open_low = np.isfinite(ratio) & ~(lo > 0) & np.isfinite(lo)
    lo = np.where(lo > 0, lo, np.where(open_low, bottom, np.nan))
    below = np.nan_to_num(ratio, nan=1) < 1
    for mask, who in ((below, policy), (~below, reference)):
        if not mask.any():
            continue
        yerr = np.vstack([np.nan_to_num(ratio - lo)[mask], np.nan_to_num(hi - ratio)[mask]])
        ax.errorbar(
            x[mask],
            ratio[mask],
            yerr=yerr,
            fmt="o",
            color=styles.colour(who),
            capsize=4,
            lw=1.2,
            label=f"{policy} lower" if who == policy else f"{reference} lower or equal",
        )
    if open_low.any():
        ax.plot(
            x[open_low],
            np.full(open_low.sum(), bottom),
            "v",
            color="#555555",
            ms=6,
            clip_on=False,
            zorder=4,
            label="lower bound at or below 0",
        )
    for xi, r in zip(x, ratio, strict=True):
        # beside the point, on the side away from the reference line, so a ratio
        # near 1 is not printed across the dashed line
        up = math.isnan(r) or r >= 1
        ax.annotate(
            "n/a" if math.isnan(r) else f"{r:.2f}",
            xy=(xi, 1 if math.isnan(r) else r),
            xytext=(6, 2 if up else -2),
            textcoords="offset points",
            va="bottom" if up else "top",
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
    ax.set_xlim(-0.6, len(cells) - 0.4)
    ax.set_ylabel(f"final regret, {policy} / {reference} (log scale)")
    ax.set_xlabel(
        "sweep cell" + (f" ({' / '.join(field_name(c) for c in swept)})" if swept else "")
    )
    ax.set_title(
        f"Final mean cumulative regret of {policy} relative to {reference}\n"
        f"(error bars: {LEVEL:.0%} CI over paired runs, delta method)",
        fontsize=10,
    )
    _log_ratio_axis(ax, shown)
    legend_outside(ax, fontsize=9)
    ax.grid(axis="y", alpha=0.3, which="both")
    fit_tick_labels(fig, ax, flat)
    return save(fig, Path(out_dir), name)


def cell_styles(cells: pd.DataFrame | None, n: int) -> list[tuple[object, str]]:
    """A (colour, line style) per cell of a sweep's regret curves.

    A grid of two or more fields: the first field's value picks a colour-blind-safe
    colour and the others' a line style, so cells that differ in one field are told
    apart at a glance (15 shades of one colour map are not). Otherwise, or when the
    other fields have more values than there are line styles, a viridis shade per cell.
    """
    columns = label_columns(cells) if cells is not None and len(cells) == n else []
    if len(columns) >= 2:
        first = value_labels(cells[columns[0]].tolist())
        rest = cell_labels(cells, columns[1:], sep=", ")
        levels = list(dict.fromkeys(rest))
        if len(levels) <= len(LINE_STYLES):
            colours = label_styles(list(dict.fromkeys(first)))
            return [
                (colours[f][0], LINE_STYLES[levels.index(r)])
                for f, r in zip(first, rest, strict=True)
            ]
    cmap = plt.get_cmap("viridis")
    return [(cmap(i / max(n - 1, 1)), "-") for i in range(n)]


def overlaid_regret(
    curves: Sequence[tuple[str, pd.DataFrame]],
    out_dir: str | Path,
    policies: Sequence[str],
    name: str = "sweep_regret_curves",
    cells: pd.DataFrame | None = None,
) -> list[Path]:
    """Mean cumulative regret of ``policies`` in every cell, one panel per policy.

    ``curves``: (cell label, ``regret_curves`` of its ledger), in the order of the
    rows of ``cells`` (the sweep table, for ``cell_styles``). Cells share a style
    across panels; the y axis is symlog so the cells of small regret show beside
    those of large regret. Cells whose curves are the same (a policy that ignores the
    swept field) are drawn on top of each other, and the panel says how many.
    """
    policies = list(policies)
    fig, axes = plt.subplots(
        1, len(policies), figsize=(5.2 * len(policies) + 2.2, 4.6), sharey=True, squeeze=False
    )
    styles = cell_styles(cells, len(curves))
    top = 0.0
    for ax, policy in zip(axes[0], policies, strict=True):
        seen: set[bytes] = set()
        hidden = drawn = 0
        for (label, c), (colour, line) in zip(curves, styles, strict=True):
            one = c[c[POLICY].astype(str) == policy]
            if not len(one):
                continue
            x, m = thin(one[EVENT].to_numpy(), one["cum_regret_mean"].to_numpy())
            top = max(top, float(np.nanmax(m)))
            key = np.round(m.astype(float), 9).tobytes()
            hidden += key in seen
            seen.add(key)
            drawn += 1
            ax.plot(x, m, color=colour, ls=line, lw=1.4, label=label)
        if hidden:
            ax.text(
                0.98,
                0.03,
                f"{hidden} of {drawn} cells repeat another cell's curve\n(drawn on top of it)",
                transform=ax.transAxes,
                ha="right",
                va="bottom",
                fontsize=8,
                color="#444444",
            )
        ax.set_title(policy, fontsize=10)
        ax.set_xlabel("assignment event")
        ax.set_xlim(left=0)
        ax.grid(alpha=0.3)
    # a power of ten, so the first log tick is the threshold itself and is not
    # printed on top of the "0" a fraction of a decade below it
    linthresh = 10.0 ** math.floor(math.log10(max(top / 1000, 1e-6)))
    axes[0][0].set_yscale("symlog", linthresh=linthresh)
    axes[0][0].set_ylim(bottom=0)
    axes[0][0].set_ylabel("mean cumulative regret (symlog)")
    fig.suptitle("Cumulative regret of every sweep cell", fontsize=11)
    # the subplots are spaced before the legend is added: a long legend outside the
    # axes is then part of the saved box (save) and does not squeeze them
    fig.tight_layout()
    legend_outside(axes[0][-1], fontsize=8, title="cell")
    return save(fig, Path(out_dir), name)


def numeric_values(column: pd.Series) -> np.ndarray | None:
    """A swept field's values as numbers, or None when any is not a number."""
    values = [parse_value(v) for v in column]
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return np.asarray(values, dtype=float)
    return None


#: at most this many lines (combinations of the other swept fields) in a swept-quantity panel
_MAX_LINES = 12


def swept_quantity(
    cells: pd.DataFrame,
    out_dir: str | Path,
    policy: str = DEFAULT_POLICY,
    reference: str = DEFAULT_REFERENCE,
    name: str = "sweep_quantity",
) -> list[Path]:
    """Each numeric swept field against the final ratio (with error bars) and the crossover.

    Cells that share the field's value but differ in another field are separate points
    (a line per value of the other fields; with more than ``_MAX_LINES`` of those, or a
    sampled design where each cell is its own, one point a cell in one colour). Nothing is written (``[]``) when no swept
    field is a number. Cells without a ``crossover`` column (a sweep that kept runs
    only: none was computed) get the ratio's row alone.
    """
    columns = label_columns(cells)
    numeric = {c: v for c in columns if (v := numeric_values(cells[c])) is not None}
    if not numeric:
        return []
    crossed = "crossover" in cells
    fig, axes = plt.subplots(
        2 if crossed else 1,
        len(numeric),
        figsize=(5.0 * len(numeric) + 2.0, 7.2 if crossed else 4.0),
        squeeze=False,
        sharex="col",
    )
    ratio = cells["ratio"].to_numpy(dtype=float)
    lo = cells.get("ratio_lo", pd.Series(np.nan, index=cells.index)).to_numpy(dtype=float)
    hi = cells.get("ratio_hi", pd.Series(np.nan, index=cells.index)).to_numpy(dtype=float)
    cross = cells["crossover"].to_numpy(dtype=float) if crossed else None
    bottom, _ = ratio_limits(np.r_[ratio, lo, hi])
    cmap = plt.get_cmap("viridis")
    for j, (column, x) in enumerate(numeric.items()):
        # a seed is a label, not a quantity: a line between seeds would suggest a trend
        fmt = "o" if field_name(column).endswith("seed") else "o-"
        others = [c for c in columns if c != column]
        keys = cell_labels(cells, others, sep=", ") if others else [""] * len(cells)
        levels = list(dict.fromkeys(keys))
        if len(levels) > _MAX_LINES or len(levels) == len(cells) > 1:
            # a sampled design (every cell its own combination of the other fields) or
            # many combinations: one point a cell, one colour, no legend (a line or a
            # legend entry per cell was 64 labels over the panels)
            keys, levels, fmt = [""] * len(cells), [""], "o"
        for i, level in enumerate(levels):
            mask = np.array([k == level for k in keys])
            order = np.argsort(x[mask])
            colour = cmap(i / max(len(levels) - 1, 1)) if len(levels) > 1 else "#0072B2"
            xs = x[mask][order]
            r, rl, rh = ratio[mask][order], lo[mask][order], hi[mask][order]
            # a bound at or below 0 runs to the bottom of the log axis (as relative_regret)
            rl = np.where(rl > 0, rl, np.where(np.isfinite(rl), bottom, np.nan))
            yerr = np.vstack([np.nan_to_num(r - rl), np.nan_to_num(rh - r)])
            axes[0][j].errorbar(
                xs, r, yerr=yerr, fmt=fmt, color=colour, capsize=4, lw=1.2, label=level or None
            )
            if cross is not None:
                cx = cross[mask][order]
                ok = np.isfinite(cx)
                axes[1][j].plot(xs[ok], cx[ok], fmt, color=colour, lw=1.2)
                if (~ok).any():
                    axes[1][j].plot(xs[~ok], np.zeros((~ok).sum()), "v", color="#D55E00", ms=7)
        axes[0][j].axhline(1.0, color="black", lw=1, ls="--")
        _log_ratio_axis(axes[0][j], np.r_[ratio, lo, hi])
        axes[0][j].grid(alpha=0.3, which="both")
        axes[-1][j].set_xlabel(field_name(column))
        if np.all(x == np.round(x)):  # counts and seeds: no ticks at 2.5
            axes[-1][j].xaxis.set_major_locator(MaxNLocator(integer=True))
        if cross is not None:
            axes[1][j].grid(alpha=0.3)
            top = float(np.nanmax(cross)) if np.isfinite(cross).any() else 1.0
            axes[1][j].set_ylim(bottom=-0.05 * max(1.0, top))
        if len(levels) > 1:
            legend_outside(axes[0][j], fontsize=8)
    axes[0][0].set_ylabel(f"final regret ratio\n{policy} / {reference} (log)")
    if cross is not None:
        axes[1][0].set_ylabel("crossover (event)\n\u25bc: never crossed")
    fig.suptitle(
        f"Swept quantity vs final regret ratio ({LEVEL:.0%} CI, paired runs)"
        + (" and crossover" if cross is not None else ""),
        fontsize=11,
    )
    fig.tight_layout()
    return save(fig, Path(out_dir), name)
