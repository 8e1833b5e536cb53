"""Whole studies in subprocesses, hurt on purpose: a file-size limit while writing parts
or joining them, and a chaos loop that kills a worker and then the parent (SIGKILL) at
seeded random points, corrupts a kept part, resumes, and compares the ledger with an
uninterrupted study's, byte for byte."""

from __future__ import annotations

import filecmp
import os
import random
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from ledger.contract import PARTS_DIR as PARTS
from ledger.contract import parse_part_name
from mission.config import load_scenario
from mission.study import run_study

pytestmark = pytest.mark.slow

RUNS = 24
SCENARIO = {
    "name": "chaos_check",
    # about 0.1 s per run, so that kills land part-way through the study
    "clock": {"duration_days": 1.0},
    "actors": {"crew": 2, "ground": 2},
    "policies": ["random", "informed_static", "linucb_hybrid"],
    "runs": RUNS,
    "seed": 23,
}
CHAOS_SEEDS = (1, 2, 3)
CHAOS_BUDGET_S = 90.0  # the loop stops starting new rounds after this long


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[Path, Path]:
    """(scenario file, ledger of an uninterrupted in-process study: one job)."""
    folder = tmp_path_factory.mktemp("chaos_reference")
    path = folder / "chaos_check.yaml"
    path.write_text(yaml.safe_dump(SCENARIO, sort_keys=False))
    assert run_study(load_scenario(path), folder / "out", jobs=1).ok
    return path, folder / "out" / "ledger.csv"


def _cli(scenario: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "mission.cli", str(scenario), "--out", str(out)] + [
        "--jobs",
        "2",
        "--no-figures",
        *extra,
    ]


def _limited(size: int):
    def limit() -> None:  # Python ignores SIGXFSZ: an over-long write fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (size, size))

    return limit


def _parts(out: Path) -> list[Path]:
    folder = out / PARTS
    return sorted(folder.glob("run-*.csv")) if folder.exists() else []


def test_a_file_size_limit_while_joining_keeps_the_parts(reference, tmp_path):
    scenario, expected = reference
    out = tmp_path / "out"
    limit = expected.stat().st_size // 2  # every part fits, the ledger does not
    done = subprocess.run(
        _cli(scenario, out),
        capture_output=True,
        text=True,
        timeout=180,
        preexec_fn=_limited(limit),
    )
    assert done.returncode == 1, done.stderr
    assert "Traceback" not in done.stderr
    assert "ledger.csv could not be written (File too large" in done.stderr
    assert f"its {RUNS} committed run(s) are kept" in done.stderr
    assert f"--resume --out {out}" in done.stderr
    assert not (out / "ledger.csv").exists() and not list(out.rglob(".*.tmp"))
    assert len(_parts(out)) == RUNS

    again = subprocess.run(
        _cli(scenario, out, "--resume"), capture_output=True, text=True, timeout=180
    )
    assert again.returncode == 0, again.stderr
    assert f"({RUNS} resumed)" in again.stdout
    assert filecmp.cmp(out / "ledger.csv", expected, shallow=False)


