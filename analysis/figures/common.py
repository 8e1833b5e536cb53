"""What every figure shares: the file writer, policy styles, 95% bands, time markers."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")  # files only: no display is assumed (CI, remote runs)

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from scipy import stats as sps  # noqa: E402

from analysis.figure_files import save  # noqa: E402, F401 - the figures' one writer
from analysis.labels import label_styles  # noqa: E402

#: the confidence level of every band and error bar but the crossover figure's
LEVEL = 0.95
#: at most this many points of a curve are drawn (the rest add bytes, not ink)
MAX_POINTS = 600
#: at most this many markers of one kind per policy in a single-run figure
MAX_MARKERS = 60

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
        return np.where(n > 1, sps.t.ppf(0.5 + level / 2, np.maximum(n - 1, 1)), np.nan)


def thin(x: np.ndarray, *ys: np.ndarray, limit: int = MAX_POINTS) -> tuple[np.ndarray, ...]:
    """Every k-th point (and the last) so at most about ``limit`` are drawn."""
    step = max(1, math.ceil(len(x) / limit))
    if step == 1:
        return (x, *ys)
    keep = np.r_[np.arange(0, len(x), step), len(x) - 1] if len(x) else np.arange(0)
    keep = np.unique(keep)
    return (x[keep], *(y[keep] for y in ys))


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
