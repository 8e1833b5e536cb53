"""Task mode: goals, tasks and subtasks completed per run, policy and robot (tasks.csv).

Known answers by hand from fixed durations; invariants on real plans; the table
travels through the study's parts, is verified on resume and joined beside the ledger.
"""

from __future__ import annotations

import filecmp
import json
import shutil
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from conftest import small_scenario

import analysis
from analysis.figures import with_completions
from analysis.task_outcomes import COMPLETION_SUMMARY_COLUMNS, NOT_RECORDED, completion_outcomes
from ledger.contract import COMPLETION_COLUMNS, COMPLETIONS_FILE, PARTS_DIR
from ledger.record import file_entry
from mission.cli import main
from mission.config import Scenario, load_scenario
from mission.engine.kernel import OnlineDecisions
from mission.engine.model import RequestModel, knowledge, make_selector
from mission.engine.tasks import ENDS_GOAL, ENDS_NOTHING, ENDS_TASK, plan_ends, run_tasks
from mission.engine.tasks import simulate_policy as simulate
from mission.study import StudyError, run_study
from mission.world import run_seed

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
FIXED = {"duration_distribution": "fixed"}
TEN_MINUTES = [
    {"name": n, "duration_minutes": 10.0, "failure_probability": 0.0}
    for n in ("navigate", "manipulate", "handle_sample")
]
PLAN = {
    "goals": [
        {
            "name": "site",
            "tasks": [
                {"name": "drive", "subtasks": ["navigate"]},
                {"name": "core", "subtasks": ["manipulate", "handle_sample"]},
            ],
        },
        {"name": "home", "tasks": [{"name": "back", "subtasks": ["navigate"]}]},
    ]
}


def tasks_scenario(**over: Any) -> Scenario:
    data: dict[str, Any] = {
        "failures": {"mode": "tasks", "robots": ["R1", "R2"]},
        "subtasks": TEN_MINUTES,
        "tasks": {"default": PLAN, **FIXED},
        # 440 minutes, one tick a minute
        "clock": {"duration_days": 440 / 1440, "hours_per_day": 24.0, "tick_minutes": 1.0},
        "policies": ["random", "informed_static"],
    }
    data.update(over)
    return small_scenario(**data)


def log_of(scenario: Scenario, policy: int = 0, run: int = 0):
    model = RequestModel(scenario)
    seed = run_seed(scenario.seed, run)
    told = knowledge(model, None)  # what an uninformed policy is told
    decisions = OnlineDecisions(model, make_selector(scenario, model, policy, seed, told))
    return simulate(scenario, model, seed, decisions)


def test_plan_ends_mark_the_last_subtask_of_each_task_and_goal():
    scenario = tasks_scenario()
    plan = scenario.tasks.default
    assert plan_ends(plan) == [ENDS_TASK, ENDS_NOTHING, ENDS_GOAL, ENDS_GOAL]
    queue = tasks_scenario(tasks={"default": {"queue": ["navigate", "manipulate"]}}).tasks.default
    assert plan_ends(queue) == [ENDS_NOTHING, ENDS_GOAL]


def test_known_answer_without_failures():
    # 10-minute subtasks, never failing, a 40-minute pass repeated over 440 minutes:
    # subtasks end at 10, 20, ..., 440 (44: one ending at the horizon counts); drive at
    # 10 + 40k (k = 0..10: 11), core and so goal site at 30 + 40k (11), back and goal
    # home at 40 + 40k (11): 33 tasks, 22 goals
    scenario = tasks_scenario()
    assert scenario.clock.duration_ticks == 440
    log = log_of(scenario)
    assert log.helps == []
    for robot in (0, 1):
        assert log.counts(robot) == (44, 33, 22)
    mine = [c for c in log.completions if c.robot == 0]
    assert mine[-1].tick == 440 and mine[-1].task == "back"
    assert [(c.tick, c.task, c.goal_done) for c in mine[:4]] == [
        (10.0, "drive", False),
        (30.0, "core", True),
        (40.0, "back", True),
        (50.0, "drive", False),
    ]
    assert [c.goal for c in mine[:3]] == ["site", "site", "home"]


