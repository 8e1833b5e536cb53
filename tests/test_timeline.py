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
    largest_sol,
    timeline_section,
    timelines_html,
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
    return Run(0, trace, pd.concat(requests, ignore_index=True), 24.0)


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
