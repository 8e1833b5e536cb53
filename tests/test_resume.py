"""Nothing lost: Ctrl-C and SIGKILL part-way, then --resume, give the ledger of an
uninterrupted study byte for byte; resume and overwrite refuse what they must."""

from __future__ import annotations

import filecmp
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from ledger.contract import PARTS_DIR as PARTS
from ledger.files import atomic_write, concatenate
from mission.cli import main
from mission.config import load_scenario
from mission.study import StudyError, finished_runs, run_study
from tests.study_processes import group_gone, wait_for_parts

RUNS = 32
SCENARIO = {
    "name": "resume_check",
    # long enough per run (~0.1 s) that a signal lands part-way through the study
    "clock": {"duration_days": 1.0},
    "actors": {"crew": 2, "ground": 2},
    "policies": ["random", "uninformed_static", "informed_static", "linucb_hybrid"],
    "runs": RUNS,
    "seed": 31,
}


def _write(folder: Path, **changes) -> Path:
    data = {**SCENARIO, **changes}
    path = folder / f"{data['name']}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[Path, Path]:
    """(scenario file, ledger of an uninterrupted study of it)."""
    folder = tmp_path_factory.mktemp("reference")
    path = _write(folder)
    report = run_study(load_scenario(path), folder / "out", jobs=2)
    assert report.ok and report.runs_done == RUNS
    return path, folder / "out" / "ledger.csv"


def _start(scenario: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "mission.cli", str(scenario), "--out", str(out)]
        + ["--jobs", "2", "--no-figures"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a terminal's foreground job
    )


