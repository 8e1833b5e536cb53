"""Task mode: queues, busy assistants, waiting, light-time in the engine, baseline intact."""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from conftest import small_scenario
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ledger.contract import TASK_COLUMNS, column_order
from ledger.csvtext import LedgerFormatter, header_line
from mission import run_frames
from mission.config import Scenario, ScenarioError
from mission.engine.choose import run_engine
from mission.engine.kernel import OnlineDecisions
from mission.engine.model import RequestModel, make_selector
from mission.engine.tasks import help_minutes, run_tasks, simulate_policy
from mission.lighttime import one_way_minutes
from mission.study import run_study
from mission.world import run_seed

GOLDEN = Path(__file__).parent / "data" / "golden_ledgers"

SUBTASKS = [
    {"name": "navigate", "duration_minutes": 10.0, "failure_probability": 1.0},
    {"name": "manipulate", "duration_minutes": 10.0, "failure_probability": 1.0},
    {"name": "handle_sample", "duration_minutes": 10.0, "failure_probability": 1.0},
]


def task_scenario(**over: Any) -> Scenario:
    data: dict[str, Any] = {
        "failures": {"mode": "tasks", "robots": ["R1", "R2"]},
        "subtasks": SUBTASKS,
        "tasks": {
            "default": {"queue": ["navigate", "manipulate"]},
            "duration_distribution": "fixed",
        },
        "clock": {"duration_days": 0.3},
        "policies": ["random"],
    }
    data.update(over)
    return small_scenario(**data)


def one_policy(scenario: Scenario, run: int = 0):
    model = RequestModel(scenario)
    seed = run_seed(scenario.seed, run)
    assignment = OnlineDecisions(model, make_selector(scenario, model, 0, seed, {}))
    return simulate_policy(scenario, model, seed, assignment)


def test_robot_subtasks_follow_the_plan_in_order():
    plan = {
        "goals": [
            {
                "name": "site-A",
                "tasks": [
                    {"name": "drive", "subtasks": ["navigate", "navigate"]},
                    {"name": "core", "subtasks": ["manipulate", "handle_sample"]},
                ],
            },
            {"name": "home", "tasks": [{"name": "return", "subtasks": ["navigate"]}]},
        ]
    }
    subtasks = [dict(s, failure_probability=0.4) for s in SUBTASKS]
    scenario = task_scenario(
        subtasks=subtasks,
        tasks={"plans": {"R1": plan, "R2": {"queue": ["handle_sample", "manipulate"]}}},
        assistance={"duration": {"crew": {"mean_minutes": 25}, "ground": {"mean_minutes": 15}}},
    )
    log = one_policy(scenario)
    names = scenario.subtask_names
    one = [(g, t, names[j]) for _, g, t, j in log.work[0]]
    expected = [
        ("site-A", "drive", "navigate"),
        ("site-A", "drive", "navigate"),
        ("site-A", "core", "manipulate"),
        ("site-A", "core", "handle_sample"),
        ("home", "return", "navigate"),
    ]
    assert len(one) > 10
    assert one == (expected * 10)[: len(one)]
    two = [names[j] for _, _, _, j in log.work[1]]
    assert two == (["handle_sample", "manipulate"] * 50)[: len(two)]
    starts = [t for t, *_ in log.work[0]]
    assert starts == sorted(starts)


def test_no_repeat_stops_after_one_pass():
    scenario = task_scenario(
        tasks={"default": {"queue": ["navigate", "manipulate"], "repeat": False}}
    )
    log = one_policy(scenario)
    assert [j for *_, j in log.work[0]] == [0, 1]


