"""The Parquet ledger (``output.format: parquet``): a dataset folder of one file per run,
the same frame as the CSV ledger, checked like it, resumed like it.

The CSV holds each float as ten significant digits (``%.10g``) and the Parquet file the
full double, so the two frames agree to a relative 5e-10 (half a unit in the tenth
digit), and exactly in every other column, dtypes and category order included.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import re
import shutil

import numpy as np
import pandas as pd
import pytest

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

from ledger import parquet as ledger_parquet  # noqa: E402
from ledger.checked import LedgerError, read_checked_chunks  # noqa: E402
from ledger.contract import LEDGER_FILE_PARQUET, PARTS_DIR, parse_part_name, part_name  # noqa: E402
from ledger.csvtext import header_line  # noqa: E402
from ledger.parquet import dataset_files  # noqa: E402
from ledger.prior import read_prior  # noqa: E402
from ledger.read import DIGEST_COLUMNS, FIGURE_COLUMNS, frame_from_columns, load  # noqa: E402
from mission.cli import main  # noqa: E402
from mission.config import ScenarioError  # noqa: E402
from mission.study import run_study  # noqa: E402
from tests.conftest import small_scenario  # noqa: E402
from tests.test_tasks import task_scenario  # noqa: E402

POLICIES = [{"name": "random"}, {"name": "informed_static"}, {"name": "linucb_hybrid"}]
TEN_DIGITS = 5e-10


def _both(tmp_path, make):
    csv_out, pq_out = tmp_path / "csv", tmp_path / "pq"
    run_study(make(), csv_out, jobs=1)
    run_study(make(output={"format": "parquet", "trace_run": None}), pq_out, jobs=1)
    return load(csv_out), load(pq_out)


@pytest.mark.parametrize(
    "make",
    [
        lambda **kw: small_scenario(policies=POLICIES, runs=3, **kw),
        lambda **kw: task_scenario(policies=POLICIES[:2], runs=2, **kw),
    ],
    ids=["periodic", "tasks"],
)
@pytest.mark.slow
def test_parquet_ledger_reads_back_equal_to_the_csv_ledger(tmp_path, make):
    from_csv, from_parquet = _both(tmp_path, make)
    assert list(from_parquet.columns) == list(from_csv.columns)
    assert (from_parquet.dtypes == from_csv.dtypes).all()
    pd.testing.assert_frame_equal(from_parquet, from_csv, check_exact=False, rtol=TEN_DIGITS)
    for name in ("policy", "actor", "location", "subtask", "robot", "oracle_actor"):
        assert list(from_parquet[name].cat.categories) == list(from_csv[name].cat.categories)


def test_parquet_ledger_is_a_dataset_folder_of_dictionary_encoded_work_items(tmp_path, monkeypatch):
    from ledger import parquet as ledger_parquet

    out = tmp_path / "pq"
    rows = 10  # per row group, for this test: each file's row groups hold about that many
    monkeypatch.setattr(ledger_parquet, "GROUP_ROWS", rows)
    run_study(small_scenario(policies=POLICIES, runs=4, output={"format": "parquet"}), out, jobs=1)
    files = dataset_files(out / LEDGER_FILE_PARQUET)
    # one file per work item (two blocks of two runs), named by its first run
    assert [parse_part_name(f.name)[0] for f in files] == [0, 2]
    assert [ledger_parquet.runs_of(f) for f in files] == [(0, 1), (2, 3)]
    for path in files:
        file = pq.ParquetFile(path)
        schema = file.schema_arrow
        for name in ("policy", "actor", "location", "subtask", "robot", "oracle_actor"):
            assert pa.types.is_dictionary(schema.field(name).type), name
        assert schema.field("run").type == pa.int32() and schema.field("seed").type == pa.int64()
        # a run longer than a row group is cut into row groups of GROUP_ROWS rows, as it
        # is written (a long mission is never buffered whole by the writer)
        per_run = pq.read_table(path, columns=["run"]).column(0).to_pandas().value_counts()
        assert file.metadata.num_row_groups == sum(-(-int(n) // rows) for n in per_run)
        sizes = [file.metadata.row_group(g).num_rows for g in range(file.metadata.num_row_groups)]
        assert max(sizes) == rows
    assert not (out / PARTS_DIR).exists()  # nothing to join: the header went with the study
    record = json.loads((out / "ledger.record.json").read_text())
    assert record["rows"] == sum(pq.ParquetFile(f).metadata.num_rows for f in files)
    assert record["bytes"] == sum(f.stat().st_size for f in files)


def test_kept_columns_equal_the_parquet_ledger_exactly(tmp_path):
    out = tmp_path / "pq"
    report = run_study(
        small_scenario(policies=POLICIES, runs=3, output={"format": "parquet"}),
        out,
        jobs=1,
        keep=FIGURE_COLUMNS,
    )
    from_memory = frame_from_columns(report.take_kept())
    pd.testing.assert_frame_equal(from_memory, load(out, FIGURE_COLUMNS), check_exact=True)


@pytest.mark.slow
def test_parquet_parts_follow_the_csv_parts_naming_and_resume(tmp_path):
    scenario = small_scenario(policies=POLICIES, runs=3, output={"format": "parquet"})
    out = tmp_path / "pq"
    run_study(scenario, out, jobs=1)
    whole = ledger_parquet.read_table(out / LEDGER_FILE_PARQUET)
    # a study killed after runs 0 and 1: their files in the dataset folder, no record
    dataset = out / LEDGER_FILE_PARQUET
    shutil.rmtree(dataset)
    (out / "ledger.record.json").unlink()
    parts = out / PARTS_DIR
    parts.mkdir()
    header = header_line(_columns(scenario, 0)).encode()
    (parts / "header.csv").write_bytes(header)
    from mission.study.folder import part_digest

    dataset.mkdir()
    for run in (0, 1):
        data = _part(scenario, run)
        digest = part_digest(scenario.fingerprint(), "", run, header, data)
        name = part_name(run, len(pq.read_table(pa.BufferReader(data))), digest, "parquet")
        assert name.endswith(".parquet") and parse_part_name(name)[0] == run
        (dataset / name).write_bytes(data)
    # a damaged part is rejected and rerun, not kept
    victim = sorted(dataset.glob("run-000001-*.parquet"))[0]
    victim.write_bytes(victim.read_bytes()[:-10] + b"0123456789")
    report = run_study(scenario, out, jobs=1, resume=True)
    assert report.runs_resumed == 1
    assert [run for _, run, _ in report.rejected] == [1]
    assert ledger_parquet.read_table(dataset).equals(whole)


def _columns(scenario, run):
    from mission.engine.choose import run_runs

    return run_runs(scenario, [run])[0].columns


def _part(scenario, run) -> bytes:
    from ledger import parquet as ledger_parquet

    return ledger_parquet.part_bytes(_columns(scenario, run))


def _parquet_study(tmp_path, runs: int = 3):
    out = tmp_path / "pq"
    run_study(small_scenario(policies=POLICIES, runs=runs, output={"format": "parquet"}), out)
    return out


def _rewrite(out, change) -> None:
    """The ledger rewritten by another tool, as one file: no record vouches for it (and
    no manifest: the folder is not a mission-sim study's), so the rules see it."""
    table = ledger_parquet.read_table(out / LEDGER_FILE_PARQUET)
    _unrecorded(out)
    pq.write_table(change(table), out / LEDGER_FILE_PARQUET)


def _unrecorded(out) -> None:
    shutil.rmtree(out / LEDGER_FILE_PARQUET)
    (out / "ledger.record.json").unlink()
    (out / "study.json").unlink()


def _set(table, name: str, values) -> object:
    return table.set_column(table.schema.get_field_index(name), name, pa.array(values))


@pytest.mark.slow
def test_a_good_parquet_ledger_passes_the_checks(tmp_path):
    out = _parquet_study(tmp_path)
    rows = sum(len(c) for c in read_checked_chunks(out, DIGEST_COLUMNS, rows=100))
    assert rows == ledger_parquet.read_table(out / LEDGER_FILE_PARQUET).num_rows


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda t: _set(t, "regret", _put(t, "regret", 40, -1.0)), "row 41: regret is -1.0"),
        (lambda t: _set(t, "hours", _put(t, "hours", 7, np.inf)), "row 8: hours is inf"),
        (lambda t: _set(t, "event", _put(t, "event", 5, 9)), "row 6: event 9 of run 0"),
        (lambda t: t.slice(0, t.num_rows - 1), "events"),
        (lambda t: t.drop_columns(["cum_regret"]), "lacks the column(s) cum_regret"),
        (
            lambda t: _set(t, "asleep", t.column("asleep").to_numpy().astype(float)),
            "column asleep is float (expected bool",
        ),
    ],
    ids=["negative-regret", "inf-hours", "event-gap", "cut-short", "no-column", "bad-dtype"],
)
@pytest.mark.slow
def test_a_damaged_parquet_ledger_is_refused_with_its_row(tmp_path, damage, message):
    out = _parquet_study(tmp_path)
    _rewrite(out, damage)
    with pytest.raises(LedgerError, match=re.escape(message)) as caught:
        for _ in read_checked_chunks(out, DIGEST_COLUMNS, rows=64):
            pass
    assert str(caught.value).startswith(str(out / LEDGER_FILE_PARQUET) + ": ")


