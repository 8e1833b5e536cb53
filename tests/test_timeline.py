"""The run timeline of report.html (issue 32 item 3): inline SVG, no script, one
``<details>`` per policy, a hover title on every mark, a bounded size for a long run."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest

from analysis.timeline import (
    OVERVIEW_BINS,
    SOL_MARKS,
    Run,
    frame_chunks,
    largest_sol,
    timeline_section,
    timelines_html,
    trace_run,
)

try:
    from analysis_fixtures import make_ledger, make_trace, write_study
except ImportError:  # tests/ imported as a package
    from tests.analysis_fixtures import make_ledger, make_trace, write_study


def _run(days: float, per_hour: float, policies=("a", "b"), step_hours: float = 1 / 12) -> Run:
    """A synthetic traced run: two actors sampled every ``step_hours``, each policy
    asking ``per_hour`` requests an hour, regret high on day 2 only."""
    rng = np.random.default_rng(1)
    hours = np.arange(step_hours, days * 24, step_hours)
    rows = []
    for actor, kind in (("Hab-1", "crew"), ("Earth-1", "ground")):
        awake = (hours % 24) < 16
        where = np.where(awake, "habitat", "sleeping") if kind == "crew" else None
        if where is None:
            where = np.where(awake, "on_duty", "off_duty")
        food = hours % 5.0
        stress = np.where((hours % 7.0) < step_hours, 1.0, 0.0)
        rows.append(
            pd.DataFrame(
                {
                    "run": 0,
                    "hours": hours,
                    "actor": actor,
                    "kind": kind,
                    "location": where,
                    "time_since_food": food,
                    "stress": stress,
                }
            )
        )
    trace = pd.concat(rows, ignore_index=True).sort_values("hours", kind="stable")
    n = int(days * 24 * per_hour)
    requests = []
    for policy in policies:
        t = np.sort(rng.uniform(0, days * 24, n))
        requests.append(
            pd.DataFrame(
                {
                    "run": 0,
                    "policy": policy,
                    "hours": t,
                    "subtask": "navigate",
                    "actor": rng.choice(["Hab-1", "Earth-1"], n),
                    "oracle_actor": "Hab-1",
                    "reward": rng.uniform(0, 1, n),
                    "regret": np.where((t >= 24) & (t < 48), 1.0, 0.01),
                }
            )
        )
    return trace_run(0, frame_chunks(trace), pd.concat(requests, ignore_index=True), 24.0)


def test_one_details_per_policy_with_titles_and_no_script():
    run = _run(days=3, per_hour=4)
    text = timelines_html(run, ["b", "a"])
    assert "<script" not in text.lower()
    assert text.count("<details") == 2 and text.count("<details open") == 1
    # the order asked for (the summary's rank), the first one open
    assert text.index("<summary>b:") < text.index("<summary>a:")
    # two SVGs per policy: the whole run and the large sol
    assert text.count('<svg class="timeline"') == 4
    # the sol of most regret (day 2, index 1) is the one shown large
    assert largest_sol(run) == 1 and "Sol 2 (24-48 h" in text
    # every request of the large sol is a mark with its own hover title
    every = run.requests
    in_sol = every[(every["hours"] >= 24) & (every["hours"] < 48)]
    titles = re.findall(r"<title>([^<]*: chose [^<]*)</title>", text)
    assert len(titles) == len(in_sol)
    first = in_sol.iloc[0]
    assert any(
        t.startswith(f"{first.hours:.4g} h, navigate: chose {first.actor}, oracle Hab-1")
        and "reward" in t
        and "regret" in t
        for t in titles
    )
    # meals and stress events are marked (and titled) in the large sol
    assert "meal at" in text and "stress event at" in text
    # states named as the issue names them
    for word in ("habitat", "asleep", "on duty", "off duty"):
        assert word in text


@pytest.mark.parametrize(
    ("days", "per_hour"),
    [(365, 12), (30, 60)],  # a year of requests every 5 minutes; a sol of 1,440 requests
)
def test_a_long_mission_is_binned_and_stays_small(days, per_hour):
    run = _run(days=days, per_hour=per_hour, policies=("a",), step_hours=0.5)
    assert len(run.requests) > 10 * (OVERVIEW_BINS + SOL_MARKS)
    text = timelines_html(run, ["a"])
    # far under the requests' count: the overview and a crowded sol are binned
    assert text.count("<g><title>") <= OVERVIEW_BINS + SOL_MARKS
    assert len(text.encode()) < 400_000  # per policy: a few policies, well under a few MB


def test_names_are_escaped(tmp_path):
    run = _run(days=1, per_hour=2)
    run.requests["subtask"] = "<b>x</b>"
    text = timelines_html(run, ["a"])
    assert "<b>x</b>" not in text and "&lt;b&gt;x&lt;/b&gt;" in text


def test_a_study_folder_gets_its_traced_run_and_one_without_a_trace_none(tmp_path):
    ledger = make_ledger(runs=2, events=60)
    with_trace = write_study(tmp_path / "traced", ledger, make_trace())
    policies = sorted(ledger["policy"].unique())
    text = timeline_section(with_trace, {"clock": {"hours_per_day": 24.0}}, policies)
    assert text.startswith("<h2>Run timeline</h2>")
    assert text.count("<details") == len(policies)
    plain = write_study(tmp_path / "plain", ledger)
    assert timeline_section(plain, {}, policies) == ""


def test_a_damaged_trace_costs_the_page_its_timeline_only(tmp_path):
    ledger = make_ledger(runs=2, events=60)
    folder = write_study(tmp_path / "traced", ledger, make_trace())
    trace = folder / "trace.csv"
    trace.write_text("run,hours\n0,not-a-number,1\n")
    text = timeline_section(folder, {}, ["random"])
    assert text.startswith("<h2>Run timeline</h2><p>The traced run cannot be shown: ")
    assert f"{trace} or the run's ledger rows cannot be read (" in text
    assert "<svg" not in text


def test_a_parquet_study_reads_only_its_traced_runs_rows_and_draws_the_same(tmp_path):
    # the traced run's rows come from the dataset with a filter on run (a file holds a
    # block of runs): the same requests as the CSV ledger of the same study
    from analysis.timeline import read_run
    from mission.study import run_study
    from tests.conftest import small_scenario

    runs = {}
    for fmt in ("csv", "parquet"):
        out = tmp_path / fmt
        assert run_study(small_scenario(runs=3, output={"format": fmt}), out, jobs=1).ok
        runs[fmt] = read_run(out, {})
    csv, parquet = runs["csv"], runs["parquet"]
    assert csv is not None and parquet is not None and csv.run == parquet.run == 0
    from analysis.timeline import TIMELINE_COLUMNS

    a, b = (r.requests[list(TIMELINE_COLUMNS)].reset_index(drop=True) for r in (csv, parquet))
    assert len(a) == len(b) and len(a)
    for column in TIMELINE_COLUMNS:
        if a[column].dtype.kind == "f":
            assert np.allclose(a[column], b[column], rtol=1e-9)
        else:
            assert a[column].astype(str).tolist() == b[column].astype(str).tolist()


def _whole_trace_lanes(trace: pd.DataFrame, requests: pd.DataFrame, day: float):
    """The oracle: each view's lanes from the whole trace at once, as the timeline drew
    them before it read the trace a chunk at a time: the trace sorted stably by hour;
    per actor its samples inside the view after its last state before it; the
    overview's columns by their most frequent state, the first seen on a tie."""
    trace = trace.sort_values("hours", kind="stable")
    actors = [str(a) for a in pd.unique(trace["actor"].astype(str))]
    end = max(trace["hours"].max(), requests["hours"].max())
    sols = np.floor(requests["hours"].to_numpy(float) / day).astype(int)
    sol = int(pd.Series(requests["regret"].to_numpy(float)).groupby(sols).sum().idxmax())
    views = {"whole": (0.0, end), "large": (sol * day, min((sol + 1) * day, end))}
    lanes = {}
    for view, (start, stop) in views.items():
        stop = max(stop, start + 1e-9)
        for actor in actors:
            every = trace[trace["actor"].astype(str) == actor]
            one = every[(every["hours"] >= start) & (every["hours"] < stop)]
            hours = one["hours"].to_numpy(float)
            states = one["location"].astype(str).tolist()
            before = every[every["hours"] < start]
            if len(before):
                hours = np.r_[start, hours]
                states = [str(before["location"].astype(str).iloc[-1]), *states]
            if view == "whole" and len(hours):
                edges = np.linspace(start, stop, OVERVIEW_BINS + 1)
                which = np.searchsorted(edges, hours, side="right") - 1
                counts: dict[int, dict[str, int]] = {}
                for b, state in zip(np.clip(which, 0, OVERVIEW_BINS - 1), states, strict=True):
                    seen = counts.setdefault(int(b), {})
                    seen[state] = seen.get(state, 0) + 1
                tops = sorted(counts)
                hours = edges[tops]
                # max() keeps the first of equal counts: the state first seen
                states = [max(counts[b], key=counts[b].get) for b in tops]
            lanes[view, actor] = (hours, states, one)
    return actors, sol, lanes


