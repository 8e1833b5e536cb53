"""``run_study``: a study from its scenario to its ledgers, streamed to disk as runs finish.

Each finished run is formatted to CSV by its worker and committed to disk as it
arrives; when every run of a cell is in, the parts are joined in run order into the
cell's ledger, atomically. The ledger therefore does not depend on the number of
workers or on the order in which runs finish, an interrupted study resumes from its
parts, and memory stays at a few runs whatever the study size.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import secrets
import shutil
from collections.abc import Callable
from pathlib import Path

from ledger import record as ledger_record
from ledger.contract import (
    DISK_TOKEN_FILE,
    FAILED_RUNS_FILE,
    MANIFEST_FILE,
    RESOLVED_SCENARIO_FILE,
    parse_part_name,
)
from ledger.files import atomic_write
from mission import provenance
from mission.config import Scenario, expand_sweep
from mission.memory import KEEP_BYTES
from mission.run_frames import ColumnStore
from mission.study.errors import StudyError, StudyIncomplete, os_error_text
from mission.study.folder import (
    CellOutput,
    prepare_output,
    top_resolved_yaml,
    write_cell_metadata,
    write_sweep_index,
)
from mission.study.lock import FolderLock, lock_folder
from mission.study.plan import WorkPlan, WorkResult, kept_bytes_estimate, plan_cell, rows_estimate
from mission.study.report import StudyReport, disk_refused, finish_ledgers
from mission.study.stopping import (
    CellStop,
    cell_metric,
    record_stops,
    reopen,
    stopped_record,
)
from mission.study.supervisor import DeferredInterrupt, quiet_signals, run_work_items
from mission.study.worker import commit_part


def run_study(
    scenario: Scenario,
    out: Path,
    jobs: int | None = None,
    executor: cf.Executor | None = None,
    resume: bool = False,
    force: bool = False,
    on_progress: Callable[[int, int], None] | None = None,
    keep: tuple[str, ...] = (),
    background: bool = False,
    on_notice: Callable[[str], None] | None = None,
) -> StudyReport:
    """Run every run of every cell, streaming results to ``out``.

    ``executor`` (any ``concurrent.futures.Executor``) overrides ``jobs``; the
    default is a process pool with one worker per core (``jobs``). ``keep`` names
    ledger columns to hand back in memory as well (``StudyReport.take_kept``), as
    long as they fit in KEEP_BYTES. With ``background`` (ignored in task mode), the
    parts are joined into the ledger in a thread after return: call
    ``StudyReport.wait()`` before reading it, or ``StudyReport.check()`` to also
    confirm each ledger matches its manifest.
    ``on_progress(done, total)`` is called once with the runs already done before any
    work starts (no worker exists yet), then in this thread after each run is committed.
    ``on_notice`` hears what the user should know at once (kept parts that failed
    verification and are rerun). Raises StudyIncomplete when the disk refuses a
    write (full, over quota, over the file-size limit): what was committed is kept.

    ``out`` is locked (``lock_folder``) from the first check until its ledgers are
    written: another process is refused at once with ``StudyError``.
    """
    out = Path(out)
    lock = lock_folder(out)
    try:
        return _run_study(
            scenario,
            out,
            lock,
            jobs,
            executor,
            resume,
            force,
            on_progress,
            keep,
            background,
            on_notice,
        )
    except BaseException:
        lock.release()
        raise


def _run_study(
    scenario: Scenario,
    out: Path,
    lock: FolderLock,
    jobs: int | None,
    executor: cf.Executor | None,
    resume: bool,
    force: bool,
    on_progress: Callable[[int, int], None] | None,
    keep: tuple[str, ...],
    background: bool,
    on_notice: Callable[[str], None] | None,
) -> StudyReport:
    prepare_output(scenario, out, resume, force)
    invocation = provenance.invocation(resumed=resume)
    provenance.record_invocation(out / MANIFEST_FILE, invocation)
    cells = expand_sweep(scenario)
    compress, format = scenario.output.compress, scenario.output.format
    outputs = [CellOutput(c, out / c.name if c.name else out, compress, format) for c in cells]
    try:
        atomic_write(out / RESOLVED_SCENARIO_FILE, top_resolved_yaml(scenario))
        for c in outputs:
            write_cell_metadata(c)
        if scenario.sweep is not None:
            write_sweep_index(out, outputs)
    except OSError as exc:
        raise StudyIncomplete(
            f"{out}: cannot write the study's files: {os_error_text(exc)}"
        ) from None

    jobs = jobs or os.cpu_count() or 1
    if any(c.task_mode for c in outputs):
        # a task-mode analysis reads the joined ledger and tasks.csv from disk (the kept
        # columns lack the task columns), so it must not start before they are written
        background = False
    pending = WorkPlan()
    report = StudyReport(out, outputs, runs_total=sum(c.cell.scenario.runs for c in outputs))
    if keep and sum(kept_bytes_estimate(c.cell.scenario, keep) for c in outputs) > KEEP_BYTES:
        keep = ()
    if keep:
        report.kept = {
            c.cell.name: ColumnStore(KEEP_BYTES, rows_estimate(c.cell.scenario)) for c in outputs
        }
    stops = _cell_stops(scenario, outputs)
    report.stops = stops
    for c in outputs:
        trusted = False
        held = reopen(c) if resume and stopped_record(c) is not None else 0
        bad = _finished_problems(c) if resume else None
        if bad is not None and not bad and c.complete:
            if c.cell.name in stops:
                stops[c.cell.name].held = c.cell.scenario.runs
            report.runs_resumed += c.cell.scenario.runs
            shutil.rmtree(c.parts, ignore_errors=True)  # left if killed just after the join
            continue
        if bad:
            trusted = _rerun_changed(c, bad, force, on_notice)
        if not resume and c.parts.exists():
            shutil.rmtree(c.parts)
        if not resume and c.format == "parquet" and c.ledger_path.is_dir():
            shutil.rmtree(c.ledger_path)  # the dataset folder holds the parts: start afresh
        if resume and not trusted:
            _verify_cell(c, report, on_notice, quiet=held > 0)
        st = stops.get(c.cell.name)
        if st is not None:
            st.held = held
            for run in c.verified:
                st.add(run)
            _look(st, c, report)
        report.runs_resumed += len(c.verified)
        plan_cell(pending, c, jobs, keep, executor is None, _disk_token(c, executor), st)
    report.runs_done = report.runs_resumed
    if on_progress:
        on_progress(report.runs_done, report.runs_asked_now)
    by_name = {c.cell.name: c for c in outputs}

    interrupts = DeferredInterrupt()
    results = run_work_items(pending, executor, jobs, report, interrupts)
    try:
        interrupts.__enter__()
        for result in results:
            c = by_name[result.cell]
            st = stops.get(result.cell)
            if st is not None and not st.wanted(result.run):
                continue  # past where the cell stopped: a parallel worker's, not kept
            if result.error is not None:
                if result.storage:
                    raise disk_refused(report, result.error)
                report.failures.append((result.cell, result.run, result.error))
                if st is not None:
                    st.fail(result.run)
                    _look(st, c, report)
                continue
            if not result.written:
                try:
                    result = commit_part(c.folder, result, c.fingerprint)
                except OSError as exc:
                    raise disk_refused(report, os_error_text(exc)) from None
            c.note_committed(result.run, result.part)
            if result.completions_part is not None:
                c.completions[result.run] = result.completions_part
            _keep(report, result)
            report.runs_done += 1
            if st is not None:
                st.add(result.run)
                _look(st, c, report)
            if on_progress:
                on_progress(report.runs_done, report.runs_asked_now)
    except BaseException:
        # Ctrl-C (or any error): stop the workers now; finished runs are on disk
        report.interrupted = True
        quiet_signals(results.close)
        raise
    finally:
        results.close()
        interrupts.__exit__()
        if report.interrupted or not background:
            finish_ledgers(outputs, report)
        record_stops(out, stops)
        outcome = "interrupted" if report.interrupted else "done"
        if report.failures:
            outcome += f", {len(report.failures)} run(s) failed"
        invocation.update(ended=provenance.now(), outcome=outcome)
        provenance.record_invocation(out / MANIFEST_FILE, invocation)
    if background:
        # joining 1.2 GB of parts is kernel copying and disk waits, not Python: the
        # caller's analysis (from the kept columns) runs meanwhile on the other core
        report.join_in_background(lock)
    else:
        lock.release()
    return report


def _cell_stops(scenario: Scenario, outputs: list[CellOutput]) -> dict[str, CellStop]:
    """Each cell's ``stop:`` rule (none without one)."""
    if scenario.stop is None:
        return {}
    stops = {}
    for c in outputs:
        column, lower = cell_metric(c)
        stops[c.cell.name] = CellStop(c, scenario.stop, column, lower)
    return stops