def test_known_answer_with_help_one_actor_two_robots():
    # subtasks always fail, one crew member helps for a fixed 30 minutes: she helps R1
    # 10-40, R2 40-70, R1 70-100, ... so R1 finishes a subtask at 40 + 60k and R2 at
    # 70 + 60k; over 440 minutes each finishes 7, and with two subtasks per task and goal
    # (a queue) completes 3 (R1 at 100, 220, 340; R2 at 130, 250, 370)
    subtasks = [dict(s, failure_probability=1.0) for s in TEN_MINUTES]
    scenario = tasks_scenario(
        subtasks=subtasks,
        actors={"crew": 1},
        tasks={"default": {"queue": ["navigate", "manipulate"]}, **FIXED},
        assistance={"duration": {"crew": {"distribution": "fixed", "mean_minutes": 30}}},
    )
    log = log_of(scenario)
    assert log.counts(0) == (7, 3, 3) and log.counts(1) == (7, 3, 3)
    assert [c.tick for c in log.completions] == [100, 130, 220, 250, 340, 370]
    # a task completes when the help of its last subtask ends, never before
    ends = {h["end"] for h in log.helps}
    assert all(c.tick in ends for c in log.completions)


def test_no_repeat_completes_the_plan_once():
    log = log_of(tasks_scenario(tasks={"default": dict(PLAN, repeat=False), **FIXED}))
    assert log.counts(0) == (4, 3, 2)


def test_run_tasks_reports_every_policy_and_robot_in_order():
    scenario = tasks_scenario()
    result = run_tasks(scenario, 0)
    assert [(p, r) for p, r, *_ in result.completions] == [
        ("random", "R1"),
        ("random", "R2"),
        ("informed_static", "R1"),
        ("informed_static", "R2"),
    ]
    assert {tuple(row[2:]) for row in result.completions} == {(44, 33, 22)}


@pytest.fixture(scope="module")
def traverse() -> Scenario:
    # the policies that need no oracle's counts (log_of has none)
    policies = [{"name": "random"}, {"name": "uninformed_static"}, {"name": "klempucb"}]
    return load_scenario(SCENARIOS / "mars_traverse.yaml", {"runs": 2, "policies": policies})


@pytest.mark.slow
def test_invariants_on_the_traverse(traverse):
    for run in range(2):
        for policy in range(len(traverse.policies)):
            log = log_of(traverse, policy, run)
            for robot in range(2):
                subtasks, tasks, goals = log.counts(robot)
                assert 0 < goals <= tasks <= subtasks
                # every subtask begun finished, but perhaps the last (cut by the horizon)
                assert len(log.work[robot]) - 1 <= subtasks <= len(log.work[robot])


@pytest.mark.slow
def test_a_robot_never_kept_waiting_completes_at_least_as_much(traverse):
    # common random numbers: a robot draws the same durations and failures in every
    # world; without help time or light-time it resumes at once (actors are never
    # held), so each of its subtasks ends no later than in a world where it waits
    instant = traverse.model_copy(update={"assistance": None, "light_time": None})
    for policy in range(len(traverse.policies)):
        slow, fast = log_of(traverse, policy), log_of(instant, policy)
        assert fast.helps and all(h["end"] == h["request"] for h in fast.helps)
        for robot in range(2):
            assert all(f >= s for f, s in zip(fast.counts(robot), slow.counts(robot), strict=True))
        assert fast.counts(0) != slow.counts(0)  # the traverse's waits do cost work


# --------------------------------------------------------------------------- the study


def _study(out: Path, runs: int = 4, **kw: Any) -> Scenario:
    scenario = tasks_scenario(
        subtasks=[dict(s, failure_probability=0.3) for s in TEN_MINUTES],
        assistance={"duration": {"crew": {"mean_minutes": 20}, "ground": {"mean_minutes": 10}}},
        tasks={"default": PLAN},
        runs=runs,
    )
    report = run_study(scenario, out, **kw)
    assert report.ok, report
    return scenario


