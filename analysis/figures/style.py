"""What every figure shares: the file writer, policy styles, 95% bands, time markers.

The parts that need no matplotlib (styles, changes, intervals) live in
``analysis.figures.inputs`` and are re-exported here, where the figures find them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")  # files only: no display is assumed (CI, remote runs)

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from analysis.figure_files import save  # noqa: E402, F401 - the figures' one writer
from analysis.figures.inputs import (  # noqa: E402, F401 - where the figures find them
    LEVEL,
    LOCATION_COLOURS,
    PALETTE_ACTORS,
    Change,
    Styles,
    over_runs,
    t_factor,
)

#: at most this many points of a curve are drawn (the rest add bytes, not ink)
MAX_POINTS = 600
#: at most this many markers of one kind per policy in a single-run figure
MAX_MARKERS = 60


def thin(x: np.ndarray, *ys: np.ndarray, limit: int = MAX_POINTS) -> tuple[np.ndarray, ...]:
    """Every k-th point (and the last) so at most about ``limit`` are drawn."""
    step = max(1, math.ceil(len(x) / limit))
    if step == 1:
        return (x, *ys)
    keep = np.r_[np.arange(0, len(x), step), len(x) - 1] if len(x) else np.arange(0)
    keep = np.unique(keep)
    return (x[keep], *(y[keep] for y in ys))


def mark_changes(ax: plt.Axes, changes: Sequence[Change], label: bool = True) -> None:
    """A dotted vertical line at each change, its text at the top of the axes."""
    for change in changes:
        ax.axvline(change.hours, color="#444444", ls=":", lw=1.2, zorder=1)
        if label:
            ax.annotate(
                change.text,
                xy=(change.hours, 1.0),
                xycoords=("data", "axes fraction"),
                xytext=(3, -3),
                textcoords="offset points",
                va="top",
                fontsize=8,
                color="#444444",
            )


def legend_outside(ax: plt.Axes, **kwargs) -> None:
    """The legend to the right of the axes, so it never hides a curve."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, **kwargs)
