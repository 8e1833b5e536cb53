"""`mission-sim compare`: paired when the worlds are the same, Welch otherwise, and
every bad input refused with one line and exit 2 (docs/reliability.md)."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from analysis.comparison import compare, welch
from mission.cli import main

try:
    from analysis_fixtures import make_ledger, write_study
except ImportError:  # tests/ imported as a package
    from tests.analysis_fixtures import make_ledger, write_study

SCENARIO = "name: {name}\nseed: {seed}\nclock: {{duration_days: 1.0}}\nruns: {runs}\n"
SCENARIO += "analysis: {{crossover_reference: informed_static}}\npolicies: []\n"


def study(folder: Path, seed: int = 2018, runs: int = 5, data_seed: int = 0, **kw) -> Path:
    ledger = make_ledger(runs=runs, events=60, seed=data_seed, **kw)
    write_study(folder, ledger)
    (folder / "scenario.resolved.yaml").write_text(
        SCENARIO.format(name=folder.name, seed=seed, runs=runs)
    )
    return folder


def run_compare(capsys, *args) -> tuple[int, str, str]:
    code = main(["compare", *map(str, args)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_same_world_and_seed_is_paired_with_labels_suffixed(tmp_path):
    a = study(tmp_path / "a", data_seed=1)
    b = study(tmp_path / "b", data_seed=2, runs=4)
    result = compare([a, b])
    assert result.design == "paired" and "same world and seed" in result.why
    labels = set(result.table["policy"]) | {result.reference}
    assert "linucb_hybrid@a" in labels and "linucb_hybrid@b" in labels
    assert result.reference == "informed_static@a"
    # paired over the runs both folders have (b has 4)
    assert set(result.table["runs"]) == {4} or set(result.table["runs"]) == {4, 5}
    row = result.table[
        (result.table["policy"] == "linucb_hybrid@b")
        & (result.table["metric"] == "final_cum_regret")
    ].iloc[0]
    ra = result.runs
    mine = ra[ra["policy"] == "linucb_hybrid@b"].set_index("run")["final_cum_regret"]
    ref = ra[ra["policy"] == "informed_static@a"].set_index("run")["final_cum_regret"]
    assert row["mean_diff"] == pytest.approx((mine - ref.loc[mine.index]).mean())
    assert row["test"] == "wilcoxon" and row["runs"] == 4


@pytest.mark.slow
def test_a_shared_fingerprint_is_paired(tmp_path):
    a = study(tmp_path / "a")
    b = study(tmp_path / "b", data_seed=3)
    for f in (a, b):
        (f / "study.json").write_text(json.dumps({"fingerprint": "abc", "seed": 2018}))
        _record(f)  # a mission-sim folder (it has study.json) is read only with its record
    assert "fingerprint" in compare([a, b]).why


def _record(folder) -> None:
    from ledger.record import file_entry, write_record

    path = folder / "ledger.csv"
    rows = path.read_bytes().count(b"\n") - 1
    write_record(folder, path, 0, 0, [], rows, [file_entry(folder, path, rows)])


@pytest.mark.slow
def test_another_seed_is_unpaired_and_says_why(tmp_path, capsys):
    a = study(tmp_path / "a")
    b = study(tmp_path / "b", seed=7, data_seed=3)
    result = compare([a, b])
    assert result.design == "unpaired" and "seeds differ" in result.why
    assert set(result.table["test"]) == {"welch"} and result.table["share_lower"].isna().all()
    code, out, _ = run_compare(capsys, a, b)
    assert code == 0 and "Unpaired" in out and "seeds differ" in out and "Welch p" in out


def test_another_world_is_unpaired_and_names_the_field(tmp_path):
    a = study(tmp_path / "a")
    b = study(tmp_path / "b", data_seed=3)
    text = (b / "scenario.resolved.yaml").read_text().replace("1.0", "2.0")
    (b / "scenario.resolved.yaml").write_text(text)
    result = compare([a, b])
    assert result.design == "unpaired" and "clock" in result.why


def test_welch_known_answer():
    import numpy as np
    from scipy import stats as sps

    a, b = np.array([1.0, 2.0, 3.0, 4.0]), np.array([2.0, 4.0, 6.0])
    got = welch(a, b)
    ref = sps.ttest_ind(a, b, equal_var=False)
    assert got["mean_diff"] == pytest.approx(-1.5) and got["p"] == pytest.approx(ref.pvalue)
    ci = ref.confidence_interval()
    assert (got["ci_low"], got["ci_high"]) == pytest.approx((ci.low, ci.high))


@pytest.mark.slow
def test_out_writes_the_table_and_the_figure(tmp_path, capsys):
    a = study(tmp_path / "a", data_seed=1)
    b = study(tmp_path / "b", data_seed=2)
    code, out, _ = run_compare(capsys, a, b, "--out", tmp_path / "cmp")
    assert code == 0 and "Paired" in out
    table = pd.read_csv(tmp_path / "cmp" / "compare.csv")
    assert {"design", "reference", "metric", "p", "test"} <= set(table.columns)
    assert (tmp_path / "cmp" / "figures" / "compare.png").stat().st_size > 1000
    assert (tmp_path / "cmp" / "figures" / "compare.svg").is_file()


def test_without_out_nothing_is_written(tmp_path, capsys, monkeypatch):
    a = study(tmp_path / "a")
    b = study(tmp_path / "b", data_seed=2)
    monkeypatch.chdir(tmp_path)
    before = sorted(p for p in tmp_path.rglob("*"))
    assert run_compare(capsys, a, b)[0] == 0
    assert sorted(p for p in tmp_path.rglob("*")) == before


# --------------------------------------------------------------------------- bad inputs


def test_one_folder_only(tmp_path, capsys):
    code, _, err = run_compare(capsys, study(tmp_path / "a"))
    assert code == 2 and "at least two result folders" in err and "Traceback" not in err


def test_not_a_result_folder(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    code, _, err = run_compare(capsys, study(tmp_path / "a"), tmp_path / "empty")
    assert code == 2 and "empty: no ledger.csv" in err and "not a result folder" in err


def test_a_missing_folder_and_a_file(tmp_path, capsys):
    a = study(tmp_path / "a")
    assert "no such result folder" in run_compare(capsys, a, tmp_path / "nope")[2]
    code, _, err = run_compare(capsys, a, a / "ledger.csv")
    assert code == 2 and "a file, not a result folder" in err


def test_a_sweep_is_refused_with_a_hint(tmp_path, capsys):
    a = study(tmp_path / "a")
    sweep = tmp_path / "sw"
    sweep.mkdir()
    (sweep / "sweep.csv").write_text("cell\nx\n")
    code, _, err = run_compare(capsys, a, sweep)
    assert code == 2 and "a sweep" in err and "give its cells" in err


def test_a_damaged_ledger_is_refused_and_nothing_written(tmp_path, capsys):
    a = study(tmp_path / "a")
    b = study(tmp_path / "b", data_seed=2)
    lines = (b / "ledger.csv").read_text().splitlines(keepends=True)
    lines[5] = lines[5].replace(",", ",,", 1)  # one field too many
    (b / "ledger.csv").write_text("".join(lines))
    code, _, err = run_compare(capsys, a, b, "--out", tmp_path / "cmp")
    assert code == 2 and "ledger.csv:6" in err and "nothing compared" in err
    assert not (tmp_path / "cmp").exists()


def test_the_same_folder_twice_and_an_unknown_reference(tmp_path, capsys):
    a = study(tmp_path / "a")
    code, _, err = run_compare(capsys, a, a)
    assert code == 2 and "given twice" in err
    b = study(tmp_path / "b", data_seed=2)
    code, _, err = run_compare(capsys, a, b, "--reference", "nobody")
    assert code == 2 and "'nobody' is not among the compared policies" in err


def test_out_that_is_a_file(tmp_path, capsys):
    a, b = study(tmp_path / "a"), study(tmp_path / "b", data_seed=2)
    (tmp_path / "f").write_text("x")
    code, _, err = run_compare(capsys, a, b, "--out", tmp_path / "f")
    assert code == 2 and "--out must be a folder" in err


@pytest.mark.slow
def test_folders_that_differ_in_what_the_policies_see_are_paired(tmp_path):
    # before: a changed `context` made compare fall back to Welch, although the worlds
    # and seeds are the same. Shown here on real studies: the random policy (whose draws
    # depend on its label alone) gets the same rewards and regrets, run by run, in both
    from mission.config import load_scenario
    from mission.study import run_study

    folders = []
    for name, actor in (("all_features", None), ("awake_only", ["time_awake"])):
        overrides = {
            "name": name,
            "clock.duration_days": 0.3,
            "policies": [{"name": "random"}, {"name": "linucb_hybrid"}],
            "runs": 3,
            "output.trace_run": None,
        }
        if actor is not None:
            overrides["context.actor"] = actor
        scenario = load_scenario(Path("scenarios/mars_sol.yaml"), overrides)
        assert run_study(scenario, tmp_path / name, jobs=1).ok
        folders.append(tmp_path / name)
    result = compare(folders)
    assert result.design == "paired", result.why
    a, b = (pd.read_csv(f / "ledger.csv") for f in folders)
    same = ["run", "event", "actor", "reward", "regret", "cost"]
    rows_a, rows_b = (x[x["policy"] == "random"][same].reset_index(drop=True) for x in (a, b))
    pd.testing.assert_frame_equal(rows_a, rows_b)
    assert "x_stress" in a.columns and "x_stress" not in b.columns  # they saw differently
