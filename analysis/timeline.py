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
from collections.abc import Callable, Iterable, Iterator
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
class Lane:
    """One actor's lane in one view: its spans' starts and states (binned: its
    columns' starts and most frequent states), and in the large view its samples
    inside the view, for meals and stress events."""

    actor: str
    hours: np.ndarray
    states: np.ndarray
    samples: pd.DataFrame | None = None


@dataclass(frozen=True)
class Run:
    """The traced run: every policy's requests and the actors' lanes, in the whole run
    (binned) and in its sol of most regret (``largest_sol``)."""

    run: int
    requests: pd.DataFrame  # the run's ledger rows, TIMELINE_COLUMNS
    day_hours: float  # the crew's day: a "sol" of the large view
    actors: list[str]  # in order of their first sample
    end: float  # the last hour of a sample or a request
    states: list[str]  # the states the actors take, in STATE_WORDS' order
    sol: int
    whole: list[Lane]
    large: list[Lane]


#: trace.csv is read this many rows at a time (twice: the views' edges depend on the
#: last sample): what the timeline holds of a long run's trace besides its lanes
TRACE_CHUNK_ROWS = 131_072
#: the trace columns a timeline reads
TRACE_COLUMNS = (RUN, HOURS, ACTOR, LOCATION, "time_since_food", "stress")
# a sample's place in the trace, for ties on its hour (the trace as sorted stably)
_POS = "_pos"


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
    no rows in the ledger (nothing to show). trace.csv is read a chunk at a time
    (``TRACE_CHUNK_ROWS``) and only the lanes are kept: a 690-day run's four million
    samples, read whole, took 650 MB."""
    from ledger.checked import read_checked_chunks
    from ledger.contract import is_parquet
    from ledger.read import ledger_file, load_trace_chunks, trace_file

    if trace_file(folder) is None:
        return None

    def chunks(columns: Iterable[str]) -> Iterator[pd.DataFrame]:
        return load_trace_chunks(folder, columns, TRACE_CHUNK_ROWS)

    pieces = chunks(TRACE_COLUMNS)
    try:
        first = next((c for c in pieces if len(c)), None)
    finally:
        pieces.close()
    if first is None:
        return None
    run = int(first[RUN].iloc[0]) if RUN in first.columns else 0
    path = ledger_file(folder)
    if is_parquet(path):
        requests = _parquet_run(path, run)
        if not len(requests):
            return None
        return trace_run(
            run, chunks, requests.sort_values(HOURS, kind="stable"), day_hours(scenario)
        )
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
    return trace_run(run, chunks, requests, day_hours(scenario))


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


#: gives a trace's samples a chunk at a time, in its order, with those of the columns
#: asked for that it has
Chunks = Callable[[Iterable[str]], Iterable[pd.DataFrame]]


def frame_chunks(trace: pd.DataFrame, rows: int | None = None) -> Chunks:
    """A trace in memory as ``trace_run`` reads one: ``rows`` rows at a time
    (default ``TRACE_CHUNK_ROWS``)."""

    def chunks(columns: Iterable[str]) -> Iterator[pd.DataFrame]:
        step = max(int(rows or TRACE_CHUNK_ROWS), 1)
        wanted = [c for c in trace.columns if c in set(columns)]
        for at in range(0, len(trace), step):
            yield trace.iloc[at : at + step][wanted]

    return chunks


def trace_run(
    run: int,
    chunks: Chunks,
    requests: pd.DataFrame,
    day_hours: float,
) -> Run:
    """The traced run ``run`` drawn from its trace, read twice a chunk at a time from
    ``chunks``, and its ``requests``.

    The lanes are what reading the whole trace sorted stably by hour would give: a
    view's samples and the last one before it (its state when the view opens), the
    overview's columns by their most frequent state (on a tie the state first seen in
    the column), counted a chunk at a time."""
    sol = _largest_sol(requests, day_hours)
    sol_start, sol_stop = sol * day_hours, (sol + 1) * day_hours
    names, seen = _Names(), _First()
    inside, before, states, last = [], _Last(), set(), -math.inf
    for chunk in _positioned(chunks(TRACE_COLUMNS), run, names):
        if not len(chunk):
            continue
        hours = chunk[HOURS].to_numpy(float)
        last = max(last, float(hours.max()))
        seen.add(chunk)
        if LOCATION in chunk:
            states.update(np.unique(chunk[LOCATION].to_numpy()).tolist())
        before.add(chunk[hours < sol_start])
        inside.append(chunk[(hours >= sol_start) & (hours < sol_stop)])
    actors = seen.actors()
    end = float(max(last, requests[HOURS].max()))
    whole, large = _Axis(0.0, end), _Axis(sol_start, min(sol_stop, end))
    large_lanes = []
    if inside:  # none only for a trace without samples of the run: no actors either
        sol_rows = pd.concat(inside)
        sol_rows = sol_rows[sol_rows[HOURS].to_numpy(float) < large.stop]
        large_lanes = [_lane(names, a, sol_rows, before.get(a), large.start) for a in actors]
    counts, ahead = _Counts(whole, OVERVIEW_BINS), _Last()
    for chunk in _positioned(chunks((RUN, HOURS, ACTOR, LOCATION)), run, names):
        hours = chunk[HOURS].to_numpy(float)
        ahead.add(chunk[hours < whole.start])
        counts.add(chunk[(hours >= whole.start) & (hours < whole.stop)])
    whole_lanes = [counts.lane(names, a, ahead.get(a)) for a in actors]
    return Run(
        run,
        requests,
        day_hours,
        [names.text[a] for a in actors],
        end,
        [s for s in STATE_WORDS if s in {names.text[k] for k in states}],
        sol,
        whole_lanes,
        large_lanes,
    )


class _Names:
    """The actors' and states' names of a trace read a chunk at a time, as one code
    each (each chunk's categories are its own): text for a few names, not per sample."""

    def __init__(self) -> None:
        self.text: list[str] = []
        self.code: dict[str, int] = {}

    def codes(self, column: pd.Series) -> np.ndarray:
        column = column.astype("category")
        # a missing name reads as "nan", as text of the column would (code -1: the last)
        words = [str(c) for c in column.cat.categories] + [str(np.nan)]
        for word in words:
            if word not in self.code:
                self.code[word] = len(self.text)
                self.text.append(word)
        return np.array([self.code[w] for w in words])[column.cat.codes.to_numpy()]

    def words(self, codes: np.ndarray) -> np.ndarray:
        return np.asarray(self.text, dtype=object)[codes.astype(int)].astype(str)


def _positioned(chunks: Iterable[pd.DataFrame], run: int, names: _Names) -> Iterator[pd.DataFrame]:
    """The run's samples a chunk at a time, names as ``names``' codes, each with its
    place in the trace (ties on an hour keep the trace's order, as a stable sort does)."""
    at = 0
    for chunk in chunks:
        n = len(chunk)
        mine = {c: chunk[c].to_numpy() for c in chunk.columns if c not in (RUN, ACTOR, LOCATION)}
        mine[ACTOR] = names.codes(chunk[ACTOR])
        if LOCATION in chunk.columns:
            mine[LOCATION] = names.codes(chunk[LOCATION])
        mine[_POS] = np.arange(at, at + n)
        frame = pd.DataFrame(mine)
        at += n
        if RUN in chunk.columns:
            frame = frame[chunk[RUN].to_numpy() == run]
        yield frame.reset_index(drop=True)


class _First:
    """Each actor's first sample (by hour, then place), to order the lanes."""

    def __init__(self) -> None:
        self.first: pd.DataFrame | None = None

    def add(self, chunk: pd.DataFrame) -> None:
        mine = chunk[[ACTOR, HOURS, _POS]]
        both = mine if self.first is None else pd.concat([self.first, mine])
        self.first = both.sort_values([HOURS, _POS], kind="stable").drop_duplicates(ACTOR)

    def actors(self) -> list[int]:
        if self.first is None:
            return []
        return self.first.sort_values([HOURS, _POS], kind="stable")[ACTOR].tolist()


class _Last:
    """Each actor's last sample (by hour, then place) of the chunks given: its state."""

    def __init__(self) -> None:
        self.rows: pd.DataFrame | None = None

    def add(self, chunk: pd.DataFrame) -> None:
        if not len(chunk) or LOCATION not in chunk:
            return
        mine = chunk[[ACTOR, HOURS, _POS, LOCATION]]
        both = mine if self.rows is None else pd.concat([self.rows, mine])
        ordered = both.sort_values([HOURS, _POS], kind="stable")
        self.rows = ordered.drop_duplicates(ACTOR, keep="last")

    def get(self, actor: int) -> int | None:
        if self.rows is None:
            return None
        found = self.rows[self.rows[ACTOR] == actor]
        return int(found[LOCATION].iloc[0]) if len(found) else None


def _lane(names: _Names, actor: int, rows: pd.DataFrame, before: int | None, start: float) -> Lane:
    """An actor's lane of the large view: its samples inside it, sorted stably by hour,
    after its state when the view opens."""
    one = rows[rows[ACTOR] == actor].sort_values([HOURS, _POS], kind="stable")
    one = one.drop(columns=_POS).reset_index(drop=True)
    one[ACTOR] = names.words(one[ACTOR].to_numpy())
    hours = one[HOURS].to_numpy(float)
    states = names.words(one[LOCATION].to_numpy()) if LOCATION in one else np.array([])
    if before is not None and LOCATION in one:
        hours = np.r_[start, hours]
        states = np.concatenate([[names.text[before]], states])
    return Lane(names.text[actor], hours, np.asarray(states, dtype=str), one)


class _Counts:
    """Samples counted per actor, column of ``axis`` and state, with each count's first
    sample (by hour, then place): a column's most frequent state, a chunk at a time."""

    def __init__(self, axis: _Axis, bins: int) -> None:
        self.edges = np.linspace(axis.start, axis.stop, bins + 1)
        self.bins = bins
        self.table: pd.DataFrame | None = None

    def add(self, chunk: pd.DataFrame) -> None:
        if not len(chunk) or LOCATION not in chunk:
            return
        which = np.searchsorted(self.edges, chunk[HOURS].to_numpy(float), side="right") - 1
        frame = chunk[[ACTOR, LOCATION, HOURS, _POS]].assign(
            bin=np.clip(which, 0, self.bins - 1), n=1
        )
        keys = [ACTOR, "bin", LOCATION]
        both = frame if self.table is None else pd.concat([self.table, frame])
        ordered = both.sort_values([HOURS, _POS], kind="stable")
        first = ordered.drop_duplicates(keys).set_index(keys)[[HOURS, _POS]]
        self.table = first.join(both.groupby(keys)["n"].sum()).reset_index()

    def lane(self, names: _Names, actor: int, before: int | None) -> Lane:
        if self.table is None:
            mine = pd.DataFrame(columns=["bin", LOCATION, "n", HOURS, _POS])
        else:
            mine = self.table[self.table[ACTOR] == actor].drop(columns=ACTOR)
        if before is not None:
            # the state when the view opens is its first column's first sample
            ahead = {"bin": 0, LOCATION: before, "n": 1, HOURS: -math.inf, _POS: -1}
            mine = pd.concat([pd.DataFrame([ahead]), mine]).groupby(
                ["bin", LOCATION], as_index=False
            )
            mine = mine.agg({"n": "sum", HOURS: "min", _POS: "min"})
        if not len(mine):
            return Lane(names.text[actor], np.array([]), np.array([], dtype=str))
        top = mine.assign(less=-mine["n"]).sort_values(["bin", "less", HOURS, _POS])
        top = top.drop_duplicates("bin")
        bins = top["bin"].to_numpy(int)
        return Lane(names.text[actor], self.edges[bins], names.words(top[LOCATION].to_numpy()))


def actor_colours(actors: list[str]) -> dict[str, str]:
    """The colour of each actor: ``actor_share``'s palette, by name as the ledger's
    categories order them."""
    return {a: PALETTE_ACTORS[i % len(PALETTE_ACTORS)] for i, a in enumerate(sorted(actors))}


def largest_sol(run: Run) -> int:
    """The sol (0-based, of ``run.day_hours``) in which the policies' regret sums highest."""
    return run.sol


def _largest_sol(requests: pd.DataFrame, day_hours: float) -> int:
    sols = np.floor(requests[HOURS].to_numpy(float) / day_hours).astype(int)
    sums = pd.Series(requests[REGRET].to_numpy(float)).groupby(sols).sum()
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


def _mode(keys: pd.Series, values: pd.Series) -> pd.Series:
    """Per key, its most frequent value (the first in order of appearance on a tie),
    counted in one pass rather than a Python call per key."""
    counts = pd.DataFrame({"k": keys.to_numpy(), "v": values.to_numpy()}).value_counts(sort=False)
    best = counts.groupby(level="k").idxmax()
    return pd.Series([v for _, v in best], index=best.index)


def _lanes(lanes: list[Lane], axis: _Axis, top: float, marks: bool) -> tuple[list[str], float]:
    """The actors' state lanes (and, in the large view, meals and stress events)."""
    parts = []
    y = top
    for lane in lanes:
        parts.append(
            f'<text x="{_LEFT - 4}" y="{y + _LANE - 3:.1f}" text-anchor="end">{_esc(lane.actor)}</text>'
        )
        for start, end, state in _spans(lane.hours, lane.states, axis.stop):
            x0, x1 = axis.x(start), axis.x(end)
            word = STATE_WORDS.get(state, state)
            parts.append(
                f'<rect x="{x0:.1f}" y="{y:.1f}" width="{max(x1 - x0, 0.3):.1f}" '
                f'height="{_LANE}" fill="{LOCATION_COLOURS.get(state, "#dddddd")}">'
                f"<title>{_esc(lane.actor)}: {_esc(word)}, {fmt(start)}-{fmt(end)} h</title></rect>"
            )
        if marks and lane.samples is not None and len(lane.samples):
            parts += _events(lane.samples, axis, y)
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
    requests: pd.DataFrame,
    axis: _Axis,
    colours: dict[str, str],
    large: bool,
    outline: tuple[float, float] | None,
    lanes: list[str],
    lanes_end: float,
) -> str:
    """One SVG: the lanes (``lanes``, ``lanes_end``: already drawn, and where they end),
    the chosen, oracle and regret rows, a time axis."""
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
    sol, states = run.sol, run.states
    start, stop = sol * run.day_hours, min((sol + 1) * run.day_hours, run.end)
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
    whole_lanes, whole_end = _lanes(run.whole, whole, 4.0, marks=False)
    large_lanes, large_end = _lanes(run.large, large, 4.0, marks=True)
    for i, policy in enumerate(policies):
        mine = run.requests[run.requests[POLICY].astype(str) == policy]
        if not len(mine):
            continue
        total = float(mine[REGRET].sum())
        out.append(
            f"<details{' open' if i == 0 else ''}><summary>{_esc(policy)}: {len(mine):,} "
            f"requests, regret {fmt(total)}</summary>"
            f'<p class="meta">The whole run</p>{_panel(mine, whole, colours, False, (start, stop), whole_lanes, whole_end)}'
            f'<p class="meta">Sol {sol + 1}</p>{_panel(mine, large, colours, True, None, large_lanes, large_end)}'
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