def _resume(scenario: Path, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mission.cli", str(scenario), "--out", str(out)]
        + ["--jobs", "2", "--no-figures", "--resume"],
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.slow
def test_ctrl_c_then_resume_is_byte_identical(reference, tmp_path):
    scenario, expected = reference
    out = tmp_path / "out"
    proc = _start(scenario, out)
    wait_for_parts(out, proc, 3)
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C does: the whole foreground group
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    match = re.search(rf"interrupted: (\d+) of {RUNS} run\(s\) finished and kept in", stderr)
    assert match, stderr
    kept = int(match.group(1))
    assert 3 <= kept < RUNS
    assert "--resume" in stderr
    # what it says is what is on disk, and the workers stopped with it
    assert kept == finished_runs(load_scenario(scenario), out)
    assert group_gone(proc.pid), "worker processes outlived the interrupted study"
    assert not (out / "ledger.csv").exists()

    done = _resume(scenario, out)
    assert done.returncode == 0, done.stderr
    assert f"({kept} resumed)" in done.stdout
    assert filecmp.cmp(out / "ledger.csv", expected, shallow=False)
    assert not (out / PARTS).exists()


@pytest.mark.slow
def test_sigkill_then_resume_is_byte_identical(reference, tmp_path):
    scenario, expected = reference
    out = tmp_path / "out"
    proc = _start(scenario, out)
    wait_for_parts(out, proc, 4)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert group_gone(proc.pid)
    parts = sorted((out / PARTS).glob("run-*.csv"))
    assert 4 <= len(parts) < RUNS
    # every part under its final name is whole: the same rows as the reference's run
    reference_lines = expected.read_text().splitlines(keepends=True)[1:]
    for part in parts:
        run = int(part.stem.split("-")[1])
        text = part.read_text()
        assert text.endswith("\n")
        assert all(line.startswith(f"{run},") for line in text.splitlines())
        assert set(text.splitlines(keepends=True)) <= set(reference_lines)
    # a writer killed mid-write leaves only a temporary file: resume must ignore it
    stale = [out / PARTS / ".run-000999.csv.k1ll3d.tmp", out / ".ledger.csv.k1ll3d.tmp"]
    for f in stale:
        f.write_text("0,truncat")

    done = _resume(scenario, out)
    assert done.returncode == 0, done.stderr
    assert f"({len(parts)} resumed)" in done.stdout
    assert filecmp.cmp(out / "ledger.csv", expected, shallow=False)
    assert not any(f.exists() for f in stale)


@pytest.mark.slow
def test_interrupt_in_process_keeps_finished_runs(tmp_path):
    """jobs=1 (runs in the study's own process): Ctrl-C after k runs keeps exactly k."""
    path = _write(tmp_path, runs=6, clock={"duration_days": 0.1})
    scenario = load_scenario(path)

    def stop_after(done: int, total: int) -> None:
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(scenario, tmp_path / "a", jobs=1, on_progress=stop_after)
    assert finished_runs(scenario, tmp_path / "a") == 3
    assert not (tmp_path / "a" / "ledger.csv").exists()
    report = run_study(scenario, tmp_path / "a", jobs=1, resume=True)
    assert report.runs_resumed == 3 and report.runs_done == 6
    run_study(scenario, tmp_path / "b", jobs=2)
    assert filecmp.cmp(tmp_path / "a" / "ledger.csv", tmp_path / "b" / "ledger.csv", shallow=False)


@pytest.mark.slow
def test_resume_refuses_changed_seed_or_scenario(tmp_path, capsys):
    path = _write(tmp_path, runs=2, clock={"duration_days": 0.05})
    out = tmp_path / "out"
    assert main([str(path), "--out", str(out), "--no-figures", "--jobs", "1"]) == 0
    before = (out / "ledger.csv").read_bytes()
    capsys.readouterr()

    assert main([str(path), "--out", str(out), "--resume", "--seed", "32", "--jobs", "1"]) == 2
    err = capsys.readouterr().err
    assert "cannot resume: the seed (was 31, now 32) changed since this study was started" in err

    path.write_text(path.read_text().replace("crew: 2", "crew: 3"))
    assert main([str(path), "--out", str(out), "--resume", "--jobs", "1"]) == 2
    assert "cannot resume: the scenario changed" in capsys.readouterr().err
    assert (out / "ledger.csv").read_bytes() == before  # refused means untouched


def test_resume_of_finished_study_runs_nothing(tmp_path):
    scenario = load_scenario(_write(tmp_path, runs=3, clock={"duration_days": 0.05}))
    run_study(scenario, tmp_path / "out", jobs=1)
    before = (tmp_path / "out" / "ledger.csv").read_bytes()
    report = run_study(scenario, tmp_path / "out", jobs=1, resume=True)
    assert report.runs_resumed == 3 and report.runs_done == 3
    assert (tmp_path / "out" / "ledger.csv").read_bytes() == before


def test_resume_into_new_folder_starts_the_study(tmp_path):
    scenario = load_scenario(_write(tmp_path, runs=2, clock={"duration_days": 0.05}))
    report = run_study(scenario, tmp_path / "new", jobs=1, resume=True)
    assert report.ok and report.runs_done == 2 and report.runs_resumed == 0


@pytest.mark.slow
def test_refuses_other_study_folder_unless_force(tmp_path, capsys):
    a = _write(tmp_path, name="study_a", runs=2, clock={"duration_days": 0.05})
    b = _write(tmp_path, name="study_b", runs=2, clock={"duration_days": 0.05}, seed=5)
    out = tmp_path / "out"
    assert main([str(a), "--out", str(out), "--no-figures", "--jobs", "1"]) == 0
    before = (out / "ledger.csv").read_bytes()
    capsys.readouterr()
    assert main([str(b), "--out", str(out), "--no-figures", "--jobs", "1"]) == 2
    err = capsys.readouterr().err
    assert "folder is not empty and holds another study's results ('study_a', seed 31)" in err
    assert "--force" in err
    assert (out / "ledger.csv").read_bytes() == before
    assert main([str(b), "--out", str(out), "--no-figures", "--jobs", "1", "--force"]) == 0
    assert (out / "ledger.csv").read_bytes() != before


def test_never_deletes_a_folder_that_is_not_a_study(tmp_path):
    scenario = load_scenario(_write(tmp_path, runs=1, clock={"duration_days": 0.05}))
    precious = tmp_path / "home"
    precious.mkdir()
    (precious / "thesis.tex").write_text("years of work")
    for force in (False, True):
        with pytest.raises(StudyError, match="is not a mission-sim study"):
            run_study(scenario, precious, jobs=1, force=force)
    assert (precious / "thesis.tex").read_text() == "years of work"


def test_atomic_write_keeps_old_content_on_failure(tmp_path, monkeypatch):
    target = tmp_path / "summary.csv"
    atomic_write(target, "old\n")

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        atomic_write(target, "new but never complete\n")
    monkeypatch.undo()
    assert target.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["summary.csv"]  # no temporary left


def test_concatenate_failure_leaves_no_truncated_ledger(tmp_path):
    good = tmp_path / "run-0.csv"
    good.write_text("0,a\n")
    target = tmp_path / "ledger.csv"
    with pytest.raises(FileNotFoundError):
        concatenate(target, "h\n", [good, tmp_path / "missing.csv"], compress=False)
    assert not target.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run-0.csv"]


@pytest.mark.parametrize("kernel_copy", [True, False])
def test_concatenate_joins_header_and_parts_in_order(tmp_path, monkeypatch, kernel_copy):
    # The in-kernel copy and the fallback through Python must give the same bytes,
    # including parts that are empty and a part larger than one copy buffer.
    calls = []
    if kernel_copy:
        real = os.copy_file_range
        monkeypatch.setattr(
            os, "copy_file_range", lambda *a: calls.append(a) or real(*a), raising=True
        )
    else:
        monkeypatch.delattr(os, "copy_file_range", raising=False)
    texts = ["0,a\n", "", "2,c\n" * 300_000, "3,d\n"]
    parts = []
    for i, text in enumerate(texts):
        parts.append(tmp_path / f"run-{i}.csv")
        parts[-1].write_text(text)
    target = tmp_path / "ledger.csv"
    concatenate(target, "run,x\n", parts, compress=False)
    assert target.read_text() == "run,x\n" + "".join(texts)
    assert bool(calls) == kernel_copy


def test_a_part_that_cannot_be_written_fails_its_work_item_and_nothing_else(tmp_path, monkeypatch):
    # parts are committed from a writer thread inside the worker: its error must still
    # reach the study as failed runs (recorded, retried), never as silently missing parts
    from conftest import small_scenario

    from mission.study import worker as study_module

    real = study_module.commit_part

    def full_disk(folder, result, fingerprint):
        if result.run == 1:
            raise OSError("No space left on device")
        return real(folder, result, fingerprint)

    monkeypatch.setattr(study_module, "commit_part", full_disk)
    scenario = small_scenario(runs=3)
    report = run_study(scenario, tmp_path, jobs=1)
    failed = sorted(run for _, run, _ in report.failures)
    assert failed and 1 in failed
    assert all("No space left on device" in error for _, _, error in report.failures)
    done = sorted(int(p.stem.split("-")[1]) for p in (tmp_path / PARTS).glob("run-*.csv"))
    assert set(done) | set(failed) == {0, 1, 2} and 1 not in done