def _look(st: CellStop, c: CellOutput, report: StudyReport) -> None:
    """Take the cell's looks that its committed runs allow; once it stops, its ledger
    will hold only the runs before that point."""
    if c.stop_at is None and st.look() is not None:
        c.stop_at = st.runs
        c.stop_reason = st.record()["reason"]
        report.runs_saved += c.cell.scenario.runs - st.runs
        # runs past the point that finished before the runs it waited for: not kept
        # (their parts go with the join: .parts, or a Parquet file the record lacks)
        past = [r for r in c.verified if r >= st.runs]
        for run in past:
            del c.verified[run]
            c.completions.pop(run, None)
        report.runs_done -= len(past)


def _disk_token(c: CellOutput, executor: cf.Executor | None) -> str | None:
    """For a remote executor, a fresh token in the cell's parts folder: workers that read
    it there write their parts themselves (``worker.shares_disk``); None for local ones."""
    if executor is None:
        return None
    token = secrets.token_hex(16)
    try:
        atomic_write(c.parts / DISK_TOKEN_FILE, token, durable=False)
    except OSError:
        return None  # every part then comes back to this process, as before
    return token


def _finished_problems(c: CellOutput) -> list[ledger_record.RecordError] | None:
    """Resume: how a finished cell's files differ from its record (empty: they match),
    or None when the cell did not finish (it resumes from its parts as usual).

    Finished: a record, or a ledger whose parts are gone (joined, then its record
    removed), and no failure list (a partial ledger, whose failed runs resume reruns).
    """
    finished = c.record_path.exists() or (c.ledger_path.exists() and not c.parts.exists())
    if not finished or (c.folder / FAILED_RUNS_FILE).exists():
        return None
    return c.record_problems()


