"""Fig. 5: one actor's state over a run, from trace.csv."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.collections import PolyCollection

from analysis.figures.style import LOCATION_COLOURS, plt, save
from ledger.contract import ACTOR, HOURS, LOCATION, RUN
from ledger.read import load_trace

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
    shades = [[(start, 0), (start, 1), (end, 1), (end, 0)] for start, end, _ in spans]
    colours = [LOCATION_COLOURS.get(where, "#dddddd") for *_, where in spans]
    for ax, (column, label) in zip(axes, panels, strict=True):
        # every span in one collection, as tall as the axes (x in data, y in axes units):
        # an axvspan each is a patch each, hundreds of artists to add, lay out and draw
        ax.add_collection(
            PolyCollection(
                shades,
                facecolors=colours,
                edgecolors="none",
                alpha=0.25,
                transform=ax.get_xaxis_transform(),
            ),
            autolim=False,  # the line below spans the same hours
        )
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
    return save(fig, Path(out_dir), name)


def trace_figure(folder: str | Path, out_dir: str | Path) -> list[Path]:
    """``actor_trace`` of a study folder's trace file (read where the figure is drawn,
    so a worker process is handed a path, not the table)."""
    return actor_trace(load_trace(folder), out_dir)
