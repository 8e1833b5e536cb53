"""Folders written by mission-sim at 74641ee (``tests/data/old_74641ee``: format version 1,
the ``%.10g`` text, a single-file ``ledger.parquet``, records of sizes without checksums)
are still read: analysed, compared, used as ``prior:`` ledgers, and verified as far as
their records allow (their sizes)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ledger import record
from ledger.contract import LEDGER_RECORD_FILE
from ledger.prior import read_prior
from ledger.read import load
from mission.cli import main
from mission.config import Scenario, load_scenario, prior_problem
from mission.engine.model import RequestModel

OLD = Path(__file__).parent / "data" / "old_74641ee"


@pytest.fixture
def old(tmp_path) -> Path:
    shutil.copytree(OLD, tmp_path / "old")
    return tmp_path / "old"


def test_old_records_are_version_1_and_pass_as_far_as_they_go(old):
    for name in ("csv", "parquet", "tasks"):
        rec = json.loads((old / name / LEDGER_RECORD_FILE).read_text())
        assert "format_version" not in rec and "files" not in rec  # as 74641ee wrote them
        verified = record.verify(old / name)
        assert verified.version == 1
        assert "only the files' sizes were checked" in verified.note
    assert (old / "parquet" / "ledger.parquet").is_file()  # one file, not a dataset folder


@pytest.mark.parametrize("name", ["csv", "parquet", "tasks"])
def test_old_folders_analyse(old, name, capsys):
    assert main(["analyze", str(old / name), "--no-figures", "--no-report"]) == 0
    assert "Traceback" not in capsys.readouterr().err
    summary = pd.read_csv(old / name / "summary.csv")
    assert len(summary)  # the study's own summary agrees: left as it was
    assert not (old / name / "summary.analyze.csv").exists()


def test_old_csv_and_parquet_ledgers_read_alike(old):
    from_csv, from_parquet = load(old / "csv"), load(old / "parquet")
    assert list(from_csv.columns) == list(from_parquet.columns)
    for column in from_csv.columns:
        if from_csv[column].dtype.kind == "f":
            assert np.allclose(from_csv[column], from_parquet[column], rtol=5e-10, atol=0)
        else:
            assert (
                from_csv[column].astype(str).tolist() == from_parquet[column].astype(str).tolist()
            )


def test_an_old_ledger_whose_size_changed_is_refused(old, capsys):
    path = old / "csv" / "ledger.csv"
    path.write_bytes(path.read_bytes()[:-10])
    assert main(["analyze", str(old / "csv"), "--no-figures"]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert f"{path}: is {path.stat().st_size} bytes, its record says" in err


def test_an_old_folder_compares_with_a_new_one(old, tmp_path, capsys):
    from mission.study import run_study

    new = tmp_path / "new"
    run_study(load_scenario(OLD / "tiny.yaml"), new, jobs=1).check()
    assert main(["compare", str(old / "csv"), str(new)]) == 0
    # the same scenario and seeds: 74641ee's ledger and today's agree to ten digits
    a, b = load(old / "csv"), load(new)
    assert np.allclose(a["regret"], b["regret"], rtol=1.0001e-9, atol=0)


@pytest.mark.parametrize("ledger", ["csv/ledger.csv", "parquet/ledger.parquet", "csv"])
def test_old_ledgers_are_prior_ledgers(old, ledger):
    scenario: Scenario = load_scenario(OLD / "tiny.yaml")
    path = old / ledger
    if path.is_file():  # a scenario's prior: names a ledger file, checked at validate
        assert prior_problem(str(path), scenario) is None
    rows = read_prior(str(path), RequestModel(scenario).setting({}))[0]
    assert len(rows.actor) == 90  # 3 runs x 3 policies x 10 events
    csv_rows = read_prior(str(old / "csv" / "ledger.csv"), RequestModel(scenario).setting({}))[0]
    assert rows.actor == csv_rows.actor
    assert np.allclose(rows.shared, csv_rows.shared, rtol=5e-10, atol=0)
