"""``stop:``: a study, and each sweep cell, ends at the first look (in run order, on
committed runs) at which every paired difference is known to +-half_width; its ledger
is the first runs of the study that ran them all, whatever ``--jobs``, and a resume
with a tighter or looser rule continues it (mission/study/stopping.py)."""

from __future__ import annotations

import gzip
import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from conftest import small_scenario

from analysis.sequential import mixture_rho, sequence_half_width
from ledger.contract import LEDGER_RECORD_FILE, MANIFEST_FILE
from ledger.read import read_ledger
from mission.cli import main
from mission.config import Scenario, load_scenario
from mission.config.loading import load_saved_scenario
from mission.study import run_study

POLICIES = ["informed_static", "linucb_hybrid", "random"]
RUNS = 30


def scenario(stop: dict[str, Any] | None, **over: Any) -> Scenario:
    data: dict[str, Any] = {
        "policies": POLICIES,
        "runs": RUNS,
        "output": {"trace_run": None},
        "stop": stop,
    }
    data.update(over)
    return small_scenario(**data)


def lines_by_run(path: Path) -> tuple[bytes, list[tuple[int, bytes]]]:
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rb") as fh:
        header, *rows = fh.readlines()
    return header, [(int(r.split(b",", 1)[0]), r) for r in rows]


def first_runs(path: Path, n: int) -> bytes:
    """The bytes of a ledger cut to its first ``n`` runs (header kept)."""
    header, rows = lines_by_run(path)
    return header + b"".join(r for run, r in rows if run < n)


@pytest.fixture(scope="module")
def full(tmp_path_factory) -> tuple[Path, pd.DataFrame]:
    """The study run whole (no rule) and its per-run final regret, runs x policies."""
    out = tmp_path_factory.mktemp("full") / "out"
    run_study(scenario(None), out, jobs=1)
    ledger = read_ledger(out / "ledger.csv", ["run", "policy", "event", "cum_regret", "regret"])
    from analysis.runs import per_run

    runs = per_run(ledger)
    runs["policy"] = runs["policy"].astype(str)
    wide = runs.pivot(index="run", columns="policy", values="final_cum_regret")[POLICIES]
    return out, wide


def widths(wide: pd.DataFrame, n: int, min_runs: int) -> float:
    """The widest confidence-sequence half-width of the paired differences from
    informed_static after ``n`` runs (a twin of the rule, for choosing targets)."""
    d = wide[["linucb_hybrid", "random"]].sub(wide["informed_static"], axis=0).to_numpy()[:n]
    sd = d.std(axis=0, ddof=1)
    return float(np.max(sequence_half_width(sd, n, 0.05, mixture_rho(0.05, min_runs))))


def target_stopping_at(wide: pd.DataFrame, look: int, min_runs: int, block: int) -> float:
    """A half-width the rule first meets at ``look`` (between its widths there and at
    every earlier look)."""
    earlier = min(widths(wide, n, min_runs) for n in range(min_runs, look, block))
    here = widths(wide, look, min_runs)
    assert here < earlier, "this seed's widths do not narrow there: choose another look"
    return (here + earlier) / 2


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_stopped_study_holds_the_first_runs_of_the_whole_one(full, tmp_path, jobs):
    whole, wide = full
    h = target_stopping_at(wide, 15, 5, 5)
    out = tmp_path / "out"
    report = run_study(scenario({"half_width": h, "min_runs": 5, "block": 5}), out, jobs=jobs)
    # the strongest check: the very bytes of the first 15 runs of the study that ran all
    assert (out / "ledger.csv").read_bytes() == first_runs(whole / "ledger.csv", 15)
    assert report.runs_saved == RUNS - 15
    manifest = json.loads((out / MANIFEST_FILE).read_text())
    assert (manifest["runs_done"], manifest["runs_asked"]) == (15, RUNS)
    entry = manifest["stopped"][""]
    assert entry["reached"] and entry["runs_done"] == 15
    assert entry["reason"] == f"every paired half-width <= {h:.4g} after 15 runs"
    record = json.loads((out / LEDGER_RECORD_FILE).read_text())
    assert (record["runs"], record["joined"], record["asked"]) == (15, 15, RUNS)
    assert not (out / ".parts").exists()


