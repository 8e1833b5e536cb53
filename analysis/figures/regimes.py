"""The regime map of a sweep: which policy wins each cell by the primary metric, and by
how much (``sweep.csv``'s result columns, ``analysis.regimes``)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib.colors
import numpy as np
import pandas as pd
from matplotlib.ticker import FuncFormatter, NullFormatter

from analysis.figures.style import LEVEL, plt, save
from analysis.figures.sweep import fit_tick_labels, numeric_values
from analysis.labels import field_name, label_styles, value_labels
from ledger.contract import TIE

#: how a tie is drawn in the regime map: neither policy's colour
_TIE_COLOUR = "#bdbdbd"
#: a tie's mark, one per pair of policies that tie somewhere in the map
_TIE_MARKERS = ("X", "P", "D", "s", "v")
#: at most this many cells get their paired difference written beside them
_ANNOTATE_MAX = 40


def _positions(
    column: pd.Series, log: bool | None = None
) -> tuple[np.ndarray, list[float] | None, list[str] | None, bool]:
    """(x of each cell, tick positions, tick labels, log axis) of one swept field: its
    numbers, else its values in order. ``log``: the scale the field was sampled on
    (None: a log axis when the numbers are positive and span a decade or more)."""
    x = numeric_values(column)
    if x is not None and np.isfinite(x).all():
        positive = bool((x > 0).all())
        if log is None:
            log = positive and float(x.max()) / float(x.min()) >= 10
        log = bool(log and positive)
        distinct = np.unique(x)
        # a grid's few values are its ticks; sampled values (each once) get the locator's
        ticks = list(distinct) if len(distinct) <= 8 and len(distinct) < len(x) else None
        return x, ticks, [f"{v:g}" for v in distinct] if ticks else None, log
    labels = value_labels(column.tolist())
    order = list(dict.fromkeys(labels))
    return (
        np.array([order.index(s) for s in labels], dtype=float),
        list(range(len(order))),
        order,
        False,
    )


def _plain_log_label(value: float, _pos: int = 0) -> str:
    """A log axis' tick as plain text (2, 5, 10, 20, not 2 x 10^0); other minor ticks blank."""
    if value <= 0:
        return ""
    lead = round(value / 10 ** math.floor(math.log10(value)), 6)
    return f"{value:g}" if lead in (1, 2, 5) else ""


def _set_axis(ax: plt.Axes, which: str, ticks, labels, log: bool) -> None:
    axis = getattr(ax, f"{which}axis")
    if log:
        (ax.set_xscale if which == "x" else ax.set_yscale)("log")
        axis.set_major_formatter(FuncFormatter(_plain_log_label))
        axis.set_minor_formatter(FuncFormatter(_plain_log_label))
    if ticks is not None:
        (ax.set_xticks if which == "x" else ax.set_yticks)(ticks, labels)
        if log:
            axis.set_minor_formatter(NullFormatter())


def _symlog_threshold(values: np.ndarray) -> float | None:
    """The linear range of a symlog axis for ``values`` when their sizes span more than
    a factor of 20 (a round number near the smaller sizes), else None (a linear axis)."""
    size = np.abs(values[np.isfinite(values) & (values != 0)])
    if len(size) < 2 or size.max() <= 20 * np.percentile(size, 25):
        return None
    low = float(np.percentile(size, 25))
    return float(10 ** math.floor(math.log10(low)))