def test_nothing_is_published_before_the_ledger(reference, tmp_path):
    # the analysis from the kept columns runs while the ledger is joined: when the join
    # fails, no table, summary, statistics file, figure or report may appear beside
    # the missing ledger, and the notice says what is missing and how to resume
    from ledger.contract import ANOVA_FILE, PAIRED_FILE, REPORT_FILE, SUMMARY_FILE

    scenario, expected = reference
    out = tmp_path / "out"
    command = [c for c in _cli(scenario, out) if c != "--no-figures"]
    done = subprocess.run(
        command,
        capture_output=True,
        text=True,
        timeout=180,
        preexec_fn=_limited(expected.stat().st_size // 2),
    )
    assert done.returncode == 1, done.stderr
    assert "Traceback" not in done.stderr
    notice = done.stderr.strip().splitlines()
    assert len(notice) == 1 and "the study is incomplete: ledger.csv could not be" in notice[0]
    assert f"continue with: mission-sim --resume --out {out}" in notice[0]
    from analysis.figure_files import STAGING_DIR

    # the figures drawn meanwhile were staged, and the staging folder is gone too
    for name in (SUMMARY_FILE, PAIRED_FILE, ANOVA_FILE, REPORT_FILE, "figures", STAGING_DIR):
        assert not (out / name).exists(), name
    assert "regret" not in done.stdout.lower(), done.stdout  # no table was printed

    again = subprocess.run(
        _cli(scenario, out, "--resume"), capture_output=True, text=True, timeout=180
    )
    assert again.returncode == 0, again.stderr
    assert (out / SUMMARY_FILE).is_file() and (out / REPORT_FILE).is_file()


def test_a_file_size_limit_while_writing_parts_stops_the_study(reference, tmp_path):
    scenario, expected = reference
    out = tmp_path / "out"
    part = expected.stat().st_size // RUNS
    done = subprocess.run(
        _cli(scenario, out),
        capture_output=True,
        text=True,
        timeout=180,
        preexec_fn=_limited(part // 2),  # no part fits
    )
    assert done.returncode == 1, done.stderr
    assert "Traceback" not in done.stderr
    assert "stopped: the disk refused to write a run's results" in done.stderr
    assert "File too large" in done.stderr
    assert f"0 of {RUNS} run(s) are committed and kept" in done.stderr
    assert "--resume" in done.stderr
    # no half-written part under a final name, and no temporary left behind
    assert _parts(out) == [] and not list(out.rglob(".*.tmp"))
    assert not (out / "ledger.csv").exists()

    again = subprocess.run(
        _cli(scenario, out, "--resume"), capture_output=True, text=True, timeout=180
    )
    assert again.returncode == 0, again.stderr
    assert filecmp.cmp(out / "ledger.csv", expected, shallow=False)


def _workers(parent: int) -> list[int]:
    """The pool's worker processes: forked children that share the parent's command."""
    try:
        command = Path(f"/proc/{parent}/cmdline").read_bytes()
    except OSError:
        return []
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid == parent and (entry / "cmdline").read_bytes() == command:
                found.append(int(entry.name))
        except (OSError, ValueError, IndexError):
            continue
    return found


def _wait_for(out: Path, proc: subprocess.Popen, parts: int, timeout: float = 60) -> bool:
    """True once ``parts`` parts are kept; False if the study ended first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if len(_parts(out)) >= parts:
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.01)
    raise AssertionError(f"fewer than {parts} parts after {timeout} s")


def _corrupt(rng: random.Random, parts: list[Path]) -> int:
    """Damage one kept part (seeded choice of part and damage); returns its run."""
    victim = rng.choice(parts)
    data = bytearray(victim.read_bytes())
    how = rng.choice(["truncate", "flip", "copy"] if len(parts) > 1 else ["truncate", "flip"])
    if how == "truncate":
        victim.write_bytes(bytes(data[: rng.randrange(len(data))]))
    elif how == "flip":
        digits = [i for i, b in enumerate(data) if chr(b).isdigit()]
        at = rng.choice(digits[len(digits) // 10 :])
        data[at] = ord("0") + (data[at] - ord("0") + rng.randrange(1, 10)) % 10
        victim.write_bytes(bytes(data))
    else:
        victim.write_bytes(rng.choice([p for p in parts if p != victim]).read_bytes())
    return parse_part_name(victim.name)[0]


def test_chaos_kill_worker_and_parent_corrupt_a_part_then_resume(reference, tmp_path):
    scenario, expected = reference
    started = time.monotonic()
    rounds = 0
    for seed in CHAOS_SEEDS:
        if time.monotonic() - started > CHAOS_BUDGET_S:
            break
        rng = random.Random(seed)
        out = tmp_path / f"seed{seed}"
        proc = subprocess.Popen(
            _cli(scenario, out),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        try:
            first, second = rng.randint(1, RUNS // 4), rng.randint(RUNS // 4 + 1, RUNS // 2)
            if not _wait_for(out, proc, first):
                continue  # finished before the first kill point: nothing to test
            workers = _workers(proc.pid)
            if workers:
                os.kill(rng.choice(workers), signal.SIGKILL)
            if not _wait_for(out, proc, second):
                continue
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.communicate(timeout=30)
        kept = _parts(out)
        assert kept and not (out / "ledger.csv").exists()
        run = _corrupt(rng, kept)

        done = subprocess.run(
            _cli(scenario, out, "--resume"), capture_output=True, text=True, timeout=180
        )
        assert done.returncode == 0, (seed, done.stderr)
        assert f"1 kept part(s) failed verification (run {run}: " in done.stderr, done.stderr
        assert "rerunning them" in done.stderr
        assert f"({len(kept) - 1} resumed)" in done.stdout, done.stdout
        assert filecmp.cmp(out / "ledger.csv", expected, shallow=False), seed
        rounds += 1
    assert rounds >= 2, "the study finished before the kill points in most rounds"
