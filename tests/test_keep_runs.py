"""output.keep: runs: a study keeps runs.csv (and trace.csv), not its per-event ledger,
and every per-run result is the one a study keeping events gives."""

from __future__ import annotations

import contextlib
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from analysis.runs import per_run
from ledger.contract import (
    LEDGER_RECORD_FILE,
    PARTS_DIR,
    RUNS_COLUMNS,
    RUNS_KEPT_COLUMNS,
    RUNS_ONLY_NOTE,
    runs_only,
)
from ledger.read import STATS_COLUMNS, read_ledger
from mission.cli import main
from mission.config import ScenarioError, load_scenario
from mission.study import finished_runs, run_study

SCENARIO = {
    "name": "keep_runs",
    "clock": {"duration_days": 0.25},
    "actors": {"crew": 2, "ground": 2},
    "policies": ["informed_static", {"name": "linucb_hybrid", "alpha": 1.0}, "random"],
    "runs": 4,
    "seed": 11,
}


def _write(folder: Path, keep: str, **changes) -> Path:
    data = {**SCENARIO, **changes}
    data["output"] = {**data.get("output", {}), "keep": keep}
    path = folder / f"{data['name']}_{keep}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _lines(path: Path, columns: int | None = None) -> list[str]:
    """The file's lines, each cut to its first ``columns`` fields (text, not parsed)."""
    lines = path.read_text().splitlines()
    return [",".join(line.split(",")[:columns]) for line in lines] if columns else lines


@pytest.fixture(scope="module")
def studies(tmp_path_factory) -> tuple[Path, Path, str]:
    """(a runs-only study folder, the same study keeping events, the runs-only output)."""
    folder = tmp_path_factory.mktemp("keep")
    runs, events = folder / "runs", folder / "events"
    assert (
        main([str(_write(folder, "events")), "--out", str(events), "--no-figures", "--jobs", "1"])
        == 0
    )
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        path = _write(folder, "runs")
        assert main([str(path), "--out", str(runs), "--jobs", "2", "--no-figures"]) == 0
    return runs, events, printed.getvalue()


def test_runs_only_keeps_runs_csv_and_the_trace_and_no_events(studies):
    runs, events, _ = studies
    assert runs_only(runs) and not runs_only(events)
    assert not (runs / "ledger.csv").exists() and not (runs / PARTS_DIR).exists()
    record = json.loads((runs / LEDGER_RECORD_FILE).read_text())
    assert record["ledger"] == "runs.csv"
    assert [e["path"] for e in record["files"]] == ["runs.csv", "trace.csv"]
    assert record["rows"] == 4 * 3  # one row per policy and run
    assert (runs / "trace.csv").read_bytes() == (events / "trace.csv").read_bytes()


def test_runs_csv_is_the_events_study_runs_table(studies):
    runs, events, _ = studies
    header = _lines(runs / "runs.csv")[0].split(",")
    assert header == [*RUNS_COLUMNS, *RUNS_KEPT_COLUMNS]
    # the same text, value for value: the worker's sums are those of the ledger's rows
    assert _lines(runs / "runs.csv", len(RUNS_COLUMNS)) == _lines(events / "runs.csv")
    table = pd.read_csv(runs / "runs.csv")
    truth = per_run(read_ledger(events, STATS_COLUMNS))
    assert table["regret_sum"].tolist() == pytest.approx(truth["regret_sum"].tolist(), rel=1e-12)
    assert table["asleep_sum"].tolist() == truth["asleep_sum"].tolist()


@pytest.mark.parametrize("name", ["summary.csv", "paired.csv"])
def test_per_run_statistics_are_the_events_study_s(studies, name):
    runs, events, _ = studies
    assert (runs / name).read_text() == (events / name).read_text()


def test_per_event_statistics_are_skipped_with_one_line(studies):
    runs, events, printed = studies
    anova = pd.read_csv(runs / "anova.csv")
    assert anova["unit"].tolist() == ["run"]  # the per-event ANOVA needs every event
    assert anova.iloc[0].equals(pd.read_csv(events / "anova.csv").iloc[0])
    assert "output.keep: runs" in printed and "Traceback" not in printed
    assert "Crossover" not in printed
    page = (runs / "report.html").read_text()
    assert RUNS_ONLY_NOTE.split(",")[0] in page
    assert "Run timeline" not in page  # it needs the traced run's requests


@pytest.mark.slow
def test_a_runs_only_study_draws_the_figures_of_its_runs(studies, tmp_path, capsys):
    runs, _, _ = studies
    copy = tmp_path / "copy"
    shutil.copytree(runs, copy)
    assert main(["analyze", str(copy)]) == 0
    assert "Traceback" not in capsys.readouterr().err
    figures = sorted(p.name for p in (copy / "figures").glob("*.png"))
    assert figures == ["actor_trace.png", "paired.png", "regret_per_event.png"]