@pytest.mark.slow
def test_the_study_writes_tasks_csv_beside_the_ledger(tmp_path):
    scenario = _study(tmp_path / "a", jobs=2)
    table = pd.read_csv(tmp_path / "a" / COMPLETIONS_FILE)
    assert tuple(table.columns) == COMPLETION_COLUMNS
    assert len(table) == 4 * 2 * 2  # runs x policies x robots
    for run in range(4):
        expected = run_tasks(scenario, run).completions
        got = table[table["run"] == run].drop(columns="run").itertuples(index=False)
        assert [tuple(row) for row in got] == list(expected)
    assert not (tmp_path / "a" / PARTS_DIR).exists()
    _study(tmp_path / "b", jobs=1)
    assert filecmp.cmp(tmp_path / "a" / COMPLETIONS_FILE, tmp_path / "b" / COMPLETIONS_FILE)


def test_study_mode_writes_no_tasks_csv(tmp_path):
    assert run_study(small_scenario(runs=2), tmp_path, jobs=1).ok
    assert not (tmp_path / COMPLETIONS_FILE).exists()


def _interrupted(out: Path, after: int) -> None:
    def stop(done: int, total: int) -> None:
        if done == after:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _study(out, jobs=1, on_progress=stop)


@pytest.mark.slow
def test_resume_keeps_the_table_byte_identical(tmp_path):
    _study(tmp_path / "whole", jobs=1)
    out = tmp_path / "cut"
    _interrupted(out, 2)
    assert len(list((out / PARTS_DIR).glob("tasks-*.csv"))) == 2
    report = run_study(load_scenario(out / "scenario.resolved.yaml"), out, jobs=1, resume=True)
    assert report.ok and report.runs_resumed == 2 and not report.rejected
    for name in (COMPLETIONS_FILE, "ledger.csv"):
        assert filecmp.cmp(out / name, tmp_path / "whole" / name, shallow=False)


@pytest.mark.parametrize("damage", ["edit", "remove", "stray"])
@pytest.mark.slow
def test_resume_reruns_a_run_whose_completions_part_is_damaged(tmp_path, damage):
    _study(tmp_path / "whole", jobs=1)
    out = tmp_path / "cut"
    _interrupted(out, 3)
    parts = out / PARTS_DIR
    (part,) = parts.glob("tasks-000001-*.csv")
    if damage == "edit":
        part.write_bytes(part.read_bytes().replace(b",R1,", b",R2,", 1))
    elif damage == "remove":
        part.unlink()
    else:  # a kill between the two writes of run 3: its completions part alone
        part.with_name(part.name.replace("000001", "000003")).write_bytes(part.read_bytes())
    notices: list[str] = []
    scenario = load_scenario(out / "scenario.resolved.yaml")
    report = run_study(scenario, out, jobs=1, resume=True, on_notice=notices.append)
    assert report.ok
    if damage == "stray":
        assert report.runs_resumed == 3 and not report.rejected
    else:
        why = "checksum mismatch" if damage == "edit" else "tasks.csv rows (tasks-000001-...)"
        assert report.runs_resumed == 2 and [r for _, r, _ in report.rejected] == [1]
        assert why in report.rejected[0][2] and "run 1: " in notices[0]
    for name in (COMPLETIONS_FILE, "ledger.csv"):
        assert filecmp.cmp(out / name, tmp_path / "whole" / name, shallow=False)