def _put(table, name, row, value):
    values = table.column(name).to_numpy().copy()
    values[row] = value
    return values


def test_analyze_refuses_a_damaged_parquet_ledger_with_exit_2(tmp_path, capsys):
    out = _parquet_study(tmp_path)
    _rewrite(out, lambda t: _set(t, "regret", _put(t, "regret", 3, -2.0)))
    assert main(["analyze", str(out), "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert f"{out / LEDGER_FILE_PARQUET}: row 4: regret is -2.0" in " ".join(err.split())


def test_a_file_that_is_not_parquet_is_refused(tmp_path):
    out = _parquet_study(tmp_path, runs=1)
    _unrecorded(out)
    (out / LEDGER_FILE_PARQUET).write_bytes(b"run,seed\n0,1\n")
    with pytest.raises(LedgerError, match="not a readable Parquet ledger"):
        list(read_checked_chunks(out))


def test_warm_start_reads_a_parquet_prior_as_the_csv_one(tmp_path):
    csv_out, pq_out = tmp_path / "csv", tmp_path / "pq"
    base = small_scenario(policies=POLICIES, runs=1)
    run_study(base, csv_out, jobs=1)
    run_study(small_scenario(policies=POLICIES, runs=1, output={"format": "parquet"}), pq_out)
    from policies.base import Setting

    setting = Setting(
        actor_names=base.actor_names,
        actor_kinds=tuple(a.kind for a in base.actors),
        subtask_names=tuple(s.name for s in base.subtasks),
        shared_features=("season", "light"),
        actor_features=("time_awake", "time_in_location", "time_since_food", "stress"),
    )
    a = read_prior(str(csv_out / "ledger.csv"), setting)[0]
    b = read_prior(str(pq_out / LEDGER_FILE_PARQUET), setting)[0]
    assert a.actor == b.actor and a.subtask == b.subtask and a.event == b.event
    np.testing.assert_allclose(b.shared, a.shared, rtol=TEN_DIGITS)
    np.testing.assert_allclose(b.observed_reward, a.observed_reward, rtol=TEN_DIGITS)


@pytest.mark.slow
def test_run_format_flag_overrides_the_file(tmp_path, capsys):
    scenario = tmp_path / "s.yaml"
    scenario.write_text(
        "name: s\nactors: {crew: 2, ground: 2}\nclock: {duration_days: 0.1}\nruns: 2\n"
        "policies: [{name: random}, {name: informed_static}]\n"
    )
    assert (
        main([str(scenario), "--out", str(tmp_path / "o"), "--no-figures", "--format", "parquet"])
        == 0
    )
    assert (tmp_path / "o" / LEDGER_FILE_PARQUET).is_dir()
    assert not (tmp_path / "o" / "ledger.csv").exists()


def test_a_bad_format_names_the_field_and_the_allowed_values():
    with pytest.raises(
        ScenarioError, match=r"output\.format: got 'feather' \(expected one of 'csv' or 'parquet'\)"
    ):
        small_scenario(output={"format": "feather"})


def test_parquet_without_pyarrow_is_refused_at_validate(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "pyarrow" else real(name, *a)
    )
    with pytest.raises(ScenarioError, match=r"needs pyarrow .*: pip install pyarrow"):
        small_scenario(output={"format": "parquet"})


def test_the_csv_default_of_output_format_leaves_the_fingerprint_as_before(tmp_path):
    # studies saved before output.format existed must still resume: the field is left out
    # of the hash while it holds its default, and counts as soon as it does not
    from pathlib import Path

    from mission.config import load_scenario

    root = Path(__file__).resolve().parents[1]
    scenario = load_scenario(root / "scenarios" / "mars_sol.yaml")
    before = scenario.resolved()
    del before["output"]["format"]
    del before["output"]["keep"]
    # as the fields added after it are, at their defaults (each leaves the hash alone)
    for later in ("duration_hours", "crew_day_hours"):
        del before["clock"][later]
    for later in ("primary", "min_runs_per_event", "sequential"):
        del before["analysis"][later]
    del before["stop"]  # never in the hash: when to stop changes no run
    old = hashlib.sha256(json.dumps(before, sort_keys=True).encode()).hexdigest()[:16]
    assert scenario.fingerprint() == old
    parquet = load_scenario(root / "scenarios" / "mars_sol.yaml", {"output.format": "parquet"})
    assert parquet.fingerprint() != old


def _parts(tmp_path, runs: int, write=None):
    """Parts of ``runs`` runs as files, written by ``part_bytes`` or by ``write``."""
    from ledger import parquet as ledger_parquet
    from mission.engine.choose import run_runs

    scenario = small_scenario(policies=POLICIES, runs=runs)
    paths = []
    for result in run_runs(scenario, list(range(runs))):
        path = tmp_path / f"run-{result.run}.parquet"
        if write is None:
            path.write_bytes(ledger_parquet.part_bytes(result.columns))
        else:
            write(ledger_parquet.arrow_table(result.columns), path)
        paths.append(path)
    return paths


def test_a_part_has_required_fields_and_statistics_by_run_and_seed_only(tmp_path):
    file = pq.ParquetFile(_parts(tmp_path, 1)[0])
    assert not any(field.nullable for field in file.schema_arrow)
    group = file.metadata.row_group(0)
    with_stats = {n for j, n in enumerate(file.schema_arrow.names) if group.column(j).is_stats_set}
    assert with_stats == {"run", "seed"}


def test_a_work_items_file_written_to_disk_as_encoded_has_its_checksum_name(tmp_path, monkeypatch):
    # the file goes to disk as its row groups are encoded (never held whole): its name's
    # checksum is still that of its bytes, and no temporary file is left behind
    from ledger import parquet as ledger_parquet
    from ledger.contract import LEDGER_FILE_PARQUET
    from ledger.csvtext import header_line
    from mission.config.scenario import Scenario
    from mission.study.folder import part_digest

    monkeypatch.setattr(ledger_parquet, "GROUP_ROWS", 50)  # runs longer than a group
    out = tmp_path / "pq"
    scenario = small_scenario(policies=POLICIES, runs=2, output={"format": "parquet"})
    assert run_study(scenario, out, jobs=1).ok
    folder = out / LEDGER_FILE_PARQUET
    assert not [p for p in folder.iterdir() if p.name.startswith(".")]
    fingerprint = Scenario.from_dict(scenario.resolved()).fingerprint()
    for path in dataset_files(folder):
        run, _, digest = parse_part_name(path.name)[:3]
        header = header_line(pq.read_table(path).column_names).encode()
        assert part_digest(fingerprint, "", run, header, path.read_bytes()) == digest