def regimes(
    table: pd.DataFrame,
    out_dir: str | Path,
    fields: Sequence[str],
    name: str = "regimes",
    log_scales: dict[str, bool] | None = None,
) -> list[Path]:
    """The regime map: which policy wins each cell by the primary metric, and by how much.

    ``table``: sweep.csv with its result columns (``analysis.regimes``); ``fields``: the
    swept fields that vary. Two fields: the cells placed by their values, coloured by
    winner (grey: a tie, the paired 95% interval of the best against the second best
    holding 0), beside the same cells coloured by the paired difference of the compared
    policy from the reference. One or more than two: that difference against each field,
    with its interval, coloured by winner. ``log_scales``: field -> whether it was sampled
    on a log scale (``sweep.ranges``), its axis' scale. Nothing is written (``[]``)
    without fields.
    """
    fields = list(fields)
    scales = log_scales or {}
    if not fields or not len(table):
        return []
    winners = table["winner"].astype(str).to_numpy()
    policies = [p for p in dict.fromkeys(table["best"].astype(str))]
    styles = label_styles(sorted(set(policies) | set(table["runner_up"].astype(str)) - {""}))
    colours = np.array([_TIE_COLOUR if w == TIE else styles[w][0] for w in winners], dtype=object)
    diff = table["difference"].to_numpy(dtype=float)
    lo = table["difference_ci_low"].to_numpy(dtype=float)
    hi = table["difference_ci_high"].to_numpy(dtype=float)
    compared, reference = str(table["compared"].iloc[0]), str(table["reference"].iloc[0])
    metric = str(table["primary"].iloc[0])
    words = {
        "regret": "final regret",
        "reward": "total reward",
        "tasks_completed": "tasks completed",
    }
    what = f"{compared} \u2212 {reference}, {words.get(metric, metric)} (paired, per run)"
    handles = [
        plt.Line2D([], [], marker="o", ls="", color=styles[p][0], ms=8, label=f"{p} wins")
        for p in dict.fromkeys(w for w in winners if w != TIE)
    ]
    # a tie names its pair: with three policies the two learners may tie each other
    # while both beat the reference, which one grey mark would read as a tie with it
    pairs = np.array(
        [
            " ~ ".join(sorted((str(b), str(r)))) if w == TIE else ""
            for w, b, r in zip(winners, table["best"], table["runner_up"], strict=True)
        ],
        dtype=object,
    )
    tie_marks = {
        pair: _TIE_MARKERS[k % len(_TIE_MARKERS)]
        for k, pair in enumerate(dict.fromkeys(p for p in pairs if p))
    }
    for pair, marker in tie_marks.items():
        handles.append(
            plt.Line2D(
                [],
                [],
                marker=marker,
                ls="",
                color=_TIE_COLOUR,
                mec="black",
                ms=8,
                label=f"tie: {pair}\n(95% CI of their difference holds 0)",
            )
        )
    tie = winners == TIE

    def winner_marks(ax: plt.Axes, x: np.ndarray, y: np.ndarray, size: float) -> None:
        """Each cell at (x, y): a dot in its winner's colour, a tie by its pair's mark."""
        edge = 0.5 if size > 60 else 0.4
        ax.scatter(
            x[~tie],
            y[~tie],
            c=list(colours[~tie]),
            s=size,
            edgecolors="black",
            linewidths=edge,
            zorder=3,
        )
        for pair, marker in tie_marks.items():
            mine = pairs == pair
            ax.scatter(
                x[mine],
                y[mine],
                c=_TIE_COLOUR,
                marker=marker,
                s=size * 1.25,
                edgecolors="black",
                linewidths=edge + 0.1,
                zorder=3,
            )

    if len(fields) == 2:
        fig, axes = plt.subplots(1, 2, figsize=(12.5, 5.2), squeeze=False)
        (xs, xt, xl, xlog), (ys, yt, yl, ylog) = (
            _positions(table[f], scales.get(f)) for f in fields
        )
        left, right = axes[0]
        winner_marks(left, xs, ys, 90)
        left.set_title(f"winner by {words.get(metric, metric)}", fontsize=10)
        finite = diff[np.isfinite(diff)]
        span = float(np.abs(finite).max()) if len(finite) else 1.0
        norm = matplotlib.colors.TwoSlopeNorm(0.0, -span or -1.0, span or 1.0)
        sc = right.scatter(
            xs,
            ys,
            c=diff,
            cmap="RdBu_r",
            norm=norm,
            s=90,
            edgecolors="black",
            linewidths=0.5,
            zorder=3,
        )
        # cells whose interval holds 0: the difference is not told from none
        unsure = ~((lo > 0) | (hi < 0))
        right.scatter(
            xs[unsure],
            ys[unsure],
            facecolors="none",
            edgecolors="black",
            marker="o",
            s=260,
            linewidths=0.8,
            zorder=2,
        )
        bar = fig.colorbar(sc, ax=right, fraction=0.05, pad=0.02)
        bar.set_label(f"{compared} \u2212 {reference}", fontsize=8)
        right.set_title(f"{what}\nringed: its 95% CI holds 0", fontsize=10)
        if len(table) <= _ANNOTATE_MAX:
            for x, y, d in zip(xs, ys, diff, strict=True):
                if np.isfinite(d):
                    right.annotate(
                        f"{d:+.0f}" if abs(d) >= 100 else f"{d:+.3g}",
                        (x, y),
                        textcoords="offset points",
                        xytext=(0, 8),
                        ha="center",
                        fontsize=6.5,
                    )
        for ax in (left, right):
            _set_axis(ax, "x", xt, xl, xlog)
            _set_axis(ax, "y", yt, yl, ylog)
            ax.set_xlabel(field_name(fields[0]))
            ax.set_ylabel(field_name(fields[1]))
            ax.grid(alpha=0.3, which="major")
            ax.margins(0.08)
        if xl is not None and not xlog:
            fig.tight_layout()
            for ax in (left, right):
                fit_tick_labels(fig, ax)  # category labels (mappings, lists) can be long
    else:
        ncols = min(len(fields), 3)
        nrows = math.ceil(len(fields) / ncols)
        fig, axes = plt.subplots(
            nrows, ncols, figsize=(5.0 * ncols, 4.2 * nrows + 0.6), squeeze=False, sharey=True
        )
        yerr = np.vstack([np.nan_to_num(diff - lo), np.nan_to_num(hi - diff)])
        for k, column in enumerate(fields):
            ax = axes[k // ncols][k % ncols]
            xs, xt, xl, xlog = _positions(table[column], scales.get(column))
            ax.errorbar(xs, diff, yerr=yerr, fmt="none", ecolor="#777777", lw=0.8, zorder=1)
            winner_marks(ax, xs, diff, 45)
            ax.axhline(0.0, color="black", lw=1, ls="--")
            _set_axis(ax, "x", xt, xl, xlog)
            ax.set_xlabel(field_name(column))
            ax.grid(alpha=0.3)
            if xl is not None and numeric_values(table[column]) is None:
                fit_tick_labels(fig, ax)
            if k % ncols == 0:
                ax.set_ylabel(f"{compared} \u2212 {reference}\n({LEVEL:.0%} CI, paired runs)")
        for k in range(len(fields), nrows * ncols):
            axes[k // ncols][k % ncols].set_visible(False)
        linear = _symlog_threshold(diff)
        if linear is not None:
            # differences of many sizes (a cell of 4 crew against 1): near 0, where the
            # winner changes, stays readable beside the largest
            for ax in axes.flat:
                ax.set_yscale("symlog", linthresh=linear)
            for row in axes:
                row[0].set_ylabel(
                    f"{compared} \u2212 {reference}\n({LEVEL:.0%} CI, paired runs; "
                    f"symlog, linear within \u00b1{linear:g})"
                )
        spare = len(fields) < nrows * ncols
        if spare:
            # the grid's first empty panel holds the legend, clear of every cell's mark
            first_empty = axes[-1][len(fields) - (nrows - 1) * ncols]
            first_empty.set_visible(True)
            first_empty.axis("off")
            first_empty.legend(handles=handles, fontsize=9, frameon=False, loc="center")
        else:
            axes[0][0].legend(handles=handles, fontsize=8, frameon=False, loc="best")
    fig.suptitle(f"Regime map: {len(table)} cells, {what}", fontsize=11)
    fig.tight_layout()
    if len(fields) == 2:
        # below everything, tick labels included (the saved box grows to hold it)
        bottom = min(ax.get_tightbbox().y0 for ax in fig.axes)
        fig.legend(
            handles=handles,
            fontsize=8,
            loc="upper center",
            bbox_to_anchor=(0.5, bottom / fig.bbox.height - 0.01),
            frameon=False,
            ncol=len(handles),
        )
    return save(fig, Path(out_dir), name)
