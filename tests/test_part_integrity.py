"""Kept parts and joined ledgers are trusted only when they match their records.

A part under ``.parts/`` that was truncated, emptied, had a digit flipped, or holds
another run's rows is found on ``--resume``, said, and rerun; a ledger that does not
match its record is not a finished study; a disk that refuses a write stops the study
with a message and keeps what was committed. Every resumed ledger must equal the one an
uninterrupted study writes, byte for byte, whatever the number of workers.
"""

from __future__ import annotations

import concurrent.futures as cf
import errno
import filecmp
import os
import re
import tracemalloc
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from ledger.contract import LEDGER_RECORD_FILE, parse_part_name
from ledger.contract import PARTS_DIR as PARTS
from ledger.files import atomic_write
from mission import study
from mission.cli import main
from mission.config import Cell
from mission.study import (
    StudyError,
    StudyIncomplete,
    blocks,
    commit_part,
    run_study,
)
from tests.conftest import small_scenario

RUNS = 6
SCENARIO_1000 = small_scenario(runs=1000)
SHORT = {"duration_days": 0.1}


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The ledger of an uninterrupted study, with two workers (resumes below use one)."""
    out = tmp_path_factory.mktemp("reference")
    assert run_study(small_scenario(runs=RUNS), out, jobs=2).ok
    return out / "ledger.csv"


def _interrupted(out: Path, after: int) -> None:
    """A study stopped by Ctrl-C once ``after`` runs are committed."""

    def stop(done: int, total: int) -> None:
        if done == after:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(small_scenario(runs=RUNS), out, jobs=1, on_progress=stop)


def _part(out: Path, run: int) -> Path:
    (path,) = (out / PARTS).glob(f"run-{run:06d}-*.csv")
    return path


def _truncate(out: Path) -> str:
    path = _part(out, 1)
    data = path.read_bytes()
    kept = data[: len(data) // 2]
    path.write_bytes(kept)
    lines, rows = kept.count(b"\n"), data.count(b"\n")
    return f"run 1: {lines} rows, expected {rows}"


def _empty(out: Path) -> str:
    path = _part(out, 1)
    rows = path.read_bytes().count(b"\n")
    path.write_bytes(b"")
    return f"run 1: 0 rows, expected {rows}"


def _flip_digit(out: Path) -> str:
    path = _part(out, 1)
    data = bytearray(path.read_bytes())
    # a digit of a value in the middle of the file, never the run column
    at = next(i for i in range(len(data) // 2, len(data)) if chr(data[i]).isdigit())
    data[at] = ord("7") if data[at] != ord("7") else ord("3")
    path.write_bytes(bytes(data))
    return "run 1: checksum mismatch"


def _copy_other_run(out: Path) -> str:
    _part(out, 1).write_bytes(_part(out, 2).read_bytes())
    return "run 1: holds the rows of run 2"


def _rename_other_run(out: Path) -> str:
    # run 2's part, with its own checksum, under run 1's name: the checksum covers the run
    other = _part(out, 2)
    _part(out, 1).unlink()
    other.with_name(other.name.replace("run-000002-", "run-000001-")).write_bytes(
        other.read_bytes()
    )
    return "run 1: holds the rows of run 2"


@pytest.mark.parametrize(
    "corrupt", [_truncate, _empty, _flip_digit, _copy_other_run, _rename_other_run]
)
def test_resume_reruns_the_kept_parts_that_fail_verification(reference, tmp_path, corrupt):
    out = tmp_path / "out"
    _interrupted(out, after=3)
    kept = len(list((out / PARTS).glob("run-*.csv")))
    assert kept >= 3
    why = corrupt(out)
    notices: list[str] = []
    report = run_study(
        small_scenario(runs=RUNS), out, jobs=1, resume=True, on_notice=notices.append
    )
    assert notices == [f"1 kept part(s) failed verification ({why}); rerunning them"]
    assert [(run, reason) for _, run, reason in report.rejected] == [(1, why.split(": ", 1)[1])]
    assert report.runs_resumed == kept - 1 and report.runs_done == RUNS
    report.check()
    assert filecmp.cmp(out / "ledger.csv", reference, shallow=False)


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="names an fd through /proc")
def test_a_runs_part_is_left_to_writeback_and_the_ledger_is_fsynced(tmp_path, monkeypatch):
    # a part needs no fsync: resume trusts it only once its checksum verifies (a part
    # a power loss emptied or cut short is rerun, as above); what is trusted without a
    # check (the joined ledger, its record, the header of the parts) is fsynced
    synced: list[str] = []
    real = os.fsync

    def fsync(fd: int) -> None:
        synced.append(Path(os.readlink(f"/proc/self/fd/{fd}")).name)
        real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    out = tmp_path / "out"
    assert run_study(small_scenario(runs=3), out, jobs=1).ok
    assert not [name for name in synced if name.startswith(".run-")], synced
    assert any(name.startswith(".ledger.csv.") for name in synced), synced
    assert any(name.startswith(".ledger.record.json.") for name in synced), synced
    assert any(name.startswith(".header.csv.") for name in synced), synced


def test_a_part_from_another_study_is_not_joined(reference, tmp_path):
    """A part with a valid name copied from a study with another seed does not verify."""
    out = tmp_path / "out"
    _interrupted(out, after=3)
    # same scenario, another seed: what a user copying folders together might do
    seeded = tmp_path / "seeded"

    def stop(done: int, total: int) -> None:
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(small_scenario(runs=RUNS, seed=99), seeded, jobs=1, on_progress=stop)
    foreign = _part(seeded, 1)
    _part(out, 1).unlink()
    foreign.rename(out / PARTS / foreign.name)
    report = run_study(small_scenario(runs=RUNS), out, jobs=1, resume=True)
    assert [(run, reason) for _, run, reason in report.rejected] == [(1, "checksum mismatch")]
    assert filecmp.cmp(out / "ledger.csv", reference, shallow=False)


def test_a_changed_header_fails_every_part_and_is_written_again(reference, tmp_path):
    """Each part's checksum covers the header it is joined under."""
    out = tmp_path / "out"
    _interrupted(out, after=3)
    kept = sorted(parse_part_name(p.name)[0] for p in (out / PARTS).glob("run-*.csv"))
    header = out / PARTS / "header.csv"
    header.write_text(header.read_text().replace("regret", "regrets"))
    report = run_study(small_scenario(runs=RUNS), out, jobs=1, resume=True)
    assert [(run, why) for _, run, why in report.rejected] == [
        (run, "checksum mismatch") for run in kept
    ]
    assert report.runs_resumed == 0
    assert filecmp.cmp(out / "ledger.csv", reference, shallow=False)


