"""One run you can watch: the traced run (``output.trace_run``) as inline SVG timelines for
``report.html``, one per policy, without a script.

Each timeline has one lane per actor, its state over mission time (habitat, EVA,
asleep, on duty, off duty, from trace.csv), and two rows of requests: the actor the
policy chose and the oracle's, each mark coloured by actor. Every mark carries a
``<title>``, which a browser shows on hover (or a long press): its time, subtask,
chosen and oracle's actor, reward and regret.

A timeline shows one sol large (the sol of the run in which the policies' regret
summed highest, the same sol for every policy, so that they can be compared) and the
whole run as an overview above it, with the large sol outlined. The overview is
binned into at most ``OVERVIEW_BINS`` columns (a lane takes its most frequent state in
a column, the requests row one bar per column whose height is the column's regret),
and a sol with more than ``SOL_MARKS`` requests is binned the same way, so that a
mission of a year keeps the page to a few hundred kilobytes per policy. Meals (time
since food falls) and stress events (stress rises) are marked in the large sol only.

Built from CSV tables alone, without matplotlib: text and numbers from the scenario
and the ledger are escaped.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.figures.inputs import LOCATION_COLOURS, PALETTE_ACTORS
from analysis.numbers import fmt
from ledger.contract import (
    ACTOR,
    HOURS,
    LOCATION,
    ORACLE_ACTOR,
    POLICY,
    REGRET,
    REWARD,
    RUN,
    SUBTASK,
)

#: at most this many columns in a run's overview
OVERVIEW_BINS = 360
#: a sol with more requests than this is binned like the overview
SOL_MARKS = 720
#: the ledger columns a timeline reads
TIMELINE_COLUMNS = (RUN, POLICY, HOURS, SUBTASK, ACTOR, ORACLE_ACTOR, REWARD, REGRET)
#: the states' names as the page shows them
STATE_WORDS = {
    "habitat": "habitat",
    "eva": "EVA",
    "sleeping": "asleep",
    "on_duty": "on duty",
    "off_duty": "off duty",
}

# the drawing's own units (the SVG scales to the page's width)
_WIDTH, _LEFT, _RIGHT = 1000.0, 92.0, 8.0
_LANE, _GAP, _ROW = 14.0, 3.0, 12.0


@dataclass(frozen=True)
class Run:
    """The traced run: every actor's samples and every policy's requests."""

    run: int
    trace: pd.DataFrame  # one run of trace.csv
    requests: pd.DataFrame  # the run's ledger rows, TIMELINE_COLUMNS
    day_hours: float  # the crew's day: a "sol" of the large view

    @property
    def actors(self) -> list[str]:
        return [str(a) for a in pd.unique(self.trace[ACTOR].astype(str))]

    @property
    def end(self) -> float:
        return float(max(self.trace[HOURS].max(), self.requests[HOURS].max()))


def _esc(value: object) -> str:
    return html.escape(str(value), quote=True)


def day_hours(scenario: dict) -> float:
    """The crew's day (``clock.crew_day_hours``, else the body's ``hours_per_day``)."""
    clock = scenario.get("clock") or {}
    for key in ("crew_day_hours", "hours_per_day"):
        value = clock.get(key)
        if isinstance(value, (int, float)) and value > 0:
            return float(value)
    return 24.0


def read_run(folder: Path, scenario: dict) -> Run | None:
    """The traced run of a study folder, or None when it has no trace or its run has
    no rows in the ledger (nothing to show)."""
    from ledger.checked import read_checked_chunks
    from ledger.contract import is_parquet
    from ledger.read import ledger_file, load_trace, trace_file

    if trace_file(folder) is None:
        return None
    trace = load_trace(folder)
    if not len(trace):
        return None
    run = int(trace[RUN].iloc[0]) if RUN in trace.columns else 0
    trace = trace[trace[RUN] == run] if RUN in trace.columns else trace
    path = ledger_file(folder)
    if is_parquet(path):
        rows = [_parquet_run(path, run)]
        if not len(rows[0]):
            return None
        requests = rows[0].sort_values(HOURS, kind="stable")
        return Run(run, trace.sort_values(HOURS, kind="stable"), requests, day_hours(scenario))
    rows, found = [], False
    # the ledger a chunk at a time: only the traced run's rows are kept
    for chunk in read_checked_chunks(path, TIMELINE_COLUMNS, 200_000):
        mine = chunk[chunk[RUN] == run]
        if len(mine):
            rows.append(mine)
            found = True
        elif found and int(chunk[RUN].min()) > run:
            break  # runs are written in order: the traced run is over
    if not rows:
        return None
    requests = pd.concat(rows, ignore_index=True).sort_values(HOURS, kind="stable")
    return Run(run, trace.sort_values(HOURS, kind="stable"), requests, day_hours(scenario))


def _parquet_run(path: Path, run: int) -> pd.DataFrame:
    """The traced run's rows of a Parquet ledger, the timeline's columns only, read with
    a filter on ``run`` (a dataset file holds a whole block of runs: reading one whole,
    checked a row group at a time, took 380 MB for the 500-run baseline's timeline).
    The record vouches for the bytes (verified first, as the checked reader does)."""
    import pyarrow.dataset as ds

    from ledger.checked import verify_record
    from ledger.parquet import dataset_files
    from ledger.read import parquet_frame, tidy

    verify_record(path)
    dataset = ds.dataset([str(f) for f in dataset_files(path)], format="parquet")
    table = dataset.to_table(columns=list(TIMELINE_COLUMNS), filter=ds.field(RUN) == run)
    return tidy(parquet_frame(table)).reset_index(drop=True)


def actor_colours(actors: list[str]) -> dict[str, str]:
    """The colour of each actor: ``actor_share``'s palette, by name as the ledger's
    categories order them."""
    return {a: PALETTE_ACTORS[i % len(PALETTE_ACTORS)] for i, a in enumerate(sorted(actors))}


def largest_sol(run: Run) -> int:
    """The sol (0-based, of ``run.day_hours``) in which the policies' regret sums highest."""
    sols = np.floor(run.requests[HOURS].to_numpy(float) / run.day_hours).astype(int)
    sums = pd.Series(run.requests[REGRET].to_numpy(float)).groupby(sols).sum()
    return int(sums.idxmax()) if len(sums) else 0


class _Axis:
    """Hours to drawing units over [start, stop)."""

    def __init__(self, start: float, stop: float) -> None:
        self.start, self.stop = start, max(stop, start + 1e-9)
        self.span = _WIDTH - _LEFT - _RIGHT

    def x(self, hours: np.ndarray | float) -> np.ndarray | float:
        return _LEFT + (np.asarray(hours) - self.start) / (self.stop - self.start) * self.span


def _spans(hours: np.ndarray, states: np.ndarray, stop: float) -> list[tuple[float, float, str]]:
    """(start, end, state) of each run of equal states; the last one ends at ``stop``."""
    if not len(hours):
        return []
    change = np.flatnonzero(states[1:] != states[:-1]) + 1
    starts = np.r_[0, change]
    ends = np.r_[hours[change], stop]
    return [(float(hours[s]), float(e), str(states[s])) for s, e in zip(starts, ends, strict=True)]


def _binned_states(hours: np.ndarray, states: np.ndarray, axis: _Axis, bins: int) -> tuple:
    """Each column's most frequent state, as (hours, states) of the columns' starts."""
    edges = np.linspace(axis.start, axis.stop, bins + 1)
    which = np.clip(np.searchsorted(edges, hours, side="right") - 1, 0, bins - 1)
    frame = pd.DataFrame({"bin": which, "state": states})
    top = _mode(frame["bin"], frame["state"])
    return edges[top.index.to_numpy()], top.to_numpy().astype(str)


def _mode(keys: pd.Series, values: pd.Series) -> pd.Series:
    """Per key, its most frequent value (the first in order of appearance on a tie),
    counted in one pass rather than a Python call per key."""
    counts = pd.DataFrame({"k": keys.to_numpy(), "v": values.to_numpy()}).value_counts(sort=False)
    best = counts.groupby(level="k").idxmax()
    return pd.Series([v for _, v in best], index=best.index)


def _lanes(run: Run, axis: _Axis, top: float, binned: bool, marks: bool) -> tuple[list[str], float]:
    """The actors' state lanes (and, in the large view, meals and stress events)."""
    parts = []
    y = top
    for actor in run.actors:
        every = run.trace[run.trace[ACTOR].astype(str) == actor]
        one = every[(every[HOURS] >= axis.start) & (every[HOURS] < axis.stop)]
        hours = one[HOURS].to_numpy(float)
        states = one[LOCATION].astype(str).to_numpy() if LOCATION in one else np.array([])
        before = every[every[HOURS] < axis.start]
        if len(before) and LOCATION in one:
            # the state held when the window opens: its last sample before, from the start
            hours = np.r_[axis.start, hours]
            states = np.concatenate([[str(before[LOCATION].astype(str).iloc[-1])], states])
        if binned and len(hours):
            hours, states = _binned_states(hours, states, axis, OVERVIEW_BINS)
        parts.append(
            f'<text x="{_LEFT - 4}" y="{y + _LANE - 3:.1f}" text-anchor="end">{_esc(actor)}</text>'
        )
        for start, end, state in _spans(hours, states, axis.stop):
            x0, x1 = axis.x(start), axis.x(end)
            word = STATE_WORDS.get(state, state)
            parts.append(
                f'<rect x="{x0:.1f}" y="{y:.1f}" width="{max(x1 - x0, 0.3):.1f}" '
                f'height="{_LANE}" fill="{LOCATION_COLOURS.get(state, "#dddddd")}">'
                f"<title>{_esc(actor)}: {_esc(word)}, {fmt(start)}-{fmt(end)} h</title></rect>"
            )
        if marks and len(one):
            parts += _events(one, axis, y)
        y += _LANE + _GAP
    return parts, y


def _events(one: pd.DataFrame, axis: _Axis, y: float) -> list[str]:
    """Meals (time since food falls) and stress events (stress rises) on one lane."""
    out = []
    hours = one[HOURS].to_numpy(float)
    actor = _esc(one[ACTOR].astype(str).iloc[0])
    if "time_since_food" in one:
        food = one["time_since_food"].to_numpy(float)
        for k in np.flatnonzero(np.diff(food) < 0) + 1:
            out.append(
                f'<circle cx="{axis.x(hours[k]):.1f}" cy="{y + _LANE / 2:.1f}" r="2.6" '
                f'fill="#fff" stroke="#222" stroke-width="0.8">'
                f"<title>{actor}: meal at {fmt(hours[k])} h</title></circle>"
            )
    if "stress" in one:
        stress = one["stress"].to_numpy(float)
        for k in np.flatnonzero(np.diff(stress) > 0) + 1:
            x = axis.x(hours[k])
            out.append(
                f'<path d="M{x - 3:.1f},{y + 1:.1f}h6l-3,5z" fill="#c0392b">'
                f"<title>{actor}: stress event at {fmt(hours[k])} h "
                f"(stress {fmt(stress[k - 1])} to {fmt(stress[k])})</title></path>"
            )
    return out


def _request_marks(
    requests: pd.DataFrame, axis: _Axis, y: float, colours: dict[str, str]
) -> list[str]:
    """One mark per request in the chosen, oracle and regret rows, a title on each."""
    out = []
    hours = requests[HOURS].to_numpy(float)
    regret = requests[REGRET].to_numpy(float)
    top = float(regret.max()) if len(regret) and regret.max() > 0 else 1.0
    # a mark as wide as its share of the axis, between a hairline and a few units
    width = min(max(axis.span / max(len(requests), 1) * 0.6, 0.8), 4.0)
    for h, r, row in zip(hours, regret, requests.itertuples(index=False), strict=True):
        chosen, oracle = str(getattr(row, ACTOR)), str(getattr(row, ORACLE_ACTOR))
        x = axis.x(h) - width / 2
        tall = max(_ROW * r / top, 0.5)
        out.append(
            f"<g><title>{fmt(h)} h, {_esc(getattr(row, SUBTASK))}: chose {_esc(chosen)}, "
            f"oracle {_esc(oracle)}; reward {fmt(getattr(row, REWARD))}, regret "
            f"{fmt(r)}</title>"
            + _three(x, y, width, colours.get(chosen, "#999"), colours.get(oracle, "#999"), tall)
            + "</g>"
        )
    return out


def _three(x: float, y: float, width: float, chosen: str, oracle: str, tall: float) -> str:
    """A request's (or a column's) marks: chosen, oracle's, and its regret as a bar."""
    return (
        f'<rect x="{x:.1f}" y="{y:.1f}" width="{width:.1f}" height="{_ROW}" fill="{chosen}"/>'
        f'<rect x="{x:.1f}" y="{y + _ROW + 2:.1f}" width="{width:.1f}" height="{_ROW}" '
        f'fill="{oracle}"/>'
        f'<rect x="{x:.1f}" y="{y + 3 * _ROW + 4 - tall:.1f}" width="{width:.1f}" '
        f'height="{tall:.1f}" fill="#222"/>'
    )


def _request_bins(
    requests: pd.DataFrame, axis: _Axis, y: float, colours: dict[str, str], bins: int
) -> list[str]:
    """Requests binned into columns: the most chosen actor's colour, the oracle's most
    chosen below, and the column's regret as a bar (over the largest column's)."""
    edges = np.linspace(axis.start, axis.stop, bins + 1)
    hours = requests[HOURS].to_numpy(float)
    which = np.clip(np.searchsorted(edges, hours, side="right") - 1, 0, bins - 1)
    frame = pd.DataFrame(
        {
            "bin": which,
            "chosen": requests[ACTOR].astype(str).to_numpy(),
            "oracle": requests[ORACLE_ACTOR].astype(str).to_numpy(),
            "regret": requests[REGRET].to_numpy(float),
        }
    )
    grouped = frame.groupby("bin")
    regret = grouped["regret"].sum()
    count = grouped.size()
    chosen = _mode(frame["bin"], frame["chosen"])
    oracle = _mode(frame["bin"], frame["oracle"])
    agree = (frame["chosen"] == frame["oracle"]).groupby(frame["bin"]).mean()
    top = float(regret.max()) if len(regret) and regret.max() > 0 else 1.0
    step = (axis.stop - axis.start) / bins
    out = []
    for b in regret.index:
        x0 = axis.x(edges[b])
        w = max(axis.x(edges[b] + step) - x0, 0.4)
        tall = max(_ROW * float(regret[b]) / top, 0.5)
        out.append(
            f"<g><title>{fmt(edges[b])}-{fmt(edges[b] + step)} h: {int(count[b])} requests, "
            f"mostly to {_esc(chosen[b])} (oracle: mostly {_esc(oracle[b])}), "
            f"{agree[b]:.0%} as the oracle chose; regret {fmt(float(regret[b]))}</title>"
            + _three(x0, y, w, colours.get(chosen[b], "#999"), colours.get(oracle[b], "#999"), tall)
            + "</g>"
        )
    return out


def _ticks(axis: _Axis, y: float, every: float, label: str) -> list[str]:
    start = math.ceil(axis.start / every) * every
    out = [f'<line x1="{_LEFT}" x2="{_WIDTH - _RIGHT}" y1="{y:.1f}" y2="{y:.1f}" stroke="#888"/>']
    for t in np.arange(start, axis.stop + 1e-9, every):
        x = axis.x(t)
        out.append(
            f'<line x1="{x:.1f}" x2="{x:.1f}" y1="{y:.1f}" y2="{y + 3:.1f}" stroke="#888"/>'
            f'<text x="{x:.1f}" y="{y + 12:.1f}" text-anchor="middle">{fmt(float(t))}</text>'
        )
    out.append(
        f'<text x="{_WIDTH - _RIGHT}" y="{y + 24:.1f}" text-anchor="end">{_esc(label)}</text>'
    )
    return out


def _nice_step(span: float, ticks: int = 8) -> float:
    raw = span / ticks
    power = 10 ** math.floor(math.log10(raw)) if raw > 0 else 1.0
    return next(m * power for m in (1, 2, 2.5, 5, 10) if m * power >= raw)


def _panel(
    run: Run,
    requests: pd.DataFrame,
    axis: _Axis,
    colours: dict[str, str],
    large: bool,
    outline: tuple[float, float] | None = None,
    lanes: list[str] | None = None,
    lanes_end: float = 0.0,
) -> str:
    """One SVG: the lanes (``lanes``, ``lanes_end``: already drawn, and where they end),
    the chosen, oracle and regret rows, a time axis."""
    if lanes is None:
        lanes, lanes_end = _lanes(run, axis, 4.0, binned=not large, marks=large)
    parts, y = list(lanes), lanes_end
    inside = requests[(requests[HOURS] >= axis.start) & (requests[HOURS] < axis.stop)]
    parts.append(f'<text x="{_LEFT - 4}" y="{y + _ROW - 2:.1f}" text-anchor="end">chosen</text>')
    parts.append(f'<text x="{_LEFT - 4}" y="{y + 2 * _ROW:.1f}" text-anchor="end">oracle</text>')
    parts.append(
        f'<text x="{_LEFT - 4}" y="{y + 3 * _ROW + 2:.1f}" text-anchor="end">regret</text>'
    )
    if large and len(inside) <= SOL_MARKS:
        parts += _request_marks(inside, axis, y, colours)
    elif len(inside):
        bins = OVERVIEW_BINS if not large else SOL_MARKS // 2
        parts += _request_bins(inside, axis, y, colours, bins)
    y += 3 * _ROW + 8
    if outline is not None:
        x0, x1 = axis.x(outline[0]), axis.x(outline[1])
        parts.append(
            f'<rect x="{x0:.1f}" y="2" width="{x1 - x0:.1f}" height="{y - 2:.1f}" '
            'fill="none" stroke="#000" stroke-width="1.2" stroke-dasharray="4 2">'
            "<title>the sol shown large below</title></rect>"
        )
    parts += _ticks(axis, y, _nice_step(axis.stop - axis.start), "mission time (hours)")
    height = y + 30
    return (
        '<div class="timeline-box">'
        f'<svg class="timeline" viewBox="0 0 {_WIDTH:.0f} {height:.0f}" role="img" '
        f'xmlns="http://www.w3.org/2000/svg" font-size="10" font-family="sans-serif">'
        + "".join(parts)
        + "</svg></div>"
    )


def _legend(colours: dict[str, str], states: list[str]) -> str:
    def swatch(colour: str, text: str) -> str:
        return (
            f'<span class="key"><span class="swatch" style="background:{colour}"></span>'
            f"{_esc(text)}</span>"
        )

    actors = "".join(swatch(c, a) for a, c in colours.items())
    lanes = "".join(
        swatch(LOCATION_COLOURS.get(s, "#dddddd"), STATE_WORDS.get(s, s)) for s in states
    )
    return (
        f'<p class="legend">Actors (chosen and oracle rows): {actors}<br>States (lanes): '
        f"{lanes}; \u25cb meal, \u25bc stress event; regret row: each request's (a "
        "column's) regret over the panel's largest</p>"
    )


def timelines_html(run: Run, policies: list[str]) -> str:
    """The section of report.html: one ``<details>`` per policy (the first open)."""
    colours = actor_colours(run.actors)
    sol = largest_sol(run)
    start, stop = sol * run.day_hours, min((sol + 1) * run.day_hours, run.end)
    states = (
        [s for s in STATE_WORDS if s in set(run.trace[LOCATION].astype(str))]
        if LOCATION in run.trace
        else []
    )
    whole = _Axis(0.0, run.end)
    large = _Axis(start, stop)
    out = [
        "<h2>Run timeline</h2>",
        f"<p>Run {run.run} (output.trace_run) as the policies lived it: each actor's state "
        "over mission time and each request, the actor chosen above the oracle's. Hover "
        f"over (or press) a mark for its time, subtask, actors, reward and regret. Sol "
        f"{sol + 1} ({fmt(start)}-{fmt(stop)} h, the sol of the most regret summed over "
        f"the policies) is shown large, the whole run above it binned into at most "
        f"{OVERVIEW_BINS} columns (a bar's height: its regret).</p>",
        _legend(colours, states),
    ]
    # the actors' lanes are the run's, not a policy's: drawn once for every panel
    whole_lanes, whole_end = _lanes(run, whole, 4.0, binned=True, marks=False)
    large_lanes, large_end = _lanes(run, large, 4.0, binned=False, marks=True)
    for i, policy in enumerate(policies):
        mine = run.requests[run.requests[POLICY].astype(str) == policy]
        if not len(mine):
            continue
        total = float(mine[REGRET].sum())
        out.append(
            f"<details{' open' if i == 0 else ''}><summary>{_esc(policy)}: {len(mine):,} "
            f"requests, regret {fmt(total)}</summary>"
            f'<p class="meta">The whole run</p>{_panel(run, mine, whole, colours, False, (start, stop), whole_lanes, whole_end)}'
            f'<p class="meta">Sol {sol + 1}</p>{_panel(run, mine, large, colours, True, None, large_lanes, large_end)}'
            "</details>"
        )
    return "\n".join(out)


def timeline_section(folder: Path, scenario: dict, policies: list[str]) -> str:
    """The timeline section of a study folder's page ("" when it traced no run)."""
    try:
        run = read_run(folder, scenario)
    except (OSError, ValueError, KeyError) as error:  # LedgerError is a ValueError
        # a damaged trace.csv costs the page its timeline, not the rest of the report
        return (
            "<h2>Run timeline</h2><p>The traced run cannot be shown: "
            f"{_esc(folder / 'trace.csv')} or the run's ledger rows cannot be read "
            f"({_esc(error)})</p>"
        )
    return timelines_html(run, policies) if run is not None else ""