def test_the_rule_never_met_runs_every_run_and_says_so(full, tmp_path):
    whole, wide = full
    out = tmp_path / "out"
    tiny = widths(wide, RUNS, 5) / 2
    run_study(scenario({"half_width": tiny, "min_runs": 5, "block": 5}), out, jobs=1)
    assert (out / "ledger.csv").read_bytes() == (whole / "ledger.csv").read_bytes()
    entry = json.loads((out / MANIFEST_FILE).read_text())["stopped"][""]
    assert entry["runs_done"] == RUNS and not entry["reached"]
    assert entry["reason"].startswith(f"not reached in {RUNS} runs")


@pytest.mark.parametrize("format", ["csv", "csv.gz", "parquet"])
def test_a_resume_with_a_tighter_rule_continues_and_a_looser_one_keeps_every_run(
    full, tmp_path, format
):
    """Tighter: more runs, none run again (the stopped ledger is reopened into its
    parts), the ledger the first runs of the whole study; looser: nothing to run, and
    the runs held are kept (never dropped to the looser point)."""
    whole, wide = full
    loose = target_stopping_at(wide, 10, 5, 5)
    tight = target_stopping_at(wide, 20, 5, 5)
    output = {"trace_run": None, "compress": format == "csv.gz"}
    if format == "parquet":
        pytest.importorskip("pyarrow")
        output["format"] = "parquet"
    out = tmp_path / "out"
    rule = {"min_runs": 5, "block": 5}
    run_study(scenario({**rule, "half_width": loose}, output=output), out, jobs=1)
    again = run_study(
        scenario({**rule, "half_width": tight}, output=output), out, jobs=2, resume=True
    )
    assert again.runs_resumed == 10 and again.runs_done == 20
    ledger = (
        out / {"csv": "ledger.csv", "csv.gz": "ledger.csv.gz", "parquet": "ledger.parquet"}[format]
    )
    columns = ["run", "policy", "event", "regret"]
    got = read_ledger(ledger, columns)
    assert sorted(got["run"].unique()) == list(range(20))
    want = read_ledger(whole / "ledger.csv", columns)
    want = want[want["run"] < 20].reset_index(drop=True)
    pd.testing.assert_frame_equal(got.astype({"policy": str}), want.astype({"policy": str}))
    if format == "csv":
        assert ledger.read_bytes() == first_runs(whole / "ledger.csv", 20)
    before = json.loads((out / LEDGER_RECORD_FILE).read_text())["files"]
    third = run_study(
        scenario({**rule, "half_width": loose}, output=output), out, jobs=1, resume=True
    )
    assert third.runs_done == third.runs_resumed == 20  # nothing run, nothing dropped
    assert json.loads((out / LEDGER_RECORD_FILE).read_text())["files"] == before
    entry = json.loads((out / MANIFEST_FILE).read_text())["stopped"][""]
    assert entry["runs_done"] == 20 and "already held 20 runs" in entry["reason"]
    # without a rule the study runs to the end, the stopped runs kept
    last = run_study(scenario(None, output=output), out, jobs=1, resume=True)
    assert last.runs_resumed == 20 and last.runs_done == RUNS
    assert "stopped" not in json.loads((out / MANIFEST_FILE).read_text())


def test_a_stopped_study_analyses_with_its_runs_and_says_why(full, tmp_path, capsys):
    """runs.csv holds the runs kept, and the values the rule used are its values; the
    report and the terminal say where and why it stopped."""
    _, wide = full
    h = target_stopping_at(wide, 15, 5, 5)
    out = tmp_path / "out"
    report = run_study(scenario({"half_width": h, "min_runs": 5, "block": 5}), out, jobs=1)
    assert main(["analyze", str(out), "--no-figures"]) == 0
    runs = pd.read_csv(out / "runs.csv")
    assert sorted(runs["run"].unique()) == list(range(15))
    used = report.stops[""].values
    for row in runs.itertuples():
        assert used[row.run][row.policy] == pytest.approx(row.final_regret, rel=1e-12)
    said = capsys.readouterr().out
    assert "Stopping rule" in " ".join(said.split()) and "15 of 30 runs done" in said
    assert (
        f"15 of 30 runs done: every paired half-width &lt;= {h:.4g} after 15 runs"
        in (out / "report.html").read_text()
    )