@pytest.mark.slow
def test_a_missing_or_changed_tasks_csv_is_not_a_finished_study(tmp_path):
    scenario = _study(tmp_path, runs=2, jobs=1)
    table = tmp_path / COMPLETIONS_FILE
    before = table.read_bytes()
    table.write_bytes(before[:-10])
    assert main(["analyze", str(tmp_path), "--no-figures"]) == 2
    # resume names it and the runs it touches (all: their parts were joined) ...
    with pytest.raises(StudyError, match=r"tasks.csv: is \d+ bytes, its record says \d+: "):
        run_study(scenario, tmp_path, jobs=1, resume=True)
    assert table.read_bytes() == before[:-10]  # ... changing nothing
    report = run_study(scenario, tmp_path, jobs=1, resume=True, force=True)
    assert report.runs_resumed == 0 and report.runs_done == 2
    assert table.read_bytes() == before
    table.unlink()
    notices: list[str] = []
    run_study(scenario, tmp_path, jobs=1, resume=True, force=True, on_notice=notices.append)
    assert notices == [
        f"{table}: is missing (the record lists it); rerunning all 2 run(s) (--force)"
    ]
    assert table.read_bytes() == before


# --------------------------------------------------------------------------- the analysis


def test_completion_outcomes_known_answer():
    # policy p: run 0 completes 3 + 1 tasks (2 goals), run 1 completes 6 (3 goals):
    # mean 5 tasks, t(0.975, 1) x sd (sqrt 2) / sqrt 2 = 12.706 either side
    table = pd.DataFrame(
        [(0, "p", "R1", 9, 3, 2), (0, "p", "R2", 2, 1, 0), (1, "p", "R1", 12, 6, 3)],
        columns=COMPLETION_COLUMNS,
    )
    (row,) = completion_outcomes(table).to_dict("records")
    assert row["subtasks_per_run"] == pytest.approx(11.5)
    assert row["tasks_per_run"] == pytest.approx(5.0)
    assert row["tasks_ci_high"] - 5.0 == pytest.approx(12.7062, abs=1e-4)
    assert (row["goals_per_run"], row["goals_ci_low"]) == pytest.approx((2.5, 2.5 - 6.3531), 1e-4)
    merged = with_completions(
        pd.DataFrame({"policy": ["p", "p"], "run": [1, 0], "events": [4, 5]}), table
    )
    assert merged["tasks_done"].tolist() == [6, 4] and merged["goals_done"].tolist() == [3, 2]