def _shuffled_trace(
    rows: int = 2_000, days: float = 3, seed: int = 3
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Three actors' random states at hours with repeats, out of order: columns of a few
    samples with equal counts of two states, ties on an hour, a trace not sorted."""
    rng = np.random.default_rng(seed)
    hours = np.round(rng.uniform(0, 24 * days, rows), 1)
    trace = pd.DataFrame(
        {
            "run": 0,
            "hours": hours,
            "actor": rng.choice(["Hab-2", "Hab-1", "Earth-1"], rows),
            "location": rng.choice(["habitat", "eva", "sleeping"], rows),
            "time_since_food": rng.uniform(0, 5, rows),
            "stress": rng.uniform(0, 1, rows),
        }
    )
    n = 300
    requests = pd.DataFrame(
        {
            "run": 0,
            "policy": "a",
            "hours": np.sort(rng.uniform(0, 24 * days - 2, n)),
            "subtask": "navigate",
            "actor": "Hab-1",
            "oracle_actor": "Hab-1",
            "reward": 1.0,
            "regret": rng.uniform(0, 1, n),
        }
    )
    return trace, requests


def _assert_the_lanes_of_the_whole_trace(run: Run, trace: pd.DataFrame) -> int:
    """``run``'s lanes are the oracle's; returns the overview's columns drawn."""
    actors, sol, lanes = _whole_trace_lanes(trace, run.requests, run.day_hours)
    assert run.actors == actors and run.sol == sol
    for view, drawn in (("whole", run.whole), ("large", run.large)):
        assert [lane.actor for lane in drawn] == actors
        for lane in drawn:
            hours, states, one = lanes[view, lane.actor]
            assert np.array_equal(lane.hours, hours), (view, lane.actor)
            assert lane.states.tolist() == states, (view, lane.actor)
            if view == "large":
                # meals and stress events come from the same samples, in the same order
                for column in ("hours", "time_since_food", "stress"):
                    assert np.array_equal(lane.samples[column], one[column]), column
    return sum(len(lane.hours) for lane in run.whole)


@pytest.mark.parametrize("rows", [1, 97, 10**9])
def test_the_lanes_read_a_chunk_at_a_time_are_those_of_the_whole_trace(rows):
    trace, requests = _shuffled_trace()
    run = trace_run(0, frame_chunks(trace, rows), requests, 24.0)
    assert run.sol > 0  # the large sol opens with each actor's state from before it
    # about two samples per column of three states: many columns are ties
    assert _assert_the_lanes_of_the_whole_trace(run, trace) > 2 * OVERVIEW_BINS


def test_a_traced_run_read_in_small_chunks_draws_the_same_timeline(tmp_path, monkeypatch):
    # a real study's trace.csv, read a few hundred rows at a time: the lanes of the
    # whole trace (the oracle above) and the same page as read in one chunk
    import analysis.timeline as timeline
    from ledger.read import load_trace
    from mission.study import run_study
    from tests.conftest import small_scenario

    out = tmp_path / "study"
    scenario = small_scenario(runs=1, clock={"duration_days": 3}, policies=["random"])
    assert run_study(scenario, out, jobs=1).ok
    trace = load_trace(out)
    pages = {}
    for rows in (250, 10**9):
        monkeypatch.setattr(timeline, "TRACE_CHUNK_ROWS", rows)
        pages[rows] = timeline_section(out, {}, ["random"])
        _assert_the_lanes_of_the_whole_trace(timeline.read_run(out, {}), trace)
    assert len(trace) > 8 * 250 and pages[250] == pages[10**9]
    assert pages[250].count('<svg class="timeline"') == 2


@pytest.mark.slow
def test_the_timeline_holds_a_chunk_of_the_trace_not_the_whole_trace(tmp_path, monkeypatch):
    # the memory trace_run allocates while reading a trace.csv is bounded by the chunk:
    # the same for a trace four times as long, and far under reading it in one chunk
    import tracemalloc

    import analysis.timeline as timeline
    from ledger.read import load_trace_chunks

    def peak(rows: int, chunk: int) -> int:
        trace, requests = _shuffled_trace(rows, days=rows / 1_000)  # 1,000 samples a sol
        path = tmp_path / f"{rows}" / "trace.csv"
        path.parent.mkdir(exist_ok=True)
        trace.to_csv(path, index=False)
        del trace
        monkeypatch.setattr(timeline, "TRACE_CHUNK_ROWS", chunk)
        tracemalloc.start()
        try:
            trace_run(0, lambda c: load_trace_chunks(path, c, chunk), requests, 24.0)
            return tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()

    short, long = peak(100_000, 5_000), peak(400_000, 5_000)
    assert long < 1.5 * short
    assert 4 * long < peak(400_000, 10**9)