def test_waiting_by_hand_one_actor_two_robots():
    # one actor, fixed 30-minute help, 10-minute subtasks that always fail: R1 is
    # helped 10-40, R2 waits and is helped 40-70, R1 fails again at 50 and waits to
    # 70, R2 fails at 80 and waits to 100, ...
    scenario = task_scenario(
        actors={"crew": 1},
        assistance={"duration": {"crew": {"distribution": "fixed", "mean_minutes": 30}}},
    )
    frame = run_frames.frame(run_tasks(scenario, 0).columns)
    got = frame[["robot", "request_hours", "start_hours", "end_hours", "wait_hours"]].head(5)
    minutes = [
        (0, 10, 10, 40),
        (1, 10, 40, 70),
        (0, 50, 70, 100),
        (1, 80, 100, 130),
        (0, 110, 130, 160),
    ]
    assert got["robot"].astype(str).tolist() == [f"R{r + 1}" for r, *_ in minutes]
    np.testing.assert_allclose(got["request_hours"] * 60, [m[1] for m in minutes])
    np.testing.assert_allclose(got["start_hours"] * 60, [m[2] for m in minutes])
    np.testing.assert_allclose(got["end_hours"] * 60, [m[3] for m in minutes])
    np.testing.assert_allclose(got["wait_hours"] * 60, [m[2] - m[1] for m in minutes])
    np.testing.assert_allclose(frame["hours"], frame["start_hours"])


def test_ledger_wait_equals_start_minus_request_and_columns_are_last():
    scenario = task_scenario(
        actors={"crew": 1, "ground": 1},
        failures={"mode": "tasks", "robots": ["R1", "R2", "R3"]},
        assistance={"duration": {"crew": {"mean_minutes": 20}, "ground": {"mean_minutes": 20}}},
        light_time={"phase_days": 200},
    )
    cols = run_engine(scenario, 1).columns
    order = column_order(cols)
    assert tuple(order[-len(TASK_COLUMNS) :]) == TASK_COLUMNS
    f = run_frames.frame(cols)
    assert (f["wait_hours"] > 0).any()
    np.testing.assert_allclose(f["wait_hours"], f["start_hours"] - f["request_hours"], atol=1e-12)
    np.testing.assert_allclose(
        f["end_hours"], f["start_hours"] + f["help_hours"] + f["delay_hours"], atol=1e-12
    )
    assert (f.loc[f["actor"].astype(str) == "Crew-1", "delay_hours"] == 0).all()


def test_ground_help_waits_for_the_round_trip():
    scenario = task_scenario(
        actors={"ground": 1},
        failures={"mode": "tasks", "robots": ["R1"]},
        assistance={"duration": {"ground": {"distribution": "fixed", "mean_minutes": 15}}},
        light_time={"phase_days": 779.94 / 2},  # conjunction: ~21 min one way
    )
    f = run_frames.frame(run_tasks(scenario, 0).columns)
    trip = 2 * one_way_minutes(scenario.light_time, f["request_hours"].to_numpy()) / 60
    np.testing.assert_allclose(f["delay_hours"], trip, rtol=1e-12)
    assert 41.9 < f["delay_hours"].iloc[0] * 60 < 42.0
    np.testing.assert_allclose(f["end_hours"] - f["start_hours"], 0.25 + trip, rtol=1e-12)
    # R1: subtask 0-10 fails, help 10 -> 10 + 15 + 42; the next request 10 min later
    assert f["request_hours"].iloc[1] == pytest.approx(f["end_hours"].iloc[0] + 10 / 60)


def test_idle_time_enters_the_cost_as_documented():
    over = {
        "actors": {"crew": 1, "ground": 1},
        "failures": {"mode": "tasks", "robots": ["R1"]},
        "light_time": {"phase_days": 0.0},
        "policies": ["informed_static"],
    }
    durations = {"crew": {"mean_minutes": 30}, "ground": {"mean_minutes": 12}}
    idle = task_scenario(**over, assistance={"duration": durations, "idle_cost_per_hour": 2.0})
    plain = task_scenario(**over, assistance={"duration": durations})
    f, g = (run_frames.frame(run_tasks(s, 0).columns) for s in (idle, plain))
    # the first request is the same in both worlds; one robot, so it never waits
    assert f["request_hours"].iloc[0] == g["request_hours"].iloc[0]
    for frame, weight in ((f, 2.0), (g, 0.0)):
        row = frame.iloc[0]
        costs = RequestModel(idle).population.costs
        expected = costs[list(idle.subtask_names).index(row["subtask"])]
        expected += 100.0 * row["asleep"] + 10.0 * (row["location"] == "eva")
        if row["actor"] == "Crew-1":
            idle_hours = 0.5
        else:
            idle_hours = 0.2 + 2 * one_way_minutes(idle.light_time, row["hours"]) / 60
        assert row["wait_hours"] == 0
        assert row["cost"] == pytest.approx(expected + weight * idle_hours)