def test_in_task_mode_the_rule_reads_the_tasks_completed_runs_csv_holds(tmp_path):
    from test_completions import PLAN, TEN_MINUTES, tasks_scenario

    out = tmp_path / "out"
    failing = [{**s, "failure_probability": 0.4} for s in TEN_MINUTES]
    s = tasks_scenario(
        runs=12,
        subtasks=failing,
        tasks={"default": PLAN},
        stop={"half_width": 1e-9, "min_runs": 5, "block": 5},
    )
    report = run_study(s, out, jobs=1)
    assert main(["analyze", str(out), "--no-figures"]) == 0
    runs = pd.read_csv(out / "runs.csv")
    used = report.stops[""].values
    assert report.stops[""].column == "tasks_done"
    assert len(runs) == 2 * len(used)
    assert runs["tasks_completed"].nunique() > 1  # the runs differ: the values are read
    for row in runs.itertuples():
        assert used[row.run][row.policy] == row.tasks_completed


def test_each_sweep_cell_stops_on_its_own_and_sweep_csv_says_where(tmp_path):
    import yaml

    data = {
        "name": "stopsweep",
        "clock": {"duration_days": 0.3},
        "actors": {"crew": 2, "ground": 2},
        "policies": ["informed_static", "linucb_hybrid"],
        "runs": 30,
        "seed": 5,
        "output": {"trace_run": None},
        "stop": {"half_width": 5, "min_runs": 5, "block": 5},
        "sweep": {"grid": {"humans.proficiency_step": [0.0, 0.1]}},
    }
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    assert main([str(path), "--out", str(out), "--no-figures", "--jobs", "2"]) == 0
    table = pd.read_csv(out / "sweep.csv").set_index("cell")
    stopped = json.loads((out / MANIFEST_FILE).read_text())["stopped"]
    assert set(stopped) == set(table.index)
    for cell, row in table.iterrows():
        assert row["runs"] == stopped[cell]["runs_done"] == row["runs_needed"]
        assert row["runs_asked"] == 30 and row["stop_reason"] == stopped[cell]["reason"]
        assert len(read_ledger(out / cell / "ledger.csv", ["run"])["run"].unique()) == row["runs"]
    assert table["runs"].nunique() == 2  # the cells stopped at different looks


def test_analysis_sequential_in_a_new_scenario_points_to_stop_but_an_old_folder_loads(
    tmp_path,
):
    import yaml

    from mission.config import ScenarioError

    data = {"name": "old", "actors": {"crew": 1, "ground": 1}}
    data["analysis"] = {"sequential": {"half_width": 3.0, "min_runs": 5, "block": 1}}
    path = tmp_path / "scenario.resolved.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ScenarioError, match="replaced by the top-level key 'stop'"):
        load_scenario(path)
    saved = load_saved_scenario(path)  # as an earlier version wrote it: reports only
    assert saved.stop is None and saved.analysis.sequential.half_width == 3.0


def test_the_rule_is_not_part_of_the_fingerprint():
    base = scenario(None)
    assert scenario({"half_width": 1.0}).fingerprint() == base.fingerprint()
    assert scenario(None, runs=RUNS + 1).fingerprint() != base.fingerprint()


def test_the_run_command_analyses_a_stopped_study_the_same_with_any_jobs(full, tmp_path):
    """``mission-sim run`` analyses from the columns it kept in memory when it has every
    run it keeps (a run past the point among them: from the ledger): the same files."""
    import yaml

    _, wide = full
    h = target_stopping_at(wide, 15, 5, 5)
    data = scenario({"half_width": h, "min_runs": 5, "block": 5}).source_data
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    texts = []
    for jobs in ("1", "2"):
        out = tmp_path / f"out{jobs}"
        assert main([str(path), "--out", str(out), "--no-figures", "--jobs", jobs]) == 0
        texts.append([(out / f).read_text() for f in ("runs.csv", "summary.csv", "paired.csv")])
    assert texts[0] == texts[1]
    assert sorted(pd.read_csv(tmp_path / "out1" / "runs.csv")["run"].unique()) == list(range(15))


