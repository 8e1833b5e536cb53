"""What a study reports, and joining each cell's verified parts into its ledger."""

from __future__ import annotations

import errno
import hashlib
import json
import shutil
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ledger.contract import (
    COMPLETIONS_FILE,
    FAILED_RUNS_COLUMNS,
    FAILED_RUNS_FILE,
    PARTS_HEADER_FILE,
    parse_part_name,
)
from ledger.files import atomic_write, concatenate
from ledger.record import SIDE_TABLES, file_entry, remember_verified, write_record
from mission.run_frames import ColumnStore
from mission.study.errors import StudyIncomplete, os_error_text
from mission.study.folder import COMPLETIONS_HEADER, CellOutput
from mission.study.lock import FolderLock


@dataclass
class StudyReport:
    """What happened: folders written, runs done, failures."""

    out: Path
    cells: list[CellOutput]
    runs_total: int
    runs_done: int = 0
    runs_resumed: int = 0
    failures: list[tuple[str, int, str]] = field(default_factory=list)
    #: (cell, run, exit code) each time a worker process died running a run
    crashes: list[tuple[str, int, int | None]] = field(default_factory=list)
    interrupted: bool = False
    #: (cell, run, why) for each kept part that failed verification on resume (rerun)
    rejected: list[tuple[str, int, str]] = field(default_factory=list)
    #: (cell, error) for each ledger that could not be written (its parts are kept)
    unwritten: list[tuple[str, str]] = field(default_factory=list)
    #: why the study stopped early, when the disk refused a part (``StudyIncomplete``)
    disk_error: str | None = None
    #: cell -> the columns ``run_study(keep=...)`` asked for (see ``take_kept``)
    kept: dict[str, ColumnStore] = field(default_factory=dict, repr=False)
    #: cell -> its ``stop:`` rule's state (``mission.study.stopping.CellStop``)
    stops: dict[str, Any] = field(default_factory=dict, repr=False)
    #: runs not run because ``stop:`` ended their cells first
    runs_saved: int = 0
    _finisher: LedgerJoiner | None = field(default=None, repr=False)

    @property
    def runs_asked_now(self) -> int:
        """The runs the study will hold: those asked, less those ``stop:`` saved."""
        return self.runs_total - self.runs_saved

    @property
    def ok(self) -> bool:
        return not self.failures and not self.interrupted and not self.unwritten

    def check(self) -> None:
        """Raise StudyIncomplete unless every cell's ledger matches its manifest.

        Waits for the ledgers first (``wait``). A cell whose runs all failed has no
        ledger to check (its failures are reported as such).
        """
        self.wait()
        problems = []
        unwritten = dict(self.unwritten)
        for c in self.cells:
            failed = frozenset(r for cell, r, _ in self.failures if cell == c.cell.name)
            if len(failed) >= c.runs_kept:
                continue
            label = f"{c.cell.name}/{c.ledger_path.name}" if c.cell.name else c.ledger_path.name
            if c.cell.name in unwritten:
                problems.append(
                    f"{label} could not be written ({unwritten[c.cell.name]}); "
                    f"its {len(c.verified)} committed run(s) are kept in {c.parts}"
                )
                continue
            problem = c.ledger_problem(failed)
            if problem is not None:
                problems.append(problem)
        if problems:
            raise StudyIncomplete(f"{self.out}: the study is incomplete: " + "; ".join(problems))

    def wait(self) -> None:
        """Until the ledgers are written (``run_study(background=True)``); re-raises its error."""
        finisher = self._finisher
        if finisher is not None:
            self._finisher = None
            finisher.join()

    def join_in_background(self, lock: FolderLock) -> None:
        """Join the ledgers in a thread (``wait`` waits for it), then release ``lock``."""
        self._finisher = LedgerJoiner(self.cells, self, lock)

    def take_kept(self, cell: str = "") -> dict[str, Any] | None:
        """The kept columns of every run of ``cell``, in ledger order, handed over.

        None when any run is missing: runs resumed from an earlier invocation,
        failed runs, or columns that would pass KEEP_BYTES. Read the ledger then.
        """
        store = self.kept.pop(cell, None)
        # a cell that stop: ended: its first runs (a run past the point kept too: None)
        total = next((c.runs_kept for c in self.cells if c.cell.name == cell), None)
        return None if store is None or total is None else store.columns(total)


