"""``ledger.record.json`` proves the finished ledger: every file's SHA-256, size and rows.

``analyze``, ``compare`` and ``resume`` check it before they read: one digit changed in
a finished CSV or in a file of a Parquet dataset (the same length, so sizes agree) is
refused with exit 2, naming the file; ``resume`` reruns what the change touched only
with ``--force``.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pyarrow.dataset as ds
import pytest

from ledger import record
from ledger.contract import LEDGER_FORMAT_VERSION, LEDGER_RECORD_FILE
from ledger.parquet import dataset_files
from ledger.read import load
from mission.cli import main
from mission.study import run_study
from tests.conftest import small_scenario

EXIT_BAD_INPUT = 2


def _study(tmp_path: Path, format: str, runs: int = 3) -> Path:
    scenario = small_scenario(runs=runs, output={"format": format})
    out = tmp_path / format
    run_study(scenario, out, jobs=1).check()
    return out


def _change_one_digit(path: Path) -> None:
    """One digit of the file made another: the same length, so every size agrees."""
    data = bytearray(path.read_bytes())
    at = next(i for i in range(len(data) // 2, len(data)) if chr(data[i]).isdigit())
    data[at] = ord("7") if data[at] != ord("7") else ord("3")
    path.write_bytes(bytes(data))


def _cli(capsys, *args: object) -> tuple[int, str]:
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    return code, captured.out + captured.err


def test_the_record_lists_every_file_with_its_sha256_size_and_rows(tmp_path):
    for format in ("csv", "parquet"):
        out = _study(tmp_path, format)
        rec = json.loads((out / LEDGER_RECORD_FILE).read_text())
        assert rec["format_version"] == LEDGER_FORMAT_VERSION
        ledger_files = [f for f in rec["files"] if f["path"].startswith("ledger.")]
        if format == "csv":
            assert [f["path"] for f in ledger_files] == ["ledger.csv"]
        else:
            on_disk = dataset_files(out / "ledger.parquet")
            assert [f["path"] for f in ledger_files] == [
                f"ledger.parquet/{p.name}" for p in on_disk
            ]
        assert sum(f["rows"] for f in ledger_files) == rec["rows"] == len(load(out))
        for entry in rec["files"]:
            digest, size = record.sha256_file(out / entry["path"])
            assert (entry["sha256"], entry["bytes"]) == (digest, size)
        assert "trace.csv" in {f["path"] for f in rec["files"]}
        assert record.problems(out) == []


@pytest.mark.parametrize("format", ["csv", "parquet"])
def test_one_digit_changed_in_a_finished_ledger_is_refused_with_exit_2(tmp_path, capsys, format):
    out = _study(tmp_path, format)
    other = _study(tmp_path / "other", format)
    changed = out / "ledger.csv" if format == "csv" else dataset_files(out / "ledger.parquet")[1]
    _change_one_digit(changed)
    code, text = _cli(capsys, "analyze", out, "--no-figures")
    assert code == EXIT_BAD_INPUT
    assert f"{changed}: does not match its record" in text
    code, text = _cli(capsys, "compare", out, other)
    assert code == EXIT_BAD_INPUT
    assert f"{changed}: does not match its record" in text
    code, text = _cli(capsys, "resume", out, "--no-figures")
    assert code == EXIT_BAD_INPUT
    # a single CSV holds every run; a dataset file its work item's runs (here one block
    # of runs 0 and 1, then run 2 alone: the changed file)
    rec = json.loads((out / LEDGER_RECORD_FILE).read_text())
    if format == "parquet":
        held = [f["runs"] for f in rec["files"] if f["path"].startswith("ledger.parquet/")]
        assert held == [[0, 1], [2]]
    assert ("all 3 run(s)" if format == "csv" else "run(s) 2 would") in text
    assert "--force" in text
    assert record.problems(out)  # nothing was changed
    kept = (
        {p.name: p.stat().st_mtime_ns for p in dataset_files(out / "ledger.parquet")}
        if format == "parquet"
        else {}
    )
    code, text = _cli(capsys, "resume", out, "--no-figures", "--force")
    assert code == 0, text
    assert record.problems(out) == []
    code, _ = _cli(capsys, "analyze", out, "--no-figures")
    assert code == 0
    if format == "parquet":
        # only the changed run was run again: the other files are the same files
        now = {p.name: p.stat().st_mtime_ns for p in dataset_files(out / "ledger.parquet")}
        assert {k: v for k, v in now.items() if k != changed.name} == {
            k: v for k, v in kept.items() if k != changed.name
        }
        assert changed.name in now  # rerun: the same run, the same bytes, the same name
    fresh = _study(tmp_path / "fresh", format)
    pd.testing.assert_frame_equal(load(out), load(fresh))


def test_a_file_added_to_the_dataset_or_a_record_removed_is_refused(tmp_path, capsys):
    out = _study(tmp_path, "parquet")
    first = dataset_files(out / "ledger.parquet")[0]
    extra = out / "ledger.parquet" / "run-000009-1-extra.parquet"
    shutil.copy(first, extra)
    code, text = _cli(capsys, "analyze", out, "--no-figures")
    assert code == EXIT_BAD_INPUT and f"{extra}: is not in the ledger's record" in text
    extra.unlink()
    (out / LEDGER_RECORD_FILE).unlink()
    code, text = _cli(capsys, "analyze", out, "--no-figures")
    assert code == EXIT_BAD_INPUT and "has no record (ledger.record.json is missing" in text


def test_a_bare_ledger_is_read_with_one_line_saying_it_is_unverified(tmp_path, capsys, caplog):
    out = _study(tmp_path, "csv")
    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copy(out / "ledger.csv", bare / "ledger.csv")
    code, text = _cli(capsys, "analyze", bare, "--no-figures")
    assert code == 0, text
    said = [r.getMessage() for r in caplog.records if "unverified" in r.getMessage()]
    assert said == [f"{bare / 'ledger.csv'}: no mission-sim record beside it: read unverified"]


def test_the_dataset_folder_reads_as_one_table_in_run_order(tmp_path):
    out = _study(tmp_path, "parquet", runs=4)
    folder = out / "ledger.parquet"
    ours = load(out)
    by_pandas = pd.read_parquet(folder)
    by_arrow = ds.dataset(folder).to_table().to_pandas()
    for frame in (by_pandas, by_arrow):
        assert len(frame) == len(ours)
        assert frame["run"].tolist() == ours["run"].tolist()
        assert (frame["regret"].to_numpy() == ours["regret"].to_numpy()).all()
    assert not (out / ".parts").exists()  # nothing left to join


def test_a_remote_worker_writes_its_parts_only_where_it_finds_the_study_token(
    tmp_path, monkeypatch
):
    import concurrent.futures as cf

    from mission.study import runner, worker
    from mission.study.plan import WorkItem

    item = WorkItem("", (0,), {}, "f", str(tmp_path), disk_token="abc")
    assert not worker.shares_disk(item)  # no token there: another machine's folder
    (tmp_path / ".parts").mkdir()
    (tmp_path / ".parts" / ".disk-token").write_text("abd")
    assert not worker.shares_disk(item)  # another study's token
    (tmp_path / ".parts" / ".disk-token").write_text("abc")
    assert worker.shares_disk(item)
    assert worker.shares_disk(WorkItem("", (0,), {}, "f", str(tmp_path)))  # local processes
    assert not worker.shares_disk(WorkItem("", (0,), {}, "f", None))

    # a study on an executor that is not a local pool: its workers (threads here, on this
    # disk) commit their runs themselves; the study's process writes no part
    committed_by_study = []
    real = runner.commit_part
    monkeypatch.setattr(
        runner, "commit_part", lambda *a: committed_by_study.append(a[1].run) or real(*a)
    )
    scenario = small_scenario(runs=3)
    with cf.ThreadPoolExecutor(2) as pool:
        run_study(scenario, tmp_path / "shared", executor=pool).check()
    assert committed_by_study == []
    # one that does not find the token sends each part back, and the study writes it
    monkeypatch.setattr(worker, "shares_disk", lambda item: False)
    with cf.ThreadPoolExecutor(2) as pool:
        run_study(scenario, tmp_path / "apart", executor=pool).check()
    assert sorted(committed_by_study) == [0, 1, 2]
    a = (tmp_path / "shared" / "ledger.csv").read_bytes()
    assert a == (tmp_path / "apart" / "ledger.csv").read_bytes()


def test_evaluate_reads_a_parquet_study_as_the_csv_one_after_its_record(tmp_path, capsys):
    policies = [{"name": "epsilon_greedy"}, {"name": "informed_static"}]
    outs = {}
    for format in ("csv", "parquet"):
        outs[format] = tmp_path / format
        scenario = small_scenario(runs=2, policies=policies, output={"format": format})
        run_study(scenario, outs[format], jobs=1).check()
    args = ["--policy", "random", "--logging", "epsilon_greedy", "--no-figures"]
    texts = {}
    for format, out in outs.items():
        code, text = _cli(capsys, "evaluate", out, *args)
        assert code == 0, text
        texts[format] = text.split("time:")[0].replace(str(out), "DIR")
    assert texts["csv"] == texts["parquet"]
    _change_one_digit(dataset_files(outs["parquet"] / "ledger.parquet")[0])
    code, text = _cli(capsys, "evaluate", outs["parquet"], *args)
    assert code == EXIT_BAD_INPUT and "does not match its record" in text