def test_a_stopped_task_mode_study_resumes_with_its_tasks_csv(tmp_path):
    """Task mode: the reopened cell's tasks.csv rows go back into their parts too, and the
    resumed study's ledger and tasks.csv are the first runs of the study run whole."""
    from test_completions import PLAN, TEN_MINUTES, tasks_scenario

    failing = [{**s, "failure_probability": 0.4} for s in TEN_MINUTES]

    def task_study(h: float | None) -> Scenario:
        return tasks_scenario(
            runs=12,
            subtasks=failing,
            tasks={"default": PLAN},
            analysis={"primary": "regret"},  # tasks completed tie here: regret differs
            policies=["random", "linucb_hybrid", "informed_static"],
            stop=None if h is None else {"half_width": h, "min_runs": 5, "block": 1},
        )

    run_study(task_study(None), tmp_path / "whole", jobs=1)
    out = tmp_path / "out"
    assert run_study(task_study(1000.0), out, jobs=1).runs_done == 5
    again = run_study(task_study(0.01), out, jobs=2, resume=True)
    assert (again.runs_resumed, again.runs_done, again.rejected) == (5, 12, [])
    for name in ("ledger.csv", "tasks.csv"):
        assert (out / name).read_bytes() == (tmp_path / "whole" / name).read_bytes()


def test_an_interrupted_stopped_study_resumes_to_the_same_ledger(full, tmp_path):
    """Ctrl-C between looks keeps the committed runs; the resumed study stops where the
    uninterrupted one did, with the same bytes."""
    whole, wide = full
    h = target_stopping_at(wide, 15, 5, 5)
    rule = {"half_width": h, "min_runs": 5, "block": 5}
    out = tmp_path / "out"

    def interrupt(done: int, total: int) -> None:
        if done == 12:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(scenario(rule), out, jobs=1, on_progress=interrupt)
    entry = json.loads((out / MANIFEST_FILE).read_text())["stopped"][""]
    assert entry["runs_done"] == 12 and "interrupted" in entry["reason"]
    again = run_study(scenario(rule), out, jobs=2, resume=True)
    # at least the 12 it had processed (a work item's worker commits all its runs)
    assert again.runs_resumed >= 12 and again.runs_done == 15
    assert (out / "ledger.csv").read_bytes() == first_runs(whole / "ledger.csv", 15)


def test_a_study_keeping_runs_only_stops_at_the_same_point_and_resumes(full, tmp_path):
    """output.keep: runs: the rule reads runs.csv's rows (the parts hold nothing else),
    stops where the events-keeping study stops, and a tighter resume reopens runs.csv
    into its runs' parts: the result is the runs-only table of the first runs."""
    whole, wide = full
    rule = {"min_runs": 5, "block": 5}
    loose = target_stopping_at(wide, 10, 5, 5)
    tight = target_stopping_at(wide, 20, 5, 5)
    output = {"trace_run": None, "keep": "runs"}
    every = tmp_path / "every"
    run_study(scenario(None, output=output), every, jobs=1)
    out = tmp_path / "out"
    first = run_study(scenario({**rule, "half_width": loose}, output=output), out, jobs=2)
    assert first.runs_done == 10
    table = (every / "runs.csv").read_text().splitlines(keepends=True)
    run_column = table[0].rstrip("\n").split(",").index("run")

    def first_of_every(n: int) -> str:
        return table[0] + "".join(r for r in table[1:] if int(r.split(",")[run_column]) < n)

    assert (out / "runs.csv").read_text() == first_of_every(10)
    again = run_study(
        scenario({**rule, "half_width": tight}, output=output), out, jobs=2, resume=True
    )
    assert again.runs_resumed == 10 and again.runs_done == 20
    assert (out / "runs.csv").read_text() == first_of_every(20)
    entry = json.loads((out / MANIFEST_FILE).read_text())["stopped"][""]
    assert entry["runs_done"] == 20 and entry["reached"]
