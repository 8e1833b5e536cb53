"""``mission.run(..., out=DIR)`` and ``mission.run_study`` write the folder ``mission-sim``
writes, and ``Results`` gives its tables (issue 32 item 4)."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
import yaml

import mission
from mission.cli import main

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def short(tmp_path) -> Path:
    """scenarios/mars_sol.yaml cut to 6 hours, as a file the CLI can read."""
    data = yaml.safe_load((REPO / "scenarios" / "mars_sol.yaml").read_text())
    data["clock"] = {**data.get("clock", {}), "duration_days": 0.25}
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _files(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file()}


@pytest.mark.slow
def test_run_with_out_writes_what_the_cli_writes(short, tmp_path, capsys):
    scenario = mission.load_scenario(short)
    done = mission.run(scenario, runs=3, out=tmp_path / "api", jobs=1, figures=False)
    code = main(
        [str(short), "--runs", "3", "--jobs", "1", "--no-figures", "--out", str(tmp_path / "cli")]
    )
    assert code == 0
    api, cli = tmp_path / "api", tmp_path / "cli"
    assert _files(api) == _files(cli)
    for name in ("summary.csv", "paired.csv", "anova.csv", "runs.csv", "ledger.csv"):
        assert (api / name).read_bytes() == (cli / name).read_bytes(), name
    assert done.ok and done.folder == api and done.ledger is None
    assert done.report_path == api / "report.html" and done.report_path.is_file()
    pd.testing.assert_frame_equal(done.summary, pd.read_csv(api / "summary.csv"))
    pd.testing.assert_frame_equal(done.paired, pd.read_csv(api / "paired.csv"))
    assert set(done.summary["runs"]) == {3}  # runs= overrides the file's 100
    assert json.loads((api / "study.json").read_text())["runs"] == 3
    ledger = done.read_ledger(["run", "policy", "regret"])
    assert sorted(ledger["run"].unique()) == [0, 1, 2]
    # the printed report, as the CLI prints it
    assert "Policies ranked by" in capsys.readouterr().out


@pytest.mark.slow
def test_run_study_runs_a_sweep_into_its_folder(short, tmp_path):
    sweep = mission.load_scenario(
        short, {"sweep": {"grid": {"humans.proficiency_step": [0.0, 0.1]}}}
    )
    with pytest.raises(ValueError, match="out=DIR"):
        mission.run(sweep, runs=2)
    done = mission.run_study(sweep, tmp_path / "sweep", runs=2, jobs=1, figures=False, quiet=True)
    assert done.ok and done.paired is None  # each cell has its own paired table
    assert "cell" in done.summary.columns and done.summary["cell"].nunique() == 2
    assert (tmp_path / "sweep" / "sweep.csv").is_file() and done.report_path.is_file()


def test_a_study_that_writes_nothing_raises_with_the_cli_exit_code(short, tmp_path, capsys):
    scenario = mission.load_scenario(short)
    other = tmp_path / "other"
    other.mkdir()
    # another study's folder: refused, as mission-sim refuses it without --force
    (other / "study.json").write_text(json.dumps({"fingerprint": "not-this-one"}))
    with pytest.raises(mission.StudyFailed) as caught:
        mission.run(scenario, runs=2, out=other, jobs=1, figures=False, quiet=True)
    assert caught.value.code == 2 and caught.value.folder == other
    assert str(other) in capsys.readouterr().err
    with pytest.raises(ValueError, match="jobs: got 0"):
        mission.run_study(scenario, tmp_path / "x", jobs=0)
    with pytest.raises(TypeError, match="need out=DIR"):
        mission.run(scenario, runs=2, jobs=1)