def _rerun_changed(
    c: CellOutput,
    bad: list[ledger_record.RecordError],
    force: bool,
    on_notice: Callable[[str], None] | None,
) -> bool:
    """Resume of a finished cell whose files differ from its record: refused unless
    ``force``; then the runs the changed files hold are run again (a single CSV, a side
    table or a task-mode cell: all of them), the others kept. True when the kept runs
    were vouched for by the record (a Parquet dataset's unchanged files)."""
    runs = c.cell.scenario.runs
    partial = c.format == "parquet" and not c.task_mode and all(e.runs for e in bad)
    affected = sorted({r for e in bad for r in e.runs}) if partial else list(range(runs))
    where = "; ".join(f"{e.path}: {e.why}" for e in bad[:5]) + (
        f"; and {len(bad) - 5} more" if len(bad) > 5 else ""
    )
    what = f"run(s) {_runs_text(affected)}" if partial else f"all {runs} run(s)"
    if not force:
        raise StudyError(
            f"{where}: the finished ledger does not match its record; {what} would have to "
            "be run again: nothing was changed (--force reruns them)"
        )
    if on_notice:
        on_notice(f"{where}; rerunning {what} (--force)")
    if not partial:
        c.record_path.unlink(missing_ok=True)
        if c.ledger_path.is_dir():
            shutil.rmtree(c.ledger_path)
        else:
            c.ledger_path.unlink(missing_ok=True)
        shutil.rmtree(c.parts, ignore_errors=True)
        return False
    for e in bad:
        e.path.unlink(missing_ok=True)
    changed = {e.path.name for e in bad}
    for entry in (ledger_record.read_record(c.folder) or {}).get("files", []):
        path = c.folder / entry["path"]
        if path.parent == c.ledger_path and path.name not in changed:
            for r in entry.get("runs") or [parse_part_name(path.name)[0]]:
                c.verified[r] = path.name  # unchanged: its sha256 matched the record
    c.record_path.unlink(missing_ok=True)  # read above: the kept files' runs
    return True


def _runs_text(runs: list[int], most: int = 10) -> str:
    shown = ", ".join(map(str, runs[:most]))
    return shown + (f" and {len(runs) - most} more" if len(runs) > most else "")


def _verify_cell(
    c: CellOutput,
    report: StudyReport,
    on_notice: Callable[[str], None] | None,
    quiet: bool = False,
) -> None:
    """Resume: keep only the parts that match their records, and say which did not
    (``quiet``: the ledger of a stopped cell, just reopened into its parts)."""
    if not quiet and c.ledger_path.exists() and not (c.folder / FAILED_RUNS_FILE).exists():
        problem = c.ledger_problem()
        if problem is not None and on_notice:
            on_notice(f"{problem}; writing it again")
    rejected = c.verify_kept()
    report.rejected.extend((c.cell.name, run, why) for run, why in rejected)
    if rejected and on_notice:
        where = f" of cell {c.cell.name}" if c.cell.name else ""
        listed = "; ".join(f"run {run}: {why}" for run, why in rejected[:10])
        more = f"; and {len(rejected) - 10} more" if len(rejected) > 10 else ""
        on_notice(
            f"{len(rejected)} kept part(s){where} failed verification ({listed}{more}); "
            "rerunning them"
        )


def _keep(report: StudyReport, result: WorkResult) -> None:
    store = report.kept.get(result.cell)
    if store is not None and result.kept is not None:
        store.add(result.run, result.kept)