@pytest.fixture(scope="module")
def analysed(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("analysed")
    _study(out, runs=3, jobs=1)
    return out


def _copy(folder: Path, into: Path) -> Path:
    shutil.copytree(folder, into, ignore=shutil.ignore_patterns(".lock", "figures"))
    return into


@pytest.mark.slow
def test_analyze_reports_tasks_and_goals_per_run(analysed, tmp_path, capsys):
    folder = _copy(analysed, tmp_path / "a")
    report = analysis.analyze(folder)
    table = pd.read_csv(folder / COMPLETIONS_FILE)
    per_run = table.groupby(["policy", "run"])["tasks_done"].sum()
    summary = report.summary.set_index("policy")
    for policy in ("random", "informed_static"):
        assert summary.loc[policy, "tasks_per_run"] == pytest.approx(per_run[policy].mean())
    assert report.completions_note is None
    assert main(["analyze", str(folder)]) == 0
    printed = capsys.readouterr().out
    assert "work completed per run" in printed
    figure = (folder / "figures" / "task_outcomes.svg").read_text()
    assert "tasks completed per run" in figure and "goals completed per run" in figure
    page = (folder / "report.html").read_text()
    assert "Work completed" in page and "tasks_ci_low" in page
    written = pd.read_csv(folder / "summary.csv")
    assert set(COMPLETION_SUMMARY_COLUMNS) <= set(written.columns)


@pytest.mark.slow
def test_a_folder_without_tasks_csv_still_analyses_and_says_so(analysed, tmp_path, capsys):
    folder = _copy(analysed, tmp_path / "old")
    (folder / COMPLETIONS_FILE).unlink()
    # as a version from before tasks.csv wrote it: a record of the ledger's size alone
    rec = json.loads((folder / "ledger.record.json").read_text())
    ledger_bytes = (folder / "ledger.csv").stat().st_size
    old = {k: rec[k] for k in ("ledger", "runs", "joined", "missing", "rows")}
    (folder / "ledger.record.json").write_text(json.dumps({**old, "bytes": ledger_bytes}))
    report = analysis.analyze(folder)
    assert report.completions_note == NOT_RECORDED and report.completions is None
    assert "tasks_per_run" not in report.summary and "idle_hours" in report.summary
    assert main(["analyze", str(folder), "--overwrite"]) == 0
    out = capsys.readouterr().out
    assert "tasks.csv is absent" in " ".join(out.split())
    assert "not recorded" in (folder / "report.html").read_text()
    assert "tasks completed per run" not in (folder / "figures" / "task_outcomes.svg").read_text()


def _rerecorded(folder: Path) -> None:
    """The record made to vouch for ``tasks.csv`` as it is now (what a writer with a bug
    would have recorded), so that the rules on its contents, not the record, see it."""
    path = folder / "ledger.record.json"
    rec = json.loads(path.read_text())
    for entry in rec["files"]:
        if entry["path"] == COMPLETIONS_FILE:
            entry.update(file_entry(folder, folder / COMPLETIONS_FILE, entry["rows"]))
    path.write_text(json.dumps(rec))


def _edit(old: bytes, new: bytes):
    return lambda data: data.replace(old, new, 1)


@pytest.mark.parametrize(
    ("damage", "why"),
    [
        (
            _edit(b"goals_done\n", b"goals\n"),
            "columns run, policy, robot, subtasks_done, tasks_done, goals",
        ),
        (lambda d: d.replace(b"\n0,random,R1,", b"\n0,random,R1,x", 1), "line 2: subtasks_done is"),
        (lambda d: d[: d.index(b"\n") + 1], "no rows"),
        (lambda d: d + d.split(b"\n")[1] + b"\n", "a second time"),
        (lambda d: d.replace(b"\n2,", b"\n7,"), "holds run(s) 7, which the ledger does not"),
        (
            lambda d: b"\n".join(x for x in d.split(b"\n") if not x.startswith(b"2,")),
            "lacks run(s) 2",
        ),
        (lambda d: d.replace(b"\n0,random,", b"\n0,randomised,", 1), "policy 'randomised'"),
        (lambda d: b"\xff\xfe\x00garbage", "cannot be read as a table"),
    ],
)
def test_a_damaged_tasks_csv_is_named_and_left_out(analysed, tmp_path, damage, why):
    folder = _copy(analysed, tmp_path / "bad")
    path = folder / COMPLETIONS_FILE
    path.write_bytes(damage(path.read_bytes()))
    _rerecorded(folder)
    report = analysis.analyze(folder)
    assert report.completions is None and "tasks_per_run" not in report.summary
    assert why in report.completions_note and str(path) in report.completions_note


def test_goals_above_tasks_are_refused_at_their_line(analysed, tmp_path):
    folder = _copy(analysed, tmp_path / "order")
    path = folder / COMPLETIONS_FILE
    lines = path.read_text().splitlines(keepends=True)
    run, policy, robot, subtasks, tasks, _ = lines[3].strip().split(",")
    lines[3] = f"{run},{policy},{robot},{subtasks},{tasks},{int(tasks) + 1}\n"
    path.write_text("".join(lines))
    _rerecorded(folder)
    note = analysis.analyze(folder).completions_note
    assert f"line 4: {int(tasks) + 1} goals, {tasks} tasks" in note


def test_a_task_mode_study_is_joined_before_run_study_returns(tmp_path, monkeypatch):
    # its analysis reads the ledger's task columns and tasks.csv from disk at once
    from mission.study import StudyReport

    def background(self, lock):
        pytest.fail("a task-mode study's parts were joined in the background")

    monkeypatch.setattr(StudyReport, "join_in_background", background)
    _study(tmp_path, runs=2, jobs=1, background=True)
    assert (tmp_path / COMPLETIONS_FILE).is_file() and (tmp_path / "ledger.csv").is_file()