class LedgerJoiner:
    """``finish_ledgers`` in a thread; ``join`` waits for it and re-raises what it raised."""

    def __init__(self, outputs: list[CellOutput], report: StudyReport, lock: FolderLock) -> None:
        self.error: BaseException | None = None
        self.lock = lock  # released once the ledgers are written, not when run_study returns
        # not a daemon: an interpreter exiting (even on Ctrl-C) lets it complete
        self.thread = threading.Thread(
            target=self._run, args=(outputs, report), name="mission-sim-finish"
        )
        self.thread.start()

    def _run(self, outputs: list[CellOutput], report: StudyReport) -> None:
        try:
            finish_ledgers(outputs, report)
        except BaseException as exc:  # handed to join()
            self.error = exc
        finally:
            self.lock.release()

    def join(self) -> None:
        self.thread.join()
        if self.error is not None:
            raise self.error


def finish_ledgers(outputs: list[CellOutput], report: StudyReport) -> None:
    """Join each complete cell's verified parts into its ledger; record failures.

    Order matters for resume: the failure list is written before a partial ledger,
    the ledger's record after the ledger, and the failure list removed only after
    both, so ``CellOutput.complete`` never mistakes a partial ledger for a whole one.
    A disk that refuses a write is noted in ``report.unwritten`` (``check`` reports
    it); the parts stay for ``--resume``.
    """
    if report.interrupted:
        if report.disk_error is not None:
            # workers stopped mid-write leave temporary files (never a final name)
            for tmp in report.out.rglob(".*.tmp"):
                tmp.unlink(missing_ok=True)
        return  # incomplete: keep the parts for --resume
    for c in outputs:
        if not c.verified and c.complete:
            continue  # finished by an earlier invocation (resume)
        failed = {run for cell, run, _ in report.failures if cell == c.cell.name}
        kept = c.runs_kept
        for run in [r for r in c.verified if r >= kept]:
            # stop: a run past the point a parallel worker finished is not the study's
            del c.verified[run]
            c.completions.pop(run, None)
        missing = {r for r in failed if r < kept} - c.verified.keys()
        if len(c.verified) + len(missing) < kept:
            continue  # incomplete: keep the parts for --resume
        try:
            _join(c, report, sorted(missing))
        except OSError as exc:
            report.unwritten.append((c.cell.name, os_error_text(exc)))


def _join(c: CellOutput, report: StudyReport, missing: list[int]) -> None:
    header_path = c.parts / PARTS_HEADER_FILE
    if missing:
        _write_failures(c, report)
    if not c.verified:
        return  # every run failed: nothing to join
    runs = sorted(c.verified)
    # a Parquet work item's file holds several runs: each file counts once
    rows = sum(parse_part_name(name)[1] for name in dict.fromkeys(c.verified[r] for r in runs))
    c.record_path.unlink(missing_ok=True)  # a ledger being replaced has no record
    if c.format == "parquet":
        files = _dataset_entries(c, runs)
    else:
        if not header_path.exists():
            raise FileNotFoundError(errno.ENOENT, "the parts' header is missing", str(header_path))
        parts = [c.parts / c.verified[r] for r in runs]
        if c.runs_only:
            digest = _join_runs(c.ledger_path, header_path.read_bytes(), parts)
        else:
            digest = concatenate(c.ledger_path, header_path.read_text(), parts, c.compress)
        if not c.ledger_path.exists():
            return  # no record, parts kept: ``check`` says the ledger is missing
        files = [
            {
                "path": c.ledger_path.name,
                "sha256": digest,
                "bytes": c.ledger_path.stat().st_size,
                "rows": rows,
            }
        ]
    if c.task_mode:
        _join_completions(c, runs)
    # the failure list goes once a whole ledger is recorded: it is not one of its files
    side = SIDE_TABLES if missing else tuple(t for t in SIDE_TABLES if t != FAILED_RUNS_FILE)
    asked = c.cell.scenario.runs
    stopped = None
    if c.runs_kept < asked:
        stopped = {"asked": asked, "stopped": c.stop_reason or "stop: rule met"}
    write_record(
        c.folder, c.ledger_path, c.runs_kept, len(runs), missing, rows, files, side, stopped
    )
    if not missing:
        (c.folder / FAILED_RUNS_FILE).unlink(missing_ok=True)
        shutil.rmtree(c.parts, ignore_errors=True)
    remember_verified(c.folder)