def test_analyze_and_compare_read_runs_csv(studies, tmp_path, capsys):
    runs, events, _ = studies
    before = (runs / "runs.csv").read_bytes()
    assert main(["analyze", str(runs), "--no-figures", "--no-report"]) == 0
    assert (runs / "runs.csv").read_bytes() == before  # the ledger is not rewritten
    capsys.readouterr()
    assert main(["compare", str(runs), str(events), "--out", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert "identical" in out  # the same worlds: each policy's runs are the same


def test_a_changed_runs_csv_is_refused(studies, tmp_path, capsys):
    runs, _, _ = studies
    copy = tmp_path / "copy"
    shutil.copytree(runs, copy)
    lines = (copy / "runs.csv").read_text().splitlines(keepends=True)
    fields = lines[1].split(",")
    last = fields[3][-1]  # one run's final regret, its last digit changed (same size)
    fields[3] = fields[3][:-1] + ("1" if last != "1" else "2")
    lines[1] = ",".join(fields)
    (copy / "runs.csv").write_text("".join(lines))
    capsys.readouterr()
    assert main(["analyze", str(copy), "--no-figures"]) == 2
    assert "runs.csv: does not match its record" in capsys.readouterr().err
    assert main(["resume", str(copy), "--no-figures"]) == 2
    assert "all 4 run(s) would have to be run again" in capsys.readouterr().err


def test_evaluate_refuses_a_runs_only_folder(studies, capsys):
    runs, _, _ = studies
    assert main(["evaluate", str(runs), "--policy", "random", "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert "kept runs only (output.keep: runs" in err and "output.keep: events" in err


def test_resume_with_the_other_keep_is_refused(studies, tmp_path, capsys):
    runs, events, _ = studies
    for folder, other in ((runs, "events"), (events, "runs")):
        before = sorted(p.name for p in folder.iterdir())
        path = _write(tmp_path, other)
        assert main([str(path), "--out", str(folder), "--resume", "--no-figures"]) == 2
        err = capsys.readouterr().err
        assert f"cannot resume: this study keeps {'events' if other == 'runs' else 'runs'}" in err
        assert f"output.keep: {other}" in err
        assert sorted(p.name for p in folder.iterdir()) == before


def test_interrupted_runs_only_study_resumes_to_the_same_runs_csv(tmp_path):
    scenario = load_scenario(_write(tmp_path, "runs", runs=8, clock={"duration_days": 0.1}))

    def stop_after(done: int, total: int) -> None:
        if done == 1:  # after the first block (its runs are committed together)
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(scenario, tmp_path / "a", jobs=1, on_progress=stop_after)
    kept = finished_runs(scenario, tmp_path / "a")
    assert 0 < kept < 8
    assert len(list((tmp_path / "a" / PARTS_DIR).glob("run-*.csv"))) == kept
    assert not (tmp_path / "a" / "runs.csv").exists()
    report = run_study(scenario, tmp_path / "a", jobs=1, resume=True)
    assert report.runs_resumed == kept and report.runs_done == 8
    run_study(scenario, tmp_path / "b", jobs=2)
    assert (tmp_path / "a" / "runs.csv").read_bytes() == (tmp_path / "b" / "runs.csv").read_bytes()


@pytest.mark.parametrize(
    ("change", "words"),
    [
        (
            {
                "failures": {"mode": "tasks", "robots": ["R1"]},
                "tasks": {"default": {"queue": ["navigate"]}},
            },
            "got 'runs' in task mode",
        ),
        ({"output": {"format": "parquet"}}, "got 'runs' with output.format: parquet"),
        ({"output": {"compress": True}}, "got 'runs' with output.compress"),
    ],
)
def test_keep_runs_is_refused_where_the_ledger_is_needed(tmp_path, change, words):
    with pytest.raises(ScenarioError, match="output.keep") as caught:
        load_scenario(_write(tmp_path, "runs", **change))
    assert words in str(caught.value)


def test_keep_events_is_the_fingerprint_of_before(tmp_path):
    """The default leaves the fingerprint (and so every folder's resume) as it was."""
    plain = load_scenario(_write(tmp_path, "events")).fingerprint()
    data = yaml.safe_load((tmp_path / "keep_runs_events.yaml").read_text())
    del data["output"]
    (tmp_path / "no_output.yaml").write_text(yaml.safe_dump(data))
    assert load_scenario(tmp_path / "no_output.yaml").fingerprint() == plain
    assert load_scenario(_write(tmp_path, "runs")).fingerprint() != plain


@pytest.mark.slow
def test_runs_only_sweep_gives_the_events_sweep_csv_and_map(tmp_path, capsys):
    # the crew varies: an events sweep fits the crossover's scaling on it, a runs-only
    # one has no crossover and says nothing of a fit
    sweep = {"grid": {"humans.proficiency_step": [0.0, 0.1], "actors.crew": [1, 2]}}
    changes = {
        "runs": 5,
        "clock": {"duration_days": 0.1},
        "policies": SCENARIO["policies"][:2],
        "output": {"trace_run": None},
        "sweep": sweep,
        "stop": {"half_width": 50, "min_runs": 5},
    }
    events, runs = tmp_path / "events", tmp_path / "runs"
    path = _write(tmp_path, "events", **changes)
    assert main([str(path), "--out", str(events), "--no-figures", "--jobs", "1"]) == 0
    capsys.readouterr()
    assert main([str(_write(tmp_path, "runs", **changes)), "--out", str(runs)]) == 0
    out = capsys.readouterr().out
    assert (runs / "sweep.csv").read_text() == (events / "sweep.csv").read_text()
    assert "runs_needed" in (runs / "sweep.csv").read_text().splitlines()[0]
    assert (runs / "summary.csv").read_text() == (events / "summary.csv").read_text()
    cells = sorted(p for p in runs.iterdir() if p.is_dir() and p.name != "figures")
    assert len(cells) == 4 and all(runs_only(c) for c in cells)
    assert not any((c / "ledger.csv").exists() for c in cells)
    figures = {p.stem for p in (runs / "figures").glob("*.png")}
    assert "regimes" in figures and "overlaid_regret" not in figures
    assert out.count("output.keep: runs") == 1 and "never crossed" not in out
    assert "Scaling fit" not in out


def test_validate_says_no_per_event_ledger_is_kept(tmp_path, capsys):
    assert main(["validate", str(_write(tmp_path, "runs"))]) == 0
    out = capsys.readouterr().out
    assert "no per-event ledger kept (output.keep: runs; it would be about " in out
    assert main(["validate", str(_write(tmp_path, "events"))]) == 0
    assert "  ledger about " in capsys.readouterr().out


def test_a_worker_off_the_study_s_disk_sends_the_runs_rows_back(studies):
    """A remote worker that cannot write the folder hands back each run's rows of
    runs.csv (the study commits them): the same rows, and the traced run's trace."""
    from mission.study.plan import WorkItem
    from mission.study.worker import execute

    runs, _, _ = studies
    scenario = load_scenario(runs / "scenario.resolved.yaml")
    item = WorkItem("", (0, 1), scenario.model_dump(mode="json"), scenario.fingerprint())
    results = execute(item)
    assert [r.run for r in results] == [0, 1] and not any(r.written for r in results)
    assert results[0].trace_csv == (runs / "trace.csv").read_bytes()
    lines = set(_lines(runs / "runs.csv"))
    for r in results:
        assert r.header == _lines(runs / "runs.csv")[0] + "\n"
        sent = r.csv.decode().splitlines()
        assert len(sent) == r.rows == 3 and set(sent) <= lines


def test_reading_the_ledger_of_a_runs_only_folder_says_where_its_runs_are(studies):
    from ledger.read import load

    runs, _, _ = studies
    with pytest.raises(FileNotFoundError, match=r"kept runs only \(output.keep: runs\)"):
        load(runs)


def test_the_swept_quantity_figure_of_a_runs_only_sweep_has_no_crossover_row(tmp_path):
    """Without a crossover column the figure is the ratio's row alone (it drew every
    cell as "never crossed" when none was computed)."""
    import matplotlib.image

    from analysis.figures.sweep import swept_quantity

    cells = pd.DataFrame(
        {
            "cell": ["a", "b", "c"],
            "humans.proficiency_step": [0.0, 0.05, 0.1],
            "ratio": [0.5, 1.0, 2.0],
            "ratio_lo": [0.4, 0.8, 1.5],
            "ratio_hi": [0.6, 1.2, 2.5],
        }
    )
    both = swept_quantity(cells.assign(crossover=[10.0, np.nan, 30.0]), tmp_path / "both")
    alone = swept_quantity(cells, tmp_path / "alone")
    tall = matplotlib.image.imread(next(p for p in both if p.suffix == ".png")).shape[0]
    short = matplotlib.image.imread(next(p for p in alone if p.suffix == ".png")).shape[0]
    assert short < 0.7 * tall


def test_a_failed_run_is_left_out_of_runs_csv_and_resume_runs_it(tmp_path, monkeypatch):
    from mission.study import worker

    scenario = load_scenario(_write(tmp_path, "runs", runs=4, clock={"duration_days": 0.1}))
    real = worker.iter_runs

    def fails_on_run_1(scenario, runs, model):
        if 1 in runs:
            raise RuntimeError("run 1 is broken")
        return real(scenario, runs, model)

    monkeypatch.setattr(worker, "iter_runs", fails_on_run_1)
    report = run_study(scenario, tmp_path / "a", jobs=1)
    assert [run for _, run, _ in report.failures] == [1]
    record = json.loads((tmp_path / "a" / LEDGER_RECORD_FILE).read_text())
    assert record["missing"] == [1] and record["joined"] == 3
    kept = pd.read_csv(tmp_path / "a" / "runs.csv")
    assert sorted(kept["run"].unique()) == [0, 2, 3]
    assert (tmp_path / "a" / "failed_runs.csv").is_file()
    monkeypatch.setattr(worker, "iter_runs", real)
    report = run_study(scenario, tmp_path / "a", jobs=1, resume=True)
    assert report.ok and report.runs_done == 4
    assert not (tmp_path / "a" / "failed_runs.csv").exists()
    run_study(scenario, tmp_path / "b", jobs=1)
    assert (tmp_path / "a" / "runs.csv").read_bytes() == (tmp_path / "b" / "runs.csv").read_bytes()