def test_a_part_name_carries_its_record(tmp_path):
    result = study.WorkResult("", 4, 1, 2, "4,a\n4,b\n", "run,x\n", None)
    committed = commit_part(tmp_path, result, "f" * 16)
    path = tmp_path / PARTS / committed.part
    assert path.read_bytes() == b"4,a\n4,b\n" and committed.csv is None and committed.written
    run, rows, digest = parse_part_name(committed.part)
    assert (run, rows) == (4, 2)
    assert digest == study.part_digest("f" * 16, "", 4, b"run,x\n", b"4,a\n4,b\n")
    # the checksum depends on every input: bytes, header, run, cell, study
    others = {
        study.part_digest("f" * 16, "", 4, b"run,x\n", b"4,a\n4,c\n"),
        study.part_digest("f" * 16, "", 4, b"run,y\n", b"4,a\n4,b\n"),
        study.part_digest("f" * 16, "", 5, b"run,x\n", b"4,a\n4,b\n"),
        study.part_digest("f" * 16, "c1", 4, b"run,x\n", b"4,a\n4,b\n"),
        study.part_digest("e" * 16, "", 4, b"run,x\n", b"4,a\n4,b\n"),
    }
    assert digest not in others and len(others) == 5
    assert sorted(p.name for p in (tmp_path / PARTS).iterdir()) == sorted(
        ["header.csv", committed.part]
    )


@settings(max_examples=60, deadline=None)
@given(
    lines=st.lists(st.integers(0, 10**6), min_size=1, max_size=30),
    run=st.integers(0, 999),
    where=st.integers(0, 10**6),
    byte=st.integers(0, 255),
)
def test_any_changed_byte_fails_verification(tmp_path_factory, lines, run, where, byte):
    folder = tmp_path_factory.mktemp("p")
    text = "".join(f"{run},{v}\n" for v in lines)
    result = study.WorkResult("", run, 1, len(lines), text, "run,v\n", None)
    name = commit_part(folder, result, "0123456789abcdef").part
    cell = study.CellOutput(Cell("", {}, SCENARIO_1000), folder, False)
    cell.__dict__["fingerprint"] = "0123456789abcdef"  # the study the part was committed for
    path = folder / PARTS / name
    data = bytearray(path.read_bytes())
    at = where % len(data)
    if data[at] == byte:
        return  # not a change
    data[at] = byte
    path.write_bytes(bytes(data))
    parsed = parse_part_name(name)
    header = (folder / PARTS / "header.csv").read_bytes()
    assert cell._check_part(path, *parsed, header) is not None