def test_policies_face_the_same_first_requests():
    scenario = task_scenario(
        policies=["random", "uninformed_static", "informed_static"],
        tasks={"default": {"queue": ["navigate", "manipulate"]}},
        subtasks=[dict(s, failure_probability=0.5) for s in SUBTASKS],
        assistance={"duration": {"crew": {"mean_minutes": 20}, "ground": {"mean_minutes": 20}}},
    )
    f = run_frames.frame(run_tasks(scenario, 0).columns)
    firsts = f[f["event"] < 2].groupby("policy", observed=True)
    reqs = {p: g["request_hours"].tolist() for p, g in firsts}
    subs = {p: g["subtask"].astype(str).tolist() for p, g in firsts}
    assert len(set(map(tuple, reqs.values()))) == 1
    assert len(set(map(tuple, subs.values()))) == 1


def test_help_time_quantiles():
    from mission.config import HelpTime

    assert help_minutes(HelpTime(distribution="fixed", mean_minutes=7), 0.9) == 7
    e = HelpTime(distribution="exponential", mean_minutes=10)
    assert help_minutes(e, 1 - math.exp(-1)) == pytest.approx(10.0)
    ln = HelpTime(distribution="lognormal", mean_minutes=20, sd_minutes=10)
    sigma2 = math.log(1 + 0.25)
    assert help_minutes(ln, 0.5) == pytest.approx(20 * math.exp(-sigma2 / 2))
    u = np.random.default_rng(0).random(20000)
    assert np.mean([help_minutes(ln, x) for x in u]) == pytest.approx(20, rel=0.03)


def test_task_blocks_are_validated():
    with pytest.raises(ScenarioError, match="no tasks block"):
        small_scenario(failures={"mode": "tasks"})
    with pytest.raises(ScenarioError, match="unknown subtask type 'drill'"):
        task_scenario(tasks={"default": {"queue": ["drill"]}})
    with pytest.raises(ScenarioError, match="robot 'R2' has no plan"):
        task_scenario(tasks={"plans": {"R1": {"queue": ["navigate"]}}})
    with pytest.raises(ScenarioError, match="need failures.mode: tasks"):
        small_scenario(assistance={})
    with pytest.raises(ScenarioError, match="either goals or queue"):
        task_scenario(tasks={"default": {}})


@st.composite
def random_task_scenarios(draw):
    n_robots = draw(st.integers(1, 4))
    kinds = {"crew": draw(st.integers(0, 2)), "ground": draw(st.integers(0, 2))}
    if kinds["crew"] + kinds["ground"] == 0:
        kinds["crew"] = 1
    dist = st.sampled_from(["fixed", "exponential", "lognormal"])
    subtasks = [
        {
            "name": n,
            "duration_minutes": draw(st.floats(1, 60)),
            "failure_probability": draw(st.floats(0, 1)),
        }
        for n in ("navigate", "manipulate")
    ]
    queue = draw(st.lists(st.sampled_from(["navigate", "manipulate"]), min_size=1, max_size=4))
    help_time = {
        k: {"distribution": draw(dist), "mean_minutes": draw(st.floats(0, 90))}
        for k in ("crew", "ground")
    }
    data = {
        "actors": kinds,
        "failures": {"mode": "tasks", "robots": [f"R{i}" for i in range(n_robots)]},
        "subtasks": subtasks,
        "tasks": {"default": {"queue": queue}, "duration_distribution": draw(dist)},
        "assistance": {"duration": help_time},
        "clock": {"duration_days": 0.25},
        "policies": ["random"],
        "seed": draw(st.integers(0, 1000)),
    }
    if draw(st.booleans()):
        data["light_time"] = {"phase_days": draw(st.floats(0, 780))}
    return task_scenario(**data)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_task_scenarios())