def _join_runs(target: Path, header: bytes, parts: list[Path]) -> str:
    """A runs-only cell's runs.csv from its runs' parts (in run order, each a line per
    policy in the study's order): written policy by policy, then run by run, as
    ``runs_table`` orders it; the sha256 of the file written. The parts are a few
    hundred bytes a run: the whole table is made in memory."""
    by_policy: dict[bytes, list[bytes]] = {}
    for part in parts:
        for line in part.read_bytes().splitlines(keepends=True):
            # a policy's label is a name, never quoted: the text before the first comma
            by_policy.setdefault(line.split(b",", 1)[0], []).append(line)
    data = header + b"".join(b"".join(lines) for lines in by_policy.values())
    atomic_write(target, data)
    return hashlib.sha256(data).hexdigest()


def _dataset_entries(c: CellOutput, runs: list[int]) -> list[dict]:
    """The record's entries of a Parquet dataset folder's files, the verified runs'
    parts; any other file in it (vouched for by no record) is removed first, so the
    folder a reader sees holds exactly the recorded runs."""
    keep = {c.verified[r] for r in runs}
    for path in c.ledger_path.iterdir():
        if path.name not in keep:
            path.unlink()
    # not fsynced, as the parts were not: the record holds each file's sha256, so a file
    # a power loss emptied or cut short is refused when read and rerun by resume --force,
    # never read as the study's
    held: dict[str, list[int]] = {}
    for r in runs:
        held.setdefault(c.verified[r], []).append(r)
    entries = []
    for name, its_runs in held.items():
        entry = file_entry(c.folder, c.ledger_path / name, parse_part_name(name)[1])
        entries.append({**entry, "runs": its_runs})
    return entries


def _join_completions(c: CellOutput, runs: list[int]) -> int:
    """Join the runs' completions parts into ``COMPLETIONS_FILE``; its size in bytes
    (the record lists it with its checksum, as a side table)."""
    lacking = [r for r in runs if r not in c.completions]
    if lacking:
        # commit_part writes both parts of a run and verify_kept keeps none alone
        raise FileNotFoundError(
            errno.ENOENT, f"the {COMPLETIONS_FILE} rows of run {lacking[0]} are missing"
        )
    target = c.folder / COMPLETIONS_FILE
    parts = [c.parts / c.completions[r] for r in runs]
    concatenate(target, COMPLETIONS_HEADER.decode(), parts, compress=False)
    return target.stat().st_size


def _write_failures(c: CellOutput, report: StudyReport) -> None:
    atomic_write(
        c.folder / FAILED_RUNS_FILE,
        ",".join(FAILED_RUNS_COLUMNS)
        + "\n"
        + "".join(
            f"{run},{json.dumps(err)}\n"
            for cell, run, err in report.failures
            if cell == c.cell.name
        ),
    )


def disk_refused(report: StudyReport, detail: str) -> StudyIncomplete:
    """The error that stops a study whose disk refused a write, with what is kept."""
    # counted on disk: a block's runs committed before the refused one are kept too
    kept = sum(c.cell.scenario.runs if c.complete else len(c.done_runs()) for c in report.cells)
    report.disk_error = detail
    return StudyIncomplete(
        f"{report.out}: stopped: the disk refused to write a run's results ({detail}); "
        f"{kept} of {report.runs_total} run(s) are committed and kept; "
        "free some space (or raise the file-size limit)"
    )