def test_a_ledger_is_complete_only_when_it_matches_its_record(reference, tmp_path):
    out = tmp_path / "out"
    report = run_study(small_scenario(runs=RUNS), out, jobs=1)
    report.check()
    (cell,) = report.cells
    assert cell.complete
    data = (out / "ledger.csv").read_bytes()
    (out / "ledger.csv").write_bytes(data[:-100])
    assert not cell.complete
    with pytest.raises(
        StudyIncomplete,
        match=rf"ledger.csv is {len(data) - 100} bytes, its record says {len(data)}",
    ):
        report.check()
    # resume finds the ledger does not match and says which runs that touches (a single
    # CSV: all), changing nothing; with force it runs them again
    changed = f"{out / 'ledger.csv'}: is {len(data) - 100} bytes, its record says {len(data)}"
    with pytest.raises(StudyError, match=re.escape(f"{changed}: the finished ledger")) as caught:
        run_study(small_scenario(runs=RUNS), out, jobs=1, resume=True)
    assert f"all {RUNS} run(s) would have to be run again" in str(caught.value)
    assert (out / "ledger.csv").stat().st_size == len(data) - 100
    notices: list[str] = []
    again = run_study(
        small_scenario(runs=RUNS), out, jobs=1, resume=True, force=True, on_notice=notices.append
    )
    assert notices == [f"{changed}; rerunning all {RUNS} run(s) (--force)"]
    again.check()
    assert again.runs_resumed == 0 and filecmp.cmp(out / "ledger.csv", reference, shallow=False)
    (out / LEDGER_RECORD_FILE).unlink()
    with pytest.raises(StudyIncomplete, match="has no valid record"):
        again.check()


@pytest.mark.slow
def test_a_study_without_its_ledger_does_not_report_success(tmp_path, monkeypatch, capsys):
    scenario = tmp_path / "small.yaml"
    scenario.write_text(yaml.safe_dump(_small_yaml(), sort_keys=False))
    out = tmp_path / "out"
    # a join that returns without a word and without a file
    monkeypatch.setattr("mission.study.report.concatenate", lambda *args, **kwargs: None)
    assert main([str(scenario), "--out", str(out), "--jobs", "1", "--no-figures"]) == 1
    err = capsys.readouterr().err
    assert f"{out}: the study is incomplete: ledger.csv is missing; continue with: " in err
    assert "Traceback" not in err
    assert len(list((out / PARTS).glob("run-*.csv"))) == RUNS  # kept for --resume


def test_a_ledger_removed_after_the_study_is_reported_missing(tmp_path):
    report = run_study(small_scenario(runs=2), tmp_path, jobs=1)
    report.check()
    (tmp_path / "ledger.csv").unlink()
    with pytest.raises(StudyIncomplete, match="the study is incomplete: ledger.csv is missing"):
        report.check()