@pytest.mark.slow
def test_no_actor_ever_helps_two_requests_at_once(scenario):
    log = one_policy(scenario)
    by_actor: dict[int, list[tuple[float, float]]] = {}
    for h in log.helps:
        assert h["start"] >= h["request"]
        assert h["end"] >= h["start"]
        by_actor.setdefault(h["actor"], []).append((h["start"], h["end"]))
    for spans in by_actor.values():
        spans.sort()
        for (_, end), (start, _) in zip(spans, spans[1:], strict=False):
            assert start >= end - 1e-9
    # a robot has at most one request open: its helps do not overlap either
    for r in range(len(scenario.failures.robots)):
        mine = [(h["request"], h["end"]) for h in log.helps if h["robot"] == r]
        for (_, end), (req, _) in zip(mine, mine[1:], strict=False):
            assert req >= end - 1e-9
    # FIFO: requests are served in the order they were made
    requests = [h["request"] for h in log.helps]
    assert requests == sorted(requests)


def _mixed(**over: Any) -> Scenario:
    return small_scenario(
        policies=[{"name": "random"}, {"name": "linucb_hybrid"}, {"name": "klempucb"}],
        failures={"robots": ["R1", "R2"]},
        rewards={"noise_sd": 0.01},
        **over,
    )


@pytest.mark.parametrize("explicit", [False, True])
def test_baseline_ledger_is_unchanged_with_the_features_absent(explicit):
    # the ledgers of these three cases as 74641ee wrote them (tests/make_ledger_values.py;
    # until then held as SHA-256 hashes of that text, which matched it): read back,
    # today's equal them to 10 significant digits, whatever bytes the CSV writer chooses
    absent = (
        {"tasks": None, "assistance": None, "light_time": None, "drift": None, "schedule": None}
        if explicit
        else {}
    )
    cases = {("small", 0): small_scenario(**absent), ("small", 1): small_scenario(**absent)}
    cases[("mixed", 0)] = _mixed(**absent)
    for (name, run), scenario in cases.items():
        columns = run_engine(scenario, run).columns
        text = header_line(columns) + LedgerFormatter().rows(columns)
        now = pd.read_csv(io.StringIO(text), keep_default_na=False)
        stored = pd.read_csv(GOLDEN / f"{name}-{run}.csv.gz", keep_default_na=False)
        assert list(now.columns) == list(stored.columns), name
        assert now.dtypes.equals(stored.dtypes), name
        for column in now.columns:
            if now[column].dtype.kind == "f":
                assert np.allclose(now[column], stored[column], rtol=1e-9, atol=1e-300), column
            else:
                assert now[column].tolist() == stored[column].tolist(), (name, column)


def test_resolved_task_scenario_round_trips(tmp_path: Path):
    scenario = task_scenario(
        light_time={"phase_days": 10.0}, assistance={}, drift={"sd_per_sol": 0.1}
    )
    again = Scenario.model_validate(scenario.resolved())
    assert again.resolved() == scenario.resolved()
    a = LedgerFormatter().rows(run_engine(scenario, 0).columns)
    assert a == LedgerFormatter().rows(run_engine(again, 0).columns)


@pytest.mark.slow
def test_study_and_analysis_run_on_a_task_scenario(tmp_path: Path):
    import analysis

    scenario = task_scenario(
        policies=["random", "informed_static", "linucb_hybrid"],
        subtasks=[dict(s, failure_probability=0.5) for s in SUBTASKS],
        assistance={},
        light_time={},
        runs=3,
        output={"trace_run": 0},
    )
    report = run_study(scenario, tmp_path / "out", jobs=1)
    assert report.ok
    rep = analysis.analyze(tmp_path / "out")
    assert set(rep.summary["policy"]) == {"random", "informed_static", "linucb_hybrid"}