@pytest.mark.slow
def test_a_full_disk_while_joining_keeps_the_parts_and_says_how_to_resume(
    reference, tmp_path, monkeypatch, capsys
):
    scenario = tmp_path / "small.yaml"
    scenario.write_text(yaml.safe_dump(_small_yaml(), sort_keys=False))
    out = tmp_path / "out"

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr("mission.study.report.concatenate", full)
    assert main([str(scenario), "--out", str(out), "--jobs", "1", "--no-figures"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert "ledger.csv could not be written (No space left on device)" in err
    assert f"its {RUNS} committed run(s) are kept" in err
    assert f"continue with: mission-sim --resume --out {out}" in err
    assert not (out / "ledger.csv").exists() and not list(out.rglob(".*.tmp"))
    assert len(list((out / PARTS).glob("run-*.csv"))) == RUNS
    monkeypatch.undo()
    assert main([str(scenario), "--out", str(out), "--jobs", "1", "--no-figures", "--resume"]) == 0
    assert filecmp.cmp(out / "ledger.csv", reference, shallow=False)


@pytest.mark.slow
def test_a_full_disk_while_writing_parts_stops_the_study(reference, tmp_path, monkeypatch, capsys):
    scenario = tmp_path / "small.yaml"
    scenario.write_text(yaml.safe_dump(_small_yaml(), sort_keys=False))
    out = tmp_path / "out"
    real = atomic_write
    refused: list[str] = []

    def fills_up(path, data, **options):
        if Path(path).name.startswith("run-000002-"):
            refused.append(Path(path).name)
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(path, data, **options)

    monkeypatch.setattr("mission.study.worker.atomic_write", fills_up)
    assert main([str(scenario), "--out", str(out), "--jobs", "1", "--no-figures"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert "stopped: the disk refused to write a run's results" in err
    assert f"2 of {RUNS} run(s) are committed and kept" in err
    assert "--resume" in err
    assert len(refused) == 1  # not retried, and no run after it was started
    assert sorted(parse_part_name(p.name)[0] for p in (out / PARTS).glob("run-*.csv")) == [0, 1]
    assert not (out / "ledger.csv").exists() and not list(out.rglob(".*.tmp"))
    monkeypatch.undo()
    assert main([str(scenario), "--out", str(out), "--jobs", "1", "--no-figures", "--resume"]) == 0
    assert "(2 resumed)" in capsys.readouterr().out
    assert filecmp.cmp(out / "ledger.csv", reference, shallow=False)


def _small_yaml() -> dict:
    data = small_scenario(runs=RUNS).model_dump(mode="json")
    return {k: data[k] for k in ("name", "actors", "clock", "policies", "runs", "seed")}


def test_blocks_are_made_lazily_with_the_same_split():
    # ten runs, two workers: blocks of ceil(10 / 4) = 3 runs
    assert list(blocks(range(10), 2, True)) == [(0, 1, 2), (3, 4, 5), (6, 7, 8), (9,)]
    assert list(blocks(iter([5, 7]), 4, False, count=2)) == [(5,), (7,)]
    assert study.count_blocks(10, 2, True, 0) == 4
    first = next(blocks(range(10**12), 2, True))
    assert first == tuple(range(study.MAX_BLOCK))


def test_planning_memory_does_not_grow_with_runs(tmp_path):
    """Planning a huge study, up to the first work item handed to the executor, takes the
    memory of planning a small one (before: about 190 bytes per run)."""

    class First(Exception):
        pass

    class Stop(cf.Executor):
        def submit(self, fn, /, *args, **kwargs):
            raise First(args[0].runs)

    peaks = {}
    for runs in (10, 1_000_000):
        tracemalloc.start()
        with pytest.raises(First) as first:
            run_study(small_scenario(runs=runs), tmp_path / str(runs), jobs=2, executor=Stop())
        peaks[runs] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert first.value.args[0][0] == 0
    assert peaks[1_000_000] < peaks[10] + 2**20, peaks


@pytest.mark.slow
def test_a_part_copied_between_sweep_cells_is_rerun(tmp_path):
    """The same run of two cells: the checksum covers the cell, so a swap is caught."""
    sweep = {"grid": {"humans": [{}, {"proficiency_cap": 2.0}]}}  # same rows, other values
    reference = tmp_path / "reference"
    run_study(small_scenario(runs=2, clock=SHORT, sweep=sweep), reference, jobs=2).check()
    out = tmp_path / "out"

    def stop(done: int, total: int) -> None:
        if done == 4:
            raise KeyboardInterrupt  # every part committed, nothing joined yet

    with pytest.raises(KeyboardInterrupt):
        run_study(small_scenario(runs=2, clock=SHORT, sweep=sweep), out, jobs=1, on_progress=stop)
    a, b = sorted(p for p in out.iterdir() if (p / PARTS).exists())
    # cell a's run 1, under its own name, in place of cell b's: even where the two cells
    # wrote the same bytes, the checksum says which cell they belong to
    _part(b, 1).unlink()
    (b / PARTS / _part(a, 1).name).write_bytes(_part(a, 1).read_bytes())
    notices: list[str] = []
    report = run_study(
        small_scenario(runs=2, clock=SHORT, sweep=sweep),
        out,
        jobs=1,
        resume=True,
        on_notice=notices.append,
    )
    assert notices == [
        f"1 kept part(s) of cell {b.name} failed verification (run 1: checksum mismatch); "
        "rerunning them"
    ]
    report.check()
    for cell in (a.name, b.name):
        assert filecmp.cmp(
            out / cell / "ledger.csv", reference / cell / "ledger.csv", shallow=False
        )
